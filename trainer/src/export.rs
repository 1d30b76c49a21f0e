//! Export of a trained actor to the runtime's int8 policy blob (docs/policy-format.md), with golden
//! vectors that tie the blob to the trainer's f32 policy and to the integer reference.
//!
//! The exported map is the deterministic policy: `target_j = offset_j + scale_j · clamp(μ_j(s), −1, 1)`,
//! where `μ` reads `clip((s − mean) / std, ±5)` with the policy's running normaliser. Targets are in
//! physical units: the hand-root channels 0..3 are forces (N, `scale = root_max_force`), 3..6 torques
//! (N·m), 6..24 finger joint PD targets (rad, the joint's range), exactly what the sim's action means.

use serde::{Deserialize, Serialize};
use unidex_runtime::reference::forward_quantised_q15;
use unidex_runtime::{dequantise_action, Activation, BlobSpec, LayerSpec, PolicyBlob};
use unidex_sim::hand::HandModel;
use unidex_sim::observation::ACTION_DIM;
use unidex_sim::EnvConfig;

use crate::ppo::ActorCritic;
use crate::{Result, TrainError};

/// Raw observations outside `±OBS_LIMIT` are rejected by the runtime as out of range.
pub const OBS_LIMIT: f32 = 1.0e4;

/// Physical action scaling of the grasping env: `(scale, offset, min, max)` per action channel.
pub fn action_scaling(env: &EnvConfig, model: &HandModel) -> [[f32; ACTION_DIM]; 4] {
    let mut s = [[0.0f32; ACTION_DIM]; 4];
    let act = env.physics.actuators;
    for j in 0..6 {
        let m = if j < 3 {
            act.root_max_force
        } else {
            act.root_max_torque
        };
        (s[0][j], s[1][j], s[2][j], s[3][j]) = (m, 0.0, -m, m);
    }
    for (j, joint) in model.joints.iter().enumerate() {
        let (lo, hi) = (joint.lower, joint.upper);
        (s[0][6 + j], s[1][6 + j], s[2][6 + j], s[3][6 + j]) =
            (0.5 * (hi - lo), 0.5 * (hi + lo), lo, hi);
    }
    s
}

/// The actor's layers as the runtime's row-major `[out][in]` f32 weights.
struct Layers {
    weights: Vec<Vec<f32>>,
    biases: Vec<Vec<f32>>,
    dims: Vec<(usize, usize)>,
}

fn actor_layers(ac: &ActorCritic) -> Layers {
    let mut l = Layers {
        weights: Vec::new(),
        biases: Vec::new(),
        dims: Vec::new(),
    };
    for lin in &ac.actor.layers {
        let (n_in, n_out) = (lin.inputs(), lin.outputs());
        let w = &lin.weight.value; // [in, out]
        let mut t = vec![0.0f32; n_in * n_out];
        for i in 0..n_in {
            for o in 0..n_out {
                t[o * n_in + i] = w.get(i, o);
            }
        }
        l.weights.push(t);
        l.biases.push(lin.bias.value.as_slice().to_vec());
        l.dims.push((n_in, n_out));
    }
    l
}

/// Everything borrowed by a [`BlobSpec`] of an actor.
pub struct ExportSpec {
    layers: Layers,
    mean: Vec<f32>,
    std: Vec<f32>,
    obs_min: Vec<f32>,
    obs_max: Vec<f32>,
    scaling: [[f32; ACTION_DIM]; 4],
    calibration: Vec<f32>,
    clip: f32,
}

impl ExportSpec {
    /// Collects the actor of `ac` with its normaliser, the env's action scaling, and `calibration`
    /// (raw observation rows, used to pick the int8 scales of the hidden layers).
    pub fn new(
        ac: &ActorCritic,
        env: &EnvConfig,
        model: &HandModel,
        calibration: Vec<f32>,
    ) -> Self {
        let n = ac.obs_dim();
        ExportSpec {
            layers: actor_layers(ac),
            mean: ac.norm.mean.iter().map(|&m| m as f32).collect(),
            std: ac
                .norm
                .var
                .iter()
                .map(|&v| (v + 1e-8).sqrt() as f32)
                .collect(),
            obs_min: vec![-OBS_LIMIT; n],
            obs_max: vec![OBS_LIMIT; n],
            scaling: action_scaling(env, model),
            calibration,
            clip: ac.norm.clip,
        }
    }

    /// The runtime's view of this spec.
    pub fn with_spec<T>(&self, f: impl FnOnce(&BlobSpec<'_>) -> T) -> T {
        let n = self.layers.dims.len();
        let layers: Vec<LayerSpec<'_>> = (0..n)
            .map(|i| LayerSpec {
                n_in: self.layers.dims[i].0,
                n_out: self.layers.dims[i].1,
                weights: &self.layers.weights[i],
                bias: &self.layers.biases[i],
                activation: if i + 1 == n {
                    Activation::Identity
                } else {
                    Activation::Elu
                },
            })
            .collect();
        let spec = BlobSpec {
            layers: &layers,
            obs_mean: &self.mean,
            obs_std: &self.std,
            obs_clip: self.clip,
            obs_min: &self.obs_min,
            obs_max: &self.obs_max,
            action_scale: &self.scaling[0],
            action_offset: &self.scaling[1],
            joint_min: &self.scaling[2],
            joint_max: &self.scaling[3],
            calibration: &self.calibration,
        };
        f(&spec)
    }

    /// Quantises and writes the blob bytes.
    pub fn blob(&self) -> Result<Vec<u8>> {
        self.with_spec(|spec| {
            let layout = spec.check().map_err(blob_err)?;
            let mut out = vec![0u8; layout.total];
            let len = unidex_runtime::blob::write_blob(spec, &mut out).map_err(blob_err)?;
            out.truncate(len);
            Ok(out)
        })
    }
}

fn blob_err(e: unidex_runtime::BlobError) -> TrainError {
    TrainError::InvalidNetwork(format!("policy export: {e:?}"))
}

/// Golden input/output vectors written beside an exported blob.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GoldenVectors {
    /// sha256 of the blob file (hex).
    pub blob_sha256: String,
    /// Raw observations (`n_obs` each).
    pub inputs: Vec<Vec<f32>>,
    /// Q15 actions of the scalar integer reference for each input.
    pub q15: Vec<Vec<i32>>,
    /// Dequantised targets of the integer reference, as `f32` bit patterns (bit-exact comparison).
    pub target_bits: Vec<Vec<u32>>,
    /// Targets of the f32 policy (the trainer's network, unquantised).
    pub f32_targets: Vec<Vec<f32>>,
    /// Largest `|int8 − f32| / scale` over all inputs and channels (fraction of the half-range).
    pub max_abs_error: f32,
}

/// The f32 targets of the trainer's own network (normaliser, actor MLP, clamp, scaling) for raw
/// observation rows.
pub fn f32_targets(ac: &mut ActorCritic, spec: &ExportSpec, inputs: &[Vec<f32>]) -> Vec<Vec<f32>> {
    let a = ac.mean_action(&inputs.concat(), faer::Par::Seq);
    a.chunks(ac.act_dim())
        .map(|row| {
            row.iter()
                .enumerate()
                .map(|(j, m)| spec.scaling[1][j] + spec.scaling[0][j] * m)
                .collect()
        })
        .collect()
}

/// Computes the golden vectors of `blob` (exported from `ac` via `spec`) for `inputs` (raw observation
/// rows): the integer reference's outputs, and the trainer's f32 policy for comparison.
pub fn golden_vectors(
    ac: &mut ActorCritic,
    spec: &ExportSpec,
    blob: &[u8],
    inputs: &[Vec<f32>],
) -> Result<GoldenVectors> {
    use sha2::Digest;
    let parsed = PolicyBlob::parse(blob).map_err(blob_err)?;
    let mut scratch = vec![0i8; 2 * parsed.max_width()];
    let n = parsed.n_act();
    let mut g = GoldenVectors {
        blob_sha256: hex(&sha2::Sha256::digest(blob)),
        inputs: inputs.to_vec(),
        q15: Vec::new(),
        target_bits: Vec::new(),
        f32_targets: Vec::new(),
        max_abs_error: 0.0,
    };
    let reference = f32_targets(ac, spec, inputs);
    for (x, f) in inputs.iter().zip(reference) {
        let mut q = vec![0i32; n];
        forward_quantised_q15(&parsed, x, &mut scratch, &mut q)
            .map_err(|e| TrainError::InvalidNetwork(format!("reference inference: {e:?}")))?;
        let mut t = vec![0.0f32; n];
        dequantise_action(&parsed, &q, &mut t);
        for j in 0..n {
            let (scale, _) = parsed.action_scaling(j);
            g.max_abs_error = g
                .max_abs_error
                .max((t[j] - f[j]).abs() / scale.abs().max(1e-12));
        }
        g.q15.push(q);
        g.target_bits.push(t.iter().map(|v| v.to_bits()).collect());
        g.f32_targets.push(f);
    }
    Ok(g)
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Raw observations from `episodes` mean-action episodes of `ac` on tasks of `set` (every `every`-th
/// step), for calibrating the int8 scales and as golden inputs.
pub fn calibration_observations(
    ac: &mut ActorCritic,
    env_cfg: &EnvConfig,
    model: std::sync::Arc<HandModel>,
    set: &crate::tasks::TaskSet,
    episodes: usize,
    every: usize,
) -> Result<Vec<Vec<f32>>> {
    let mut env = unidex_sim::GraspEnv::new(env_cfg.clone(), model);
    let mut rows = Vec::new();
    let every = every.max(1);
    for k in 0..episodes {
        let id = (k * set.tasks.len()) / episodes.max(1) % set.tasks.len();
        let task = set.tasks[id];
        let mut obs = env.reset(task, &set.objects[task.object]);
        if let Some(f) = &set.features {
            let g = unidex_sim::observation::GEOMETRY_DIM;
            let z: [f32; unidex_sim::observation::GEOMETRY_DIM] = f[id * g..(id + 1) * g]
                .try_into()
                .expect("GEOMETRY_DIM values");
            env.set_geometry_feature(&z);
            obs = env.observe();
        }
        for t in 0..env_cfg.episode_length {
            if t % every == 0 {
                rows.push(obs.to_vec());
            }
            let a = ac.mean_action(&obs, faer::Par::Seq);
            obs = env.step(&a)?.1;
        }
    }
    Ok(rows)
}
