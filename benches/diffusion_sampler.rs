//! The diffusion student in the runtime (issue 16): one whole int8 sample (K denoiser passes and
//! reverse steps, batch 1) against the trainer's f32 sampler of the same student in the same run,
//! and the 1 kHz host tick (`DiffusionHost`: the sampler's share of a sample spread over one policy
//! period, then the controller and its safety layer), timed tick by tick (p50 / p99 / p99.9 / max)
//! for a policy at 60 Hz (17 ticks) and 30 Hz (33 ticks). Two sizes: the trainer's CPU default
//! (width 256, 4 blocks) and the size of the measured students (width 128, 2 blocks); T_o 2,
//! T_p 4, 273 observations, 24 actions, K 10. Random weights (the cost does not depend on them).
//! `cargo bench --bench diffusion_sampler`.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use unidex_runtime::diffusion::{
    DiffusionBlob, DiffusionHost, DiffusionSampler, DiffusionScratch, DEFAULT_UNIT_MACS,
};
use unidex_runtime::{
    Controller, ControllerConfig, Instant as TickInstant, Observation, SafetyLimits, VerifiedKernel,
};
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

/// Host ticks (`DiffusionHost`: the sampler's share, then the controller's observation checks,
/// interpolation and safety layer) at 1 kHz with a new observation every `period` ticks, for
/// `ticks` ticks: each tick's time (µs), sorted, and the samples finished.
fn host_ticks(blob: DiffusionBlob<'_>, period: u32, ticks: u64) -> (Vec<f64>, u64, u64) {
    let mut scratch = Box::new(DiffusionScratch::new());
    let sampler = DiffusionSampler::new(
        blob,
        VerifiedKernel::best(),
        &mut scratch,
        3,
        DEFAULT_UNIT_MACS,
    );
    let limits = SafetyLimits::new([-1.0; ACT], [1.0; ACT], [20.0; ACT], [2000.0; ACT]);
    let controller = Controller::<ACT, 64>::new(ControllerConfig::new(1000, 1000 / period), limits);
    let mut host = Box::new(DiffusionHost::new(controller, sampler).unwrap());
    let share = host.share();
    let mut times = Vec::with_capacity(ticks as usize);
    let mut stamp = TickInstant::from_nanos(0);
    let mut obs = frame(0);
    for t in 0..ticks {
        let now = TickInstant::from_nanos(t * 1_000_000);
        if t % period as u64 == 0 {
            stamp = now;
            obs = frame(t as usize);
        }
        let o = Observation {
            stamp,
            values: &obs,
            joint_position: &[],
            joint_velocity: &[],
        };
        let start = std::time::Instant::now();
        std::hint::black_box(host.tick(now, &o));
        times.push(start.elapsed().as_secs_f64() * 1e6);
    }
    times.sort_by(f64::total_cmp);
    (times, host.samples(), share)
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
        let units = s.units_per_sample();
        for period in [17u32, 33] {
            let (t, samples, share) = host_ticks(blob, period, 4000);
            let q = |p: f64| t[((t.len() - 1) as f64 * p) as usize];
            println!(
                "host tick {name} ({:?}), {units} units per sample, work {share} per tick, a sample every {period} ticks: p50 {:.1} µs, p99 {:.1}, p99.9 {:.1}, max {:.1} ({} ticks, {samples} samples)",
                kernel.kernel(),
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
