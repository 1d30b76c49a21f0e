//! Draws the learning curves of pipeline runs into one PNG (the layout of UniDexGrasp++ Fig. 4).
//!
//! `cargo run --release -p unidex-trainer --example ablation_plot -- OUT.png NAME=RUN_DIR ...`

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(
        args.next()
            .ok_or("usage: ablation_plot OUT.png NAME=RUN_DIR ...")?,
    );
    let runs = args
        .map(|a| {
            a.split_once('=')
                .map(|(n, d)| (n.to_string(), PathBuf::from(d)))
                .ok_or_else(|| format!("{a}: expected NAME=RUN_DIR"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    unidex_trainer::pipeline::plot_pipeline_curves(&out, &runs)?;
    println!("wrote {}", out.display());
    Ok(())
}
