//! The diffusion student in the runtime (issue 16): one whole int8 sample (K denoiser passes and
//! reverse steps, batch 1) against the trainer's f32 sampler of the same student in the same run,
//! and the 1 kHz tick share: the sampler's units per tick for a sample spread over one policy
//! period, timed tick by tick (p50 / p99 / p99.9 / max). Two sizes: the trainer's CPU default
//! (width 256, 4 blocks) and the size of the measured students (width 128, 2 blocks); T_o 2,
//! T_p 4, 273 observations, 24 actions, K 10. Random weights (the cost does not depend on them).
//! `cargo bench --bench diffusion_sampler`.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};
use unidex_runtime::diffusion::{
    DiffusionBlob, DiffusionSampler, DiffusionScratch, SamplerState, DEFAULT_UNIT_MACS,
};
use unidex_runtime::VerifiedKernel;
use unidex_trainer::diffusion::{
    diffusion_blob, Denoiser, DenoiserConfig, DiffusionPolicy, NoiseSchedule, ObsNormalizer,
};
use unidex_trainer::nn::{Par, Tensor};

const OBS: usize = 273;
const ACT: usize = 24;

fn student(width: usize, layers: usize) -> (DiffusionPolicy, Vec<u8>) {
    let cfg = DenoiserConfig {
        width,
        layers,
        heads: 4,
        obs_frames: 2,
        horizon: 4,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let policy = DiffusionPolicy {
        denoiser: Denoiser::new(&cfg, OBS, ACT, &mut rng).unwrap(),
        schedule: NoiseSchedule::squared_cosine(10).unwrap(),
    };
    let norm = ObsNormalizer {
        mean: vec![0.0; OBS],
        std: vec![1.0; OBS],
    };
    let scaling = [
        vec![1.0; ACT],
        vec![0.0; ACT],
        vec![-1.0; ACT],
        vec![1.0; ACT],
    ];
    let bytes = diffusion_blob(&policy, &norm, &scaling).unwrap();
    (policy, bytes)
}

fn frame(i: usize) -> Vec<f32> {
    (0..OBS)
        .map(|j| ((i * OBS + j) as f32 * 0.013).sin())
        .collect()
}

/// Ticks of `share` units, one sample per `period` ticks, over `samples` samples: the time of each
/// tick that ran sampler work (µs), sorted.
fn tick_times(s: &mut DiffusionSampler<'_, '_>, period: u32, samples: usize) -> Vec<f64> {
    let share = s.units_per_tick(period);
    let mut times = Vec::with_capacity(samples * period as usize);
    for i in 0..samples {
        s.push_observation(&frame(i), i == 0).unwrap();
        s.begin().unwrap();
        let mut ticks = 0;
        while s.state() == SamplerState::Running {
            let t = Instant::now();
            std::hint::black_box(s.advance(share));
            times.push(t.elapsed().as_secs_f64() * 1e6);
            ticks += 1;
        }
        assert!(ticks <= period, "{ticks} ticks for a {period}-tick period");
    }
    times.sort_by(f64::total_cmp);
    times
}

fn bench(c: &mut Criterion) {
    let kernel = VerifiedKernel::best();
    for (width, layers) in [(128usize, 2usize), (256, 4)] {
        let (mut policy, bytes) = student(width, layers);
        let blob = DiffusionBlob::parse(&bytes).unwrap();
        let mut scratch = Box::new(DiffusionScratch::new());
        let mut s = DiffusionSampler::new(blob, kernel, &mut scratch, 3, DEFAULT_UNIT_MACS);
        let name = format!("w{width}_l{layers}");
        let mut g = c.benchmark_group("diffusion_sample");
        g.measurement_time(Duration::from_secs(6)).sample_size(20);
        let mut i = 0;
        g.bench_function(format!("runtime_int8_{:?}/{name}", kernel.kernel()), |b| {
            b.iter(|| {
                s.push_observation(&frame(i), true).unwrap();
                i += 1;
                s.begin().unwrap();
                std::hint::black_box(s.finish())
            })
        });
        let mut x = Tensor::from_vec(1, 2 * OBS, [frame(0), frame(1)].concat());
        x.as_mut_slice()
            .iter_mut()
            .for_each(|v| *v = v.clamp(-5.0, 5.0));
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        g.bench_function(format!("trainer_f32/{name}"), |b| {
            b.iter(|| std::hint::black_box(policy.sample(&x, &mut rng, Par::Seq)))
        });
        g.finish();
        for period in [16u32, 33] {
            let t = tick_times(&mut s, period, 60);
            let q = |p: f64| t[((t.len() - 1) as f64 * p) as usize];
            println!(
                "tick share {name} ({:?}), {} units per sample, {} per tick over {period} ticks: p50 {:.1} µs, p99 {:.1}, p99.9 {:.1}, max {:.1} ({} ticks)",
                kernel.kernel(),
                s.units_per_sample(),
                s.units_per_tick(period),
                q(0.5),
                q(0.99),
                q(0.999),
                t[t.len() - 1],
                t.len()
            );
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
