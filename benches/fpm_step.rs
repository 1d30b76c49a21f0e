//! Control steps per second of the UniDexFPM arm + hand env (issue 15): 1 env on 1 thread, the
//! arm descending on a cube with the DLS wrist action while the fingers close and open, so the IK,
//! the servoed arm, the kinematic palm and the finger contacts all run (4 physics steps of 120 Hz
//! per 30 Hz control step). `cargo bench --bench fpm_step`.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use unidex_sim::arm::ArmModel;
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::ObjectShape;
use unidex_sim::tasks::fpm::{FpmEnv, FpmEnvConfig, FpmPose, FPM_ACTION_DIM};
use unidex_sim::TaskObject;

fn action(t: usize) -> [f32; FPM_ACTION_DIM] {
    let mut a = [0.0f32; FPM_ACTION_DIM];
    let phase = t % 100;
    a[2] = if phase < 40 { -0.2 } else { 0.1 };
    a[5] = if phase < 50 { 0.2 } else { -0.2 };
    for v in a[8..].iter_mut() {
        *v = if phase < 60 { 0.3 } else { -0.5 };
    }
    a
}

fn bench(c: &mut Criterion) {
    let cfg = FpmEnvConfig {
        episode_length: usize::MAX,
        object_region: [0.0, 0.0],
        random_orientation: 0.0,
        ..Default::default()
    };
    let hand = Arc::new(HandModel::from_urdf_file(&asset_path(&cfg.hand_urdf)).unwrap());
    let arm = Arc::new(ArmModel::from_urdf_file(&asset_path(&cfg.arm_urdf)).unwrap());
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
    let goal = FpmPose {
        position: [0.0, -0.05, 0.08],
        rotation: [0.0, 0.0, 0.0, 1.0],
        joints: [0.5; 18],
    };
    let mut env = FpmEnv::new(cfg, hand, arm).unwrap();
    env.reset(&obj, goal, 1);
    let mut g = c.benchmark_group("fpm");
    g.throughput(Throughput::Elements(1));
    let mut t = 0;
    g.bench_function("control_step_1env_1thread", |b| {
        b.iter(|| {
            t += 1;
            if t % 100 == 0 {
                env.reset(&obj, goal, 1);
            }
            env.step(&action(t)).unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
