//! Writes UniDexGrasp++ Table 6 (the curriculum ablation) of finished pipeline runs of one or
//! more seeds: each arm's generalists per seed with their env steps, and the seeds pooled.
//!
//! `cargo run --release -p unidex-trainer --example ablation_table -- OUT.md ARM@SEED=RUN_DIR ...`
//! with `ARM` one of `none`, `ocl`, `geo` (the `geo` arm gives the GeoCurriculum and + GiGSL rows).

use std::path::PathBuf;

use unidex_trainer::pipeline::{ablation_table_markdown, parse_ablation_run};

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ablation_table: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(
        args.next()
            .ok_or("usage: ablation_table OUT.md ARM@SEED=RUN_DIR ...")?,
    );
    let runs = args
        .map(|a| parse_ablation_run(&a))
        .collect::<Result<Vec<_>, _>>()?;
    if runs.is_empty() {
        return Err("usage: ablation_table OUT.md ARM@SEED=RUN_DIR ... (no run given)".into());
    }
    let md = ablation_table_markdown(&runs)?;
    let tmp = out.with_extension("md.tmp");
    std::fs::write(&tmp, &md)?;
    std::fs::rename(&tmp, &out)?;
    print!("{md}");
    Ok(())
}
