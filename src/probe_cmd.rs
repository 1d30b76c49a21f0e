//! `unidex probe`: the exploration probe (what N(0, σ²) actions, correlated as the config's
//! `ppo.root_noise_correlation` / `ppo.noise_correlation` say, do to the hand root) on the first
//! training task of a config.

use std::path::Path;

use anyhow::{Context, Result};
use unidex_sim::objects::Split;
use unidex_sim::probe::{exploration_probe, ProbeNoise, Spread};
use unidex_sim::GraspEnv;
use unidex_trainer::train::{load_hand, TrainConfig};

fn show(s: Spread, unit: &str) -> String {
    format!("median {:.2} {unit}, p95 {:.2} {unit}", s.median, s.p95)
}

/// Runs the probe and prints its figures.
pub fn probe(config: Option<&Path>, episodes: usize, sigma: f32, seed: u64) -> Result<()> {
    let cfg = match config {
        Some(p) => TrainConfig::from_toml_file(p)?,
        None => TrainConfig::from_toml_str("", "defaults")?,
    };
    let source = config.map_or("defaults".into(), |p| p.display().to_string());
    let set = cfg
        .tasks
        .build(Split::Train, &source)
        .with_context(|| format!("{source}: building the training tasks"))?;
    let task = set.tasks[0];
    let object = &set.objects[task.object];
    let mut env = GraspEnv::new(cfg.env.clone(), load_hand(&cfg)?);
    let noise = ProbeNoise {
        sigma,
        root_rho: cfg.ppo.root_noise_correlation.unwrap_or(0.0),
        finger_rho: cfg.ppo.noise_correlation.unwrap_or(0.0),
    };
    let r = exploration_probe(&mut env, task, object, episodes, noise, seed)?;
    println!(
        "{} episodes of {} steps of N(0, {sigma}²) actions (step-to-step correlation: root {}, fingers {}) on {} (root force {} N, torque {} N m, palm damping {} / {} 1/s):",
        r.episodes,
        cfg.env.episode_length,
        noise.root_rho,
        noise.finger_rho,
        object.name,
        cfg.env.physics.actuators.root_max_force,
        cfg.env.physics.actuators.root_max_torque,
        cfg.env.physics.actuators.root_linear_damping,
        cfg.env.physics.actuators.root_angular_damping,
    );
    println!(
        "  palm angular speed      {}",
        show(r.angular_speed, "rad/s")
    );
    println!("  angle from palm-down    {}", show(r.tilt_deg, "deg"));
    println!("  largest angle (episode) {}", show(r.max_tilt_deg, "deg"));
    println!("  wrist drift at the end  {}", show(r.final_drift, "m"));
    println!("  largest drift (episode) {}", show(r.max_drift, "m"));
    Ok(())
}
