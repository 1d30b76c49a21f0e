//! One observation as handed to [`crate::Controller::tick`].

use crate::Instant;

/// An observation borrowed from the host.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// When the observation was measured. A timestamp equal to the last accepted one means
    /// "nothing new"; an older one is rejected as out of order.
    pub stamp: Instant,
    /// The policy input (`n_obs` floats in the units the policy was trained with).
    pub values: &'a [f32],
    /// Measured joint positions (`N` values, rad or m), or empty when not available. Used for
    /// effort limiting and as the start pose.
    pub joint_position: &'a [f32],
    /// Measured joint velocities (`N` values, rad/s or m/s), or empty; must have the same
    /// length as `joint_position` (otherwise [`crate::Fault::ObservationShape`]).
    pub joint_velocity: &'a [f32],
}
