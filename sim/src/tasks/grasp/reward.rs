//! The grasping rewards, with components kept apart: UniDexGrasp++ eqs. 6-9 (`paper`) and the
//! terms of the released code (`released`), chosen by [`RewardConfig::kind`].

use rapier3d::math::{Pose, Vector};

use crate::config::{LiftGate, RewardConfig, RewardKind};

/// The reward of one step, by component (`total = reach + lift + moving + grip + action_rate`).
///
/// For `paper` the components are eqs. 6, 7 and 8. For `released`: `reach` is the distance part
/// `−w_tips·d_tips − w_palm·d_palm`, `lift` the gated `hand_up` term, `moving` the flag-gated goal
/// term plus the bonus, `grip` the optional closure term once the object is lifted.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RewardTerms {
    /// Reaching: r_reach = -ω_r Σ‖x_finger − x_obj‖ (eq. 6), or the released distance terms.
    pub reach: f32,
    /// Lifting: r_lift = ω_l (1 + a_z) if f = 2 else 0 (eq. 7), or the released `hand_up`.
    pub lift: f32,
    /// Moving: r_move = −ω_m d_obj (+ 1/(1 + ω_b d_obj) if d_obj < λ_0) (eq. 8), or the released
    /// goal term plus bonus.
    pub moving: f32,
    /// The released reward's optional grip term `w_grip·ā_fingers` once the object has risen
    /// `grip_rise` with both flags ([`crate::config::ReleasedRewardConfig::w_grip`]; 0 when the
    /// weight is 0, as in the released code, and always 0 for `paper`).
    #[serde(default)]
    pub grip: f32,
    /// The action-rate penalty `−w_action_rate·‖a_t − a_{t−1}‖²` (≤ 0; 0 when the weight is 0, as
    /// in eq. 9 and the released code).
    pub action_rate: f32,
    /// Sum of the components (eq. 9 when `grip` and `action_rate` are 0).
    pub total: f32,
}

impl RewardTerms {
    /// These terms with the action-rate penalty of `a` after `prev` added (both clipped actions):
    /// `action_rate = −w·Σ_i (a_i − prev_i)²`, folded into `total`. `w = 0` leaves them unchanged.
    pub fn with_action_rate(mut self, w: f32, a: &[f32], prev: &[f32]) -> Self {
        if w > 0.0 {
            let rate: f32 = a.iter().zip(prev).map(|(x, y)| (x - y) * (x - y)).sum();
            self.action_rate = -w * rate;
            self.total += self.action_rate;
        }
        self
    }
}

/// What a reward is computed from, all in the world frame (m).
#[derive(Clone, Copy, Debug)]
pub struct RewardInput<'a> {
    /// The five fingertip points.
    pub fingertips: &'a [Vector; 5],
    /// The palm (wrist body) pose.
    pub palm: Pose,
    /// The object's centre.
    pub obj: Vector,
    /// The lift target.
    pub target: Vector,
    /// The root force command along z, in [-1, 1].
    pub a_z: f32,
    /// The object's height above its settled height.
    pub rise: f32,
    /// The mean of the 18 clipped finger actions, in [-1, 1] (−1 every joint at its lower limit,
    /// 1 at its upper: closed for the flexion joints). Read only by the grip term.
    pub fingers: f32,
}

/// The reward of `cfg.kind` for one step.
pub fn grasp_reward(cfg: &RewardConfig, input: &RewardInput<'_>) -> RewardTerms {
    match cfg.kind {
        RewardKind::Paper => paper_reward(cfg, input),
        RewardKind::Released => released_reward(cfg, input),
    }
}

/// Eqs. 6-9 of UniDexGrasp++. The lifting term is paid only when the object has risen
/// `cfg.lift_min_rise` (0 by default: eq. 7 as written).
pub fn paper_reward(cfg: &RewardConfig, input: &RewardInput<'_>) -> RewardTerms {
    let RewardInput {
        fingertips,
        obj,
        target,
        a_z,
        rise,
        ..
    } = *input;
    let dist_sum: f32 = fingertips.iter().map(|f| (*f - obj).length()).sum();
    let reach = -cfg.w_reach * dist_sum;
    let d_obj = (obj - target).length();
    let flag = (dist_sum < cfg.lambda_f1) as u8 + (d_obj > cfg.lambda_0) as u8;
    let lift = if flag == 2 && rise >= cfg.lift_min_rise {
        cfg.w_lift * (1.0 + a_z)
    } else {
        0.0
    };
    let moving = if d_obj < cfg.lambda_0 {
        -cfg.w_move * d_obj + 1.0 / (1.0 + cfg.w_bonus * d_obj)
    } else {
        -cfg.w_move * d_obj
    };
    RewardTerms {
        reach,
        lift,
        moving,
        grip: 0.0,
        action_rate: 0.0,
        total: reach + lift + moving,
    }
}

/// The palm point of the released reward: `palm · palm_offset` (m, world frame).
pub fn palm_point(cfg: &RewardConfig, palm: Pose) -> Vector {
    let [x, y, z] = cfg.released.palm_offset;
    palm * Vector::new(x, y, z)
}

/// The released code's reward ([`crate::config::ReleasedRewardConfig`] has the formula).
pub fn released_reward(cfg: &RewardConfig, input: &RewardInput<'_>) -> RewardTerms {
    let r = &cfg.released;
    let obj = input.obj;
    let d_tips = input
        .fingertips
        .iter()
        .map(|f| (*f - obj).length())
        .sum::<f32>()
        .min(r.tips_clip);
    let d_palm = (palm_point(cfg, input.palm) - obj)
        .length()
        .min(r.palm_clip);
    let d_goal = (obj - input.target).length();
    let flagged = d_tips <= r.tips_flag && d_palm <= r.palm_flag;
    let reach = -r.w_tips * d_tips - r.w_palm * d_palm;
    let (mut lift, mut moving, mut grip) = (0.0, 0.0, 0.0);
    if flagged {
        if r.w_grip != 0.0 && input.rise >= r.grip_rise {
            grip = r.w_grip * input.fingers;
        }
        moving = r.goal_base - r.goal_slope * d_goal;
        if d_goal <= cfg.lambda_0 {
            moving += 1.0 / (1.0 + cfg.w_bonus * d_goal);
        }
        // The table top is the plane z = 0, so the centre's height above it is `obj.z`.
        let (h, low, high) = match r.lift_gate {
            LiftGate::Settled => (input.rise, r.rise_low, r.rise_high),
            LiftGate::Table => (obj.z, r.table_low, r.table_high),
        };
        if h >= high {
            lift = 0.2;
        } else if h >= low {
            lift = 0.1 + 0.1 * input.a_z;
        }
    }
    RewardTerms {
        reach,
        lift,
        moving,
        grip,
        action_rate: 0.0,
        total: reach + lift + moving + grip,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper(
        cfg: &RewardConfig,
        tips: &[Vector; 5],
        obj: Vector,
        target: Vector,
        a_z: f32,
        rise: f32,
    ) -> RewardTerms {
        let input = RewardInput {
            fingertips: tips,
            palm: Pose::IDENTITY,
            obj,
            target,
            a_z,
            rise,
            fingers: 0.0,
        };
        let paper = RewardConfig {
            kind: RewardKind::Paper,
            ..*cfg
        };
        assert_eq!(grasp_reward(&paper, &input), paper_reward(cfg, &input));
        paper_reward(cfg, &input)
    }

    #[test]
    fn paper_terms_match_hand_computation() {
        let cfg = RewardConfig::default();
        let tips = [Vector::new(0.03, 0.0, 0.0); 5];
        // Σ distance = 0.15 < λ_f1, d_obj = 0.2 > λ_0 => f = 2, lift active.
        let r = paper(
            &cfg,
            &tips,
            Vector::ZERO,
            Vector::new(0.0, 0.0, 0.2),
            0.5,
            0.0,
        );
        assert!((r.reach - (-0.5 * 0.15)).abs() < 1e-6);
        assert!((r.lift - 0.1 * 1.5).abs() < 1e-6);
        assert!((r.moving - (-2.0 * 0.2)).abs() < 1e-6);
        assert!((r.total - (r.reach + r.lift + r.moving)).abs() < 1e-6);
        // At the target: bonus 1/(1+10·0.01), no lift term.
        let r = paper(
            &cfg,
            &tips,
            Vector::ZERO,
            Vector::new(0.0, 0.0, 0.01),
            1.0,
            0.0,
        );
        assert_eq!(r.lift, 0.0);
        assert!((r.moving - (-2.0 * 0.01 + 1.0 / 1.1)).abs() < 1e-6);
        // Fingers far: no lift term even if the object is far from the target.
        let far = [Vector::new(0.2, 0.0, 0.0); 5];
        assert_eq!(
            paper(
                &cfg,
                &far,
                Vector::ZERO,
                Vector::new(0.0, 0.0, 0.2),
                1.0,
                0.0
            )
            .lift,
            0.0
        );
        // With the rise gate, a hand that commands a lift next to an object that has not risen gets
        // no lifting term; once the object is up, it does.
        let gated = RewardConfig {
            lift_min_rise: 0.01,
            ..cfg
        };
        let still = paper(
            &gated,
            &tips,
            Vector::ZERO,
            Vector::new(0.0, 0.0, 0.2),
            1.0,
            0.0,
        );
        assert_eq!(still.lift, 0.0);
        let up = paper(
            &gated,
            &tips,
            Vector::ZERO,
            Vector::new(0.0, 0.0, 0.2),
            1.0,
            0.02,
        );
        assert!((up.lift - 0.2).abs() < 1e-6);
    }

    /// The released reward at a wrist pose with the palm point on the object (offset rotated by
    /// the palm-down pose: hand x, y, z = world y, z, x).
    fn released(tips: f32, palm_gap: f32, rise: f32, d_goal: f32, a_z: f32) -> RewardTerms {
        let cfg = RewardConfig::default();
        assert_eq!(cfg.kind, RewardKind::Released);
        let obj = Vector::new(0.0, 0.0, 0.05 + rise);
        // Palm point = wrist + (0.08, 0, −0.02) in the world for the palm-down pose.
        let wrist = obj - Vector::new(0.08, 0.0, -0.02) + Vector::new(0.0, 0.0, palm_gap);
        let palm = crate::world::palm_down_pose(wrist);
        assert!((palm_point(&cfg, palm) - (obj + Vector::new(0.0, 0.0, palm_gap))).length() < 1e-6);
        // Five tips at `tips / 5` from the object each.
        let fingertips = [obj + Vector::new(tips / 5.0, 0.0, 0.0); 5];
        let input = RewardInput {
            fingertips: &fingertips,
            palm,
            obj,
            target: obj + Vector::new(0.0, 0.0, d_goal),
            a_z,
            rise,
            fingers: 0.0,
        };
        let r = grasp_reward(&cfg, &input);
        assert_eq!(r, released_reward(&cfg, &input));
        assert!((r.total - (r.reach + r.lift + r.moving)).abs() < 1e-6);
        r
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn released_distances_are_clipped_and_ungated_without_both_flags() {
        // Far away: Σ tips clipped at 3 m, palm at 0.5 m, no gated term.
        let r = released(5.0, 0.9, 0.0, 0.2, 1.0);
        assert!(close(r.reach, -0.5 * 3.0 - 0.5), "{r:?}");
        assert_eq!((r.lift, r.moving), (0.0, 0.0));
        // Tips flag only (Σ 0.5 ≤ 0.6, palm 0.2 > 0.12): still nothing gated, even lifted.
        let r = released(0.5, 0.2, 0.1, 0.2, 1.0);
        assert!(close(r.reach, -0.25 - 0.2), "{r:?}");
        assert_eq!((r.lift, r.moving), (0.0, 0.0));
        // Palm flag only (palm 0.1 ≤ 0.12, Σ tips 0.7 > 0.6).
        let r = released(0.7, 0.1, 0.1, 0.2, 1.0);
        assert!(close(r.reach, -0.35 - 0.1), "{r:?}");
        assert_eq!((r.lift, r.moving), (0.0, 0.0));
        // Just inside both flags (Σ 0.59 ≤ 0.6, palm 0.119 ≤ 0.12): the goal term is paid.
        let r = released(0.59, 0.119, 0.0, 0.2, 0.0);
        assert!(close(r.reach, -0.295 - 0.119), "{r:?}");
        assert!(close(r.moving, 0.9 - 0.4), "{r:?}");
    }

    #[test]
    fn released_gates_goal_lift_and_bonus_on_both_flags_and_the_rise() {
        // Both flags, object on the table: the goal term 0.9 − 2·d_goal, no lift term.
        let r = released(0.3, 0.05, 0.0, 0.2, 1.0);
        assert!(close(r.reach, -0.15 - 0.05), "{r:?}");
        assert!(close(r.moving, 0.9 - 0.4), "{r:?}");
        assert_eq!(r.lift, 0.0);
        // Risen 2.9 cm: below the 3 cm gate.
        assert_eq!(released(0.3, 0.05, 0.029, 0.17, 1.0).lift, 0.0);
        // Risen 5 cm: 0.1 + 0.1·a_z.
        let r = released(0.3, 0.05, 0.05, 0.15, -0.5);
        assert!(close(r.lift, 0.1 - 0.05), "{r:?}");
        assert!(close(r.moving, 0.9 - 0.3), "{r:?}");
        // Risen 18 cm: 0.2 whatever a_z.
        assert!(close(released(0.3, 0.05, 0.18, 0.06, -1.0).lift, 0.2));
        // Within λ_0 = 5 cm of the goal: the bonus 1/(1 + 10·d_goal) on top.
        let r = released(0.3, 0.05, 0.19, 0.04, 0.0);
        assert!(close(r.moving, 0.9 - 0.08 + 1.0 / 1.4), "{r:?}");
        // Just outside λ_0: no bonus.
        let r = released(0.3, 0.05, 0.19, 0.051, 0.0);
        assert!(close(r.moving, 0.9 - 0.102), "{r:?}");
    }

    /// `cfg`'s reward with the object's centre `centre_z` above the table (risen `rise` above its
    /// settled height), the palm point on it (palm-down wrist), five tips at `tips / 5` from it
    /// each, the target at 25 cm, the root command `a_z` and the mean finger action `fingers`.
    fn palm_on_object(
        cfg: &RewardConfig,
        centre_z: f32,
        rise: f32,
        a_z: f32,
        tips: f32,
        fingers: f32,
    ) -> RewardTerms {
        let obj = Vector::new(0.0, 0.0, centre_z);
        let wrist = obj - Vector::new(0.08, 0.0, -0.02);
        let fingertips = [obj + Vector::new(tips / 5.0, 0.0, 0.0); 5];
        let input = RewardInput {
            fingertips: &fingertips,
            palm: crate::world::palm_down_pose(wrist),
            obj,
            target: Vector::new(0.0, 0.0, 0.25),
            a_z,
            rise,
            fingers,
        };
        grasp_reward(cfg, &input)
    }

    /// The table gate (`lift_gate = "table"`, the released code): the thresholds are heights of
    /// the object's centre above the table top, so an object resting with its centre 3 cm or more
    /// above the table gets `0.1 + 0.1·a_z` as soon as both flags hold, before it rises.
    #[test]
    fn released_table_gate_reads_the_centre_height_above_the_table() {
        let mut cfg = RewardConfig::default();
        cfg.released.lift_gate = LiftGate::Table;
        let at = |cfg: &RewardConfig, centre_z: f32, rise: f32, a_z: f32, tips: f32| {
            palm_on_object(cfg, centre_z, rise, a_z, tips, 0.0)
        };
        // A box of 6 cm at rest (centre 3 cm up, no rise): paid 0.1 + 0.1·a_z at once.
        assert!(close(at(&cfg, 0.03, 0.0, 1.0, 0.3).lift, 0.2));
        assert!(close(at(&cfg, 0.03, 0.0, -0.5, 0.3).lift, 0.05));
        // A flat object (centre 2.9 cm up), even risen 5 cm by the settled measure: below the gate.
        assert_eq!(at(&cfg, 0.029, 0.05, 1.0, 0.3).lift, 0.0);
        // Centre 20 cm above the table: 0.2 whatever a_z.
        assert!(close(at(&cfg, 0.2, 0.17, -1.0, 0.3).lift, 0.2));
        // Without the tips flag (Σ 0.7 > 0.6) nothing is paid, whatever the height.
        assert_eq!(at(&cfg, 0.1, 0.07, 1.0, 0.7).lift, 0.0);
        // The settled gate on the same resting box pays nothing.
        cfg.released.lift_gate = LiftGate::Settled;
        assert_eq!(at(&cfg, 0.03, 0.0, 1.0, 0.3).lift, 0.0);
    }

    /// The grip term (`w_grip`, not in the release): `w_grip·ā_fingers` with both flags once the
    /// object has risen `grip_rise`, folded into the total; nothing before the rise, without the
    /// flags, with the weight 0 or for the paper reward.
    #[test]
    fn grip_term_pays_the_mean_finger_action_only_once_the_object_is_lifted() {
        let mut cfg = RewardConfig::default();
        cfg.released.w_grip = 0.5;
        let at = |cfg: &RewardConfig, rise: f32, tips: f32, fingers: f32| {
            palm_on_object(cfg, 0.03 + rise, rise, 0.0, tips, fingers)
        };
        // Lifted 5 cm, flagged, fingers at 0.6 on average: 0.5 × 0.6, in the total.
        let r = at(&cfg, 0.05, 0.3, 0.6);
        assert!(close(r.grip, 0.3), "{r:?}");
        assert!(close(r.total, r.reach + r.lift + r.moving + 0.3), "{r:?}");
        // An open hand is paid negatively: −0.5 × 0.4.
        assert!(close(at(&cfg, 0.05, 0.3, -0.4).grip, -0.2));
        // Below the 2 cm rise (a resting or tipped box), or without the tips flag: nothing.
        assert_eq!(at(&cfg, 0.019, 0.3, 1.0).grip, 0.0);
        assert_eq!(at(&cfg, 0.05, 0.7, 1.0).grip, 0.0);
        // The other terms do not see it.
        let mut off = cfg;
        off.released.w_grip = 0.0;
        let (on, off) = (at(&cfg, 0.05, 0.3, 0.6), at(&off, 0.05, 0.3, 0.6));
        assert_eq!(
            (on.reach, on.lift, on.moving),
            (off.reach, off.lift, off.moving)
        );
        assert_eq!(off.grip, 0.0);
        assert_eq!(off.total, off.reach + off.lift + off.moving);
        // With `grip_rise = 0` (a closure term during the search) a box at rest is paid for,
        // a box pressed below its settled height is not.
        let mut rest = cfg;
        rest.released.grip_rise = 0.0;
        assert!(close(at(&rest, 0.0, 0.3, 0.6).grip, 0.3));
        assert_eq!(at(&rest, -0.001, 0.3, 0.6).grip, 0.0);
        // The paper reward has no grip term.
        cfg.kind = RewardKind::Paper;
        assert_eq!(at(&cfg, 0.05, 0.3, 1.0).grip, 0.0);
    }

    #[test]
    fn action_rate_penalty_is_the_weighted_squared_change_folded_into_the_total() {
        let base = RewardTerms {
            reach: -0.2,
            lift: 0.1,
            moving: 0.5,
            grip: 0.0,
            action_rate: 0.0,
            total: 0.4,
        };
        let (a, prev) = ([1.0, -1.0, 0.5], [-1.0, -1.0, 0.0]);
        // (2² + 0² + 0.5²) = 4.25, weighted 0.01.
        let r = base.with_action_rate(0.01, &a, &prev);
        assert!(close(r.action_rate, -0.0425), "{r:?}");
        assert!(close(r.total, 0.4 - 0.0425), "{r:?}");
        assert_eq!((r.reach, r.lift, r.moving), (-0.2, 0.1, 0.5));
        // Weight 0: unchanged, bit for bit.
        assert_eq!(base.with_action_rate(0.0, &a, &prev), base);
    }
}
