//! UniDexFPM's goal errors, success test and rewards (paper sec. III-A/B, eqs. 2-8).
//!
//! The goal `g` is the object's pose in the palm frame (position, orientation) and the 18 finger
//! joint angles of a functional grasp. With the object's current pose in the palm frame and the
//! current finger joints:
//!
//! - φ_p = ‖o_p − g_p‖ (m, eq. 2); φ_j = ‖J_f − g_j‖ (rad, L2 over the 18 joints, eq. 4);
//! - φ_θ = 2·asin(min(1, ‖vec(o_q ⊗ g_q⁻¹)‖)) (rad): the angle of the relative rotation. The paper's
//!   eq. 3 prints the 4th (w) component, whose asin is not that angle (it is π − θ for a small
//!   rotation θ, with the release's xyzw order); the release uses the vector part, as here;
//! - success: φ_p ≤ ε_p, φ_θ ≤ ε_θ and φ_j ≤ ε_j at the same step (1 cm, 0.1 rad, 0.2 rad, sec. V);
//! - r̃ = ε/(φ + ε) per criterion (eq. 5), in (0, 1];
//! - mutual: r_dist = min(r̃_p, r̃_θ, r̃_j)·(w_p r̃_p + w_θ r̃_θ + w_j r̃_j) (eq. 6), w = 3 each;
//!   PPO-Sum drops the min factor;
//! - r = r_dist + w_ap·r_ap + w_succ·[success] (eq. 8), w_ap = −0.01 on the arm (wrist) action:
//!   r_ap = ‖a_b‖ in the paper (eq. 7), ‖a_b‖² in the release; w_succ = 800.

use serde::{Deserialize, Serialize};

/// Finger joints of the goal grasp (the Shadow hand's 18 actuated finger joints).
pub const FINGER_JOINTS: usize = 18;

/// A pose of the object in the palm frame and the finger joints: the goal, or the current state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FpmPose {
    /// Object position in the palm frame (m).
    pub position: [f32; 3],
    /// Object orientation in the palm frame, a unit quaternion `[x, y, z, w]`.
    pub rotation: [f32; 4],
    /// Finger joint angles (rad).
    pub joints: [f32; FINGER_JOINTS],
}

/// The three goal errors of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalErrors {
    /// φ_p (m).
    pub position: f32,
    /// φ_θ (rad, in [0, π]).
    pub rotation: f32,
    /// φ_j (rad).
    pub joints: f32,
}

/// φ_p, φ_θ and φ_j of `state` against `goal` (eqs. 2-4, φ_θ from the vector part).
pub fn goal_errors(state: &FpmPose, goal: &FpmPose) -> GoalErrors {
    let norm = |v: &mut dyn Iterator<Item = f32>| v.map(|x| x * x).sum::<f32>().sqrt();
    let position = norm(&mut (0..3).map(|i| state.position[i] - goal.position[i]));
    let joints = norm(&mut (0..FINGER_JOINTS).map(|i| state.joints[i] - goal.joints[i]));
    // vec(q ⊗ g*) = w_g·v_q − w_q·v_g − v_q × v_g (Hamilton product, g* the conjugate).
    let ([qx, qy, qz, qw], [gx, gy, gz, gw]) = (state.rotation, goal.rotation);
    let cross = [qy * gz - qz * gy, qz * gx - qx * gz, qx * gy - qy * gx];
    let v = [
        gw * qx - qw * gx - cross[0],
        gw * qy - qw * gy - cross[1],
        gw * qz - qw * gz - cross[2],
    ];
    let s = norm(&mut v.into_iter()).min(1.0);
    GoalErrors {
        position,
        rotation: 2.0 * s.asin(),
        joints,
    }
}

/// Which distance reward.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FpmRewardKind {
    /// The mutual reward (eq. 6): the weighted sum scaled by the smallest r̃.
    #[default]
    Mutual,
    /// PPO-Sum, the paper's baseline: the weighted sum alone.
    Sum,
}

/// How the arm action is penalised.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmPenalty {
    /// `‖a_b‖²`, the release's (default: the code that produced the published numbers).
    #[default]
    SquaredNorm,
    /// `‖a_b‖`, the paper's eq. 7.
    Norm,
}

/// The reward's settings (the paper's values by default).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FpmRewardConfig {
    /// Mutual or PPO-Sum.
    pub kind: FpmRewardKind,
    /// ε_p (m), both the success threshold and eq. 5's scale. Default 0.01.
    pub eps_position: f32,
    /// ε_θ (rad). Default 0.1.
    pub eps_rotation: f32,
    /// ε_j (rad). Default 0.2.
    pub eps_joints: f32,
    /// w_p, w_θ, w_j. Default 3 each.
    pub weights: [f32; 3],
    /// w_ap. Default −0.01.
    pub arm_penalty_weight: f32,
    /// r_ap's form.
    pub arm_penalty: ArmPenalty,
    /// w_succ, paid on a step that meets the success test. Default 800.
    pub success_weight: f32,
}

impl Default for FpmRewardConfig {
    fn default() -> Self {
        FpmRewardConfig {
            kind: FpmRewardKind::Mutual,
            eps_position: 0.01,
            eps_rotation: 0.1,
            eps_joints: 0.2,
            weights: [3.0; 3],
            arm_penalty_weight: -0.01,
            arm_penalty: ArmPenalty::SquaredNorm,
            success_weight: 800.0,
        }
    }
}

/// One step's reward with its components (each logged on its own).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FpmReward {
    /// The goal errors.
    pub errors: GoalErrors,
    /// r̃_p, r̃_θ, r̃_j (eq. 5).
    pub normalized: [f32; 3],
    /// The scale of eq. 6: min r̃ (1 for PPO-Sum).
    pub scale: f32,
    /// r_dist (eq. 6, or the plain sum).
    pub distance: f32,
    /// r_ap (eq. 7 or its square), before its weight.
    pub arm_penalty: f32,
    /// The success test of this step.
    pub success: bool,
    /// r (eq. 8).
    pub total: f32,
}

/// The reward of a step that reaches `state` with arm (wrist) action `arm_action` (the 6 pose-delta
/// channels in [−1, 1]).
pub fn fpm_reward(
    cfg: &FpmRewardConfig,
    state: &FpmPose,
    goal: &FpmPose,
    arm_action: &[f32; 6],
) -> FpmReward {
    let errors = goal_errors(state, goal);
    let psi = |phi: f32, eps: f32| eps / (phi + eps);
    let normalized = [
        psi(errors.position, cfg.eps_position),
        psi(errors.rotation, cfg.eps_rotation),
        psi(errors.joints, cfg.eps_joints),
    ];
    let sum: f32 = cfg.weights.iter().zip(normalized).map(|(w, r)| w * r).sum();
    let scale = match cfg.kind {
        FpmRewardKind::Mutual => normalized.into_iter().fold(f32::INFINITY, f32::min),
        FpmRewardKind::Sum => 1.0,
    };
    let distance = scale * sum;
    let sq: f32 = arm_action.iter().map(|a| a * a).sum();
    let arm_penalty = match cfg.arm_penalty {
        ArmPenalty::SquaredNorm => sq,
        ArmPenalty::Norm => sq.sqrt(),
    };
    let success = errors.position <= cfg.eps_position
        && errors.rotation <= cfg.eps_rotation
        && errors.joints <= cfg.eps_joints;
    let total = distance
        + cfg.arm_penalty_weight * arm_penalty
        + if success { cfg.success_weight } else { 0.0 };
    FpmReward {
        errors,
        normalized,
        scale,
        distance,
        arm_penalty,
        success,
        total,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal() -> FpmPose {
        FpmPose {
            position: [0.02, -0.01, 0.08],
            rotation: [0.0, 0.0, 0.0, 1.0],
            joints: [0.3; FINGER_JOINTS],
        }
    }

    /// `q` rotated by `angle` about the unit `axis`, as xyzw.
    fn about(axis: [f32; 3], angle: f32) -> [f32; 4] {
        let (s, c) = ((angle / 2.0).sin(), (angle / 2.0).cos());
        [axis[0] * s, axis[1] * s, axis[2] * s, c]
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-5 * (1.0 + b.abs())
    }

    #[test]
    fn at_the_goal_every_term_is_at_its_maximum_and_the_step_succeeds() {
        let cfg = FpmRewardConfig::default();
        let r = fpm_reward(&cfg, &goal(), &goal(), &[0.0; 6]);
        assert_eq!(r.errors.position, 0.0);
        assert_eq!(r.errors.joints, 0.0);
        assert!(r.errors.rotation.abs() < 1e-6);
        assert_eq!(r.normalized, [1.0; 3]);
        assert_eq!(r.scale, 1.0);
        assert_eq!(r.distance, 9.0); // 1 · (3 + 3 + 3)
        assert!(r.success);
        assert_eq!(r.total, 809.0);
    }

    /// 1 cm off, rotated 0.2 rad about z, joints exact, arm action (0.3, 0.4, 0, …):
    /// r̃ = (0.01/0.02, 0.1/0.3, 1) = (1/2, 1/3, 1); sum = 1.5 + 1 + 3 = 5.5; mutual 5.5/3;
    /// r_ap = 0.25 (release) or 0.5 (paper); not a success (φ_θ > 0.1).
    #[test]
    fn a_hand_computed_step_gives_each_term_for_both_rewards_and_both_penalties() {
        let g = goal();
        let mut s = g;
        s.position[1] += 0.01;
        s.rotation = about([0.0, 0.0, 1.0], 0.2);
        let arm = [0.3, 0.4, 0.0, 0.0, 0.0, 0.0];
        let mutual = fpm_reward(&FpmRewardConfig::default(), &s, &g, &arm);
        assert!(close(mutual.errors.position, 0.01));
        assert!(close(mutual.errors.rotation, 0.2));
        assert!(close(mutual.normalized[0], 0.5));
        assert!(close(mutual.normalized[1], 1.0 / 3.0));
        assert_eq!(mutual.normalized[2], 1.0);
        assert!(close(mutual.scale, 1.0 / 3.0));
        assert!(close(mutual.distance, 5.5 / 3.0));
        assert!(close(mutual.arm_penalty, 0.25));
        assert!(!mutual.success);
        assert!(close(mutual.total, 5.5 / 3.0 - 0.0025));
        let sum_cfg = FpmRewardConfig {
            kind: FpmRewardKind::Sum,
            arm_penalty: ArmPenalty::Norm,
            ..Default::default()
        };
        let sum = fpm_reward(&sum_cfg, &s, &g, &arm);
        assert_eq!(sum.scale, 1.0);
        assert!(close(sum.distance, 5.5));
        assert!(close(sum.arm_penalty, 0.5));
        assert!(close(sum.total, 5.5 - 0.005));
    }

    /// The mutual reward does not pay for the easy criteria alone (the paper's Fig. 3): position
    /// and joints exact with the orientation far off earn less than all three halfway there,
    /// where PPO-Sum pays the first more.
    #[test]
    fn the_mutual_reward_pays_joint_progress_over_a_partial_optimum() {
        let g = goal();
        let mut partial = g;
        partial.rotation = about([1.0, 0.0, 0.0], 2.0); // φ_θ = 2 rad: r̃_θ = 0.1/2.1
        let mut halfway = g;
        halfway.position[0] += 0.01; // r̃_p = 1/2
        halfway.rotation = about([1.0, 0.0, 0.0], 0.1); // r̃_θ = 1/2
        for j in halfway.joints.iter_mut().take(1) {
            *j += 0.2; // φ_j = 0.2: r̃_j = 1/2
        }
        let arm = [0.0; 6];
        let m = FpmRewardConfig::default();
        let s = FpmRewardConfig {
            kind: FpmRewardKind::Sum,
            ..Default::default()
        };
        let (mp, mh) = (
            fpm_reward(&m, &partial, &g, &arm).distance,
            fpm_reward(&m, &halfway, &g, &arm).distance,
        );
        let (sp, sh) = (
            fpm_reward(&s, &partial, &g, &arm).distance,
            fpm_reward(&s, &halfway, &g, &arm).distance,
        );
        assert!(close(mh, 0.5 * 4.5), "{mh}");
        assert!(close(mp, (0.1 / 2.1) * (6.0 + 3.0 * 0.1 / 2.1)), "{mp}");
        assert!(mh > mp && sp > sh, "mutual {mp} vs {mh}, sum {sp} vs {sh}");
    }

    #[test]
    fn success_needs_all_three_thresholds_at_once_and_holds_at_the_boundary() {
        let cfg = FpmRewardConfig::default();
        let g = goal();
        // φ_p = ε_p exactly: the boundary counts as a success.
        let (mut g0, mut s) = (g, g);
        g0.position = [0.0; 3];
        s.position = [0.01, 0.0, 0.0];
        s.rotation = about([0.0, 1.0, 0.0], 0.099);
        assert_eq!(goal_errors(&s, &g0).position, 0.01);
        assert!(fpm_reward(&cfg, &s, &g0, &[0.0; 6]).success);
        // φ_j = √18 · 0.05 = 0.212 > 0.2, although every joint is within 0.05 rad.
        let mut j = g;
        j.joints = [0.35; FINGER_JOINTS];
        assert!(close(goal_errors(&j, &g).joints, 18f32.sqrt() * 0.05));
        assert!(!fpm_reward(&cfg, &j, &g, &[0.0; 6]).success);
        let mut r = g;
        r.rotation = about([0.0, 1.0, 0.0], 0.11);
        assert!(!fpm_reward(&cfg, &r, &g, &[0.0; 6]).success);
        let mut p = g;
        p.position[0] += 0.011;
        assert!(!fpm_reward(&cfg, &p, &g, &[0.0; 6]).success);
    }

    /// φ_θ is the relative angle whatever the goal's orientation, the same for q and −q, and π
    /// for a half turn; the w component of eq. 3 as printed would give π − θ instead.
    #[test]
    fn the_rotation_error_is_the_relative_angle_for_any_goal_and_either_sign() {
        let mut g = goal();
        g.rotation = about([0.6, 0.0, 0.8], 1.1);
        for (angle, axis) in [
            (0.05f32, [0.0, 0.0, 1.0]),
            (0.7, [1.0, 0.0, 0.0]),
            (3.0, [0.0, 0.6, 0.8]),
        ] {
            // s = g ⊗ Δ, Δ a rotation of `angle` (the relative rotation s ⊗ g* is conjugate to Δ).
            let d = about(axis, angle);
            let [gx, gy, gz, gw] = g.rotation;
            let [dx, dy, dz, dw] = d;
            let q = [
                gw * dx + dw * gx + (gy * dz - gz * dy),
                gw * dy + dw * gy + (gz * dx - gx * dz),
                gw * dz + dw * gz + (gx * dy - gy * dx),
                gw * dw - (gx * dx + gy * dy + gz * dz),
            ];
            let mut s = g;
            s.rotation = q;
            assert!(close(goal_errors(&s, &g).rotation, angle), "{angle}");
            s.rotation = q.map(|v| -v);
            assert!(
                close(goal_errors(&s, &g).rotation, angle),
                "{angle} negated"
            );
            let w_formula = 2.0 * d[3].abs().min(1.0).asin();
            assert!(
                close(w_formula, std::f32::consts::PI - angle),
                "{w_formula}"
            );
        }
        let mut half = goal();
        half.rotation = about([0.0, 0.0, 1.0], std::f32::consts::PI);
        assert!(close(
            goal_errors(&half, &goal()).rotation,
            std::f32::consts::PI
        ));
    }
}
