//! The fixed-timestep controller: observation check → policy every k-th tick → interpolation →
//! safety filter → command.

use crate::blob::PolicyBlob;
use crate::inference::{dequantise_action, InferenceScratch};
use crate::kernel::{Kernel, VerifiedKernel};
use crate::safety_limits::LimitsError;
use crate::{
    Clock, Command, Fault, Instant, LimitFlags, Mode, Observation, SafetyLimits, SafetyState,
};

/// Timing of the control loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControllerConfig {
    /// Tick period (ns); 1,000,000 for 1 kHz.
    pub tick_period_ns: u64,
    /// The policy runs every `policy_period_ticks` ticks (≥ 1); targets are interpolated
    /// linearly over that many ticks.
    pub policy_period_ticks: u32,
    /// Watchdog: more than this many ticks without a fresh observation latches
    /// [`Fault::StaleObservation`].
    pub stale_after_ticks: u32,
    /// After a fault, hold this many ticks before ramping to the safe pose.
    pub hold_ticks: u32,
    /// Observations older than this (ns, relative to the tick time) are not fresh.
    pub max_observation_age_ns: u64,
    /// Dykstra sweep limit of the coupled-constraint projection.
    pub projection_iterations: u32,
}

impl ControllerConfig {
    /// A loop at `tick_hz` with the policy at `policy_hz` (`k = round(tick_hz / policy_hz)`, at
    /// least 1); watchdog after 3 policy periods, hold 100 ms, max observation age 3 policy
    /// periods, 64 projection sweeps.
    #[must_use]
    pub const fn new(tick_hz: u32, policy_hz: u32) -> Self {
        let tick_hz = if tick_hz == 0 { 1 } else { tick_hz };
        let policy_hz = if policy_hz == 0 { 1 } else { policy_hz };
        let k = (tick_hz + policy_hz / 2) / policy_hz;
        let k = if k == 0 { 1 } else { k };
        let tick_period_ns = 1_000_000_000 / tick_hz as u64;
        ControllerConfig {
            tick_period_ns,
            policy_period_ticks: k,
            stale_after_ticks: 3 * k,
            hold_ticks: tick_hz / 10,
            max_observation_age_ns: 3 * k as u64 * tick_period_ns,
            projection_iterations: 64,
        }
    }

    /// Set the watchdog threshold and the hold time (ticks).
    #[must_use]
    pub const fn with_watchdog(mut self, stale_after_ticks: u32, hold_ticks: u32) -> Self {
        self.stale_after_ticks = stale_after_ticks;
        self.hold_ticks = hold_ticks;
        self
    }

    /// Set the largest accepted observation age (ns).
    #[must_use]
    pub const fn with_max_observation_age(mut self, ns: u64) -> Self {
        self.max_observation_age_ns = ns;
        self
    }

    /// Tick period in seconds.
    #[must_use]
    pub fn dt(&self) -> f32 {
        self.tick_period_ns as f32 * 1e-9
    }
}

/// Why [`Controller::load_policy`] refused a blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum LoadError {
    /// The blob's action width is not the controller's `N`.
    ActionWidth {
        /// Controller width.
        expected: usize,
        /// Blob width.
        found: usize,
    },
    /// The blob needs wider activation scratch than `MAX_W`.
    ScratchTooSmall {
        /// Bytes per buffer needed.
        needed: usize,
    },
    /// The blob's joint limits do not overlap the safety limits for this joint.
    LimitsDisjoint {
        /// Joint index.
        joint: usize,
    },
    /// The safety limits themselves are invalid.
    Limits(LimitsError),
}

/// The 1 kHz runtime: `N` joints, activation scratch `MAX_W` bytes wide (a multiple of 64, at
/// least the policy's widest layer; 1024 for the paper's MLP), borrowing the policy blob for
/// `'b`. Holds every buffer inline, so it can live in a `static` ([`Controller::new`] is `const`).
#[derive(Clone, Debug)]
pub struct Controller<'b, const N: usize, const MAX_W: usize> {
    config: ControllerConfig,
    limits: SafetyLimits<N>,
    kernel: VerifiedKernel,
    blob: Option<PolicyBlob<'b>>,
    pos_lo: [f32; N],
    pos_hi: [f32; N],
    safe_pose: [f32; N],
    safety: SafetyState<N>,
    started: bool,
    scratch: InferenceScratch<MAX_W>,
    q15: [i32; N],
    seg_start: [f32; N],
    seg_end: [f32; N],
    desired: [f32; N],
    seg_step: u32,
    phase: u32,
    have_input: bool,
    measured_pos: [f32; N],
    measured_vel: [f32; N],
    have_measured: bool,
    last_obs_stamp: Option<Instant>,
    last_now: Option<Instant>,
    ticks_since_fresh: u32,
    fault: Option<Fault>,
    fault_mask: u32,
    mode: Mode,
    mode_ticks: u32,
    hold_target: [f32; N],
    ticks: u64,
    policy_steps: u64,
    external: bool,
    pending: Option<[f32; N]>,
    #[cfg(feature = "arm")]
    wrist: Option<crate::arm_safety::WristWorkspace>,
}

/// Largest |measured joint position| or |velocity| accepted (rad, m, rad/s, m/s).
const MEASURED_ABS_MAX: f32 = 1.0e4;

impl<'b, const N: usize, const MAX_W: usize> Controller<'b, N, MAX_W> {
    /// A controller with no policy, at rest at the safe pose until [`Controller::start`] or the
    /// first tick gives it the measured pose.
    #[must_use]
    pub const fn new(config: ControllerConfig, limits: SafetyLimits<N>) -> Self {
        const { assert!(N > 0 && MAX_W.is_multiple_of(64) && MAX_W > 0) };
        Controller {
            config,
            limits,
            kernel: VerifiedKernel::PORTABLE,
            blob: None,
            pos_lo: limits.position_min,
            pos_hi: limits.position_max,
            safe_pose: limits.safe_position,
            safety: SafetyState::new(limits.safe_position),
            started: false,
            scratch: InferenceScratch::new(),
            q15: [0; N],
            seg_start: [0.0; N],
            seg_end: [0.0; N],
            desired: [0.0; N],
            seg_step: 0,
            phase: 0,
            have_input: false,
            measured_pos: [0.0; N],
            measured_vel: [0.0; N],
            have_measured: false,
            last_obs_stamp: None,
            last_now: None,
            ticks_since_fresh: 0,
            fault: None,
            fault_mask: 0,
            mode: Mode::Inactive,
            mode_ticks: 0,
            hold_target: limits.safe_position,
            ticks: 0,
            policy_steps: 0,
            external: false,
            pending: None,
            #[cfg(feature = "arm")]
            wrist: None,
        }
    }

    fn update_bounds(&mut self) -> Result<(), LoadError> {
        self.limits.validate().map_err(LoadError::Limits)?;
        for j in 0..N {
            let (mut lo, mut hi) = self.limits.joint_bounds(j);
            if let Some(b) = &self.blob {
                let (bl, bh) = b.joint_limits(j);
                lo = lo.max(bl);
                hi = hi.min(bh);
            }
            if lo > hi {
                return Err(LoadError::LimitsDisjoint { joint: j });
            }
            self.pos_lo[j] = lo;
            self.pos_hi[j] = hi;
            self.safe_pose[j] = self.limits.safe_position[j].clamp(lo, hi);
        }
        Ok(())
    }

    /// Use `blob` from now on (the policy starts at the next tick with a fresh observation).
    ///
    /// # Errors
    /// Hands the blob back with the reason when its shape or limits do not fit this controller.
    #[allow(clippy::result_large_err)] // no alloc: the rejected blob comes back by value
    pub fn load_policy(&mut self, blob: PolicyBlob<'b>) -> Result<(), (LoadError, PolicyBlob<'b>)> {
        if blob.n_act() != N {
            return Err((
                LoadError::ActionWidth {
                    expected: N,
                    found: blob.n_act(),
                },
                blob,
            ));
        }
        if blob.max_width() > MAX_W {
            return Err((
                LoadError::ScratchTooSmall {
                    needed: blob.max_width(),
                },
                blob,
            ));
        }
        let previous = self.blob.replace(blob);
        if let Err(e) = self.update_bounds() {
            self.blob = previous;
            let _ = self.update_bounds();
            return Err((e, blob));
        }
        self.have_input = false;
        self.external = false;
        self.pending = None;
        self.mode = Mode::Inactive;
        Ok(())
    }

    /// Drives the controller from a policy it does not run itself — the diffusion sampler
    /// ([`crate::diffusion::DiffusionHost`]), whose work spans a policy period — instead of a
    /// loaded blob (which is unloaded): the targets handed to [`Self::submit_targets`] become the
    /// next segment's end at the start of a policy period, interpolated and passed through the
    /// safety layer on every tick exactly like a blob's output. Observations are then checked for
    /// shape by the host's policy, for finiteness and timestamps here.
    ///
    /// # Errors
    /// The safety limits are invalid.
    pub fn use_external_policy(&mut self) -> Result<(), LoadError> {
        self.blob = None;
        self.update_bounds()?;
        self.external = true;
        self.pending = None;
        self.have_input = false;
        self.mode = Mode::Inactive;
        Ok(())
    }

    /// Hands the external policy's next targets (rad or m, one per joint) to the controller; they
    /// are used at the start of the next policy period (a later call before then replaces them).
    /// Returns `false` and ignores them when no external policy is attached or a target is not
    /// finite.
    pub fn submit_targets(&mut self, targets: &[f32; N]) -> bool {
        if !self.external || !targets.iter().all(|t| t.is_finite()) {
            return false;
        }
        self.pending = Some(*targets);
        true
    }

    /// Latches `fault` as the controller's own checks do (for a host-side component that validates
    /// what the controller cannot, e.g. an observation outside the external policy's range).
    pub fn report_fault(&mut self, fault: Fault) {
        self.latch(fault);
    }

    /// The loaded policy, if any.
    #[must_use]
    pub fn policy(&self) -> Option<&PolicyBlob<'b>> {
        self.blob.as_ref()
    }

    /// Choose the inference kernel (CPUID check; call at configuration time).
    ///
    /// # Errors
    /// Hands the kernel back when this CPU cannot run it.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Result<(), Kernel> {
        self.kernel = kernel.verify()?;
        Ok(())
    }

    /// Use an already verified kernel.
    pub fn set_verified_kernel(&mut self, kernel: VerifiedKernel) {
        self.kernel = kernel;
    }

    /// The kernel in use.
    #[must_use]
    pub fn kernel(&self) -> Kernel {
        self.kernel.kernel()
    }

    /// Start (or restart) at rest at `position` (clamped into the limits): clears the
    /// interpolation state and the watchdog, keeps the policy and any latched fault.
    ///
    /// # Errors
    /// The safety limits are invalid.
    pub fn start(&mut self, now: Instant, position: &[f32; N]) -> Result<(), LimitsError> {
        self.update_bounds().map_err(|e| match e {
            LoadError::Limits(l) => l,
            _ => LimitsError::EmptyRange,
        })?;
        let mut p = [0f32; N];
        for j in 0..N {
            let v = if position[j].is_finite() {
                position[j]
            } else {
                self.safe_pose[j]
            };
            p[j] = v.clamp(self.pos_lo[j], self.pos_hi[j]);
        }
        self.safety = SafetyState::new(p);
        self.desired = p;
        self.hold_target = p;
        self.seg_start = p;
        self.seg_end = p;
        self.seg_step = self.config.policy_period_ticks;
        self.phase = 0;
        self.ticks_since_fresh = 0;
        self.last_now = Some(now);
        self.mode = Mode::Inactive;
        self.mode_ticks = 0;
        self.started = true;
        Ok(())
    }

    /// The latched fault (the first since the last clear), if any.
    #[must_use]
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// Every fault seen since the last clear, as a mask of [`Fault::bit`]s.
    #[must_use]
    pub fn fault_mask(&self) -> u32 {
        self.fault_mask
    }

    /// Clear the latched fault; the policy resumes on the next fresh observation.
    pub fn clear_fault(&mut self) {
        self.fault = None;
        self.fault_mask = 0;
        self.ticks_since_fresh = 0;
    }

    /// Current mode.
    #[must_use]
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Ticks run since construction.
    #[must_use]
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Policy evaluations since construction.
    #[must_use]
    pub fn policy_steps(&self) -> u64 {
        self.policy_steps
    }

    /// Keeps the arm's wrist inside a box of the arm's base frame (UniDexFPM's arm + hand rig):
    /// after the per-joint safety filter, each tick's step of the arm joints is shortened so that
    /// the wrist stays inside (or, from outside, gets no farther out); a shortened step sets
    /// [`LimitFlags::WORKSPACE`]. `None` removes it. Refused (and nothing changed) when the joint
    /// indices or the box are invalid.
    #[cfg(feature = "arm")]
    pub fn set_wrist_workspace(
        &mut self,
        wrist: Option<crate::arm_safety::WristWorkspace>,
    ) -> Result<(), crate::arm_safety::WristWorkspaceError> {
        if let Some(w) = &wrist {
            w.validate(N)?;
        }
        self.wrist = wrist;
        Ok(())
    }

    /// The safety limits.
    #[must_use]
    pub fn limits(&self) -> &SafetyLimits<N> {
        &self.limits
    }

    /// Effective position bounds `(min, max)` (safety limits ∩ workspace ∩ policy limits).
    #[must_use]
    pub fn position_bounds(&self) -> (&[f32; N], &[f32; N]) {
        (&self.pos_lo, &self.pos_hi)
    }

    /// The last command's position (rad or m).
    #[must_use]
    pub fn safety_position(&self) -> &[f32; N] {
        self.safety.position()
    }

    /// Configuration.
    #[must_use]
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    fn latch(&mut self, f: Fault) {
        if self.fault.is_none() {
            self.fault = Some(f);
        }
        self.fault_mask |= f.bit();
    }

    /// Validate `obs`; store it when fresh. Returns whether it was accepted as fresh.
    fn accept(&mut self, now: Instant, obs: &Observation<'_>) -> bool {
        let jp = obs.joint_position;
        let jv = obs.joint_velocity;
        let n_obs_ok = self
            .blob
            .as_ref()
            .is_none_or(|b| obs.values.len() == b.n_obs());
        if !n_obs_ok || !(jp.is_empty() || jp.len() == N) || jv.len() != jp.len() {
            self.latch(Fault::ObservationShape);
            return false;
        }
        match self.last_obs_stamp {
            Some(s) if obs.stamp < s => {
                self.latch(Fault::OutOfOrderTimestamp);
                return false;
            }
            Some(s) if obs.stamp == s => return false,
            _ => {}
        }
        if obs.stamp > now {
            self.latch(Fault::FutureTimestamp);
            return false;
        }
        if now.nanos_since(obs.stamp) > self.config.max_observation_age_ns {
            return false;
        }
        let all_finite = |s: &[f32]| s.iter().all(|v| v.is_finite());
        if !(all_finite(obs.values) && all_finite(jp) && all_finite(jv)) {
            self.latch(Fault::NonFiniteObservation);
            return false;
        }
        let in_range = match &self.blob {
            Some(b) => obs.values.iter().enumerate().all(|(i, &v)| {
                let (lo, hi) = b.obs_range(i);
                v >= lo && v <= hi
            }),
            None => true,
        };
        let measured_ok = jp.iter().chain(jv).all(|v| v.abs() <= MEASURED_ABS_MAX);
        if !(in_range && measured_ok) {
            self.latch(Fault::ObservationOutOfRange);
            return false;
        }
        self.last_obs_stamp = Some(obs.stamp);
        if let Some(b) = &self.blob {
            // Shapes were checked above and at load, so this cannot fail.
            self.have_input = self.scratch.load_observation(b, obs.values).is_ok();
        }
        if jp.len() == N {
            self.measured_pos.copy_from_slice(jp);
            self.measured_vel.copy_from_slice(jv);
            self.have_measured = true;
        }
        true
    }

    fn enter(&mut self, mode: Mode) {
        self.mode = mode;
        self.mode_ticks = 0;
        match mode {
            Mode::Policy => {
                let p = *self.safety.position();
                self.desired = p;
                self.seg_start = p;
                self.seg_end = p;
                self.seg_step = self.config.policy_period_ticks;
                self.phase = 0;
            }
            Mode::Hold | Mode::Inactive => self.hold_target = *self.safety.position(),
            Mode::SafeRamp => self.desired = *self.safety.position(),
        }
    }

    /// Read `clock` and run one tick.
    pub fn tick_with<C: Clock>(&mut self, clock: &C, obs: &Observation<'_>) -> Command<N> {
        self.tick(clock.now(), obs)
    }

    /// Run one tick at time `now`. Never allocates, never panics; the command is always inside
    /// the safety limits. (If the limits themselves fail [`SafetyLimits::validate`] the
    /// controller never starts and echoes the measured or safe pose with `Mode::Inactive`;
    /// [`Controller::start`] reports that case as an error.)
    pub fn tick(&mut self, now: Instant, obs: &Observation<'_>) -> Command<N> {
        self.ticks += 1;
        if let Some(last) = self.last_now {
            if now < last {
                self.latch(Fault::ClockWentBackwards);
            }
        }
        self.last_now = Some(self.last_now.map_or(now, |l| l.max(now)));
        let fresh = self.accept(now, obs);
        if !self.started {
            let mut p = self.limits.safe_position;
            if self.have_measured {
                p = self.measured_pos;
            }
            if let Err(e) = self.start(now, &p) {
                let _ = e;
                return self.inactive_command(now, &p);
            }
        }
        if fresh {
            self.ticks_since_fresh = 0;
        } else {
            self.ticks_since_fresh = self.ticks_since_fresh.saturating_add(1);
        }
        if self.mode == Mode::Policy && self.ticks_since_fresh > self.config.stale_after_ticks {
            self.latch(Fault::StaleObservation);
        }

        let policy_ok = (self.blob.is_some() || self.external) && self.fault.is_none();
        match self.mode {
            Mode::Policy if !policy_ok => self.enter(if self.fault.is_some() {
                Mode::Hold
            } else {
                Mode::Inactive
            }),
            Mode::Inactive | Mode::Hold | Mode::SafeRamp if policy_ok => self.enter(Mode::Policy),
            Mode::Inactive if self.fault.is_some() => self.enter(Mode::Hold),
            Mode::Hold if self.mode_ticks >= self.config.hold_ticks => self.enter(Mode::SafeRamp),
            _ => {}
        }
        self.mode_ticks = self.mode_ticks.saturating_add(1);

        let dt = self.config.dt();
        let mut policy_step = false;
        match self.mode {
            Mode::Policy => policy_step = self.policy_tick(),
            Mode::Hold | Mode::Inactive => self.desired = self.hold_target,
            Mode::SafeRamp => {
                for j in 0..N {
                    let step = self.limits.ramp_velocity[j] * dt;
                    let d = self.desired[j];
                    let s = self.safe_pose[j];
                    self.desired[j] = if s > d {
                        (d + step).min(s)
                    } else {
                        (d - step).max(s)
                    };
                }
            }
        }
        let measured = if self.have_measured {
            Some((&self.measured_pos, &self.measured_vel))
        } else {
            None
        };
        #[cfg(feature = "arm")]
        let before = self.safety;
        #[allow(unused_mut)]
        let mut limited = self.safety.step(
            &self.limits,
            &self.pos_lo,
            &self.pos_hi,
            &self.desired,
            measured,
            dt,
            self.config.projection_iterations,
        );
        #[cfg(feature = "arm")]
        if let Some(w) = &self.wrist {
            let (from, to) = (
                w.arm_joints(before.position()),
                w.arm_joints(self.safety.position()),
            );
            let alpha = w.admissible_fraction(&from, &to);
            if alpha < 1.0 {
                self.safety
                    .shorten_step(&before, &w.joints, alpha as f32, dt);
                limited.insert(LimitFlags::WORKSPACE);
            }
        }
        Command {
            stamp: now,
            position: *self.safety.position(),
            velocity: *self.safety.velocity(),
            mode: self.mode,
            limited,
            fault: self.fault,
            policy_step,
        }
    }

    fn policy_tick(&mut self) -> bool {
        let k = self.config.policy_period_ticks.max(1);
        let mut ran = false;
        if self.phase == 0 && self.external {
            if let Some(target) = self.pending.take() {
                self.seg_start = self.desired;
                self.seg_end = target;
                self.seg_step = 0;
                self.policy_steps += 1;
                ran = true;
            }
        } else if self.phase == 0 && self.have_input {
            if let Some(blob) = &self.blob {
                if self.scratch.run(blob, self.kernel, &mut self.q15).is_ok() {
                    let mut target = [0f32; N];
                    dequantise_action(blob, &self.q15, &mut target);
                    self.seg_start = self.desired;
                    self.seg_end = target;
                    self.seg_step = 0;
                    self.policy_steps += 1;
                    ran = true;
                }
            }
            self.have_input = false;
        }
        self.phase = (self.phase + 1) % k;
        if self.seg_step < k {
            self.seg_step += 1;
        }
        let t = self.seg_step as f32 / k as f32;
        for j in 0..N {
            self.desired[j] = self.seg_start[j] + (self.seg_end[j] - self.seg_start[j]) * t;
        }
        ran
    }

    fn inactive_command(&self, now: Instant, p: &[f32; N]) -> Command<N> {
        Command {
            stamp: now,
            position: *p,
            velocity: [0.0; N],
            mode: Mode::Inactive,
            limited: LimitFlags::NONE,
            fault: self.fault,
            policy_step: false,
        }
    }
}
