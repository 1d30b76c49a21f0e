//! `unidex vision`: distil a trained state policy into the vision student by cross-modal DAgger,
//! then evaluate both on the teacher's splits (the layout of Table 1, vision beside state).
//!
//! Run folder:
//!
//! ```text
//! R/config.toml          the vision run's config
//! R/metrics.jsonl        one line per update: loss, episodes ended, the student's success
//! R/student.safetensors  the final student (weights, Adam state, config)
//! R/student_norm.json    its running normaliser of R_t
//! R/critic.safetensors   its critic head (eq. 1's value term; absent with dagger.value_coef = 0)
//! R/learning_curve.png   the action loss and the student's training success against env steps
//! R/gigsl/               with `[gigsl] cycles > 0`: vision GiGSL's specialists and generalists
//!                        (gigsl.rs)
//! R/finetune/            with `[finetune] iterations > 0`: the student after PPO with the backbone
//!                        frozen (student.safetensors, critic.safetensors, metrics.jsonl)
//! R/eval.json, eval.md   the student's and the teacher's rows per split
//! R/checkpoints/update-NNNNNN/   every `checkpoint_every` updates (checkpoint.rs)
//! ```
//!
//! Resumable: run again with the same config and `--out`, a killed run continues from its newest
//! checkpoint (student, Adam, normaliser, DAgger buffer, mid-episode envs, RNG position) and ends
//! bit-identical to an uninterrupted run on the same thread count.

use std::path::{Path, PathBuf};

use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::objects::Split;
use unidex_sim::vision::VisionConfig;

use super::checkpoint::VisionProgress;
use super::critic::VisionCritic;
use super::dagger::{VisionDagger, VisionDaggerConfig, VisionTeacher};
use super::distill_loop::{run_updates, save_student};
use super::evaluate::{
    evaluate_students, student_actions, vision_eval_markdown, Students, VisionEval,
};
use super::finetune::{finetune_vision, VisionFinetuneConfig};
use super::gigsl::{load_piece, save_piece, teacher_assignment, vision_gigsl, VisionGigslConfig};
use super::student::{VisionActor, VisionStudentConfig};
use crate::runner::EnvRunner;
use crate::train::run_dir::write_atomic;
use crate::train::{load_hand, with_threads, Progress, RunDir};
use crate::{Result, TrainError};

/// A vision distillation run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionRunConfig {
    /// The state teacher: a run folder of `unidex train` (its tasks and env are this run's).
    /// Exactly one of `teacher` and `teacher_config`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teacher: Option<PathBuf>,
    /// A `unidex train` config (relative to the working directory) whose run, in `R/teacher`, is
    /// the teacher: `unidex train` / `unidex vision` on this config train it there first (or
    /// resume it), so the vision config is a whole job on its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teacher_config: Option<PathBuf>,
    /// Seed of the student's initialisation and the run's draws. Default 1.
    #[serde(default = "one")]
    pub seed: u64,
    /// Worker threads. Default 2.
    #[serde(default = "two")]
    pub threads: usize,
    /// Envs stepped per update. Default 64.
    #[serde(default = "sixty_four")]
    pub num_envs: usize,
    /// DAgger updates. Default 2,000.
    #[serde(default = "two_thousand")]
    pub updates: usize,
    /// Updates between checkpoints (a killed run resumes from the newest). Default 100.
    #[serde(default = "hundred")]
    pub checkpoint_every: usize,
    /// The student's shapes.
    #[serde(default)]
    pub student: VisionStudentConfig,
    /// The DAgger loop.
    #[serde(default)]
    pub dagger: VisionDaggerConfig,
    /// The renderer of P_t (cameras, crop, optional noise and dropout).
    #[serde(default)]
    pub render: VisionConfig,
    /// A second evaluation of the student with this depth noise and dropout in place of the
    /// render's (e.g. `{ depth_sigma = 0.005, dropout = 0.1 }` for a student trained on clean
    /// clouds, or `{}` for the clean clouds of a student trained with noise): `student_noise` in
    /// `eval.json`. Default unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_noise: Option<unidex_sim::vision::NoiseConfig>,
    /// PPO fine-tuning of the distilled student with the backbone frozen (appendix B.2), on the
    /// teacher's training tasks; evaluated as the `finetuned` rows. Default: none.
    #[serde(default, skip_serializing_if = "no_finetune")]
    pub finetune: VisionFinetuneConfig,
    /// Vision GiGSL from the distilled student on the teacher pipeline's GeoClusters (gigsl.rs);
    /// every cycle's generalist is evaluated (the `gigsl` rows). Default: no cycle.
    #[serde(default, skip_serializing_if = "no_gigsl")]
    pub gigsl: VisionGigslConfig,
}

/// The defaults of every field, no teacher (a config must name one).
impl Default for VisionRunConfig {
    fn default() -> Self {
        VisionRunConfig {
            teacher: None,
            teacher_config: None,
            seed: one(),
            threads: two(),
            num_envs: sixty_four(),
            updates: two_thousand(),
            checkpoint_every: hundred(),
            student: VisionStudentConfig::default(),
            dagger: VisionDaggerConfig::default(),
            render: VisionConfig::default(),
            eval_noise: None,
            finetune: VisionFinetuneConfig::default(),
            gigsl: VisionGigslConfig::default(),
        }
    }
}

fn no_gigsl(g: &VisionGigslConfig) -> bool {
    *g == VisionGigslConfig::default()
}

fn no_finetune(f: &VisionFinetuneConfig) -> bool {
    *f == VisionFinetuneConfig::default()
}

fn one() -> u64 {
    1
}
fn two() -> usize {
    2
}
fn sixty_four() -> usize {
    64
}
fn two_thousand() -> usize {
    2000
}
fn hundred() -> usize {
    100
}

impl VisionRunConfig {
    /// Parses `text` (named `source` in errors) and checks the counts.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let cfg: VisionRunConfig =
            unidex_sim::config_toml::parse_config(text).map_err(|e| TrainError::Config {
                source_name: source.into(),
                field: e.field,
                message: e.message,
            })?;
        if cfg.teacher.is_some() == cfg.teacher_config.is_some() {
            return Err(TrainError::Config {
                source_name: source.into(),
                field: "teacher".into(),
                message: "expected exactly one of teacher (a run folder) and teacher_config (a \
                          config to train the teacher from)"
                    .into(),
            });
        }
        cfg.check(source, "")?;
        Ok(cfg)
    }

    /// Checks the counts and ranges of every section; a refused field is named with `prefix`
    /// before it (e.g. `pipeline.vision.`).
    pub(crate) fn check(&self, source: &str, prefix: &str) -> Result<()> {
        let cfg = self;
        let bad = |field: &str, message: &str| {
            Err(TrainError::Config {
                source_name: source.into(),
                field: format!("{prefix}{field}"),
                message: message.into(),
            })
        };
        if cfg.num_envs == 0 || cfg.threads == 0 {
            return bad("num_envs", "expected num_envs >= 1 and threads >= 1");
        }
        if cfg.checkpoint_every == 0 {
            return bad("checkpoint_every", "expected checkpoint_every >= 1");
        }
        if cfg.dagger.rollout_steps == 0 || cfg.dagger.epochs == 0 || cfg.dagger.minibatch == 0 {
            return bad(
                "dagger.rollout_steps",
                "expected rollout_steps, epochs and minibatch >= 1",
            );
        }
        if !(0.0..=1.0).contains(&cfg.dagger.beta) {
            return bad("dagger.beta", "expected a probability in [0, 1]");
        }
        if !(cfg.dagger.action_noise >= 0.0 && cfg.dagger.action_noise.is_finite()) {
            return bad("dagger.action_noise", "expected a finite σ >= 0");
        }
        let d = &cfg.dagger;
        if !(d.value_coef >= 0.0 && d.value_coef.is_finite()) {
            return bad(
                "dagger.value_coef",
                "expected a finite weight >= 0 (0: no critic)",
            );
        }
        if d.gae_horizon == 0 {
            return bad("dagger.gae_horizon", "expected a window of >= 1 env steps");
        }
        if !(d.gamma > 0.0 && d.gamma <= 1.0 && (0.0..=1.0).contains(&d.gae_lambda)) {
            return bad(
                "dagger.gamma",
                "expected 0 < gamma <= 1 and 0 <= gae_lambda <= 1",
            );
        }
        cfg.finetune
            .ppo
            .validate(&format!("{source} ([{prefix}finetune])"))?;
        let g = &cfg.gigsl;
        g.specialist
            .ppo
            .validate(&format!("{source} ([{prefix}gigsl.specialist])"))?;
        if g.cycles > 0 && (g.distill_updates == 0 || g.specialist.iterations == 0) {
            return bad(
                "gigsl.distill_updates",
                "expected distill_updates >= 1 and specialist.iterations >= 1 with cycles > 0",
            );
        }
        if g.cycles > 0 && cfg.dagger.beta != 0.0 {
            return bad(
                "dagger.beta",
                "expected 0 with [gigsl] (the specialists label after the step: the student acts)",
            );
        }
        if let Some(n) = cfg.eval_noise {
            if !(n.depth_sigma >= 0.0
                && n.depth_sigma.is_finite()
                && (0.0..1.0).contains(&n.dropout))
            {
                return bad(
                    "eval_noise",
                    "expected depth_sigma >= 0 (m) and 0 <= dropout < 1",
                );
            }
        }
        Ok(())
    }

    /// The teacher's run folder for a run in `out`: `teacher`, or `out/teacher` with
    /// `teacher_config`.
    pub fn teacher_dir(&self, out: &Path) -> PathBuf {
        self.teacher.clone().unwrap_or_else(|| out.join("teacher"))
    }

    /// Reads and parses a config file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        Self::from_toml_str(&crate::error::read_text(path)?, &path.display().to_string())
    }
}

/// Runs `cfg` into `out` (a new folder): DAgger from the teacher, the final student saved, both
/// evaluated on the teacher run's splits.
pub fn train_vision(
    cfg: &VisionRunConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<VisionEval> {
    let cfg = cfg.clone();
    with_threads(cfg.threads, move |par| {
        train_inner(&cfg, out, progress, par)
    })?
}

fn train_inner(
    cfg: &VisionRunConfig,
    out: &Path,
    progress: &mut dyn Progress,
    par: Par,
) -> Result<VisionEval> {
    // A geometry-aware teacher reads z from its observation: every task set below gets its z
    // (the student never sees it: `VisionInput` holds R_t and P_t only).
    let teacher_dir = cfg.teacher_dir(out);
    let mut tdir = RunDir::new(&teacher_dir).load_teacher()?;
    let tcfg = tdir.cfg.clone();
    let mut teacher = tdir.ac.clone();
    std::fs::create_dir_all(out).map_err(|source| TrainError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let text = toml::to_string(cfg).expect("vision config serialises");
    let cfg_path = out.join("config.toml");
    if cfg_path.exists() {
        let old = std::fs::read_to_string(&cfg_path).map_err(|source| TrainError::Io {
            path: cfg_path.clone(),
            source,
        })?;
        if old != text {
            return Err(TrainError::RunDir {
                path: out.to_path_buf(),
                message: "holds a vision run of another config (config.toml differs); use a new \
                          --out"
                    .into(),
            });
        }
    }
    write_atomic(&cfg_path, text.as_bytes())?;
    let model = load_hand(&tcfg)?;
    let source = teacher_dir.display().to_string();
    let train_set =
        tdir.with_features(tcfg.tasks.build(Split::Train, &source)?, model.clone(), par)?;
    // Vision GiGSL splits the tasks by the teacher pipeline's GeoClusters: checked before training.
    let assignment = if cfg.gigsl.cycles > 0 {
        teacher_assignment(&teacher_dir, train_set.tasks.len())?
    } else {
        Vec::new()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut student = VisionActor::new(&cfg.student, &mut rng)?;
    let mut runner = EnvRunner::new(cfg.num_envs, &tcfg.env, model.clone());
    let critic = (cfg.dagger.value_coef > 0.0).then(|| {
        VisionCritic::new(
            cfg.student.backbone.feature_dim,
            &cfg.student.critic_hidden,
            cfg.seed,
        )
    });
    let mut dagger =
        VisionDagger::new(cfg.dagger.clone(), cfg.render.clone(), cfg.num_envs, critic);
    let mut at = VisionProgress {
        student: &mut student,
        dagger: &mut dagger,
        runner: &mut runner,
        rng: &mut rng,
    };
    let metrics = run_updates(
        cfg,
        cfg.updates,
        out,
        &mut at,
        &mut VisionTeacher::State(&mut teacher),
        &train_set,
        progress,
        par,
        &|_| false,
    )?
    .expect("no stop point");
    save_student(out, &student, &dagger, cfg)?;
    // The critic the fine-tunings start from: the distillation's (eq. 1's value term), or a fresh
    // head when the run trained none.
    let distilled_critic = || match &dagger.critic {
        Some((c, _)) => c.clone(),
        None => VisionCritic::new(
            cfg.student.backbone.feature_dim,
            &cfg.student.critic_hidden,
            cfg.seed,
        ),
    };
    let mut finetuned = if cfg.finetune.iterations > 0 {
        progress.message("fine-tuning the student by PPO with the backbone frozen");
        let mut ft = student.clone();
        let mut critic = distilled_critic();
        let dir = out.join("finetune");
        if !load_piece(&dir, &mut ft, &mut critic, &mut rng)? {
            let mut r = EnvRunner::new(cfg.finetune.ppo.num_envs, &tcfg.env, model.clone());
            let lines = finetune_vision(
                &mut ft,
                &mut critic,
                &cfg.finetune,
                &mut r,
                &train_set,
                &cfg.render,
                &mut rng,
                par,
                progress,
            )?;
            save_piece(&dir, &ft, &critic, &lines, &rng, cfg)?;
        }
        Some(ft)
    } else {
        None
    };
    let mut generalists = if cfg.gigsl.cycles > 0 {
        let critic = distilled_critic();
        let set = tcfg.tasks.eval_set(Split::Train, &train_set, &source)?;
        let set = tdir.with_features(set, model.clone(), par)?;
        let n = tcfg.eval_envs();
        let render = &cfg.render;
        let mut on_train = |s: &mut VisionActor| -> Result<f64> {
            let mut r = EnvRunner::new(n.min(set.tasks.len()), &tcfg.env, model.clone());
            let st = r.evaluate_with(&set, &mut |envs, obs, _, actions| {
                student_actions(s, render, envs, obs, actions, par);
                Ok(())
            })?;
            Ok(st.success_rate())
        };
        let vg1 = on_train(&mut student.clone())?;
        vision_gigsl(
            &student,
            &critic,
            vg1,
            cfg,
            &tcfg.env,
            model.clone(),
            &train_set,
            &assignment,
            out,
            &mut rng,
            par,
            progress,
            &mut on_train,
        )?
    } else {
        Vec::new()
    };
    let lines: Vec<serde_json::Value> = metrics
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    crate::plot::distillation_curve(&out.join("learning_curve.png"), "vision student", &lines)?;
    progress.message("evaluating the vision student and its teacher");
    let students = Students {
        student: &mut student,
        finetuned: finetuned.as_mut(),
        generalists: generalists
            .iter_mut()
            .map(|g| (g.name.clone(), &mut g.student))
            .collect(),
    };
    let eval = evaluate_students(
        cfg,
        &mut tdir,
        &mut teacher,
        &train_set,
        model.clone(),
        &source,
        students,
        par,
    )?;
    let json = serde_json::to_vec_pretty(&eval).expect("eval serialises");
    write_atomic(&out.join("eval.json"), &json)?;
    let md = vision_eval_markdown(&eval, cfg, &teacher_dir);
    write_atomic(&out.join("eval.md"), md.as_bytes())?;
    Ok(eval)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every refused value of the DAgger section names its field and the file.
    #[test]
    fn bad_dagger_settings_name_the_field() {
        for (line, field) in [
            ("beta = 1.5", "dagger.beta"),
            ("action_noise = -0.1", "dagger.action_noise"),
            ("value_coef = -1.0", "dagger.value_coef"),
            ("gae_horizon = 0", "dagger.gae_horizon"),
            ("gamma = 0.0", "dagger.gamma"),
            ("gae_lambda = 1.5", "dagger.gamma"),
            ("epochs = 0", "dagger.rollout_steps"),
        ] {
            let text = format!("teacher = \"runs/t\"\n[dagger]\n{line}\n");
            let err = VisionRunConfig::from_toml_str(&text, "v.toml")
                .err()
                .unwrap_or_else(|| panic!("{line} accepted"))
                .to_string();
            assert!(
                err.contains(field) && err.contains("v.toml"),
                "{line}: {err}"
            );
        }
        for text in [
            "seed = 1\n",
            "teacher = \"a\"\nteacher_config = \"b.toml\"\n",
        ] {
            let err = VisionRunConfig::from_toml_str(text, "v.toml")
                .err()
                .unwrap()
                .to_string();
            assert!(
                err.contains("teacher_config") && err.contains("v.toml"),
                "{err}"
            );
        }
        let ok = "teacher = \"runs/t\"\n[dagger]\nvalue_coef = 0.0\ngae_horizon = 1\n";
        assert!(VisionRunConfig::from_toml_str(ok, "v.toml").is_ok());
    }
}
