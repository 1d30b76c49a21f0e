//! Running policies in the environment, with optional MCAP recording.

use std::path::Path;

use crate::env::GraspEnv;
use crate::error::Result;
use crate::observation::{ACTION_DIM, OBS_DIM};
use crate::record::{header_for, EpisodeRecorder};
use crate::scripted::ScriptedGrasp;
use crate::task::{Task, TaskObject};
use crate::vision::VisionConfig;

/// Anything that maps observations to actions in the grasping env.
pub trait Policy {
    /// Called after each env reset.
    fn reset(&mut self, env: &GraspEnv);
    /// The action at control step `t`.
    fn act(&mut self, env: &GraspEnv, obs: &[f32; OBS_DIM], t: usize) -> [f32; ACTION_DIM];
    /// A short name for logs.
    fn name(&self) -> String;
}

impl Policy for ScriptedGrasp {
    fn reset(&mut self, env: &GraspEnv) {
        ScriptedGrasp::reset(self, env)
    }
    fn act(&mut self, env: &GraspEnv, obs: &[f32; OBS_DIM], t: usize) -> [f32; ACTION_DIM] {
        ScriptedGrasp::act(self, env, obs, t)
    }
    fn name(&self) -> String {
        "scripted".into()
    }
}

/// Outcome of one episode.
#[derive(Clone, Debug)]
pub struct EpisodeOutcome {
    /// Object lifted to the target and held at the last step.
    pub success: bool,
    /// Sum of rewards.
    pub total_reward: f32,
    /// Steps run.
    pub steps: usize,
    /// Final object height (m).
    pub final_object_z: f32,
}

/// Runs one full episode of `task` with `policy`; records it to `record` if given.
pub fn run_episode(
    env: &mut GraspEnv,
    task: Task,
    object: &TaskObject,
    policy: &mut dyn Policy,
    seed: u64,
    record: Option<(&Path, &str)>,
) -> Result<EpisodeOutcome> {
    run_episode_with_points(env, task, object, policy, seed, record, None)
}

/// [`run_episode`]; when recording with `points` given, the log also holds the
/// scene point cloud of every step on `/unidex/points`.
pub fn run_episode_with_points(
    env: &mut GraspEnv,
    task: Task,
    object: &TaskObject,
    policy: &mut dyn Policy,
    seed: u64,
    record: Option<(&Path, &str)>,
    points: Option<&VisionConfig>,
) -> Result<EpisodeOutcome> {
    let mut obs = env.reset(task, object);
    policy.reset(env);
    let mut rec = match record {
        Some((path, urdf_text)) => Some(EpisodeRecorder::create(
            path,
            &header_for(env, seed, object, urdf_text, &policy.name()),
            env,
        )?),
        None => None,
    };
    if let Some(rec) = rec.as_mut() {
        rec.record_initial_observation(env, &obs)?;
    }
    if let (Some(rec), Some(vision)) = (rec.as_mut(), points) {
        rec.record_points(env, vision.clone())?;
    }
    let mut out = EpisodeOutcome {
        success: false,
        total_reward: 0.0,
        steps: 0,
        final_object_z: 0.0,
    };
    for t in 0..env.config().episode_length {
        let a = policy.act(env, &obs, t);
        let (r, o) = env.step(&a)?;
        if let Some(rec) = rec.as_mut() {
            rec.record_step(env, &a, &r, &o)?;
        }
        obs = o;
        out.total_reward += r.reward.total;
        out.success = r.success;
        out.steps += 1;
        if r.done {
            break;
        }
    }
    out.final_object_z = obs[crate::observation::layout::OBJ_POS.start + 2];
    if let Some(rec) = rec {
        rec.finish()?;
    }
    Ok(out)
}
