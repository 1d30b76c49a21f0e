//! One PPO minibatch step of the full actor-critic of UniDexGrasp++ Table 5 (273 → 1024, 1024, 512,
//! 512 → 24 actor and → 1 critic, ELU, learned log σ) at minibatch 2,048 (the paper's 1,024 envs × 8
//! steps / 4 minibatches): forward of both networks, KL, clipped surrogate + clipped value loss and
//! their gradients, backward, global-norm clipping and Adam. A full update is 5 epochs × 4 minibatches
//! of it. `cargo bench --bench ppo_update`; PyTorch peer: `python3 benches/ppo_update_torch.py`.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use unidex_trainer::nn::{normal, Adam, Par};
use unidex_trainer::ppo::{
    gaussian_log_prob, minibatch_kl, minibatch_loss_and_grad, ActorCritic, PpoConfig, RolloutBuffer,
};

const BATCH: usize = 2048;
const OBS: usize = 273;
const ACT: usize = 24;

struct Step {
    ac: ActorCritic,
    adam: Adam,
    buf: RolloutBuffer,
    cfg: PpoConfig,
    batch: Vec<usize>,
}

impl Step {
    fn new() -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let cfg = PpoConfig::default();
        let ac = ActorCritic::new(OBS, ACT, &cfg, &mut rng);
        let mut r = || normal(&mut rng) as f32;
        let mut buf = RolloutBuffer::new(1, BATCH, OBS, ACT);
        buf.obs = (0..BATCH * OBS).map(|_| r()).collect();
        buf.actions = (0..BATCH * ACT).map(|_| r()).collect();
        buf.mean = (0..BATCH * ACT).map(|_| 0.1 * r()).collect();
        buf.log_std = vec![0.8f32.ln(); ACT];
        buf.log_prob = (0..BATCH)
            .map(|i| {
                gaussian_log_prob(
                    &buf.actions[i * ACT..(i + 1) * ACT],
                    &buf.mean[i * ACT..(i + 1) * ACT],
                    &buf.log_std,
                )
            })
            .collect();
        buf.values = (0..BATCH).map(|_| r()).collect();
        buf.returns = (0..BATCH).map(|_| r()).collect();
        buf.advantages = (0..BATCH).map(|_| r()).collect();
        Self {
            ac,
            adam: Adam::new(cfg.learning_rate),
            buf,
            cfg,
            batch: (0..BATCH).collect(),
        }
    }

    fn run(&mut self, par: Par) {
        let kl = minibatch_kl(&mut self.ac, &self.buf, &self.batch, par);
        std::hint::black_box(kl);
        minibatch_loss_and_grad(&mut self.ac, &self.buf, &self.batch, &self.cfg, par);
        self.adam.step(&mut self.ac);
    }
}

fn bench(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut g = c.benchmark_group("ppo_update");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(20))
        .warm_up_time(Duration::from_secs(3));
    let mut step = Step::new();
    g.bench_function("minibatch2048_2threads", |b| {
        pool.install(|| b.iter(|| step.run(Par::rayon(2))))
    });
    let mut step = Step::new();
    g.bench_function("minibatch2048_1thread", |b| b.iter(|| step.run(Par::Seq)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
