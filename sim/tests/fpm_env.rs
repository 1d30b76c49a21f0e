//! The UniDexFPM arm + hand environment (issue 15): the home pose, the wrist action through the
//! DLS IK, saturation of every target, bad actions, determinism and the success test.

mod common;

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unidex_sim::arm::ArmModel;
use unidex_sim::config::asset_path;
use unidex_sim::tasks::fpm::env::WRIST_LIMITS;
use unidex_sim::tasks::fpm::observation::layout;
use unidex_sim::tasks::fpm::{FpmEnv, FpmEnvConfig, FpmPose, FPM_ACTION_DIM};
use unidex_sim::world::palm_down_pose;

fn env(cfg: FpmEnvConfig) -> FpmEnv {
    let arm = ArmModel::from_urdf_file(&asset_path(&cfg.arm_urdf)).unwrap();
    FpmEnv::new(cfg, common::model(), Arc::new(arm)).unwrap()
}

fn goal() -> FpmPose {
    FpmPose {
        position: [0.0, -0.05, 0.08],
        rotation: [0.0, 0.0, 0.0, 1.0],
        joints: [0.5; 18],
    }
}

fn palm(e: &FpmEnv) -> rapier3d::math::Pose {
    let w = e.world().unwrap();
    *w.physics.bodies[w.hand.bodies[0]].position()
}

#[test]
fn an_episode_starts_with_the_palm_at_home_palm_down() {
    let mut e = env(FpmEnvConfig::default());
    e.reset(&common::cube(0.03), goal(), 1);
    let want = palm_down_pose(rapier3d::math::Vector::new(0.0, 0.0, 0.3));
    let p = palm(&e);
    assert!((p.translation - want.translation).length() < 1e-4, "{p:?}");
    assert!(p.rotation.angle_between(want.rotation) < 1e-3);
}

#[test]
fn the_wrist_action_moves_the_palm_by_the_commanded_delta() {
    let mut e = env(FpmEnvConfig::default());
    e.reset(&common::cube(0.03), goal(), 1);
    let p0 = palm(&e);
    let mut a = [0.0f32; FPM_ACTION_DIM];
    a[0] = 0.3; // 0.3 m/s along world x for 10 steps of 1/30 s: 0.1 m
    a[2] = -0.15; // 0.05 m down
    for _ in 0..10 {
        e.step(&a).unwrap();
    }
    // Let the servos catch up with their targets.
    for _ in 0..5 {
        e.step(&[0.0; FPM_ACTION_DIM]).unwrap();
    }
    let d = palm(&e).translation - p0.translation;
    assert!(
        (d.x - 0.1).abs() < 0.005 && d.y.abs() < 0.005 && (d.z + 0.05).abs() < 0.005,
        "{d:?}"
    );
    assert!(palm(&e).rotation.angle_between(p0.rotation) < 0.02);
    // A rotation command about world z turns the palm about z.
    let mut a = [0.0f32; FPM_ACTION_DIM];
    a[5] = 0.3; // 0.3 π rad/s for 5 steps: π/20
    let r0 = palm(&e).rotation;
    for _ in 0..5 {
        e.step(&a).unwrap();
    }
    for _ in 0..5 {
        e.step(&[0.0; FPM_ACTION_DIM]).unwrap();
    }
    let turn = palm(&e).rotation * r0.inverse();
    let (axis, angle) = turn.to_axis_angle();
    assert!(
        (angle - std::f32::consts::PI / 20.0).abs() < 0.01,
        "{angle}"
    );
    assert!(axis.z > 0.99, "{axis:?}");
}

#[test]
fn extreme_actions_keep_every_target_inside_its_limits_and_bad_ones_are_refused() {
    let mut e = env(FpmEnvConfig::default());
    e.reset(&common::cube(0.03), goal(), 2);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let model = common::model();
    let arm = ArmModel::from_urdf_file(&asset_path(&FpmEnvConfig::default().arm_urdf)).unwrap();
    for _ in 0..60 {
        let a: Vec<f32> = (0..FPM_ACTION_DIM)
            .map(|_| [1e30, -1e30, 5.0, -0.7][rng.random_range(0..4)])
            .collect();
        let (_, obs) = e.step(&a).unwrap();
        assert!(obs.iter().all(|v| v.is_finite() && v.abs() <= 5.0));
        for (q, j) in e.arm_targets().iter().zip(&arm.joints) {
            assert!(j.lower <= *q && *q <= j.upper);
        }
        let (w, f) = e.hand_targets();
        for (k, [lo, hi]) in WRIST_LIMITS.iter().enumerate() {
            assert!(*lo <= w[k] && w[k] <= *hi);
        }
        for (q, j) in f.iter().zip(&model.joints) {
            assert!(j.lower <= *q && *q <= j.upper);
        }
    }
    let mut a = vec![0.0f32; FPM_ACTION_DIM];
    a[7] = f32::NAN;
    let err = e.step(&a).unwrap_err().to_string();
    assert!(err.contains("action[7]") && err.contains("finite"), "{err}");
    let err = e.step(&[0.0; 24]).unwrap_err().to_string();
    assert!(err.contains("expected 26 values"), "{err}");
}

#[test]
fn the_same_seed_replays_bit_for_bit_and_another_places_the_object_elsewhere() {
    let run = |seed: u64| {
        let mut e = env(FpmEnvConfig::default());
        let mut out = e.reset(&common::cube(0.03), goal(), seed).to_vec();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..20 {
            let a: Vec<f32> = (0..FPM_ACTION_DIM)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let (s, o) = e.step(&a).unwrap();
            out.extend_from_slice(&o);
            out.push(s.reward.total);
        }
        out.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    };
    assert_eq!(run(4), run(4));
    let (a, b) = (run(4), run(5));
    let obj = layout::OBJECT_POSE.start;
    assert_ne!(a[obj..obj + 2], b[obj..obj + 2]);
}

#[test]
fn reaching_the_goal_is_a_success_that_ends_the_episode_with_its_bonus() {
    let mut e = env(FpmEnvConfig::default());
    e.reset(&common::cube(0.03), goal(), 6);
    // The goal is where the object and fingers already are: the first still step succeeds.
    let here = e.state();
    let obs = e.reset(&common::cube(0.03), here, 6);
    assert!(obs[layout::ERRORS].iter().take(3).all(|v| v.abs() < 1e-6));
    let (s, _) = e.step(&[0.0; FPM_ACTION_DIM]).unwrap();
    assert!(s.success && s.done && !s.off_table, "{s:?}");
    assert!(s.reward.total > 800.0, "{:?}", s.reward);
    // Far from it, no success and the episode goes on.
    e.reset(&common::cube(0.03), goal(), 6);
    let (s, _) = e.step(&[0.0; FPM_ACTION_DIM]).unwrap();
    assert!(!s.success && !s.done);
}

#[test]
fn a_bad_config_names_its_field_and_an_unreachable_home_is_refused() {
    let arm =
        Arc::new(ArmModel::from_urdf_file(&asset_path(&FpmEnvConfig::default().arm_urdf)).unwrap());
    for (cfg, field) in [
        (
            {
                let mut c = FpmEnvConfig::default();
                c.physics.actuators.root_control = unidex_sim::hand::RootControl::Target;
                c
            },
            "physics.actuators.root_control",
        ),
        (
            FpmEnvConfig {
                control_hz: 0.0,
                ..Default::default()
            },
            "control_hz",
        ),
        (
            FpmEnvConfig {
                random_orientation: 1.5,
                ..Default::default()
            },
            "random_orientation",
        ),
        (
            FpmEnvConfig {
                object_region: [0.7, 0.1],
                ..Default::default()
            },
            "object_region",
        ),
        (
            FpmEnvConfig {
                home_palm: [3.0, 0.0, 0.3],
                ..Default::default()
            },
            "home_palm",
        ),
    ] {
        let err = FpmEnv::new(cfg, common::model(), arm.clone())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains(field), "{err}");
    }
}

#[test]
fn absolute_finger_targets_map_the_action_onto_each_joint_range_and_deltas_accumulate() {
    use unidex_sim::tasks::fpm::FingerTargets;
    let joints = &common::model().joints;
    let at = |finger_targets: FingerTargets, steps: usize| {
        let mut e = env(FpmEnvConfig {
            finger_targets,
            ..Default::default()
        });
        e.reset(&common::cube(0.03), goal(), 1);
        let mut a = [0.0f32; FPM_ACTION_DIM];
        a[8] = 1.0; // the first finger joint: its upper limit, or +0.67 rad per step
        a[9] = -0.5; // the second: a quarter of its range
        a[10] = 0.3; // the third: 65% of its range, or +0.2 rad per step
        for _ in 0..steps {
            e.step(&a).unwrap();
        }
        e.hand_targets().1
    };
    let (j0, j1) = (&joints[0], &joints[1]);
    for steps in [1, 3] {
        let t = at(FingerTargets::Absolute, steps);
        assert_eq!(t[0], j0.upper, "the same target whatever the steps");
        assert!((t[1] - (j1.lower + 0.25 * (j1.upper - j1.lower))).abs() < 1e-6);
        let j2 = &joints[2];
        assert!((t[2] - (j2.lower + 0.65 * (j2.upper - j2.lower))).abs() < 1e-6);
        assert!(
            (t[3] - 0.5 * (joints[3].lower + joints[3].upper)).abs() < 1e-6,
            "a = 0: mid-range"
        );
    }
    let step = 0.3 * 20.0 / 30.0;
    let start = 0.0f32.clamp(joints[2].lower, joints[2].upper);
    assert!((at(FingerTargets::Delta, 1)[2] - (start + step)).abs() < 1e-6);
    assert!(
        (at(FingerTargets::Delta, 3)[2] - (start + 3.0 * step)).abs() < 1e-5,
        "deltas accumulate"
    );
}

/// The at-rest clearance of a goal: a goal with the palm 20 cm above the cube, palm down (the palm
/// normal is the hand's -y), clears the table; the same offset with the palm facing up puts the
/// hand under the table top.
#[test]
fn a_goal_from_above_clears_the_table_and_one_from_below_does_not() {
    use unidex_sim::tasks::fpm::goal_clearance_at_rest;
    let cfg = FpmEnvConfig::default();
    let model = common::model();
    let cube = common::cube(0.03);
    let palm_down = palm_down_pose(rapier3d::math::Vector::ZERO).rotation;
    let goal = |palm: rapier3d::math::Rotation| {
        let r = palm.inverse();
        FpmPose {
            position: [0.0, -0.2, 0.0],
            rotation: [r.x, r.y, r.z, r.w],
            joints: [0.0; 18],
        }
    };
    let above = goal_clearance_at_rest(&model, &cfg, &cube, &goal(palm_down));
    let palm_up = palm_down * rapier3d::math::Rotation::from_rotation_x(std::f32::consts::PI);
    let below = goal_clearance_at_rest(&model, &cfg, &cube, &goal(palm_up));
    assert!(above > 0.1, "from above: {above}");
    assert!(below < -0.1, "from below: {below}");
}

#[test]
fn the_home_palm_is_within_reach_and_a_pose_beyond_the_arm_is_not() {
    use unidex_sim::tasks::fpm::goal_reach_at_rest;
    let e = env(FpmEnvConfig::default());
    let home = e.palm_pose_at(&e.home(), &[0.0; 2]);
    let (p, r) = e.palm_reach(&home);
    assert!(p < 1e-4 && r < 1e-3, "home: {p} m {r} rad");
    // A palm-down pose 3 m from the arm's base, beyond the UR10e's 1.3 m reach.
    let far = palm_down_pose(rapier3d::math::Vector::new(3.0, 0.0, 0.3));
    let (p, _) = e.palm_reach(&far);
    assert!(p > 1.0, "far: {p} m");
    // A goal whose palm is 20 cm above a cube at rest, palm down: reachable like home.
    let palm_down = palm_down_pose(rapier3d::math::Vector::ZERO).rotation;
    let r = palm_down.inverse();
    let above = FpmPose {
        position: (r * rapier3d::math::Vector::new(0.0, 0.0, -0.2)).to_array(),
        rotation: [r.x, r.y, r.z, r.w],
        joints: [0.0; 18],
    };
    let (p, r) = goal_reach_at_rest(&e, &common::cube(0.03), &above);
    assert!(p < 1e-3 && r < 1e-2, "above: {p} m {r} rad");
}
