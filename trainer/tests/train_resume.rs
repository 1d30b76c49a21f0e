//! Training runs are bit-reproducible: same config + seed → the same weights, whatever the thread count;
//! a run stopped at any iteration and resumed ends with the weights of an uninterrupted run; damaged
//! checkpoints are clear errors.

use std::path::Path;

mod common;

use sha2::{Digest, Sha256};
use unidex_trainer::train::{train_ppo, Quiet, RunDir, TrainConfig};

fn tiny() -> TrainConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let mut cfg = TrainConfig::from_toml_file(&path).unwrap();
    cfg.train.evaluate = false;
    cfg
}

/// sha256 over every parameter's bits, the normaliser and the RNG position of the newest checkpoint.
fn weights_hash(run: &Path) -> String {
    let (_, ac, state) = RunDir::new(run).load_policy().unwrap();
    let mut h = Sha256::new();
    common::hash_policy(&mut h, &ac);
    h.update(state.rng.word_pos.as_bytes());
    h.update(state.iteration.to_le_bytes());
    common::hex(h)
}

fn metrics_without_timing(run: &Path) -> Vec<String> {
    common::metrics_without(run, &[])
}

/// `cfg` stopped after `stop` iterations and resumed ends with the weights and metrics of the
/// uninterrupted run in `full`; `plain` (the same config without the option under test) trains
/// other weights.
fn resumes_to(full: &Path, cfg: &TrainConfig, stop: usize, plain: &TrainConfig) {
    let dir = full.parent().unwrap();
    let part = dir.join("part");
    train_ppo(cfg, &part, false, Some(stop), &mut Quiet).unwrap();
    train_ppo(cfg, &part, true, None, &mut Quiet).unwrap();
    assert_eq!(weights_hash(full), weights_hash(&part));
    assert_eq!(metrics_without_timing(full), metrics_without_timing(&part));
    let p = dir.join("plain");
    train_ppo(plain, &p, false, None, &mut Quiet).unwrap();
    assert_ne!(weights_hash(full), weights_hash(&p));
}

#[test]
fn same_seed_gives_identical_weights_on_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    let mut cfg = tiny();
    train_ppo(&cfg, &a, false, None, &mut Quiet).unwrap();
    train_ppo(&cfg, &b, false, None, &mut Quiet).unwrap();
    assert_eq!(weights_hash(&a), weights_hash(&b));
    assert_eq!(metrics_without_timing(&a), metrics_without_timing(&b));
    cfg.threads = 1;
    train_ppo(&cfg, &c, false, None, &mut Quiet).unwrap();
    assert_eq!(weights_hash(&a), weights_hash(&c), "1 vs 2 threads");
    // A different seed must give different weights (the hash sees the training).
    cfg.seed += 1;
    let d = dir.path().join("d");
    train_ppo(&cfg, &d, false, None, &mut Quiet).unwrap();
    assert_ne!(weights_hash(&a), weights_hash(&d));
}

#[test]
fn a_stopped_run_resumes_to_the_uninterrupted_weights() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    // Stopped after 6 iterations: the last complete checkpoint is iteration 4, and the metrics of
    // iterations 5 and 6 were written after it (as if killed mid-way between checkpoints).
    let part = dir.path().join("part");
    let s = train_ppo(&cfg, &part, false, Some(6), &mut Quiet).unwrap();
    assert_eq!(s.iterations, 6);
    assert_eq!(RunDir::new(&part).checkpoint_iterations().unwrap(), vec![4]);
    // A half-written checkpoint folder from the kill is ignored.
    std::fs::create_dir_all(part.join("checkpoints/.tmp-iter-000008")).unwrap();
    // Starting again without --resume is refused.
    let e = train_ppo(&cfg, &part, false, None, &mut Quiet).unwrap_err();
    assert!(e.to_string().contains("--resume"), "{e}");
    let s = train_ppo(&cfg, &part, true, None, &mut Quiet).unwrap();
    assert_eq!(s.iterations, cfg.train.iterations);
    assert_eq!(weights_hash(&full), weights_hash(&part));
    assert_eq!(metrics_without_timing(&full), metrics_without_timing(&part));
}

#[test]
fn resume_refuses_another_config_and_damaged_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny();
    let run = dir.path().join("run");
    train_ppo(&cfg, &run, false, Some(4), &mut Quiet).unwrap();
    let mut other = cfg.clone();
    other.ppo.learning_rate *= 2.0;
    let e = train_ppo(&other, &run, true, None, &mut Quiet).unwrap_err();
    assert!(e.to_string().contains("config.toml"), "{e}");

    let ckpt = RunDir::new(&run).latest().unwrap().unwrap();
    let model = ckpt.join("model.safetensors");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
    let e = train_ppo(&cfg, &run, true, None, &mut Quiet).unwrap_err();
    assert!(e.to_string().contains("model.safetensors"), "{e}");

    std::fs::write(&model, &bytes).unwrap();
    std::fs::write(ckpt.join("state.json"), b"{\"format\": 3").unwrap();
    let e = train_ppo(&cfg, &run, true, None, &mut Quiet).unwrap_err();
    assert!(e.to_string().contains("state.json"), "{e}");
}

#[test]
fn a_run_with_the_geometry_stage_resumes_to_the_same_weights() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny();
    cfg.geometry.enabled = true;
    cfg.geometry.samples = 6;
    cfg.geometry.ae = unidex_trainer::geometry::AeConfig {
        points: 32,
        encoder: vec![16, 64],
        decoder: vec![32],
        epochs: 3,
        batch: 3,
        learning_rate: 1e-3,
        seed: 1,
    };
    let (full, part) = (dir.path().join("full"), dir.path().join("part"));
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    assert!(unidex_trainer::train::encoder_path(&RunDir::new(&full)).exists());
    train_ppo(&cfg, &part, false, Some(5), &mut Quiet).unwrap();
    train_ppo(&cfg, &part, true, None, &mut Quiet).unwrap();
    assert_eq!(weights_hash(&full), weights_hash(&part));
    // The feature changed the observations: the same run without it trains other weights.
    let mut plain = cfg.clone();
    plain.geometry.enabled = false;
    let p = dir.path().join("plain");
    train_ppo(&plain, &p, false, None, &mut Quiet).unwrap();
    assert_ne!(weights_hash(&full), weights_hash(&p));
    // A bad latent width is a config error naming the field.
    let mut bad = cfg.clone();
    bad.geometry.ae.encoder = vec![16, 32];
    let e = bad.validate("x.toml").unwrap_err().to_string();
    assert!(e.contains("geometry.ae"), "{e}");
}

/// The scripted-teacher warm start (DAgger rounds with an aggregated dataset, then PPO with its own
/// σ and a fresh Adam) is part of the reproducible run: runs stopped inside the warm start (resumed
/// with the dataset saved beside the checkpoint) and right after it (before the hand-over to PPO
/// ran) resume to the uninterrupted weights; β follows its schedule; PPO starts from the configured σ.
#[test]
fn warm_start_is_reproducible_across_the_hand_over_to_ppo() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny();
    cfg.train.checkpoint_every = 2;
    cfg.warm_start = unidex_trainer::train::WarmStartConfig {
        teacher: unidex_trainer::train::WarmTeacher::Scripted,
        rounds: 3,
        beta_rounds: 2,
        buffer_rounds: 2,
        epochs: 3,
        minibatch: 16,
        learning_rate: 3e-3,
        ppo_std: 0.3,
        ..Default::default()
    };
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let metrics = RunDir::new(&full).read_metrics().unwrap();
    let warm: Vec<_> = metrics
        .iter()
        .filter(|m| m["phase"] == "warm_start")
        .collect();
    assert_eq!(warm.len(), 3, "one metrics line per round");
    let betas: Vec<f64> = warm.iter().map(|m| m["beta"].as_f64().unwrap()).collect();
    assert_eq!(betas, vec![1.0, 0.5, 0.0]);
    assert!(warm
        .iter()
        .all(|m| m["action_loss"].as_f64().unwrap() > 0.0));
    // PPO iterations follow, with σ starting from ppo_std.
    let first_ppo = metrics.iter().find(|m| m.get("phase").is_none()).unwrap();
    assert_eq!(first_ppo["iteration"], 7);
    let (_, ac, _) = RunDir::new(&full).load_policy().unwrap();
    assert!(
        ac.std().iter().all(|s| (s - 0.3).abs() < 0.1),
        "{:?}",
        ac.std()
    );
    // Warm-start checkpoints carry the DAgger dataset, PPO checkpoints do not.
    let ck = RunDir::new(&full).checkpoint_path(6);
    assert!(ck.join("warm_start_dagger.safetensors").exists());
    assert!(!RunDir::new(&full)
        .checkpoint_path(8)
        .join("warm_start_dagger.safetensors")
        .exists());

    // Stopped after 3 iterations (a round is 2 iterations, so it stops at 4: inside the warm start)
    // and after 7 (newest checkpoint 6, the end of the warm start).
    for (stop, newest) in [(3, 4), (7, 6)] {
        let part = dir.path().join(format!("part-{stop}"));
        train_ppo(&cfg, &part, false, Some(stop), &mut Quiet).unwrap();
        assert_eq!(
            RunDir::new(&part).checkpoint_iterations().unwrap().last(),
            Some(&newest)
        );
        train_ppo(&cfg, &part, true, None, &mut Quiet).unwrap();
        assert_eq!(
            weights_hash(&full),
            weights_hash(&part),
            "stopped after {stop}"
        );
        assert_eq!(metrics_without_timing(&full), metrics_without_timing(&part));
    }
    // A damaged dataset is an error naming its file.
    let part = dir.path().join("damaged");
    train_ppo(&cfg, &part, false, Some(3), &mut Quiet).unwrap();
    let p = RunDir::new(&part)
        .checkpoint_path(4)
        .join("warm_start_dagger.safetensors");
    std::fs::write(&p, b"not a buffer").unwrap();
    let e = train_ppo(&cfg, &part, true, None, &mut Quiet)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("iter-000004") && e.contains("warm_start_dagger"),
        "{e}"
    );
}

/// Desynchronised episodes (the released code's random first-episode lengths): the envs really run
/// out of phase, a checkpoint taken in mid-episode stores every env's episode state, and a run
/// killed there resumes to the uninterrupted weights and metrics.
#[test]
fn desynchronised_training_killed_mid_episode_resumes_bit_identically() {
    use unidex_trainer::train::runner_file::{load_runner_state, runner_path};
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny();
    cfg.ppo.desync_episodes = true;
    cfg.train.iterations = 9;
    cfg.train.checkpoint_every = 3; // not a multiple of the 2 iterations of an episode
    cfg.validate("desync").unwrap();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let ck = RunDir::new(&full).latest().unwrap().unwrap();
    let state = load_runner_state(&runner_path(&ck)).unwrap();
    assert!(state.started);
    assert!(
        state.steps.windows(2).any(|w| w[0] != w[1]),
        "envs in phase: {:?}",
        state.steps
    );
    assert!(state.lengths.iter().all(|&l| l <= cfg.env.episode_length));

    let part = dir.path().join("part");
    train_ppo(&cfg, &part, false, Some(5), &mut Quiet).unwrap();
    assert_eq!(RunDir::new(&part).checkpoint_iterations().unwrap(), vec![3]);
    train_ppo(&cfg, &part, true, None, &mut Quiet).unwrap();
    assert_eq!(weights_hash(&full), weights_hash(&part));
    assert_eq!(metrics_without_timing(&full), metrics_without_timing(&part));
    // The same run with synchronised episodes trains other weights.
    let mut sync = cfg.clone();
    sync.ppo.desync_episodes = false;
    sync.train.iterations = 8;
    sync.train.checkpoint_every = 4;
    let s = dir.path().join("sync");
    train_ppo(&sync, &s, false, None, &mut Quiet).unwrap();
    assert_ne!(weights_hash(&full), weights_hash(&s));
    // A damaged runner state is an error naming its file.
    let stopped = dir.path().join("stopped");
    train_ppo(&cfg, &stopped, false, Some(4), &mut Quiet).unwrap();
    std::fs::write(
        runner_path(&RunDir::new(&stopped).checkpoint_path(3)),
        b"junk",
    )
    .unwrap();
    let e = train_ppo(&cfg, &stopped, true, None, &mut Quiet)
        .unwrap_err()
        .to_string();
    assert!(e.contains("runner.safetensors"), "{e}");
}

/// Correlated exploration noise (`ppo.noise_correlation`, with desynchronised episodes so that a
/// checkpoint falls in mid-episode): a checkpoint stores every
/// env's noise, a run killed there resumes to the uninterrupted weights and metrics, and the noise
/// changes what is learned (the white-noise run trains other weights).
#[test]
fn correlated_noise_training_killed_mid_episode_resumes_bit_identically() {
    use unidex_trainer::train::runner_file::{load_runner_state, runner_path};
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny();
    cfg.ppo.noise_correlation = Some(0.9);
    cfg.ppo.desync_episodes = true; // checkpoints in mid-episode need desynchronised episodes
    cfg.train.iterations = 9;
    cfg.train.checkpoint_every = 3; // not a multiple of the 2 iterations of an episode
    cfg.validate("noise").unwrap();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let ck = RunDir::new(&full).latest().unwrap().unwrap();
    let state = load_runner_state(&runner_path(&ck)).unwrap();
    assert_eq!(state.noise.len(), cfg.ppo.num_envs * 24);
    assert!(state.noise.iter().all(|v| v.is_finite()) && state.noise.iter().any(|&v| v != 0.0));

    let mut white = cfg.clone();
    white.ppo.noise_correlation = None;
    resumes_to(&full, &cfg, 5, &white);
    let mut bad = cfg.clone();
    bad.ppo.noise_correlation = Some(1.0);
    let e = bad.validate("bad.toml").unwrap_err().to_string();
    assert!(
        e.contains("ppo.noise_correlation") && e.contains("bad.toml"),
        "{e}"
    );
}

/// The lift-target curriculum (`ppo.lift_height_start`, with desynchronised episodes so that envs
/// start episodes at different heights and a checkpoint falls in mid-episode): each env's height is
/// part of the checkpoint, a run killed there resumes to the uninterrupted weights and metrics, every
/// iteration logs its height, and the curriculum changes what is learned.
#[test]
fn lift_curriculum_training_killed_mid_episode_resumes_bit_identically() {
    use unidex_trainer::train::runner_file::{load_runner_state, runner_path};
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny();
    cfg.ppo.num_envs = 8; // enough envs that their first episodes end in different iterations
    cfg.ppo.lift_height_start = Some(0.05);
    cfg.ppo.lift_ramp_steps = 4 * (cfg.ppo.num_envs * cfg.ppo.rollout_steps) as u64;
    cfg.ppo.desync_episodes = true;
    cfg.train.iterations = 9;
    cfg.train.checkpoint_every = 3;
    cfg.train.keep_checkpoints = 3; // iteration 3's, in mid-ramp, is read below
    cfg.validate("ramp").unwrap();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let first = RunDir::new(&full).checkpoint_path(3);
    let state = load_runner_state(&runner_path(&first)).unwrap();
    assert_eq!(state.lift_heights.len(), cfg.ppo.num_envs);
    let h = &state.lift_heights;
    assert!(
        h.iter().all(|&x| (0.05..=0.2).contains(&x)) && h.windows(2).any(|w| w[0] != w[1]),
        "{h:?}"
    );
    let logged: Vec<f64> = RunDir::new(&full)
        .read_metrics()
        .unwrap()
        .iter()
        .map(|m| m["lift_height"].as_f64().unwrap())
        .collect();
    assert_eq!(logged.len(), 9);
    assert!(
        (logged[0] - 0.05).abs() < 1e-6 && (logged[8] - 0.2).abs() < 1e-6,
        "{logged:?}"
    );
    assert!(logged.windows(2).all(|w| w[0] <= w[1]), "{logged:?}");

    let mut plain = cfg.clone();
    plain.ppo.lift_height_start = None;
    plain.ppo.lift_ramp_steps = 0;
    resumes_to(&full, &cfg, 5, &plain);
}

/// The training start jitter (`ppo.start_jitter`, with desynchronised episodes so that a checkpoint
/// falls in mid-episode): each env's start offset is part of the checkpoint, within the jitter's
/// bounds and different from env to env; a run killed there resumes to the uninterrupted weights and
/// metrics, and the jitter changes what is learned.
#[test]
fn start_jitter_training_killed_mid_episode_resumes_bit_identically() {
    use unidex_trainer::train::runner_file::{load_runner_state, runner_path};
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny();
    cfg.ppo.num_envs = 8;
    cfg.ppo.start_jitter = Some([0.01, 3.0]);
    cfg.ppo.desync_episodes = true;
    cfg.train.iterations = 9;
    cfg.train.checkpoint_every = 3;
    cfg.train.keep_checkpoints = 3;
    cfg.validate("jitter").unwrap();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let state = load_runner_state(&runner_path(&RunDir::new(&full).checkpoint_path(3))).unwrap();
    let o = &state.start_offsets;
    assert_eq!(o.len(), cfg.ppo.num_envs);
    let norm = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
    assert!(
        o.iter()
            .all(|v| norm(&v[..3]) <= 0.01 + 1e-6 && norm(&v[3..]) <= 3f32.to_radians() + 1e-6)
            && o.windows(2).all(|w| w[0] != w[1]),
        "{o:?}"
    );
    let mut plain = cfg.clone();
    plain.ppo.start_jitter = None;
    resumes_to(&full, &cfg, 5, &plain);
}

/// The tiny config with a lift target of 1 mm (the lift-target curriculum held at its start), so the
/// resting object is a success and the success switch of the options that watch it falls inside a
/// run of about ten iterations.
fn switching_tiny() -> TrainConfig {
    let mut cfg = tiny();
    cfg.ppo.num_envs = 8;
    cfg.ppo.desync_episodes = true;
    cfg.ppo.lift_height_start = Some(0.001);
    cfg.ppo.lift_ramp_steps = 1 << 40;
    cfg.ppo.lr_switch_episodes = 40.0;
    cfg
}

/// The switched learning-rate floor (`ppo.lr_min_explore`): the floor is `lr_min_explore` until
/// the mean sticky training success reaches `lr_switch_success`, then `lr_min`, latched. A lift
/// target of 1 mm (the lift-target curriculum held at its start) makes the resting object a
/// success, so the switch falls inside this tiny run; the floor's state is part of `state.json`,
/// a run killed before the switch resumes to the uninterrupted weights and metrics (the same
/// switch iteration), and the floor changes what is learned.
#[test]
fn the_switched_lr_floor_is_logged_latched_and_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = switching_tiny();
    cfg.ppo.lr_min_explore = Some(cfg.ppo.learning_rate);
    cfg.ppo.desired_kl = 1e-5; // every minibatch divides the rate, so the floor binds
    cfg.train.iterations = 9;
    cfg.train.checkpoint_every = 3;
    cfg.validate("floor").unwrap();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let metrics = RunDir::new(&full).read_metrics().unwrap();
    let floors: Vec<f64> = metrics
        .iter()
        .map(|m| m["lr_floor"].as_f64().unwrap())
        .collect();
    let explore = cfg.ppo.learning_rate as f64;
    let switch = floors
        .iter()
        .position(|&f| f != explore)
        .expect("no switch");
    assert!(switch > 3, "switched at iteration {switch}: {floors:?}");
    assert!(
        floors[switch..].iter().all(|&f| f == cfg.ppo.lr_min as f64),
        "{floors:?}"
    );
    // The rate sits on the exploration floor until the switch, then falls below it.
    let lr = |i: usize| metrics[i]["learning_rate"].as_f64().unwrap();
    assert_eq!(lr(switch - 1), explore);
    assert!(lr(metrics.len() - 1) < explore);
    let ck = RunDir::new(&full).latest().unwrap().unwrap();
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ck.join("state.json")).unwrap()).unwrap();
    let at = state["lr_floor"]["switched_at"].as_u64().unwrap();
    assert_eq!(at, metrics[switch - 1]["env_steps"].as_u64().unwrap());

    let mut plain = cfg.clone();
    plain.ppo.lr_min_explore = None;
    resumes_to(&full, &cfg, 3, &plain);
}

/// The options that wait for the success switch — the KL-target anneal (`ppo.desired_kl_final`),
/// the discount rise (`ppo.gamma_final`), the smoothness loss with `smoothness_after_switch` and
/// the σ ceiling with `std_anneal_after_switch` — leave the updates before it untouched (the same KL target, no
/// smoothness loss, no ceiling), act from it (watched without `lr_min_explore`), and a run stopped
/// before the switch resumes to the uninterrupted weights and metrics.
#[test]
fn the_options_after_the_success_switch_act_from_it_and_resume_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = switching_tiny();
    cfg.ppo.desired_kl_final = Some(cfg.ppo.desired_kl / 8.0);
    cfg.ppo.kl_anneal_steps = 2 * (cfg.ppo.num_envs * cfg.ppo.rollout_steps) as u64;
    cfg.ppo.smoothness_coef = 0.1;
    cfg.ppo.smoothness_after_switch = true;
    cfg.ppo.std_final = Some(0.3);
    cfg.ppo.std_anneal_steps = 2 * (cfg.ppo.num_envs * cfg.ppo.rollout_steps) as u64;
    cfg.ppo.std_anneal_after_switch = true;
    cfg.ppo.gamma_final = Some(0.99);
    cfg.ppo.gamma_anneal_steps = 2 * (cfg.ppo.num_envs * cfg.ppo.rollout_steps) as u64;
    cfg.train.iterations = 11;
    cfg.train.checkpoint_every = 3;
    cfg.validate("after-switch").unwrap();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let metrics = RunDir::new(&full).read_metrics().unwrap();
    let kl: Vec<f64> = metrics
        .iter()
        .map(|m| m["kl_target"].as_f64().unwrap())
        .collect();
    let smooth = |i: usize| metrics[i]["smoothness_loss"].as_f64().unwrap();
    let first = cfg.ppo.desired_kl as f64;
    // The first update after the switch has the smoothness loss and the anneal's first target
    // (`desired_kl`: no env steps since the switch yet); the targets fall from the next on.
    let switch = (0..kl.len())
        .position(|i| smooth(i) > 0.0)
        .expect("no switch");
    assert!(switch > 3, "switched before iteration {switch}: {kl:?}");
    assert!((0..=switch).all(|i| kl[i] == first), "{kl:?}");
    assert!((switch..kl.len()).all(|i| smooth(i) > 0.0));
    assert!((switch + 1..kl.len()).all(|i| kl[i] < first), "{kl:?}");
    assert_eq!(kl[kl.len() - 1], cfg.ppo.desired_kl_final.unwrap() as f64);
    // The discount: γ before the switch and at it, rising after it, `gamma_final` at the end.
    let gamma: Vec<f64> = metrics
        .iter()
        .map(|m| m["gamma"].as_f64().unwrap())
        .collect();
    let g0 = cfg.ppo.gamma as f64;
    assert!((0..=switch).all(|i| gamma[i] == g0), "{gamma:?}");
    assert!(
        (switch + 1..gamma.len()).all(|i| gamma[i] > g0),
        "{gamma:?}"
    );
    assert_eq!(gamma[gamma.len() - 1], 0.99f32 as f64);
    let (_, ac, _) = RunDir::new(&full).load_policy().unwrap();
    assert!(ac.std().iter().all(|&s| s <= 0.3 + 1e-6), "{:?}", ac.std());

    let mut plain = cfg.clone();
    plain.ppo.desired_kl_final = None;
    plain.ppo.kl_anneal_steps = 0;
    plain.ppo.smoothness_coef = 0.0;
    plain.ppo.smoothness_after_switch = false;
    plain.ppo.std_final = None;
    plain.ppo.std_anneal_steps = 0;
    plain.ppo.std_anneal_after_switch = false;
    plain.ppo.gamma_final = None;
    plain.ppo.gamma_anneal_steps = 0;
    // Before the switch the plain run is the same run, iteration for iteration.
    let p = dir.path().join("plain-prefix");
    train_ppo(&plain, &p, false, Some(switch - 1), &mut Quiet).unwrap();
    let plain_metrics = RunDir::new(&p).read_metrics().unwrap();
    for (a, b) in metrics.iter().zip(&plain_metrics) {
        assert_eq!(a["policy_loss"], b["policy_loss"]);
        assert_eq!(a["mean_std"], b["mean_std"]);
    }
    resumes_to(&full, &cfg, 3, &plain);
}

/// The σ ceiling (`ppo.std_final`): σ falls with the env steps to at most `std_final`, a stopped
/// run resumes to the uninterrupted weights and metrics, and the ceiling changes what is learned.
#[test]
fn the_std_ceiling_binds_and_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny();
    cfg.ppo.std_final = Some(0.3);
    cfg.ppo.std_anneal_steps = 4 * (cfg.ppo.num_envs * cfg.ppo.rollout_steps) as u64;
    cfg.train.iterations = 8;
    cfg.train.checkpoint_every = 2;
    cfg.validate("std").unwrap();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let std: Vec<f64> = RunDir::new(&full)
        .read_metrics()
        .unwrap()
        .iter()
        .map(|m| m["mean_std"].as_f64().unwrap())
        .collect();
    // The mean σ is logged after the update, before the cap: it may exceed the previous cap only
    // by one update's step.
    assert!(std[7] < 0.35 && std[0] > 0.6, "{std:?}");
    let (_, ac, _) = RunDir::new(&full).load_policy().unwrap();
    assert!(ac.std().iter().all(|&s| s <= 0.3 + 1e-6), "{:?}", ac.std());

    let mut plain = cfg.clone();
    plain.ppo.std_final = None;
    plain.ppo.std_anneal_steps = 0;
    resumes_to(&full, &cfg, 3, &plain);
}

/// Value normalisation (`ppo.normalize_value`): the return statistics are part of the checkpoint
/// (`state.json`), a stopped run resumes to the uninterrupted weights and metrics, and the option
/// changes what is learned.
#[test]
fn value_normalised_training_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny();
    cfg.ppo.normalize_value = true;
    cfg.train.iterations = 8;
    cfg.train.checkpoint_every = 2;
    cfg.validate("value-norm").unwrap();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let ck = RunDir::new(&full).latest().unwrap().unwrap();
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ck.join("state.json")).unwrap()).unwrap();
    let vn = &state["value_norm"];
    assert!(vn["count"].as_f64().unwrap() > 1.0, "{vn}");
    assert!(vn["var"][0].as_f64().unwrap() > 0.0, "{vn}");

    let part = dir.path().join("part");
    train_ppo(&cfg, &part, false, Some(3), &mut Quiet).unwrap();
    train_ppo(&cfg, &part, true, None, &mut Quiet).unwrap();
    assert_eq!(weights_hash(&full), weights_hash(&part));
    assert_eq!(metrics_without_timing(&full), metrics_without_timing(&part));

    let mut plain = cfg.clone();
    plain.ppo.normalize_value = false;
    let p = dir.path().join("plain");
    train_ppo(&plain, &p, false, None, &mut Quiet).unwrap();
    assert_ne!(weights_hash(&full), weights_hash(&p));
    let ck = RunDir::new(&p).latest().unwrap().unwrap();
    let text = std::fs::read_to_string(ck.join("state.json")).unwrap();
    assert!(!text.contains("value_norm"), "{text}");
}
