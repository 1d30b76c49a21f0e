//! Fuzz `PolicyBlob::parse`: any input must be rejected with a typed error or accepted as a
//! blob whose every accessor and a full quantised forward pass stay in bounds, and on which
//! every kernel this CPU runs (over the row-group weight layout of format version 3: short,
//! masked last pieces of each row; separate multiplier and shift arrays) gives the scalar
//! reference's Q15 actions bit for bit.
//!
//! Run: `cd fuzz && cargo +nightly fuzz run parse_blob` (seed corpus: any exported blob).
#![no_main]

use libfuzzer_sys::fuzz_target;
use unidex_runtime::reference::{forward_quantised, forward_quantised_q15};
use unidex_runtime::{InferenceScratch, Kernel, PolicyBlob};

fuzz_target!(|data: &[u8]| {
    let Ok(blob) = PolicyBlob::parse(data) else { return };
    let mut scratch = [0i8; 2 * 4096];
    let obs = [0.5f32; 4096];
    let mut out = [0f32; 4096];
    let (n_obs, n_act) = (blob.n_obs(), blob.n_act());
    let _ = forward_quantised(&blob, &obs[..n_obs], &mut scratch, &mut out[..n_act]);
    for j in 0..n_act {
        let _ = (blob.joint_limits(j), blob.action_scaling(j));
    }
    let mut want = [0i32; 4096];
    forward_quantised_q15(&blob, &obs[..n_obs], &mut scratch, &mut want[..n_act]).unwrap();
    let mut fast = Box::new(InferenceScratch::<4096>::new());
    let mut got = [0i32; 4096];
    for k in Kernel::ALL.iter().filter_map(|k| k.verify().ok()) {
        fast.load_observation(&blob, &obs[..n_obs]).unwrap();
        fast.run(&blob, k, &mut got[..n_act]).unwrap();
        assert_eq!(got[..n_act], want[..n_act], "kernel {:?}", k.kernel());
    }
});
