//! One DAgger iteration in the envs (UniDexGrasp++ sec. 4.3): the student acts, each visited state
//! is labelled by the teacher of its task (the specialist of the task's cluster), the student's
//! returns come from GAE over its own rollout, and the student takes distillation steps (eq. 1).

use faer::Par;
use rand_chacha::ChaCha8Rng;

use super::{distill_epochs, DaggerBuffer, DistillLabels, DistillLoss};
use crate::nn::Adam;
use crate::ppo::{ActorCritic, PpoConfig, RolloutBuffer};
use crate::runner::{EnvRunner, EpisodeStats};
use crate::tasks::TaskSet;
use crate::Result;

/// Rolls `student` for `buf.steps` steps in `runner` (its Gaussian, as in PPO's collection), labels
/// every sample with `teachers[teacher_of(task)]`'s mean action (as `labels` says), adds `(raw observation, teacher
/// action, GAE return)` to `data`, and runs `epochs` passes of minibatch distillation steps over
/// `data`. Returns the rollout's episode counts and the mean losses of the last pass.
#[allow(clippy::too_many_arguments)]
pub fn dagger_iteration(
    runner: &mut EnvRunner,
    student: &mut ActorCritic,
    teachers: &mut [ActorCritic],
    teacher_of: &dyn Fn(usize) -> usize,
    set: &TaskSet,
    buf: &mut RolloutBuffer,
    data: &mut DaggerBuffer,
    adam: &mut Adam,
    cfg: &PpoConfig,
    epochs: usize,
    labels: DistillLabels,
    rng: &mut ChaCha8Rng,
    par: Par,
) -> Result<(EpisodeStats, DistillLoss)> {
    let stats = runner.collect(student, set, buf, rng, cfg, par)?;
    let n = buf.len();
    buf.compute_returns(cfg.gamma, cfg.gae_lambda)?;
    let (od, ad) = (buf.obs_dim, buf.act_dim);
    let mut label = vec![0.0; ad];
    for i in 0..n {
        let raw = &buf.raw_obs[i * od..(i + 1) * od];
        let teacher = &mut teachers[teacher_of(buf.task_ids[i])];
        let a = teacher.mean(&teacher.normalized(raw), par);
        labels.label_into(&a.as_slice()[..ad], &mut label);
        data.push(raw, &label, buf.returns[i]);
    }
    let mb = (data.len() / cfg.minibatches.max(1)).max(1);
    let last = distill_epochs(student, adam, data, epochs, mb, cfg.value_coef, rng, par);
    Ok((stats, last))
}
