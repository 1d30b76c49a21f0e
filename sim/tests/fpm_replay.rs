//! An FPM episode (issue 15) recorded to MCAP replays bit-exactly through `record::replay`, its
//! log holds the task's own sizes, and the goal is part of the replayed state: a log whose goal
//! was changed diverges at once.

mod common;

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unidex_sim::arm::ArmModel;
use unidex_sim::config::asset_path;
use unidex_sim::record::{fpm_header_for, replay, EpisodeLog, EpisodeRecorder};
use unidex_sim::tasks::fpm::{FpmEnv, FpmEnvConfig, FpmPose, FPM_ACTION_DIM, FPM_OBS_DIM};
use unidex_sim::SimError;

const STEPS: usize = 30;

/// Records STEPS random-action steps of an FPM episode; returns the log and the final hash.
fn record(dir: &std::path::Path) -> (std::path::PathBuf, [u8; 32]) {
    let cfg = FpmEnvConfig::default();
    let arm_text = std::fs::read_to_string(asset_path(&cfg.arm_urdf)).unwrap();
    let arm = ArmModel::from_urdf_str(&arm_text, &asset_path(&cfg.arm_urdf)).unwrap();
    let mut env = FpmEnv::new(cfg, common::model(), Arc::new(arm)).unwrap();
    let object = common::cube(0.03);
    let goal = FpmPose {
        position: [0.0, -0.05, 0.08],
        rotation: [0.0, 0.0, 0.0, 1.0],
        joints: [0.5; 18],
    };
    let mut obs = env.reset(&object, goal, 7);
    let path = dir.join("fpm.mcap");
    let header = fpm_header_for(
        &env,
        7,
        &object,
        [&common::urdf_text(), &arm_text],
        "random",
    );
    let mut rec = EpisodeRecorder::create(&path, &header, &env).unwrap();
    rec.record_initial_observation(&env, &obs).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..STEPS {
        let a: Vec<f32> = (0..FPM_ACTION_DIM)
            .map(|_| rng.random_range(-1.5..1.5))
            .collect();
        let (step, next) = env.step(&a).unwrap();
        obs = next;
        rec.record_fpm_step(&env, &a, &step, &obs).unwrap();
        assert!(!step.done, "the episode must run all {STEPS} steps");
    }
    rec.finish().unwrap();
    (path, env.state_hash())
}

#[test]
fn a_recorded_fpm_episode_replays_bit_exactly_with_the_tasks_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let (path, last) = record(dir.path());
    let log = EpisodeLog::read(&path).unwrap();
    assert!(log.header.fpm.is_some() && log.header.task.is_none());
    assert_eq!(log.steps.len(), STEPS);
    assert_eq!(log.observations.len(), STEPS + 1);
    assert!(log.observations.values().all(|o| o.len() == FPM_OBS_DIM));
    // The logged actions are the clipped ones.
    assert!(log
        .steps
        .iter()
        .all(|s| s.action.len() == FPM_ACTION_DIM && s.action.iter().all(|a| a.abs() <= 1.0)));
    let r = replay(&path).unwrap();
    assert_eq!(r.steps, STEPS);
    let hex: String = last.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(r.final_hash, hex);
}

#[test]
fn a_changed_goal_diverges_at_the_first_state() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = record(dir.path());
    // The header sits outside the compressed chunks: change the first goal joint in place
    // (same byte length).
    let bytes = std::fs::read(&path).unwrap();
    let needle = b"\"joints\":[0.5,";
    let at = bytes
        .windows(needle.len())
        .position(|w| w == needle)
        .expect("goal joints in the header");
    let mut b = bytes.clone();
    b[at + needle.len() - 4..at + needle.len() - 1].copy_from_slice(b"0.6");
    let tampered = dir.path().join("tampered.mcap");
    std::fs::write(&tampered, &b).unwrap();
    assert_eq!(
        EpisodeLog::read(&tampered)
            .unwrap()
            .header
            .fpm
            .unwrap()
            .goal
            .joints[0],
        0.6
    );
    match replay(&tampered) {
        Err(SimError::ReplayDiverged { step, path, .. }) => {
            assert_eq!(step, 0);
            assert_eq!(path, tampered);
        }
        other => panic!("expected divergence at step 0, got {other:?}"),
    }
}
