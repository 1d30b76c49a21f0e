//! The scripted grasp must lift ≥ 90% of box / cylinder / sphere training tasks: a
//! physics check that the hand, contacts and actuators can really hold an object.
use rand::{Rng, SeedableRng};
use unidex_sim::objects::{Category, LibraryConfig, ObjectLibrary, Split};
use unidex_sim::rollout::run_episode;
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::{EnvConfig, GraspEnv, Task, TaskObject};

mod common;

#[test]
fn scripted_grasp_lifts_at_least_90_percent_of_primitive_tasks() {
    // 40 random training objects per category with random drop rotations (seed fixed
    // before tuning); 36 tasks were too few to resolve the rate (±5%).
    let lib = ObjectLibrary::generate(&LibraryConfig::default()).unwrap();
    let mut env = GraspEnv::new(EnvConfig::default(), common::model());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
    let mut report = Vec::new();
    let (mut ok, mut n) = (0, 0);
    for cat in [Category::Box, Category::Cylinder, Category::Sphere] {
        let pool: Vec<_> = lib
            .split(Split::Train)
            .filter(|s| s.category == Some(cat))
            .collect();
        for _ in 0..40 {
            let spec = pool[rng.random_range(0..pool.len())];
            let object = TaskObject::from_spec(spec, None).unwrap();
            let task = Task::random(0, &mut rng);
            let out = run_episode(
                &mut env,
                task,
                &object,
                &mut ScriptedGrasp::default(),
                0,
                None,
            )
            .unwrap();
            n += 1;
            ok += out.success as usize;
            if !out.success {
                report.push(format!("{} (final z {:.3})", spec.name, out.final_object_z));
            }
        }
    }
    let rate = ok as f32 / n as f32;
    eprintln!("scripted grasp: {ok}/{n} lifted and held");
    assert!(
        rate >= 0.9,
        "scripted grasp lifted {ok}/{n}; failed: {report:?}"
    );
}
