//! The diffusion student in the 1 kHz loop (`DiffusionHost`): its samples spread over the ticks of
//! a policy period, its targets through the controller's safety layer, deterministic, and bad
//! observations latched as faults.
#![allow(clippy::needless_range_loop)] // index-parallel checks
mod common;

use common::diffusion::{Student, SMALL};
use common::{hand_limits, N_ACT};
use unidex_runtime::diffusion::{
    DiffusionBlob, DiffusionHost, DiffusionSampler, DiffusionScratch, DEFAULT_UNIT_MACS,
};
use unidex_runtime::{
    Command, Controller, ControllerConfig, Fault, Instant, Mode, Observation, VerifiedKernel,
};

const TICK_NS: u64 = 1_000_000;

/// Runs `ticks` ticks with a new observation every 17 ticks (60 Hz), `bad` replacing the one at
/// tick `at`; returns every command.
fn run(
    bytes: &[u8],
    st: &Student,
    ticks: u64,
    bad: Option<(u64, usize, f32)>,
) -> Vec<Command<N_ACT>> {
    let blob = DiffusionBlob::parse(bytes).unwrap();
    let mut scratch = Box::new(DiffusionScratch::new());
    let sampler = DiffusionSampler::new(
        blob,
        VerifiedKernel::best(),
        &mut scratch,
        4,
        DEFAULT_UNIT_MACS,
    );
    let controller = Controller::<N_ACT, 64>::new(ControllerConfig::new(1000, 60), hand_limits());
    let mut host = DiffusionHost::new(controller, sampler).unwrap();
    let o = SMALL.n_obs;
    let frames = st.frames(9);
    let mut obs = frames[..o].to_vec();
    let mut stamp = Instant::from_nanos(0);
    let mut out = Vec::new();
    for t in 0..ticks {
        let now = Instant::from_nanos(t * TICK_NS);
        if t % 17 == 0 {
            stamp = now;
            let f = (t / 17) as usize % 2;
            obs.copy_from_slice(&frames[f * o..(f + 1) * o]);
            if let Some((at, i, v)) = bad {
                if t == at {
                    obs[i] = v;
                }
            }
        }
        out.push(host.tick(
            now,
            &Observation {
                stamp,
                values: &obs,
                joint_position: &[],
                joint_velocity: &[],
            },
        ));
    }
    if bad.is_none() {
        // One sample per observation, each finished within its period.
        assert!(
            host.samples() >= ticks / 17 - 1,
            "{} samples",
            host.samples()
        );
        assert!(host.share() * 16 >= host.sampler().work_per_sample());
    }
    out
}

#[test]
fn the_samplers_targets_drive_the_commands_inside_the_limits() {
    let st = Student::random(SMALL, 71);
    let bytes = st.blob();
    let cmds = run(&bytes, &st, 17 * 30, None);
    let limits = hand_limits();
    assert!(cmds.iter().all(|c| c.fault.is_none()));
    let policy: Vec<_> = cmds.iter().filter(|c| c.mode == Mode::Policy).collect();
    assert!(policy.len() > 17 * 25, "{} policy ticks", policy.len());
    assert!(cmds.iter().filter(|c| c.policy_step).count() >= 25);
    for c in &cmds {
        for j in 0..N_ACT {
            let p = c.position[j];
            assert!(
                p >= limits.position_min[j] - 1e-6 && p <= limits.position_max[j] + 1e-6,
                "joint {j}: {p}"
            );
        }
    }
    // The student's targets (up to ±2) exceed the hand's limits: the safety layer shapes them.
    assert!(cmds.iter().any(|c| c.limited.0 != 0));
    // The commands move with the samples.
    let last = cmds.last().unwrap();
    assert!(last
        .position
        .iter()
        .zip(&limits.safe_position)
        .any(|(a, b)| (a - b).abs() > 1e-3));
    // Deterministic: the same ticks give the same bits.
    let again = run(&bytes, &st, 17 * 30, None);
    for (a, b) in cmds.iter().zip(&again) {
        assert_eq!(a.position.map(f32::to_bits), b.position.map(f32::to_bits));
    }
}

#[test]
fn observations_the_student_refuses_latch_a_fault_and_stop_the_policy() {
    let st = Student::random(SMALL, 72);
    let bytes = st.blob();
    for (v, fault) in [
        (f32::NAN, Fault::NonFiniteObservation),
        (1.0e6, Fault::ObservationOutOfRange),
    ] {
        let cmds = run(&bytes, &st, 17 * 12, Some((17 * 6, 5, v)));
        let at = 17 * 6;
        assert!(cmds[..at as usize].iter().all(|c| c.fault.is_none()));
        let after = &cmds[at as usize + 1..];
        assert!(
            after.iter().all(|c| c.fault == Some(fault)),
            "{:?}",
            after[0].fault
        );
        assert!(after.iter().all(|c| c.mode != Mode::Policy));
        assert!(after.iter().all(|c| !c.policy_step));
    }
}
