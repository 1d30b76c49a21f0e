//! Static safety limits of the hand/arm the controller drives.

/// Most coupling halfspaces a [`SafetyLimits`] holds.
pub const MAX_COUPLINGS: usize = 16;

/// A linear inequality between two joints: `a_i · q[i] + a_j · q[j] ≤ bound` (e.g. a distal
/// finger joint that may not bend further than its proximal neighbour allows).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coupling {
    /// First joint index.
    pub i: u16,
    /// Second joint index.
    pub j: u16,
    /// Coefficient of `q[i]`.
    pub a_i: f32,
    /// Coefficient of `q[j]`.
    pub a_j: f32,
    /// Right-hand side (joint units).
    pub bound: f32,
}

impl Coupling {
    /// An unused slot (`0 ≤ 1`).
    pub const UNUSED: Coupling = Coupling {
        i: 0,
        j: 0,
        a_i: 0.0,
        a_j: 0.0,
        bound: 1.0,
    };
}

/// Axis-aligned box for the hand-root translation (m, world frame), e.g. `min[2]` = table
/// height plus a margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    /// Action indices of the root x, y, z translation.
    pub axes: [u16; 3],
    /// Lower corner (m).
    pub min: [f32; 3],
    /// Upper corner (m).
    pub max: [f32; 3],
}

/// Why a [`SafetyLimits`] is unusable.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum LimitsError {
    /// A limit is NaN, or a bound that must be finite is infinite.
    NonFinite,
    /// `min > max` for a position or workspace range (after intersecting every source).
    EmptyRange,
    /// A velocity, acceleration or ramp velocity is not positive.
    NonPositiveRate,
    /// A joint index is out of range, or coefficients are both zero.
    BadIndex,
    /// The safe pose lies outside the position limits.
    SafePoseOutside,
}

/// Limits applied to every command, whatever its source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyLimits<const N: usize> {
    /// Joint position lower limits (rad or m).
    pub position_min: [f32; N],
    /// Joint position upper limits (rad or m).
    pub position_max: [f32; N],
    /// Joint speed limits (rad/s or m/s, > 0).
    pub velocity_max: [f32; N],
    /// Joint acceleration limits (rad/s² or m/s², > 0).
    pub acceleration_max: [f32; N],
    /// Joint effort limits (N·m or N); `f32::INFINITY` disables.
    pub effort_max: [f32; N],
    /// Position gain of the joint's PD controller (N·m/rad or N/m); `0` disables effort limiting.
    /// The estimated effort is `kp · (q_cmd - q_meas) - kd · qd_meas`.
    pub stiffness: [f32; N],
    /// Damping of the joint's PD controller (N·m·s/rad or N·s/m).
    pub damping: [f32; N],
    /// Pose to ramp to when the watchdog or a fault stops the policy (rad or m).
    pub safe_position: [f32; N],
    /// Speed of the ramp to the safe pose (rad/s or m/s, > 0, at most `velocity_max`).
    pub ramp_velocity: [f32; N],
    /// Box the hand root must stay in.
    pub workspace: Workspace,
    /// Largest speed of the root translation as a 3-vector (m/s); `f32::INFINITY` disables.
    pub cartesian_speed_max: f32,
    /// Coupling halfspaces (the first `coupling_count` are used).
    pub couplings: [Coupling; MAX_COUPLINGS],
    /// Number of used couplings.
    pub coupling_count: usize,
}

impl<const N: usize> SafetyLimits<N> {
    /// Limits with the given position, velocity and acceleration bounds; no effort, workspace,
    /// Cartesian or coupling limits; safe pose at the middle of the range; ramp at a quarter of
    /// the velocity limit.
    #[must_use]
    pub const fn new(
        position_min: [f32; N],
        position_max: [f32; N],
        velocity_max: [f32; N],
        acceleration_max: [f32; N],
    ) -> Self {
        let mut safe_position = [0.0; N];
        let mut ramp_velocity = [0.0; N];
        let mut j = 0;
        while j < N {
            safe_position[j] = 0.5 * (position_min[j] + position_max[j]);
            ramp_velocity[j] = 0.25 * velocity_max[j];
            j += 1;
        }
        SafetyLimits {
            position_min,
            position_max,
            velocity_max,
            acceleration_max,
            effort_max: [f32::INFINITY; N],
            stiffness: [0.0; N],
            damping: [0.0; N],
            safe_position,
            ramp_velocity,
            workspace: Workspace {
                axes: [0, 1, 2],
                min: [f32::NEG_INFINITY; 3],
                max: [f32::INFINITY; 3],
            },
            cartesian_speed_max: f32::INFINITY,
            couplings: [Coupling::UNUSED; MAX_COUPLINGS],
            coupling_count: 0,
        }
    }

    /// Set the effort limits and the PD gains used to estimate effort.
    #[must_use]
    pub const fn with_effort(
        mut self,
        effort_max: [f32; N],
        stiffness: [f32; N],
        damping: [f32; N],
    ) -> Self {
        self.effort_max = effort_max;
        self.stiffness = stiffness;
        self.damping = damping;
        self
    }

    /// Set the hand-root workspace box.
    #[must_use]
    pub const fn with_workspace(mut self, workspace: Workspace) -> Self {
        self.workspace = workspace;
        self
    }

    /// Set the Cartesian speed limit of the root translation (m/s).
    #[must_use]
    pub const fn with_cartesian_speed(mut self, speed_max: f32) -> Self {
        self.cartesian_speed_max = speed_max;
        self
    }

    /// Set the safe pose and the ramp speed towards it.
    #[must_use]
    pub const fn with_safe_pose(
        mut self,
        safe_position: [f32; N],
        ramp_velocity: [f32; N],
    ) -> Self {
        self.safe_position = safe_position;
        self.ramp_velocity = ramp_velocity;
        self
    }

    /// Add a coupling halfspace (ignored beyond [`MAX_COUPLINGS`]; `validate` reports it).
    #[must_use]
    pub const fn with_coupling(mut self, c: Coupling) -> Self {
        if self.coupling_count < MAX_COUPLINGS {
            self.couplings[self.coupling_count] = c;
        }
        self.coupling_count += 1;
        self
    }

    /// The used couplings.
    #[must_use]
    pub fn active_couplings(&self) -> &[Coupling] {
        &self.couplings[..self.coupling_count.min(MAX_COUPLINGS)]
    }

    /// Position bounds of joint `j` after intersecting with the workspace box.
    #[must_use]
    pub fn joint_bounds(&self, j: usize) -> (f32, f32) {
        let (mut lo, mut hi) = (self.position_min[j], self.position_max[j]);
        for (k, &axis) in self.workspace.axes.iter().enumerate() {
            if axis as usize == j {
                lo = lo.max(self.workspace.min[k]);
                hi = hi.min(self.workspace.max[k]);
            }
        }
        (lo, hi)
    }

    /// Check that the limits are usable.
    ///
    /// # Errors
    /// The first [`LimitsError`] found.
    pub fn validate(&self) -> Result<(), LimitsError> {
        for j in 0..N {
            let (lo, hi) = self.joint_bounds(j);
            let finite = [
                lo,
                hi,
                self.safe_position[j],
                self.stiffness[j],
                self.damping[j],
            ];
            if finite.iter().any(|v| !v.is_finite()) || self.effort_max[j].is_nan() {
                return Err(LimitsError::NonFinite);
            }
            if lo > hi {
                return Err(LimitsError::EmptyRange);
            }
            let rates = [
                self.velocity_max[j],
                self.acceleration_max[j],
                self.ramp_velocity[j],
            ];
            if rates.iter().any(|&r| !(r > 0.0 && r.is_finite())) || self.effort_max[j] < 0.0 {
                return Err(LimitsError::NonPositiveRate);
            }
            if self.stiffness[j] < 0.0 || self.damping[j] < 0.0 {
                return Err(LimitsError::NonPositiveRate);
            }
            if !(lo..=hi).contains(&self.safe_position[j]) {
                return Err(LimitsError::SafePoseOutside);
            }
        }
        let axes = self.workspace.axes;
        if axes.iter().any(|&a| a as usize >= N)
            || axes[0] == axes[1]
            || axes[1] == axes[2]
            || axes[0] == axes[2]
        {
            return Err(LimitsError::BadIndex);
        }
        if self.cartesian_speed_max.is_nan() || self.cartesian_speed_max <= 0.0 {
            return Err(LimitsError::NonPositiveRate);
        }
        if self.coupling_count > MAX_COUPLINGS {
            return Err(LimitsError::BadIndex);
        }
        for c in self.active_couplings() {
            if c.i as usize >= N
                || c.j as usize >= N
                || c.i == c.j
                || (c.a_i == 0.0 && c.a_j == 0.0)
            {
                return Err(LimitsError::BadIndex);
            }
            if !(c.a_i.is_finite() && c.a_j.is_finite() && c.bound.is_finite()) {
                return Err(LimitsError::NonFinite);
            }
        }
        Ok(())
    }
}
