//! Proves the runtime never allocates: a counting global allocator sees zero allocations on the
//! ticking thread across 10^5 ticks (small policy, every kernel) and 2,000 paper-size ticks, and
//! none in the diffusion sampler and its 1 kHz host (every kernel).
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{hand_limits, Policy, Rng, N_ACT, PAPER_DIMS, SMALL_DIMS};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use unidex_runtime::{Controller, ControllerConfig, Instant, Kernel, Observation, PolicyBlob};

struct Counting;

// Per thread, so tests running side by side do not see each other's allocations.
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn bump() {
    if COUNTING.with(|c| c.get()) {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
    }
}

// SAFETY: forwards to the system allocator; the counter is a side effect only.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCATIONS.with(|a| a.get());
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.with(|a| a.get()) - before)
}

fn run<const W: usize>(bytes: &[u8], policy: &Policy, kernel: Kernel, ticks: usize) -> usize {
    let blob = PolicyBlob::parse(bytes).unwrap();
    let mut c = Box::new(Controller::<N_ACT, W>::new(
        ControllerConfig::new(1000, 100),
        hand_limits(),
    ));
    c.load_policy(blob).unwrap();
    c.set_kernel(kernel).unwrap();
    // Joints 0..6 also drive a UR10e-class arm's wrist, kept in a 10 cm box around its start, so
    // the Cartesian limit (forward kinematics, bisection) runs on every one of these ticks too.
    #[cfg(feature = "arm")]
    {
        let q0 = c.safety_position()[..6].iter().map(|&v| f64::from(v));
        let q0: [f64; 6] = q0.collect::<Vec<_>>().try_into().unwrap();
        c.set_wrist_workspace(Some(common::wrist_box(q0, 0.05)))
            .unwrap();
    }
    let mut rng = Rng(9);
    let observations: Vec<Vec<f32>> = (0..64).map(|_| policy.observation(&mut rng)).collect();
    let jp = [0.1f32; N_ACT];
    let jv = [0.0f32; N_ACT];
    let mut bad = observations[0].clone();
    bad[1] = f32::NAN;
    let ((), n) = count(|| {
        for t in 0..ticks {
            let now = (t as u64 + 1) * 1_000_000;
            let values = if t % 997 == 500 {
                &bad
            } else {
                &observations[t % 64]
            };
            let o = Observation {
                stamp: Instant::from_nanos(now),
                values,
                joint_position: &jp,
                joint_velocity: &jv,
            };
            let cmd = c.tick(Instant::from_nanos(now), &o);
            if cmd.fault.is_some() {
                c.clear_fault();
            }
            std::hint::black_box(cmd);
        }
    });
    assert!(
        c.policy_steps() > (ticks / 20) as u64,
        "the policy actually ran"
    );
    n
}

/// Small-policy ticks in all, shared out over the kernels this CPU has.
const SMALL_TICKS: usize = 100_000;

#[test]
fn ticking_never_allocates() {
    let small = Policy::random(&SMALL_DIMS, 5);
    let small_bytes = small.blob();
    let paper = Policy::random(&PAPER_DIMS, 6);
    let paper_bytes = paper.blob();
    // Sanity: the counter does count on this thread.
    let (_, n) = count(|| std::hint::black_box(vec![1u8; 16]));
    assert_eq!(n, 1);
    // Every kernel this CPU has gets an equal share of 10^5 small-policy ticks, so the total is
    // the same on portable-only, AVX2 and AVX-512 machines.
    let kernels: Vec<Kernel> = Kernel::ALL
        .into_iter()
        .filter(|k| k.verify().is_ok())
        .collect();
    assert!(kernels.contains(&Kernel::Portable));
    let small_ticks = SMALL_TICKS.div_ceil(kernels.len());
    let mut total_ticks = 0;
    for &k in &kernels {
        assert_eq!(run::<64>(&small_bytes, &small, k, small_ticks), 0, "{k:?}");
        assert_eq!(run::<1024>(&paper_bytes, &paper, k, 700), 0, "{k:?} paper");
        total_ticks += small_ticks;
    }
    assert!(total_ticks >= SMALL_TICKS, "{total_ticks} small ticks");
}

/// The diffusion sampler: observations pushed and samples run tick by tick (its share per tick of
/// a 33-tick policy period), on every kernel, without one allocation.
#[test]
fn the_diffusion_sampler_never_allocates() {
    use common::diffusion::{Student, SMALL};
    use unidex_runtime::diffusion::{
        DiffusionBlob, DiffusionSampler, DiffusionScratch, SamplerState, DEFAULT_UNIT_MACS,
    };
    let st = Student::random(SMALL, 61);
    let bytes = st.blob();
    let frames = st.frames(62);
    for k in Kernel::ALL.into_iter().filter_map(|k| k.verify().ok()) {
        let blob = DiffusionBlob::parse(&bytes).unwrap();
        let mut scratch = Box::new(DiffusionScratch::new());
        let mut s = DiffusionSampler::new(blob, k, &mut scratch, 3, DEFAULT_UNIT_MACS);
        let share = s.units_per_tick(33);
        let mut targets = [0.0f32; 24];
        let (done, n) = count(|| {
            let mut done = 0;
            for sample in 0..4 {
                let o = SMALL.n_obs;
                s.push_observation(&frames[(sample % 2) * o..(sample % 2 + 1) * o], sample == 0)
                    .unwrap();
                s.begin().unwrap();
                while s.advance(share) == SamplerState::Running {}
                done += s.targets(&mut targets).unwrap() as usize;
            }
            done
        });
        assert_eq!((done, n), (4, 0), "{:?}", k.kernel());
    }
}

/// The diffusion student inside the 1 kHz loop: 2,000 host ticks (sampler share, controller,
/// safety layer) with a new observation every 17 ticks, on every kernel, without one allocation.
#[test]
fn the_diffusion_host_never_allocates() {
    use common::diffusion::{Student, SMALL};
    use unidex_runtime::diffusion::{
        DiffusionBlob, DiffusionHost, DiffusionSampler, DiffusionScratch, DEFAULT_UNIT_MACS,
    };
    let st = Student::random(SMALL, 63);
    let bytes = st.blob();
    let frames = st.frames(64);
    for k in Kernel::ALL.into_iter().filter_map(|k| k.verify().ok()) {
        let blob = DiffusionBlob::parse(&bytes).unwrap();
        let mut scratch = Box::new(DiffusionScratch::new());
        let sampler = DiffusionSampler::new(blob, k, &mut scratch, 3, DEFAULT_UNIT_MACS);
        let controller =
            Controller::<N_ACT, 64>::new(ControllerConfig::new(1000, 60), hand_limits());
        let mut host = Box::new(DiffusionHost::new(controller, sampler).unwrap());
        let o = SMALL.n_obs;
        let (samples, n) = count(|| {
            let mut stamp = Instant::from_nanos(0);
            for t in 0..2000u64 {
                let now = Instant::from_nanos(t * 1_000_000);
                if t % 17 == 0 {
                    stamp = now;
                }
                let f = (t / 17) as usize % 2;
                let cmd = host.tick(
                    now,
                    &Observation {
                        stamp,
                        values: &frames[f * o..(f + 1) * o],
                        joint_position: &[],
                        joint_velocity: &[],
                    },
                );
                std::hint::black_box(cmd);
            }
            host.samples()
        });
        assert_eq!(n, 0, "{:?}", k.kernel());
        assert!(samples > 100, "{samples}");
    }
}
