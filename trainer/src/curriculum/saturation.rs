//! The stopping rule of GiGSL (UniDexGrasp++ Algorithm 3): iterate specialist fine-tuning and
//! generalist distillation until the generalist's success improves by less than a threshold.

/// Saturation threshold of Table 5: 0.005 (0.5 percentage points of success rate).
pub const SATURATION_THRESHOLD: f64 = 0.005;

/// True when the last entry of `success` (one per GiGSL iteration, in [0, 1]) improves on the one
/// before it by less than `threshold`.
pub fn saturated(success: &[f64], threshold: f64) -> bool {
    match success {
        [.., before, last] => last - before < threshold,
        _ => false,
    }
}

/// How many iterations of a metric sequence GiGSL runs: the first `k` with `saturated(&seq[..k])`,
/// or the whole sequence when it never saturates.
pub fn iterations_run(success: &[f64], threshold: f64) -> usize {
    (2..=success.len())
        .find(|&k| saturated(&success[..k], threshold))
        .unwrap_or(success.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stops_at_the_first_improvement_below_the_threshold() {
        let seq = [0.60, 0.70, 0.76, 0.78, 0.782, 0.79, 0.80];
        // 0.782 − 0.78 = 0.002 < 0.005: the fifth iteration is the last.
        assert_eq!(iterations_run(&seq, SATURATION_THRESHOLD), 5);
        assert!(!saturated(&seq[..4], SATURATION_THRESHOLD));
        assert!(saturated(&seq[..5], SATURATION_THRESHOLD));
        // A drop also stops it; one value alone never does.
        assert_eq!(iterations_run(&[0.5, 0.4, 0.9], SATURATION_THRESHOLD), 2);
        assert!(!saturated(&[0.5], SATURATION_THRESHOLD));
        assert_eq!(iterations_run(&[0.1, 0.2, 0.3], SATURATION_THRESHOLD), 3);
    }
}
