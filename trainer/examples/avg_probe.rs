//! throwaway: uniform average of the actor weights of the last K kept checkpoints (normaliser of
//! the newest), mean-action eval on the train split. avg_probe RUN K [end_iteration]
use unidex_sim::objects::Split;
use unidex_trainer::nn::Parameters;
use unidex_trainer::runner::{EnvRunner, MeanAction};
use unidex_trainer::tasks::EVAL_SPLITS;
use unidex_trainer::train::{fresh_model, load_hand, with_threads, RunDir};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let run = RunDir::new(std::path::Path::new(&args[1]));
    let k: usize = args[2].parse()?;
    let cfg = run.load_config()?;
    let mut its = run.checkpoint_iterations()?;
    if let Some(e) = args.get(3) {
        let e: usize = e.parse()?;
        its.retain(|&i| i <= e);
    }
    let sel = &its[its.len() - k..];
    let (mut avg, _) = fresh_model(&cfg);
    RunDir::load_from(&run.checkpoint_path(*sel.last().unwrap()), &mut avg, None)?;
    let mut sums: Vec<Vec<f64>> = Vec::new();
    for &i in sel {
        let (mut ac, _) = fresh_model(&cfg);
        RunDir::load_from(&run.checkpoint_path(i), &mut ac, None)?;
        let mut j = 0;
        ac.actor.visit_params("", &mut |_, p| {
            if sums.len() <= j {
                sums.push(vec![0.0; p.value.as_slice().len()]);
            }
            for (s, v) in sums[j].iter_mut().zip(p.value.as_slice()) {
                *s += *v as f64;
            }
            j += 1;
        });
    }
    let mut j = 0;
    avg.actor.visit_params_mut("", &mut |_, p| {
        for (v, s) in p.value.as_mut_slice().iter_mut().zip(&sums[j]) {
            *v = (*s / k as f64) as f32;
        }
        j += 1;
    });
    let model = load_hand(&cfg)?;
    let train = cfg.tasks.build(Split::Train, "run")?;
    let eval = cfg.tasks.eval_set(EVAL_SPLITS[0], &train, "run")?;
    let s = with_threads(cfg.threads, |par| {
        let mut r = EnvRunner::new(
            cfg.ppo.num_envs.min(eval.tasks.len()),
            &cfg.env,
            model.clone(),
        );
        r.evaluate_tasks(&mut MeanAction { ac: &mut avg, par }, &eval)
            .map(|(st, _)| st.successes)
    })??;
    println!("avg of {:?}: eval {s}/{}", sel, eval.tasks.len());
    Ok(())
}
