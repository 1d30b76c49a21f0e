//! How far past the action clip the policies' means lie on the states of a DAgger buffer, and how
//! often the Gaussian policy then executes its own clipped mean: the check behind "labels clamped
//! to ±1 against saturated PPO means" (docs/results/ppo.md, the Table 6 section).
//!
//! `cargo run --release -p unidex-trainer --example mean_saturation -- CONFIG.toml BUFFER.safetensors CKPT_DIR ...`
//!
//! For every checkpoint (same network shape as `CONFIG.toml`'s), over the buffer's observations
//! (normalised by each checkpoint's own normaliser): the fraction of mean components with |μ| > 1,
//! with |μ| ≥ 0.99, and the expected fraction of components at which one draw of N(μ, σ²) clipped
//! to ±1 executes within 0.1 of the clipped mean (σ the checkpoint's own); then the same three for
//! the buffer's labels read as means (they are the teachers' means clamped to ±1).

use std::path::PathBuf;

use faer::Par;
use unidex_trainer::distill::DaggerBuffer;
use unidex_trainer::train::{fresh_model, RunDir, TrainConfig};

/// P(|clip(μ + σε) − clip(μ)| ≤ 0.1) for ε ~ N(0, 1), by a fixed quadrature over ε.
fn executes_mean(mu: f32, sigma: f32) -> f64 {
    let c = mu.clamp(-1.0, 1.0);
    let (n, lo, hi) = (2001, -6.0f64, 6.0f64);
    let mut p = 0.0;
    for i in 0..n {
        let e = lo + (hi - lo) * i as f64 / (n - 1) as f64;
        let w =
            (-0.5 * e * e).exp() * (hi - lo) / (n - 1) as f64 / (2.0 * std::f64::consts::PI).sqrt();
        let a = (mu as f64 + sigma as f64 * e).clamp(-1.0, 1.0);
        if (a - c as f64).abs() <= 0.1 {
            p += w;
        }
    }
    p
}

fn report(name: &str, mu: &[f32], sigma: &[f32]) {
    let act = sigma.len();
    let n = mu.len() as f64;
    let past = mu.iter().filter(|m| m.abs() > 1.0).count() as f64 / n;
    let at = mu.iter().filter(|m| m.abs() >= 0.99).count() as f64 / n;
    let exec: f64 = mu
        .iter()
        .enumerate()
        .map(|(i, &m)| executes_mean(m, sigma[i % act]))
        .sum::<f64>()
        / n;
    println!(
        "{name}: |mu| > 1 {:.1}%, |mu| >= 0.99 {:.1}%, a noisy action within 0.1 of the clipped mean {:.1}% (mean sigma {:.3})",
        100.0 * past,
        100.0 * at,
        100.0 * exec,
        sigma.iter().sum::<f32>() / act as f32
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let usage = "usage: mean_saturation CONFIG.toml BUFFER.safetensors CKPT_DIR ...";
    let mut args = std::env::args().skip(1);
    let cfg = TrainConfig::from_toml_file(&PathBuf::from(args.next().ok_or(usage)?))?;
    let buffer = DaggerBuffer::load(&PathBuf::from(args.next().ok_or(usage)?))?;
    let idx: Vec<usize> = (0..buffer.len()).collect();
    let (raw, labels) = buffer.gather(&idx);
    let mut sigma = Vec::new();
    for dir in args {
        let (mut ac, _) = fresh_model(&cfg);
        RunDir::load_from(&PathBuf::from(&dir), &mut ac, None)?;
        let x = ac.normalized(raw.as_slice());
        let mu = ac.mean(&x, Par::rayon(0)).into_vec();
        sigma = ac.std();
        report(&dir, &mu, &sigma);
    }
    if !sigma.is_empty() {
        report(
            "the buffer's labels, with the last sigma",
            labels.as_slice(),
            &sigma,
        );
    }
    Ok(())
}
