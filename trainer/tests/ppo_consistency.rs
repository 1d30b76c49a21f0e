//! The PPO update sees the same policy that collected the rollout: with a vanishing learning rate the
//! probability ratios stay at 1 (no clipping) and the KL stays at 0.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::objects::Split;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_trainer::ppo::{ppo_update, RolloutBuffer};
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
            .collect(&mut ac, &set, &mut buf, &mut rng, 0.96, 1.0, par)
            .unwrap();
        let s = ppo_update(&mut ac, &mut adam, &mut buf, &cfg.ppo, &mut rng, par).unwrap();
        println!("{s:?}");
        assert_eq!(s.clip_fraction, 0.0, "{s:?}");
        assert!(s.kl < 1e-6, "{s:?}");
    }
}
