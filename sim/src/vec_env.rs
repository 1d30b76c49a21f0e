//! A batch of environments stepped in parallel with rayon. Each env owns its own
//! rapier world, so results do not depend on the number of threads.

use std::sync::Arc;

use rayon::prelude::*;

use crate::config::EnvConfig;
use crate::env::{GraspEnv, StepResult};
use crate::error::{Result, SimError};
use crate::hand::HandModel;
use crate::observation::{ACTION_DIM, OBS_DIM};
use crate::task::{Task, TaskObject};

/// N environments with the same configuration.
pub struct VecEnv {
    envs: Vec<GraspEnv>,
}

impl VecEnv {
    /// `n` environments sharing one hand model.
    pub fn new(n: usize, cfg: &EnvConfig, model: Arc<HandModel>) -> Self {
        VecEnv {
            envs: (0..n)
                .map(|_| GraspEnv::new(cfg.clone(), model.clone()))
                .collect(),
        }
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// True when there are no environments.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Access to one environment.
    pub fn env(&self, i: usize) -> &GraspEnv {
        &self.envs[i]
    }

    /// Mutable access to one environment.
    pub fn env_mut(&mut self, i: usize) -> &mut GraspEnv {
        &mut self.envs[i]
    }

    /// All environments, e.g. to drive them with one's own parallel loop.
    pub fn envs_mut(&mut self) -> &mut [GraspEnv] {
        &mut self.envs
    }

    /// Resets env `i` to `tasks[i]` with `objects[tasks[i].object]`, in parallel;
    /// writes observations row-major into `obs` (N × OBS_DIM).
    pub fn reset_all(
        &mut self,
        tasks: &[Task],
        objects: &[TaskObject],
        obs: &mut [f32],
    ) -> Result<()> {
        self.reset_where(&vec![true; self.envs.len()], tasks, objects, obs)
    }

    /// Resets, in parallel, every env `i` with `mask[i]` to `tasks[i]` and writes its observation
    /// into row `i` of `obs` (N × OBS_DIM); the other envs and rows are left as they are.
    pub fn reset_where(
        &mut self,
        mask: &[bool],
        tasks: &[Task],
        objects: &[TaskObject],
        obs: &mut [f32],
    ) -> Result<()> {
        self.check(tasks.len(), obs.len(), "tasks")?;
        self.check(mask.len(), obs.len(), "mask")?;
        if let Some(t) = tasks.iter().find(|t| t.object >= objects.len()) {
            return Err(SimError::InvalidInput {
                what: "tasks".into(),
                message: format!(
                    "object index {} but only {} objects",
                    t.object,
                    objects.len()
                ),
            });
        }
        self.envs
            .par_iter_mut()
            .zip(tasks.par_iter())
            .zip(mask.par_iter())
            .zip(obs.par_chunks_mut(OBS_DIM))
            .for_each(|(((env, task), &m), o)| {
                if m {
                    o.copy_from_slice(&env.reset(*task, &objects[task.object]));
                }
            });
        Ok(())
    }

    /// Steps every env with its row of `actions` (N × 24); writes observations into
    /// `obs` and results into `results`.
    pub fn step(
        &mut self,
        actions: &[f32],
        obs: &mut [f32],
        results: &mut Vec<StepResult>,
    ) -> Result<()> {
        self.check(actions.len() / ACTION_DIM, obs.len(), "actions")?;
        if !actions.len().is_multiple_of(ACTION_DIM) {
            return Err(SimError::InvalidInput {
                what: "actions".into(),
                message: format!("length must be N × {ACTION_DIM}"),
            });
        }
        let out: Vec<Result<StepResult>> = self
            .envs
            .par_iter_mut()
            .zip(actions.par_chunks(ACTION_DIM))
            .zip(obs.par_chunks_mut(OBS_DIM))
            .map(|((env, a), o)| {
                let (r, ob) = env.step(a)?;
                o.copy_from_slice(&ob);
                Ok(r)
            })
            .collect();
        results.clear();
        for r in out {
            results.push(r?);
        }
        Ok(())
    }

    fn check(&self, n: usize, obs_len: usize, what: &str) -> Result<()> {
        if n != self.envs.len() || obs_len != self.envs.len() * OBS_DIM {
            return Err(SimError::InvalidInput {
                what: what.into(),
                message: format!(
                    "expected {} rows and an observation buffer of {} floats",
                    self.envs.len(),
                    self.envs.len() * OBS_DIM
                ),
            });
        }
        Ok(())
    }
}
