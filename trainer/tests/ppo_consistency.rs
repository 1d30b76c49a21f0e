//! The PPO update sees the same policy that collected the rollout: with a vanishing learning rate the
//! probability ratios stay at 1 (no clipping) and the KL stays at 0.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::objects::Split;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_trainer::ppo::{ppo_update, ActorCritic, RolloutBuffer};
use unidex_trainer::runner::EnvRunner;
use unidex_trainer::train::{fresh_model, load_hand, TrainConfig};

#[test]
fn a_tiny_learning_rate_leaves_ratios_at_one() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let mut cfg = TrainConfig::from_toml_file(&path).unwrap();
    cfg.ppo.learning_rate = 1e-9;
    cfg.ppo.desired_kl = 0.0;
    let model = load_hand(&cfg).unwrap();
    let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    let (mut ac, mut adam) = fresh_model(&cfg);
    let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model);
    let mut buf = RolloutBuffer::new(cfg.ppo.rollout_steps, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let par = faer::Par::Seq;
    for _ in 0..3 {
        runner
            .collect(&mut ac, &set, &mut buf, &mut rng, &cfg.ppo, par)
            .unwrap();
        let s = ppo_update(&mut ac, &mut adam, &mut buf, &cfg.ppo, &mut rng, par).unwrap();
        println!("{s:?}");
        assert_eq!(s.clip_fraction, 0.0, "{s:?}");
        assert!(s.kl < 1e-6, "{s:?}");
    }
}

/// `ppo.normalize_observations = false` (the released code's raw observations) leaves the
/// normaliser at its initial identity, so the networks see the raw observations clipped; the
/// default updates it from the first rollout on.
#[test]
fn the_observation_normaliser_is_updated_only_when_enabled() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let mut cfg = TrainConfig::from_toml_file(&path).unwrap();
    assert!(cfg.ppo.normalize_observations, "the default");
    let model = load_hand(&cfg).unwrap();
    let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    for normalize in [true, false] {
        cfg.ppo.normalize_observations = normalize;
        let (mut ac, _) = fresh_model(&cfg);
        let initial = ac.norm.clone();
        let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model.clone());
        let mut buf =
            RolloutBuffer::new(cfg.ppo.rollout_steps, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        runner
            .collect(&mut ac, &set, &mut buf, &mut rng, &cfg.ppo, faer::Par::Seq)
            .unwrap();
        assert_eq!(ac.norm != initial, normalize, "normalize = {normalize}");
        if !normalize {
            let clip = cfg.ppo.clip_observations;
            let raw: Vec<f32> = buf.raw_obs.iter().map(|v| v.clamp(-clip, clip)).collect();
            assert_eq!(
                buf.obs, raw,
                "the networks saw the clipped raw observations"
            );
        }
    }
}

/// Records the raw observations a policy is given.
struct Recorder(Vec<f32>);

impl unidex_trainer::runner::BatchPolicy for Recorder {
    fn act(&mut self, obs: &[f32], actions: &mut [f32]) -> unidex_trainer::Result<()> {
        if self.0.is_empty() {
            self.0 = obs.to_vec();
        }
        actions.fill(0.0);
        Ok(())
    }
}

#[test]
fn task_geometry_features_fill_the_observation_slot() {
    use unidex_sim::observation::{layout, GEOMETRY_DIM};
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let cfg = TrainConfig::from_toml_file(&path).unwrap();
    let model = load_hand(&cfg).unwrap();
    let mut set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    let n_tasks = set.tasks.len();
    let feats: Vec<f32> = (0..n_tasks * GEOMETRY_DIM)
        .map(|i| (i as f32) * 0.01)
        .collect();
    set.features = Some(feats.clone());
    let mut runner = EnvRunner::new(n_tasks, &cfg.env, model);
    let mut rec = Recorder(Vec::new());
    runner.evaluate(&mut rec, &set).unwrap();
    for (e, &t) in runner.task_ids().iter().enumerate() {
        let got = &rec.0[e * OBS_DIM + layout::GEOMETRY.start..e * OBS_DIM + layout::GEOMETRY.end];
        assert_eq!(
            got,
            &feats[t * GEOMETRY_DIM..(t + 1) * GEOMETRY_DIM],
            "env {e}"
        );
    }
}

/// `tiny.toml` with `rollout_steps` per rollout, and a fresh policy of it whose last actor layer is
/// scaled 80×: clearly non-zero mean actions, past ±1 on many channels.
fn tiny_with_loud_teacher(rollout_steps: usize) -> (TrainConfig, ActorCritic) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let mut cfg = TrainConfig::from_toml_file(&path).unwrap();
    cfg.ppo.rollout_steps = rollout_steps;
    let (mut teacher, _) = fresh_model(&cfg);
    let last = teacher.actor.layers.len() - 1;
    for w in teacher.actor.layers[last].weight.value.as_mut_slice() {
        *w *= 80.0;
    }
    (cfg, teacher)
}

/// DAgger in the envs: a student distilled from a fixed teacher (1 rollout step per iteration, as in
/// Table 5, 4 passes over the aggregated data each) ends much closer to the teacher's actions on the
/// visited states.
#[test]
fn dagger_in_the_envs_moves_the_student_toward_the_teacher() {
    use unidex_trainer::distill::{dagger_iteration, DaggerBuffer, DistillLabels};
    use unidex_trainer::nn::Adam;
    let (mut cfg, teacher) = tiny_with_loud_teacher(1);
    let model = load_hand(&cfg).unwrap();
    let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    cfg.seed += 1;
    let (mut student, _) = fresh_model(&cfg);
    let mut adam = Adam::new(1e-3);
    let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model);
    let mut buf = RolloutBuffer::new(1, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
    let mut data = DaggerBuffer::new(2000, OBS_DIM, ACTION_DIM);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut teachers = [teacher];
    let mut losses = Vec::new();
    for _ in 0..48 {
        let (_, l) = dagger_iteration(
            &mut runner,
            &mut student,
            &mut teachers,
            &|_| 0,
            &set,
            &mut buf,
            &mut data,
            &mut adam,
            &cfg.ppo,
            4,
            DistillLabels::Clamped,
            &mut rng,
            faer::Par::Seq,
        )
        .unwrap();
        losses.push(l.action);
    }
    // The aggregated data grows with new states, so compare the end with the worst point.
    let peak = losses.iter().cloned().fold(0.0, f64::max);
    let end = losses[losses.len() - 1];
    println!("action loss peak {peak:.4} → {end:.4}");
    assert!(end < 0.4 * peak, "{losses:?}");
}

/// `pipeline.distill_labels`: one DAgger iteration from a teacher whose mean saturates stores its
/// mean clipped to the action box ("clamped", the default) or exactly as its actor outputs it
/// ("raw", past ±1), on the same visited states.
#[test]
fn dagger_labels_are_the_teachers_mean_clipped_or_raw() {
    use unidex_trainer::distill::{dagger_iteration, DaggerBuffer, DistillLabels};
    use unidex_trainer::nn::Adam;
    let (cfg, mut teacher) = tiny_with_loud_teacher(2);
    let model = load_hand(&cfg).unwrap();
    let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    let label = |labels: DistillLabels| {
        let (mut student, _) = fresh_model(&cfg);
        let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model.clone());
        let mut buf = RolloutBuffer::new(2, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
        let mut data = DaggerBuffer::new(64, OBS_DIM, ACTION_DIM);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut teachers = [teacher.clone()];
        dagger_iteration(
            &mut runner,
            &mut student,
            &mut teachers,
            &|_| 0,
            &set,
            &mut buf,
            &mut data,
            &mut Adam::new(0.0),
            &cfg.ppo,
            1,
            labels,
            &mut rng,
            faer::Par::Seq,
        )
        .unwrap();
        let idx: Vec<usize> = (0..data.len()).collect();
        let (obs, actions) = data.gather(&idx);
        (obs.as_slice().to_vec(), actions.as_slice().to_vec())
    };
    let (obs_c, clamped) = label(DistillLabels::Clamped);
    let (obs_r, raw) = label(DistillLabels::Raw);
    assert_eq!(
        obs_c, obs_r,
        "the same states (the student's rollout does not read the labels)"
    );
    // Row by row, as the labels are made.
    let mean: Vec<f32> = obs_r
        .chunks(OBS_DIM)
        .flat_map(|o| {
            let m = teacher.mean(&teacher.normalized(o), faer::Par::Seq);
            m.as_slice()[..ACTION_DIM].to_vec()
        })
        .collect();
    assert_eq!(raw, mean);
    let past = raw.iter().filter(|a| a.abs() > 1.0).count();
    assert!(
        past > raw.len() / 10,
        "{past} of {} labels past ±1",
        raw.len()
    );
    for (c, r) in clamped.iter().zip(&raw) {
        assert_eq!(*c, r.clamp(-1.0, 1.0));
    }
}

/// Lag-1 autocorrelation of the standardised exploration noise `ε = (a − μ)/σ` of the channels
/// `channels`, over consecutive steps of the same env within one rollout.
fn lag1_correlation(buf: &RolloutBuffer, n: usize, channels: std::ops::Range<usize>) -> f64 {
    let std: Vec<f32> = buf.log_std.iter().map(|l| l.exp()).collect();
    let eps = |i: usize, j: usize| {
        ((buf.actions[i * ACTION_DIM + j] - buf.mean[i * ACTION_DIM + j]) / std[j]) as f64
    };
    let (mut xy, mut xx, mut yy) = (0.0, 0.0, 0.0);
    for t in 1..buf.steps {
        for e in 0..n {
            for j in channels.clone() {
                let (x, y) = (eps((t - 1) * n + e, j), eps(t * n + e, j));
                xy += x * y;
                xx += x * x;
                yy += y * y;
            }
        }
    }
    xy / (xx * yy).sqrt()
}

/// `ppo.root_noise_correlation` correlates the six root channels' noise from step to step and leaves
/// the fingers white; `ppo.noise_correlation` does the opposite. The collected noise shows it.
#[test]
fn root_and_finger_noise_correlations_act_on_their_own_channels() {
    use unidex_trainer::ppo::ROOT_CHANNELS;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let mut cfg = TrainConfig::from_toml_file(&path).unwrap();
    cfg.env.episode_length = 64;
    cfg.ppo.num_envs = 8;
    cfg.ppo.rollout_steps = 32;
    let model = load_hand(&cfg).unwrap();
    let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    let (root, fingers) = (0..ROOT_CHANNELS, ROOT_CHANNELS..ACTION_DIM);
    for (finger_rho, root_rho) in [(None, Some(0.9)), (Some(0.9), None), (None, None)] {
        cfg.ppo.noise_correlation = finger_rho;
        cfg.ppo.root_noise_correlation = root_rho;
        cfg.validate("noise").unwrap();
        let (mut ac, _) = fresh_model(&cfg);
        let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model.clone());
        let mut buf =
            RolloutBuffer::new(cfg.ppo.rollout_steps, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        runner
            .collect(&mut ac, &set, &mut buf, &mut rng, &cfg.ppo, faer::Par::Seq)
            .unwrap();
        let n = cfg.ppo.num_envs;
        let (cr, cf) = (
            lag1_correlation(&buf, n, root.clone()),
            lag1_correlation(&buf, n, fingers.clone()),
        );
        let expect = |rho: Option<f32>, c: f64| match rho {
            Some(r) => (c - r as f64).abs() < 0.1,
            None => c.abs() < 0.1,
        };
        assert!(
            expect(root_rho, cr) && expect(finger_rho, cf),
            "finger ρ {finger_rho:?}, root ρ {root_rho:?}: measured root {cr:.3}, fingers {cf:.3}"
        );
    }
    cfg.ppo.root_noise_correlation = Some(1.0);
    let e = cfg.validate("bad.toml").unwrap_err().to_string();
    assert!(
        e.contains("ppo.root_noise_correlation") && e.contains("bad.toml"),
        "{e}"
    );
}

/// The lift-target curriculum (`ppo.lift_height_start`): the episodes a rollout starts lift toward
/// the runner's current height (each env's in the runner state, its target that far above the
/// settled object), while evaluation lifts to the env config's own 0.2 m.
#[test]
fn a_curriculum_lift_height_reaches_training_episodes_but_not_evaluation() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let cfg = TrainConfig::from_toml_file(&path).unwrap();
    let model = load_hand(&cfg).unwrap();
    let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    let (mut ac, _) = fresh_model(&cfg);
    let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model);
    let mut buf = RolloutBuffer::new(cfg.ppo.rollout_steps, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let full = cfg.env.lift_height;
    assert_eq!(full, 0.2);
    let lifted = |runner: &EnvRunner, e: usize| {
        let env = runner.envs().env(e);
        env.target().z - env.world().unwrap().object_pose().translation.z
    };
    runner.set_lift_height(Some(0.08));
    runner
        .collect(&mut ac, &set, &mut buf, &mut rng, &cfg.ppo, faer::Par::Seq)
        .unwrap();
    assert_eq!(runner.state().lift_heights, vec![0.08; runner.len()]);
    for e in 0..runner.len() {
        assert_eq!(runner.envs().env(e).lift_height(), 0.08);
        // The object has barely moved after a few steps: the target is ~8 cm above it.
        let up = lifted(&runner, e);
        assert!(
            (up - 0.08).abs() < 0.03,
            "env {e}: target {up} m above the object"
        );
    }
    let mut seen = Vec::new();
    runner
        .evaluate_with(&set, &mut |envs, _, started, actions| {
            if started[0] {
                seen.extend((0..envs.len()).map(|e| envs.env(e).lift_height()));
            }
            actions.fill(0.0);
            Ok(())
        })
        .unwrap();
    assert!(
        !seen.is_empty() && seen.iter().all(|&h| h == full),
        "{seen:?}"
    );
    assert!(runner.state().lift_heights.is_empty());
}

/// `collect_with` with features equal to the normalised observation (the normaliser frozen) fills
/// the rollout buffer bit for bit like `collect`, episode ends (bootstraps) included, and two PPO
/// updates on the two buffers give the same weights: the feature path (the frozen vision
/// backbone's) changes nothing but the input.
#[test]
fn collect_with_the_normalised_observation_as_features_is_collect() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let mut cfg = TrainConfig::from_toml_file(&path).unwrap();
    cfg.ppo.normalize_observations = false;
    cfg.ppo.desync_episodes = true;
    let model = load_hand(&cfg).unwrap();
    let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    let (ac0, adam0) = fresh_model(&cfg);
    let par = faer::Par::Seq;
    let run = |with_features: bool| {
        let (mut ac, mut adam) = (ac0.clone(), adam0.clone());
        let norm = ac.norm.clone();
        let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model.clone());
        let mut buf =
            RolloutBuffer::new(cfg.ppo.rollout_steps, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut features = |_: &unidex_sim::VecEnv, obs: &[f32]| {
            let mut x = obs.to_vec();
            norm.normalize(&mut x);
            Ok(unidex_trainer::nn::Tensor::from_vec(
                obs.len() / OBS_DIM,
                OBS_DIM,
                x,
            ))
        };
        let mut rewards = Vec::new();
        for _ in 0..4 {
            let f: Option<&mut unidex_trainer::runner::Features<'_>> =
                with_features.then_some(&mut features as _);
            runner
                .collect_with(&mut ac, &set, &mut buf, &mut rng, &cfg.ppo, par, f)
                .unwrap();
            rewards.extend_from_slice(&buf.rewards);
            ppo_update(&mut ac, &mut adam, &mut buf, &cfg.ppo, &mut rng, par).unwrap();
        }
        assert!(
            buf.dones.iter().any(|&d| d),
            "no episode ended inside a rollout"
        );
        let bits: Vec<u32> = ac
            .actor
            .layers
            .iter()
            .flat_map(|l| l.weight.value.as_slice().iter().map(|v| v.to_bits()))
            .collect();
        (
            rewards.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
            bits,
        )
    };
    assert_eq!(run(false), run(true));
}
