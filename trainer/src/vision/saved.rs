//! A vision run's students read back from its folder: VG_1 (`R/student.safetensors` with
//! `R/student_norm.json`), the fine-tuned student (`R/finetune/`) and every finished vision GiGSL
//! generalist (`R/gigsl/cycle-i/generalist/`, VG_{i+1}). `unidex eval --run R` evaluates them all
//! again beside the teacher ([`evaluate_vision_run`]); `unidex rollout --policy R` runs the one
//! with the best training success ([`best_student`]).

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::objects::Split;

use super::evaluate::{evaluate_students, Students, VisionEval};
use super::run::VisionRunConfig;
use super::student::VisionActor;
use crate::nn::load_checkpoint;
use crate::train::{load_hand, with_threads, RunDir};
use crate::{Result, TrainError};

/// The file a finished piece (fine-tuning, specialist, generalist) writes last.
pub(super) const PIECE_DONE: &str = "rng.json";

/// The students a vision run folder holds.
pub struct SavedStudents {
    /// The run's config (`R/config.toml`).
    pub cfg: VisionRunConfig,
    /// VG_1, the distilled student.
    pub vg1: VisionActor,
    /// The fine-tuned VG_1, if the run finished one.
    pub finetuned: Option<VisionActor>,
    /// The finished vision GiGSL generalists, `VG_2`, `VG_3`, … in order.
    pub generalists: Vec<(String, VisionActor)>,
}

/// Reads `dir/student.safetensors` (weights only) and the normaliser `dir/student_norm.json` into
/// `student`, whose shapes must be the file's. Errors name the file.
pub(crate) fn read_student(dir: &Path, student: &mut VisionActor) -> Result<()> {
    load_checkpoint(&dir.join("student.safetensors"), student, None)?;
    let path = dir.join("student_norm.json");
    let bytes = std::fs::read(&path).map_err(|source| TrainError::Io {
        path: path.clone(),
        source,
    })?;
    student.norm = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
        path: path.clone(),
        message: format!("not the student's R_t normaliser (mean, var, clip): {e}"),
    })?;
    if student.norm.mean.len() != super::input::ROBOT_DIM {
        return Err(TrainError::RunDir {
            path,
            message: format!(
                "a normaliser of {} features; the student reads R_t of {}",
                student.norm.mean.len(),
                super::input::ROBOT_DIM
            ),
        });
    }
    Ok(())
}

/// The vision run config of the run folder `run` (`R/config.toml`).
pub fn vision_run_config(run: &Path) -> Result<VisionRunConfig> {
    VisionRunConfig::from_toml_file(&run.join("config.toml"))
}

/// Loads every student of the vision run at `run`. Its distillation must have finished
/// (`R/student.safetensors`); pieces still to run are left out.
pub fn load_students(run: &Path) -> Result<SavedStudents> {
    let cfg = vision_run_config(run)?;
    if !run.join("student.safetensors").exists() {
        return Err(TrainError::RunDir {
            path: run.to_path_buf(),
            message: "holds no distilled student yet (student.safetensors); run `unidex train \
                      --config CONFIG --out RUN` again to finish the vision run"
                .into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let fresh = |rng: &mut ChaCha8Rng| VisionActor::new(&cfg.student, rng);
    let mut vg1 = fresh(&mut rng)?;
    read_student(run, &mut vg1)?;
    let ft_dir = run.join("finetune");
    let finetuned = if ft_dir.join(PIECE_DONE).exists() {
        let mut s = fresh(&mut rng)?;
        read_student(&ft_dir, &mut s)?;
        Some(s)
    } else {
        None
    };
    let mut generalists = Vec::new();
    for cycle in 1.. {
        let dir = run
            .join("gigsl")
            .join(format!("cycle-{cycle}"))
            .join("generalist");
        if !dir.join(PIECE_DONE).exists() {
            break;
        }
        let mut s = fresh(&mut rng)?;
        read_student(&dir, &mut s)?;
        generalists.push((format!("VG_{}", cycle + 1), s));
    }
    Ok(SavedStudents {
        cfg,
        vg1,
        finetuned,
        generalists,
    })
}

/// Evaluates every student of the vision run at `run` and its state teacher on the teacher's
/// splits, as `unidex vision` does at its end (the same episodes, so a finished run's rows come
/// out equal to its `eval.json`'s on the same thread count); `rotations` overrides the teacher
/// config's drop poses per evaluated object. Returns the run's config, the rows and the teacher's
/// folder.
pub fn evaluate_vision_run(
    run: &Path,
    rotations: Option<usize>,
) -> Result<(VisionRunConfig, VisionEval, PathBuf)> {
    let saved = load_students(run)?;
    let teacher_dir = saved.cfg.teacher_dir(run);
    let threads = saved.cfg.threads;
    with_threads(threads, move |par| {
        let SavedStudents {
            cfg,
            mut vg1,
            mut finetuned,
            mut generalists,
        } = saved;
        let mut tdir = RunDir::new(&teacher_dir).load_teacher()?;
        if let Some(r) = rotations {
            tdir.cfg.tasks.eval_rotations = r;
        }
        let mut teacher = tdir.ac.clone();
        let model = load_hand(&tdir.cfg)?;
        let source = teacher_dir.display().to_string();
        let train = tdir.cfg.tasks.build(Split::Train, &source)?;
        let train = tdir.with_features(train, model.clone(), par)?;
        let students = Students {
            student: &mut vg1,
            finetuned: finetuned.as_mut(),
            generalists: generalists
                .iter_mut()
                .map(|(n, s)| (n.clone(), s))
                .collect(),
        };
        let eval = evaluate_students(
            &cfg,
            &mut tdir,
            &mut teacher,
            &train,
            model,
            &source,
            students,
            par,
        )?;
        Ok((cfg, eval, teacher_dir))
    })?
}

/// The student of the finished vision run at `run` with the best training success in its
/// `eval.json` (the earliest of equals: VG_1, then the fine-tuned one, then VG_2, …), with its name
/// and the run's config.
pub fn best_student(run: &Path) -> Result<(String, VisionActor, VisionRunConfig)> {
    let path = run.join("eval.json");
    let bytes = std::fs::read(&path).map_err(|source| TrainError::Io {
        path: path.clone(),
        source,
    })?;
    let eval: VisionEval = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
        path: path.clone(),
        message: format!("not a vision run's evaluation: {e}"),
    })?;
    let SavedStudents {
        cfg,
        vg1,
        finetuned,
        generalists,
    } = load_students(run)?;
    let train = |rows: &[crate::train::SplitResult]| {
        rows.iter()
            .find(|r| r.split == crate::tasks::split_name(Split::Train))
            .map_or(f64::NEG_INFINITY, |r| r.success_rate)
    };
    let mut best = ("VG_1".to_string(), vg1, train(&eval.student));
    let candidates = finetuned
        .map(|s| {
            let rows = eval.finetuned.as_deref().unwrap_or_default();
            ("VG_1 fine-tuned".to_string(), s, train(rows))
        })
        .into_iter()
        .chain(generalists.into_iter().map(|(name, s)| {
            let rows = eval
                .gigsl
                .iter()
                .find(|g| g.name == name)
                .map_or(&[][..], |g| &g.splits[..]);
            let rate = train(rows);
            (name, s, rate)
        }));
    for c in candidates {
        if c.2 > best.2 {
            best = c;
        }
    }
    Ok((best.0, best.1, cfg))
}
