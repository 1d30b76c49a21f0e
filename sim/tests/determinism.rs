//! Same seed → same state hashes, and the thread count of the batched env never
//! changes a result (the determinism contract of DESIGN.md).
mod common;

use rand::SeedableRng;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::task::task_grid;
use unidex_sim::{EnvConfig, GraspEnv, VecEnv};

fn action(k: usize, t: usize) -> [f32; ACTION_DIM] {
    // A deterministic, varied action sequence that makes fingers hit the object.
    let mut a = [0.0f32; ACTION_DIM];
    for (i, v) in a.iter_mut().enumerate() {
        *v = (((k * 31 + t * 7 + i * 13) % 17) as f32 / 8.0 - 1.0) * 0.9;
    }
    a[2] = if t < 30 { -0.6 } else { 0.3 };
    a
}

fn rollout_hashes(threads: usize) -> Vec<[u8; 32]> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let cfg = EnvConfig {
            episode_length: 60,
            ..Default::default()
        };
        let n = 4;
        let mut venv = VecEnv::new(n, &cfg, common::model());
        let objects = vec![common::cube(0.03), common::cube(0.025)];
        let mut tasks = task_grid(2, 2, 7);
        tasks.truncate(n);
        let mut obs = vec![0.0; n * OBS_DIM];
        venv.reset_all(&tasks, &objects, &mut obs).unwrap();
        let mut hashes = Vec::new();
        let mut results = Vec::new();
        for t in 0..60 {
            let acts: Vec<f32> = (0..n).flat_map(|k| action(k, t)).collect();
            venv.step(&acts, &mut obs, &mut results).unwrap();
            for k in 0..n {
                hashes.push(venv.env(k).state_hash());
            }
        }
        hashes
    })
}

#[test]
fn same_seed_twice_gives_identical_state_hashes() {
    assert_eq!(rollout_hashes(1), rollout_hashes(1));
}

#[test]
fn one_thread_and_two_threads_give_identical_state_hashes() {
    let a = rollout_hashes(1);
    let b = rollout_hashes(2);
    assert_eq!(a.len(), 4 * 60);
    assert_eq!(a, b);
}

#[test]
fn different_actions_give_different_states() {
    // Guards the hash itself: it must see the state, not just the step counter.
    let cfg = EnvConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let task = unidex_sim::Task::random(0, &mut rng);
    let obj = common::cube(0.03);
    let mut e1 = GraspEnv::new(cfg.clone(), common::model());
    let mut e2 = GraspEnv::new(cfg, common::model());
    e1.reset(task, &obj);
    e2.reset(task, &obj);
    assert_eq!(e1.state_hash(), e2.state_hash());
    let mut a = [0.0f32; ACTION_DIM];
    e1.step(&a).unwrap();
    a[0] = 0.5;
    e2.step(&a).unwrap();
    assert_ne!(e1.state_hash(), e2.state_hash());
}
