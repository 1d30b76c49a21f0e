//! Property test over more than 10^6 ticks of adversarial input (NaN, ±Inf, huge values, stale
//! and out-of-order timestamps, clock jumps, random fault clears): every command stays inside
//! the position, velocity, acceleration, workspace, Cartesian-speed and coupling limits.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{hand_limits, Policy, Rng, N_ACT, SMALL_DIMS};
use proptest::prelude::*;
use unidex_runtime::{Controller, ControllerConfig, Instant, LimitFlags, Observation, PolicyBlob};

const MS: u64 = 1_000_000;
const TICKS_PER_CASE: usize = 5_000;
const CASES: u32 = 210; // 210 × 5,000 = 1.05 × 10^6 ticks

fn run_case(seed: u64, p_bad: u32, p_stale: u32, rate_hz: u32) -> Result<(), TestCaseError> {
    thread_local! {
        static FIXTURE: (Policy, Vec<u8>) = {
            let p = Policy::random(&SMALL_DIMS, 123);
            let b = p.blob();
            (p, b)
        };
    }
    FIXTURE.with(|(policy, bytes)| {
        let limits = hand_limits();
        let blob = PolicyBlob::parse(bytes).unwrap();
        let cfg = ControllerConfig::new(1000, rate_hz).with_watchdog(40, 30);
        let mut c = Box::new(Controller::<N_ACT, 64>::new(cfg, limits));
        c.load_policy(blob).unwrap();
        let mut rng = Rng(seed);
        let mut start = [0f32; N_ACT];
        for (j, s) in start.iter_mut().enumerate() {
            *s = rng.range(limits.position_min[j], limits.position_max[j]);
        }
        c.start(Instant::from_nanos(0), &start).unwrap();
        let (lo, hi) = {
            let (l, h) = c.position_bounds();
            (*l, *h)
        };
        let dt = cfg.dt();
        let mut prev_q = *c.safety_position();
        let mut prev_v = [0f32; N_ACT];
        let mut now = 0u64;
        let mut last_stamp = 0u64;
        let mut x = policy.observation(&mut rng);
        let mut jp = prev_q;
        for tick in 0..TICKS_PER_CASE {
            now += MS;
            let roll = rng.below(1000) as u32;
            let mut stamp = now;
            if roll < p_stale {
                stamp = last_stamp; // nothing new
            } else {
                x = policy.observation(&mut rng);
                jp = prev_q;
                for v in jp.iter_mut() {
                    *v += rng.range(-0.01, 0.01);
                }
            }
            let mut clock = now;
            if roll >= 1000 - p_bad {
                let at = rng.below(x.len());
                match rng.below(8) {
                    0 => x[at] = f32::NAN,
                    1 => x[at] = f32::INFINITY,
                    2 => x[at] = f32::NEG_INFINITY,
                    3 => x[at] = 1e35,
                    4 => stamp = last_stamp.saturating_sub(3 * MS),
                    5 => stamp = now + 7 * MS,
                    6 => clock = now.saturating_sub(2 * MS),
                    _ => jp[rng.below(N_ACT)] = f32::NAN,
                }
            }
            if stamp > last_stamp && stamp <= now {
                last_stamp = stamp;
            }
            let o = Observation {
                stamp: Instant::from_nanos(stamp),
                values: &x,
                joint_position: &jp,
                joint_velocity: &[0.0; N_ACT],
            };
            let cmd = c.tick(Instant::from_nanos(clock), &o);
            if rng.below(500) == 0 {
                c.clear_fault();
            }
            let q = cmd.position;
            let v = cmd.velocity;
            for j in 0..N_ACT {
                prop_assert!(q[j].is_finite() && v[j].is_finite());
                prop_assert!(
                    q[j] >= lo[j] && q[j] <= hi[j],
                    "tick {} joint {}: {} not in [{}, {}]",
                    tick,
                    j,
                    q[j],
                    lo[j],
                    hi[j]
                );
                let tol_q = 4.0 * f32::EPSILON * q[j].abs().max(prev_q[j].abs()).max(1.0);
                prop_assert!(
                    (q[j] - prev_q[j]).abs() <= limits.velocity_max[j] * dt + tol_q,
                    "velocity, tick {} joint {}",
                    tick,
                    j
                );
                let tol_v = 2.0 * tol_q / dt;
                prop_assert!(
                    (v[j] - prev_v[j]).abs() <= limits.acceleration_max[j] * dt + tol_v,
                    "acceleration, tick {} joint {}: {} -> {}",
                    tick,
                    j,
                    prev_v[j],
                    v[j]
                );
            }
            prop_assert!(
                !cmd.limited.contains(LimitFlags::ACCELERATION_DROPPED),
                "tick {}",
                tick
            );
            if !cmd.limited.contains(LimitFlags::COUPLED_UNMET) {
                let d: f32 = (0..3)
                    .map(|k| (q[k] - prev_q[k]).powi(2))
                    .sum::<f32>()
                    .sqrt();
                prop_assert!(
                    d <= limits.cartesian_speed_max * dt * (1.0 + 1e-4) + 1e-7,
                    "root speed, tick {}",
                    tick
                );
                for cp in limits.active_couplings() {
                    let s = cp.a_i * q[cp.i as usize] + cp.a_j * q[cp.j as usize];
                    prop_assert!(
                        s <= cp.bound + 1e-4,
                        "coupling, tick {}: {} > {}",
                        tick,
                        s,
                        cp.bound
                    );
                }
            }
            prev_q = q;
            prev_v = v;
        }
        Ok(())
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: CASES, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn every_command_is_inside_every_limit(
        seed in any::<u64>(),
        p_bad in 0u32..60,
        p_stale in 0u32..400,
        rate_hz in prop_oneof![Just(60u32), Just(100), Just(250), Just(1000)],
    ) {
        run_case(seed, p_bad, p_stale, rate_hz)?;
    }
}
