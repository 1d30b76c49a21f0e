//! The DAgger baseline of the distillation comparison (UniDexFPM Table III: diffusion policy vs
//! BC vs DAgger): an MLP on the students' observation (the geometry feature z zeroed, as in the
//! demonstrations; inputs normalised with the demos' normaliser, like BC), trained online — the
//! MLP acts in the teacher's training tasks, the state teacher labels every visited state with its
//! mean action (on the observation with its own z), and each update fits the newest labelled
//! states by MSE (Ross et al. 2011, with β = 0: the student always acts).
//!
//! Unlike BC it sees the states its own mistakes lead to; unlike the diffusion student it needs
//! the teacher during training, not just its demonstrations.

use std::path::Path;

use faer::Par;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::observation::{layout, ACTION_DIM, OBS_DIM};

use super::dataset::ObsNormalizer;
use crate::distill::DaggerBuffer;
use crate::nn::{
    load_checkpoint, normal, save_checkpoint, Adam, Init, Layer, Mlp, Parameters, Tensor,
};
use crate::ppo::ActorCritic;
use crate::runner::EnvRunner;
use crate::tasks::TaskSet;
use crate::train::{Progress, TrainConfig};
use crate::Result;

/// Settings of the DAgger baseline (`[dagger]` of a diffusion config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaggerBaselineConfig {
    /// Train and evaluate it. Default false.
    pub enabled: bool,
    /// Hidden widths (ELU), as BC's. Default [256, 256].
    pub hidden: Vec<usize>,
    /// Envs stepped per update. Default 64.
    pub num_envs: usize,
    /// Updates. Default 500.
    pub updates: usize,
    /// Control steps of every env per update. Default 8.
    pub rollout_steps: usize,
    /// Newest labelled states kept. Default 100,000.
    pub buffer: usize,
    /// Adam steps per update, each on `batch` states drawn from the buffer. Default 8.
    pub steps_per_update: usize,
    /// States per Adam step. Default 256.
    pub batch: usize,
    /// Learning rate. Default 1e-3 (BC's).
    pub lr: f32,
    /// σ of seeded Gaussian noise on the executed actions (labels stay clean). Default 0.
    pub action_noise: f32,
}

impl Default for DaggerBaselineConfig {
    fn default() -> Self {
        DaggerBaselineConfig {
            enabled: false,
            hidden: vec![256, 256],
            num_envs: 64,
            updates: 500,
            rollout_steps: 8,
            buffer: 100_000,
            steps_per_update: 8,
            batch: 256,
            lr: 1e-3,
            action_noise: 0.0,
        }
    }
}

impl DaggerBaselineConfig {
    /// What is wrong with the settings (`(field, expected)`), if anything.
    pub fn problem(&self) -> Option<(&'static str, &'static str)> {
        if !self.enabled {
            return None;
        }
        if self.num_envs == 0
            || self.rollout_steps == 0
            || self.buffer == 0
            || self.batch == 0
            || self.steps_per_update == 0
        {
            return Some((
                "dagger.num_envs",
                "expected num_envs, rollout_steps, buffer, steps_per_update and batch >= 1",
            ));
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Some(("dagger.lr", "expected a finite lr > 0"));
        }
        if !(self.action_noise >= 0.0 && self.action_noise.is_finite()) {
            return Some(("dagger.action_noise", "expected a finite σ >= 0"));
        }
        None
    }
}

/// One Adam step of `mlp` on `L = mean((mlp(x) − y)²)` over samples and dimensions; returns `L`
/// before the step. BC's and DAgger's regression step.
pub(crate) fn mse_step(mlp: &mut Mlp, adam: &mut Adam, x: &Tensor, y: &Tensor, par: Par) -> f64 {
    mlp.zero_grad();
    let pred = mlp.forward(x, par).clone();
    let n = pred.as_slice().len() as f64;
    let mut loss = 0.0;
    let d = Tensor::from_fn(pred.rows(), pred.cols(), |r, c| {
        let diff = pred.get(r, c) - y.get(r, c);
        loss += diff as f64 * diff as f64;
        (2.0 * diff as f64 / n) as f32
    });
    mlp.backward(&d, par);
    adam.step(mlp);
    loss / n
}

/// The clipped actions of an MLP student on raw observations `obs` (`[n, OBS_DIM]`, z already
/// zeroed), normalised with `norm`.
pub(crate) fn mlp_actions(
    mlp: &mut Mlp,
    norm: &ObsNormalizer,
    obs: &[f32],
    actions: &mut [f32],
    par: Par,
) {
    let mut x = Tensor::from_vec(obs.len() / OBS_DIM, OBS_DIM, obs.to_vec());
    norm.apply(x.as_mut_slice());
    let y = mlp.forward(&x, par);
    for (a, v) in actions.iter_mut().zip(y.as_slice()) {
        *a = v.clamp(-1.0, 1.0);
    }
}

/// The MLP of the DAgger baseline, initialised from `seed` (its own stream).
pub(crate) fn dagger_mlp(cfg: &DaggerBaselineConfig, seed: u64) -> Mlp {
    let mut init = ChaCha8Rng::seed_from_u64(seed);
    init.set_stream(3);
    Mlp::new(
        OBS_DIM,
        &cfg.hidden,
        ACTION_DIM,
        Init::Orthogonal { gain: 0.01 },
        &mut init,
    )
}

/// Trains the DAgger baseline on `set` (the teacher's training tasks, with the teacher's z when it
/// has one) and saves it to `path`; a finished one at `path` is loaded instead. A run killed in
/// the middle retrains it from the start, with the same bits (every draw is seeded).
#[allow(clippy::too_many_arguments)]
pub(crate) fn train_dagger_baseline(
    cfg: &DaggerBaselineConfig,
    seed: u64,
    path: &Path,
    tcfg: &TrainConfig,
    teacher: &mut ActorCritic,
    set: &TaskSet,
    norm: &ObsNormalizer,
    model: std::sync::Arc<unidex_sim::hand::HandModel>,
    config_for_file: &impl Serialize,
    threads: usize,
    progress: &mut dyn Progress,
    par: Par,
) -> Result<Mlp> {
    let mut mlp = dagger_mlp(cfg, seed);
    if path.exists() {
        load_checkpoint(path, &mut mlp, None)?;
        return Ok(mlp);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(4);
    let mut adam = Adam::new(cfg.lr);
    let mut buffer = DaggerBuffer::new(cfg.buffer, OBS_DIM, ACTION_DIM);
    let mut runner = EnvRunner::new(cfg.num_envs, &tcfg.env, model);
    let (mut ended, mut succeeded) = (0usize, 0usize);
    for u in 0..cfg.updates {
        for _ in 0..cfg.rollout_steps {
            let noise: Vec<f32> = (0..cfg.num_envs * ACTION_DIM)
                .map(|_| {
                    if cfg.action_noise > 0.0 {
                        cfg.action_noise * normal(&mut rng) as f32
                    } else {
                        0.0
                    }
                })
                .collect();
            let (stats, _) = runner.step_with(set, &mut rng, &mut |_, obs, _, actions| {
                let labels = teacher.mean_action(obs, par);
                let mut seen = obs.to_vec();
                for (row, label) in seen
                    .chunks_exact_mut(OBS_DIM)
                    .zip(labels.chunks_exact(ACTION_DIM))
                {
                    row[layout::GEOMETRY].fill(0.0);
                    buffer.push(row, label, 0.0);
                }
                mlp_actions(&mut mlp, norm, &seen, actions, par);
                for (a, z) in actions.iter_mut().zip(&noise) {
                    *a += z;
                }
                Ok(())
            })?;
            ended += stats.episodes;
            succeeded += stats.successes;
        }
        let mut loss = 0.0;
        for _ in 0..cfg.steps_per_update {
            let idx: Vec<usize> = (0..cfg.batch)
                .map(|_| rng.random_range(0..buffer.len()))
                .collect();
            let (mut x, y) = buffer.gather(&idx);
            norm.apply(x.as_mut_slice());
            loss = mse_step(&mut mlp, &mut adam, &x, &y, par);
        }
        if (u + 1) % 50 == 0 || u + 1 == cfg.updates {
            progress.message(&format!(
                "DAgger update {}/{} · MSE {loss:.4} · {succeeded} of {ended} student episodes succeeded",
                u + 1,
                cfg.updates
            ));
            (ended, succeeded) = (0, 0);
        }
    }
    save_checkpoint(path, &mlp, None, config_for_file, threads)?;
    Ok(mlp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{fresh_model, load_hand, Quiet};
    use unidex_sim::objects::Split;

    /// tiny.toml's fresh teacher with its output layer scaled up (so its actions are not all near
    /// zero), its training tasks and hand.
    fn setup() -> (
        TrainConfig,
        ActorCritic,
        TaskSet,
        std::sync::Arc<unidex_sim::hand::HandModel>,
    ) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
        let cfg = TrainConfig::from_toml_file(&path).unwrap();
        let model = load_hand(&cfg).unwrap();
        let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
        let (mut teacher, _) = fresh_model(&cfg);
        let last = teacher.actor.layers.len() - 1;
        for w in teacher.actor.layers[last].weight.value.as_mut_slice() {
            *w *= 40.0;
        }
        (cfg, teacher, set, model)
    }

    /// Mean squared gap between `mlp` and the teacher on the states of a teacher-driven rollout.
    fn gap(
        mlp: &mut Mlp,
        teacher: &mut ActorCritic,
        cfg: &TrainConfig,
        set: &TaskSet,
        model: std::sync::Arc<unidex_sim::hand::HandModel>,
        norm: &ObsNormalizer,
    ) -> f64 {
        let par = Par::Seq;
        let mut runner = EnvRunner::new(8, &cfg.env, model);
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let (mut sum, mut n) = (0.0f64, 0usize);
        for _ in 0..12 {
            runner
                .step_with(set, &mut rng, &mut |_, obs, _, actions| {
                    let t = teacher.mean_action(obs, par);
                    let mut mine = vec![0.0; t.len()];
                    mlp_actions(mlp, norm, obs, &mut mine, par);
                    for (a, b) in t.iter().zip(&mine) {
                        sum += ((a - b) * (a - b)) as f64;
                        n += 1;
                    }
                    actions.copy_from_slice(&t);
                    Ok(())
                })
                .unwrap();
        }
        sum / n as f64
    }

    #[test]
    fn the_dagger_baseline_learns_the_teacher_and_reloads_its_file() {
        let (cfg, mut teacher, set, model) = setup();
        let norm = ObsNormalizer {
            mean: vec![0.0; OBS_DIM],
            std: vec![1.0; OBS_DIM],
        };
        let dcfg = DaggerBaselineConfig {
            enabled: true,
            hidden: vec![64],
            num_envs: 8,
            updates: 40,
            rollout_steps: 2,
            buffer: 2048,
            steps_per_update: 8,
            batch: 64,
            ..Default::default()
        };
        assert_eq!(dcfg.problem(), None);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dagger.safetensors");
        let par = Par::Seq;
        let train = |teacher: &mut ActorCritic| {
            train_dagger_baseline(
                &dcfg,
                3,
                &path,
                &cfg,
                teacher,
                &set,
                &norm,
                model.clone(),
                &dcfg,
                1,
                &mut Quiet,
                par,
            )
            .unwrap()
        };
        let mut trained = train(&mut teacher);
        let mut fresh = dagger_mlp(&dcfg, 3);
        let (g_fresh, g_trained) = (
            gap(&mut fresh, &mut teacher, &cfg, &set, model.clone(), &norm),
            gap(&mut trained, &mut teacher, &cfg, &set, model.clone(), &norm),
        );
        assert!(
            g_trained < 0.3 * g_fresh,
            "the DAgger MLP did not approach its teacher: gap {g_trained} (fresh {g_fresh})"
        );
        // A finished baseline is read back, not retrained: the same bits.
        let mut again = train(&mut teacher);
        let bits = |m: &mut Mlp| {
            let mut v = Vec::new();
            m.visit_params("", &mut |_, p| {
                v.extend(p.value.as_slice().iter().map(|x| x.to_bits()))
            });
            v
        };
        assert_eq!(bits(&mut trained), bits(&mut again));
        let bad = DaggerBaselineConfig {
            batch: 0,
            ..dcfg.clone()
        };
        assert_eq!(bad.problem().map(|p| p.0), Some("dagger.num_envs"));
    }
}
