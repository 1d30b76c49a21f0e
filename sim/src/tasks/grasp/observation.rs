//! Observation layout: the robot state of UniDexGrasp++ Table 4, the object state
//! of B.1, and a slot for the 64-d geometry feature z of the frozen point-cloud encoder.
//!
//! | range     | size | content (world frame, SI units)                        |
//! |-----------|------|--------------------------------------------------------|
//! | 0..18     | 18   | q: finger joint positions (rad), URDF order            |
//! | 18..36    | 18   | q̇: finger joint velocities (rad/s)                    |
//! | 36..60    | 24   | τ_dof: root force (N, 3), root torque (N m, 3), finger PD torques (N m, 18) |
//! | 60..75    | 15   | fingertip positions (m), FF MF RF LF TH × xyz          |
//! | 75..95    | 20   | fingertip orientations, quaternion xyzw × 5            |
//! | 95..110   | 15   | fingertip linear velocities (m/s)                      |
//! | 110..125  | 15   | fingertip angular velocities (rad/s)                   |
//! | 125..140  | 15   | fingertip contact forces (N)                           |
//! | 140..155  | 15   | fingertip contact torques about the tip (N m)          |
//! | 155..158  | 3    | hand root (wrist) position (m)                         |
//! | 158..167  | 9    | hand root orientation, 3×3 rotation, row-major         |
//! | 167..191  | 24   | previous action in (-1, 1)                             |
//! | 191..194  | 3    | object position (m)                                    |
//! | 194..203  | 9    | object orientation, 3×3 rotation, row-major            |
//! | 203..206  | 3    | object linear velocity (m/s)                           |
//! | 206..209  | 3    | object angular velocity (rad/s)                        |
//! | 209..273  | 64   | z: geometry feature of P_{t=0} (zeros until set)       |

use std::ops::Range;

/// Number of actuators: 6 for the hand root and 18 finger joints (B.1).
pub const ACTION_DIM: usize = 24;
/// Number of finger joints.
pub const NUM_FINGER_JOINTS: usize = 18;
/// Size of the geometry feature z.
pub const GEOMETRY_DIM: usize = 64;

/// Index ranges of every observation block.
pub mod layout {
    use super::Range;
    /// q.
    pub const JOINT_POS: Range<usize> = 0..18;
    /// q̇.
    pub const JOINT_VEL: Range<usize> = 18..36;
    /// τ_dof.
    pub const DOF_FORCE: Range<usize> = 36..60;
    /// Fingertip positions.
    pub const TIP_POS: Range<usize> = 60..75;
    /// Fingertip orientations.
    pub const TIP_ROT: Range<usize> = 75..95;
    /// Fingertip linear velocities.
    pub const TIP_LINVEL: Range<usize> = 95..110;
    /// Fingertip angular velocities.
    pub const TIP_ANGVEL: Range<usize> = 110..125;
    /// Fingertip forces.
    pub const TIP_FORCE: Range<usize> = 125..140;
    /// Fingertip torques.
    pub const TIP_TORQUE: Range<usize> = 140..155;
    /// Root position.
    pub const ROOT_POS: Range<usize> = 155..158;
    /// Root rotation matrix.
    pub const ROOT_ROT: Range<usize> = 158..167;
    /// Previous action.
    pub const LAST_ACTION: Range<usize> = 167..191;
    /// Robot state R_t (Table 4) as a whole.
    pub const ROBOT: Range<usize> = 0..191;
    /// Object position.
    pub const OBJ_POS: Range<usize> = 191..194;
    /// Object rotation matrix.
    pub const OBJ_ROT: Range<usize> = 194..203;
    /// Object linear velocity.
    pub const OBJ_LINVEL: Range<usize> = 203..206;
    /// Object angular velocity.
    pub const OBJ_ANGVEL: Range<usize> = 206..209;
    /// Object state O_t as a whole.
    pub const OBJECT: Range<usize> = 191..209;
    /// Geometry feature z.
    pub const GEOMETRY: Range<usize> = 209..273;
}

/// Total observation size.
pub const OBS_DIM: usize = 273;

#[cfg(test)]
mod tests {
    use super::layout::*;

    #[test]
    fn blocks_tile_the_observation_with_table4_sizes() {
        let blocks = [
            (JOINT_POS, 18),
            (JOINT_VEL, 18),
            (DOF_FORCE, 24),
            (TIP_POS, 15),
            (TIP_ROT, 20),
            (TIP_LINVEL, 15),
            (TIP_ANGVEL, 15),
            (TIP_FORCE, 15),
            (TIP_TORQUE, 15),
            (ROOT_POS, 3),
            (ROOT_ROT, 9),
            (LAST_ACTION, 24),
            (OBJ_POS, 3),
            (OBJ_ROT, 9),
            (OBJ_LINVEL, 3),
            (OBJ_ANGVEL, 3),
            (GEOMETRY, 64),
        ];
        let mut next = 0;
        for (r, n) in blocks {
            assert_eq!(r.start, next);
            assert_eq!(r.len(), n);
            next = r.end;
        }
        assert_eq!(next, super::OBS_DIM);
    }
}
