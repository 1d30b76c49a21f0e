//! Cross-modal DAgger (UniDexGrasp++ sec. 3.4, Algorithm 3 lines 12-19, eq. 1's action term): a
//! state-based teacher labels the states the vision student visits; the student only ever sees
//! R_t and the rendered cloud.

use faer::Par;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::vision::{PointCloud, VisionConfig};

use super::input::{VisionBatch, VisionInput};
use super::student::VisionActor;
use crate::nn::{normal, Adam, Parameters, Tensor};
use crate::ppo::{permutation, ActorCritic};
use crate::runner::{EnvRunner, EpisodeStats};
use crate::tasks::TaskSet;
use crate::Result;

/// Settings of the cross-modal DAgger loop (Table 5's DAgger: one env step per update, a buffer of
/// the newest samples, several epochs over it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionDaggerConfig {
    /// Env steps (of every env) per update. Default 1 (Table 5).
    pub rollout_steps: usize,
    /// Samples the buffer keeps, newest first. Default 2,000 (Table 5).
    pub buffer: usize,
    /// Passes over the buffer per update. Default 5.
    pub epochs: usize,
    /// Samples per minibatch. Default 500.
    pub minibatch: usize,
    /// Adam learning rate. Default 3e-4.
    pub learning_rate: f32,
    /// Probability that an episode executes the teacher's actions; the others execute the
    /// student's clipped mean (DAgger's β, drawn per env and episode). Default 0 (the student
    /// acts, the teacher only labels, as in the paper's distillation).
    pub beta: f64,
    /// σ of Gaussian noise added to the executed action during collection (the labels stay the
    /// teacher's clean actions: noise injection, Laskey et al. 2017). On one task without start
    /// jitter every env of a deterministic sim runs the same episode, so without noise the buffer
    /// holds one trajectory and a student trained on it fails from a 1 cm different start.
    /// Default 0.
    pub action_noise: f32,
}

impl Default for VisionDaggerConfig {
    fn default() -> Self {
        VisionDaggerConfig {
            rollout_steps: 1,
            buffer: 2000,
            epochs: 5,
            minibatch: 500,
            learning_rate: 3e-4,
            beta: 0.0,
            action_noise: 0.0,
        }
    }
}

/// The newest `capacity` (student input, teacher action) pairs, the inputs already packed into
/// point sets (a packed sample is a few KB, a raw 1,024-point cloud more).
pub struct VisionDaggerBuffer {
    pub(super) capacity: usize,
    pub(super) samples: Vec<(VisionBatch, [f32; ACTION_DIM])>,
    pub(super) next: usize,
}

impl VisionDaggerBuffer {
    /// An empty buffer of `capacity` samples.
    pub fn new(capacity: usize) -> Self {
        VisionDaggerBuffer {
            capacity: capacity.max(1),
            samples: Vec::new(),
            next: 0,
        }
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    fn push(&mut self, sample: VisionBatch, label: [f32; ACTION_DIM]) {
        if self.samples.len() < self.capacity {
            self.samples.push((sample, label));
        } else {
            self.samples[self.next] = (sample, label);
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// The samples `idx` as one batch and their labels `[idx.len(), ACTION_DIM]`.
    fn gather(&self, idx: &[usize]) -> (VisionBatch, Tensor) {
        let first = &self.samples[idx[0]].0;
        let rows = |t: &Tensor| t.rows();
        let (rp, op, sp) = (
            rows(&first.robot_points),
            rows(&first.object_points),
            rows(&first.scene_points),
        );
        let cat = |get: &dyn Fn(&VisionBatch) -> &Tensor, per: usize| {
            let cols = get(first).cols();
            let mut t = Tensor::zeros(idx.len() * per, cols);
            for (k, &i) in idx.iter().enumerate() {
                t.as_mut_slice()[k * per * cols..(k + 1) * per * cols]
                    .copy_from_slice(get(&self.samples[i].0).as_slice());
            }
            t
        };
        let batch = VisionBatch {
            robot: cat(&|b| &b.robot, 1),
            robot_points: cat(&|b| &b.robot_points, rp),
            object_points: cat(&|b| &b.object_points, op),
            scene_points: cat(&|b| &b.scene_points, sp),
        };
        let mut labels = Tensor::zeros(idx.len(), ACTION_DIM);
        for (k, &i) in idx.iter().enumerate() {
            labels.row_mut(k).copy_from_slice(&self.samples[i].1);
        }
        (batch, labels)
    }
}

/// One Adam step of `student` on `(batch, labels)`: `L = mean((μ − a_teacher)²)` over samples and
/// action dimensions (eq. 1's action term). Returns `L` before the step.
pub fn vision_distill_step(
    student: &mut VisionActor,
    adam: &mut Adam,
    batch: &VisionBatch,
    labels: &Tensor,
    par: Par,
) -> f64 {
    let mu = student.forward(batch, par).clone();
    let scale = 2.0 / (mu.rows() * mu.cols()) as f32;
    let mut loss = 0.0f64;
    let dmu = Tensor::from_fn(mu.rows(), mu.cols(), |r, c| {
        let d = mu.get(r, c) - labels.get(r, c);
        loss += (d * d) as f64;
        scale * d
    });
    student.zero_grad();
    student.backward(&dmu, par);
    adam.step(student);
    loss / (mu.rows() * mu.cols()) as f64
}

/// What one DAgger update did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VisionDaggerStats {
    /// Episodes that ended during the update's env steps, with their successes (of the episodes
    /// the student executed).
    pub episodes: EpisodeStats,
    /// Mean action loss over the update's minibatches.
    pub loss: f64,
}

/// The cross-modal DAgger learner: env steps with the vision student (or, with probability β per
/// episode, the teacher) acting, the state teacher labelling every visited state, and epochs over
/// the newest samples.
pub struct VisionDagger {
    /// Settings.
    pub cfg: VisionDaggerConfig,
    /// Renderer settings of P_t.
    pub vision: VisionConfig,
    /// The samples.
    pub buffer: VisionDaggerBuffer,
    /// The student's optimiser.
    pub adam: Adam,
    /// Whether each env's current episode executes the teacher's actions (β).
    pub(super) teacher_acts: Vec<bool>,
}

impl VisionDagger {
    /// A learner with an empty buffer for `envs` envs.
    pub fn new(cfg: VisionDaggerConfig, vision: VisionConfig, envs: usize) -> Self {
        VisionDagger {
            buffer: VisionDaggerBuffer::new(cfg.buffer),
            adam: Adam::new(cfg.learning_rate),
            teacher_acts: vec![false; envs],
            cfg,
            vision,
        }
    }

    /// One update: `rollout_steps` steps of every env (the student's robot-state normaliser updated
    /// with each step's R_t), then `epochs` passes over the buffer.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        student: &mut VisionActor,
        teacher: &mut ActorCritic,
        runner: &mut EnvRunner,
        set: &TaskSet,
        rng: &mut ChaCha8Rng,
        par: Par,
    ) -> Result<VisionDaggerStats> {
        let mut out = VisionDaggerStats::default();
        let mut clouds: Vec<PointCloud> = Vec::new();
        for _ in 0..self.cfg.rollout_steps {
            let beta = self.cfg.beta;
            // β draws for the envs that start an episode at this step, taken before the step so
            // that the run's RNG is consumed the same way whichever envs start.
            let draws: Vec<f64> = (0..runner.len()).map(|_| rng.random::<f64>()).collect();
            let sigma = self.cfg.action_noise;
            let noise: Vec<f32> = if sigma > 0.0 {
                (0..runner.len() * ACTION_DIM)
                    .map(|_| sigma * normal(rng) as f32)
                    .collect()
            } else {
                Vec::new()
            };
            let teacher_acts = &mut self.teacher_acts;
            let vision = &self.vision;
            let buffer = &mut self.buffer;
            let (stats, _) = runner.step_with(set, rng, &mut |envs, obs, started, actions| {
                let n = started.len();
                for e in (0..n).filter(|&e| started[e]) {
                    teacher_acts[e] = draws[e] < beta;
                }
                envs.point_clouds(vision, &mut clouds);
                let labels = teacher.mean_action(obs, par);
                let inputs: Vec<VisionInput> = (0..n)
                    .map(|e| {
                        VisionInput::from_observation(
                            &obs[e * OBS_DIM..(e + 1) * OBS_DIM],
                            clouds[e].clone(),
                        )
                    })
                    .collect();
                let robot: Vec<f32> = inputs
                    .iter()
                    .flat_map(|i| i.robot.iter().copied())
                    .collect();
                student.norm.update(&robot);
                let mine = student.mean_action(&inputs, par);
                for e in 0..n {
                    let row = e * ACTION_DIM..(e + 1) * ACTION_DIM;
                    let src = if teacher_acts[e] { &labels } else { &mine };
                    actions[row.clone()].copy_from_slice(&src[row.clone()]);
                    if !noise.is_empty() {
                        for (a, z) in actions[row.clone()].iter_mut().zip(&noise[row.clone()]) {
                            *a += z;
                        }
                    }
                    let label: [f32; ACTION_DIM] = labels[row].try_into().expect("24 values");
                    buffer.push(student.batch(&inputs[e..e + 1]), label);
                }
                Ok(())
            })?;
            out.episodes.episodes += stats.episodes;
            out.episodes.successes += stats.successes;
            out.episodes.sticky_successes += stats.sticky_successes;
            out.episodes.reward_sum += stats.reward_sum;
            out.episodes.env_steps += stats.env_steps;
        }
        let (mut sum, mut count) = (0.0f64, 0usize);
        for _ in 0..self.cfg.epochs {
            let perm = permutation(self.buffer.len(), rng);
            for mb in perm.chunks(self.cfg.minibatch.max(1)) {
                let (batch, labels) = self.buffer.gather(mb);
                sum += vision_distill_step(student, &mut self.adam, &batch, &labels, par);
                count += 1;
            }
        }
        out.loss = sum / count.max(1) as f64;
        Ok(out)
    }
}
