//! Export → parse round trip: the writer's blob validates, is deterministic, and the quantised
//! policy tracks the f32 policy it came from.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{Policy, Rng, PAPER_DIMS, SMALL_DIMS};
use unidex_runtime::blob::{Layout, FORMAT_VERSION, MAGIC};
use unidex_runtime::reference::{forward_f32, forward_quantised};
use unidex_runtime::{crc32, PolicyBlob};

#[test]
fn exported_blob_parses_with_the_declared_shape() {
    let p = Policy::random(&SMALL_DIMS, 1);
    let bytes = p.blob();
    let blob = PolicyBlob::parse(&bytes).unwrap();
    assert_eq!(&bytes[..8], &MAGIC);
    assert_eq!(u16::from_le_bytes([bytes[8], bytes[9]]), FORMAT_VERSION);
    assert_eq!((blob.n_obs(), blob.n_act(), blob.n_layers()), (48, 24, 3));
    assert_eq!(blob.crc(), crc32(&bytes[..bytes.len() - 4]));
    assert_eq!(blob.max_width(), 64);
    for j in 0..24 {
        assert_eq!(blob.joint_limits(j), (p.joint_min[j], p.joint_max[j]));
    }
}

#[test]
fn paper_blob_size_matches_the_format_doc() {
    // docs/policy-format.md, "Size of the paper network".
    assert_eq!(Layout::new(&PAPER_DIMS).unwrap().total, 2_188_644);
    assert_eq!(Layout::new(&PAPER_DIMS).unwrap().max_width(), 1024);
}

#[test]
fn export_is_deterministic() {
    let a = Policy::random(&SMALL_DIMS, 7).blob();
    let b = Policy::random(&SMALL_DIMS, 7).blob();
    assert_eq!(a, b);
    let c = Policy::random(&SMALL_DIMS, 8).blob();
    assert_ne!(a, c);
}

#[test]
fn writer_rejects_a_short_buffer_and_bad_specs() {
    let p = Policy::random(&SMALL_DIMS, 2);
    let layers = p.layers();
    let spec = p.spec(&layers);
    let total = Layout::new(&SMALL_DIMS).unwrap().total;
    let mut small = vec![0u8; total - 1];
    assert_eq!(
        unidex_runtime::blob::write_blob(&spec, &mut small),
        Err(unidex_runtime::BlobError::BufferTooSmall { needed: total })
    );
    let mut bad_std = p.obs_std.clone();
    bad_std[3] = 0.0;
    let spec2 = unidex_runtime::BlobSpec {
        obs_std: &bad_std,
        ..spec
    };
    let mut buf = vec![0u8; total];
    assert!(unidex_runtime::blob::write_blob(&spec2, &mut buf).is_err());
    let spec3 = unidex_runtime::BlobSpec {
        calibration: &[],
        ..spec
    };
    assert!(unidex_runtime::blob::write_blob(&spec3, &mut buf).is_err());
}

/// (max, mean) |a_f32 - a_int8| in normalised action units over random observations.
fn action_error(dims: &[usize], seed: u64, samples: usize) -> (f32, f32) {
    let p = Policy::random(dims, seed);
    let bytes = p.blob();
    let blob = PolicyBlob::parse(&bytes).unwrap();
    let layers = p.layers();
    let spec = p.spec(&layers);
    let mut rng = Rng(seed ^ 0xABCD);
    let mut fscratch = vec![0f32; 2 * 1024];
    let mut qscratch = vec![0i8; 2 * blob.max_width()];
    let (mut yf, mut yq) = (vec![0f32; 24], vec![0f32; 24]);
    let (mut worst, mut sum) = (0f32, 0f32);
    for _ in 0..samples {
        let obs = p.observation(&mut rng);
        forward_f32(&spec, &obs, &mut fscratch, &mut yf).unwrap();
        forward_quantised(&blob, &obs, &mut qscratch, &mut yq).unwrap();
        for j in 0..24 {
            // Error in normalised action units a ∈ [-1, 1].
            let e = (yf[j] - yq[j]).abs() / p.action_scale[j];
            worst = worst.max(e);
            sum += e;
        }
    }
    (worst, sum / (samples * 24) as f32)
}

#[test]
fn quantised_small_policy_tracks_f32() {
    let (max, mean) = action_error(&SMALL_DIMS, 3, 200);
    println!("small MLP: |a_f32 - a_int8| max {max}, mean {mean}");
    assert!(max < 0.1 && mean < 0.01, "max {max}, mean {mean}");
}

#[test]
fn quantised_paper_policy_tracks_f32() {
    let (max, mean) = action_error(&PAPER_DIMS, 4, 8);
    println!("paper MLP: |a_f32 - a_int8| max {max}, mean {mean}");
    assert!(max < 0.12 && mean < 0.03, "max {max}, mean {mean}");
}
