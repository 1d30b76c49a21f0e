//! Helpers shared by the training tests: bit hashes of a policy and metrics without timing.

#![allow(dead_code)]

use std::path::Path;

use sha2::{Digest, Sha256};
use unidex_trainer::nn::Parameters;
use unidex_trainer::ppo::ActorCritic;
use unidex_trainer::train::RunDir;

/// Feeds every parameter's name and bits, then the observation normaliser's bits, to `h`.
pub fn hash_policy(h: &mut Sha256, ac: &ActorCritic) {
    ac.visit_params("", &mut |name, p| {
        h.update(name.as_bytes());
        for v in p.value.as_slice() {
            h.update(v.to_bits().to_le_bytes());
        }
    });
    for (m, v) in ac.norm.mean.iter().zip(&ac.norm.var) {
        h.update(m.to_bits().to_le_bytes());
        h.update(v.to_bits().to_le_bytes());
    }
}

/// A finished hash as hex.
pub fn hex(h: Sha256) -> String {
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// sha256 of [`hash_policy`].
pub fn policy_hash(ac: &ActorCritic) -> String {
    let mut h = Sha256::new();
    hash_policy(&mut h, ac);
    hex(h)
}

/// The run's metrics lines without the timing fields (and without `drop`).
pub fn metrics_without(run: &Path, drop: &[&str]) -> Vec<String> {
    RunDir::new(run)
        .read_metrics()
        .unwrap()
        .into_iter()
        .map(|mut v| {
            let o = v.as_object_mut().unwrap();
            for k in ["wall_s", "steps_per_s", "sim_s", "policy_s", "update_s"]
                .iter()
                .chain(drop)
            {
                o.remove(*k);
            }
            v.to_string()
        })
        .collect()
}
