//! Record → replay is bit-exact; truncated, corrupted or tampered logs give clear errors.
mod common;

use rand::SeedableRng;
use unidex_sim::record::{replay, EpisodeLog};
use unidex_sim::rollout::run_episode;
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::{EnvConfig, GraspEnv, SimError, Task};

fn record(dir: &std::path::Path, steps: usize) -> std::path::PathBuf {
    let cfg = EnvConfig {
        episode_length: steps,
        ..Default::default()
    };
    let mut env = GraspEnv::new(cfg, common::model());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let task = Task::random(0, &mut rng);
    let path = dir.join("ep.mcap");
    run_episode(
        &mut env,
        task,
        &common::cube(0.03),
        &mut ScriptedGrasp::default(),
        11,
        Some((&path, &common::urdf_text())),
    )
    .unwrap();
    path
}

#[test]
fn recorded_episode_replays_bit_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), 120);
    let log = EpisodeLog::read(&path).unwrap();
    assert_eq!(log.steps.len(), 120);
    let r = replay(&path).unwrap();
    assert_eq!(r.steps, 120);
    assert_eq!(r.final_hash, log.steps.last().unwrap().hash);
    assert!(
        !dir.path().join("ep.mcap.tmp").exists(),
        "temp file must be renamed away"
    );
}

#[test]
fn truncated_log_is_an_error_that_counts_complete_steps() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), 40);
    let bytes = std::fs::read(&path).unwrap();
    for cut in [bytes.len() - 1, bytes.len() / 2, 100, 8, 0] {
        let p = dir.path().join(format!("cut{cut}.mcap"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        match EpisodeLog::read(&p) {
            Err(SimError::Mcap { complete_steps, .. }) => assert!(complete_steps <= 40),
            other => panic!("cut at {cut}: expected an Mcap error, got {other:?}"),
        }
        let msg = replay(&p).unwrap_err().to_string();
        assert!(
            msg.contains(&format!("cut{cut}.mcap")),
            "error must name the file: {msg}"
        );
    }
}

#[test]
fn corrupted_bytes_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), 20);
    let bytes = std::fs::read(&path).unwrap();
    let step = (bytes.len() / 97).max(1);
    for i in (0..bytes.len()).step_by(step) {
        let mut b = bytes.clone();
        b[i] ^= 0x5a;
        // Either it still parses (a flipped byte inside a JSON float, say) and replay
        // then reports divergence or success, or it is a typed error: never a panic.
        let _ = EpisodeLog::from_bytes(&b, &path);
    }
}

#[test]
fn tampered_log_reports_the_first_diverging_step() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), 60);
    let log = EpisodeLog::read(&path).unwrap();
    // Metadata records sit outside the compressed chunks: change the object's
    // friction in place (same byte length, so every offset stays valid).
    let bytes = std::fs::read(&path).unwrap();
    let needle = b"\"object_friction\":1.0";
    let at = bytes
        .windows(needle.len())
        .position(|w| w == needle)
        .expect("friction in metadata");
    let mut b = bytes.clone();
    b[at + needle.len() - 3..at + needle.len()].copy_from_slice(b"0.2");
    let tampered = dir.path().join("tampered.mcap");
    std::fs::write(&tampered, &b).unwrap();
    // Where must it diverge? Re-simulate the tampered header ourselves.
    let t = EpisodeLog::read(&tampered).unwrap();
    assert_eq!(t.header.object_friction, 0.2);
    let h = &t.header;
    let object = unidex_sim::TaskObject::new(
        &h.object_name,
        &h.object_category,
        h.object_shape.clone(),
        h.object_mass,
        h.object_friction,
    )
    .unwrap();
    let mut env = GraspEnv::new(h.config().unwrap(), common::model());
    env.reset(h.task.unwrap(), &object);
    let hex = |x: [u8; 32]| x.iter().map(|b| format!("{b:02x}")).collect::<String>();
    let mut first = if hex(env.state_hash()) != log.initial_hash {
        Some(0)
    } else {
        None
    };
    for s in &log.steps {
        env.step(&s.action).unwrap();
        if first.is_none() && hex(env.state_hash()) != s.hash {
            first = Some(s.step);
        }
    }
    let first = first.expect("lower friction must change the grasp");
    match replay(&tampered) {
        Err(SimError::ReplayDiverged { step, path, .. }) => {
            assert_eq!(step, first);
            assert_eq!(path, tampered);
        }
        other => panic!("expected divergence at step {first}, got {other:?}"),
    }
}
