//! Every SIMD kernel gives bit-identical results to the portable kernel and to the scalar
//! quantised reference, on random layers and on whole random networks (property tests).
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{Policy, Rng};
use proptest::prelude::*;
use unidex_runtime::blob::{row_len, row_stride, weight_index};
use unidex_runtime::reference::forward_quantised_q15;
use unidex_runtime::{Epilogue, InferenceScratch, Kernel, PolicyBlob, Requant, VerifiedKernel};

fn available() -> Vec<VerifiedKernel> {
    Kernel::ALL.iter().filter_map(|k| k.verify().ok()).collect()
}

#[test]
fn detection_agrees_with_std() {
    let hw = unidex_runtime::CpuFeatures::detect_hardware();
    #[cfg(target_arch = "x86_64")]
    {
        assert_eq!(hw.avx2, std::is_x86_feature_detected!("avx2"));
        let vnni = std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512vnni");
        assert_eq!(hw.avx512vnni, vnni);
    }
    assert!(Kernel::Portable.verify().is_ok());
    println!("kernels available here: {:?}", available());
}

#[test]
fn kernel_caps_hide_exactly_what_they_name() {
    let hw = unidex_runtime::CpuFeatures::detect_hardware();
    let seen = unidex_runtime::CpuFeatures::detect();
    let (avx2, vnni) = if cfg!(feature = "kernel-cap-portable") {
        (false, false)
    } else if cfg!(feature = "kernel-cap-avx2") {
        (hw.avx2, false)
    } else {
        (hw.avx2, hw.avx512vnni)
    };
    assert_eq!((seen.avx2, seen.avx512vnni), (avx2, vnni));
    assert_eq!(Kernel::Avx2.verify().is_ok(), avx2);
    assert_eq!(Kernel::Avx512Vnni.verify().is_ok(), vnni);
    let best = VerifiedKernel::best().kernel();
    let expected = if vnni {
        Kernel::Avx512Vnni
    } else if avx2 {
        Kernel::Avx2
    } else {
        Kernel::Portable
    };
    assert_eq!(best, expected);
}

/// Scalar dot products over the blob's row-group layout (`weight_index`), inputs `i < n_in`.
fn scalar_dot(w: &[u8], n_in: usize, x: &[i8], out: &mut [i32]) {
    let n_out = out.len();
    for (o, acc) in out.iter_mut().enumerate() {
        *acc = (0..n_in)
            .map(|i| w[weight_index(n_in, n_out, o, i)] as i8 as i32 * x[i] as i32)
            .sum();
    }
}

/// `n_out` random rows for `n_in` inputs in the blob's layout: weights from `weight`, the
/// padding after `n_in` in each row's last piece zero (as the blob validates it).
fn random_rows(n_in: usize, n_out: usize, mut weight: impl FnMut() -> u8) -> Vec<u8> {
    let mut w = vec![0u8; n_out * row_len(n_in)];
    for o in 0..n_out {
        for i in 0..n_in {
            w[weight_index(n_in, n_out, o, i)] = weight();
        }
    }
    w
}

/// Input widths with every kind of last piece: none, 4 to 32 bytes (one AVX2 half), 36 to 60
/// bytes (two halves), 64 bytes (61 to 63 weights and padding), padding 0 to 3 bytes.
const INPUT_WIDTHS: [usize; 15] = [1, 3, 4, 5, 31, 32, 33, 61, 63, 64, 65, 100, 128, 300, 383];

#[test]
fn weight_index_is_a_bijection_onto_the_section() {
    for n_out in [1usize, 5, 8, 9, 16, 23, 24, 1024] {
        for n_in in INPUT_WIDTHS {
            let len = row_len(n_in);
            let mut seen = vec![false; n_out * len];
            for o in 0..n_out {
                for i in 0..len {
                    let k = weight_index(n_in, n_out, o, i);
                    assert!(!seen[k], "{n_out} {n_in} {o} {i}");
                    seen[k] = true;
                }
            }
            assert!(seen.iter().all(|&s| s));
        }
    }
    assert_eq!(row_len(300), 300);
    assert_eq!(row_len(273), 276);
    assert_eq!(row_len(64), 64);
    assert_eq!(row_len(1), 4);
    assert_eq!(row_len(62), 64);
    // Group 1 of 9 rows has one row: plain row-major for it; group 0 is interleaved.
    assert_eq!(weight_index(128, 9, 8, 70), 8 * 128 + 70);
    assert_eq!(weight_index(128, 9, 3, 70), 64 * 8 + 3 * 64 + 6);
    // 300 inputs: 4 full pieces per row, then the 8 rows' 44-byte last pieces.
    assert_eq!(weight_index(300, 16, 10, 5), 8 * 300 + 2 * 64 + 5);
    assert_eq!(
        weight_index(300, 16, 10, 260),
        8 * 300 + 8 * 256 + 2 * 44 + 4
    );
}

/// Lengths past the rows' bytes are allowed and ignored (the layout depends on `out.len()`), and
/// so is whatever the input holds after `n_in` (it meets zero padding).
#[test]
fn dot_rows_ignores_bytes_after_the_rows_and_the_inputs() {
    for n_in in [125, 150, 160, 192] {
        let n_out = 13;
        let mut rng = Rng(5);
        let mut w = random_rows(n_in, n_out, || (rng.below(255) as i32 - 127) as i8 as u8);
        let x: Vec<i8> = (0..row_stride(n_in) + 64)
            .map(|_| rng.below(256) as u8 as i8)
            .collect();
        let mut want = vec![0i32; n_out];
        scalar_dot(&w, n_in, &x, &mut want);
        w.extend(std::iter::repeat_n(0x55, 3 * row_len(n_in)));
        for k in available() {
            let mut got = vec![0i32; n_out];
            k.dot_rows(&w, n_in, &x, &mut got);
            assert_eq!(got, want, "kernel {:?} n_in {n_in}", k.kernel());
        }
    }
}

/// Bias, multiplier and shift arrays as the blob stores them, for `Epilogue`.
#[derive(Default)]
struct Entries {
    bias: Vec<u8>,
    multiplier: Vec<u8>,
    shift: Vec<u8>,
}

impl Entries {
    fn push(&mut self, b: i32, r: Requant) {
        self.bias.extend_from_slice(&b.to_le_bytes());
        self.multiplier
            .extend_from_slice(&r.multiplier.to_le_bytes());
        self.shift.push(r.shift as u8);
    }

    fn epilogue(&self, lo: i32, hi: i32) -> Epilogue<'_> {
        Epilogue {
            bias: &self.bias,
            multiplier: &self.multiplier,
            shift: &self.shift,
            lo,
            hi,
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// Random int8 rows (weights in [-127, 127], activations over the full int8 range), for row
    /// counts below, at and above whole groups of 8 (partial last groups included).
    #[test]
    fn dot_rows_matches_scalar(n_out in 1usize..42, n_in in 1usize..520, seed in any::<u64>(), extreme in any::<bool>()) {
        let mut rng = Rng(seed);
        let w = random_rows(n_in, n_out, || if extreme { [127i8, -127][rng.below(2)] as u8 } else { (rng.below(255) as i32 - 127) as i8 as u8 });
        let x: Vec<i8> = (0..row_stride(n_in))
            .map(|_| if extreme { [127i8, -128][rng.below(2)] } else { rng.below(256) as i32 as u8 as i8 })
            .collect();
        let mut want = vec![0i32; n_out];
        scalar_dot(&w, n_in, &x, &mut want);
        for k in available() {
            let mut got = vec![0i32; n_out];
            k.dot_rows(&w, n_in, &x, &mut got);
            prop_assert_eq!(&got, &want, "kernel {:?} n_in {}", k.kernel(), n_in);
        }
    }

    /// `dot_rows2` (two inputs through one pass over the rows) equals the scalar sums of each
    /// input, for the same shapes (partial last groups and short last pieces included).
    #[test]
    fn dot_rows2_matches_scalar_for_both_inputs(n_out in 1usize..42, n_in in 1usize..520, seed in any::<u64>(), extreme in any::<bool>()) {
        let mut rng = Rng(seed);
        let w = random_rows(n_in, n_out, || if extreme { [127i8, -127][rng.below(2)] as u8 } else { (rng.below(255) as i32 - 127) as i8 as u8 });
        let mut input = || -> Vec<i8> {
            (0..row_stride(n_in))
                .map(|_| if extreme { [127i8, -128][rng.below(2)] } else { rng.below(256) as i32 as u8 as i8 })
                .collect()
        };
        let (x0, x1) = (input(), input());
        let (mut want0, mut want1) = (vec![0i32; n_out], vec![0i32; n_out]);
        scalar_dot(&w, n_in, &x0, &mut want0);
        scalar_dot(&w, n_in, &x1, &mut want1);
        for k in available() {
            let (mut got0, mut got1) = (vec![0i32; n_out], vec![0i32; n_out]);
            k.dot_rows2(&w, n_in, &x0, &x1, &mut got0, &mut got1);
            prop_assert_eq!(&got0, &want0, "kernel {:?} n_in {} (first input)", k.kernel(), n_in);
            prop_assert_eq!(&got1, &want1, "kernel {:?} n_in {} (second input)", k.kernel(), n_in);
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
        let mut entries = Entries::default();
        let mut want = Vec::new();
        let (lo, hi) = if output { (-32767, 32767) } else { (-128, 127) };
        for _ in 0..n {
            let a = pick(&mut rng, &[i32::MIN as i64, i32::MAX as i64, 0, -1, 1], i32::MIN as i64, i32::MAX as i64) as i32;
            let b = pick(&mut rng, &[-(1 << 30), 1 << 30, 0], -(1 << 30), 1 << 30) as i32;
            let m = pick(&mut rng, &[0, 1, 1 << 30, i32::MAX as i64], 0, i32::MAX as i64) as i32;
            let sh = pick(&mut rng, &[1, 2, 31, 32, 61, 62], 1, 62) as u32;
            acc.push(a);
            let r = Requant { multiplier: m, shift: sh };
            entries.push(b, r);
            want.push(r.apply_clamped(a.wrapping_add(b), lo, hi));
        }
        for k in available() {
            let mut got = acc.clone();
            k.requantise(&mut got, &entries.epilogue(lo, hi));
            prop_assert_eq!(&got, &want, "kernel {:?}", k.kernel());
        }
    }

    /// The fused layer (dot products + requantisation per row group) equals the scalar dot
    /// products followed by `apply_clamped`, for row counts with and without a partial group.
    #[test]
    fn dense_matches_scalar(n_out in 1usize..42, n_in in 1usize..330, seed in any::<u64>(), output in any::<bool>()) {
        let mut rng = Rng(seed);
        let w = random_rows(n_in, n_out, || (rng.below(255) as i32 - 127) as i8 as u8);
        let x: Vec<i8> = (0..row_stride(n_in)).map(|_| rng.below(256) as u8 as i8).collect();
        let mut dots = vec![0i32; n_out];
        scalar_dot(&w, n_in, &x, &mut dots);
        let (lo, hi) = if output { (-32767, 32767) } else { (-128, 127) };
        let mut entries = Entries::default();
        let mut want = Vec::new();
        for &d in &dots {
            let b = [-(1i32 << 30), 1 << 30, 0][rng.below(3)] + rng.below(1 << 20) as i32 - (1 << 19);
            let m = (1i32 << 30) + rng.below(1 << 30) as i32;
            let sh = 1 + rng.below(62) as u32;
            let r = Requant { multiplier: m, shift: sh };
            entries.push(b, r);
            want.push(r.apply_clamped(d.wrapping_add(b), lo, hi));
        }
        for k in available() {
            let mut got = vec![0i32; n_out];
            k.dense(&w, n_in, &x, &entries.epilogue(lo, hi), &mut got);
            prop_assert_eq!(&got, &want, "kernel {:?} n_in {}", k.kernel(), n_in);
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
