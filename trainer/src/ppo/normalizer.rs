//! Running observation normalisation owned by the policy (exported with it).

use serde::{Deserialize, Serialize};

/// Per-feature running mean and variance (Chan et al. parallel update, applied
/// batch by batch in a fixed order, so it is deterministic).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningNorm {
    /// Running mean per feature.
    pub mean: Vec<f64>,
    /// Running (population) variance per feature.
    pub var: Vec<f64>,
    /// Samples seen (starts at a tiny ε as in common PPO code).
    pub count: f64,
    /// Clip of normalised values (Table 5: 5).
    pub clip: f32,
}

impl RunningNorm {
    /// A normaliser for `dim` features.
    pub fn new(dim: usize, clip: f32) -> Self {
        RunningNorm {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
            clip,
        }
    }

    /// Folds a batch (row-major, `rows × dim`) into the statistics.
    pub fn update(&mut self, batch: &[f32]) {
        let dim = self.mean.len();
        let rows = batch.len() / dim;
        if rows == 0 {
            return;
        }
        for f in 0..dim {
            let (mut m, mut s) = (0.0f64, 0.0f64);
            for r in 0..rows {
                m += batch[r * dim + f] as f64;
            }
            m /= rows as f64;
            for r in 0..rows {
                let d = batch[r * dim + f] as f64 - m;
                s += d * d;
            }
            let bvar = s / rows as f64;
            let n = rows as f64;
            let total = self.count + n;
            let delta = m - self.mean[f];
            self.mean[f] += delta * n / total;
            let m2 = self.var[f] * self.count + bvar * n + delta * delta * self.count * n / total;
            self.var[f] = m2 / total;
        }
        self.count += rows as f64;
    }

    /// Normalises `x` in place: `clip((x − μ) / sqrt(σ² + 1e-8))`.
    pub fn normalize(&self, x: &mut [f32]) {
        let dim = self.mean.len();
        for (i, v) in x.iter_mut().enumerate() {
            let f = i % dim;
            let z = (*v as f64 - self.mean[f]) / (self.var[f] + 1e-8).sqrt();
            *v = (z as f32).clamp(-self.clip, self.clip);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_updates_match_the_whole_data_statistics() {
        let data: Vec<f32> = (0..300)
            .map(|i| ((i * 37 % 101) as f32) * 0.1 - 3.0)
            .collect();
        let mut a = RunningNorm::new(3, 5.0);
        for chunk in data.chunks(30) {
            a.update(chunk);
        }
        for f in 0..3 {
            let col: Vec<f64> = data.iter().skip(f).step_by(3).map(|&x| x as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / col.len() as f64;
            assert!((a.mean[f] - m).abs() < 1e-3, "mean {f}");
            assert!((a.var[f] - v).abs() < 1e-2 * v.max(1.0), "var {f}");
        }
        let mut x = vec![1e6f32, -1e6, 0.0];
        a.normalize(&mut x);
        assert_eq!(x[0], 5.0);
        assert_eq!(x[1], -5.0);
    }
}
