//! The five-camera scene point cloud: geometry of known scenes, labels, FPS size,
//! spread and determinism, padding, noise and the MCAP point-cloud channel.
mod common;

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::ColliderBuilder;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::task::Task;
use unidex_sim::vision::{fuse_scene, FpsScratch, NoiseConfig, PointsSoa};
use unidex_sim::world::{palm_down_pose, GraspWorld, PhysicsConfig};
use unidex_sim::{
    render_point_cloud, CameraRig, EnvConfig, GraspEnv, PointCloud, PointLabel, VecEnv,
    VisionConfig, VisionScratch,
};

/// Object `object` dropped upright.
fn upright(object: usize) -> Task {
    Task::new(object, [0.0, 0.0, 0.0, 1.0])
}

const HALF: [f32; 3] = [0.04, 0.03, 0.02];

fn box_pose() -> Pose {
    Pose::from_parts(Vector::new(0.0, 0.02, 0.02), Rotation::from_rotation_z(0.3))
}

/// A world with a box of half extents [`HALF`] resting on the table at
/// [`box_pose`] and the hand 3 m away, out of every camera's view.
fn box_world() -> GraspWorld {
    let model = common::model();
    let q = vec![0.0; model.joints.len()];
    GraspWorld::new(
        &PhysicsConfig::default(),
        &model,
        palm_down_pose(Vector::new(3.0, 3.0, 3.0)),
        &q,
        vec![ColliderBuilder::cuboid(HALF[0], HALF[1], HALF[2])],
        box_pose(),
    )
}

/// Signed distance of a box-frame point to the box surface (m).
fn box_sdf(l: Vector) -> f32 {
    let q = l.abs() - Vector::from(HALF);
    q.max(Vector::ZERO).length() + q.max_element().min(0.0)
}

#[test]
fn box_points_lie_on_its_surface_and_cover_every_face_not_on_the_table() {
    let world = box_world();
    let mut scratch = VisionScratch::default();
    // Finer than the default so that every face gets many pixels.
    let cfg = VisionConfig {
        rig: CameraRig::default().with_resolution(64, 64),
        ..Default::default()
    };
    let fused = fuse_scene(&world, &cfg, 0, &mut scratch);
    assert!(fused.len() > 500, "only {} points", fused.len());
    assert!(fused.labels.iter().all(|&l| l == PointLabel::Object));
    let inv = box_pose().inverse();
    // Points per face: ±x, ±y, ±z of the box frame.
    let mut faces = [0usize; 6];
    for i in 0..fused.len() {
        let l = inv * Vector::from(fused.points.get(i));
        let d = box_sdf(l);
        assert!(d.abs() <= 1e-3, "point {l:?} is {d} m off the surface");
        for axis in 0..3 {
            if (l[axis].abs() - HALF[axis]).abs() <= 1e-3 {
                faces[2 * axis + (l[axis] < 0.0) as usize] += 1;
            }
        }
    }
    // Every face but the bottom (-z, on the table) is seen.
    for (f, &n) in faces.iter().enumerate().take(5) {
        assert!(n >= 20, "face {f} has only {n} points: {faces:?}");
    }
    assert_eq!(faces[5], 0, "the bottom face is hidden by the table");
}

#[test]
fn table_and_out_of_workspace_points_are_cropped() {
    // A world whose object is far outside the workspace: nothing is left.
    let model = common::model();
    let q = vec![0.0; model.joints.len()];
    let world = GraspWorld::new(
        &PhysicsConfig::default(),
        &model,
        palm_down_pose(Vector::new(3.0, 3.0, 3.0)),
        &q,
        vec![ColliderBuilder::cuboid(0.03, 0.03, 0.03)],
        Pose::from_translation(Vector::new(0.0, 0.55, 0.03)),
    );
    let mut scratch = VisionScratch::default();
    let cloud = render_point_cloud(&world, &VisionConfig::default(), 0, &mut scratch);
    assert_eq!(scratch.fused().len(), 0);
    assert!(cloud.is_empty() && cloud.valid == 0);
    assert_eq!(cloud.len(), 1024);
    assert!(cloud.points.iter().all(|p| *p == [0.0; 3]));
}

/// An env after a scripted grasp has closed the hand around a 6 cm cube.
fn grasped_env() -> GraspEnv {
    let mut env = GraspEnv::new(EnvConfig::default(), common::model());
    let cube = common::cube(0.03);
    let mut obs = env.reset(upright(0), &cube);
    let mut policy = ScriptedGrasp::default();
    policy.reset(&env);
    let closed = policy.approach_steps + policy.descend_steps + policy.close_steps;
    for t in 0..closed {
        let a: [f32; ACTION_DIM] = policy.act(&env, &obs, t);
        obs = env.step(&a).unwrap().1;
    }
    env
}

#[test]
fn labels_name_the_collider_each_point_lies_on() {
    let env = grasped_env();
    let w = env.world().unwrap();
    let mut scratch = VisionScratch::default();
    let fused = fuse_scene(w, &VisionConfig::default(), 0, &mut scratch);
    let dist = |handles: &mut dyn Iterator<Item = &rapier3d::prelude::ColliderHandle>,
                p: Vector| {
        handles
            .map(|&h| {
                let c = &w.physics.colliders[h];
                c.shape().distance_to_point(c.position(), p, true)
            })
            .fold(f32::INFINITY, f32::min)
    };
    let (mut hand, mut object) = (0, 0);
    for (i, label) in fused.labels.iter().enumerate() {
        let p = Vector::from(fused.points.get(i));
        match label {
            PointLabel::Hand => {
                hand += 1;
                let d = dist(&mut w.hand.colliders.iter().flatten(), p);
                assert!(d <= 1e-3, "hand point {p:?} is {d} m from the hand");
            }
            PointLabel::Object => {
                object += 1;
                let d = dist(&mut w.object_colliders.iter(), p);
                assert!(d <= 1e-3, "object point {p:?} is {d} m from the object");
            }
        }
    }
    assert!(hand > 100 && object > 30, "hand {hand}, object {object}");
}

#[test]
fn default_rig_sees_at_least_1024_points_of_a_closed_hand_and_a_6cm_cube() {
    let env = grasped_env();
    let mut scratch = VisionScratch::default();
    let cfg = VisionConfig::default();
    let n = fuse_scene(env.world().unwrap(), &cfg, 0, &mut scratch).len();
    assert!(n >= 1024, "only {n} hand + object points");
    let cloud = env.point_cloud(&cfg, &mut scratch);
    assert_eq!((cloud.len(), cloud.valid), (1024, 1024));
    assert!(!cloud.is_padded());
}

#[test]
fn point_clouds_are_identical_twice_and_across_thread_counts() {
    let cfg = EnvConfig::default();
    let mut venv = VecEnv::new(2, &cfg, common::model());
    let objects = vec![common::cube(0.03), common::cube(0.025)];
    let tasks = [upright(0), upright(1)];
    let mut obs = vec![0.0; 2 * OBS_DIM];
    venv.reset_all(&tasks, &objects, &mut obs).unwrap();
    // Bring the hands down over the cubes so hand and object are both in view.
    let mut results = Vec::new();
    let mut a = [0.0f32; 2 * ACTION_DIM];
    a[2] = -0.3;
    a[ACTION_DIM + 2] = -0.3;
    for _ in 0..20 {
        venv.step(&a, &mut obs, &mut results).unwrap();
    }
    let vision = VisionConfig {
        noise: NoiseConfig {
            depth_sigma: 0.001,
            dropout: 0.05,
            seed: 9,
        },
        ..Default::default()
    };
    let hashes = |threads: usize| -> Vec<[u8; 32]> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut out = Vec::new();
        pool.install(|| venv.point_clouds(&vision, &mut out));
        assert!(out.iter().all(|c| c.len() == 1024));
        out.iter().map(PointCloud::content_hash).collect()
    };
    let one = hashes(1);
    assert_eq!(one, hashes(1));
    assert_eq!(one, hashes(2));
    assert_ne!(one[0], one[1], "two different scenes give different clouds");
}

#[test]
fn fewer_points_than_requested_are_padded_by_cycling_the_fps_order() {
    let world = box_world();
    let cfg = VisionConfig {
        rig: CameraRig::default().with_resolution(16, 16),
        ..Default::default()
    };
    let mut scratch = VisionScratch::default();
    let cloud = render_point_cloud(&world, &cfg, 0, &mut scratch);
    let n = scratch.fused().len();
    assert!(n > 0 && n < 1024, "{n} points");
    assert_eq!((cloud.len(), cloud.valid), (1024, n));
    assert!(cloud.is_padded() && !cloud.is_empty());
    for (i, (p, l)) in cloud.points.iter().zip(&cloud.labels).enumerate() {
        assert_eq!((*p, *l), (cloud.points[i % n], cloud.labels[i % n]));
    }
    let mut distinct: Vec<[u32; 3]> = cloud.points[..n]
        .iter()
        .map(|p| p.map(f32::to_bits))
        .collect();
    distinct.sort();
    distinct.dedup();
    assert_eq!(
        distinct.len(),
        n,
        "the valid points are the whole fused cloud"
    );
}

fn min_pairwise(points: &[[f32; 3]]) -> f32 {
    let mut m = f32::INFINITY;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            let d = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2);
            m = m.min(d);
        }
    }
    m.sqrt()
}

#[test]
fn fps_spreads_points_wider_than_random_subsets() {
    use rand::seq::index::sample;
    use rand::SeedableRng;
    let env = grasped_env();
    let mut scratch = VisionScratch::default();
    let cfg = VisionConfig {
        num_points: 256,
        ..Default::default()
    };
    let cloud = env.point_cloud(&cfg, &mut scratch);
    let fused = scratch.fused();
    let fps = min_pairwise(&cloud.points);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for _ in 0..5 {
        let pts: Vec<[f32; 3]> = sample(&mut rng, fused.len(), 256)
            .iter()
            .map(|i| fused.points.get(i))
            .collect();
        let random = min_pairwise(&pts);
        assert!(
            fps > 2.0 * random,
            "FPS min spacing {fps} m vs random {random} m"
        );
    }
}

#[test]
fn fps_of_a_line_picks_its_ends_first() {
    // Golden values on the points 0, 1, ..., 10 of a line; fps_start(42, 11) = 0 (SplitMix64
    // of 42, mod 11). From 0 the farthest is 10, then the middle 5; then 2, 3, 7 and 8 tie at
    // squared distance 4 from {0, 5, 10} and the lowest index, 2, wins; then 7 (3 is now 1 away).
    let mut p = PointsSoa::default();
    for i in 0..=10 {
        p.push([i as f32, 0.0, 0.0]);
    }
    let (mut s, mut picks) = (FpsScratch::default(), Vec::new());
    assert_eq!(unidex_sim::vision::fps_start(42, 11), 0);
    unidex_sim::vision::farthest_point_sampling(&p, 5, 42, &mut s, &mut picks);
    assert_eq!(picks, [0, 10, 5, 2, 7]);
}

/// The textbook O(n k) FPS the pruned one must reproduce pick for pick: every
/// d_i ← min(d_i, |p_i − p_last|²) (f32, x + y + z in that order), then the first
/// index of the largest d_i.
fn naive_fps(p: &PointsSoa, k: usize, seed: u64) -> Vec<u32> {
    let n = p.len();
    if n == 0 || k == 0 {
        return Vec::new();
    }
    let mut d = vec![f32::INFINITY; n];
    let mut last = unidex_sim::vision::fps_start(seed, n);
    let mut out = vec![last as u32];
    while out.len() < k.min(n) {
        let q = p.get(last);
        let mut arg = (f32::NEG_INFINITY, 0);
        for (i, di) in d.iter_mut().enumerate() {
            let a = p.get(i);
            let (dx, dy, dz) = (a[0] - q[0], a[1] - q[1], a[2] - q[2]);
            *di = di.min(dx * dx + dy * dy + dz * dz);
            if *di > arg.0 {
                arg = (*di, i);
            }
        }
        last = arg.1;
        out.push(last as u32);
    }
    out
}

#[test]
fn fps_equals_the_naive_scan_on_the_grasp_scene() {
    let env = grasped_env();
    let mut scratch = VisionScratch::default();
    for res in [32, 40, 64] {
        let cfg = VisionConfig {
            rig: CameraRig::default().with_resolution(res, res),
            ..Default::default()
        };
        let fused = fuse_scene(env.world().unwrap(), &cfg, 0, &mut scratch).clone();
        let (mut s, mut picks) = (FpsScratch::default(), Vec::new());
        for seed in [0, 5] {
            unidex_sim::vision::farthest_point_sampling(
                &fused.points,
                1024,
                seed,
                &mut s,
                &mut picks,
            );
            assert_eq!(
                picks,
                naive_fps(&fused.points, 1024, seed),
                "{res}x{res}, seed {seed}"
            );
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// Random clouds, coordinates on a coarse 1 mm lattice half the time so that
    /// exactly tied distances and duplicate points are common.
    #[test]
    fn fps_equals_the_naive_scan_on_random_clouds(
        pts in proptest::collection::vec(proptest::array::uniform3(-0.2f32..0.2), 0..600),
        lattice: bool,
        k in 0usize..700,
        seed: u64,
    ) {
        let mut p = PointsSoa::default();
        for q in &pts {
            p.push(if lattice { q.map(|v| (v * 1000.0).round() / 1000.0) } else { *q });
        }
        let (mut s, mut picks) = (FpsScratch::default(), Vec::new());
        unidex_sim::vision::farthest_point_sampling(&p, k, seed, &mut s, &mut picks);
        proptest::prop_assert_eq!(picks, naive_fps(&p, k, seed));
    }
}

#[test]
fn depth_noise_is_seeded_and_off_by_default() {
    let world = box_world();
    let mut scratch = VisionScratch::default();
    let clean = render_point_cloud(&world, &VisionConfig::default(), 5, &mut scratch);
    let again = render_point_cloud(&world, &VisionConfig::default(), 6, &mut scratch);
    assert_eq!(clean, again, "no noise: the frame number changes nothing");
    let noisy_cfg = VisionConfig {
        noise: NoiseConfig {
            depth_sigma: 0.003,
            dropout: 0.2,
            seed: 1,
        },
        ..Default::default()
    };
    let n0 = fuse_scene(&world, &VisionConfig::default(), 5, &mut scratch).len();
    let n1 = fuse_scene(&world, &noisy_cfg, 5, &mut scratch).len();
    assert!(n1 < n0 * 9 / 10, "dropout removes points: {n1} of {n0}");
    let a = render_point_cloud(&world, &noisy_cfg, 5, &mut scratch);
    let b = render_point_cloud(&world, &noisy_cfg, 5, &mut scratch);
    let c = render_point_cloud(&world, &noisy_cfg, 6, &mut scratch);
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_ne!(a, clean);
}

#[test]
fn recorded_episode_holds_one_foxglove_point_cloud_per_step() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("points.mcap");
    let cfg = EnvConfig {
        episode_length: 4,
        ..Default::default()
    };
    let mut env = GraspEnv::new(cfg, common::model());
    let out = unidex_sim::rollout::run_episode_with_points(
        &mut env,
        upright(0),
        &common::cube(0.03),
        &mut ScriptedGrasp::default(),
        0,
        Some((&path, &common::urdf_text())),
        Some(&VisionConfig::default()),
    )
    .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let mut clouds = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/unidex/points" {
            continue;
        }
        assert_eq!(
            m.channel.schema.as_ref().unwrap().name,
            "foxglove.PointCloud"
        );
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(v["frame_id"], "world");
        assert_eq!(v["point_stride"], 16);
        assert_eq!(v["fields"][3]["name"], "label");
        assert_eq!(v["fields"][3]["offset"], 12);
        assert_eq!(v["fields"][3]["type"], 7);
        let data = decode_base64(v["data"].as_str().unwrap());
        assert!(!data.is_empty() && data.len().is_multiple_of(16));
        for p in data.chunks(16) {
            let label = f32::from_le_bytes(p[12..16].try_into().unwrap());
            assert!(label == 1.0 || label == 2.0);
        }
        clouds += 1;
    }
    assert_eq!(clouds, out.steps + 1, "step 0 and every step");
    // The extra channel does not disturb bit-exact replay.
    unidex_sim::record::replay(&path).unwrap();
}

fn decode_base64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let mut out = Vec::new();
    for chunk in s.as_bytes().chunks(4) {
        let pad = chunk.iter().filter(|&&c| c == b'=').count();
        let mut n = 0u32;
        for &c in chunk {
            n = (n << 6) | if c == b'=' { 0 } else { u32::from(val(c)) };
        }
        out.extend_from_slice(&n.to_be_bytes()[1..4 - pad]);
    }
    out
}
