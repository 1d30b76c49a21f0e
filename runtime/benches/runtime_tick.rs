//! `runtime_tick`: one 1 kHz tick with policy inference for the paper-size MLP
//! (300 → 1024 → 1024 → 512 → 512 → 24, ELU) on one core, per kernel; the safety layer alone;
//! a tick without inference; and the f32 reference forward of the same network for the ratio.
//!
//! Criterion reports means/medians; a custom loop of 100,000 timed ticks per case prints the
//! median, p99, p99.9 and max (the tail criterion does not give), and the mean.
//!
//! Both measure the same work on the same bytes: one fixture (blob and observations at fixed,
//! 64-byte aligned places) serves criterion and the tail loop. They report different
//! statistics of it: a criterion sample is the average over hundreds to thousands of
//! back-to-back ticks, so its mean and median are the *mean* tick time, interrupts, other
//! processes' time slices and the slow shoulder of the distribution included; the tail loop's
//! median is the middle single tick. Compare criterion with the tail loop's mean, not its
//! median.
//!
//! Run: `cargo bench -p unidex-runtime --bench runtime_tick`
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops

#[path = "../tests/common/mod.rs"]
mod common;

use common::{hand_limits, Policy, Rng, N_ACT, PAPER_DIMS};
use criterion::{BenchmarkId, Criterion};
use std::hint::black_box;
use std::time::{Duration, Instant as WallInstant};
use unidex_runtime::reference::forward_f32;
use unidex_runtime::{
    Controller, ControllerConfig, InferenceScratch, Instant, Kernel, Observation, PolicyBlob,
    SafetyState, VerifiedKernel,
};

const TAIL_SAMPLES: usize = 100_000;

/// Observations the fixture cycles through (one per tick).
const N_OBSERVATIONS: usize = 256;

/// The paper-size policy and its observations, built once and shared by criterion and the tail
/// loop, at fixed alignment so that neither (nor two builds compared with each other) depends
/// on where the allocator happened to put the blob: the blob starts on a 64-byte boundary and
/// the observations are one contiguous, 64-byte aligned block.
struct Fixture {
    policy: Policy,
    blob_store: Vec<u8>,
    blob_at: usize,
    blob_len: usize,
    obs_store: Vec<f32>,
    obs_at: usize,
    n_obs: usize,
}

/// Index of the first element of `v` on a 64-byte boundary.
fn aligned_start<T>(v: &[T]) -> usize {
    let size = std::mem::size_of::<T>();
    (64 - v.as_ptr() as usize % 64) % 64 / size
}

impl Fixture {
    fn new() -> Fixture {
        let policy = Policy::random(&PAPER_DIMS, 2024);
        let bytes = policy.blob();
        let mut blob_store = vec![0u8; bytes.len() + 64];
        let blob_at = aligned_start(&blob_store);
        blob_store[blob_at..blob_at + bytes.len()].copy_from_slice(&bytes);
        let n_obs = PAPER_DIMS[0];
        let mut obs_store = vec![0f32; N_OBSERVATIONS * n_obs + 16];
        let obs_at = aligned_start(&obs_store);
        let mut rng = Rng(1);
        for k in 0..N_OBSERVATIONS {
            let at = obs_at + k * n_obs;
            obs_store[at..at + n_obs].copy_from_slice(&policy.observation(&mut rng));
        }
        Fixture {
            policy,
            blob_store,
            blob_at,
            blob_len: bytes.len(),
            obs_store,
            obs_at,
            n_obs,
        }
    }

    fn bytes(&self) -> &[u8] {
        &self.blob_store[self.blob_at..self.blob_at + self.blob_len]
    }

    /// Observation `k % N_OBSERVATIONS`.
    fn observation(&self, k: usize) -> &[f32] {
        let at = self.obs_at + (k % N_OBSERVATIONS) * self.n_obs;
        &self.obs_store[at..at + self.n_obs]
    }
}

type Paper<'b> = Controller<'b, N_ACT, 1024>;

/// A controller that runs the policy on every tick (policy rate = tick rate) when `infer`, or
/// never re-runs it (no fresh observation, watchdog disabled) otherwise.
fn controller<'b>(blob: PolicyBlob<'b>, kernel: VerifiedKernel, infer: bool) -> Box<Paper<'b>> {
    let cfg = if infer {
        ControllerConfig::new(1000, 1000)
    } else {
        ControllerConfig::new(1000, 100)
    };
    let cfg = cfg
        .with_watchdog(u32::MAX, u32::MAX)
        .with_max_observation_age(u64::MAX);
    let mut c = Box::new(Paper::new(cfg, hand_limits()));
    c.load_policy(blob).unwrap();
    c.set_verified_kernel(kernel);
    c.start(Instant::from_nanos(0), &[0.1; N_ACT]).unwrap();
    c
}

struct TickRunner<'a, 'b> {
    c: Box<Paper<'b>>,
    fx: &'a Fixture,
    t: u64,
    fresh: bool,
}

impl TickRunner<'_, '_> {
    fn tick(&mut self) {
        self.t += 1;
        let stamp = if self.fresh { self.t } else { 1 };
        let o = Observation {
            stamp: Instant::from_millis(stamp),
            values: self.fx.observation(self.t as usize),
            joint_position: &[0.1; N_ACT],
            joint_velocity: &[0.0; N_ACT],
        };
        black_box(self.c.tick(Instant::from_millis(self.t), black_box(&o)));
    }
}

fn kernels() -> Vec<VerifiedKernel> {
    Kernel::ALL.iter().filter_map(|k| k.verify().ok()).collect()
}

fn bench(c: &mut Criterion, fx: &Fixture) {
    let blob = PolicyBlob::parse(fx.bytes()).unwrap();
    let mut g = c.benchmark_group("runtime_tick");
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(40);
    for k in kernels() {
        let mut r = TickRunner {
            c: controller(blob, k, true),
            fx,
            t: 0,
            fresh: true,
        };
        g.bench_function(
            BenchmarkId::new("tick_with_inference", format!("{:?}", k.kernel())),
            |b| b.iter(|| r.tick()),
        );
    }
    let mut r = TickRunner {
        c: controller(blob, VerifiedKernel::best(), false),
        fx,
        t: 0,
        fresh: false,
    };
    r.tick(); // the first tick consumes the only fresh observation
    g.bench_function("tick_without_inference", |b| b.iter(|| r.tick()));
    let mut safety = SafetyRig::new();
    g.bench_function("safety_layer", |b| b.iter(|| safety.step()));
    let layers = fx.policy.layers();
    let spec = fx.policy.spec(&layers);
    let mut scratch = vec![0f32; 2048];
    let mut out = [0f32; N_ACT];
    let mut i = 0;
    g.bench_function("f32_reference_forward", |b| {
        b.iter(|| {
            i += 1;
            forward_f32(&spec, fx.observation(i), &mut scratch, &mut out).unwrap();
            black_box(&out);
        })
    });
    g.finish();
}

/// The safety filter alone, with targets that jump around so the limits are active.
struct SafetyRig {
    limits: unidex_runtime::SafetyLimits<N_ACT>,
    state: SafetyState<N_ACT>,
    targets: Vec<[f32; N_ACT]>,
    i: usize,
}

impl SafetyRig {
    fn new() -> Self {
        let limits = hand_limits();
        let mut rng = Rng(2);
        let targets = (0..64)
            .map(|_| {
                let mut t = [0f32; N_ACT];
                for (j, v) in t.iter_mut().enumerate() {
                    *v = rng.range(limits.position_min[j] - 0.2, limits.position_max[j] + 0.2);
                }
                t
            })
            .collect();
        let mut start = [0.1f32; N_ACT];
        start[2] = 0.2;
        SafetyRig {
            limits,
            state: SafetyState::new(start),
            targets,
            i: 0,
        }
    }

    fn step(&mut self) {
        self.i += 1;
        let l = &self.limits;
        let mut lo = [0f32; N_ACT];
        let mut hi = [0f32; N_ACT];
        for j in 0..N_ACT {
            (lo[j], hi[j]) = l.joint_bounds(j);
        }
        let measured = (*self.state.position(), [0f32; N_ACT]);
        let t = &self.targets[(self.i / 50) % 64];
        black_box(
            self.state
                .step(l, &lo, &hi, t, Some((&measured.0, &measured.1)), 1e-3, 64),
        );
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn tail(name: &str, samples: usize, mut f: impl FnMut()) -> f64 {
    // `cargo bench --bench runtime_tick -- FILTER` also filters this report.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    if filter
        .as_ref()
        .is_some_and(|flt| !name.contains(flt.as_str()))
    {
        return f64::NAN;
    }
    for _ in 0..samples / 10 {
        f();
    }
    let mut t = Vec::with_capacity(samples);
    for _ in 0..samples {
        let s = WallInstant::now();
        f();
        t.push(s.elapsed().as_secs_f64() * 1e6);
    }
    let mean = t.iter().sum::<f64>() / t.len() as f64;
    t.sort_by(f64::total_cmp);
    let median = percentile(&t, 0.5);
    println!(
        "{name:<44} n={samples:>6}  median {median:>8.2} µs  p99 {:>8.2} µs  p99.9 {:>8.2} µs  max {:>8.2} µs  mean {mean:>8.2} µs",
        percentile(&t, 0.99),
        percentile(&t, 0.999),
        t[t.len() - 1]
    );
    median
}

fn tail_report(fx: &Fixture) {
    let blob = PolicyBlob::parse(fx.bytes()).unwrap();
    println!("\nruntime_tick tail latency (custom loop, one core):");
    let mut medians = Vec::new();
    for k in kernels() {
        let mut r = TickRunner {
            c: controller(blob, k, true),
            fx,
            t: 0,
            fresh: true,
        };
        // The portable kernel is ~10x slower; fewer samples keep the run short.
        let n = if k.kernel() == Kernel::Portable {
            TAIL_SAMPLES / 5
        } else {
            TAIL_SAMPLES
        };
        let m = tail(&format!("tick_with_inference/{:?}", k.kernel()), n, || {
            r.tick()
        });
        medians.push((k.kernel(), m));
    }
    let mut r = TickRunner {
        c: controller(blob, VerifiedKernel::best(), false),
        fx,
        t: 0,
        fresh: false,
    };
    r.tick();
    tail("tick_without_inference", TAIL_SAMPLES, || r.tick());
    let mut safety = SafetyRig::new();
    tail("safety_layer", TAIL_SAMPLES, || safety.step());
    let mut scratch = Box::new(InferenceScratch::<1024>::new());
    let mut out = [0f32; N_ACT];
    for k in kernels() {
        let mut i = 0;
        tail(
            &format!("int8_forward_only/{:?}", k.kernel()),
            TAIL_SAMPLES / 4,
            || {
                i += 1;
                scratch
                    .forward(&blob, k, fx.observation(i), &mut out)
                    .unwrap();
                black_box(&out);
            },
        );
    }
    // One 1024 × 1024 layer on its own: its 1 MiB of weights stays in L2, so this is the
    // kernels' compute speed; the full network (2.1 MiB) streams from L3 every tick.
    let l1 = blob.layer(1);
    let x1 = vec![3i8; 1024];
    let mut acc = vec![0i32; 1024];
    for k in kernels() {
        tail(
            &format!("layer_1024x1024_cache_hot/{:?}", k.kernel()),
            TAIL_SAMPLES / 4,
            || {
                k.dot_rows(l1.weights, l1.n_in, black_box(&x1), &mut acc);
                black_box(&acc);
            },
        );
    }
    let layers = fx.policy.layers();
    let spec = fx.policy.spec(&layers);
    let mut fscratch = vec![0f32; 2048];
    let mut i = 0;
    let f32_median = tail("f32_reference_forward", 2_000, || {
        i += 1;
        forward_f32(&spec, fx.observation(i), &mut fscratch, &mut out).unwrap();
        black_box(&out);
    });
    let _ = (f32_median, medians);
    // The ratio from medians measured minutes apart is at the mercy of the machine's load, so
    // measure it interleaved: one f32 forward, then one int8 tick, alternately.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    if filter
        .as_ref()
        .is_some_and(|f| !"ratio_f32_over_int8".contains(f.as_str()))
    {
        return;
    }
    for k in kernels() {
        let mut r = TickRunner {
            c: controller(blob, k, true),
            fx,
            t: 0,
            fresh: true,
        };
        let (mut tf, mut tq) = (Vec::new(), Vec::new());
        for n in 0..2_000 {
            let s = WallInstant::now();
            forward_f32(&spec, fx.observation(n), &mut fscratch, &mut out).unwrap();
            black_box(&out);
            tf.push(s.elapsed().as_secs_f64());
            let s = WallInstant::now();
            r.tick();
            tq.push(s.elapsed().as_secs_f64());
        }
        tf.sort_by(f64::total_cmp);
        tq.sort_by(f64::total_cmp);
        let (mf, mq) = (tf[tf.len() / 2] * 1e6, tq[tq.len() / 2] * 1e6);
        println!(
            "ratio_f32_over_int8/{:?}: f32 forward median {mf:.1} µs / int8 tick median {mq:.1} µs = {:.1}x (interleaved, n=2000)",
            k.kernel(),
            mf / mq
        );
    }
}

fn main() {
    let fx = Fixture::new();
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c, &fx);
    c.final_summary();
    // `cargo bench` passes `--bench`; `cargo test --benches` does not (criterion then runs each
    // benchmark once as a smoke test), so the long tail loop runs only under `cargo bench`.
    if std::env::args().any(|a| a == "--bench") {
        tail_report(&fx);
    }
}
