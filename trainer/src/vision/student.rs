//! The vision student's policy: the backbone's feature and the robot state into the policy MLP.

use faer::Par;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::observation::ACTION_DIM;

use super::backbone::{BackboneConfig, VisionBackbone};
use super::input::{PointSetConfig, VisionBatch, VisionInput, ROBOT_DIM};
use crate::nn::{join_name, Init, Layer, Mlp, Param, Parameters, Tensor};
use crate::ppo::RunningNorm;
use crate::Result;

/// Shapes of the vision student.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionStudentConfig {
    /// Points per segment.
    pub points: PointSetConfig,
    /// The backbone.
    pub backbone: BackboneConfig,
    /// Hidden widths of the policy MLP on `[feature, R̂_t]` (ELU). Default [256, 256, 128]; the
    /// paper's is [1024, 1024, 512, 512] (a CPU-sized default, like the state networks' configs).
    pub policy_hidden: Vec<usize>,
    /// Clip of the normalised robot state. Default 5 (Table 5).
    pub clip_observations: f32,
    /// Hidden widths of the critic head on the same `[feature, R̂_t]` (ELU; [`super::VisionCritic`],
    /// trained when `dagger.value_coef > 0`). Default [256, 256, 128], the policy MLP's.
    pub critic_hidden: Vec<usize>,
}

impl Default for VisionStudentConfig {
    fn default() -> Self {
        VisionStudentConfig {
            points: PointSetConfig::default(),
            backbone: BackboneConfig::default(),
            policy_hidden: vec![256, 256, 128],
            clip_observations: 5.0,
            critic_hidden: vec![256, 256, 128],
        }
    }
}

/// `μ(S^V) = MLP([f(P_t, R̂_t), R̂_t])` with `R̂_t = clip((R_t − m)/s, ±5)` from the student's own
/// running normaliser (UniDexGrasp++ sec. 3.4 and B.2). Its input type is [`VisionInput`] /
/// [`VisionBatch`]: the robot state and the point cloud, nothing privileged.
#[derive(Clone, Debug)]
pub struct VisionActor {
    /// Point-set sizes the batches are packed with.
    pub points: PointSetConfig,
    /// Running normaliser of R_t.
    pub norm: RunningNorm,
    /// The backbone.
    pub backbone: VisionBackbone,
    /// The policy MLP, `feature_dim + ROBOT_DIM → … → ACTION_DIM` (output head gain 0.01).
    pub policy: Mlp,
    robot: Tensor,
    joint: Tensor,
}

impl VisionActor {
    /// A fresh student of `cfg`'s shapes.
    pub fn new(cfg: &VisionStudentConfig, rng: &mut ChaCha8Rng) -> Result<Self> {
        let p = &cfg.points;
        let backbone = VisionBackbone::new(
            &cfg.backbone,
            [p.robot_points, p.object_points, p.scene_points],
            rng,
        )?;
        let policy = Mlp::new(
            cfg.backbone.feature_dim + ROBOT_DIM,
            &cfg.policy_hidden,
            ACTION_DIM,
            Init::Orthogonal { gain: 0.01 },
            rng,
        );
        Ok(VisionActor {
            points: cfg.points,
            norm: RunningNorm::new(ROBOT_DIM, cfg.clip_observations),
            backbone,
            policy,
            robot: Tensor::zeros(0, 0),
            joint: Tensor::zeros(0, 0),
        })
    }

    /// Packs inputs with this student's point-set sizes.
    pub fn batch(&self, inputs: &[VisionInput]) -> VisionBatch {
        VisionBatch::new(inputs, &self.points)
    }

    /// Mean actions `[batch, ACTION_DIM]` (unclipped) for `batch`.
    pub fn forward(&mut self, batch: &VisionBatch, par: Par) -> &Tensor {
        self.joint_input(batch, par);
        self.policy.forward(&self.joint, par)
    }

    /// The policy MLP's input for `batch`, `[batch, feature_dim + ROBOT_DIM]` (the backbone's
    /// feature and `R̂_t`; what [`Self::joint`] then returns), without the policy MLP.
    pub fn joint_input(&mut self, batch: &VisionBatch, par: Par) -> &Tensor {
        let b = batch.len();
        let mut robot = batch.robot.as_slice().to_vec();
        self.norm.normalize(&mut robot);
        self.robot = Tensor::from_vec(b, ROBOT_DIM, robot);
        let f = self.backbone.forward(batch, &self.robot, par);
        let fd = f.cols();
        self.joint.resize(b, fd + ROBOT_DIM);
        for s in 0..b {
            let row = self.joint.row_mut(s);
            row[..fd].copy_from_slice(f.row(s));
            row[fd..].copy_from_slice(self.robot.row(s));
        }
        &self.joint
    }

    /// The policy MLP's input of the last forward, `[batch, feature_dim + ROBOT_DIM]`: the visual
    /// feature and `R̂_t` (what the critic head reads).
    pub fn joint(&self) -> &Tensor {
        &self.joint
    }

    /// Accumulates every parameter's gradient for `dmu = ∂L/∂μ` of the last forward.
    pub fn backward(&mut self, dmu: &Tensor, par: Par) {
        let dj = self.policy.backward(dmu, par);
        let fd = dj.cols() - ROBOT_DIM;
        let df = Tensor::from_fn(dj.rows(), fd, |r, c| dj.get(r, c));
        self.backbone.backward(&df, par);
    }

    /// The deterministic policy: mean actions clipped to `[-1, 1]`, row-major `[batch, ACTION_DIM]`.
    pub fn mean_action(&mut self, inputs: &[VisionInput], par: Par) -> Vec<f32> {
        let batch = self.batch(inputs);
        let mut a = self.forward(&batch, par).as_slice().to_vec();
        a.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0));
        a
    }
}

impl Parameters for VisionActor {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        self.backbone
            .visit_params(&join_name(prefix, "backbone"), f);
        self.policy.visit_params(&join_name(prefix, "policy"), f);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.backbone
            .visit_params_mut(&join_name(prefix, "backbone"), f);
        self.policy
            .visit_params_mut(&join_name(prefix, "policy"), f);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::backbone::BackboneConfig;
    use rand::SeedableRng;
    use unidex_sim::observation::{layout, OBS_DIM};
    use unidex_sim::vision::{PointCloud, PointLabel};

    fn small() -> VisionStudentConfig {
        VisionStudentConfig {
            points: PointSetConfig {
                robot_points: 6,
                object_points: 5,
                scene_points: 8,
                position_scale: 10.0,
            },
            backbone: BackboneConfig {
                point_widths: vec![8, 8],
                state_hidden: vec![8],
                heads: 2,
                blocks: 1,
                block_hidden: 8,
                head_hidden: vec![8],
                feature_dim: 6,
            },
            policy_hidden: vec![10],
            clip_observations: 5.0,
            critic_hidden: vec![10],
        }
    }

    fn cloud(rng: &mut ChaCha8Rng, n: usize) -> PointCloud {
        let r = |rng: &mut ChaCha8Rng| crate::nn::normal(rng) as f32 * 0.05;
        PointCloud {
            points: (0..n).map(|_| [r(rng), r(rng), r(rng) + 0.05]).collect(),
            labels: (0..n)
                .map(|i| {
                    if i % 3 == 0 {
                        PointLabel::Object
                    } else {
                        PointLabel::Hand
                    }
                })
                .collect(),
            valid: n,
        }
    }

    fn inputs(rng: &mut ChaCha8Rng, b: usize) -> (Vec<Vec<f32>>, Vec<VisionInput>) {
        let mut obs = Vec::new();
        let mut inp = Vec::new();
        for _ in 0..b {
            let o: Vec<f32> = (0..OBS_DIM)
                .map(|_| crate::nn::normal(rng) as f32)
                .collect();
            inp.push(VisionInput::from_observation(&o, cloud(rng, 20)));
            obs.push(o);
        }
        (obs, inp)
    }

    /// The student's action depends on R_t and P_t only: changing every privileged quantity of the
    /// observation (object pose and velocities, the geometry feature z) with the cloud fixed leaves
    /// the action bit-identical; moving one point or one robot-state value changes it.
    #[test]
    fn the_student_sees_no_privileged_quantity() {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let mut actor = VisionActor::new(&small(), &mut rng).unwrap();
        // A scale-up of the output head so that changes are visible after the 0.01-gain init.
        let last = actor.policy.layers.len() - 1;
        actor.policy.layers[last]
            .weight
            .value
            .as_mut_slice()
            .iter_mut()
            .for_each(|w| *w *= 100.0);
        let (obs, inp) = inputs(&mut rng, 3);
        let a = actor.mean_action(&inp, Par::Seq);
        let mut changed = Vec::new();
        for (o, i) in obs.iter().zip(&inp) {
            let mut o = o.clone();
            for k in layout::OBJECT.chain(layout::GEOMETRY) {
                o[k] += 1.0 + k as f32;
            }
            changed.push(VisionInput::from_observation(&o, i.cloud.clone()));
        }
        assert_eq!(actor.mean_action(&changed, Par::Seq), a);
        let mut moved = inp.clone();
        moved[1].cloud.points[3][0] += 0.03;
        let b = actor.mean_action(&moved, Par::Seq);
        assert_eq!(&b[..ACTION_DIM], &a[..ACTION_DIM], "another sample moved");
        assert_ne!(
            &b[ACTION_DIM..2 * ACTION_DIM],
            &a[ACTION_DIM..2 * ACTION_DIM]
        );
        let mut robot = inp.clone();
        robot[2].robot[layout::ROOT_POS.start] += 0.5;
        let c = actor.mean_action(&robot, Par::Seq);
        assert_ne!(&c[2 * ACTION_DIM..], &a[2 * ACTION_DIM..]);
    }

    /// `L = Σ R ⊙ μ`: every parameter's analytic gradient against central differences, through the
    /// policy MLP, pooling, the Transformer block, the three PointNets and the state MLP.
    #[test]
    fn student_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(32);
        let mut actor = VisionActor::new(&small(), &mut rng).unwrap();
        let (_, inp) = inputs(&mut rng, 3);
        let batch = actor.batch(&inp);
        actor.norm.update(batch.robot.as_slice());
        let mu = actor.forward(&batch, Par::Seq).clone();
        let r = Tensor::from_fn(mu.rows(), mu.cols(), |_, _| {
            crate::nn::normal(&mut rng) as f32
        });
        actor.zero_grad();
        actor.backward(&r, Par::Seq);
        let mut grads: Vec<(String, Vec<f32>)> = Vec::new();
        actor.visit_params("", &mut |n, p| {
            grads.push((n.into(), p.grad.as_slice().to_vec()))
        });
        let loss = |a: &mut VisionActor| -> f64 {
            let m = a.forward(&batch, Par::Seq);
            m.as_slice()
                .iter()
                .zip(r.as_slice())
                .map(|(x, y)| (*x as f64) * (*y as f64))
                .sum()
        };
        let h = 1e-2f32;
        let (mut checked, mut nonzero) = (0, 0);
        for (name, g) in &grads {
            let step = (g.len() / 4).max(1);
            for k in (0..g.len()).step_by(step) {
                let at = |delta: f32| {
                    let mut probe = actor.clone();
                    probe.visit_params_mut("", &mut |n2, p| {
                        if n2 == name {
                            p.value.as_mut_slice()[k] += delta;
                        }
                    });
                    loss(&mut probe)
                };
                let fd = (at(h) - at(-h)) / (2.0 * h as f64);
                let err = (fd - g[k] as f64).abs();
                assert!(
                    err < 2e-3 + 5e-2 * fd.abs(),
                    "{name}[{k}]: analytic {} vs numeric {fd}",
                    g[k]
                );
                checked += 1;
                nonzero += (g[k] != 0.0) as usize;
            }
        }
        assert!(
            checked > 100 && nonzero > checked / 2,
            "{checked} checked, {nonzero} non-zero"
        );
    }
}
