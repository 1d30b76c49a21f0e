//! Policies for `unidex rollout`: an exported blob run through the runtime [`Controller`], and a
//! trainer checkpoint run in f32.

use unidex_runtime::{
    Controller, ControllerConfig, Fault, Instant, Observation, PolicyBlob, SafetyLimits,
};
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::rollout::Policy;
use unidex_sim::GraspEnv;

use crate::export::action_scaling;
use crate::ppo::ActorCritic;
use crate::{Result, TrainError};

/// Widest layer the rollout controller accepts (the paper's MLP is 1,024 wide).
pub const MAX_WIDTH: usize = 1024;

/// An int8 policy blob driving the sim through the runtime's fixed-timestep controller.
///
/// The controller ticks at the env's control rate with the policy on every tick, so each env step gets
/// the policy's fresh output after the safety layer. Its limits are the blob's joint limits (forces and
/// torques of the hand root, finger joint ranges) with rate limits wide enough to pass any in-range
/// command in one tick: the sim's own actuators are the plant, and a controller with tighter
/// rates is a deployment choice. Commands are mapped back to the env's `[-1, 1]` actions.
pub struct RuntimePolicy {
    controller: Box<Controller<'static, ACTION_DIM, MAX_WIDTH>>,
    scale: [f32; ACTION_DIM],
    offset: [f32; ACTION_DIM],
    period_ns: u64,
    now_ns: u64,
    /// The first fault the controller latched, if any (reported by the CLI).
    pub fault: Option<Fault>,
}

/// The controller of an exported blob for an env at `control_hz`, ticking at `tick_hz` with the
/// policy every `round(tick_hz / control_hz)` ticks, and the blob's action scaling (`scale`,
/// `offset`: command = offset + scale · action). Its limits are the blob's joint limits with rate
/// limits wide enough to pass any in-range policy target within one policy period (speed
/// `2 · range · control_hz`, acceleration `4 · range · control_hz · tick_hz`). `bytes` are leaked for
/// the life of the process: the controller borrows its blob.
#[allow(clippy::type_complexity)]
pub fn blob_controller(
    bytes: Vec<u8>,
    source: &str,
    control_hz: f32,
    tick_hz: u32,
) -> Result<(
    Box<Controller<'static, ACTION_DIM, MAX_WIDTH>>,
    [f32; ACTION_DIM],
    [f32; ACTION_DIM],
)> {
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    let blob = PolicyBlob::parse(bytes).map_err(|e| TrainError::RunDir {
        path: source.into(),
        message: format!("not a valid policy blob: {e:?}"),
    })?;
    if blob.n_obs() != OBS_DIM || blob.n_act() != ACTION_DIM {
        return Err(TrainError::RunDir {
            path: source.into(),
            message: format!(
                "policy maps {} observations to {} actions; the grasping env needs {OBS_DIM} → {ACTION_DIM}",
                blob.n_obs(),
                blob.n_act()
            ),
        });
    }
    let (mut lo, mut hi) = ([0.0f32; ACTION_DIM], [0.0f32; ACTION_DIM]);
    let (mut scale, mut offset) = ([0.0f32; ACTION_DIM], [0.0f32; ACTION_DIM]);
    for j in 0..ACTION_DIM {
        (lo[j], hi[j]) = blob.joint_limits(j);
        (scale[j], offset[j]) = blob.action_scaling(j);
    }
    let mut controller = wide_controller(lo, hi, control_hz, tick_hz);
    controller
        .load_policy(blob)
        .map_err(|(e, _)| TrainError::RunDir {
            path: source.into(),
            message: format!("the runtime refused the policy: {e:?}"),
        })?;
    Ok((controller, scale, offset))
}

/// A controller for joint ranges `[lo, hi]` at `tick_hz` with the policy at `control_hz`, with rate
/// limits wide enough to pass any in-range target within one policy period (speed
/// `2 · range · control_hz`, acceleration `4 · range · control_hz · tick_hz`); no policy loaded.
pub fn wide_controller(
    lo: [f32; ACTION_DIM],
    hi: [f32; ACTION_DIM],
    control_hz: f32,
    tick_hz: u32,
) -> Box<Controller<'static, ACTION_DIM, MAX_WIDTH>> {
    let hz = control_hz.round().max(1.0) as u32;
    let tick_hz = tick_hz.max(hz);
    let (mut vel, mut acc) = ([0.0f32; ACTION_DIM], [0.0f32; ACTION_DIM]);
    for j in 0..ACTION_DIM {
        let range = (hi[j] - lo[j]).max(1e-6);
        vel[j] = 2.0 * range * hz as f32;
        // The integer product first: with tick_hz = control_hz these are the bits of the
        // one-tick-per-step rollout's limits (`4 · range · hz²`).
        acc[j] = 4.0 * range * (hz * tick_hz) as f32;
    }
    let limits = SafetyLimits::new(lo, hi, vel, acc);
    Box::new(Controller::new(ControllerConfig::new(tick_hz, hz), limits))
}

/// The controller's start pose for `env` just after a reset: the env's initial action mapped to
/// commands.
pub fn start_pose(env: &GraspEnv) -> [f32; ACTION_DIM] {
    let s = action_scaling(env.config(), env.model());
    let a0 = env.last_action();
    std::array::from_fn(|j| s[1][j] + s[0][j] * a0[j])
}

impl RuntimePolicy {
    /// Parses `bytes` (leaked for the life of the process: the controller borrows its blob) and builds
    /// a controller for an env with `control_hz` that ticks once per env step.
    pub fn new(bytes: Vec<u8>, source: &str, control_hz: f32) -> Result<Self> {
        let hz = control_hz.round().max(1.0) as u32;
        let (controller, scale, offset) = blob_controller(bytes, source, control_hz, hz)?;
        Ok(RuntimePolicy {
            controller,
            scale,
            offset,
            period_ns: 1_000_000_000 / hz as u64,
            now_ns: 0,
            fault: None,
        })
    }
}

impl Policy for RuntimePolicy {
    fn reset(&mut self, env: &GraspEnv) {
        let start = start_pose(env);
        self.now_ns += self.period_ns;
        // The limits were validated when the controller was built, so this cannot fail.
        let _ = self
            .controller
            .start(Instant::from_nanos(self.now_ns), &start);
        self.controller.clear_fault();
    }

    fn act(&mut self, _env: &GraspEnv, obs: &[f32; OBS_DIM], _t: usize) -> [f32; ACTION_DIM] {
        self.now_ns += self.period_ns;
        let now = Instant::from_nanos(self.now_ns);
        let cmd = self.controller.tick(
            now,
            &Observation {
                stamp: now,
                values: obs,
                joint_position: &[],
                joint_velocity: &[],
            },
        );
        if self.fault.is_none() {
            self.fault = cmd.fault;
        }
        let mut a = [0.0f32; ACTION_DIM];
        for j in 0..ACTION_DIM {
            a[j] = ((cmd.position[j] - self.offset[j]) / self.scale[j]).clamp(-1.0, 1.0);
        }
        a
    }

    fn name(&self) -> String {
        "runtime-int8".into()
    }
}

/// A trainer checkpoint's mean action in f32 (no quantisation, no safety layer).
pub struct CheckpointPolicy {
    /// The network with its normaliser.
    pub ac: ActorCritic,
}

impl Policy for CheckpointPolicy {
    fn reset(&mut self, _env: &GraspEnv) {}

    fn act(&mut self, _env: &GraspEnv, obs: &[f32; OBS_DIM], _t: usize) -> [f32; ACTION_DIM] {
        let a = self.ac.mean_action(obs, faer::Par::Seq);
        std::array::from_fn(|j| a[j])
    }

    fn name(&self) -> String {
        "checkpoint-f32".into()
    }
}

/// Feeds a policy the geometry feature `z` of the current task: the env's own observation carries
/// zeros in the geometry slot unless the caller sets it, so a rollout of a geometry-conditioned run
/// writes the task's `z` (from the run's frozen encoder) into every observation the policy sees.
pub struct WithGeometry<P: Policy = Box<dyn Policy>> {
    /// The wrapped policy.
    pub inner: P,
    /// `z` of the current episode's task; `None` passes observations through unchanged.
    pub z: Option<[f32; unidex_sim::observation::GEOMETRY_DIM]>,
}

impl<P: Policy> Policy for WithGeometry<P> {
    fn reset(&mut self, env: &GraspEnv) {
        self.inner.reset(env)
    }

    fn act(&mut self, env: &GraspEnv, obs: &[f32; OBS_DIM], t: usize) -> [f32; ACTION_DIM] {
        match &self.z {
            Some(z) => {
                let mut o = *obs;
                o[unidex_sim::observation::layout::GEOMETRY].copy_from_slice(z);
                self.inner.act(env, &o, t)
            }
            None => self.inner.act(env, obs, t),
        }
    }

    fn name(&self) -> String {
        self.inner.name()
    }

    fn telemetry(&mut self, out: &mut Vec<unidex_sim::rollout::Telemetry>) {
        self.inner.telemetry(out)
    }
}
