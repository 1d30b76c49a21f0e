//! `unidex demos` and `unidex diffusion`: teacher demonstrations as MCAP logs, and the diffusion
//! student (with its BC baseline) distilled from them.

use std::path::Path;

use anyhow::{bail, Context, Result};
use unidex_sim::objects::Split;
use unidex_trainer::diffusion::{collect_demos, train_diffusion, DemoConfig, DiffusionRunConfig};
use unidex_trainer::train::{load_hand, Progress, RunDir};

/// Prints the run's messages.
struct Lines;

impl Progress for Lines {
    fn message(&mut self, text: &str) {
        println!("{text}");
    }
}

/// Writes the teacher run `policy`'s successful mean-action episodes of its training tasks into `out`.
pub fn demos(policy: &Path, out: &Path, seed: u64, demos: DemoConfig) -> Result<()> {
    if out.join("complete").exists() {
        bail!(
            "{}: already holds a finished demo set (complete)",
            out.display()
        );
    }
    let run = RunDir::new(policy);
    let mut teacher = run
        .load_teacher()
        .with_context(|| format!("--policy {}", policy.display()))?;
    let tcfg = teacher.cfg.clone();
    let train = tcfg
        .tasks
        .build(Split::Train, &policy.display().to_string())?;
    // A geometry-aware teacher acts on each task's z (the logs keep zeros in its slot).
    let train = teacher.with_features(train, load_hand(&tcfg)?, unidex_trainer::nn::Par::Seq)?;
    let kept = collect_demos(seed, &demos, &tcfg, &teacher.ac, &train, out, &mut Lines)?;
    println!("kept {kept} episodes in {}", out.display());
    Ok(())
}

/// Runs the diffusion config at `config` into `out` (resuming a run of the same config there).
pub fn diffusion(config: &Path, out: &Path) -> Result<()> {
    let cfg = DiffusionRunConfig::from_toml_file(config)?;
    if out.join("eval.json").exists() {
        bail!(
            "{}: already holds a finished diffusion run (eval.json)",
            out.display()
        );
    }
    let eval = train_diffusion(&cfg, out, &mut Lines)?;
    println!(
        "split · diffusion student · BC · state teacher (success at the last step; {} demos)",
        eval.demos
    );
    for (i, t) in eval.teacher.iter().enumerate() {
        let cell = |rows: &[unidex_trainer::train::SplitResult]| {
            rows.get(i)
                .map(|r| format!("{:>6.1}%", 100.0 * r.success_rate))
                .unwrap_or_else(|| "     —".into())
        };
        println!(
            "{:<34} {} {} {} of {}",
            t.split,
            cell(&eval.diffusion),
            cell(&eval.bc),
            cell(&eval.teacher),
            t.episodes
        );
    }
    println!("wrote {}", out.join("eval.md").display());
    Ok(())
}
