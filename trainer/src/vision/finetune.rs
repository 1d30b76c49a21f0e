//! PPO fine-tuning of the vision student with its backbone frozen (UniDexGrasp++ appendix B.2: the
//! vision specialists of vision GiGSL fine-tune the policy with the point-cloud backbone fixed).
//!
//! With the backbone and the R_t normaliser frozen, the student's joint input
//! `[f(P_t, R̂_t), R̂_t]` is a fixed function of the state, so the policy MLP and the critic head
//! (eq. 1's, from the distillation) are an ordinary actor-critic on that input: the project's PPO
//! rollout ([`EnvRunner::collect_with`], the input from the rendered clouds) and update
//! ([`ppo_update`]) train them unchanged. The Gaussian policy needs a σ the deterministic student
//! does not have: `ppo.init_std` (one learned log σ per action, as every PPO policy here).

use faer::Par;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::observation::ACTION_DIM;
use unidex_sim::vision::{PointCloud, VisionConfig};

use super::critic::VisionCritic;
use super::input::VisionInput;
use super::student::VisionActor;
use crate::nn::{Adam, Param, Tensor};
use crate::ppo::{ppo_update, ActorCritic, PpoConfig, RolloutBuffer, RunningNorm};
use crate::runner::EnvRunner;
use crate::tasks::TaskSet;
use crate::Result;

/// The fine-tuning's settings (`[finetune]` of a vision config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionFinetuneConfig {
    /// PPO iterations; 0 (the default) fine-tunes nothing.
    pub iterations: usize,
    /// Of those, the first iterations train the critic head alone (the actor and σ are put back
    /// after each update): a warm-up of the critic on the fine-tuning's own rollouts before the
    /// policy gradient reads its advantages. Default 25.
    pub critic_warmup: usize,
    /// PPO's settings (every `[ppo]` field; `hidden` is not read: the networks are the
    /// student's). Default: Table 5 with 64 envs, `init_std` 0.15 (a fine-tuning explores around a
    /// policy that already acts) and a fixed learning rate of 1e-5 (`desired_kl = 0`): measured on
    /// the quick teacher's student (docs/results.md), Table 5's KL-adaptive rate from 3e-4 took a
    /// first step of KL 1.1 and the mean-action success from 23% to 5%; the fixed 1e-5 with the
    /// critic warm-up took it to 43% with σ 0.15, 31-36% with σ 0.3 and 0% with σ 0.5.
    pub ppo: PpoConfig,
}

impl Default for VisionFinetuneConfig {
    fn default() -> Self {
        VisionFinetuneConfig {
            iterations: 0,
            critic_warmup: 25,
            ppo: PpoConfig {
                init_std: 0.15,
                num_envs: 64,
                learning_rate: 1e-5,
                lr_max: 1e-5,
                desired_kl: 0.0,
                ..PpoConfig::default()
            },
        }
    }
}

/// Fine-tunes `student`'s policy MLP and `critic` by `cfg.iterations` PPO iterations on `set` with
/// the backbone and the R_t normaliser frozen (their weights untouched). Returns one metrics line
/// per iteration.
#[allow(clippy::too_many_arguments)]
pub fn finetune_vision(
    student: &mut VisionActor,
    critic: &mut VisionCritic,
    cfg: &VisionFinetuneConfig,
    runner: &mut EnvRunner,
    set: &TaskSet,
    render: &VisionConfig,
    rng: &mut ChaCha8Rng,
    par: Par,
    progress: &mut dyn crate::train::Progress,
) -> Result<Vec<serde_json::Value>> {
    let p = &cfg.ppo;
    let width = student.policy.inputs();
    let mut ac = ActorCritic {
        actor: student.policy.clone(),
        critic: critic.mlp.clone(),
        log_std: Param::new(Tensor::from_vec(
            1,
            ACTION_DIM,
            vec![p.init_std.ln(); ACTION_DIM],
        )),
        // Not read: the input comes from the frozen backbone (`collect_with`).
        norm: RunningNorm::new(width, f32::MAX),
        value_norm: p.normalize_value.then(|| RunningNorm::new(1, f32::MAX)),
    };
    let mut adam = Adam::new(p.learning_rate);
    let mut buf = RolloutBuffer::new(p.rollout_steps, runner.len(), width, ACTION_DIM);
    let mut frozen = student.clone();
    let mut clouds: Vec<PointCloud> = Vec::new();
    let mut features = |envs: &unidex_sim::VecEnv, obs: &[f32]| -> Result<Tensor> {
        envs.point_clouds(render, &mut clouds);
        let batch = frozen.batch(&VisionInput::from_observations(obs, clouds.iter().cloned()));
        Ok(frozen.joint_input(&batch, par).clone())
    };
    let mut lines = Vec::with_capacity(cfg.iterations);
    let mut env_steps = 0usize;
    for it in 0..cfg.iterations {
        let st = runner.collect_with(&mut ac, set, &mut buf, rng, p, par, Some(&mut features))?;
        let warming = it < cfg.critic_warmup;
        let kept = warming.then(|| (ac.actor.clone(), ac.log_std.clone()));
        let up = ppo_update(&mut ac, &mut adam, &mut buf, p, rng, par)?;
        if let Some((actor, log_std)) = kept {
            (ac.actor, ac.log_std) = (actor, log_std);
        }
        env_steps += st.env_steps;
        lines.push(serde_json::json!({
            "iteration": it + 1,
            "env_steps": env_steps,
            "episodes": st.episodes,
            "success_rate": (st.episodes > 0).then(|| st.success_rate()),
            "sticky_success_rate": (st.episodes > 0).then(|| st.sticky_success_rate()),
            "mean_reward": (st.episodes > 0).then(|| st.mean_reward()),
            "policy_loss": up.policy_loss,
            "value_loss": up.value_loss,
            "kl": up.kl,
            "learning_rate": up.learning_rate,
            "mean_std": up.mean_std,
        }));
        if (it + 1) % 10 == 0 || it + 1 == cfg.iterations {
            // Episodes end every episode_length / rollout_steps iterations; between, none.
            let success = if st.episodes > 0 {
                format!("{:.3} of {} episodes", st.success_rate(), st.episodes)
            } else {
                "- (no episode ended)".into()
            };
            progress.message(&format!(
                "fine-tuning {} / {} · training success {success}",
                it + 1,
                cfg.iterations
            ));
        }
    }
    student.policy = ac.actor;
    critic.mlp = ac.critic;
    Ok(lines)
}
