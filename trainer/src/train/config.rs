//! The configuration file of `unidex train`: one TOML file, unknown fields rejected.

use std::path::Path;

use serde::{Deserialize, Serialize};
use unidex_sim::EnvConfig;

use crate::ppo::PpoConfig;
use crate::tasks::TaskSetConfig;
use crate::{Result, TrainError};

/// Length of the PPO run and how often it is checkpointed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// PPO updates (iterations) in the run.
    pub iterations: usize,
    /// Iterations between checkpoints; must be a multiple of the iterations per episode
    /// (`episode_length / rollout_steps`), since checkpoints are taken between episodes.
    pub checkpoint_every: usize,
    /// Complete checkpoints kept (older ones are deleted); at least 1.
    pub keep_checkpoints: usize,
    /// Evaluate on the three splits when the run ends.
    pub evaluate: bool,
    /// Parallel envs used for evaluation (0: same as `ppo.num_envs`).
    pub eval_envs: usize,
    /// Snapshot selection: every `select_every` iterations (and after the last one) the
    /// mean-action policy runs `select_episodes` validation episodes of the training tasks,
    /// and the best of these snapshots (most successes at the last step; the later on ties) is
    /// the run's policy: the final evaluation, `unidex eval`, `export` and the students read it.
    /// In a pipeline, every PPO stage validates so and hands on its best snapshot.
    /// 0 (the default) keeps the newest checkpoint as the policy. See [`super::selection`].
    pub select_every: usize,
    /// Validation episodes per snapshot: the training tasks in turn, each start jittered by
    /// `tasks.eval_start_jitter` from a stream of its own (never the evaluation's starts).
    pub select_episodes: usize,
    /// The first iteration at which a snapshot is validated (validations fall on the multiples
    /// of `select_every` from here on).
    pub select_from: usize,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            iterations: 2500,
            checkpoint_every: 25,
            keep_checkpoints: 3,
            evaluate: true,
            eval_envs: 0,
            select_every: 0,
            select_episodes: 32,
            select_from: 0,
        }
    }
}

/// Everything a training run depends on. Same config + same seed → bit-identical weights (on one CPU
/// feature level, see DESIGN.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Run seed: network init, task draws, action noise, minibatch order.
    #[serde(default)]
    pub seed: u64,
    /// Worker threads (envs and matrix products); 0 uses every core. Results do not depend on it.
    #[serde(default)]
    pub threads: usize,
    /// The grasping environment.
    #[serde(default)]
    pub env: EnvConfig,
    /// The task space.
    #[serde(default)]
    pub tasks: TaskSetConfig,
    /// PPO hyper-parameters (Table 5).
    #[serde(default)]
    pub ppo: PpoConfig,
    /// Run length and checkpoints.
    #[serde(default)]
    pub train: LoopConfig,
    /// The frozen point-cloud encoder giving the observation's geometry feature `z`.
    #[serde(default)]
    pub geometry: super::GeometryConfig,
    /// Optional DAgger warm start from the scripted grasp before PPO (not in the paper; off by default).
    #[serde(default)]
    pub warm_start: super::WarmStartConfig,
    /// The state-based GiGSL pipeline (geometry → clustering → curriculum → GiGSL); when present,
    /// `unidex train` runs it instead of one PPO run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pipeline: Option<crate::pipeline::PipelineConfig>,
}

impl TrainConfig {
    /// Parses and validates a config; errors name `source` and the field.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let cfg: TrainConfig =
            unidex_sim::config_toml::parse_config(text).map_err(|e| TrainError::Config {
                source_name: source.into(),
                field: e.field,
                message: e.message,
            })?;
        cfg.validate(source)?;
        Ok(cfg)
    }

    /// Reads, parses and validates a config file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        Self::from_toml_str(&crate::error::read_text(path)?, &path.display().to_string())
    }

    /// The config as TOML (written into the run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("TrainConfig serialises to TOML")
    }

    /// Parallel envs of an evaluation: `train.eval_envs`, or `ppo.num_envs` when that is 0.
    pub fn eval_envs(&self) -> usize {
        if self.train.eval_envs == 0 {
            self.ppo.num_envs
        } else {
            self.train.eval_envs
        }
    }

    /// Iterations per episode (`episode_length / rollout_steps`).
    pub fn iterations_per_episode(&self) -> usize {
        self.env.episode_length / self.ppo.rollout_steps
    }

    /// Checks every section; errors name the field.
    pub fn validate(&self, source: &str) -> Result<()> {
        let bad = |field: &str, message: String| {
            Err(TrainError::Config {
                source_name: source.into(),
                field: field.into(),
                message,
            })
        };
        self.env.validate(source)?;
        self.ppo.validate(source)?;
        self.tasks.validate(source)?;
        let (len, t) = (self.env.episode_length, self.ppo.rollout_steps);
        let l = &self.train;
        // Synchronised episodes are checkpointed between episodes; desynchronised ones have no
        // such point (the runner's episode state goes into the checkpoint instead).
        let e = if self.ppo.desync_episodes {
            1
        } else {
            if !len.is_multiple_of(t) {
                return bad(
                    "ppo.rollout_steps",
                    format!("must divide env.episode_length ({len}): checkpoints are taken between episodes"),
                );
            }
            len / t
        };
        if l.checkpoint_every == 0 || !l.checkpoint_every.is_multiple_of(e) {
            return bad(
                "train.checkpoint_every",
                format!("must be a positive multiple of {e} iterations (one episode)"),
            );
        }
        if l.iterations == 0 || !l.iterations.is_multiple_of(e) {
            return bad(
                "train.iterations",
                format!("must be a positive multiple of {e} iterations (one episode)"),
            );
        }
        if self.ppo.desync_episodes && self.warm_start.teacher != super::WarmTeacher::None {
            return bad(
                "ppo.desync_episodes",
                "the warm start runs whole synchronised episodes; turn one of them off".into(),
            );
        }
        let g = &self.geometry;
        if g.enabled
            && (g.ae.encoder.last() != Some(&unidex_sim::observation::GEOMETRY_DIM)
                || g.ae.points == 0
                || g.ae.epochs == 0
                || g.ae.batch == 0)
        {
            return bad(
                "geometry.ae",
                format!(
                    "the encoder's last width must be {} (the observation's z slot) and points, epochs, batch positive",
                    unidex_sim::observation::GEOMETRY_DIM
                ),
            );
        }
        let w = &self.warm_start;
        if w.teacher != super::WarmTeacher::None {
            // A pipeline's DAgger-learner stages set their own rounds.
            let e = len / t;
            if w.rounds * e > l.iterations && self.pipeline.is_none() {
                return bad(
                    "warm_start.rounds",
                    format!(
                        "{} rounds are {} iterations, more than train.iterations ({})",
                        w.rounds,
                        w.rounds * e,
                        l.iterations
                    ),
                );
            }
            if !(w.learning_rate > 0.0 && w.learning_rate.is_finite()) || w.epochs == 0 {
                return bad(
                    "warm_start.learning_rate",
                    "expected a positive learning rate and at least one epoch".into(),
                );
            }
            if !(w.ppo_std > 0.0 && w.ppo_std.is_finite()) {
                return bad(
                    "warm_start.ppo_std",
                    "expected a positive standard deviation".into(),
                );
            }
        }
        if l.keep_checkpoints == 0 {
            return bad("train.keep_checkpoints", "expected at least 1".into());
        }
        if l.select_every > 0 {
            if l.select_episodes == 0 {
                return bad(
                    "train.select_episodes",
                    "expected at least 1 validation episode per snapshot".into(),
                );
            }
            // In a pipeline every PPO stage validates (`pipeline.level_validation_target`), each
            // over its own iterations.
            if self.pipeline.is_none() && l.select_from > l.iterations {
                return bad(
                    "train.select_from",
                    format!(
                        "{} is past train.iterations ({}): only the last policy would be validated",
                        l.select_from, l.iterations
                    ),
                );
            }
        }
        if let Some(p) = &self.pipeline {
            p.validate(self, source)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_and_wrong_fields_name_the_field() {
        let e = TrainConfig::from_toml_str("[ppo]\nlearning_rat = 0.1\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("learning_rat"), "{e}");
        let e = TrainConfig::from_toml_str("[ppo]\nepochs = \"five\"\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("five") || e.contains("epochs"), "{e}");
        let e = TrainConfig::from_toml_str("[ppo]\nrollout_steps = 7\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("ppo.rollout_steps"), "{e}");
        let e = TrainConfig::from_toml_str("[tasks]\ncategories = [\"boxx\"]\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tasks.categories") && e.contains("boxx"), "{e}");
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let cfg = TrainConfig::from_toml_str("", "empty").unwrap();
        let again = TrainConfig::from_toml_str(&cfg.to_toml(), "again").unwrap();
        assert_eq!(cfg, again);
        assert_eq!(cfg.ppo.desired_kl, 0.016);
        // The PPO options of the released code, at the defaults of the measured runs.
        let p = &cfg.ppo;
        assert!(p.clip_value && p.normalize_observations && !p.desync_episodes);
        assert_eq!((p.value_coef, p.lr_min, p.lr_max), (1.0, 1e-6, 1e-2));
        assert_eq!(
            cfg.env.reward.kind,
            unidex_sim::config::RewardKind::Released
        );
    }
}
