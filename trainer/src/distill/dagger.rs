//! DAgger-based distillation with a critic (UniDexGrasp++ sec. 4.3, eq. 1): the student acts, the
//! teacher (the specialist of each task's cluster) labels the visited states, and the student is
//! trained on `L = ‖μ_S(s) − μ_T(s)‖² + ‖V_S(s) − R‖²`, the action term plus a value term against
//! GAE returns, so the distilled generalist comes with a critic for the next PPO fine-tuning.

use faer::Par;

use crate::nn::{Adam, Layer, Parameters, Tensor};
use crate::ppo::ActorCritic;

/// The aggregated DAgger data: raw observations, teacher actions and returns, first-in first-out
/// with a fixed capacity (Table 5: 2,000).
#[derive(Clone, Debug)]
pub struct DaggerBuffer {
    /// Most samples kept.
    pub capacity: usize,
    pub(super) obs_dim: usize,
    pub(super) act_dim: usize,
    pub(super) obs: Vec<f32>,
    pub(super) actions: Vec<f32>,
    pub(super) returns: Vec<f32>,
    pub(super) next: usize,
    pub(super) len: usize,
}

impl DaggerBuffer {
    /// An empty buffer for `capacity` samples.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        DaggerBuffer {
            capacity,
            obs_dim,
            act_dim,
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * act_dim],
            returns: vec![0.0; capacity],
            next: 0,
            len: 0,
        }
    }

    /// Observation width of a sample.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width of a sample.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Samples stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Adds one labelled sample, replacing the oldest when full.
    pub fn push(&mut self, obs: &[f32], teacher_action: &[f32], ret: f32) {
        let i = self.next;
        self.obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(obs);
        self.actions[i * self.act_dim..(i + 1) * self.act_dim].copy_from_slice(teacher_action);
        self.returns[i] = ret;
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// The samples `idx` (slot indices below [`DaggerBuffer::len`]) as `([idx.len(), obs_dim]`
    /// observations, `[idx.len(), act_dim]` teacher actions).
    pub fn gather(&self, idx: &[usize]) -> (Tensor, Tensor) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let rows = |v: &[f32], w: usize| -> Vec<f32> {
            idx.iter()
                .flat_map(|&i| v[i * w..(i + 1) * w].iter().copied())
                .collect()
        };
        (
            Tensor::from_vec(idx.len(), od, rows(&self.obs, od)),
            Tensor::from_vec(idx.len(), ad, rows(&self.actions, ad)),
        )
    }
}

/// The two terms of eq. 1 on one minibatch (means over samples; the action term also over action
/// dimensions).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DistillLoss {
    /// `mean ‖μ_S − μ_T‖²`.
    pub action: f64,
    /// `mean (V_S − R)²`.
    pub value: f64,
}

/// One Adam step of the student on the samples `batch` of `buf` (raw observations, normalised with the
/// student's own normaliser); `value_coef` weighs the critic term. Returns the losses before the step.
pub fn distill_step(
    student: &mut ActorCritic,
    adam: &mut Adam,
    buf: &DaggerBuffer,
    batch: &[usize],
    value_coef: f32,
    par: Par,
) -> DistillLoss {
    let (od, ad, b) = (buf.obs_dim, buf.act_dim, batch.len());
    let raw: Vec<f32> = batch
        .iter()
        .flat_map(|&i| buf.obs[i * od..(i + 1) * od].iter().copied())
        .collect();
    let x = student.normalized(&raw);
    let mu = student.actor.forward(&x, par).clone();
    // The critic term in reward units, whatever the student's value normalisation
    // (`V = m + s · critic(x)`, so `∂/∂critic = s · ∂/∂V`).
    let (vm, vs) = student.value_affine();
    let v = student.critic.forward(&x, par).as_slice().to_vec();
    let mut dmu = Tensor::zeros(b, ad);
    let mut dv = Tensor::zeros(b, 1);
    let mut out = DistillLoss::default();
    let (sa, sv) = (2.0 / (b * ad) as f32, 2.0 / b as f32);
    for (r, &i) in batch.iter().enumerate() {
        for j in 0..ad {
            let d = mu.get(r, j) - buf.actions[i * ad + j];
            out.action += (d * d) as f64;
            dmu.row_mut(r)[j] = sa * d;
        }
        let e = if student.value_norm.is_some() {
            vm + vs * v[r] - buf.returns[i]
        } else {
            v[r] - buf.returns[i]
        };
        out.value += (e * e) as f64;
        dv.row_mut(r)[0] = value_coef * sv * e * vs;
    }
    out.action /= (b * ad) as f64;
    out.value /= b as f64;
    student.zero_grad();
    student.actor.backward_params(&dmu, par);
    student.critic.backward_params(&dv, par);
    adam.step(student);
    out
}

/// `epochs` passes of [`distill_step`] over all of `data`, in minibatches of `minibatch` samples
/// shuffled by `rng` each pass. Returns the mean losses of the last pass.
#[allow(clippy::too_many_arguments)]
pub fn distill_epochs(
    student: &mut ActorCritic,
    adam: &mut Adam,
    data: &DaggerBuffer,
    epochs: usize,
    minibatch: usize,
    value_coef: f32,
    rng: &mut rand_chacha::ChaCha8Rng,
    par: Par,
) -> DistillLoss {
    let mut last = DistillLoss::default();
    for _ in 0..epochs {
        let (mut a, mut v, mut k) = (0.0, 0.0, 0usize);
        for batch in crate::ppo::permutation(data.len(), rng).chunks(minibatch.max(1)) {
            let l = distill_step(student, adam, data, batch, value_coef, par);
            (a, v, k) = (a + l.action, v + l.value, k + 1);
        }
        last = DistillLoss {
            action: a / k.max(1) as f64,
            value: v / k.max(1) as f64,
        };
    }
    last
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::normal;
    use crate::ppo::{permutation, PpoConfig};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A fixed random teacher labels states; the student's action and value losses both fall by an
    /// order of magnitude.
    #[test]
    fn dagger_and_critic_losses_fall_on_a_fixed_teacher() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (od, ad) = (10, 4);
        let cfg = PpoConfig {
            hidden: vec![32, 32],
            ..Default::default()
        };
        let mut teacher = ActorCritic::new(od, ad, &cfg, &mut rng);
        // A teacher whose actions are not tiny: scale its output layer up.
        let last = teacher.actor.layers.len() - 1;
        for w in teacher.actor.layers[last].weight.value.as_mut_slice() {
            *w *= 60.0;
        }
        let mut student = ActorCritic::new(od, ad, &cfg, &mut rng);
        let mut buf = DaggerBuffer::new(2000, od, ad);
        for _ in 0..2500 {
            let s: Vec<f32> = (0..od).map(|_| normal(&mut rng) as f32).collect();
            let a = teacher.mean(&teacher.normalized(&s), Par::Seq);
            let ret = s[0] - 0.5 * s[1] * s[2]; // a return to regress
            buf.push(&s, a.as_slice(), ret);
        }
        assert_eq!(buf.len(), 2000);
        let mut adam = Adam::new(1e-3);
        let all: Vec<usize> = (0..buf.len()).collect();
        let first = distill_step(&mut student, &mut adam.clone(), &buf, &all, 1.0, Par::Seq);
        for _ in 0..60 {
            for mb in permutation(buf.len(), &mut rng).chunks(250) {
                distill_step(&mut student, &mut adam, &buf, mb, 1.0, Par::Seq);
            }
        }
        let last = distill_step(&mut student, &mut adam.clone(), &buf, &all, 1.0, Par::Seq);
        println!("{first:?} → {last:?}");
        assert!(last.action < 0.1 * first.action, "{first:?} → {last:?}");
        assert!(last.value < 0.2 * first.value, "{first:?} → {last:?}");
    }

    /// A student with value normalisation is distilled towards the returns in reward units: the
    /// critic term is the squared error of `value()` (m + s · critic), not of the raw output.
    #[test]
    fn critic_term_is_in_reward_units_with_value_normalisation() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (od, ad) = (3, 2);
        let cfg = PpoConfig {
            hidden: vec![8],
            normalize_value: true,
            ..Default::default()
        };
        let mut student = ActorCritic::new(od, ad, &cfg, &mut rng);
        student
            .value_norm
            .as_mut()
            .unwrap()
            .update(&[40.0, 60.0, 55.0]);
        let mut buf = DaggerBuffer::new(4, od, ad);
        for k in 0..4 {
            let s: Vec<f32> = (0..od).map(|j| (k * od + j) as f32 * 0.2).collect();
            buf.push(&s, &[0.0, 0.0], 50.0 + k as f32);
        }
        let batch: Vec<usize> = (0..4).collect();
        let x = student.normalized(&buf.obs);
        let v = student.value(&x, Par::Seq);
        let expect = v
            .iter()
            .zip(&buf.returns)
            .map(|(v, r)| ((v - r) as f64).powi(2))
            .sum::<f64>()
            / 4.0;
        let got = distill_step(
            &mut student,
            &mut Adam::new(0.0),
            &buf,
            &batch,
            1.0,
            Par::Seq,
        );
        assert!(
            (got.value - expect).abs() < 1e-3 * expect,
            "{} vs {expect}",
            got.value
        );
    }

    #[test]
    fn buffer_keeps_the_newest_samples() {
        let mut b = DaggerBuffer::new(3, 1, 1);
        for k in 0..5 {
            b.push(&[k as f32], &[k as f32], k as f32);
        }
        assert_eq!(b.len(), 3);
        let mut kept = b.returns.clone();
        kept.sort_by(f32::total_cmp);
        assert_eq!(kept, vec![2.0, 3.0, 4.0]);
    }
}
