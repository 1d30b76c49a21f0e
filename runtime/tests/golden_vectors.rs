//! Golden vectors: a seeded policy (generated in-test by `Policy::random`, SplitMix64 seed in
//! the test) and seeded observations give fixed command streams. The expected FNV-1a hashes
//! were computed by this test on x86_64 (portable kernel) when the format was fixed; every
//! kernel must reproduce them bit for bit, and any change to quantisation, kernels, the
//! controller or the safety layer changes them.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{fnv1a, hand_limits, Policy, Rng, N_ACT, PAPER_DIMS, SMALL_DIMS};
use unidex_runtime::reference::forward_quantised_q15;
use unidex_runtime::{
    Controller, ControllerConfig, InferenceScratch, Instant, Kernel, Observation, PolicyBlob,
};

/// FNV-1a of the blob bytes written by the exporter for `Policy::random(&SMALL_DIMS, 2026)`
/// (format version 2).
const SMALL_BLOB_HASH: u64 = 0x50c5_72d5_1cfa_21e9;
/// The same for format version 1, which had it pinned as `SMALL_BLOB_HASH`. Every row of
/// `SMALL_DIMS` fits one 64-byte piece, so the row-group layout of version 2 is byte for byte
/// the row-major one: only the version field and the CRC differ.
const SMALL_BLOB_V1_HASH: u64 = 0x9b6f_b4e1_7668_0e22;
/// FNV-1a over 3,000 ticks of (position bits, velocity bits, mode code, limit flags).
const SMALL_COMMANDS_HASH: u64 = 0x7749_b580_e3f5_7e23;
/// FNV-1a of the Q15 actions of `Policy::random(&PAPER_DIMS, 2027)` on 4 seeded observations.
const PAPER_Q15_HASH: u64 = 0xebdd_ea4a_2c67_f535;

fn command_stream_hash(bytes: &[u8], policy: &Policy, kernel: Kernel) -> u64 {
    let blob = PolicyBlob::parse(bytes).unwrap();
    let mut c = Box::new(Controller::<N_ACT, 64>::new(
        ControllerConfig::new(1000, 100),
        hand_limits(),
    ));
    c.load_policy(blob).unwrap();
    c.set_kernel(kernel).unwrap();
    c.start(Instant::from_nanos(0), &[0.05; N_ACT]).unwrap();
    let mut rng = Rng(31337);
    let mut out = Vec::new();
    let mut x = policy.observation(&mut rng);
    let jp = [0.05f32; N_ACT];
    for t in 1..=3000u64 {
        if t % 4 == 0 {
            x = policy.observation(&mut rng);
        }
        let stamp = t - t % 4; // a new observation every 4 ms
        let o = Observation {
            stamp: Instant::from_millis(stamp),
            values: &x,
            joint_position: &jp,
            joint_velocity: &[0.0; N_ACT],
        };
        let cmd = c.tick(Instant::from_millis(t), &o);
        for j in 0..N_ACT {
            out.extend_from_slice(&cmd.position[j].to_bits().to_le_bytes());
            out.extend_from_slice(&cmd.velocity[j].to_bits().to_le_bytes());
        }
        out.extend_from_slice(&cmd.mode.code().to_le_bytes());
        out.extend_from_slice(&cmd.limited.0.to_le_bytes());
    }
    fnv1a(out)
}

#[test]
fn small_policy_blob_and_command_stream_are_golden_on_every_kernel() {
    let policy = Policy::random(&SMALL_DIMS, 2026);
    let bytes = policy.blob();
    let blob_hash = fnv1a(bytes.iter().copied());
    let portable = command_stream_hash(&bytes, &policy, Kernel::Portable);
    println!("small blob hash {blob_hash:#018x}, commands hash {portable:#018x}");
    assert_eq!(blob_hash, SMALL_BLOB_HASH);
    let mut v1 = bytes.clone();
    v1[8..10].copy_from_slice(&1u16.to_le_bytes());
    let n = v1.len() - 4;
    let crc = unidex_runtime::crc32(&v1[..n]);
    v1[n..].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(fnv1a(v1.iter().copied()), SMALL_BLOB_V1_HASH);
    assert_eq!(portable, SMALL_COMMANDS_HASH);
    for k in [Kernel::Avx2, Kernel::Avx512Vnni] {
        if k.verify().is_ok() {
            assert_eq!(
                command_stream_hash(&bytes, &policy, k),
                SMALL_COMMANDS_HASH,
                "{k:?}"
            );
        }
    }
}

#[test]
fn paper_policy_q15_actions_are_golden_on_every_kernel() {
    let policy = Policy::random(&PAPER_DIMS, 2027);
    let bytes = policy.blob();
    let blob = PolicyBlob::parse(&bytes).unwrap();
    let mut rng = Rng(4242);
    let inputs: Vec<Vec<f32>> = (0..4).map(|_| policy.observation(&mut rng)).collect();
    let mut reference = Vec::new();
    let mut scratch = vec![0i8; 2 * blob.max_width()];
    for x in &inputs {
        let mut q = [0i32; N_ACT];
        forward_quantised_q15(&blob, x, &mut scratch, &mut q).unwrap();
        reference.extend(q.iter().flat_map(|v| v.to_le_bytes()));
    }
    let h = fnv1a(reference.iter().copied());
    println!("paper q15 hash {h:#018x}");
    assert_eq!(h, PAPER_Q15_HASH);
    let mut fast = Box::new(InferenceScratch::<1024>::new());
    for k in Kernel::ALL {
        let Ok(vk) = k.verify() else { continue };
        let mut got = Vec::new();
        for x in &inputs {
            let mut q = [0i32; N_ACT];
            fast.load_observation(&blob, x).unwrap();
            fast.run(&blob, vk, &mut q).unwrap();
            got.extend(q.iter().flat_map(|v| v.to_le_bytes()));
        }
        assert_eq!(got, reference, "{k:?}");
    }
}
