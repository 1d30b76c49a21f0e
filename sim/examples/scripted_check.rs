//! Success rate of the scripted grasp on primitive objects with random drop rotations.
use rand::{Rng, SeedableRng};
use std::sync::Arc;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::ObjectShape;
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::task::{Task, TaskObject};
use unidex_sim::{EnvConfig, GraspEnv};

fn main() {
    let cfg = EnvConfig::default();
    let model = Arc::new(
        HandModel::from_urdf_file(&unidex_sim::config::asset_path(&cfg.hand_urdf)).unwrap(),
    );
    let mut env = GraspEnv::new(cfg, model);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let t0 = std::time::Instant::now();
    let mut steps = 0;
    for kind in ["box", "cylinder", "sphere"] {
        let mut ok = 0;
        for i in 0..n {
            let s: f32 = rng.random_range(0.025..0.04);
            let shape = match kind {
                "box" => ObjectShape::Cuboid {
                    half_extents: [
                        s,
                        rng.random_range(0.025..0.045),
                        rng.random_range(0.025..0.04),
                    ],
                },
                "cylinder" => ObjectShape::Cylinder {
                    half_height: rng.random_range(0.03..0.06),
                    radius: s,
                },
                _ => ObjectShape::Ball { radius: s },
            };
            let obj = TaskObject::new(&format!("{kind}{i}"), kind, shape, 0.1, 1.0).unwrap();
            let task = Task::random(0, &mut rng);
            let mut obs = env.reset(task, &obj);
            let mut pol = ScriptedGrasp::default();
            pol.reset(&env);
            let mut success = false;
            for t in 0..200 {
                let a = pol.act(&env, &obs, t);
                let (r, o) = env.step(&a).unwrap();
                obs = o;
                steps += 1;
                success = r.success;
            }
            ok += success as usize;
            if std::env::args().any(|a| a == "-v") {
                println!(
                    "{kind}{i} s={s:.3} success={success} obj z={:.3} target={:.3}",
                    obs[193],
                    env.target().z
                );
            }
        }
        println!("{kind}: {ok}/{n}");
    }
    println!(
        "{:.0} control steps/s",
        steps as f64 / t0.elapsed().as_secs_f64()
    );
}
