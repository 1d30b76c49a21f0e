//! Prints what a trained policy does over one episode, every 10 control steps: wrist position, object
//! height, the summed fingertip distance to the object (eq. 6), the palm's tilt from palm-down
//! (degrees: the angle between the palm normal, the hand's −y axis, and world −z), the root force
//! commands, the mean finger action (−1 open … 1 closed, before the clip), and the reward terms.
//!
//! `cargo run --release -p unidex-trainer --example policy_trace -- RUN_DIR [task index] [lift step]`
//! (`TRACE_ALL=1` prints every step). The last line counts the steps whose clipped root command
//! flipped sign against the step before (by more than 1 on some root channel): the bang-bang
//! chatter of docs/results.md.
//!
//! With a lift step, from that control step on the root command is overridden to straight up
//! (a_z = 1, the other five root channels 0) while the fingers keep the policy's actions: does the
//! policy's grasp hold the object if the hand rises?
//!
//! A geometry-aware policy (`[geometry] enabled`) gets its task's `z` as in training, from the
//! run's frozen encoder (a pipeline stage's folder: the pipeline's geometry stage).

use std::sync::Arc;

use unidex_sim::hand::HandModel;
use unidex_sim::objects::Split;
use unidex_sim::observation::{layout, GEOMETRY_DIM};
use unidex_trainer::tasks::TaskSet;
use unidex_trainer::train::{encoder_file, load_encoder_file, load_hand, one_task_z};
use unidex_trainer::train::{RunDir, TrainConfig};

/// The geometry feature of task `k` when the policy reads one (`[geometry] enabled`): from the
/// run's frozen encoder, or, for a pipeline stage's folder, the pipeline's (two folders up).
fn task_z(
    cfg: &TrainConfig,
    run: &RunDir,
    model: Arc<HandModel>,
    set: &TaskSet,
    k: usize,
) -> Result<Option<[f32; GEOMETRY_DIM]>, Box<dyn std::error::Error>> {
    if !cfg.geometry.enabled {
        return Ok(None);
    }
    let own = encoder_file(cfg, run);
    let path = match run.root.parent().and_then(|p| p.parent()) {
        Some(pipeline) if !own.exists() => unidex_trainer::pipeline::encoder_path(pipeline),
        _ => own,
    };
    let mut ae = load_encoder_file(cfg, &path)?;
    let task = set.tasks[k];
    let object = &set.objects[task.object];
    Ok(Some(one_task_z(
        &mut ae,
        cfg,
        model,
        object,
        task,
        faer::Par::Seq,
    )?))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let run = RunDir::new(std::path::Path::new(
        args.get(1).ok_or("usage: policy_trace RUN_DIR [task]")?,
    ));
    let k: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let lift_from: Option<usize> = args.get(3).map(|s| s.parse()).transpose()?;
    let (cfg, mut ac, state) = run.load_policy()?;
    let model = load_hand(&cfg)?;
    let set = cfg.tasks.build(Split::Train, "run")?;
    let task = set.tasks[k % set.tasks.len()];
    let object = &set.objects[task.object];
    let z = task_z(&cfg, &run, model.clone(), &set, k % set.tasks.len())?;
    let mut env = unidex_sim::GraspEnv::new(cfg.env.clone(), model);
    let mut obs = env.reset(task, object);
    if let Some(z) = &z {
        // As the runner does at every reset: the task's geometry feature in every observation.
        env.set_geometry_feature(z);
        obs[layout::GEOMETRY].copy_from_slice(z);
    }
    println!(
        "iteration {} · {} · target z {:.3}",
        state.iteration,
        object.name,
        env.target().z
    );
    println!(" step  wrist_x  wrist_y  wrist_z  obj_z  Σtip_d  tilt   a_x   a_y   a_z  fingers  reach   lift   move   grip");
    let (mut flips, mut prev_root) = (0usize, None::<[f32; 6]>);
    for t in 0..cfg.env.episode_length {
        let mut a = ac.mean_action(&obs, faer::Par::Seq);
        let root: [f32; 6] = std::array::from_fn(|i| a[i].clamp(-1.0, 1.0));
        if let Some(p) = prev_root {
            flips += root.iter().zip(&p).any(|(x, y)| (x - y).abs() > 1.0) as usize;
        }
        prev_root = Some(root);
        if lift_from.is_some_and(|s| t >= s) {
            a[..6].copy_from_slice(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        }
        let (r, o) = env.step(&a)?;
        obs = o;
        if t % 10 == 0 || r.done || std::env::var("TRACE_ALL").is_ok() {
            let tips = env.fingertip_positions();
            let obj = rapier3d::math::Vector::new(
                obs[layout::OBJ_POS.start],
                obs[layout::OBJ_POS.start + 1],
                obs[layout::OBJ_POS.start + 2],
            );
            let d: f32 = tips.iter().map(|p| (*p - obj).length()).sum();
            let fingers = a[6..].iter().sum::<f32>() / 18.0;
            // Row-major R: the palm normal R·(0, −1, 0) against world −z is R[2][1].
            let r21 = obs[layout::ROOT_ROT.start + 7].clamp(-1.0, 1.0);
            let tilt = r21.acos().to_degrees();
            println!(
                "{t:5}  {:7.3}  {:7.3}  {:7.3}  {:5.3}  {d:6.3}  {tilt:4.0}  {:5.2} {:5.2} {:5.2}  {fingers:7.2}  {:5.2}  {:5.2}  {:5.2}  {:5.2}{}",
                obs[layout::ROOT_POS.start],
                obs[layout::ROOT_POS.start + 1],
                obs[layout::ROOT_POS.start + 2],
                obj.z,
                a[0],
                a[1],
                a[2],
                r.reward.reach,
                r.reward.lift,
                r.reward.moving,
                r.reward.grip,
                if r.success { "  success" } else { "" }
            );
        }
    }
    println!(
        "root command flips: {flips} of {} steps",
        cfg.env.episode_length - 1
    );
    Ok(())
}
