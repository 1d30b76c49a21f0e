//! Golden vectors: a seeded policy (generated in-test by `Policy::random`, SplitMix64 seed in
//! the test) and seeded observations give fixed command streams. The expected FNV-1a hashes
//! were computed by this test on x86_64 (portable kernel) when the format was fixed; every
//! kernel must reproduce them bit for bit, and any change to quantisation, kernels, the
//! controller or the safety layer changes them.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{fnv1a, hand_limits, Policy, Rng, N_ACT, PAPER_DIMS, SMALL_DIMS};
use unidex_runtime::blob::{row_stride, ROW_ALIGN, ROW_GROUP};
use unidex_runtime::reference::forward_quantised_q15;
use unidex_runtime::{
    Controller, ControllerConfig, InferenceScratch, Instant, Kernel, Observation, PolicyBlob,
};

/// FNV-1a of the blob bytes written by the exporter for `Policy::random(&SMALL_DIMS, 2026)`
/// (format version 3).
const SMALL_BLOB_HASH: u64 = 0xd97b_56f3_836c_b354;
/// The same blob re-laid out as format version 2 (`as_version_2`), which had it pinned as
/// `SMALL_BLOB_HASH`: the exporter's quantised values are byte for byte unchanged by version 3.
const SMALL_BLOB_V2_HASH: u64 = 0x50c5_72d5_1cfa_21e9;
/// The same for format version 1, which had it pinned before version 2. Every row of
/// `SMALL_DIMS` fits one 64-byte piece, so the row-group layout of version 2 is byte for byte
/// the row-major one: only the version field and the CRC differ.
const SMALL_BLOB_V1_HASH: u64 = 0x9b6f_b4e1_7668_0e22;
/// FNV-1a over 3,000 ticks of (position bits, velocity bits, mode code, limit flags).
const SMALL_COMMANDS_HASH: u64 = 0x7749_b580_e3f5_7e23;
/// FNV-1a of the Q15 actions of `Policy::random(&PAPER_DIMS, 2027)` on 4 seeded observations.
const PAPER_Q15_HASH: u64 = 0xebdd_ea4a_2c67_f535;

/// Replace the version field and the CRC.
fn with_version(bytes: &[u8], version: u16) -> Vec<u8> {
    let mut v = bytes.to_vec();
    v[8..10].copy_from_slice(&version.to_le_bytes());
    let n = v.len() - 4;
    let crc = unidex_runtime::crc32(&v[..n]);
    v[n..].copy_from_slice(&crc.to_le_bytes());
    v
}

/// A parsed blob written out in format version 2: the same header, tables, quantised values,
/// LUTs and action section, with each weight row zero-padded to 64 bytes (same row groups) and
/// each requantisation stored as an (i32 multiplier, i32 shift) pair after all the biases.
fn as_version_2(blob: &PolicyBlob<'_>) -> Vec<u8> {
    let b = blob.as_bytes();
    let layout = blob.layout();
    let mut out = b[..layout.layers[0].weights].to_vec();
    for l in 0..blob.n_layers() {
        let v = blob.layer(l);
        let stride = row_stride(v.n_in);
        let mut w = vec![0u8; v.n_out * stride];
        for o in 0..v.n_out {
            let first = o / ROW_GROUP * ROW_GROUP;
            let rows = (v.n_out - first).min(ROW_GROUP);
            for i in 0..v.n_in {
                let at = first * stride
                    + (i / ROW_ALIGN) * ROW_ALIGN * rows
                    + (o - first) * ROW_ALIGN
                    + i % ROW_ALIGN;
                w[at] = v.weight(o, i) as u8;
            }
        }
        out.extend(w);
        out.extend_from_slice(v.bias_bytes());
        for o in 0..v.n_out {
            let r = v.requant(o);
            out.extend_from_slice(&r.multiplier.to_le_bytes());
            out.extend_from_slice(&r.shift.to_le_bytes());
        }
        if let Some(lut) = v.lut() {
            out.extend_from_slice(lut);
        }
    }
    out.extend_from_slice(&b[layout.act..layout.crc]);
    let total = out.len() as u32 + 4;
    out[12..16].copy_from_slice(&total.to_le_bytes());
    out.extend_from_slice(&[0; 4]);
    with_version(&out, 2)
}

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
    let v2 = as_version_2(&PolicyBlob::parse(&bytes).unwrap());
    assert_eq!(fnv1a(v2.iter().copied()), SMALL_BLOB_V2_HASH);
    let v1 = with_version(&v2, 1);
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
