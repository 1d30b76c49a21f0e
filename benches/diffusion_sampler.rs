//! The diffusion student in the runtime (issue 16): one whole int8 sample (K denoiser passes and
//! reverse steps, batch 1) against the trainer's f32 sampler of the same student in the same run,
//! and the 1 kHz host tick (`DiffusionHost`: the sampler's share of a sample spread over one policy
//! period, then the controller and its safety layer), timed tick by tick (p50 / p99 / p99.9 / max)
//! for a policy at 60 Hz (17 ticks) and 30 Hz (33 ticks). Two sizes: the trainer's CPU default
//! (width 256, 4 blocks) and the size of the measured students (width 128, 2 blocks); T_o 2,
//! T_p 4, 273 observations, 24 actions, K 10; the default size also sampling with 5 of its 10
//! steps (`sampling_steps = 5`), and both sizes with 3. Random weights (the cost does not depend
//! on them).
//! Beside each host figure, the same machine's tail for a busy loop of the tick's median (the floor
//! of OS and hypervisor noise); `DIFFUSION_UNIT_FIT=1` prints the work model's fit instead.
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
/// Host ticks timed per case (20 s of robot time: p99.9 is the 20th-longest tick).
const TICKS: u64 = 20_000;

/// A random student of `width` × `layers`, trained on 10 diffusion steps and sampling with
/// `steps` of them (`sampling_steps`; 10: all), and its exported blob.
fn student(width: usize, layers: usize, steps: usize) -> (DiffusionPolicy, Vec<u8>) {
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
        schedule: NoiseSchedule::squared_cosine(10)
            .unwrap()
            .respaced(steps)
            .unwrap(),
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

/// `DIFFUSION_UNIT_FIT=1`: each unit's time (median of `reps` samples) against its modelled work
/// (`DiffusionSampler::next_unit_work`), the units furthest from the model, and the per-tick
/// times the work schedule gives at 60 Hz and 30 Hz from those medians (no OS noise in them):
/// how well the model's fixed weights fit this CPU.
fn unit_fit(name: &str, blob: DiffusionBlob<'_>, reps: usize) {
    let mut scratch = Box::new(DiffusionScratch::new());
    let kernel = VerifiedKernel::best();
    let mut s = DiffusionSampler::new(blob, kernel, &mut scratch, 3, DEFAULT_UNIT_MACS);
    let n = s.units_per_sample();
    let mut t = vec![Vec::with_capacity(reps); n];
    let mut w = vec![0u64; n];
    for r in 0..reps {
        s.push_observation(&frame(r), true).unwrap();
        s.begin().unwrap();
        for u in 0..n {
            w[u] = s.next_unit_work();
            let start = std::time::Instant::now();
            s.advance(1);
            t[u].push(start.elapsed().as_secs_f64() * 1e6);
        }
    }
    let med: Vec<f64> = t
        .iter_mut()
        .map(|v| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect();
    let total_t: f64 = med.iter().sum();
    let total_w: u64 = w.iter().sum();
    let per_work = total_t / total_w as f64;
    let mut ratio: Vec<(f64, usize)> = (0..n)
        .map(|u| (med[u] / (w[u] as f64 * per_work), u))
        .collect();
    ratio.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!(
        "unit fit {name} ({:?}): {n} units, {total_t:.0} µs per sample; time / modelled time min {:.2}, p50 {:.2}, max {:.2}",
        kernel.kernel(),
        ratio[0].0,
        ratio[n / 2].0,
        ratio[n - 1].0
    );
    for &(r, u) in ratio.iter().rev().take(5) {
        println!("  unit {u}: {r:.2}x, {:.2} µs, work {}", med[u], w[u]);
    }
    for ticks in [16u64, 32] {
        let budget = total_w.div_ceil(ticks);
        let (mut done, mut time, mut per) = (0u64, 0.0f64, Vec::new());
        for u in 0..n {
            done += w[u];
            time += med[u];
            if done >= budget {
                per.push(time);
                (done, time) = (0, 0.0);
            }
        }
        if time > 0.0 {
            per.push(time);
        }
        let max = per.iter().copied().fold(0.0f64, f64::max);
        println!(
            "  {ticks} ticks: scheduled tick max {max:.1} µs, mean {:.1} µs",
            total_t / ticks as f64
        );
    }
}

/// The machine's own tail at a given tick length: a fixed busy loop calibrated to take about
/// `target_us`, timed `n` times back to back (sorted µs). Timer interrupts, the hypervisor and
/// the other core's work show up here as they do in the host ticks: the floor a tick of that
/// median cannot beat on this machine.
fn busy_floor(target_us: f64, n: usize) -> Vec<f64> {
    let spin = |iters: u64| {
        let mut x = 1.0f64;
        for i in 0..iters {
            x = std::hint::black_box(x * 1.000_000_1 + i as f64 * 1e-12);
        }
        x
    };
    // Calibrated on the fastest of 9 timings (the least disturbed) of a loop twice as long.
    let fastest = |iters: u64| {
        (0..9)
            .map(|_| {
                let start = std::time::Instant::now();
                std::hint::black_box(spin(iters));
                start.elapsed().as_secs_f64() * 1e6
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut iters = 1_000u64;
    while fastest(iters) < 2.0 * target_us.max(1.0) {
        iters *= 2;
    }
    let iters = (iters as f64 * target_us / fastest(iters)).max(1.0) as u64;
    let mut times: Vec<f64> = (0..n)
        .map(|_| {
            let start = std::time::Instant::now();
            std::hint::black_box(spin(iters));
            start.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times
}

/// p50 / p99 / p99.9 / max of sorted times.
fn quantiles(t: &[f64]) -> [f64; 4] {
    let q = |p: f64| t[((t.len() - 1) as f64 * p) as usize];
    [q(0.5), q(0.99), q(0.999), t[t.len() - 1]]
}

fn bench(c: &mut Criterion) {
    if std::env::var_os("DIFFUSION_UNIT_FIT").is_some() {
        for (width, layers) in [(128usize, 2usize), (256, 4)] {
            let (_, bytes) = student(width, layers, 10);
            unit_fit(
                &format!("w{width}_l{layers}"),
                DiffusionBlob::parse(&bytes).unwrap(),
                31,
            );
        }
        return;
    }
    let kernel = VerifiedKernel::best();
    // The two sizes with all 10 steps, then sampling with 5 or 3 of them (the fewest measured to
    // keep the one-task student's success, docs/results/diffusion.md).
    for (width, layers, steps) in [
        (128usize, 2usize, 10usize),
        (256, 4, 10),
        (256, 4, 5),
        (128, 2, 3),
        (256, 4, 3),
    ] {
        let (mut policy, bytes) = student(width, layers, steps);
        let blob = DiffusionBlob::parse(&bytes).unwrap();
        let mut scratch = Box::new(DiffusionScratch::new());
        let mut s = DiffusionSampler::new(blob, kernel, &mut scratch, 3, DEFAULT_UNIT_MACS);
        let name = if steps == 10 {
            format!("w{width}_l{layers}")
        } else {
            format!("w{width}_l{layers}_s{steps}")
        };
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
            let (t, samples, share) = host_ticks(blob, period, TICKS);
            let [p50, p99, p999, max] = quantiles(&t);
            let [f50, f99, f999, fmax] = quantiles(&busy_floor(p50, TICKS as usize));
            println!(
                "host tick {name} ({:?}), {units} units per sample, work {share} per tick, a sample every {period} ticks: p50 {p50:.1} µs, p99 {p99:.1}, p99.9 {p999:.1}, max {max:.1} ({} ticks, {samples} samples); busy loop of the same median: p50 {f50:.1}, p99 {f99:.1}, p99.9 {f999:.1}, max {fmax:.1}",
                kernel.kernel(),
                t.len()
            );
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
