//! Software in the loop: the runtime [`Controller`] ticking at 1 kHz on a simulated clock drives the
//! simulated hand, as it would drive the robot. Each env step is one policy period of the
//! controller (`round(1000 / control_hz)` ticks, 17 at 60 Hz): the step's observation reaches the
//! controller as a sensor sample stamped at the period's first tick, the policy runs on that tick,
//! the controller interpolates toward its target and applies the safety layer on every tick, and the
//! sim executes the command of the period's last tick. Faults can be injected per env step (a lost
//! sample, a stale or out-of-order one, NaN, an out-of-range value, a late tick, a clock that goes
//! back); every tick's command, mode, limit flags and fault go to the episode's MCAP
//! (`/unidex/sil/tick`), injected faults and recoveries to `/unidex/sil/event`, and the executed
//! actions to the usual channels, so `unidex replay` re-simulates the episode bit-exactly.
//!
//! Without faults the command of each period's last tick is the policy's target (the interpolation
//! has arrived, and the rate limits are wide enough to let it), so a SIL episode executes the same
//! actions as `unidex rollout --policy blob.udx`, which ticks once per env step.

use serde_json::json;
use unidex_runtime::diffusion::DiffusionHost;
use unidex_runtime::{Command, Controller, Fault, Instant, Observation};
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::rollout::{Policy, Telemetry};
use unidex_sim::GraspEnv;

use crate::runtime_policy::{blob_controller, start_pose, MAX_WIDTH};
use crate::{Result, TrainError};

/// The controller's tick rate (Hz).
pub const SIL_TICK_HZ: u32 = 1000;

/// What goes wrong, and when (env steps of the episode, 0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SilFault {
    /// The sensor samples of `steps` env steps from `at` never arrive (the controller keeps seeing
    /// the last one: its watchdog latches [`Fault::StaleObservation`] after three policy periods).
    Drop {
        /// First step.
        at: usize,
        /// Steps lost.
        steps: usize,
    },
    /// The sample of step `at` is stamped 1 ms before the last accepted one
    /// ([`Fault::OutOfOrderTimestamp`]).
    Stale {
        /// Step.
        at: usize,
    },
    /// The sample of step `at` holds a NaN ([`Fault::NonFiniteObservation`]).
    Nan {
        /// Step.
        at: usize,
    },
    /// The sample of step `at` holds a value far outside the blob's observation range
    /// ([`Fault::ObservationOutOfRange`]).
    OutOfRange {
        /// Step.
        at: usize,
    },
    /// The first tick of step `at` comes `ms` milliseconds late (the clock jumps; the sample, taken
    /// on time, is then `ms` old).
    Late {
        /// Step.
        at: usize,
        /// Delay (ms).
        ms: u64,
    },
    /// The first tick of step `at` is stamped 5 ms before the previous tick
    /// ([`Fault::ClockWentBackwards`]).
    ClockBack {
        /// Step.
        at: usize,
    },
}

impl SilFault {
    /// Parses `KIND@STEP` or `KIND@STEP+N`: `drop@60+10` (10 steps lost), `stale@60`, `nan@60`,
    /// `range@60`, `late@60+80` (80 ms), `back@60`. Errors say what was expected.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let expected = "expected KIND@STEP[+N] with KIND one of drop (+N steps), stale, nan, \
                        range, late (+N ms), back";
        let (kind, rest) = text
            .split_once('@')
            .ok_or_else(|| format!("`{text}`: {expected}"))?;
        let (at, n) = match rest.split_once('+') {
            Some((a, n)) => (a, Some(n)),
            None => (rest, None),
        };
        let at: usize = at
            .parse()
            .map_err(|_| format!("`{text}`: step `{at}` is not a number; {expected}"))?;
        let n: Option<u64> = n
            .map(|n| {
                n.parse()
                    .map_err(|_| format!("`{text}`: `{n}` is not a number; {expected}"))
            })
            .transpose()?;
        let only_step = |f: SilFault| match n {
            None => Ok(f),
            Some(_) => Err(format!("`{text}`: {kind} takes no +N; {expected}")),
        };
        match kind {
            "drop" => Ok(SilFault::Drop {
                at,
                steps: n.unwrap_or(1).max(1) as usize,
            }),
            "late" => Ok(SilFault::Late {
                at,
                ms: n.unwrap_or(100),
            }),
            "stale" => only_step(SilFault::Stale { at }),
            "nan" => only_step(SilFault::Nan { at }),
            "range" => only_step(SilFault::OutOfRange { at }),
            "back" => only_step(SilFault::ClockBack { at }),
            _ => Err(format!("`{text}`: unknown fault `{kind}`; {expected}")),
        }
    }

    fn hits(&self, step: usize) -> bool {
        match *self {
            SilFault::Drop { at, steps } => (at..at + steps).contains(&step),
            SilFault::Stale { at }
            | SilFault::Nan { at }
            | SilFault::OutOfRange { at }
            | SilFault::Late { at, .. }
            | SilFault::ClockBack { at } => at == step,
        }
    }

    fn name(&self) -> String {
        match *self {
            SilFault::Drop { at, steps } => format!("drop@{at}+{steps}"),
            SilFault::Stale { at } => format!("stale@{at}"),
            SilFault::Nan { at } => format!("nan@{at}"),
            SilFault::OutOfRange { at } => format!("range@{at}"),
            SilFault::Late { at, ms } => format!("late@{at}+{ms}"),
            SilFault::ClockBack { at } => format!("back@{at}"),
        }
    }
}

/// What a SIL run saw (summed over its episodes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SilStats {
    /// Controller ticks.
    pub ticks: u64,
    /// Ticks on which the policy ran.
    pub policy_steps: u64,
    /// Ticks in each mode: policy, hold, ramp to the safe pose, inactive.
    pub mode_ticks: [u64; 4],
    /// Ticks on which some limit shaped the command.
    pub limited_ticks: u64,
    /// Faults the controller latched, with the env step (episode-relative) where each latched.
    pub faults: Vec<(usize, Fault)>,
    /// Times the host cleared a latched fault ([`SilPolicy::recover_after`]).
    pub recoveries: u64,
    /// Largest amount (rad or m) by which any tick's command left its joint's position range, and
    /// by which any tick's speed exceeded its limit (rad/s or m/s): 0 when the safety layer held.
    pub worst_violation: [f32; 2],
}

/// The runtime controller at 1 kHz as the policy of an env ([`Policy`]): see the module docs.
pub struct SilPolicy {
    controller: Loop,
    scale: [f32; ACTION_DIM],
    offset: [f32; ACTION_DIM],
    tick_ns: u64,
    ticks_per_step: u64,
    now_ns: u64,
    episode_start_ns: u64,
    sample: [f32; OBS_DIM],
    sample_stamp: Instant,
    faults: Vec<SilFault>,
    /// Clear a latched fault once this many consecutive clean samples arrived after it (`None`:
    /// a fault stays latched to the end of the episode, the controller holding, then ramping to
    /// the safe pose).
    pub recover_after: Option<usize>,
    clean_samples: usize,
    step: usize,
    /// Log every tick on `/unidex/sil/tick` (the telemetry a recording writes). Default true; a
    /// host that does not record turns it off and skips building 17 messages per env step.
    pub log_ticks: bool,
    log: Vec<Telemetry>,
    /// What the run saw so far.
    pub stats: SilStats,
    /// The controller in a C host ([`SilPolicy::through_c_host`]) instead of in this process.
    bridge: Option<crate::sil_bridge::Bridge>,
    /// The first failure of the C host's pipe, if any ([`SilPolicy::take_error`]).
    error: Option<TrainError>,
    /// The last command's position (what a failed C host holds).
    last_position: [f32; ACTION_DIM],
    /// The policy rate given to the controller (Hz, the env's control rate rounded).
    policy_hz: u32,
}

/// What ticks at 1 kHz: the controller running an MLP blob, or the diffusion student's host (its
/// sampler spread over the policy period, the same controller after it).
enum Loop {
    Blob(Box<Controller<'static, ACTION_DIM, MAX_WIDTH>>),
    Diffusion(Box<DiffusionHost<'static, 'static, ACTION_DIM, MAX_WIDTH>>),
}

impl Loop {
    fn config(&self) -> &unidex_runtime::ControllerConfig {
        match self {
            Loop::Blob(c) => c.config(),
            Loop::Diffusion(h) => h.controller().config(),
        }
    }

    fn controller(&self) -> &Controller<'static, ACTION_DIM, MAX_WIDTH> {
        match self {
            Loop::Blob(c) => c,
            Loop::Diffusion(h) => h.controller(),
        }
    }

    fn controller_mut(&mut self) -> &mut Controller<'static, ACTION_DIM, MAX_WIDTH> {
        match self {
            Loop::Blob(c) => c,
            Loop::Diffusion(h) => h.controller_mut(),
        }
    }

    fn tick(&mut self, now: Instant, obs: &Observation<'_>) -> Command<ACTION_DIM> {
        match self {
            Loop::Blob(c) => c.tick(now, obs),
            Loop::Diffusion(h) => h.tick(now, obs),
        }
    }
}

fn mode_index(mode: unidex_runtime::Mode) -> usize {
    match mode {
        unidex_runtime::Mode::Policy => 0,
        unidex_runtime::Mode::Hold => 1,
        unidex_runtime::Mode::SafeRamp => 2,
        _ => 3,
    }
}

impl SilPolicy {
    /// A SIL host for the blob `bytes` (named `source` in errors) in an env at `control_hz`, with
    /// `faults` injected in every episode.
    pub fn new(
        bytes: Vec<u8>,
        source: &str,
        control_hz: f32,
        faults: Vec<SilFault>,
    ) -> Result<Self> {
        let (controller, scale, offset) = if crate::diffusion::is_diffusion_blob(&bytes) {
            let (host, scale, offset) = crate::diffusion::runtime_student::diffusion_host(
                bytes,
                source,
                control_hz,
                SIL_TICK_HZ,
                0,
            )?;
            (Loop::Diffusion(host), scale, offset)
        } else {
            let (c, scale, offset) = blob_controller(bytes, source, control_hz, SIL_TICK_HZ)?;
            (Loop::Blob(c), scale, offset)
        };
        let cfg = *controller.config();
        if cfg.policy_period_ticks < 2 {
            return Err(TrainError::RunDir {
                path: source.into(),
                message: format!(
                    "an env at {control_hz} Hz is too fast for a {SIL_TICK_HZ} Hz loop"
                ),
            });
        }
        Ok(SilPolicy {
            controller,
            scale,
            offset,
            tick_ns: cfg.tick_period_ns,
            ticks_per_step: cfg.policy_period_ticks as u64,
            now_ns: 0,
            episode_start_ns: 0,
            sample: [0.0; OBS_DIM],
            sample_stamp: Instant::from_nanos(0),
            faults,
            recover_after: None,
            clean_samples: 0,
            step: 0,
            log_ticks: true,
            log: Vec::new(),
            stats: SilStats::default(),
            bridge: None,
            error: None,
            last_position: [0.0; ACTION_DIM],
            policy_hz: control_hz.round().max(1.0) as u32,
        })
    }

    /// Runs the controller in the C host `exe` (`runtime/examples/c/sil_bridge.c`, built on the C
    /// ABI) instead of in this process: the same config and limits, the policy blob `blob` (the
    /// bytes given to [`SilPolicy::new`]). This process keeps its own controller only for the
    /// limits it checks every command against. Returns the kernel the C host runs.
    pub fn through_c_host(&mut self, exe: &std::path::Path, blob: &[u8]) -> Result<u32> {
        if matches!(self.controller, Loop::Diffusion(_)) {
            return Err(TrainError::RunDir {
                path: exe.to_path_buf(),
                message:
                    "the C host runs MLP policy blobs; a diffusion student runs in process only"
                        .into(),
            });
        }
        let cfg = *self.controller.config();
        let b = crate::sil_bridge::Bridge::start(
            exe,
            SIL_TICK_HZ,
            self.policy_hz,
            &cfg,
            self.controller.controller().limits(),
            blob,
        )?;
        let kernel = b.kernel;
        self.bridge = Some(b);
        Ok(kernel)
    }

    /// The first failure of the C host since the last call (the episode it happened in is not
    /// valid); `None` in process.
    pub fn take_error(&mut self) -> Option<TrainError> {
        self.error.take()
    }

    fn keep(&mut self, r: Result<()>) {
        if let (Err(e), None) = (r, &self.error) {
            self.error = Some(e);
        }
    }

    fn fault(&self) -> Option<Fault> {
        match &self.bridge {
            Some(b) => b.fault(),
            None => self.controller.controller().fault(),
        }
    }

    fn clear_fault(&mut self) {
        let r = match &mut self.bridge {
            Some(b) => b.clear_fault(),
            None => {
                self.controller.controller_mut().clear_fault();
                Ok(())
            }
        };
        self.keep(r);
    }

    fn tick(&mut self, now_ns: u64) -> Command<ACTION_DIM> {
        let Some(b) = &mut self.bridge else {
            return self.controller.tick(
                Instant::from_nanos(now_ns),
                &Observation {
                    stamp: self.sample_stamp,
                    values: &self.sample,
                    joint_position: &[],
                    joint_velocity: &[],
                },
            );
        };
        match b.tick(now_ns, self.sample_stamp.as_nanos(), &self.sample) {
            Ok(cmd) => cmd,
            Err(e) => {
                self.keep(Err(e));
                // What the controller does after a fault: hold where it is (the episode is
                // reported invalid through `take_error`).
                Command {
                    stamp: Instant::from_nanos(now_ns),
                    position: self.last_position,
                    velocity: [0.0; ACTION_DIM],
                    mode: unidex_runtime::Mode::Hold,
                    limited: Default::default(),
                    fault: None,
                    policy_step: false,
                }
            }
        }
    }

    fn event(&mut self, what: &str, detail: serde_json::Value) {
        self.log.push(Telemetry {
            topic: "/unidex/sil/event",
            log_time_ns: self.now_ns - self.episode_start_ns,
            message: json!({"step": self.step, "event": what, "detail": detail}),
        });
    }

    fn check(&mut self, cmd: &Command<ACTION_DIM>) {
        let (lo, hi) = self.controller.controller().position_bounds();
        let vmax = self.controller.controller().limits().velocity_max;
        for j in 0..ACTION_DIM {
            let p = cmd.position[j];
            let out = (lo[j] - p).max(p - hi[j]).max(0.0);
            let fast = (cmd.velocity[j].abs() - vmax[j] * (1.0 + 1e-5)).max(0.0);
            let w = &mut self.stats.worst_violation;
            w[0] = w[0].max(if p.is_finite() { out } else { f32::INFINITY });
            w[1] = w[1].max(if cmd.velocity[j].is_finite() {
                fast
            } else {
                f32::INFINITY
            });
        }
    }
}

impl Policy for SilPolicy {
    fn reset(&mut self, env: &GraspEnv) {
        // Episodes follow each other on one clock, a period apart.
        self.now_ns += self.ticks_per_step * self.tick_ns;
        self.episode_start_ns = self.now_ns;
        let pose = start_pose(env);
        self.last_position = pose;
        match &mut self.bridge {
            Some(b) => {
                let r = b.start_at(self.now_ns, &pose);
                self.keep(r);
            }
            // The limits were validated when the controller was built, so this cannot fail.
            None => {
                if let Loop::Diffusion(h) = &mut self.controller {
                    h.new_episode();
                }
                let _ = self
                    .controller
                    .controller_mut()
                    .start(Instant::from_nanos(self.now_ns), &pose);
            }
        }
        self.clear_fault();
        self.clean_samples = 0;
        self.step = 0;
        self.sample_stamp = Instant::from_nanos(0);
    }

    fn act(&mut self, _env: &GraspEnv, obs: &[f32; OBS_DIM], t: usize) -> [f32; ACTION_DIM] {
        self.step = t;
        let active: Vec<SilFault> = self.faults.iter().copied().filter(|f| f.hits(t)).collect();
        let mut sample = *obs;
        let mut deliver = true;
        let mut stamp = Instant::from_nanos(self.now_ns);
        let mut first_tick_ns = self.now_ns;
        for f in &active {
            match *f {
                SilFault::Drop { .. } => deliver = false,
                SilFault::Stale { .. } => {
                    stamp =
                        Instant::from_nanos(self.sample_stamp.as_nanos().saturating_sub(1_000_000))
                }
                SilFault::Nan { .. } => sample[0] = f32::NAN,
                SilFault::OutOfRange { .. } => sample[0] = 1e9,
                SilFault::Late { ms, .. } => {
                    self.now_ns += ms * 1_000_000;
                    first_tick_ns = self.now_ns;
                }
                SilFault::ClockBack { .. } => first_tick_ns = self.now_ns.saturating_sub(5_000_000),
            }
            let name = f.name();
            self.event("inject", json!(name));
        }
        if deliver {
            self.sample = sample;
            self.sample_stamp = stamp;
        }
        let clean = active.is_empty();
        self.clean_samples = if clean { self.clean_samples + 1 } else { 0 };
        if let (Some(n), Some(_)) = (self.recover_after, self.fault()) {
            if self.clean_samples >= n {
                self.clear_fault();
                self.stats.recoveries += 1;
                self.event("cleared", json!(self.clean_samples));
            }
        }
        let had_fault = self.fault();
        let mut last = None;
        for i in 0..self.ticks_per_step {
            let tick_ns = if i == 0 {
                first_tick_ns
            } else {
                self.now_ns + i * self.tick_ns
            };
            let cmd = self.tick(tick_ns);
            self.last_position = cmd.position;
            self.check(&cmd);
            let s = &mut self.stats;
            s.ticks += 1;
            s.policy_steps += cmd.policy_step as u64;
            s.mode_ticks[mode_index(cmd.mode)] += 1;
            s.limited_ticks += (cmd.limited.0 != 0) as u64;
            if self.log_ticks {
                self.log.push(Telemetry {
                    topic: "/unidex/sil/tick",
                    log_time_ns: tick_ns.saturating_sub(self.episode_start_ns),
                    message: json!({
                        "step": t,
                        "tick": i,
                        "mode": format!("{:?}", cmd.mode),
                        "policy_step": cmd.policy_step,
                        "limited": cmd.limited.0,
                        "fault": cmd.fault.map(|f| format!("{f:?}")),
                        "position": cmd.position.to_vec(),
                    }),
                });
            }
            last = Some(cmd);
        }
        self.now_ns += self.ticks_per_step * self.tick_ns;
        if let (None, Some(f)) = (had_fault, self.fault()) {
            self.stats.faults.push((t, f));
            self.event("latched", json!(format!("{f:?}")));
        }
        let cmd = last.expect("at least two ticks per step");
        std::array::from_fn(|j| {
            ((cmd.position[j] - self.offset[j]) / self.scale[j]).clamp(-1.0, 1.0)
        })
    }

    fn name(&self) -> String {
        "runtime-int8-sil-1khz".into()
    }

    fn telemetry(&mut self, out: &mut Vec<Telemetry>) {
        out.append(&mut self.log);
    }
}
