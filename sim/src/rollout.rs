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
    /// Moves the messages the policy logged since the last call into `out` (e.g. the
    /// software-in-the-loop host's per-tick commands and faults); a recording episode writes each on
    /// its own MCAP channel. Default: none.
    fn telemetry(&mut self, _out: &mut Vec<Telemetry>) {}
}

impl<P: Policy + ?Sized> Policy for Box<P> {
    fn reset(&mut self, env: &GraspEnv) {
        (**self).reset(env)
    }
    fn act(&mut self, env: &GraspEnv, obs: &[f32; OBS_DIM], t: usize) -> [f32; ACTION_DIM] {
        (**self).act(env, obs, t)
    }
    fn name(&self) -> String {
        (**self).name()
    }
    fn telemetry(&mut self, out: &mut Vec<Telemetry>) {
        (**self).telemetry(out)
    }
}

/// One message a policy logs beside the episode ([`Policy::telemetry`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Telemetry {
    /// MCAP topic (one JSON channel per topic, created when first written).
    pub topic: &'static str,
    /// Log time (ns since the episode start).
    pub log_time_ns: u64,
    /// The message.
    pub message: serde_json::Value,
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
    let mut telemetry = Vec::new();
    for t in 0..env.config().episode_length {
        let a = policy.act(env, &obs, t);
        let (r, o) = env.step(&a)?;
        policy.telemetry(&mut telemetry);
        if let Some(rec) = rec.as_mut() {
            rec.record_step(env, &a, &r, &o)?;
            for m in &telemetry {
                rec.record_telemetry(m)?;
            }
        }
        telemetry.clear();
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
