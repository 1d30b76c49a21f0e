//! Time per env-frame of the vision observation: five cameras rendered by ray
//! casting, fused, segmented and down-sampled to 1,024 points by FPS, with the
//! hand closed around a 6 cm cube (a scripted grasp runs first).
//!
//! `cargo bench -p unidex-sim --bench point_cloud` (one thread: a frame never uses more).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::ObjectShape;
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::task::{Task, TaskObject};
use unidex_sim::vision::{fuse_scene, FpsScratch, PointCloud};
use unidex_sim::{CameraRig, EnvConfig, GraspEnv, VisionConfig, VisionScratch};

/// An env whose hand has closed around a 6 cm cube.
fn grasped_env() -> GraspEnv {
    let cfg = EnvConfig::default();
    let model = Arc::new(HandModel::from_urdf_file(&asset_path(&cfg.hand_urdf)).unwrap());
    let cube = TaskObject::new(
        "cube",
        "box",
        ObjectShape::Cuboid {
            half_extents: [0.03; 3],
        },
        0.1,
        1.0,
    )
    .unwrap();
    let mut env = GraspEnv::new(cfg, model);
    let task = Task::new(0, [0.0, 0.0, 0.0, 1.0]);
    let mut obs = env.reset(task, &cube);
    let mut policy = ScriptedGrasp::default();
    policy.reset(&env);
    for t in 0..policy.approach_steps + policy.descend_steps + policy.close_steps {
        let a = policy.act(&env, &obs, t);
        obs = env.step(&a).unwrap().1;
    }
    env
}

fn point_cloud(c: &mut Criterion) {
    let env = grasped_env();
    let world = env.world().unwrap();
    let mut scratch = VisionScratch::default();
    for res in [32, 40, 48, 64] {
        let cfg = VisionConfig {
            rig: CameraRig::default().with_resolution(res, res),
            ..Default::default()
        };
        let n = fuse_scene(world, &cfg, 0, &mut scratch).len();
        eprintln!("{res}x{res} cameras: {n} hand + object points after cropping");
        c.bench_function(&format!("env_frame_5x{res}x{res}_fps1024"), |b| {
            b.iter(|| black_box(env.point_cloud(&cfg, &mut scratch)))
        });
    }
    let cfg = VisionConfig::default();
    c.bench_function("render_fuse_only_default", |b| {
        b.iter(|| black_box(fuse_scene(world, &cfg, 0, &mut scratch).len()))
    });
    fuse_scene(world, &cfg, 0, &mut scratch);
    let fused = scratch.fused().clone();
    let (mut fps, mut picks) = (FpsScratch::default(), Vec::new());
    c.bench_function("fps_only_default", |b| {
        b.iter(|| {
            black_box(PointCloud::from_fused(
                &fused, 1024, 0, &mut fps, &mut picks,
            ))
        })
    });
}

criterion_group!(benches, point_cloud);
criterion_main!(benches);
