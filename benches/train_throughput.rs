//! Training throughput (issue 13): env steps per second of whole PPO iterations (the policy samples
//! every env's action, the envs step, then the Table 5 update) against the bare `VecEnv` stepping the
//! same envs on the same threads, side by side in one run. The figure is the ratio PPO / bare.
//!
//! Config: `assets/configs/ppo-one-task.toml` (one box task, 128 envs × 8 steps, 5 epochs × 4
//! minibatches, actor and critic 256-256-128), and the same with 512 envs × 8 steps and 16 minibatches
//! (the same 256-sample minibatch); threads as the bench's name says. The bare env is driven by
//! N(0, 0.8²) actions clipped to ±1 (the untrained policy's σ₀, so the contacts are alike) and resets
//! every 200 steps, as the synchronised training episodes do.
//!
//! `cargo bench --bench train_throughput`; the figures are in docs/benchmarks.md.

use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::Split;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::{StepResult, Task, VecEnv};
use unidex_trainer::nn::{normal, Par};
use unidex_trainer::ppo::RolloutBuffer;
use unidex_trainer::runner::EnvRunner;
use unidex_trainer::tasks::TaskSet;
use unidex_trainer::train::{fresh_model, load_hand, ppo_iteration, PpoClock, TrainConfig};

const CONFIG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/configs/ppo-one-task.toml"
);

/// Steps of the bare env's action pool (one synchronised episode).
const EPISODE: usize = 200;

fn config(num_envs: usize, minibatches: usize, threads: usize) -> TrainConfig {
    let mut cfg = TrainConfig::from_toml_file(std::path::Path::new(CONFIG)).expect(CONFIG);
    cfg.threads = threads;
    cfg.ppo.num_envs = num_envs;
    cfg.ppo.minibatches = minibatches;
    cfg
}

/// The bare `VecEnv` on the config's first task, stepped `rollout_steps` at a time.
struct Bare {
    envs: VecEnv,
    set: TaskSet,
    tasks: Vec<Task>,
    actions: Vec<f32>,
    obs: Vec<f32>,
    results: Vec<StepResult>,
    t: usize,
    steps: usize,
}

impl Bare {
    fn new(cfg: &TrainConfig, set: TaskSet, model: Arc<HandModel>) -> Self {
        let n = cfg.ppo.num_envs;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let actions = (0..EPISODE * n * ACTION_DIM)
            .map(|_| (0.8 * normal(&mut rng) as f32).clamp(-1.0, 1.0))
            .collect();
        let tasks = vec![set.tasks[0]; n];
        Self {
            envs: VecEnv::new(n, &cfg.env, model),
            set,
            tasks,
            actions,
            obs: vec![0.0; n * OBS_DIM],
            results: Vec::new(),
            t: 0,
            steps: cfg.ppo.rollout_steps,
        }
    }

    fn run(&mut self) {
        let row = self.tasks.len() * ACTION_DIM;
        for _ in 0..self.steps {
            if self.t.is_multiple_of(EPISODE) {
                self.envs
                    .reset_all(&self.tasks, &self.set.objects, &mut self.obs)
                    .unwrap();
            }
            let k = self.t % EPISODE;
            self.envs
                .step(
                    &self.actions[k * row..(k + 1) * row],
                    &mut self.obs,
                    &mut self.results,
                )
                .unwrap();
            self.t += 1;
        }
    }
}

fn bench_config(c: &mut Criterion, num_envs: usize, minibatches: usize, threads: usize) {
    let cfg = config(num_envs, minibatches, threads);
    let set = cfg.tasks.build(Split::Train, CONFIG).unwrap();
    let model = load_hand(&cfg).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let par = if threads > 1 {
        Par::rayon(threads)
    } else {
        Par::Seq
    };
    let steps = (num_envs * cfg.ppo.rollout_steps) as u64;
    let mut g = c.benchmark_group("train_throughput");
    g.throughput(Throughput::Elements(steps))
        .sampling_mode(SamplingMode::Flat)
        .sample_size(10)
        .measurement_time(Duration::from_secs(15))
        .warm_up_time(Duration::from_secs(3));

    let mut bare = Bare::new(&cfg, set.clone(), model.clone());
    g.bench_function(
        format!("bare_vecenv_{num_envs}envs_{threads}threads"),
        |b| pool.install(|| b.iter(|| bare.run())),
    );

    let mut runner = EnvRunner::new(num_envs, &cfg.env, model);
    let (mut ac, mut adam) = fresh_model(&cfg);
    let mut buf = RolloutBuffer::new(cfg.ppo.rollout_steps, num_envs, OBS_DIM, ACTION_DIM);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut clock = PpoClock::default();
    g.bench_function(
        format!("ppo_iteration_{num_envs}envs_{threads}threads"),
        |b| {
            pool.install(|| {
                b.iter(|| {
                    ppo_iteration(
                        &mut runner,
                        &mut ac,
                        &mut adam,
                        &mut buf,
                        &set,
                        &mut rng,
                        &cfg.ppo,
                        &mut clock,
                        par,
                    )
                    .unwrap()
                })
            })
        },
    );
    g.finish();
}

fn bench(c: &mut Criterion) {
    bench_config(c, 128, 4, 2);
    bench_config(c, 128, 4, 1);
    bench_config(c, 512, 16, 2);
}

criterion_group!(benches, bench);
criterion_main!(benches);
