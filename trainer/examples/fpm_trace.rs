//! What an FPM expert does, step by step: loads a run folder's newest checkpoint (or the one given)
//! and plays one mean-action episode of a goal, printing the goal errors φ_p, φ_θ, φ_j every few
//! steps and, at the end, every finger joint against its goal, so that the criterion (and the
//! joints) holding the min factor down can be read off.
//!
//! ```text
//! cargo run --release -p unidex-trainer --example fpm_trace -- RUN [CHECKPOINT_DIR] [GOAL] [SEED]
//! ```
//!
//! With `FPM_CLEARANCE=1` it instead prints, for every goal of the run, how far above the table
//! the goal's hand is with the object at rest (`goal_clearance_at_rest`; negative: the object
//! must be moved before the goal can be reached) and how close the arm's IK brings the palm to
//! the goal's palm pose there (`goal_reach_at_rest`; not 0: the arm cannot reach it).
//!
//! With `FPM_EVAL=N,R` in the environment it instead evaluates the mean action on N placements of
//! every goal of the run (seeds 10^6, 10^6 + 1, …, as the run's final evaluation), the object
//! placed within ±R m of the training placement (`eval_object_region`), and prints the success
//! count and the mean last-step min factor.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use unidex_sim::arm::ArmModel;
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::tasks::fpm::FpmEnv;
use unidex_trainer::fpm::{load_tasks, FpmConfig, FpmExpert, FINAL_EVAL_SEED};

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let run = PathBuf::from(
        args.first()
            .ok_or("usage: fpm_trace RUN [CHECKPOINT_DIR] [GOAL] [SEED]")?,
    );
    let goal: usize = args.get(2).map_or(Ok(0), |g| g.parse())?;
    let seed: u64 = args.get(3).map_or(Ok(1_000_000), |s| s.parse())?;
    let cfg_path = run.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path)?;
    let cfg = FpmConfig::from_toml_str(&text, &cfg_path.display().to_string())?;
    let tasks = load_tasks(&cfg, &cfg_path.display().to_string())?;
    if std::env::var("FPM_CLEARANCE").is_ok() {
        let hand_model = Arc::new(HandModel::from_urdf_file(&asset_path(&cfg.env.hand_urdf))?);
        let arm = Arc::new(ArmModel::from_urdf_file(&asset_path(&cfg.env.arm_urdf))?);
        let env = FpmEnv::new(cfg.env.clone(), hand_model.clone(), arm)?;
        // Every goal of the run: does its hand clear the table with the object at rest, and can
        // the arm bring the palm there?
        let (mut clear, mut all) = (0, Vec::new());
        for (i, t) in tasks.iter().enumerate() {
            let c = unidex_sim::tasks::fpm::goal_clearance_at_rest(
                &hand_model,
                &cfg.env,
                &t.object,
                &t.goal,
            );
            let (rp, rr) = unidex_sim::tasks::fpm::goal_reach_at_rest(&env, &t.object, &t.goal);
            clear += usize::from(c >= 0.0);
            all.push(c);
            println!(
                "goal {i:>3}  {:<40} at-rest clearance {c:+.3} m  arm reach left {rp:.4} m {rr:.3} rad",
                t.name
            );
        }
        all.sort_by(f32::total_cmp);
        let q = |f: f32| all[((all.len() - 1) as f32 * f).round() as usize];
        println!(
            "{clear} of {} goals clear the table with the object at rest; clearance quartiles {:+.3} / {:+.3} / {:+.3} m",
            tasks.len(),
            q(0.25),
            q(0.5),
            q(0.75)
        );
        return Ok(());
    }
    let ckpt = match args.get(1).filter(|a| !a.is_empty() && a.as_str() != "-") {
        Some(c) => PathBuf::from(c),
        None => newest(&run.join("checkpoints"))?,
    };
    let task = tasks
        .get(goal)
        .ok_or_else(|| format!("goal {goal}: the run has {} goals", tasks.len()))?;
    let mut ac = FpmExpert::policy_at(&cfg, &ckpt)?;
    let hand = Arc::new(HandModel::from_urdf_file(&asset_path(&cfg.env.hand_urdf))?);
    let arm = Arc::new(ArmModel::from_urdf_file(&asset_path(&cfg.env.arm_urdf))?);
    if let Ok(spec) = std::env::var("FPM_EVAL") {
        let (n, r) = spec
            .split_once(',')
            .ok_or("FPM_EVAL: expected N,R (episodes per goal, placement half extent in m)")?;
        let (n, r): (usize, f32) = (n.parse()?, r.parse()?);
        let env_cfg = unidex_sim::tasks::fpm::FpmEnvConfig {
            object_region: [r, r],
            ..cfg.env.clone()
        };
        let n_envs = (n * tasks.len()).clamp(1, cfg.ppo.num_envs);
        let mut runner =
            unidex_trainer::fpm::FpmRunner::build(&env_cfg, &hand, &arm, n_envs, cfg.seed)?;
        let e = runner.evaluate(&mut ac, &tasks, n, FINAL_EVAL_SEED, faer::Par::Seq)?;
        let (ok, total, factor) = (
            e.total_successes(),
            e.total_episodes(),
            e.mean_last_min_factor,
        );
        println!(
            "{}: mean action, {ok}/{total} successes ({:.1}%) over {n} placements within ±{r} m of each of {} goals; mean last-step min factor {factor:.3}",
            ckpt.display(),
            100.0 * ok as f64 / total.max(1) as f64,
            tasks.len()
        );
        return Ok(());
    }
    let mut env = FpmEnv::new(cfg.env.clone(), hand.clone(), arm)?;
    let mut obs = env.reset(&task.object, task.goal, seed);
    println!(
        "{} goal {goal}, placement seed {seed}, checkpoint {}",
        run.display(),
        ckpt.display()
    );
    println!("step  φ_p (m)  φ_θ (rad)  φ_j (rad)  min r̃   reward");
    let mut step = 0;
    let last = loop {
        let x = ac.normalized(&obs);
        let a = ac.mean(&x, faer::Par::Seq);
        let (r, o) = env.step(a.as_slice())?;
        obs = o;
        step += 1;
        let e = r.reward.errors;
        let min = r
            .reward
            .normalized
            .iter()
            .copied()
            .fold(f32::INFINITY, f32::min);
        if step % 25 == 0 || r.done {
            println!(
                "{step:>4}  {:>7.4}  {:>9.3}  {:>9.3}  {min:>6.3}  {:>7.3}{}",
                e.position,
                e.rotation,
                e.joints,
                r.reward.total,
                if r.success {
                    "  success"
                } else if r.off_table {
                    "  off the table"
                } else {
                    ""
                }
            );
        }
        if r.done {
            break r;
        }
    };
    let s = env.state();
    let (_, targets) = env.hand_targets();
    println!("\nfinger joint   goal    actual  target  |actual − goal|");
    for (j, joint) in hand.joints.iter().enumerate() {
        println!(
            "{:<12} {:>7.3} {:>8.3} {:>7.3} {:>8.3}",
            joint.name,
            task.goal.joints[j],
            s.joints[j],
            targets[j],
            (s.joints[j] - task.goal.joints[j]).abs()
        );
    }
    println!(
        "\nobject in the palm: position {:?} (goal {:?}); the episode ended at step {step} ({})",
        s.position,
        task.goal.position,
        if last.success {
            "success"
        } else {
            "no success"
        }
    );
    Ok(())
}

fn newest(dir: &Path) -> Result<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("iter-"))
        })
        .collect();
    v.sort();
    Ok(v.pop()
        .ok_or_else(|| format!("no checkpoint in {}", dir.display()))?)
}
