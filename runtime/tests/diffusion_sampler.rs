//! The runtime's diffusion sampler: the unit-by-unit sampler on every kernel equals the plain
//! reference bit for bit, however the work is cut into units and ticks; the same seed gives the
//! same bits; bad blobs and observations get named errors.
#![allow(clippy::needless_range_loop)] // index-parallel checks
mod common;

use common::diffusion::{Student, SMALL};
use unidex_runtime::blob::weight_index;
use unidex_runtime::crc32;
use unidex_runtime::diffusion::{
    reference_sample, DiffusionBlob, DiffusionBlobError, DiffusionDims, DiffusionSampler,
    DiffusionScratch, SampleError, SamplerState, DEFAULT_UNIT_MACS,
};
use unidex_runtime::{Kernel, VerifiedKernel};

fn available() -> Vec<VerifiedKernel> {
    Kernel::ALL.iter().filter_map(|k| k.verify().ok()).collect()
}

/// Pushes `frames` (oldest first, the first one as the episode start) and samples to the end with
/// `units` units per call, returning the sequence and the number of calls.
fn sample(
    blob: DiffusionBlob<'_>,
    kernel: VerifiedKernel,
    frames: &[f32],
    seed: u64,
    unit_macs: usize,
    units: usize,
) -> (Vec<f32>, usize) {
    let mut scratch = Box::new(DiffusionScratch::new());
    let mut s = DiffusionSampler::new(blob, kernel, &mut scratch, seed, unit_macs);
    let o = blob.dims().n_obs;
    for (f, frame) in frames.chunks(o).enumerate() {
        s.push_observation(frame, f == 0).unwrap();
    }
    s.begin().unwrap();
    let mut calls = 0;
    while s.advance(units) == SamplerState::Running {
        calls += 1;
    }
    (s.sequence().unwrap().to_vec(), calls + 1)
}

#[test]
fn the_sampler_equals_the_reference_on_every_kernel_and_every_cut() {
    for (dims, seed) in [
        (SMALL, 11u64),
        (
            DiffusionDims {
                width: 24,
                blocks: 1,
                heads: 3,
                hidden: 72,
                obs_frames: 1,
                horizon: 3,
                n_obs: 70,
                n_act: 7,
                steps: 3,
            },
            12,
        ),
    ] {
        let st = Student::random(dims, seed);
        let bytes = st.blob();
        let blob = DiffusionBlob::parse(&bytes).unwrap();
        let frames = st.frames(seed + 1);
        let mut want = vec![0.0f32; dims.horizon * dims.n_act];
        let mut scratch = Box::new(DiffusionScratch::new());
        reference_sample(&blob, &frames, 5, 0, &mut scratch, &mut want).unwrap();
        assert!(want.iter().all(|v| v.is_finite() && v.abs() <= 1.5));
        for kernel in available() {
            for (unit_macs, units) in [(1, 1), (DEFAULT_UNIT_MACS, 3), (usize::MAX / 4, 1000)] {
                let (got, _) = sample(blob, kernel, &frames, 5, unit_macs, units);
                assert_eq!(
                    got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "{:?}, unit_macs {unit_macs}, {units} units per call",
                    kernel.kernel()
                );
            }
        }
    }
}

#[test]
fn a_sample_finishes_in_the_ticks_it_was_given_and_each_tick_does_its_share() {
    let st = Student::random(SMALL, 21);
    let bytes = st.blob();
    let blob = DiffusionBlob::parse(&bytes).unwrap();
    let mut scratch = Box::new(DiffusionScratch::new());
    let mut s = DiffusionSampler::new(blob, VerifiedKernel::PORTABLE, &mut scratch, 1, 4096);
    let units = s.units_per_sample();
    assert!(units > 100, "{units}");
    for ticks in [1u32, 16, 33, units as u32] {
        let share = s.units_per_tick(ticks);
        assert!(
            share * ticks as usize >= units && share * (ticks as usize) < units + ticks as usize
        );
        s.push_observation(&st.frames(3)[..SMALL.n_obs], true)
            .unwrap();
        s.begin().unwrap();
        let mut used = 0;
        let mut before = 0;
        while s.state() == SamplerState::Running {
            s.advance(share);
            assert!(s.done_units() - before <= share || s.state() == SamplerState::Done);
            before = s.done_units();
            used += 1;
        }
        assert!(used <= ticks, "{used} ticks for {ticks}");
        assert_eq!(s.done_units(), units);
    }
}

#[test]
fn a_work_budget_per_tick_finishes_in_its_ticks_with_the_same_bits() {
    let st = Student::random(SMALL, 22);
    let bytes = st.blob();
    let blob = DiffusionBlob::parse(&bytes).unwrap();
    let frames = st.frames(6);
    let mut want = vec![0.0f32; SMALL.horizon * SMALL.n_act];
    reference_sample(
        &blob,
        &frames,
        8,
        0,
        &mut Box::new(DiffusionScratch::new()),
        &mut want,
    )
    .unwrap();
    for kernel in available() {
        let mut scratch = Box::new(DiffusionScratch::new());
        let mut s = DiffusionSampler::new(blob, kernel, &mut scratch, 8, 4096);
        for ticks in [1u32, 16, 32] {
            let budget = s.work_per_tick(ticks);
            assert!(budget * ticks as u64 >= s.work_per_sample());
            s = DiffusionSampler::new(blob, kernel, &mut scratch, 8, 4096);
            for (f, frame) in frames.chunks(SMALL.n_obs).enumerate() {
                s.push_observation(frame, f == 0).unwrap();
            }
            s.begin().unwrap();
            let mut calls = 0;
            while s.state() == SamplerState::Running {
                s.advance_work(budget);
                calls += 1;
            }
            assert!(calls <= ticks, "{calls} calls for {ticks} ticks");
            assert_eq!(s.sequence().unwrap(), &want[..], "{:?}", kernel.kernel());
        }
    }
}

#[test]
fn the_same_seed_and_index_give_the_same_bits_and_others_do_not() {
    let st = Student::random(SMALL, 31);
    let bytes = st.blob();
    let blob = DiffusionBlob::parse(&bytes).unwrap();
    let frames = st.frames(4);
    let k = VerifiedKernel::best();
    let (a, _) = sample(blob, k, &frames, 9, DEFAULT_UNIT_MACS, 7);
    let (b, _) = sample(blob, k, &frames, 9, DEFAULT_UNIT_MACS, 7);
    let (c, _) = sample(blob, k, &frames, 10, DEFAULT_UNIT_MACS, 7);
    assert_eq!(a, b);
    assert_ne!(a, c);
    // The second sample of one sampler draws index 1's noise.
    let mut scratch = Box::new(DiffusionScratch::new());
    let mut s = DiffusionSampler::new(blob, k, &mut scratch, 9, DEFAULT_UNIT_MACS);
    for (f, frame) in frames.chunks(SMALL.n_obs).enumerate() {
        s.push_observation(frame, f == 0).unwrap();
    }
    for index in 0..2u64 {
        assert_eq!(s.next_sample_index(), index);
        s.begin().unwrap();
        s.finish();
        let mut want = vec![0.0f32; a.len()];
        let mut scr = Box::new(DiffusionScratch::new());
        reference_sample(&blob, &frames, 9, index, &mut scr, &mut want).unwrap();
        assert_eq!(s.sequence().unwrap(), &want[..]);
    }
    let mut targets = [0.0f32; 24];
    assert!(s.targets(&mut targets).unwrap());
    for j in 0..24 {
        let (scale, offset) = (st.act[0][j], st.act[1][j]);
        let want = (offset + scale * s.sequence().unwrap()[j]).clamp(-2.0, 2.0);
        assert_eq!(targets[j], want);
    }
    assert_eq!(s.targets(&mut [0.0; 3]), Err(SampleError::OutputShape));
}

#[test]
fn the_history_repeats_the_first_frame_at_an_episode_start() {
    let st = Student::random(SMALL, 41);
    let bytes = st.blob();
    let blob = DiffusionBlob::parse(&bytes).unwrap();
    let frames = st.frames(5);
    let o = SMALL.n_obs;
    let mut scratch = Box::new(DiffusionScratch::new());
    let mut s = DiffusionSampler::new(
        blob,
        VerifiedKernel::PORTABLE,
        &mut scratch,
        2,
        DEFAULT_UNIT_MACS,
    );
    assert_eq!(s.begin(), Err(SampleError::NoObservation));
    s.push_observation(&frames[o..], false).unwrap();
    s.push_observation(&frames[..o], true).unwrap();
    s.begin().unwrap();
    s.finish();
    let mut want = vec![0.0f32; SMALL.horizon * SMALL.n_act];
    let repeated: Vec<f32> = frames[..o].iter().chain(&frames[..o]).copied().collect();
    reference_sample(
        &blob,
        &repeated,
        2,
        0,
        &mut Box::new(DiffusionScratch::new()),
        &mut want,
    )
    .unwrap();
    assert_eq!(s.sequence().unwrap(), &want[..]);
    // Bad observations are refused and leave the history as it was.
    let mut bad = frames[..o].to_vec();
    bad[3] = f32::NAN;
    assert_eq!(
        s.push_observation(&bad, false),
        Err(SampleError::NonFiniteObservation)
    );
    bad[3] = 1e6;
    assert_eq!(
        s.push_observation(&bad, false),
        Err(SampleError::ObservationOutOfRange(3))
    );
    assert_eq!(
        s.push_observation(&bad[1..], false),
        Err(SampleError::ObservationShape)
    );
}

/// Rewrites the CRC after a deliberate change, so the reader's later checks are reached.
fn refresh_crc(b: &mut [u8]) {
    let n = b.len() - 4;
    let c = crc32(&b[..n]);
    b[n..].copy_from_slice(&c.to_le_bytes());
}

#[test]
fn bad_blobs_get_named_errors() {
    let st = Student::random(SMALL, 51);
    let good = st.blob();
    let blob = DiffusionBlob::parse(&good).unwrap();
    let l = *blob.layout();
    assert_eq!(blob.dims(), SMALL);
    assert_eq!(
        DiffusionBlob::parse(&good[..40]).unwrap_err(),
        DiffusionBlobError::Truncated {
            needed: 64,
            got: 40
        }
    );
    assert!(matches!(
        DiffusionBlob::parse(&good[..good.len() - 1]).unwrap_err(),
        DiffusionBlobError::Truncated { .. }
    ));
    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::BadMagic
    );
    let mut b = good.clone();
    b[8] = 9;
    assert_eq!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::UnsupportedVersion(9)
    );
    let mut b = good.clone();
    b[21] = 5; // 32 is not a multiple of 5 heads
    assert_eq!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::BadShape("heads")
    );
    let mut b = good.clone();
    b[100] ^= 1;
    assert!(matches!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::ChecksumMismatch { .. }
    ));
    let mut b = good.clone();
    b[l.schedule + 8..l.schedule + 12].copy_from_slice(&f32::NAN.to_le_bytes());
    refresh_crc(&mut b);
    assert_eq!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::BadValue {
            section: "schedule",
            index: 0
        }
    );
    // c1 of step 1 above 1: no DDPM has it.
    let mut b = good.clone();
    let at = l.schedule + 20 + 12;
    b[at..at + 4].copy_from_slice(&2.0f32.to_le_bytes());
    refresh_crc(&mut b);
    assert_eq!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::BadValue {
            section: "schedule",
            index: 1
        }
    );
    let mut b = good.clone();
    b[l.obs + 4..l.obs + 8].copy_from_slice(&0.0f32.to_le_bytes()); // std 0
    refresh_crc(&mut b);
    assert_eq!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::BadValue {
            section: "obs",
            index: 0
        }
    );
    let mut b = good.clone();
    b[l.blocks[1].fc1.weights] = 0x80;
    refresh_crc(&mut b);
    assert_eq!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::WeightOutOfRange { layer: 2 + 6 + 4 }
    );
    // 42 inputs: each obs_in row holds 42 weights, then 2 bytes of zero padding.
    let mut b = good.clone();
    b[l.obs_in.weights + weight_index(42, 32, 0, 42)] = 1;
    refresh_crc(&mut b);
    assert_eq!(
        DiffusionBlob::parse(&b).unwrap_err(),
        DiffusionBlobError::NonZeroPadding { layer: 0 }
    );
    let text = DiffusionBlobError::BadValue {
        section: "schedule",
        index: 3,
    }
    .to_string();
    assert!(text.contains("schedule") && text.contains('3'), "{text}");
}
