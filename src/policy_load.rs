//! The policy a rollout-like command runs (`scripted`, an exported blob with the files `unidex
//! export` writes beside it, or a run folder), with the env it was trained in and, for a
//! geometry-conditioned policy, its frozen encoder (each episode's task gets its z).

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result};
use unidex_sim::hand::HandModel;
use unidex_sim::observation::GEOMETRY_DIM;
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::task::{Task, TaskObject};
use unidex_sim::{EnvConfig, VisionConfig};
use unidex_trainer::diffusion::DiffusionRuntimePolicy;
use unidex_trainer::geometry::PointCloudAe;
use unidex_trainer::runtime_policy::{CheckpointPolicy, RuntimePolicy, WithGeometry};
use unidex_trainer::train::{RunDir, TrainConfig};
use unidex_trainer::vision::{best_student, VisionStudentPolicy};

use crate::export_cmd;

/// A loaded policy and what running it needs.
pub struct LoadedPolicy {
    /// The policy (z written into its observations when it has an encoder).
    pub policy: WithGeometry,
    /// The env to run it in: `--config` if given, else the training run's, else the defaults.
    pub env: EnvConfig,
    /// The training run's config (a run folder's, or `policy.run.toml` beside a blob; a vision
    /// run's teacher's).
    pub run: Option<TrainConfig>,
    /// The renderer of the clouds the policy reads, for a vision student (a recording then holds
    /// them on `/unidex/points`).
    pub points: Option<VisionConfig>,
    encoder: Option<PointCloudAe>,
}

impl LoadedPolicy {
    /// Loads `policy` (`scripted`, `X.udx` or a run folder); `config` overrides the env.
    pub fn load(policy: &str, config: Option<&Path>) -> Result<Self> {
        let is_run = policy != "scripted" && Path::new(policy).is_dir();
        if is_run && crate::vision_cmd::is_vision_config(&Path::new(policy).join("config.toml")) {
            return Self::vision(Path::new(policy), config);
        }
        // A diffusion student's blob (`R/student.udxd`): it reads no geometry feature.
        let diffusion = !is_run
            && policy != "scripted"
            && std::fs::read(policy)
                .map(|b| unidex_trainer::diffusion::is_diffusion_blob(&b))
                .unwrap_or(false);
        let blob_cfg = export_cmd::run_config_path(Path::new(policy));
        let run =
            if is_run {
                Some(
                    RunDir::new(Path::new(policy))
                        .load_config()
                        .with_context(|| format!("--policy {policy}"))?,
                )
            } else if policy != "scripted" && blob_cfg.exists() {
                // An exported blob with the run's config beside it (`unidex export` writes both).
                Some(TrainConfig::from_toml_file(&blob_cfg).with_context(|| {
                    format!("--policy {policy}: reading {}", blob_cfg.display())
                })?)
            } else {
                None
            };
        // A geometry-conditioned policy: its frozen encoder gives every episode's task its z
        // (from the run folder, or from the file `unidex export` wrote beside the blob).
        let encoder = match &run {
            _ if diffusion => None,
            Some(c) if is_run => {
                unidex_trainer::train::load_encoder(c, &RunDir::new(Path::new(policy)))
                    .with_context(|| {
                        format!("--policy {policy}: loading the run's point-cloud encoder")
                    })?
            }
            Some(c) if c.geometry.enabled => {
                let path = export_cmd::encoder_path(Path::new(policy));
                Some(
                    unidex_trainer::train::load_encoder_file(c, &path).with_context(|| {
                        format!(
                            "--policy {policy}: {} says the policy needs the geometry feature; loading its encoder {}",
                            blob_cfg.display(),
                            path.display()
                        )
                    })?,
                )
            }
            _ => None,
        };
        // The env the policy was trained in (a run folder's config, or the one `unidex export`
        // wrote beside the blob), unless --config names another.
        let env = match (config, &run) {
            (Some(p), _) => EnvConfig::from_toml_file(p)?,
            (None, Some(r)) => r.env.clone(),
            _ => EnvConfig::default(),
        };
        let inner: Box<dyn unidex_sim::rollout::Policy> = match policy {
            "scripted" => Box::new(ScriptedGrasp::default()),
            p if is_run => {
                let (_, ac, _) = RunDir::new(Path::new(p))
                    .load_policy()
                    .with_context(|| format!("--policy {p}"))?;
                Box::new(CheckpointPolicy { ac })
            }
            p => {
                let bytes =
                    std::fs::read(p).with_context(|| format!("--policy {p}: reading the blob"))?;
                if diffusion {
                    // One sample per env step, spread over the ticks of a 1 kHz host's period.
                    let ticks = (1000.0 / env.control_hz).round().max(1.0) as u32;
                    Box::new(DiffusionRuntimePolicy::new(bytes, p, 0, ticks)?)
                } else {
                    Box::new(RuntimePolicy::new(bytes, p, env.control_hz)?)
                }
            }
        };
        Ok(LoadedPolicy {
            policy: WithGeometry { inner, z: None },
            env,
            run,
            points: None,
            encoder,
        })
    }

    /// The vision student of the finished vision run `dir` with the best training success (its
    /// `eval.json`), in its teacher's env unless `config` names another; it reads no z.
    fn vision(dir: &Path, config: Option<&Path>) -> Result<Self> {
        let what = || format!("--policy {}", dir.display());
        let (name, student, cfg) = best_student(dir).with_context(what)?;
        let teacher = RunDir::new(&cfg.teacher_dir(dir))
            .load_config()
            .with_context(what)?;
        let env = match config {
            Some(p) => EnvConfig::from_toml_file(p)?,
            None => teacher.env.clone(),
        };
        eprintln!("{}: the vision student {name}", dir.display());
        let inner = Box::new(VisionStudentPolicy::new(student, cfg.render.clone(), &name));
        Ok(LoadedPolicy {
            policy: WithGeometry { inner, z: None },
            env,
            run: Some(teacher),
            points: Some(cfg.render),
            encoder: None,
        })
    }

    /// Prepares the policy for an episode of `task` on `object` (its z, when it has an encoder).
    pub fn set_task(
        &mut self,
        object: &TaskObject,
        task: Task,
        model: Arc<HandModel>,
    ) -> Result<()> {
        self.policy.z = self.task_z(object, task, model)?;
        Ok(())
    }

    /// The geometry feature of `task` on `object` from the policy's encoder (`None` without one).
    pub fn task_z(
        &mut self,
        object: &TaskObject,
        task: Task,
        model: Arc<HandModel>,
    ) -> Result<Option<[f32; GEOMETRY_DIM]>> {
        if let (Some(ae), Some(run)) = (self.encoder.as_mut(), &self.run) {
            let par = unidex_trainer::train::par_for(1);
            let z = unidex_trainer::train::one_task_z(ae, run, model, object, task, par)?;
            return Ok(Some(z));
        }
        Ok(None)
    }
}
