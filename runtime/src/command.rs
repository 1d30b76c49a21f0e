//! What the controller sends to the joint controllers each tick.

use crate::{Fault, Instant, LimitFlags};

/// What produced the command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Mode {
    /// No policy loaded (or not started): holding the current command.
    Inactive,
    /// Following the policy (interpolated between policy steps).
    Policy,
    /// Watchdog or fault: holding the last command (decelerating within the limits).
    Hold,
    /// Watchdog or fault, after the hold time: ramping to the safe pose within the rate limits.
    SafeRamp,
}

impl Mode {
    /// Stable code for the C ABI.
    #[must_use]
    pub const fn code(self) -> u32 {
        match self {
            Mode::Inactive => 0,
            Mode::Policy => 1,
            Mode::Hold => 2,
            Mode::SafeRamp => 3,
        }
    }
}

/// One tick's joint command (`N` joints: 6 hand-root DOF then finger joints for the grasping
/// hand). Always inside the [`crate::SafetyLimits`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command<const N: usize> {
    /// Tick time this command is for.
    pub stamp: Instant,
    /// Position targets (rad for revolute joints, m for the root translation).
    pub position: [f32; N],
    /// Velocity of the command, `(position - previous position) / dt` (rad/s or m/s).
    pub velocity: [f32; N],
    /// Source of the command.
    pub mode: Mode,
    /// Limits that shaped this command.
    pub limited: LimitFlags,
    /// The latched fault, if any.
    pub fault: Option<Fault>,
    /// Whether the policy was evaluated on this tick.
    pub policy_step: bool,
}
