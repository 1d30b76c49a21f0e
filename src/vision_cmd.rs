//! `unidex vision`: distil a trained state policy into the vision student (cross-modal DAgger) and
//! evaluate both on the teacher's splits.

use std::path::Path;

use anyhow::{bail, Result};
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
