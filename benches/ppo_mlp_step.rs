//! One PPO-sized training step of the trainer's MLP: forward, MSE loss gradient, backward (parameters
//! only, as for an observation batch) and Adam with global-norm clipping, for the actor network of
//! UniDexGrasp++ Table 5 (300 → 1024, 1024, 512, 512 → 24, ELU) at batch 2,048 on 2 threads.
//! `cargo bench --bench ppo_mlp_step`; the PyTorch peer: `python3 benches/ppo_mlp_step_torch.py`.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use unidex_trainer::nn::{Adam, Init, Layer, Mlp, Par, Parameters, Tensor};

const BATCH: usize = 2048;
const OBS: usize = 300;
const HIDDEN: [usize; 4] = [1024, 1024, 512, 512];
const ACT: usize = 24;

struct Step {
    mlp: Mlp,
    adam: Adam,
    x: Tensor,
    target: Tensor,
    dy: Tensor,
}

impl Step {
    fn new() -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mlp = Mlp::new(OBS, &HIDDEN, ACT, Init::Orthogonal { gain: 0.01 }, &mut rng);
        let x = Tensor::from_fn(BATCH, OBS, |_, _| rng.random::<f32>() * 2.0 - 1.0);
        let target = Tensor::from_fn(BATCH, ACT, |_, _| rng.random::<f32>() * 2.0 - 1.0);
        Self {
            mlp,
            adam: Adam::new(3e-4),
            x,
            target,
            dy: Tensor::zeros(BATCH, ACT),
        }
    }

    fn run(&mut self, par: Par) {
        let y = self.mlp.forward(&self.x, par);
        let scale = 2.0 / (BATCH * ACT) as f32;
        for ((d, y), t) in self
            .dy
            .as_mut_slice()
            .iter_mut()
            .zip(y.as_slice())
            .zip(self.target.as_slice())
        {
            *d = scale * (y - t);
        }
        self.mlp.zero_grad();
        self.mlp.backward_params(&self.dy, par);
        self.adam.step(&mut self.mlp);
    }
}

fn bench(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut g = c.benchmark_group("ppo_mlp_step");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(15))
        .warm_up_time(Duration::from_secs(2));
    let mut step = Step::new();
    g.bench_function("faer_batch2048_2threads", |b| {
        pool.install(|| b.iter(|| step.run(Par::rayon(2))))
    });
    let mut step = Step::new();
    g.bench_function("faer_batch2048_1thread", |b| b.iter(|| step.run(Par::Seq)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
