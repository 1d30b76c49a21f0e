//! Every malformed blob is a typed error, never a panic: truncation at every length, every
//! single-byte flip, wrong CRC / version / sizes, and out-of-range values behind a valid CRC.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{Policy, SMALL_DIMS};
use proptest::prelude::*;
use unidex_runtime::blob::{weight_index, Layout};
use unidex_runtime::{crc32, BlobError, PolicyBlob, Section};

fn small_blob() -> Vec<u8> {
    // A 2-layer net keeps the every-length and every-byte sweeps fast.
    Policy::random(&[8, 16, 24], 11).blob()
}

/// Rewrite the CRC so the value checks behind it are reached.
fn reseal(b: &mut [u8]) {
    let n = b.len() - 4;
    let c = crc32(&b[..n]);
    b[n..].copy_from_slice(&c.to_le_bytes());
}

#[test]
fn truncated_at_every_length_is_an_error() {
    let b = small_blob();
    for len in 0..b.len() {
        let e = PolicyBlob::parse(&b[..len]).unwrap_err();
        assert!(matches!(e, BlobError::Truncated { .. }), "len {len}: {e:?}");
    }
    assert!(PolicyBlob::parse(&b).is_ok());
    let mut longer = b.clone();
    longer.push(0);
    assert!(matches!(
        PolicyBlob::parse(&longer),
        Err(BlobError::LengthMismatch { .. })
    ));
}

#[test]
fn every_single_byte_flip_is_an_error() {
    let b = small_blob();
    for at in 0..b.len() {
        for mask in [0x01u8, 0x80, 0xFF] {
            let mut c = b.clone();
            c[at] ^= mask;
            assert!(
                PolicyBlob::parse(&c).is_err(),
                "flip {mask:#x} at {at} accepted"
            );
        }
    }
}

#[test]
fn header_errors_are_specific() {
    let b = small_blob();
    let mut c = b.clone();
    c[0] = b'X';
    assert_eq!(PolicyBlob::parse(&c).unwrap_err(), BlobError::BadMagic);
    // Versions 1 (row-major weights) and 2 (64-byte rows, 8-byte requantisation entries) and
    // any later version are refused with a typed error.
    for v in [0u8, 1, 2, 4] {
        let mut c = b.clone();
        c[8] = v;
        assert_eq!(
            PolicyBlob::parse(&c).unwrap_err(),
            BlobError::UnsupportedVersion(u16::from(v))
        );
    }
    let mut c = b.clone();
    c[22] = 1; // flags
    assert_eq!(PolicyBlob::parse(&c).unwrap_err(), BlobError::BadHeader);
    let mut c = b.clone();
    c[20] = 0; // zero layers
    assert_eq!(PolicyBlob::parse(&c).unwrap_err(), BlobError::BadShape);
    let mut c = b.clone();
    c[20] = 9; // too many layers
    assert_eq!(PolicyBlob::parse(&c).unwrap_err(), BlobError::BadShape);
    let mut c = b.clone();
    c[16] = 9; // n_obs no longer matches layer 0 input
    assert_eq!(
        PolicyBlob::parse(&c).unwrap_err(),
        BlobError::LayerChainMismatch { layer: 0 }
    );
    let mut c = b.clone();
    c[18] = 25; // n_act no longer matches the last layer
    assert_eq!(
        PolicyBlob::parse(&c).unwrap_err(),
        BlobError::LayerChainMismatch { layer: 1 }
    );
    let mut c = b.clone();
    c[12] ^= 4; // total length field
    assert!(matches!(
        PolicyBlob::parse(&c).unwrap_err(),
        BlobError::LengthMismatch { .. }
    ));
    let mut c = b.clone();
    let n = c.len();
    c[n - 1] ^= 1;
    assert!(matches!(
        PolicyBlob::parse(&c).unwrap_err(),
        BlobError::ChecksumMismatch { .. }
    ));
}

/// Weight and padding checks follow the row-group layout: rows in a partial last group,
/// weights in the second piece column of a row and the rows' short last pieces are found where
/// `weight_index` puts them.
#[test]
fn weight_checks_follow_the_row_group_layout() {
    // Layer 0: 98 inputs (one full piece, a last piece of 34 weights stored as 36 bytes, so
    // rows of 100 bytes) → 13 outputs (groups of 8 and 5).
    let dims = [98, 13, 24];
    let b = Policy::random(&dims, 12).blob();
    let l0 = Layout::new(&dims).unwrap().layers[0];
    assert_eq!(l0.row_len, 100);
    assert_eq!(l0.bias - l0.weights, 13 * 100);
    let at = |o: usize, i: usize| l0.weights + weight_index(98, 13, o, i);
    let parsed = PolicyBlob::parse(&b).unwrap();
    let layer = parsed.layer(0);
    for (o, i) in [(0, 0), (3, 97), (8, 64), (12, 97), (10, 1), (12, 99)] {
        assert_eq!(layer.weight(o, i), b[at(o, i)] as i8);
    }
    for (o, i, value, want) in [
        (10, 97, 0x80, BlobError::WeightOutOfRange { layer: 0 }),
        (5, 70, 0x80, BlobError::WeightOutOfRange { layer: 0 }),
        (2, 3, 0x80, BlobError::WeightOutOfRange { layer: 0 }),
        (10, 98, 1, BlobError::NonZeroPadding { layer: 0 }),
        (12, 99, 0xFF, BlobError::NonZeroPadding { layer: 0 }),
        (7, 98, 1, BlobError::NonZeroPadding { layer: 0 }),
        (0, 99, 1, BlobError::NonZeroPadding { layer: 0 }),
    ] {
        let mut c = b.clone();
        c[at(o, i)] = value;
        reseal(&mut c);
        assert_eq!(PolicyBlob::parse(&c).unwrap_err(), want, "W[{o}][{i}]");
    }
    // A real weight equal to 0 is not padding: zeroing one keeps the blob valid.
    let mut c = b.clone();
    c[at(12, 97)] = 0;
    reseal(&mut c);
    assert!(PolicyBlob::parse(&c).is_ok());
}

#[test]
fn value_errors_behind_a_valid_crc_are_specific() {
    let b = small_blob();
    let layout = Layout::new(&[8, 16, 24]).unwrap();
    let l0 = layout.layers[0];
    let l1 = layout.layers[1];
    let check = |edit: &dyn Fn(&mut Vec<u8>), want: BlobError| {
        let mut c = b.clone();
        edit(&mut c);
        reseal(&mut c);
        assert_eq!(PolicyBlob::parse(&c).unwrap_err(), want);
    };
    check(
        &|c| c[l0.weights + 3] = 0x80,
        BlobError::WeightOutOfRange { layer: 0 },
    );
    check(
        &|c| c[l0.bias + 3] = 0x7F,
        BlobError::BiasOutOfRange { layer: 0 },
    );
    check(&|c| c[l1.shift + 5] = 0, BlobError::BadRequant { layer: 1 }); // shift 0
    check(&|c| c[l0.shift] = 63, BlobError::BadRequant { layer: 0 }); // shift 63
    check(
        &|c| c[l0.multiplier + 3] = 0x80,
        BlobError::BadRequant { layer: 0 },
    ); // negative mult
    check(
        &|c| c[l0.lut + 17] = 0x80,
        BlobError::LutOutOfRange { layer: 0 },
    );
    check(
        &|c| c[layout.layer_table + 4] = 7,
        BlobError::BadActivation { layer: 0 },
    );
    check(
        &|c| c[layout.layer_table + 8 + 4] = 1,
        BlobError::BadActivation { layer: 1 },
    );
    check(&|c| c[layout.layer_table + 6] = 1, BlobError::BadHeader);
    let nan = f32::NAN.to_le_bytes();
    check(
        &|c| c[layout.obs..layout.obs + 4].copy_from_slice(&nan),
        BlobError::NonFinite(Section::Observation),
    );
    check(
        &|c| c[layout.act + 4..layout.act + 8].copy_from_slice(&f32::INFINITY.to_le_bytes()),
        BlobError::NonFinite(Section::Action),
    );
    check(
        &|c| c[layout.obs + 8..layout.obs + 12].copy_from_slice(&1e9f32.to_le_bytes()),
        BlobError::BadRange(Section::Observation),
    );
    check(
        &|c| c[layout.act + 8..layout.act + 12].copy_from_slice(&1e9f32.to_le_bytes()),
        BlobError::BadRange(Section::Action),
    );
    // Row padding (layer 1 of [8, 18, 24]: 18 inputs stored as 20 bytes per row).
    let p = Policy::random(&[8, 18, 24], 11).blob();
    let pl = Layout::new(&[8, 18, 24]).unwrap().layers[1];
    for i in [18, 19] {
        let mut c = p.clone();
        c[pl.weights + weight_index(18, 24, 2, i)] = 1;
        reseal(&mut c);
        assert_eq!(
            PolicyBlob::parse(&c).unwrap_err(),
            BlobError::NonZeroPadding { layer: 1 }
        );
    }
    // Changing a width changes the implied length: a size error, not an out-of-bounds read.
    check(
        &|c| c[layout.layer_table + 2] = 17,
        BlobError::LayerChainMismatch { layer: 1 },
    );
    check(
        &|c| {
            c[layout.layer_table + 2] = 17;
            c[layout.layer_table + 8] = 17;
        },
        BlobError::LengthMismatch {
            expected: Layout::new(&[8, 17, 24]).unwrap().total,
            actual: b.len(),
        },
    );
}

#[test]
fn a_larger_blob_survives_every_byte_flip_in_its_header_and_tables() {
    let b = Policy::random(&SMALL_DIMS, 12).blob();
    let layout = Layout::new(&SMALL_DIMS).unwrap();
    for at in 0..layout.layers[0].weights {
        let mut c = b.clone();
        c[at] ^= 0x5A;
        assert!(PolicyBlob::parse(&c).is_err(), "flip at {at} accepted");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Arbitrary bytes (with a valid magic/version prefix half of the time) never panic.
    #[test]
    fn arbitrary_bytes_never_panic(mut bytes in proptest::collection::vec(any::<u8>(), 0..600), prefix in any::<bool>()) {
        if prefix && bytes.len() >= 10 {
            bytes[..8].copy_from_slice(b"UDXPOLCY");
            bytes[8..10].copy_from_slice(&unidex_runtime::blob::FORMAT_VERSION.to_le_bytes());
        }
        let _ = PolicyBlob::parse(&bytes);
    }

    /// Random edits of a valid blob, resealed with a correct CRC, are either accepted or a typed
    /// error; parsing never panics and an accepted blob is fully readable.
    #[test]
    fn resealed_random_edits_never_panic(edits in proptest::collection::vec((any::<u16>(), any::<u8>()), 1..8)) {
        let mut c = small_blob();
        for (at, v) in edits {
            let at = at as usize % (c.len() - 4);
            c[at] = v;
        }
        reseal(&mut c);
        if let Ok(blob) = PolicyBlob::parse(&c) {
            let mut scratch = vec![0i8; 2 * blob.max_width()];
            let obs = vec![0.0; blob.n_obs()];
            let mut out = vec![0.0; blob.n_act()];
            unidex_runtime::reference::forward_quantised(&blob, &obs, &mut scratch, &mut out).unwrap();
        }
    }
}
