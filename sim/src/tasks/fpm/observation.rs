//! The FPM teacher observation: UniDexFPM Table I, on this project's 26-joint rig (6 arm joints,
//! 2 wrist joints and 18 finger joints, where the paper's Shadow rig has 30), so 200 values where
//! the paper has 208. Every block is clipped to ±5 (no running normaliser, as in the release).
//!
//! | range     | size | content                                                               |
//! |-----------|------|-----------------------------------------------------------------------|
//! | 0..7      | 7    | palm pose in the world: position (m), quaternion xyzw                 |
//! | 7..33     | 26   | joint positions normalised to [−1, 1] by their limits: arm 6, wrist 2, fingers 18 |
//! | 33..59    | 26   | joint velocities × 0.2 (rad/s), same order                            |
//! | 59..74    | 15   | fingertip positions in the palm frame (m), FF MF RF LF TH × xyz       |
//! | 74..94    | 20   | fingertip orientations in the palm frame, quaternion xyzw × 5         |
//! | 94..124   | 30   | fingertip linear (m/s) then angular (rad/s) velocities, world frame, 5 × 6 |
//! | 124..131  | 7    | object pose in the palm frame: position (m), quaternion xyzw          |
//! | 131..138  | 7    | object pose in the world: position (m), quaternion xyzw               |
//! | 138..141  | 3    | object linear velocity (m/s)                                          |
//! | 141..144  | 3    | object angular velocity × 0.2 (rad/s)                                 |
//! | 144..169  | 25   | goal: object position (3) and quaternion (4) in the palm frame, finger joints (18) |
//! | 169..194  | 25   | errors: goal − current position (3), q_goal ⊗ q_obj* (4), goal − current finger joints (18) |
//! | 194..200  | 6    | object bounding box in its own frame: lower corner, upper corner (m)  |

use std::ops::Range;

/// Arm joints.
pub const ARM_JOINTS: usize = 6;
/// Wrist joints between the flange and the palm.
pub const WRIST_JOINTS: usize = 2;
/// Actuated joints of the rig (arm, wrist, fingers).
pub const RIG_JOINTS: usize = ARM_JOINTS + WRIST_JOINTS + super::FINGER_JOINTS;
/// Teacher observation size.
pub const FPM_OBS_DIM: usize = 200;
/// Action size: wrist pose delta (6) and hand joint-target deltas (wrist 2, fingers 18).
pub const FPM_ACTION_DIM: usize = 6 + WRIST_JOINTS + super::FINGER_JOINTS;
/// Every entry is clipped to ±this.
pub const OBS_CLIP: f32 = 5.0;

/// Index ranges of every observation block.
pub mod layout {
    use super::Range;
    /// Palm pose.
    pub const PALM_POSE: Range<usize> = 0..7;
    /// Normalised joint positions.
    pub const JOINT_POS: Range<usize> = 7..33;
    /// Scaled joint velocities.
    pub const JOINT_VEL: Range<usize> = 33..59;
    /// Fingertip positions (palm frame).
    pub const TIP_POS: Range<usize> = 59..74;
    /// Fingertip quaternions (palm frame).
    pub const TIP_ROT: Range<usize> = 74..94;
    /// Fingertip velocities.
    pub const TIP_VEL: Range<usize> = 94..124;
    /// Object pose in the palm frame.
    pub const OBJECT_IN_PALM: Range<usize> = 124..131;
    /// Object pose in the world.
    pub const OBJECT_POSE: Range<usize> = 131..138;
    /// Object linear velocity.
    pub const OBJECT_LINVEL: Range<usize> = 138..141;
    /// Object angular velocity × 0.2.
    pub const OBJECT_ANGVEL: Range<usize> = 141..144;
    /// The goal.
    pub const GOAL: Range<usize> = 144..169;
    /// The goal errors.
    pub const ERRORS: Range<usize> = 169..194;
    /// Object bounding box.
    pub const BBOX: Range<usize> = 194..200;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_blocks_tile_the_observation() {
        let blocks = [
            layout::PALM_POSE,
            layout::JOINT_POS,
            layout::JOINT_VEL,
            layout::TIP_POS,
            layout::TIP_ROT,
            layout::TIP_VEL,
            layout::OBJECT_IN_PALM,
            layout::OBJECT_POSE,
            layout::OBJECT_LINVEL,
            layout::OBJECT_ANGVEL,
            layout::GOAL,
            layout::ERRORS,
            layout::BBOX,
        ];
        let mut at = 0;
        for b in blocks {
            assert_eq!(b.start, at);
            at = b.end;
        }
        assert_eq!(at, FPM_OBS_DIM);
        assert_eq!(layout::JOINT_POS.len(), RIG_JOINTS);
        assert_eq!(FPM_ACTION_DIM, 26);
    }
}
