//! Fuzz `PolicyBlob::parse`: any input must be rejected with a typed error or accepted as a
//! blob whose every accessor and a full quantised forward pass stay in bounds.
//!
//! Run: `cd fuzz && cargo +nightly fuzz run parse_blob` (seed corpus: any exported blob).
#![no_main]

use libfuzzer_sys::fuzz_target;
use unidex_runtime::reference::forward_quantised;
use unidex_runtime::PolicyBlob;

fuzz_target!(|data: &[u8]| {
    let Ok(blob) = PolicyBlob::parse(data) else { return };
    let mut scratch = [0i8; 2 * 4096];
    let obs = [0.5f32; 4096];
    let mut out = [0f32; 4096];
    let _ = forward_quantised(&blob, &obs[..blob.n_obs()], &mut scratch, &mut out[..blob.n_act()]);
    for j in 0..blob.n_act() {
        let _ = (blob.joint_limits(j), blob.action_scaling(j));
    }
});
