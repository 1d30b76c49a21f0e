//! Cross-modal DAgger with a critic (UniDexGrasp++ sec. 3.4 and 4.3, Algorithm 3 lines 12-19,
//! eq. 1): a state-based teacher labels the states the vision student visits, the student only
//! ever sees R_t and the rendered cloud; eq. 1's value term trains the student's critic head
//! ([`VisionCritic`]) against GAE returns of the student's own rollouts.
//!
//! Returns need future rewards, and the loop takes one env step per update (Table 5), so the
//! samples of the last [`VisionDaggerConfig::gae_horizon`] steps wait in a window: each sample
//! enters the buffer at once (the action term trains on it as without a critic), and its return is
//! written into its slot when the window is full — GAE over the window with the critic's value of
//! the state after it as the bootstrap, an episode's time-limit end bootstrapped with `γ V(s_final)`
//! as in PPO's rollouts. A sample overwritten before its window closes never gets a return; the
//! value term skips samples without one.

use faer::Par;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::observation::ACTION_DIM;
use unidex_sim::vision::{PointCloud, VisionConfig};

use super::critic::VisionCritic;
use super::input::{VisionBatch, VisionInput};
use super::student::VisionActor;
use crate::nn::{normal, Adam, Parameters, Tensor};
use crate::ppo::{gae, permutation, ActorCritic};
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
    /// Weight of eq. 1's value term; 0 trains no critic (the run has no `critic.safetensors`).
    /// Default 1 (eq. 1 sums the two terms).
    pub value_coef: f32,
    /// Env steps of every env in a return window (see the module doc). Default 16.
    pub gae_horizon: usize,
    /// Discount of the returns. Default 0.96 (Table 5).
    pub gamma: f32,
    /// GAE's λ. Default 0.95 (Table 5).
    pub gae_lambda: f32,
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
            value_coef: 1.0,
            gae_horizon: 16,
            gamma: 0.96,
            gae_lambda: 0.95,
        }
    }
}

/// The newest `capacity` (student input, teacher action, return) triples, the inputs already
/// packed into point sets (a packed sample is a few KB, a raw 1,024-point cloud more).
pub struct VisionDaggerBuffer {
    pub(super) capacity: usize,
    pub(super) samples: Vec<(VisionBatch, [f32; ACTION_DIM])>,
    /// Each slot's GAE return, NaN while its window is open (or when it never closed).
    pub(super) returns: Vec<f32>,
    pub(super) next: usize,
    /// Samples pushed since the start (sample `k` sits in slot `k % capacity` while
    /// `pushed − k <= capacity`).
    pub(super) pushed: u64,
}

impl VisionDaggerBuffer {
    /// An empty buffer of `capacity` samples.
    pub fn new(capacity: usize) -> Self {
        VisionDaggerBuffer {
            capacity: capacity.max(1),
            samples: Vec::new(),
            returns: Vec::new(),
            next: 0,
            pushed: 0,
        }
    }

    /// Writes the return of sample number `seq` if it is still held; false if it was overwritten.
    fn set_return(&mut self, seq: u64, ret: f32) -> bool {
        if self.pushed - seq > self.capacity as u64 {
            return false;
        }
        self.returns[(seq % self.capacity as u64) as usize] = ret;
        true
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Replaces the label of sample number `seq` (still held: it was pushed this step).
    fn set_label(&mut self, seq: u64, label: &[f32]) {
        let slot = (seq % self.capacity as u64) as usize;
        self.samples[slot].1.copy_from_slice(label);
    }

    /// Adds a sample (its return unknown) and returns its number.
    fn push(&mut self, sample: VisionBatch, label: [f32; ACTION_DIM]) -> u64 {
        if self.samples.len() < self.capacity {
            self.samples.push((sample, label));
            self.returns.push(f32::NAN);
        } else {
            self.samples[self.next] = (sample, label);
            self.returns[self.next] = f32::NAN;
        }
        self.next = (self.next + 1) % self.capacity;
        self.pushed += 1;
        self.pushed - 1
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
    /// Mean value loss (eq. 1's value term, reward units²) over the minibatches that held samples
    /// with a return; `None` without a critic or before the first window closed.
    pub value_loss: Option<f64>,
}

impl VisionDaggerStats {
    /// The `metrics.jsonl` line of update `update` (1-based) of a run with `envs` envs and
    /// `rollout_steps` steps per update.
    pub fn metrics_line(
        &self,
        update: usize,
        envs: usize,
        rollout_steps: usize,
    ) -> serde_json::Value {
        serde_json::json!({
            "update": update,
            "env_steps": update * envs * rollout_steps,
            "loss": self.loss,
            "value_loss": self.value_loss,
            "episodes": self.episodes.episodes,
            "success_rate": (self.episodes.episodes > 0).then(|| self.episodes.success_rate()),
        })
    }
}

/// One env step of a return window: which buffer samples it pushed and what GAE needs of them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PendingStep {
    /// Buffer sample number of each env's sample.
    pub seqs: Vec<u64>,
    /// The critic's value of each env's state (reward units).
    pub values: Vec<f32>,
    /// Each env's reward, plus `γ V(s_final)` where the step ended the episode at its time limit.
    pub rewards: Vec<f32>,
    /// Whether the step ended each env's episode.
    pub dones: Vec<bool>,
}

/// Who labels the states the student visits.
pub enum VisionTeacher<'a> {
    /// A state policy on the full observation (cross-modal DAgger, sec. 3.4).
    State(&'a mut ActorCritic),
    /// Vision specialists, one per cluster, each labelling the tasks of its cluster from the same
    /// R_t and cloud the student sees (vision GiGSL's distillation, Algorithm 3 lines 17-18):
    /// `cluster_of[t]` is the specialist of training task `t`. Needs `beta = 0` (the student acts).
    Specialists {
        /// The specialists.
        policies: &'a mut [VisionActor],
        /// The specialist index of every training task.
        cluster_of: &'a [usize],
    },
}

/// The cross-modal DAgger learner: env steps with the vision student (or, with probability β per
/// episode, the teacher) acting, the state teacher labelling every visited state, and epochs over
/// the newest samples; with a critic, eq. 1's value term on GAE returns.
pub struct VisionDagger {
    /// Settings.
    pub cfg: VisionDaggerConfig,
    /// Renderer settings of P_t.
    pub vision: VisionConfig,
    /// The samples.
    pub buffer: VisionDaggerBuffer,
    /// The student's optimiser.
    pub adam: Adam,
    /// The critic head and its own optimiser (`None` when `value_coef` is 0).
    pub critic: Option<(VisionCritic, Adam)>,
    /// Whether each env's current episode executes the teacher's actions (β).
    pub(super) teacher_acts: Vec<bool>,
    /// The open return window, oldest step first.
    pub(super) pending: Vec<PendingStep>,
}

impl VisionDagger {
    /// A learner with an empty buffer for `envs` envs; `critic` is the student's critic head when
    /// the value term is on.
    pub fn new(
        cfg: VisionDaggerConfig,
        vision: VisionConfig,
        envs: usize,
        critic: Option<VisionCritic>,
    ) -> Self {
        VisionDagger {
            buffer: VisionDaggerBuffer::new(cfg.buffer),
            adam: Adam::new(cfg.learning_rate),
            critic: critic.map(|c| (c, Adam::new(cfg.learning_rate))),
            teacher_acts: vec![false; envs],
            pending: Vec::new(),
            cfg,
            vision,
        }
    }

    /// Closes the return window: GAE over its steps with `bootstrap` (the critic's values of the
    /// states after it), each return written into its sample's slot.
    fn close_window(&mut self, bootstrap: &[f32]) -> Result<()> {
        let n = bootstrap.len();
        let cat = |f: &dyn Fn(&PendingStep) -> Vec<f32>| -> Vec<f32> {
            self.pending.iter().flat_map(f).collect()
        };
        let rewards = cat(&|p| p.rewards.clone());
        let values = cat(&|p| p.values.clone());
        let dones: Vec<bool> = self.pending.iter().flat_map(|p| p.dones.clone()).collect();
        let mut adv = vec![0.0; rewards.len()];
        let mut ret = vec![0.0; rewards.len()];
        gae(
            &rewards,
            &values,
            &dones,
            bootstrap,
            n,
            self.cfg.gamma,
            self.cfg.gae_lambda,
            &mut adv,
            &mut ret,
        )?;
        for (t, step) in self.pending.iter().enumerate() {
            for (e, &seq) in step.seqs.iter().enumerate() {
                self.buffer.set_return(seq, ret[t * n + e]);
            }
        }
        self.pending.clear();
        Ok(())
    }

    /// One update: `rollout_steps` steps of every env (the student's robot-state normaliser updated
    /// with each step's R_t), then `epochs` passes over the buffer.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        student: &mut VisionActor,
        teacher: &mut VisionTeacher<'_>,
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
            let critic = &mut self.critic;
            let mut step = PendingStep::default();
            let mut window_full: Option<Vec<f32>> = None;
            let horizon = self.cfg.gae_horizon.max(1);
            let open = self.pending.len();
            let mut stashed: Vec<VisionInput> = Vec::new();
            let (stats, ended) =
                runner.step_with(set, rng, &mut |envs, obs, started, actions| {
                    let n = started.len();
                    for e in (0..n).filter(|&e| started[e]) {
                        teacher_acts[e] = draws[e] < beta;
                    }
                    envs.point_clouds(vision, &mut clouds);
                    let labels = match teacher {
                        VisionTeacher::State(ac) => ac.mean_action(obs, par),
                        // Labelled after the step, when the envs' tasks are known.
                        VisionTeacher::Specialists { .. } => vec![0.0; n * ACTION_DIM],
                    };
                    let inputs = VisionInput::from_observations(obs, clouds.iter().cloned());
                    let robot: Vec<f32> = inputs
                        .iter()
                        .flat_map(|i| i.robot.iter().copied())
                        .collect();
                    student.norm.update(&robot);
                    let mine = student.mean_action(&inputs, par);
                    if let Some((c, _)) = critic.as_mut() {
                        step.values = c.value(student.joint(), par);
                        if open >= horizon {
                            window_full = Some(step.values.clone());
                        }
                    }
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
                        step.seqs
                            .push(buffer.push(student.batch(&inputs[e..e + 1]), label));
                    }
                    stashed = inputs;
                    Ok(())
                })?;
            if let VisionTeacher::Specialists {
                policies,
                cluster_of,
            } = teacher
            {
                // Each env's state labelled by the specialist of its task's cluster.
                let ids = runner.task_ids();
                for (c, policy) in policies.iter_mut().enumerate() {
                    let envs: Vec<usize> = (0..ids.len())
                        .filter(|&e| cluster_of[ids[e]] == c)
                        .collect();
                    if envs.is_empty() {
                        continue;
                    }
                    let mine: Vec<VisionInput> = envs.iter().map(|&e| stashed[e].clone()).collect();
                    let a = policy.mean_action(&mine, par);
                    for (k, &e) in envs.iter().enumerate() {
                        self.buffer
                            .set_label(step.seqs[e], &a[k * ACTION_DIM..(k + 1) * ACTION_DIM]);
                    }
                }
            }
            if let Some(bootstrap) = window_full {
                // The window's returns need this step's values of the states after it; its samples
                // were pushed before this step's, so the order in the buffer is unchanged.
                self.close_window(&bootstrap)?;
            }
            if let Some((c, _)) = self.critic.as_mut() {
                let mut rewards = runner.last_rewards();
                if ended.iter().any(|&d| d) {
                    // A time-limit end is a truncation: bootstrap with the final state's value.
                    runner.envs().point_clouds(&self.vision, &mut clouds);
                    let obs = runner.observations();
                    let inputs = VisionInput::from_observations(obs, clouds.iter().cloned());
                    let batch = student.batch(&inputs);
                    student.forward(&batch, par);
                    let v_final = c.value(student.joint(), par);
                    for e in (0..rewards.len()).filter(|&e| ended[e]) {
                        rewards[e] += self.cfg.gamma * v_final[e];
                    }
                }
                step.rewards = rewards;
                step.dones = ended;
                self.pending.push(step);
            }
            out.episodes.episodes += stats.episodes;
            out.episodes.successes += stats.successes;
            out.episodes.sticky_successes += stats.sticky_successes;
            out.episodes.reward_sum += stats.reward_sum;
            out.episodes.env_steps += stats.env_steps;
        }
        let (mut sum, mut count) = (0.0f64, 0usize);
        let (mut vsum, mut vcount) = (0.0f64, 0usize);
        for _ in 0..self.cfg.epochs {
            let perm = permutation(self.buffer.len(), rng);
            for mb in perm.chunks(self.cfg.minibatch.max(1)) {
                let (batch, labels) = self.buffer.gather(mb);
                sum += vision_distill_step(student, &mut self.adam, &batch, &labels, par);
                count += 1;
                if let Some((c, adam)) = self.critic.as_mut() {
                    // The value term on the samples with a return, on the features of the action
                    // step's forward pass (detached: the head alone learns from it).
                    let rows: Vec<usize> = (0..mb.len())
                        .filter(|&r| self.buffer.returns[mb[r]].is_finite())
                        .collect();
                    if !rows.is_empty() {
                        let targets: Vec<f32> =
                            rows.iter().map(|&r| self.buffer.returns[mb[r]]).collect();
                        let coef = self.cfg.value_coef;
                        vsum += c.step(adam, student.joint(), &rows, &targets, coef, par);
                        vcount += 1;
                    }
                }
            }
        }
        out.loss = sum / count.max(1) as f64;
        out.value_loss = (vcount > 0).then(|| vsum / vcount as f64);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> VisionBatch {
        VisionBatch {
            robot: Tensor::zeros(1, 1),
            robot_points: Tensor::zeros(1, 1),
            object_points: Tensor::zeros(1, 1),
            scene_points: Tensor::zeros(1, 1),
        }
    }

    /// GAE over a closed window, by hand: γ = λ = 0.5, two envs, two steps, env 1's episode ending
    /// after the first; a buffer of 3 holds 4 samples, so the oldest (env 0's first) is overwritten
    /// and its return is not written into the slot that now holds another sample.
    #[test]
    fn a_closed_window_writes_hand_computed_returns_and_skips_overwritten_samples() {
        let cfg = VisionDaggerConfig {
            buffer: 3,
            gamma: 0.5,
            gae_lambda: 0.5,
            gae_horizon: 2,
            ..Default::default()
        };
        let mut d = VisionDagger::new(cfg, VisionConfig::default(), 2, None);
        let seqs: Vec<u64> = (0..4)
            .map(|_| d.buffer.push(sample(), [0.0; ACTION_DIM]))
            .collect();
        assert_eq!(seqs, [0, 1, 2, 3]);
        d.pending = vec![
            PendingStep {
                seqs: vec![0, 1],
                values: vec![1.0, 2.0],
                rewards: vec![0.5, 1.0],
                dones: vec![false, true],
            },
            PendingStep {
                seqs: vec![2, 3],
                values: vec![1.5, 0.5],
                rewards: vec![0.2, -1.0],
                dones: vec![false, false],
            },
        ];
        d.close_window(&[2.0, 3.0]).unwrap();
        assert!(d.pending.is_empty());
        // env 0: δ₁ = 0.2 + 0.5·2 − 1.5 = −0.3, R₁ = 1.2; env 1: δ₁ = −1 + 0.5·3 − 0.5 = 0,
        // R₁ = 0.5; δ₀ = 1 − 2 (done: no bootstrap), R₀ = 1. Slot 0 holds sample 3 (env 1, t 1).
        let want = [0.5f32, 1.0, 1.2];
        for (slot, w) in want.iter().enumerate() {
            let r = d.buffer.returns[slot];
            assert!((r - w).abs() < 1e-6, "slot {slot}: {r} against {w}");
        }
    }
}
