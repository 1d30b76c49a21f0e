//! The `[pipeline]` section of a training config: the state-based GiGSL pipeline (UniDexGrasp++
//! Algorithm 3, lines 1–11) and the switches of its ablations (Tables 6, 8, 9).

use serde::{Deserialize, Serialize};

use crate::distill::DistillLabels;
use crate::train::{TrainConfig, WarmTeacher};
use crate::{Result, TrainError};

/// How the task space is split among the specialists.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClusterChoice {
    /// GeoClustering: K-Means on the geometry features `z` (sec. 4.3, Algorithm 1).
    Geo,
    /// Each task to a cluster drawn by a seeded hash of its `z` (Table 9, "Random").
    Random,
    /// The training categories divided evenly into `N_clu` groups (Table 9, "Category Label").
    Category,
}

/// The curriculum that trains the first generalist `SG_1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CurriculumChoice {
    /// One PPO stage on every training task (Table 6, "No Curriculum").
    None,
    /// UniDexGrasp's object curriculum: one object → similar objects → its category → all
    /// (Table 6, "OCL").
    Ocl,
    /// GeoCurriculum (sec. 4.4, Algorithm 2).
    Geo,
}

/// What trains the curriculum levels and the specialists.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Learner {
    /// PPO (Table 5), as in the paper.
    Ppo,
    /// DAgger from the privileged scripted grasp with the critic term of eq. 1, with the
    /// hyper-parameters of the `[warm_start]` section (whose `teacher` must be `"scripted"`; its
    /// `rounds` is not used: a stage runs `iterations / iterations-per-episode` rounds). Not in the
    /// paper: PPO from scratch did not grasp on this CPU (docs/results.md).
    Dagger,
}

/// The state-based pipeline: geometry → clustering → curriculum (→ `SG_1`) → GiGSL cycles of
/// specialist fine-tuning and DAgger distillation (→ `SG_2`, `SG_3`, …). Every field is optional.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    /// How specialists' clusters are made: `"geo"`, `"random"` or `"category"`. Default `"geo"`.
    pub cluster: ClusterChoice,
    /// `N_clu`, the number of clusters and so of specialists per GiGSL iteration. Default 20, the
    /// best value of Table 8.
    pub n_clusters: usize,
    /// The curriculum of `SG_1`: `"geo"`, `"ocl"` or `"none"`. Default `"geo"`.
    pub curriculum: CurriculumChoice,
    /// GeoCurriculum level sizes before the last level (which is every training task): strictly
    /// increasing from 1. Default `[1, 300, 900]` (appendix A.1: 1 → 300 → 900 → N_train).
    pub curriculum_sizes: Vec<usize>,
    /// OCL: objects of the first object's category in its second level. Default 5.
    pub ocl_similar: usize,
    /// Most PPO iterations of one curriculum level. Default 2,500.
    pub level_iterations: usize,
    /// Most PPO iterations of the first level (0: `level_iterations`). The first level learns one
    /// task from a fresh network, an exploration problem whose time to the first lift varies by
    /// seed (0.31 M to 1.31 M env steps over 14 seeds of the one-task recipe); the later levels
    /// start from a policy that lifts. Not in the paper. Default 0.
    pub first_level_iterations: usize,
    /// Iterations a level runs before its saturation rule may stop it. Default 500.
    pub level_min_iterations: usize,
    /// Iterations per success window of a level's saturation rule (a multiple of the iterations
    /// per episode). Default 50.
    pub level_window: usize,
    /// A level ends when the training success of its last window improves on the window before
    /// by less than this (success as a fraction). Default 0.005 (Table 5's saturation threshold);
    /// a negative value never stops a level early.
    pub level_saturation: f64,
    /// A level's saturation rule stops it only once its last window's training success is at
    /// least this (a fraction): a PPO level that has not lifted yet is flat at 0%, not saturated.
    /// Not in the paper. Default 0 (any success).
    pub level_success_floor: f64,
    /// A level (and a specialist) also ends at the first validation of snapshot selection
    /// (`train.select_every`: the mean-action policy on jittered starts of the stage's own tasks)
    /// whose success is at least this (a fraction; 0: off). With selection on, every PPO stage
    /// hands on its best validated snapshot, not its last one: the next level starts from it and
    /// `SG_1` is the last level's. The stochastic training success the saturation rule reads runs
    /// well behind the mean action on one task (the one-task recipe's seed 13: 68% against 85%),
    /// so a level that has learned can still be far from its floor. Not in the paper. Needs
    /// `train.select_every > 0`. Default 0.
    pub level_validation_target: f64,
    /// Each curriculum level after the first continues the previous level's Adam (its moments,
    /// step count and KL-adapted learning rate) instead of a fresh one at `ppo.learning_rate`. A
    /// fresh Adam's first steps move every weight by about the learning rate, which took the
    /// first update's KL to 8.2 at a level start of `ppo-box.toml` (the target is 0.016). Not in
    /// the paper. PPO learner only (DAgger levels set their own learning rate). Default false (a
    /// fresh Adam per level, as before).
    pub level_carry_optimizer: bool,
    /// What trains the curriculum levels and the specialists: `"ppo"` (the paper) or `"dagger"`
    /// (from the scripted grasp, with `[warm_start]`'s settings). The distillations into the
    /// generalist are eq. 1 DAgger from the specialists either way. Default `"ppo"`.
    pub learner: Learner,
    /// GiGSL iterations at most: each clones the generalist into specialists, fine-tunes them and
    /// distils them into the next generalist. 0 disables GiGSL (`SG_1` is the policy); 1 is the
    /// one-cycle GSL baseline. Default 5.
    pub gigsl_iterations: usize,
    /// GiGSL stops when the train-split success of `SG_{i+1}` improves on `SG_i`'s by less than
    /// this. Default 0.005 (Table 5); a negative value always runs `gigsl_iterations`.
    pub gigsl_saturation: f64,
    /// PPO iterations of every specialist. Default 1,000.
    pub specialist_iterations: usize,
    /// DAgger iterations of every distillation. Default 2,000.
    pub distill_iterations: usize,
    /// Rollout steps per DAgger iteration. Default 1 (Table 5).
    pub dagger_rollout_steps: usize,
    /// Samples the DAgger buffer keeps (first in, first out). Default 2,000 (Table 5).
    pub dagger_buffer: usize,
    /// Passes over the DAgger buffer per iteration, each in `ppo.minibatches` minibatches.
    /// Default 5 (Table 5's learning epochs).
    pub distill_epochs: usize,
    /// Minibatches of each of those passes; 0 (the default) uses `ppo.minibatches`. A PPO learner's
    /// minibatches (Table 5: 4 per 1,024-sample rollout) would make a 100,000-sample buffer's
    /// minibatches 25,000 samples wide, a handful of Adam steps per DAgger iteration.
    pub distill_minibatches: usize,
    /// The distillations' action labels: `"clamped"`, the specialist's mean clipped to the action
    /// box as the env executes it, or `"raw"`, its actor's mean as it is (past ±1 where it
    /// saturates; see [`DistillLabels`]). Default `"clamped"`, which a written config leaves out,
    /// so the identity of runs started before this field existed is unchanged.
    #[serde(skip_serializing_if = "DistillLabels::is_clamped")]
    pub distill_labels: DistillLabels,
    /// DAgger iterations between distillation checkpoints (a multiple of `env.episode_length /
    /// dagger_rollout_steps`, since checkpoints are taken between episodes). Default 200.
    pub distill_checkpoint_every: usize,
    /// Specialist stages run at once by this process (0: one per worker thread, at most
    /// `n_clusters`); the `threads` are shared among them. Results do not depend on it, and it
    /// may change when a run is resumed.
    pub workers: usize,
    /// `[pipeline.vision]`: the vision student of the run's final state generalist and vision
    /// GiGSL, as stages after the state ones (vision_config.rs). Default: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vision: Option<super::vision_config::VisionStagesConfig>,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            cluster: ClusterChoice::Geo,
            n_clusters: 20,
            curriculum: CurriculumChoice::Geo,
            curriculum_sizes: vec![1, 300, 900],
            ocl_similar: 5,
            level_iterations: 2500,
            first_level_iterations: 0,
            level_min_iterations: 500,
            level_window: 50,
            level_saturation: crate::curriculum::SATURATION_THRESHOLD,
            level_success_floor: 0.0,
            level_validation_target: 0.0,
            level_carry_optimizer: false,
            learner: Learner::Ppo,
            gigsl_iterations: 5,
            gigsl_saturation: crate::curriculum::SATURATION_THRESHOLD,
            specialist_iterations: 1000,
            distill_iterations: 2000,
            dagger_rollout_steps: 1,
            dagger_buffer: 2000,
            distill_epochs: 5,
            distill_minibatches: 0,
            distill_labels: DistillLabels::Clamped,
            distill_checkpoint_every: 200,
            workers: 0,
            vision: None,
        }
    }
}

impl PipelineConfig {
    /// Checks the section against the rest of `cfg`; errors name `source` and the field.
    pub fn validate(&self, cfg: &TrainConfig, source: &str) -> Result<()> {
        if let Some(v) = &self.vision {
            v.validate(source)?;
        }
        let bad = |field: &str, message: String| {
            Err(TrainError::Config {
                source_name: source.into(),
                field: format!("pipeline.{field}"),
                message,
            })
        };
        if !cfg.geometry.enabled {
            return Err(TrainError::Config {
                source_name: source.into(),
                field: "geometry.enabled".into(),
                message: "a [pipeline] needs the geometry stage (`enabled = true`): z is in every \
                          observation and is the clustering feature"
                    .into(),
            });
        }
        match self.learner {
            Learner::Ppo if cfg.warm_start.enabled() => {
                return Err(TrainError::Config {
                    source_name: source.into(),
                    field: "warm_start".into(),
                    message: "the warm start belongs to a single PPO run; a [pipeline] with \
                              learner = \"ppo\" does not use it"
                        .into(),
                });
            }
            Learner::Dagger if cfg.warm_start.teacher != WarmTeacher::Scripted => {
                return bad(
                    "learner",
                    "\"dagger\" needs the teacher and settings of [warm_start] \
                     (teacher = \"scripted\")"
                        .into(),
                );
            }
            _ => {}
        }
        if self.n_clusters == 0 {
            return bad("n_clusters", "expected at least 1 cluster".into());
        }
        let s = &self.curriculum_sizes;
        if self.curriculum == CurriculumChoice::Geo
            && (s.first() != Some(&1) || s.windows(2).any(|w| w[1] <= w[0]))
        {
            return bad(
                "curriculum_sizes",
                format!("{s:?} must start at 1 and increase strictly"),
            );
        }
        if self.ocl_similar == 0 {
            return bad("ocl_similar", "expected at least 1 object".into());
        }
        let e = cfg.iterations_per_episode();
        let episodes = |field: &str, v: usize| {
            if v == 0 || !v.is_multiple_of(e) {
                bad(
                    field,
                    format!("{v} must be a positive multiple of {e} iterations (one episode)"),
                )
            } else {
                Ok(())
            }
        };
        episodes("level_iterations", self.level_iterations)?;
        if self.first_level_iterations > 0 {
            episodes("first_level_iterations", self.first_level_iterations)?;
        }
        episodes("level_window", self.level_window)?;
        episodes("specialist_iterations", self.specialist_iterations)?;
        for (field, v) in [
            ("level_saturation", self.level_saturation),
            ("gigsl_saturation", self.gigsl_saturation),
        ] {
            if !v.is_finite() {
                return bad(field, format!("{v} is not a finite number"));
            }
        }
        for (field, v) in [
            ("level_success_floor", self.level_success_floor),
            ("level_validation_target", self.level_validation_target),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, format!("{v} must be a success fraction in [0, 1]"));
            }
        }
        if self.level_validation_target > 0.0 && cfg.train.select_every == 0 {
            return bad(
                "level_validation_target",
                "needs the validation of snapshot selection: set train.select_every > 0".into(),
            );
        }
        let (len, t) = (cfg.env.episode_length, self.dagger_rollout_steps);
        if t == 0 || !len.is_multiple_of(t) {
            return bad(
                "dagger_rollout_steps",
                format!("{t} must divide env.episode_length ({len})"),
            );
        }
        let batch = cfg.ppo.num_envs.checked_mul(t);
        if !batch
            .is_some_and(|b| b <= crate::ppo::MAX_BATCH && b.is_multiple_of(cfg.ppo.minibatches))
        {
            return bad(
                "dagger_rollout_steps",
                format!(
                    "ppo.minibatches must divide ppo.num_envs × dagger_rollout_steps, at most {} samples",
                    crate::ppo::MAX_BATCH
                ),
            );
        }
        if self.distill_minibatches > 0
            && !batch.is_some_and(|b| b.is_multiple_of(self.distill_minibatches))
        {
            return bad(
                "distill_minibatches",
                format!(
                    "{} must divide ppo.num_envs × dagger_rollout_steps ({})",
                    self.distill_minibatches,
                    batch.unwrap_or(0)
                ),
            );
        }
        let d = len / t;
        for (field, v) in [
            ("distill_iterations", self.distill_iterations),
            ("distill_checkpoint_every", self.distill_checkpoint_every),
        ] {
            if v == 0 || !v.is_multiple_of(d) {
                return bad(
                    field,
                    format!(
                        "{v} must be a positive multiple of {d} DAgger iterations (one episode)"
                    ),
                );
            }
        }
        if self.dagger_buffer == 0 || self.distill_epochs == 0 {
            return bad(
                "dagger_buffer",
                "dagger_buffer and distill_epochs must be positive".into(),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "[env]\nepisode_length = 16\n[ppo]\nrollout_steps = 8\nnum_envs = 4\nminibatches = 2\n\
                        [train]\ncheckpoint_every = 2\niterations = 2\n[geometry]\nenabled = true\n";

    /// Stage budgets that fit BASE's 16-step episodes.
    const SIZES: &str = "level_iterations = 100\nlevel_window = 10\nspecialist_iterations = 10\n\
                         distill_iterations = 32\ndistill_checkpoint_every = 16\n";

    fn parse(pipeline: &str) -> Result<TrainConfig> {
        TrainConfig::from_toml_str(&format!("{BASE}[pipeline]\n{pipeline}"), "p.toml")
    }

    fn err(pipeline: &str) -> String {
        parse(pipeline).unwrap_err().to_string()
    }

    #[test]
    fn bad_pipeline_fields_are_errors_naming_the_file_and_field() {
        let e = err("n_cluster = 3\n");
        assert!(e.contains("p.toml") && e.contains("n_cluster"), "{e}");
        let e = err("cluster = \"kmeans\"\n");
        assert!(e.contains("p.toml") && e.contains("kmeans"), "{e}");
        let e = err("curriculum = \"geo\"\ncurriculum_sizes = [2, 5]\n");
        assert!(e.contains("pipeline.curriculum_sizes"), "{e}");
        let e = err("n_clusters = 0\n");
        assert!(e.contains("pipeline.n_clusters"), "{e}");
        let e = err("level_iterations = 3\n");
        assert!(
            e.contains("pipeline.level_iterations") && e.contains("2 iterations"),
            "{e}"
        );
        let e = err("level_success_floor = 1.5\n");
        assert!(
            e.contains("p.toml") && e.contains("pipeline.level_success_floor"),
            "{e}"
        );
        let e = err("level_validation_target = 0.8\n");
        assert!(
            e.contains("pipeline.level_validation_target") && e.contains("train.select_every"),
            "{e}"
        );
        let e = err("dagger_rollout_steps = 5\n");
        assert!(e.contains("pipeline.dagger_rollout_steps"), "{e}");
        let e = err("dagger_rollout_steps = 2\ndistill_iterations = 12\n");
        assert!(e.contains("pipeline.distill_iterations"), "{e}");
        let e = err(&format!("{SIZES}distill_minibatches = 3\n"));
        assert!(
            e.contains("pipeline.distill_minibatches") && e.contains("(4)"),
            "{e}"
        );
        assert!(parse(&format!("{SIZES}distill_minibatches = 4\n")).is_ok());
        let e = TrainConfig::from_toml_str(
            &format!(
                "{}[pipeline]\n",
                BASE.replace("enabled = true", "enabled = false")
            ),
            "p.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("geometry.enabled"), "{e}");
        let e = TrainConfig::from_toml_str(
            &format!("{BASE}[warm_start]\nteacher = \"scripted\"\nrounds = 1\n[pipeline]\n"),
            "p.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("field `warm_start`"), "{e}");
        // The DAgger learner takes the warm start's teacher and settings, so it needs them.
        let e = err("learner = \"dagger\"\n");
        assert!(
            e.contains("pipeline.learner") && e.contains("teacher = \"scripted\""),
            "{e}"
        );
        let ok = TrainConfig::from_toml_str(
            &format!("{BASE}[warm_start]\nteacher = \"scripted\"\n[pipeline]\nlearner = \"dagger\"\n{SIZES}"),
            "p.toml",
        );
        assert!(ok.is_ok(), "{:?}", ok.err());
    }

    #[test]
    fn an_empty_section_takes_the_paper_defaults_and_round_trips() {
        let cfg = parse("level_iterations = 100\nlevel_window = 10\nspecialist_iterations = 10\ndistill_iterations = 32\ndistill_checkpoint_every = 16\n").unwrap();
        let p = cfg.pipeline.as_ref().unwrap();
        assert_eq!(p.n_clusters, 20);
        assert_eq!(p.curriculum_sizes, vec![1, 300, 900]);
        assert_eq!((p.dagger_buffer, p.dagger_rollout_steps), (2000, 1));
        assert_eq!(p.gigsl_saturation, 0.005);
        let again = TrainConfig::from_toml_str(&cfg.to_toml(), "again").unwrap();
        assert_eq!(again, cfg);
        // No [pipeline]: none is written back either.
        let plain = TrainConfig::from_toml_str("", "plain").unwrap();
        assert!(plain.pipeline.is_none() && !plain.to_toml().contains("[pipeline]"));
    }

    #[test]
    fn distill_labels_are_written_only_when_raw() {
        let clamped = parse(SIZES).unwrap();
        let p = clamped.pipeline.as_ref().unwrap();
        assert_eq!(p.distill_labels, DistillLabels::Clamped);
        // A run started before the field existed keeps its config identity.
        assert!(!clamped.to_toml().contains("distill_labels"));
        let raw = parse(&format!("{SIZES}distill_labels = \"raw\"\n")).unwrap();
        assert_eq!(
            raw.pipeline.as_ref().unwrap().distill_labels,
            DistillLabels::Raw
        );
        let text = raw.to_toml();
        assert!(text.contains("distill_labels = \"raw\""), "{text}");
        assert_eq!(TrainConfig::from_toml_str(&text, "again").unwrap(), raw);
        let e = err(&format!("{SIZES}distill_labels = \"clipped\"\n"));
        assert!(e.contains("p.toml") && e.contains("clipped"), "{e}");
    }
}
