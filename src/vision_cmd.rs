//! `unidex vision` (and `unidex train` on a vision config): distil a trained state policy into the
//! vision student (cross-modal DAgger) and evaluate both on the teacher's splits; with
//! `teacher_config` the teacher is trained into `OUT/teacher` first.

use std::path::Path;

use anyhow::{bail, Result};
use unidex_trainer::pipeline::Executor;
use unidex_trainer::train::Progress;
use unidex_trainer::vision::{train_vision, VisionRunConfig};

/// Prints the run's messages (every 50 updates and the evaluation).
struct Lines;

impl Progress for Lines {
    fn message(&mut self, text: &str) {
        println!("{text}");
    }
}

/// Runs the config at `config` into `out`; a folder holding a killed run of the same config
/// resumes it from its newest checkpoint.
pub fn vision(config: &Path, out: &Path) -> Result<()> {
    let cfg = VisionRunConfig::from_toml_file(config)?;
    if out.join("eval.json").exists() {
        bail!(
            "{}: already holds a finished vision run (eval.json)",
            out.display()
        );
    }
    if let Some(tc) = &cfg.teacher_config {
        let dir = cfg.teacher_dir(out);
        if !dir.join("eval.json").exists() {
            println!(
                "training the teacher ({}) into {}",
                tc.display(),
                dir.display()
            );
            let resume = dir.join("config.toml").exists();
            crate::train_cmd::train(Some(tc), &dir, resume, Executor::Local)?;
        }
    }
    let eval = train_vision(&cfg, out, &mut Lines)?;
    println!("split · vision student · state teacher (success at the last step)");
    for (s, t) in eval.student.iter().zip(&eval.teacher) {
        println!(
            "{:<34} {:>6.1}% of {:<5} {:>6.1}% of {}",
            s.split,
            100.0 * s.success_rate,
            s.episodes,
            100.0 * t.success_rate,
            t.episodes
        );
    }
    println!("wrote {}", out.join("eval.md").display());
    Ok(())
}

/// The top-level keys of the TOML file at `path` (`None` when it cannot be read or parsed).
fn top_level(path: &Path) -> Option<toml::Table> {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
}

/// Whether the TOML file at `path` is a diffusion config of `unidex diffusion` (a `teacher` with a
/// `[denoiser]`, `[demos]`, `diffusion_steps` or `sampling_steps`, which neither a vision nor a
/// `unidex train` config has).
pub fn is_diffusion_config(path: &Path) -> bool {
    top_level(path).is_some_and(|t| {
        t.contains_key("teacher")
            && ["denoiser", "demos", "diffusion_steps", "sampling_steps"]
                .iter()
                .any(|k| t.contains_key(*k))
    })
}

/// Whether the TOML file at `path` is a vision config (it names a `teacher` or a
/// `teacher_config` at the top level, which no `unidex train` config has, and is not a diffusion
/// config).
pub fn is_vision_config(path: &Path) -> bool {
    !is_diffusion_config(path)
        && top_level(path)
            .is_some_and(|t| t.contains_key("teacher") || t.contains_key("teacher_config"))
}
