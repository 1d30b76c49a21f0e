//! `unidex train`: a PPO run or the state-based pipeline, with a progress bar; `unidex stage`: one
//! stage of a pipeline run as its own process.

use std::path::Path;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use unidex_trainer::pipeline::{
    init_pipeline, ready_stages, run_pipeline, run_stage, Executor, PipelineOptions,
};
use unidex_trainer::train::{
    eval_markdown, train_ppo, IterationMetrics, Progress, RunDir, TrainConfig,
};

/// Draws an indicatif bar: iteration, success rate, episode reward, steps per second.
struct Bar {
    bar: ProgressBar,
    last_success: Option<f64>,
}

impl Progress for Bar {
    fn start(&mut self, first: usize, total: usize) {
        self.bar.set_length(total as u64);
        self.bar.set_position(first as u64);
    }
    fn iteration(&mut self, m: &IterationMetrics) {
        if m.success_rate.is_some() {
            self.last_success = m.success_rate;
        }
        self.bar.set_position(m.iteration as u64);
        let total = (m.sim_s + m.policy_s + m.update_s).max(1e-9);
        self.bar.set_message(format!(
            "success {} | step reward {:.3} | kl {:.4} lr {:.1e} σ {:.2} | {:.0} steps/s (sim {:.0}% policy {:.0}% update {:.0}%) | {} steps",
            self.last_success
                .map(|s| format!("{:.1}%", 100.0 * s))
                .unwrap_or_else(|| "  -  ".into()),
            m.step_reward,
            m.update.kl,
            m.update.learning_rate,
            m.update.mean_std,
            m.steps_per_s,
            100.0 * m.sim_s / total,
            100.0 * m.policy_s / total,
            100.0 * m.update_s / total,
            m.env_steps
        ));
    }
    fn message(&mut self, text: &str) {
        if self.bar.is_hidden() {
            // Not a terminal (a log file): the messages still go somewhere.
            eprintln!("{text}");
        } else {
            self.bar.println(text);
        }
    }
}

impl Bar {
    fn new(len: usize) -> Self {
        let bar = ProgressBar::new(len as u64);
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} it  {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        Bar {
            bar,
            last_success: None,
        }
    }
}

/// `unidex train` on a `[pipeline]` config.
fn train_pipeline(cfg: &TrainConfig, out: &Path, resume: bool, executor: Executor) -> Result<()> {
    let mut p = Bar::new(0);
    let opts = PipelineOptions {
        resume,
        stop_at: None,
        executor,
    };
    let s = run_pipeline(cfg, out, &opts, &mut p)?;
    p.bar.finish_and_clear();
    println!(
        "{} stages ({} run by this call); run folder {}",
        s.stages.len(),
        s.ran.len(),
        out.display()
    );
    if let Some(md) = &s.eval_markdown {
        print!("{md}");
    }
    Ok(())
}

/// Runs `unidex stage`: initialises a pipeline run from `config` when given, then runs `stage`, or
/// lists the stages that can run now.
pub fn stage(run: &Path, config: Option<&Path>, stage: Option<&str>) -> Result<()> {
    if let Some(c) = config {
        let cfg = TrainConfig::from_toml_file(c)?;
        init_pipeline(&cfg, run).with_context(|| format!("--run {}", run.display()))?;
    }
    let Some(name) = stage else {
        let ready = ready_stages(run).with_context(|| format!("--run {}", run.display()))?;
        if ready.is_empty() {
            println!(
                "every stage is done; `unidex train --resume --out {}` publishes the final generalist",
                run.display()
            );
        }
        for n in ready {
            println!("{n}");
        }
        return Ok(());
    };
    let mut p = Bar::new(0);
    let rec = run_stage(run, name, &mut p)?;
    p.bar.finish_and_clear();
    println!("{}: {}", rec.name, rec.result.summary());
    Ok(())
}

/// `unidex train --fork FROM --fork-at AT --config CONFIG --out OUT`: creates the pipeline run at
/// `out` from `from`'s finished stages before `at` (then [`train`] resumes it).
pub fn fork(config: &Path, out: &Path, from: &Path, at: &str) -> Result<()> {
    let cfg = TrainConfig::from_toml_file(config)?;
    let rec = unidex_trainer::pipeline::fork_pipeline(&cfg, out, from, at)
        .with_context(|| format!("--fork {} --fork-at {at}", from.display()))?;
    println!(
        "forked {} stages of {} into {} (config's first difference from the source: {})",
        rec.stages.len(),
        from.display(),
        out.display(),
        rec.first_difference.as_deref().unwrap_or("none")
    );
    Ok(())
}

/// Runs `unidex train`.
pub fn train(config: Option<&Path>, out: &Path, resume: bool, executor: Executor) -> Result<()> {
    // A vision config (`teacher` / `teacher_config`): the vision student's run, which resumes on
    // its own (same config, same folder).
    let vision_cfg = config.map_or_else(|| out.join("config.toml"), Path::to_path_buf);
    // A diffusion config (`teacher` with `[denoiser]` / `[demos]`): `unidex diffusion`'s run,
    // which resumes on its own too.
    if (config.is_some() || resume) && crate::vision_cmd::is_diffusion_config(&vision_cfg) {
        if executor != Executor::Local {
            anyhow::bail!("--executor slurm runs pipeline stages; a diffusion run runs locally");
        }
        return crate::diffusion_cmd::diffusion(&vision_cfg, out);
    }
    if (config.is_some() || resume) && crate::vision_cmd::is_vision_config(&vision_cfg) {
        if executor != Executor::Local {
            anyhow::bail!("--executor slurm runs pipeline stages; a vision run runs locally");
        }
        return crate::vision_cmd::vision(&vision_cfg, out);
    }
    let cfg = match config {
        Some(p) => TrainConfig::from_toml_file(p)?,
        None if resume => RunDir::new(out).load_config().with_context(|| {
            format!(
                "--resume without --config reads {}/config.toml",
                out.display()
            )
        })?,
        None => anyhow::bail!("--config is required for a new run"),
    };
    if cfg.pipeline.is_some() {
        if executor == Executor::Local {
            return train_pipeline(&cfg, out, resume, executor);
        }
        // The jobs may start in another working directory: give them an absolute run folder.
        let out = std::path::absolute(out).with_context(|| format!("--out {}", out.display()))?;
        return train_pipeline(&cfg, &out, resume, executor);
    }
    if executor != Executor::Local {
        anyhow::bail!(
            "--executor slurm runs the stages of a [pipeline] config; {} has none (train it locally)",
            config.map_or_else(|| out.join("config.toml"), Path::to_path_buf).display()
        );
    }
    let mut p = Bar::new(cfg.train.iterations);
    let summary = train_ppo(&cfg, out, resume, None, &mut p)?;
    p.bar.finish();
    println!(
        "{} iterations, {} env steps, {:.0} s of training; run folder {}",
        summary.iterations,
        summary.env_steps,
        summary.wall_s,
        out.display()
    );
    if !summary.eval.is_empty() {
        print!("{}", eval_markdown(&summary.eval));
    }
    if let Some(v) = &summary.selected {
        print!(
            "{}",
            unidex_trainer::train::selection::selection_note(v, summary.validation_env_steps)
        );
    }
    Ok(())
}

/// Runs `unidex eval`: the policy of a run (its selected snapshot, else its newest checkpoint) (or the folder `checkpoint`, with the run's config
/// and encoder) on the three splits, with `rotations` drop poses per object if given.
pub fn eval(run: &Path, checkpoint: Option<&Path>, rotations: Option<usize>) -> Result<()> {
    use unidex_sim::objects::Split;
    use unidex_trainer::train::{evaluate_splits, fresh_model, load_hand, with_threads};
    if crate::vision_cmd::is_vision_config(&run.join("config.toml")) {
        return vision_eval(run, checkpoint, rotations);
    }
    let dir = RunDir::new(run);
    let (mut cfg, mut ac, state) = match checkpoint {
        None => dir
            .load_policy()
            .with_context(|| format!("--run {}", run.display()))?,
        Some(ck) => {
            let cfg = dir
                .load_config()
                .with_context(|| format!("--run {}", run.display()))?;
            let (mut ac, _) = fresh_model(&cfg);
            let state = RunDir::load_from(ck, &mut ac, None)
                .with_context(|| format!("--checkpoint {}", ck.display()))?;
            (cfg, ac, state)
        }
    };
    if let Some(r) = rotations {
        anyhow::ensure!(
            r > 0,
            "--rotations: expected at least 1 drop pose per object"
        );
        cfg.tasks.eval_rotations = r;
    }
    let source = dir.config_path().display().to_string();
    let model = load_hand(&cfg)?;
    let train = cfg.tasks.build(Split::Train, &source)?;
    let mut encoder = unidex_trainer::train::load_encoder(&cfg, &dir)?;
    let threads = cfg.threads;
    let eval = with_threads(threads, move |par| {
        evaluate_splits(&cfg, &mut ac, encoder.as_mut(), &train, model, &source, par)
    })??;
    match checkpoint {
        Some(ck) => println!("{} ({}):", ck.display(), run.display()),
        None => println!("{} at iteration {}:", run.display(), state.iteration),
    }
    print!("{}", eval_markdown(&eval));
    Ok(())
}

/// `unidex eval` on a vision run (`unidex vision`): every student it holds (VG_1, the fine-tuned
/// one, each vision GiGSL generalist) and its state teacher evaluated again on the teacher's splits
/// (Table 1's layout, vision beside state), the same episodes for all.
fn vision_eval(run: &Path, checkpoint: Option<&Path>, rotations: Option<usize>) -> Result<()> {
    if checkpoint.is_some() {
        anyhow::bail!(
            "--checkpoint: {} is a vision run, whose evaluation covers every student it holds; \
             leave --checkpoint out",
            run.display()
        );
    }
    if rotations == Some(0) {
        anyhow::bail!("--rotations: expected at least 1 drop pose per object");
    }
    let (cfg, eval, teacher) = unidex_trainer::vision::evaluate_vision_run(run, rotations)
        .with_context(|| format!("--run {}", run.display()))?;
    println!("{} (vision run):", run.display());
    print!(
        "{}",
        unidex_trainer::vision::evaluate::vision_eval_markdown(&eval, &cfg, &teacher)
    );
    Ok(())
}

/// Runs `unidex plot`: redraws `learning_curve.png` of a run (also mid-run) from its metrics.
pub fn plot(run: &Path) -> Result<()> {
    let dir = RunDir::new(run);
    let metrics = dir.read_metrics()?;
    anyhow::ensure!(
        !metrics.is_empty(),
        "{}: no metrics yet",
        dir.metrics_path().display()
    );
    let out = run.join("learning_curve.png");
    // A vision distillation run logs updates (its loss and the student's episodes), not iterations.
    if metrics[0].get("update").is_some() {
        unidex_trainer::plot::distillation_curve(&out, "vision student", &metrics)?;
        println!("{}: {} updates plotted", out.display(), metrics.len());
        return Ok(());
    }
    unidex_trainer::plot::learning_curve(&out, "PPO", &metrics, 4)?;
    println!("{}: {} iterations plotted", out.display(), metrics.len());
    Ok(())
}
