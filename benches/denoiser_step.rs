//! One training step of the diffusion student's denoiser (issue 16): the CPU default
//! (width 256, 4 pre-norm blocks of 4 heads with a 1,024-wide ELU MLP, T_o = 2 observation frames
//! of 300 values, T_p = 4 actions of 24, K = 10), batch 256: noise draws, forward, the ε-prediction
//! loss (eq. 10), backward, global-norm clipping (1.0) and AdamW (lr 1e-4, weight decay 1e-3).
//! `cargo bench --bench denoiser_step`; the PyTorch peer: `python3 benches/denoiser_step_torch.py`.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use unidex_trainer::diffusion::{Denoiser, DenoiserConfig, DiffusionPolicy, NoiseSchedule};
use unidex_trainer::nn::{Adam, Par, Parameters, Tensor};

const BATCH: usize = 256;
const OBS: usize = 300;
const ACT: usize = 24;

struct Step {
    policy: DiffusionPolicy,
    adam: Adam,
    actions: Tensor,
    obs: Tensor,
    rng: ChaCha8Rng,
}

impl Step {
    fn new() -> Self {
        let cfg = DenoiserConfig {
            width: 256,
            layers: 4,
            heads: 4,
            obs_frames: 2,
            horizon: 4,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let denoiser = Denoiser::new(&cfg, OBS, ACT, &mut rng).unwrap();
        let actions = Tensor::from_fn(BATCH, cfg.horizon * ACT, |_, _| {
            rng.random::<f32>() * 2.0 - 1.0
        });
        let obs = Tensor::from_fn(BATCH, cfg.obs_frames * OBS, |_, _| {
            rng.random::<f32>() * 2.0 - 1.0
        });
        let mut adam = Adam::new(1e-4);
        adam.weight_decay = 1e-3;
        Step {
            policy: DiffusionPolicy {
                denoiser,
                schedule: NoiseSchedule::squared_cosine(10).unwrap(),
            },
            adam,
            actions,
            obs,
            rng,
        }
    }

    fn run(&mut self, par: Par) {
        self.policy.denoiser.zero_grad();
        let loss = self
            .policy
            .loss_and_backward(&self.actions, &self.obs, &mut self.rng, par);
        std::hint::black_box(loss);
        self.adam.step(&mut self.policy.denoiser);
    }
}

fn bench(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut g = c.benchmark_group("denoiser_step");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(15))
        .warm_up_time(Duration::from_secs(2));
    let mut step = Step::new();
    let mut params = 0usize;
    step.policy
        .denoiser
        .visit_params("", &mut |_, p| params += p.value.as_slice().len());
    eprintln!("{params} parameters");
    g.bench_function("w256_l4_batch256_2threads", |b| {
        pool.install(|| b.iter(|| step.run(Par::rayon(2))))
    });
    let mut step = Step::new();
    g.bench_function("w256_l4_batch256_1thread", |b| {
        b.iter(|| step.run(Par::Seq))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
