//! A probe of the vision fine-tuning's settings on a finished vision run, without re-running its
//! distillation: loads `RUN/student.safetensors` (VG_1), its normaliser and critic, fine-tunes it
//! by PPO with the backbone frozen on the teacher's training tasks with the `[finetune]` settings
//! of `FINETUNE_TOML` (the section's fields at the top level), and prints the training success per
//! episode batch and the mean-action success on the training split's evaluation episodes.
//!
//!   cargo run --release -p unidex-trainer --example vision_finetune -- RUN FINETUNE_TOML [SEED]

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::objects::Split;
use unidex_trainer::nn::load_checkpoint;
use unidex_trainer::runner::EnvRunner;
use unidex_trainer::train::{load_hand, with_threads, Progress, RunDir};
use unidex_trainer::vision::{
    finetune_vision, student_actions, VisionActor, VisionCritic, VisionFinetuneConfig,
    VisionRunConfig,
};

struct Quiet;
impl Progress for Quiet {}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: vision_finetune RUN FINETUNE_TOML [SEED]";
    let run = Path::new(args.get(1).ok_or(usage)?);
    let ft: VisionFinetuneConfig =
        toml::from_str(&std::fs::read_to_string(args.get(2).ok_or(usage)?)?)?;
    let seed: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let cfg = VisionRunConfig::from_toml_file(&run.join("config.toml"))?;
    let tdir = RunDir::new(&cfg.teacher_dir(run)).load_teacher()?;
    let tcfg = tdir.cfg.clone();
    let model = load_hand(&tcfg)?;
    let source = run.display().to_string();
    let train = tcfg.tasks.build(Split::Train, &source)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut student = VisionActor::new(&cfg.student, &mut rng)?;
    load_checkpoint(&run.join("student.safetensors"), &mut student, None)?;
    student.norm = serde_json::from_slice(&std::fs::read(run.join("student_norm.json"))?)?;
    let mut critic = VisionCritic::new(
        cfg.student.backbone.feature_dim,
        &cfg.student.critic_hidden,
        0,
    );
    load_checkpoint(&run.join("critic.safetensors"), &mut critic, None)?;
    let threads = cfg.threads;
    with_threads(
        threads,
        move |par| -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
            let mut r = EnvRunner::new(ft.ppo.num_envs, &tcfg.env, model.clone());
            let lines = finetune_vision(
                &mut student,
                &mut critic,
                &ft,
                &mut r,
                &train,
                &cfg.render,
                &mut rng,
                par,
                &mut Quiet,
            )
            .map_err(|e| e.to_string())?;
            for l in lines
                .iter()
                .filter(|l| l["episodes"].as_u64().unwrap_or(0) > 0)
            {
                println!(
                "it {:>4} · success {:.3} · sticky {:.3} · lr {:.1e} · kl {:.4} · value loss {:.2}",
                l["iteration"], l["success_rate"].as_f64().unwrap_or(0.0),
                l["sticky_success_rate"].as_f64().unwrap_or(0.0),
                l["learning_rate"].as_f64().unwrap_or(0.0), l["kl"].as_f64().unwrap_or(0.0),
                l["value_loss"].as_f64().unwrap_or(0.0)
            );
            }
            let set = tcfg
                .tasks
                .eval_set(Split::Train, &train, &source)
                .map_err(|e| e.to_string())?;
            let mut r = EnvRunner::new(tcfg.eval_envs().min(set.tasks.len()), &tcfg.env, model);
            let st = r
                .evaluate_with(&set, &mut |envs, obs, _, actions| {
                    student_actions(&mut student, &cfg.render, envs, obs, actions, par);
                    Ok(())
                })
                .map_err(|e| e.to_string())?;
            println!(
                "mean action, training split: {} / {} ({:.1}%)",
                st.successes,
                st.episodes,
                100.0 * st.success_rate()
            );
            Ok(())
        },
    )?
    .map_err(|e| e as Box<dyn std::error::Error>)?;
    Ok(())
}
