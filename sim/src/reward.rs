//! The grasping reward of UniDexGrasp++ (eqs. 6-9), with components kept apart.

use rapier3d::math::Vector;

use crate::config::RewardConfig;

/// The reward of one step, by component (eq. 9: `total = reach + lift + move`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RewardTerms {
    /// r_reach = -ω_r Σ‖x_finger − x_obj‖ (eq. 6).
    pub reach: f32,
    /// r_lift = ω_l (1 + a_z) if f = 2 else 0 (eq. 7).
    pub lift: f32,
    /// r_move = −ω_m d_obj (+ 1/(1 + ω_b d_obj) if d_obj < λ_0) (eq. 8).
    pub moving: f32,
    /// Sum of the three (eq. 9).
    pub total: f32,
}

/// Computes eqs. 6-9. `a_z` is the scaled root force command along z in (-1, 1); `rise` is the
/// object's height above its settled height (m), which gates the lifting term when
/// `cfg.lift_min_rise > 0`.
pub fn grasp_reward(
    cfg: &RewardConfig,
    fingertips: &[Vector; 5],
    obj: Vector,
    target: Vector,
    a_z: f32,
    rise: f32,
) -> RewardTerms {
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
        total: reach + lift + moving,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terms_match_hand_computation() {
        let cfg = RewardConfig::default();
        let tips = [Vector::new(0.03, 0.0, 0.0); 5];
        // Σ distance = 0.15 < λ_f1, d_obj = 0.2 > λ_0 => f = 2, lift active.
        let r = grasp_reward(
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
        let r = grasp_reward(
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
            grasp_reward(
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
        let still = grasp_reward(
            &gated,
            &tips,
            Vector::ZERO,
            Vector::new(0.0, 0.0, 0.2),
            1.0,
            0.0,
        );
        assert_eq!(still.lift, 0.0);
        let up = grasp_reward(
            &gated,
            &tips,
            Vector::ZERO,
            Vector::new(0.0, 0.0, 0.2),
            1.0,
            0.02,
        );
        assert!((up.lift - 0.2).abs() < 1e-6);
    }
}
