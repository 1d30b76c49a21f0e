//! One seed per stage, derived from the run seed and the stage's label, so that no stage's random
//! stream depends on which other stages ran, in what order, or on how many ran at once.

use sha2::{Digest, Sha256};

/// The seed of the stage labelled `label` (e.g. `gigsl2-specialist-07`: run seed, GiGSL iteration
/// and cluster): the first 8 bytes, little-endian, of `sha256(run_seed as 8 LE bytes ‖ label)`.
pub fn stage_seed(run_seed: u64, label: &str) -> u64 {
    let mut h = Sha256::new();
    h.update(run_seed.to_le_bytes());
    h.update(label.as_bytes());
    let d = h.finalize();
    u64::from_le_bytes(d[..8].try_into().expect("8 bytes"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_stable_and_distinct_per_run_seed_and_label() {
        // Golden value, pinning the derivation (a change would silently change every pipeline run):
        // sha256(07 00 00 00 00 00 00 00 ‖ "gigsl1-specialist-00") = a8 57 26 fe cb af 50 47 f4 82 …
        // (Python: hashlib.sha256(struct.pack('<Q', 7) + b'gigsl1-specialist-00')), whose first
        // 8 bytes read little-endian are 0x4750afcbfe2657a8.
        assert_eq!(stage_seed(7, "gigsl1-specialist-00"), 0x4750_afcb_fe26_57a8);
        let seeds = [
            stage_seed(7, "gigsl1-specialist-00"),
            stage_seed(7, "gigsl1-specialist-01"),
            stage_seed(7, "gigsl2-specialist-00"),
            stage_seed(8, "gigsl1-specialist-00"),
        ];
        for i in 0..seeds.len() {
            for j in i + 1..seeds.len() {
                assert_ne!(seeds[i], seeds[j]);
            }
        }
    }
}
