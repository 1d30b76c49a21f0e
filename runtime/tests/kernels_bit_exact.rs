//! Every SIMD kernel gives bit-identical results to the portable kernel and to the scalar
//! quantised reference, on random layers and on whole random networks (property tests).
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{Policy, Rng};
use proptest::prelude::*;
use unidex_runtime::blob::weight_index;
use unidex_runtime::reference::forward_quantised_q15;
use unidex_runtime::{InferenceScratch, Kernel, PolicyBlob, Requant, VerifiedKernel};

fn available() -> Vec<VerifiedKernel> {
    Kernel::ALL.iter().filter_map(|k| k.verify().ok()).collect()
}

#[test]
fn detection_agrees_with_std() {
    #[cfg(target_arch = "x86_64")]
    {
        let f = unidex_runtime::CpuFeatures::detect();
        assert_eq!(f.avx2, std::is_x86_feature_detected!("avx2"));
        let vnni = std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512vnni");
        assert_eq!(f.avx512vnni, vnni);
    }
    assert!(Kernel::Portable.verify().is_ok());
    println!("kernels available here: {:?}", available());
}

/// Scalar dot products over the blob's row-group layout (`weight_index`).
fn scalar_dot(w: &[u8], stride: usize, x: &[i8], out: &mut [i32]) {
    let n_out = out.len();
    for (o, acc) in out.iter_mut().enumerate() {
        *acc = (0..stride)
            .map(|i| w[weight_index(n_out, stride, o, i)] as i8 as i32 * x[i] as i32)
            .sum();
    }
}

#[test]
fn weight_index_is_a_bijection_onto_the_section() {
    for n_out in [1usize, 5, 8, 9, 16, 23, 24, 1024] {
        for stride in [64usize, 128, 320] {
            let mut seen = vec![false; n_out * stride];
            for o in 0..n_out {
                for i in 0..stride {
                    let k = weight_index(n_out, stride, o, i);
                    assert!(!seen[k], "{n_out} {stride} {o} {i}");
                    seen[k] = true;
                }
            }
            assert!(seen.iter().all(|&s| s));
        }
    }
    // Group 1 of 9 rows has one row: plain row-major for it; group 0 is interleaved.
    assert_eq!(weight_index(9, 128, 8, 70), 8 * 128 + 70);
    assert_eq!(weight_index(9, 128, 3, 70), 64 * 8 + 3 * 64 + 6);
}

/// Lengths past the rows' bytes are allowed and ignored (the layout depends on `out.len()`).
#[test]
fn dot_rows_ignores_bytes_after_the_rows() {
    let (n_out, stride) = (13, 192);
    let mut rng = Rng(5);
    let mut w: Vec<u8> = (0..n_out * stride)
        .map(|_| (rng.below(255) as i32 - 127) as i8 as u8)
        .collect();
    let x: Vec<i8> = (0..stride + 64)
        .map(|_| rng.below(256) as u8 as i8)
        .collect();
    let mut want = vec![0i32; n_out];
    scalar_dot(&w, stride, &x, &mut want);
    w.extend(std::iter::repeat_n(0x55, 3 * stride));
    for k in available() {
        let mut got = vec![0i32; n_out];
        k.dot_rows(&w, stride, &x, &mut got);
        assert_eq!(got, want, "kernel {:?}", k.kernel());
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// Random int8 rows (weights in [-127, 127], activations over the full int8 range), for row
    /// counts below, at and above whole groups of 8 (partial last groups included).
    #[test]
    fn dot_rows_matches_scalar(n_out in 1usize..42, blocks in 1usize..9, seed in any::<u64>(), extreme in any::<bool>()) {
        let stride = 64 * blocks;
        let mut rng = Rng(seed);
        let w: Vec<u8> = (0..n_out * stride)
            .map(|_| if extreme { [127i8, -127][rng.below(2)] as u8 } else { (rng.below(255) as i32 - 127) as i8 as u8 })
            .collect();
        let x: Vec<i8> = (0..stride)
            .map(|_| if extreme { [127i8, -128][rng.below(2)] } else { rng.below(256) as i32 as u8 as i8 })
            .collect();
        let mut want = vec![0i32; n_out];
        scalar_dot(&w, stride, &x, &mut want);
        for k in available() {
            let mut got = vec![0i32; n_out];
            k.dot_rows(&w, stride, &x, &mut got);
            prop_assert_eq!(&got, &want, "kernel {:?}", k.kernel());
        }
    }

    /// The vectorised epilogue equals `Requant::apply_clamped` after a wrapping bias add, for
    /// extreme accumulators, biases, multipliers and shifts, both clamp ranges, and lengths
    /// that leave a scalar tail.
    #[test]
    fn requantise_matches_scalar(n in 0usize..41, seed in any::<u64>(), output in any::<bool>()) {
        let mut rng = Rng(seed);
        let pick = |rng: &mut Rng, edges: &[i64], lo: i64, hi: i64| -> i64 {
            if rng.below(3) == 0 {
                edges[rng.below(edges.len())]
            } else {
                lo + (rng.next_u64() % (hi - lo + 1) as u64) as i64
            }
        };
        let mut acc = Vec::new();
        let mut bias = Vec::new();
        let mut requant = Vec::new();
        let mut want = Vec::new();
        let (lo, hi) = if output { (-32767, 32767) } else { (-128, 127) };
        for _ in 0..n {
            let a = pick(&mut rng, &[i32::MIN as i64, i32::MAX as i64, 0, -1, 1], i32::MIN as i64, i32::MAX as i64) as i32;
            let b = pick(&mut rng, &[-(1 << 30), 1 << 30, 0], -(1 << 30), 1 << 30) as i32;
            let m = pick(&mut rng, &[0, 1, 1 << 30, i32::MAX as i64], 0, i32::MAX as i64) as i32;
            let sh = pick(&mut rng, &[1, 2, 31, 32, 61, 62], 1, 62) as u32;
            acc.push(a);
            bias.extend_from_slice(&b.to_le_bytes());
            requant.extend_from_slice(&m.to_le_bytes());
            requant.extend_from_slice(&sh.to_le_bytes());
            let r = Requant { multiplier: m, shift: sh };
            want.push(r.apply_clamped(a.wrapping_add(b), lo, hi));
        }
        for k in available() {
            let mut got = acc.clone();
            k.requantise(&mut got, &bias, &requant, lo, hi);
            prop_assert_eq!(&got, &want, "kernel {:?}", k.kernel());
        }
    }

    /// The fused layer (dot products + requantisation per row group) equals the scalar dot
    /// products followed by `apply_clamped`, for row counts with and without a partial group.
    #[test]
    fn dense_matches_scalar(n_out in 1usize..42, blocks in 1usize..6, seed in any::<u64>(), output in any::<bool>()) {
        let stride = 64 * blocks;
        let mut rng = Rng(seed);
        let w: Vec<u8> = (0..n_out * stride).map(|_| (rng.below(255) as i32 - 127) as i8 as u8).collect();
        let x: Vec<i8> = (0..stride).map(|_| rng.below(256) as u8 as i8).collect();
        let mut dots = vec![0i32; n_out];
        scalar_dot(&w, stride, &x, &mut dots);
        let (lo, hi) = if output { (-32767, 32767) } else { (-128, 127) };
        let mut bias = Vec::new();
        let mut requant = Vec::new();
        let mut want = Vec::new();
        for &d in &dots {
            let b = [-(1i32 << 30), 1 << 30, 0][rng.below(3)] + rng.below(1 << 20) as i32 - (1 << 19);
            let m = (1i32 << 30) + rng.below(1 << 30) as i32;
            let sh = 1 + rng.below(62) as u32;
            bias.extend_from_slice(&b.to_le_bytes());
            requant.extend_from_slice(&m.to_le_bytes());
            requant.extend_from_slice(&sh.to_le_bytes());
            want.push(Requant { multiplier: m, shift: sh }.apply_clamped(d.wrapping_add(b), lo, hi));
        }
        for k in available() {
            let mut got = vec![0i32; n_out];
            k.dense(&w, stride, &x, &bias, &requant, lo, hi, &mut got);
            prop_assert_eq!(&got, &want, "kernel {:?}", k.kernel());
        }
    }

    /// Whole random networks: each kernel's Q15 actions equal the scalar reference's.
    #[test]
    fn networks_match_reference(depth in 1usize..5, width_sel in any::<u64>(), seed in any::<u64>()) {
        let mut rng = Rng(width_sel);
        let mut dims = vec![1 + rng.below(130)];
        for _ in 1..depth {
            dims.push(1 + rng.below(200));
        }
        dims.push(24);
        let p = Policy::random(&dims, seed);
        let bytes = p.blob();
        let blob = PolicyBlob::parse(&bytes).unwrap();
        let mut reference_scratch = vec![0i8; 2 * blob.max_width()];
        let mut scratch = Box::new(InferenceScratch::<256>::new());
        let mut orng = Rng(seed ^ 1);
        for _ in 0..4 {
            let obs = p.observation(&mut orng);
            let mut want = [0i32; 24];
            forward_quantised_q15(&blob, &obs, &mut reference_scratch, &mut want).unwrap();
            for k in available() {
                let mut got = [0i32; 24];
                scratch.load_observation(&blob, &obs).unwrap();
                scratch.run(&blob, k, &mut got).unwrap();
                prop_assert_eq!(got, want, "kernel {:?} dims {:?}", k.kernel(), &dims);
            }
        }
    }
}

#[test]
fn paper_network_matches_reference_on_every_kernel() {
    let p = Policy::random(&common::PAPER_DIMS, 21);
    let bytes = p.blob();
    let blob = PolicyBlob::parse(&bytes).unwrap();
    let mut reference_scratch = vec![0i8; 2 * blob.max_width()];
    let mut scratch = Box::new(InferenceScratch::<1024>::new());
    let mut rng = Rng(99);
    for _ in 0..3 {
        let obs = p.observation(&mut rng);
        let mut want = [0i32; 24];
        forward_quantised_q15(&blob, &obs, &mut reference_scratch, &mut want).unwrap();
        for k in available() {
            let mut got = [0i32; 24];
            scratch.load_observation(&blob, &obs).unwrap();
            scratch.run(&blob, k, &mut got).unwrap();
            assert_eq!(got, want, "kernel {:?}", k.kernel());
        }
    }
}
