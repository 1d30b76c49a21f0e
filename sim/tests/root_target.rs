//! The wrist-target root (`[env.physics.actuators] root_control = "target"`): zero action holds the
//! palm where it is, a sustained action moves the target at its speed and the palm follows, the
//! target never leads the palm by more than its bounds, the same actions give the same state
//! hashes, and bad gains are errors naming their field.
mod common;

use rapier3d::math::{Pose, Rotation, Vector};
use unidex_sim::env::{
    move_root_target, track_root_target, ROOT_TARGET_MAX_LEAD, ROOT_TARGET_MAX_TURN,
};
use unidex_sim::hand::{ActuatorConfig, RootControl};
use unidex_sim::observation::{layout, ACTION_DIM};
use unidex_sim::task::Task;
use unidex_sim::{EnvConfig, GraspEnv};

fn target_cfg() -> EnvConfig {
    let mut cfg = EnvConfig {
        episode_length: 200,
        ..Default::default()
    };
    let a = &mut cfg.physics.actuators;
    a.root_control = RootControl::Target;
    a.root_linear_damping = 100.0;
    a.root_angular_damping = 100.0;
    a.root_max_force = 20.0;
    a.root_max_torque = 1.0;
    cfg
}

fn wrist(obs: &[f32]) -> Vector {
    let r = layout::ROOT_POS.start;
    Vector::new(obs[r], obs[r + 1], obs[r + 2])
}

/// Palm positions over `steps` control steps of `action` (fingers open), and the state hashes.
fn run(action: [f32; ACTION_DIM], steps: usize) -> (Vec<Vector>, Vec<[u8; 32]>) {
    let mut env = GraspEnv::new(target_cfg(), common::model());
    let object = common::cube(0.03);
    let mut obs = env.reset(Task::new(0, [0.0, 0.0, 0.0, 1.0]), &object);
    let (mut at, mut hashes) = (vec![wrist(&obs)], Vec::new());
    for _ in 0..steps {
        obs = env.step(&action).unwrap().1;
        at.push(wrist(&obs));
        hashes.push(env.state_hash());
    }
    (at, hashes)
}

#[test]
fn zero_action_holds_the_palm_and_a_sustained_action_moves_it() {
    let mut a = [0.0f32; ACTION_DIM];
    a[6..].fill(-1.0); // fingers open, clear of the object
    let (still, h1) = run(a, 120);
    let drift = (still[120] - still[0]).length();
    assert!(drift < 1e-3, "zero action drifted {drift} m");
    let (again, h2) = run(a, 120);
    assert_eq!(h1, h2);
    assert_eq!(still, again);

    a[0] = 1.0; // +x at root_target_speed (0.5 m/s), for 1 s at 60 Hz
    let (moved, h3) = run(a, 60);
    let dx = moved[60].x - moved[0].x;
    assert!(dx > 0.15, "moved {dx} m in 1 s");
    assert!((moved[60].y - moved[0].y).abs() < 0.01 && (moved[60].z - moved[0].z).abs() < 0.01);
    assert_ne!(h1[..60], h3[..]);
}

#[test]
fn the_target_leads_within_bounds_and_the_wrench_is_clipped() {
    let act = ActuatorConfig {
        root_control: RootControl::Target,
        root_target_speed: 10.0,
        root_target_rate: 50.0,
        ..ActuatorConfig::default()
    };
    let palm = Pose::from_parts(Vector::new(0.1, 0.0, 0.2), Rotation::from_rotation_x(3.0));
    let mut a = [0.0f32; ACTION_DIM];
    assert_eq!(move_root_target(palm, palm, &a, 1.0 / 60.0, &act), palm);
    a[..6].copy_from_slice(&[1.0, 1.0, -1.0, 1.0, -1.0, 1.0]);
    let mut t = palm;
    for _ in 0..20 {
        t = move_root_target(t, palm, &a, 1.0 / 60.0, &act);
        let lead = (t.translation - palm.translation).length();
        assert!(lead <= ROOT_TARGET_MAX_LEAD * (1.0 + 1e-5), "{lead}");
        let q = t.rotation * palm.rotation.inverse();
        let turn = 2.0 * q.w.abs().min(1.0).acos();
        assert!(turn <= ROOT_TARGET_MAX_TURN * (1.0 + 1e-4), "{turn}");
    }
    let (f, tau) = track_root_target(t, palm, &act);
    assert!((f.length() - act.root_max_force).abs() < 1e-4, "{f:?}");
    assert!(
        tau.length() <= act.root_max_torque * (1.0 + 1e-5),
        "{tau:?}"
    );
    // The force points from the palm to the target.
    assert!(f.dot(t.translation - palm.translation) > 0.0);
    // A small lead gives a proportional, unclipped force.
    let near = Pose::from_parts(
        palm.translation + Vector::new(0.0, 0.0, 0.01),
        palm.rotation,
    );
    let (f, tau) = track_root_target(near, palm, &act);
    assert!(
        (f.z - 0.01 * act.root_kp).abs() < 1e-4 && tau.length() < 1e-5,
        "{f:?} {tau:?}"
    );
}

#[test]
fn bad_target_gains_name_their_field() {
    for field in [
        "root_target_speed",
        "root_target_rate",
        "root_kp",
        "root_kp_rot",
    ] {
        let mut cfg = target_cfg();
        let a = &mut cfg.physics.actuators;
        match field {
            "root_target_speed" => a.root_target_speed = 0.0,
            "root_target_rate" => a.root_target_rate = f32::NAN,
            "root_kp" => a.root_kp = -1.0,
            _ => a.root_kp_rot = f32::INFINITY,
        }
        let e = cfg.validate("env.toml").unwrap_err().to_string();
        assert!(e.contains(field) && e.contains("env.toml"), "{e}");
    }
}

/// A scripted episode on the wrist-target root, recorded to MCAP, replays bit-exactly (the target
/// is re-derived from the recorded actions and is part of every step's state hash).
#[test]
fn a_recorded_target_root_episode_replays_bit_exactly() {
    use unidex_sim::record::{replay, EpisodeLog};
    use unidex_sim::rollout::run_episode;
    use unidex_sim::scripted::ScriptedGrasp;
    let dir = tempfile::tempdir().unwrap();
    let cfg = EnvConfig {
        episode_length: 120,
        ..target_cfg()
    };
    let mut env = GraspEnv::new(cfg, common::model());
    let path = dir.path().join("target.mcap");
    run_episode(
        &mut env,
        Task::new(0, [0.0, 0.0, 0.0, 1.0]),
        &common::cube(0.03),
        &mut ScriptedGrasp::default(),
        11,
        Some((&path, &common::urdf_text())),
    )
    .unwrap();
    let log = EpisodeLog::read(&path).unwrap();
    let r = replay(&path).unwrap();
    assert_eq!(r.steps, 120);
    assert_eq!(r.final_hash, log.steps.last().unwrap().hash);
}
