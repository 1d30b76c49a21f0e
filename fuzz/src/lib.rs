//! Fuzz harnesses of every parser that reads a file a user hands to unidex.
//!
//! Each harness takes arbitrary bytes and either returns (the input was rejected with a typed
//! error, or accepted) or panics, which the fuzzer reports as a crash. Beyond "no panic", each
//! checks the property its parser promises:
//!
//! | target | parser | property checked |
//! |---|---|---|
//! | `policy_blob` | [`PolicyBlob::parse`] | an accepted blob's accessors and a full quantised forward pass stay in bounds; every kernel this CPU runs equals the scalar reference bit for bit; the checksum is re-fixed so mutations reach the value checks behind it |
//! | `diffusion_blob` | [`DiffusionBlob::parse`] | an accepted diffusion blob samples (its work capped) without NaN and with its targets inside the joint ranges; the unit-by-unit sampler on every kernel this CPU runs equals the plain reference bit for bit; the checksum is re-fixed as for `policy_blob` |
//! | `mcap_log` | [`EpisodeLog::from_bytes`] | errors name the file |
//! | `env_config` | [`EnvConfig::from_toml_str`] | errors name the source; an accepted config survives TOML → struct → TOML (what a recording stores) |
//! | `train_config` | [`TrainConfig::from_toml_str`] | errors name the source; an accepted config survives the round trip through its run folder's `config.toml` |
//! | `urdf` | [`HandModel::from_urdf_str`] | errors name the file; an accepted hand has a finite positive mass |
//! | `mesh_obj`, `mesh_stl` | [`parse_mesh_bytes`] | an accepted mesh is non-empty, finite and its indices are in range |
//!
//! The AFL++ driver (`fuzz/afl`, run by `scripts/fuzz.sh`) calls [`run`] with the target name;
//! `fuzz/tests/corpus.rs` replays every seed and every crash ever found (`fuzz/regressions/`)
//! through the same functions in the ordinary test suite. Results: `docs/reliability.md`.

use std::path::Path;

use unidex_runtime::diffusion::{
    reference_sample, DiffusionBlob, DiffusionBlobError, DiffusionSampler, DiffusionScratch,
    SamplerState,
};
use unidex_runtime::reference::forward_quantised_q15;
use unidex_runtime::{BlobError, InferenceScratch, Kernel, PolicyBlob};
use unidex_sim::hand::HandModel;
use unidex_sim::objects::{parse_mesh_bytes, MeshFormat};
use unidex_sim::record::EpisodeLog;
use unidex_sim::EnvConfig;
use unidex_trainer::train::TrainConfig;

/// Every fuzz target's name, as `scripts/fuzz.sh`, the corpus folders and [`run`] spell it.
pub const TARGETS: [&str; 8] = [
    "policy_blob",
    "diffusion_blob",
    "mcap_log",
    "env_config",
    "train_config",
    "urdf",
    "mesh_obj",
    "mesh_stl",
];

/// Runs the harness `target` on `data`; `false` when no target has that name.
pub fn run(target: &str, data: &[u8]) -> bool {
    match target {
        "policy_blob" => policy_blob(data),
        "diffusion_blob" => diffusion_blob(data),
        "mcap_log" => mcap_log(data),
        "env_config" => env_config(data),
        "train_config" => train_config(data),
        "urdf" => urdf(data),
        "mesh_obj" => mesh(data, MeshFormat::Obj),
        "mesh_stl" => mesh(data, MeshFormat::Stl),
        _ => return false,
    }
    true
}

/// Largest layer width the blob harness runs (the runtime's own scratch sizes are callers' choice).
const MAX_WIDTH: usize = 4096;

/// Policy blob: parse as given, then again with the checksum made to match, so mutations of the
/// body reach the shape and value validation behind the CRC.
pub fn policy_blob(data: &[u8]) {
    match PolicyBlob::parse(data) {
        Ok(blob) => exercise_blob(&blob),
        Err(BlobError::ChecksumMismatch { computed, .. }) => {
            let mut fixed = data.to_vec();
            let n = fixed.len();
            fixed[n - 4..].copy_from_slice(&computed.to_le_bytes());
            match PolicyBlob::parse(&fixed) {
                Ok(blob) => exercise_blob(&blob),
                Err(BlobError::ChecksumMismatch { .. }) => {
                    panic!("a blob with its checksum re-computed still fails the checksum")
                }
                Err(_) => {}
            }
        }
        Err(_) => {}
    }
}

fn exercise_blob(blob: &PolicyBlob<'_>) {
    let (n_obs, n_act) = (blob.n_obs(), blob.n_act());
    if blob.max_width() > MAX_WIDTH {
        return;
    }
    for j in 0..n_act {
        let (lo, hi) = blob.joint_limits(j);
        assert!(lo <= hi, "joint {j}: accepted limits {lo} > {hi}");
        let (scale, offset) = blob.action_scaling(j);
        assert!(
            scale.is_finite() && offset.is_finite(),
            "joint {j}: accepted non-finite action scaling"
        );
    }
    for i in 0..n_obs {
        let _ = (blob.input_quant(i), blob.obs_range(i));
    }
    let obs: Vec<f32> = (0..n_obs).map(|i| ((i % 7) as f32 - 3.0) * 0.4).collect();
    let mut scratch = vec![0i8; 2 * MAX_WIDTH];
    let mut want = vec![0i32; n_act];
    forward_quantised_q15(blob, &obs, &mut scratch, &mut want)
        .expect("the reference forward pass accepts every parsed blob");
    let mut fast = Box::new(InferenceScratch::<MAX_WIDTH>::new());
    let mut got = vec![0i32; n_act];
    for k in Kernel::ALL.iter().filter_map(|k| k.verify().ok()) {
        fast.load_observation(blob, &obs)
            .expect("observation of the blob's own width");
        fast.run(blob, k, &mut got).expect("every parsed blob runs");
        assert_eq!(
            got,
            want,
            "kernel {:?} differs from the scalar reference",
            k.kernel()
        );
    }
}

/// Largest modelled work of one sample the diffusion harness runs (about 20 ms; a fuzzed header may
/// declare the runtime's largest shapes, whose sample takes seconds).
const MAX_SAMPLE_WORK: u64 = 40_000_000;

/// Diffusion blob: parse as given, then with the checksum made to match (as for `policy_blob`).
pub fn diffusion_blob(data: &[u8]) {
    match DiffusionBlob::parse(data) {
        Ok(blob) => exercise_diffusion(blob),
        Err(DiffusionBlobError::ChecksumMismatch { computed, .. }) => {
            let mut fixed = data.to_vec();
            let n = fixed.len();
            fixed[n - 4..].copy_from_slice(&computed.to_le_bytes());
            match DiffusionBlob::parse(&fixed) {
                Ok(blob) => exercise_diffusion(blob),
                Err(DiffusionBlobError::ChecksumMismatch { .. }) => {
                    panic!(
                        "a diffusion blob with its checksum re-computed still fails the checksum"
                    )
                }
                Err(_) => {}
            }
        }
        Err(_) => {}
    }
}

fn exercise_diffusion(blob: DiffusionBlob<'_>) {
    let d = blob.dims();
    let mut scratch = Box::new(DiffusionScratch::new());
    let probe = DiffusionSampler::new(
        blob,
        Kernel::Portable.verify().unwrap(),
        &mut scratch,
        1,
        4096,
    );
    if probe.work_per_sample() > MAX_SAMPLE_WORK {
        return;
    }
    // One observation inside the blob's valid range, every frame.
    let frame: Vec<f32> = (0..d.n_obs)
        .map(|i| {
            let (_, _, lo, hi) = blob.obs_channel(i);
            (0.5 * lo + 0.5 * hi).clamp(lo, hi)
        })
        .collect();
    let frames: Vec<f32> = (0..d.obs_frames).flat_map(|_| frame.clone()).collect();
    let mut want = vec![0.0f32; d.horizon * d.n_act];
    let mut ref_scratch = Box::new(DiffusionScratch::new());
    reference_sample(&blob, &frames, 1, 0, &mut ref_scratch, &mut want)
        .expect("frames and output of the blob's own shapes");
    let clip = blob.sample_clip();
    for (i, v) in want.iter().enumerate() {
        // Every step ends in c0·x̂₀ + c1·x (+ σ z), so only the last step's x̂₀ is clipped; NaN
        // would mean the arithmetic broke.
        assert!(!v.is_nan(), "sequence value {i} is NaN (clip {clip})");
    }
    for k in Kernel::ALL.iter().filter_map(|k| k.verify().ok()) {
        let mut s = DiffusionSampler::new(blob, k, &mut scratch, 1, 4096);
        s.push_observation(&frame, true)
            .expect("an observation inside the blob's own range");
        s.begin().expect("an observation was pushed");
        let budget = s.work_per_tick(7);
        while s.advance_work(budget) == SamplerState::Running {}
        let got = s.sequence().expect("a finished sample");
        assert_eq!(
            got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            "kernel {:?} differs from the plain reference",
            k.kernel()
        );
        let mut t = vec![0.0f32; d.n_act];
        assert_eq!(s.targets(&mut t), Ok(true));
        for (j, &tj) in t.iter().enumerate() {
            let (_, _, lo, hi) = blob.act_channel(j);
            assert!(
                tj >= lo && tj <= hi,
                "target {j}: {tj} outside [{lo}, {hi}]"
            );
        }
    }
}

/// The name harnesses give the input, which every error must carry.
const NAME: &str = "fuzz-input";

fn assert_names_input(message: String) {
    assert!(
        message.contains(NAME),
        "error does not name the file: {message}"
    );
}

/// MCAP episode log.
pub fn mcap_log(data: &[u8]) {
    if let Err(e) = EpisodeLog::from_bytes(data, Path::new(NAME)) {
        assert_names_input(e.to_string());
    }
}

/// Environment config TOML.
pub fn env_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match EnvConfig::from_toml_str(text, NAME) {
        Ok(cfg) => {
            let again = toml::to_string(&cfg).expect("an accepted env config serialises");
            let back = EnvConfig::from_toml_str(&again, NAME).unwrap_or_else(|e| {
                panic!("an accepted env config fails after a round trip: {e}\n{again}")
            });
            assert!(back == cfg, "env config changed in a round trip:\n{again}");
        }
        Err(e) => assert_names_input(e.to_string()),
    }
}

/// Training config TOML (the whole file `unidex train --config` reads).
pub fn train_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match TrainConfig::from_toml_str(text, NAME) {
        Ok(cfg) => {
            let again = cfg.to_toml();
            let back = TrainConfig::from_toml_str(&again, NAME).unwrap_or_else(|e| {
                panic!("an accepted train config fails after a round trip: {e}\n{again}")
            });
            assert!(
                back == cfg,
                "train config changed in a round trip:\n{again}"
            );
        }
        Err(e) => assert_names_input(e.to_string()),
    }
}

/// Hand URDF.
pub fn urdf(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match HandModel::from_urdf_str(text, Path::new(NAME)) {
        Ok(hand) => {
            let m = hand.total_mass();
            assert!(m.is_finite() && m > 0.0, "accepted hand has mass {m}");
        }
        Err(e) => assert_names_input(e.to_string()),
    }
}

/// OBJ or STL mesh.
pub fn mesh(data: &[u8], format: MeshFormat) {
    match parse_mesh_bytes(data, format, Path::new(NAME)) {
        Ok(mesh) => {
            assert!(!mesh.indices.is_empty());
            assert!(mesh.vertices.iter().flatten().all(|x| x.is_finite()));
            let n = mesh.vertices.len();
            assert!(mesh.indices.iter().flatten().all(|&i| (i as usize) < n));
        }
        Err(e) => assert_names_input(e.to_string()),
    }
}
