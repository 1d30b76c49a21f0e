//! When a curriculum level has learned enough: its training success has saturated (the rule of
//! Table 5, applied to windows of iterations) or its budget is spent.

use crate::curriculum::saturated;

/// The saturation rule of a curriculum level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelRule {
    /// Iterations before the rule may stop the level.
    pub min_iterations: usize,
    /// Iterations per success window.
    pub window: usize,
    /// Stop when a window's success improves on the previous window's by less than this.
    pub threshold: f64,
    /// ... and the last window's success is at least this (a fraction; 0: any). A PPO level
    /// that has not lifted yet is flat at 0%, which has not saturated but not started.
    pub floor: f64,
}

/// Mean of the per-iteration success rates in `s` that saw episodes end (each such iteration
/// ended the same number of episodes, one per env), `None` if none did.
pub(crate) fn window_success(s: &[Option<f64>]) -> Option<f64> {
    let v: Vec<f64> = s.iter().flatten().copied().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

impl LevelRule {
    /// True when, after `success.len()` iterations (one entry per iteration, `None` where no
    /// episode ended), the level is saturated: at a window boundary, at least `min_iterations` and
    /// two windows in, the last window's success improves on the one before by less than the
    /// threshold and is at least the floor. It depends only on the recorded successes, so a
    /// resumed level decides the same.
    pub fn saturated(&self, success: &[Option<f64>]) -> bool {
        let (n, w) = (success.len(), self.window);
        if w == 0 || n < self.min_iterations.max(2 * w) || !n.is_multiple_of(w) {
            return false;
        }
        let last = window_success(&success[n - w..]);
        let before = window_success(&success[n - 2 * w..n - w]);
        match (before, last) {
            (Some(a), Some(b)) => b >= self.floor && saturated(&[a, b], self.threshold),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_stops_at_the_first_window_that_barely_improves() {
        let rule = LevelRule {
            min_iterations: 4,
            window: 2,
            threshold: 0.005,
            floor: 0.0,
        };
        // Windows (pairs): 0.1, 0.3, 0.5, 0.502 → stops after the 4th window (8 iterations).
        let s: Vec<Option<f64>> = [0.1, 0.1, 0.2, 0.4, 0.5, 0.5, 0.5, 0.504]
            .iter()
            .map(|&x| Some(x))
            .collect();
        let stop: Vec<usize> = (1..=s.len()).filter(|&n| rule.saturated(&s[..n])).collect();
        assert_eq!(stop, vec![8]);
        // Iterations without episodes do not count; a window without any is never saturated.
        let gaps = [None, Some(0.2), None, Some(0.2)];
        assert!(rule.saturated(&gaps));
        assert!(!rule.saturated(&[None, None, None, Some(0.2)]));
        // Not before min_iterations, even when flat.
        let flat = [Some(0.0); 6];
        let late = LevelRule {
            min_iterations: 6,
            ..rule
        };
        assert!(!late.saturated(&flat[..4]) && late.saturated(&flat));
        // A negative threshold never stops.
        let never = LevelRule {
            threshold: -1.0,
            ..rule
        };
        assert!(!never.saturated(&flat));
        // A floor: flat at 0% does not stop; flat at the floor does.
        let floored = LevelRule { floor: 0.5, ..rule };
        assert!(!floored.saturated(&flat));
        assert!(floored.saturated(&[Some(0.5); 6]) && !floored.saturated(&[Some(0.49); 6]));
    }
}
