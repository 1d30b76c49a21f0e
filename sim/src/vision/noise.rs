//! A seeded depth-sensor noise model for robustness experiments (off by default).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Depth noise and pixel dropout, applied to every hit pixel before back-projection.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Standard deviation of zero-mean Gaussian noise added to each depth (m). Default 0 (off).
    pub depth_sigma: f32,
    /// Probability that a hit pixel returns no depth. Default 0 (off).
    pub dropout: f32,
    /// Seed of the noise stream; mixed with the frame and camera index. Default 0.
    pub seed: u64,
}

impl NoiseConfig {
    /// True when the model changes nothing.
    pub fn is_off(&self) -> bool {
        !(self.depth_sigma > 0.0) && !(self.dropout > 0.0)
    }
}

/// The noise stream of one camera in one frame.
pub(crate) struct DepthNoise {
    cfg: NoiseConfig,
    rng: ChaCha8Rng,
}

impl DepthNoise {
    /// The stream for camera `camera` of frame `frame`: a pure function of
    /// (seed, frame, camera), never of the thread or call order.
    pub fn new(cfg: &NoiseConfig, frame: u64, camera: usize) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&cfg.seed.to_le_bytes());
        key[8..16].copy_from_slice(&frame.to_le_bytes());
        key[16..24].copy_from_slice(&(camera as u64).to_le_bytes());
        DepthNoise {
            cfg: *cfg,
            rng: ChaCha8Rng::from_seed(key),
        }
    }

    /// The measured depth of a true depth `t` (m), or `None` when the pixel drops out.
    pub fn apply(&mut self, t: f32) -> Option<f32> {
        if self.cfg.dropout > 0.0 && self.rng.random::<f32>() < self.cfg.dropout {
            return None;
        }
        if self.cfg.depth_sigma > 0.0 {
            return Some(t + self.cfg.depth_sigma * standard_normal(&mut self.rng));
        }
        Some(t)
    }
}

/// One N(0, 1) sample by the Box-Muller transform.
fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    // u1 in (0, 1] so the logarithm is finite.
    let u1 = 1.0 - rng.random::<f32>();
    let u2 = rng.random::<f32>();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_depth_noise_has_the_configured_sigma() {
        let cfg = NoiseConfig {
            depth_sigma: 0.002,
            ..Default::default()
        };
        let mut n = DepthNoise::new(&cfg, 3, 1);
        let e: Vec<f32> = (0..20_000).map(|_| n.apply(0.5).unwrap() - 0.5).collect();
        let mean = e.iter().sum::<f32>() / e.len() as f32;
        let var = e.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / e.len() as f32;
        assert!(mean.abs() < 1e-4, "mean {mean}");
        assert!((var.sqrt() - 0.002).abs() < 1e-4, "sigma {}", var.sqrt());
    }

    #[test]
    fn dropout_rate_matches_its_probability() {
        let cfg = NoiseConfig {
            dropout: 0.25,
            ..Default::default()
        };
        let mut n = DepthNoise::new(&cfg, 0, 0);
        let dropped = (0..20_000).filter(|_| n.apply(1.0).is_none()).count();
        assert!((dropped as f32 / 20_000.0 - 0.25).abs() < 0.01, "{dropped}");
    }

    #[test]
    fn streams_differ_by_frame_and_camera_and_repeat_exactly() {
        let cfg = NoiseConfig {
            depth_sigma: 0.01,
            ..Default::default()
        };
        let draw = |f, c| DepthNoise::new(&cfg, f, c).apply(1.0).unwrap().to_bits();
        assert_eq!(draw(1, 2), draw(1, 2));
        assert_ne!(draw(1, 2), draw(2, 2));
        assert_ne!(draw(1, 2), draw(1, 3));
    }
}
