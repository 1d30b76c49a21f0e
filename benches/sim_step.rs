//! Control steps per second of the grasping env: 1 env on 1 thread, and 64 envs
//! over all cores through `VecEnv`. The hand closes on a cube so contacts are active.
//! `cargo bench --bench sim_step`; the MuJoCo peer: `python3 benches/mujoco_peer.py`.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::ObjectShape;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::{EnvConfig, GraspEnv, Task, TaskObject, VecEnv};

fn action(t: usize) -> [f32; ACTION_DIM] {
    let mut a = [0.0f32; ACTION_DIM];
    a[2] = if t % 200 < 60 { -0.5 } else { 0.2 };
    for v in a[6..].iter_mut() {
        *v = if t % 200 < 60 { -1.0 } else { 0.6 };
    }
    a
}

fn setup() -> (EnvConfig, Arc<HandModel>, TaskObject) {
    let cfg = EnvConfig {
        hand_start: [-0.09, 0.0, 0.12],
        episode_length: usize::MAX,
        ..Default::default()
    };
    let model = Arc::new(HandModel::from_urdf_file(&asset_path(&cfg.hand_urdf)).unwrap());
    let obj = TaskObject::new(
        "cube",
        "box",
        ObjectShape::Cuboid {
            half_extents: [0.03; 3],
        },
        0.1,
        1.0,
    )
    .unwrap();
    (cfg, model, obj)
}

fn bench(c: &mut Criterion) {
    let (cfg, model, obj) = setup();
    let task = Task::new(0, [0.0, 0.0, 0.0, 1.0]);
    let mut g = c.benchmark_group("sim");
    g.throughput(Throughput::Elements(1));
    let mut env = GraspEnv::new(cfg.clone(), model.clone());
    env.reset(task, &obj);
    let mut t = 0;
    g.bench_function("control_step_1env_1thread", |b| {
        b.iter(|| {
            t += 1;
            if t % 200 == 0 {
                env.reset(task, &obj);
            }
            env.step(&action(t)).unwrap()
        })
    });
    let n = 64;
    let mut venv = VecEnv::new(n, &cfg, model);
    let objects = vec![obj];
    let tasks = vec![task; n];
    let mut obs = vec![0.0; n * OBS_DIM];
    venv.reset_all(&tasks, &objects, &mut obs).unwrap();
    let mut results = Vec::new();
    let mut t = 0;
    g.throughput(Throughput::Elements(n as u64));
    g.sample_size(20);
    g.bench_function("control_step_64env_all_cores", |b| {
        b.iter(|| {
            t += 1;
            if t % 200 == 0 {
                venv.reset_all(&tasks, &objects, &mut obs).unwrap();
            }
            let acts: Vec<f32> = (0..n).flat_map(|_| action(t)).collect();
            venv.step(&acts, &mut obs, &mut results).unwrap();
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
