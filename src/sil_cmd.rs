//! `unidex sil`: an exported blob run by the runtime controller at 1 kHz on a simulated clock,
//! driving the simulated hand (software in the loop; `trainer::sil`), with faults injected from
//! the command line; one recorded MCAP per episode with the controller's ticks, and a summary of
//! what the safety layer did.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::rollout::run_episode;
use unidex_sim::task::{Task, TaskObject};
use unidex_sim::GraspEnv;
use unidex_trainer::runtime_policy::WithGeometry;
use unidex_trainer::sil::{SilFault, SilPolicy, SIL_TICK_HZ};

use crate::policy_load::LoadedPolicy;

/// Runs `episodes` SIL episodes of `policy` (an exported blob) on random training objects of
/// `categories`, with `faults` (`KIND@STEP[+N]`) in every episode; records `record` (with several
/// episodes: `FILE-000.mcap`, …).
#[allow(clippy::too_many_arguments)]
pub fn sil(
    policy: &str,
    episodes: usize,
    seed: u64,
    categories: &str,
    faults: &[String],
    recover_after: Option<usize>,
    record: Option<PathBuf>,
    bridge: Option<PathBuf>,
) -> Result<()> {
    if !Path::new(policy).is_file() {
        bail!(
            "--policy {policy}: expected an exported blob (policy.udx), the file the runtime loads"
        );
    }
    let faults: Vec<SilFault> = faults
        .iter()
        .map(|f| SilFault::parse(f).map_err(|e| anyhow::anyhow!("--fault {e}")))
        .collect::<Result<_>>()?;
    let mut loaded = LoadedPolicy::load(policy, None)?;
    let cfg = loaded.env.clone();
    let bytes = std::fs::read(policy).with_context(|| format!("--policy {policy}: reading"))?;
    let mut sil = WithGeometry {
        inner: SilPolicy::new(bytes.clone(), policy, cfg.control_hz, faults)?,
        z: None,
    };
    if let Some(exe) = &bridge {
        let kernel = sil
            .inner
            .through_c_host(exe, &bytes)
            .with_context(|| format!("--bridge {}", exe.display()))?;
        println!(
            "controller in the C host {} (C ABI, kernel {kernel})",
            exe.display()
        );
    }
    sil.inner.recover_after = recover_after;
    sil.inner.log_ticks = record.is_some();
    let urdf = asset_path(&cfg.hand_urdf);
    let urdf_text = std::fs::read_to_string(&urdf)
        .with_context(|| format!("reading hand URDF {}", urdf.display()))?;
    let model = Arc::new(HandModel::from_urdf_str(&urdf_text, &urdf)?);
    let pool = crate::training_pool(categories, seed, Vec::new())?;
    let cache = unidex_sim::objects::default_cache_dir();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut env = GraspEnv::new(cfg, model.clone());
    let mut successes = 0;
    for k in 0..episodes {
        let spec = &pool[rng.random_range(0..pool.len())];
        let object = TaskObject::from_spec(spec, Some(&cache))?;
        let task = Task::random(0, &mut rng);
        sil.z = loaded.task_z(&object, task, model.clone())?;
        let path = record.as_ref().map(|r| crate::episode_path(r, k, episodes));
        let faults_before = sil.inner.stats.faults.len();
        let out = run_episode(
            &mut env,
            task,
            &object,
            &mut sil,
            seed,
            path.as_deref().map(|p| (p, urdf_text.as_str())),
        )?;
        if let Some(e) = sil.inner.take_error() {
            return Err(anyhow::Error::new(e).context(format!("episode {k} through the C host")));
        }
        successes += out.success as usize;
        let latched: Vec<String> = sil.inner.stats.faults[faults_before..]
            .iter()
            .map(|(step, f)| format!("{f:?} at step {step}"))
            .collect();
        println!(
            "episode {k}: {:<14} success={} reward={:.2} faults: {}{}",
            object.name,
            out.success,
            out.total_reward,
            if latched.is_empty() {
                "none".to_string()
            } else {
                latched.join(", ")
            },
            path.map(|p| format!(" -> {}", p.display()))
                .unwrap_or_default()
        );
    }
    let s = sil.inner.stats.clone();
    println!(
        "success {successes}/{episodes} · {} ticks at {SIL_TICK_HZ} Hz, policy on {} · ticks in policy / hold / \
         safe ramp: {} / {} / {} · limits shaped {} ticks · recoveries {}",
        s.ticks, s.policy_steps, s.mode_ticks[0], s.mode_ticks[1], s.mode_ticks[2], s.limited_ticks, s.recoveries
    );
    println!(
        "every command inside the limits: {} (worst excess {:.2e} of a position range, {:.2e} of a speed limit)",
        if s.worst_violation == [0.0, 0.0] { "yes" } else { "NO" },
        s.worst_violation[0],
        s.worst_violation[1]
    );
    Ok(())
}
