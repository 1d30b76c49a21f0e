//! `unidex`: the command-line entry point (demo, rollout, replay, train, stage, eval, plot, export, probe, goals).

use std::path::{Path, PathBuf};
use std::sync::Arc;

mod demo_cmd;
mod diffusion_cmd;
mod export_cmd;
mod fpm_rollout;
mod goals_cmd;
mod policy_load;
mod probe_cmd;
mod sil_cmd;
mod train_cmd;
mod vision_cmd;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use rand::{Rng, SeedableRng};
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::{Category, LibraryConfig, ObjectLibrary, Split, UserMesh};
use unidex_sim::rollout::run_episode_with_points;
use unidex_sim::task::{Task, TaskObject};
use unidex_sim::{GraspEnv, VisionConfig};
use unidex_trainer::pipeline::{Executor, SlurmOptions};

#[derive(Parser)]
#[command(
    name = "unidex",
    version,
    about = "Universal dexterous grasping: simulate, record, replay"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `unidex train --executor`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ExecutorArg {
    /// A local pool of worker threads.
    Local,
    /// Slurm job arrays (`sbatch`).
    Slurm,
}

#[derive(Subcommand)]
enum Command {
    /// The shipped policy (or another exported blob) through the runtime on a few tasks of each
    /// split of the run that made it: a success table and one recorded episode per split.
    Demo {
        /// The blob (`policy.udx` with the files `unidex export` writes beside it); default the
        /// shipped `assets/policies/ppo-box/policy.udx`.
        #[arg(long)]
        policy: Option<PathBuf>,
        /// Episodes per split.
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Folder for the recorded episodes.
        #[arg(long, default_value = "runs/demo")]
        out: PathBuf,
    },
    /// Run a policy in the grasping env and optionally record MCAP episodes.
    Rollout {
        /// Policy: `scripted` (privileged top-down grasp), an exported blob (`policy.udx`, run
        /// through the runtime controller), a diffusion student's blob (`R/student.udxd` of
        /// `unidex diffusion`, sampled by the runtime's int8 sampler), a run folder of `unidex
        /// train` (f32 checkpoint), a finished run folder of `unidex vision` (its student with the
        /// best training success, acting on R_t and the rendered cloud, which a recording holds
        /// on `/unidex/points`), or a finished run folder of `unidex fpm` (the FPM expert's
        /// mean action on its goals, episode k on goal k mod goals from placement seed
        /// `seed + k`; the recorded goal is drawn in Foxglove; --categories, --config and the
        /// mesh options do not apply).
        #[arg(long, default_value = "scripted")]
        policy: String,
        /// Number of episodes.
        #[arg(long, default_value_t = 3)]
        episodes: usize,
        /// Seed for task sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Object categories to sample from (comma separated).
        #[arg(long, default_value = "box,cylinder,sphere")]
        categories: String,
        /// Record to this MCAP file (with several episodes: FILE-000.mcap, FILE-001.mcap, ...).
        #[arg(long)]
        record: Option<PathBuf>,
        /// Environment config (TOML); defaults are used when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Your own object meshes (.obj or .stl, repeatable); rollouts then use only these.
        #[arg(long)]
        mesh: Vec<PathBuf>,
        /// A folder of .obj/.stl meshes to use as objects.
        #[arg(long)]
        mesh_dir: Option<PathBuf>,
        /// Scale of user meshes (file units to metres).
        #[arg(long, default_value_t = 1.0)]
        mesh_scale: f32,
        /// Also record the five-camera scene point cloud of every step (`/unidex/points`,
        /// foxglove.PointCloud); needs --record.
        #[arg(long, requires = "record")]
        record_points: bool,
    },
    /// Software in the loop: an exported blob run by the runtime controller at 1 kHz on a simulated
    /// clock, driving the simulated hand (observations at the env rate, the policy at its rate, the
    /// safety layer every tick), with injected faults; the ticks go to the recorded MCAP
    Sil {
        /// Exported blob (`policy.udx`, with `policy.run.toml` beside it for its env); default: the
        /// shipped policy.
        #[arg(long)]
        policy: Option<String>,
        /// Episodes.
        #[arg(long, default_value_t = 3)]
        episodes: usize,
        /// Seed for task sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Object categories (comma separated).
        #[arg(long, default_value = "box")]
        categories: String,
        /// A fault in every episode, `KIND@STEP[+N]` (repeatable): drop@60+10 (10 sensor samples
        /// lost), stale@60 (out-of-order stamp), nan@60, range@60 (value out of range), late@60+80
        /// (a tick 80 ms late), back@60 (the clock goes back 5 ms).
        #[arg(long)]
        fault: Vec<String>,
        /// Clear a latched fault after this many clean sensor samples (default: stay latched, the
        /// controller holds, then ramps to the safe pose).
        #[arg(long)]
        recover_after: Option<usize>,
        /// Record to this MCAP file (with several episodes: FILE-000.mcap, ...).
        #[arg(long)]
        record: Option<PathBuf>,
        /// Run the controller in this C host instead of in process: a program built on the
        /// runtime's C ABI that speaks the wire format of `runtime/examples/c/sil_bridge.c`
        /// (that file, compiled against `runtime/include/unidex_runtime.h` and the runtime as a
        /// staticlib; docs/training.md, "Software in the loop").
        #[arg(long)]
        bridge: Option<PathBuf>,
    },
    /// Train a state-based grasping policy: one PPO run, or with a `[pipeline]` config the GiGSL
    /// pipeline (checkpoints, metrics and evaluation in --out).
    Train {
        /// Training config (TOML), e.g. assets/configs/tiny.toml.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run folder.
        #[arg(long)]
        out: PathBuf,
        /// Continue from the newest complete checkpoint in --out.
        #[arg(long)]
        resume: bool,
        /// Where a `[pipeline]` config's stages run: `local` (a pool of worker threads) or
        /// `slurm` (each batch of ready stages one `sbatch` job array against the run folder,
        /// which must be on storage the compute nodes share; docs/training.md).
        #[arg(long, value_enum, default_value_t = ExecutorArg::Local)]
        executor: ExecutorArg,
        /// With `--executor slurm`: an extra `sbatch` argument (repeatable), e.g.
        /// `--sbatch-arg=--partition=cpu --sbatch-arg=--cpus-per-task=8`.
        #[arg(long, allow_hyphen_values = true)]
        sbatch_arg: Vec<String>,
        /// With `--executor slurm`: seconds between polls of the queue and the stage folders.
        #[arg(long, default_value_t = 5.0)]
        poll_s: f64,
        /// With `--executor slurm`: the `unidex` binary the jobs run, as the compute nodes see it
        /// (default: this binary's absolute path).
        #[arg(long)]
        slurm_bin: Option<PathBuf>,
        /// Start a new pipeline run (--out) from the finished stages of the pipeline run folder
        /// FORK before --fork-at (all of them when FORK has not run that stage, e.g. a further
        /// GiGSL cycle), copied, and run that stage and the rest with --config, e.g. a GiGSL
        /// variant from one `SG_1` and its specialists (docs/training.md, "Forking a run").
        #[arg(long, requires_all = ["fork_at", "config"], conflicts_with = "resume")]
        fork: Option<PathBuf>,
        /// With --fork: the first stage the new run computes itself (a label such as
        /// `gigsl1-distill`, or a folder name `NNN-label`).
        #[arg(long, requires = "fork")]
        fork_at: Option<String>,
    },
    /// Distil a trained state policy (a `unidex train` run folder, or one trained first from the
    /// config's `teacher_config` into OUT/teacher) into the vision student, which
    /// sees only the robot state and the rendered point cloud, by cross-modal DAgger; evaluate both
    /// on the teacher's splits (eval.json / eval.md in --out).
    Vision {
        /// Vision config (TOML), e.g. assets/configs/tiny-vision.toml.
        #[arg(long)]
        config: PathBuf,
        /// Run folder (a killed run resumes in the same folder, from its newest checkpoint).
        #[arg(long)]
        out: PathBuf,
    },
    /// Record a trained state policy's successful mean-action episodes of its training tasks as MCAP
    /// demonstrations (observation and clipped action on their own channels; each replays).
    Demos {
        /// Teacher: a `unidex train` run folder.
        #[arg(long)]
        policy: PathBuf,
        /// Folder for the episode logs.
        #[arg(long)]
        out: PathBuf,
        /// Successful episodes kept per training task.
        #[arg(long, default_value_t = 5)]
        per_task: usize,
        /// Jittered starts tried per training task.
        #[arg(long, default_value_t = 10)]
        attempts: usize,
        /// Seed of the start jitter.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Distil a trained state policy into a diffusion-policy student (DDPM over action sequences)
    /// and a BC baseline from its demonstrations; evaluate all three on the teacher's splits.
    Diffusion {
        /// Diffusion config (TOML), e.g. assets/configs/tiny-diffusion.toml.
        #[arg(long)]
        config: PathBuf,
        /// Run folder (a killed run resumes in the same folder).
        #[arg(long)]
        out: PathBuf,
    },
    /// Run one stage of a pipeline run as its own process (e.g. one GiGSL specialist, on another
    /// machine sharing the run folder), or list the stages that can run now.
    Stage {
        /// Run folder of a `[pipeline]` config.
        #[arg(long)]
        run: PathBuf,
        /// Create the run folder from this config first (or check that it is the run's config).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The stage to run: its folder name (`007-gigsl1-specialist-00`) or label
        /// (`gigsl1-specialist-00`). Without it, the stages ready to run are listed.
        #[arg(long)]
        stage: Option<String>,
    },
    /// Evaluate a run's policy (its selected snapshot with `train.select_every`, else its newest
    /// checkpoint) on the train / unseen-object / unseen-category splits; on a vision run, every
    /// student it holds beside its state teacher (the layout of Table 1).
    Eval {
        /// Run folder of `unidex train` (or of `unidex vision`).
        #[arg(long)]
        run: PathBuf,
        /// Evaluate this checkpoint folder instead (e.g. a pipeline stage's
        /// `RUN/stages/007-level-3/checkpoints/iter-001200`, the generalist SG_1), with the run's
        /// config and encoder.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Drop poses per evaluated object (default: the config's `tasks.eval_rotations`).
        #[arg(long)]
        rotations: Option<usize>,
    },
    /// The exploration probe: episodes of zero-mean Gaussian actions on a config's first training
    /// task, printing the palm's angular speed, its angle from palm-down and the wrist's drift.
    Probe {
        /// Training config (TOML) whose env and first training task are probed; defaults if omitted.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Episodes.
        #[arg(long, default_value_t = 16)]
        episodes: usize,
        /// Standard deviation of every action entry (PPO's initial σ is 0.8); the noise is
        /// correlated from step to step as the config's `ppo.root_noise_correlation` and
        /// `ppo.noise_correlation` say (white when unset).
        #[arg(long, default_value_t = 0.8)]
        sigma: f32,
        /// Seed of the action noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Synthesise UniDexFPM's functional goal grasps (object pose in the palm frame and finger
    /// joints of a grasp on a functional part, force-closed and held under gravity) for the object
    /// library: OUT/goals.json, OUT/goals.md, and a per-object cache in OUT/cache.
    Goals {
        /// Goals config (TOML: seed, categories, objects_per_category, [goals]); defaults if omitted.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Objects of each category and split (overrides the config's).
        #[arg(long)]
        objects_per_category: Option<usize>,
    },
    /// Cluster synthesised goals (`unidex goals`) for the UniDexFPM experts: hand + object clouds at
    /// each goal, the point-cloud autoencoder, K-Means (clusters.json, assignment.json,
    /// encoder.safetensors, clusters.md in --out)
    GoalClusters {
        /// Clustering config (TOML: goals, library_seed, n_clusters, seed, [ae]), e.g.
        /// assets/configs/goal-clusters.toml.
        #[arg(long)]
        config: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Train one UniDexFPM PPO expert on synthesised goals (`unidex goals`) and evaluate its mean
    /// action (metrics.jsonl, eval.json, learning_curve.png in --out).
    Fpm {
        /// Expert config (TOML), e.g. assets/configs/fpm-expert.toml.
        #[arg(long)]
        config: PathBuf,
        /// Run folder.
        #[arg(long)]
        out: PathBuf,
        /// Continue from the newest checkpoint in --out.
        #[arg(long)]
        resume: bool,
    },
    /// Evaluate a UniDexFPM mixture of experts (each goal routed to its cluster's `unidex fpm`
    /// expert) and a single expert on the same goals (moe.json, moe.md in --out).
    FpmMoe {
        /// Mixture config (TOML: [experts] cluster = run folder, single, splits,
        /// eval_episodes), e.g. the moe.toml that scripts/fpm-moe.sh writes.
        #[arg(long)]
        config: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Redraw a run's learning curve (RUN/learning_curve.png) from its metrics, also while it trains.
    Plot {
        /// Run folder of `unidex train` (or of `unidex vision`: its distillation curve).
        #[arg(long)]
        run: PathBuf,
    },
    /// Write RUN/report/report.md with PNGs from a run folder alone: the learning curve (for a
    /// pipeline, every stage's success and every generalist against the run's env steps), success
    /// per split and per category, the clusters and their categories, env steps and wall time per stage
    Report {
        /// Run folder of `unidex train` (one PPO run or a pipeline).
        #[arg(long)]
        run: PathBuf,
    },
    /// Quantise a run's policy to the runtime's int8 blob, with golden vectors beside it.
    Export {
        /// Run folder of `unidex train`.
        #[arg(long)]
        run: PathBuf,
        /// Blob file to write (e.g. policy.udx); golden vectors go to <stem>.golden.json.
        #[arg(long)]
        out: PathBuf,
        /// Episodes of the policy whose observations calibrate the int8 scales.
        #[arg(long, default_value_t = 8)]
        calibration_episodes: usize,
    },
    /// Re-simulate a recorded MCAP episode and verify every state hash bit-exactly.
    Replay {
        /// The MCAP file.
        file: PathBuf,
    },
}

pub(crate) fn episode_path(base: &Path, k: usize, n: usize) -> PathBuf {
    if n == 1 {
        return base.to_path_buf();
    }
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "episode".into());
    base.with_file_name(format!("{stem}-{k:03}.mcap"))
}

/// User meshes from `--mesh` and `--mesh-dir` (sorted by path, so the order is stable).
fn user_meshes(mesh: &[PathBuf], mesh_dir: Option<&Path>, scale: f32) -> Result<Vec<UserMesh>> {
    let mut paths: Vec<PathBuf> = mesh.to_vec();
    if let Some(dir) = mesh_dir {
        let rd = std::fs::read_dir(dir).with_context(|| format!("--mesh-dir {}", dir.display()))?;
        for e in rd {
            let p = e
                .with_context(|| format!("--mesh-dir {}", dir.display()))?
                .path();
            let ext = p.extension().map(|e| e.to_string_lossy().to_lowercase());
            if matches!(ext.as_deref(), Some("obj") | Some("stl")) {
                paths.push(p);
            }
        }
        if paths.is_empty() {
            bail!(
                "--mesh-dir {}: no .obj or .stl files in this folder",
                dir.display()
            );
        }
    }
    paths.sort();
    Ok(paths
        .into_iter()
        .map(|path| UserMesh {
            path,
            category_name: "user".into(),
            scale,
            mass: 0.2,
            friction: 0.9,
            split: Split::Train,
        })
        .collect())
}

/// The training-split objects of the library of `seed` in `categories` (comma separated), or the
/// user's meshes when there are any.
pub(crate) fn training_pool(
    categories: &str,
    seed: u64,
    meshes: Vec<UserMesh>,
) -> Result<Vec<unidex_sim::objects::ObjectSpec>> {
    let cats: Vec<Category> = categories
        .split(',')
        .map(|c| {
            Category::from_name(c.trim())
                .with_context(|| format!("--categories: unknown category `{c}`"))
        })
        .collect::<Result<_>>()?;
    let use_user = !meshes.is_empty();
    let lib = ObjectLibrary::generate(&LibraryConfig {
        seed,
        user_meshes: meshes,
        ..Default::default()
    })?;
    let pool: Vec<_> = lib
        .split(Split::Train)
        .filter(|s| {
            if use_user {
                s.category.is_none()
            } else {
                s.category.is_some_and(|c| cats.contains(&c))
            }
        })
        .cloned()
        .collect();
    if pool.is_empty() {
        bail!("--categories {categories}: no training objects in these categories");
    }
    Ok(pool)
}

#[allow(clippy::too_many_arguments)]
fn rollout(
    policy: &str,
    episodes: usize,
    seed: u64,
    categories: &str,
    record: Option<PathBuf>,
    config: Option<PathBuf>,
    meshes: Vec<UserMesh>,
    record_points: bool,
) -> Result<()> {
    let mut loaded = policy_load::LoadedPolicy::load(policy, config.as_deref())?;
    let cfg = loaded.env.clone();
    let urdf = asset_path(&cfg.hand_urdf);
    let urdf_text = std::fs::read_to_string(&urdf)
        .with_context(|| format!("reading hand URDF {}", urdf.display()))?;
    let model = Arc::new(HandModel::from_urdf_str(&urdf_text, &urdf)?);
    let pool = training_pool(categories, seed, meshes)?;
    let cache = unidex_sim::objects::default_cache_dir();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut env = GraspEnv::new(cfg, model.clone());
    // A vision student's recording holds the clouds it read; others' only with --record-points.
    let vision = loaded
        .points
        .clone()
        .or_else(|| record_points.then(VisionConfig::default));
    let mut ok = 0;
    for k in 0..episodes {
        let spec = &pool[rng.random_range(0..pool.len())];
        let object = TaskObject::from_spec(spec, Some(&cache))?;
        let task = Task::random(0, &mut rng);
        let path = record.as_ref().map(|r| episode_path(r, k, episodes));
        loaded.set_task(&object, task, model.clone())?;
        let out = run_episode_with_points(
            &mut env,
            task,
            &object,
            &mut loaded.policy,
            seed,
            path.as_deref().map(|p| (p, urdf_text.as_str())),
            vision.as_ref(),
        )?;
        ok += out.success as usize;
        println!(
            "episode {k}: {:<14} success={} reward={:.2} object z={:.3} m{}",
            object.name,
            out.success,
            out.total_reward,
            out.final_object_z,
            path.map(|p| format!(" -> {}", p.display()))
                .unwrap_or_default()
        );
    }
    println!("success {ok}/{episodes}");
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Demo {
            policy,
            episodes,
            out,
        } => {
            if episodes == 0 {
                bail!("--episodes must be at least 1");
            }
            demo_cmd::demo(
                &policy.unwrap_or_else(demo_cmd::default_policy),
                episodes,
                &out,
            )
        }
        Command::Rollout {
            policy,
            episodes,
            seed,
            categories,
            record,
            config,
            mesh,
            mesh_dir,
            mesh_scale,
            record_points,
        } => {
            if fpm_rollout::is_fpm_run(&policy) {
                return fpm_rollout::fpm_rollout(Path::new(&policy), episodes, seed, record);
            }
            let meshes = user_meshes(&mesh, mesh_dir.as_deref(), mesh_scale)?;
            rollout(
                &policy,
                episodes,
                seed,
                &categories,
                record,
                config,
                meshes,
                record_points,
            )
        }
        Command::Train {
            config,
            out,
            resume,
            executor,
            sbatch_arg,
            poll_s,
            slurm_bin,
            fork,
            fork_at,
        } => {
            let executor = match executor {
                ExecutorArg::Local => {
                    if !sbatch_arg.is_empty() || slurm_bin.is_some() {
                        bail!("--sbatch-arg and --slurm-bin need --executor slurm");
                    }
                    Executor::Local
                }
                ExecutorArg::Slurm => {
                    if !(poll_s > 0.0 && poll_s.is_finite()) {
                        bail!("--poll-s: expected a positive number of seconds, got {poll_s}");
                    }
                    let mut o = SlurmOptions::with_current_exe()?;
                    o.sbatch_args = sbatch_arg;
                    o.poll = std::time::Duration::from_secs_f64(poll_s);
                    if let Some(bin) = slurm_bin {
                        o.bin = std::path::absolute(&bin)
                            .with_context(|| format!("--slurm-bin {}", bin.display()))?;
                    }
                    Executor::Slurm(o)
                }
            };
            if let (Some(from), Some(at), Some(config)) = (&fork, &fork_at, &config) {
                train_cmd::fork(config, &out, from, at)?;
                return train_cmd::train(Some(config), &out, true, executor);
            }
            train_cmd::train(config.as_deref(), &out, resume, executor)
        }
        Command::Sil {
            policy,
            episodes,
            seed,
            categories,
            fault,
            recover_after,
            record,
            bridge,
        } => {
            if episodes == 0 {
                bail!("--episodes must be at least 1");
            }
            let policy = policy.unwrap_or_else(|| demo_cmd::default_policy().display().to_string());
            sil_cmd::sil(
                &policy,
                episodes,
                seed,
                &categories,
                &fault,
                recover_after,
                record,
                bridge,
            )
            .map(|_| ())
        }
        Command::Vision { config, out } => vision_cmd::vision(&config, &out),
        Command::Demos {
            policy,
            out,
            per_task,
            attempts,
            seed,
        } => {
            if per_task == 0 || attempts == 0 {
                anyhow::bail!("--per-task and --attempts must be at least 1");
            }
            diffusion_cmd::demos(
                &policy,
                &out,
                seed,
                unidex_trainer::diffusion::DemoConfig {
                    per_task,
                    attempts,
                    ..Default::default()
                },
            )
        }
        Command::Diffusion { config, out } => diffusion_cmd::diffusion(&config, &out),
        Command::Stage { run, config, stage } => {
            train_cmd::stage(&run, config.as_deref(), stage.as_deref())
        }
        Command::Eval {
            run,
            checkpoint,
            rotations,
        } => train_cmd::eval(&run, checkpoint.as_deref(), rotations),
        Command::Plot { run } => train_cmd::plot(&run),
        Command::Report { run } => {
            let r = unidex_trainer::report::write_report(&run)
                .with_context(|| format!("--run {}", run.display()))?;
            println!("{} ({} images)", r.markdown.display(), r.images.len());
            Ok(())
        }
        Command::Goals {
            config,
            out,
            objects_per_category,
        } => goals_cmd::goals(config.as_deref(), &out, objects_per_category),
        Command::GoalClusters { config, out } => goals_cmd::goal_clusters(&config, &out),
        Command::Fpm {
            config,
            out,
            resume,
        } => {
            let text = std::fs::read_to_string(&config)
                .with_context(|| format!("reading {}", config.display()))?;
            let source = config.display().to_string();
            let cfg = unidex_trainer::fpm::FpmConfig::from_toml_str(&text, &source)?;
            unidex_trainer::fpm::run_fpm(&cfg, &source, &out, 25, resume)?;
            Ok(())
        }
        Command::FpmMoe { config, out } => {
            let cfg = unidex_trainer::fpm::MoeConfig::from_toml_file(&config)?;
            unidex_trainer::fpm::run_moe(&cfg, &config.display().to_string(), &out)?;
            print!(
                "{}",
                std::fs::read_to_string(out.join("moe.md"))
                    .with_context(|| format!("reading {}", out.join("moe.md").display()))?
            );
            Ok(())
        }
        Command::Probe {
            config,
            episodes,
            sigma,
            seed,
        } => probe_cmd::probe(config.as_deref(), episodes, sigma, seed),
        Command::Export {
            run,
            out,
            calibration_episodes,
        } => export_cmd::export(&run, &out, calibration_episodes),
        Command::Replay { file } => {
            let r = unidex_sim::record::replay(&file)?;
            println!(
                "{}: {} steps replayed bit-exactly (final state {})",
                file.display(),
                r.steps,
                &r.final_hash[..16]
            );
            Ok(())
        }
    }
}
