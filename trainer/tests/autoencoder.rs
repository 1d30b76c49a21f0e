//! The point-cloud autoencoder learns object geometry: on held-out tasks (unseen objects of the same
//! categories) its reconstructions are much closer (Chamfer, eq. 5) than the best single shape of the
//! training data, and training is deterministic.

use std::path::Path;

use faer::Par;
use unidex_sim::objects::Split;
use unidex_trainer::geometry::{mean_shape_baseline, object_clouds, AeConfig, PointCloudAe};
use unidex_trainer::nn::Parameters;
use unidex_trainer::train::{load_hand, TrainConfig};

#[test]
fn autoencoder_beats_the_mean_shape_on_held_out_objects() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let mut cfg = TrainConfig::from_toml_file(&path).unwrap();
    cfg.tasks.categories = vec!["box".into(), "sphere".into(), "cylinder".into()];
    cfg.tasks.max_objects = 24;
    cfg.tasks.eval_objects = 9;
    let model = load_hand(&cfg).unwrap();
    let train = cfg.tasks.build(Split::Train, "test").unwrap();
    let test = cfg.tasks.build(Split::TestSeenCategory, "test").unwrap();
    let ae_cfg = AeConfig {
        points: 64,
        encoder: vec![32, 64, 16],
        decoder: vec![64],
        epochs: 120,
        batch: 8,
        learning_rate: 2e-3,
        seed: 3,
    };
    let train_clouds =
        object_clouds(&cfg.env, model.clone(), &train, &train.tasks, ae_cfg.points).unwrap();
    let test_clouds = object_clouds(&cfg.env, model, &test, &test.tasks, ae_cfg.points).unwrap();
    let mut ae = PointCloudAe::new(&ae_cfg);
    let curve = ae.fit(&train_clouds, &ae_cfg, Par::Seq);
    let held_out = ae.mean_chamfer(&test_clouds, Par::Seq);
    let baseline = mean_shape_baseline(&train_clouds, &test_clouds, ae_cfg.points);
    println!(
        "train CD {:.3e} → {:.3e} m², held-out CD {held_out:.3e} m², mean-shape baseline {baseline:.3e} m²",
        curve[0],
        curve[curve.len() - 1]
    );
    assert!(curve[curve.len() - 1] < 0.5 * curve[0]);
    assert!(held_out < 0.5 * baseline, "{held_out} vs {baseline}");
    assert_eq!(ae.encode(&test_clouds, Par::Seq).cols(), 16);

    // Deterministic: the same config trains to the same bits.
    let mut again = PointCloudAe::new(&ae_cfg);
    again.fit(&train_clouds, &ae_cfg, Par::Seq);
    let bits = |m: &PointCloudAe| {
        let mut v = Vec::new();
        m.visit_params("", &mut |_, p| {
            v.extend(p.value.as_slice().iter().map(|x| x.to_bits()))
        });
        v
    };
    assert_eq!(bits(&ae), bits(&again));
}

/// `z` is a task's, not an episode's: every jittered start of a task gets its task's cloud (and so
/// the `z` it trained with), although the hand's start pose changes what the cameras see.
#[test]
fn jittered_starts_of_a_task_get_the_cloud_of_its_nominal_start() {
    use rand::SeedableRng;
    use unidex_sim::{GraspEnv, PointLabel, VisionConfig, VisionScratch};
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let cfg = TrainConfig::from_toml_file(&path).unwrap();
    let model = load_hand(&cfg).unwrap();
    let train = cfg.tasks.build(Split::Train, "test").unwrap();
    let task = train.tasks[0];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let jittered: Vec<_> = (0..6)
        .map(|_| task.with_start_jitter(0.01, 3f32.to_radians(), &mut rng))
        .collect();
    let points = 64;
    let nominal = object_clouds(&cfg.env, model.clone(), &train, &[task], points).unwrap();
    let clouds = object_clouds(&cfg.env, model.clone(), &train, &jittered, points).unwrap();
    for (i, c) in clouds.chunks(3 * points).enumerate() {
        assert_eq!(c, &nominal[..], "jittered start {i}");
    }
    // What the fix is for: rendered from the jittered starts themselves, the object's points
    // differ from the nominal start's on some of them.
    let object_points = |t| {
        let mut env = GraspEnv::new(cfg.env.clone(), model.clone());
        let (_, cloud) = env.reset_with_point_cloud(
            t,
            &train.objects[task.object],
            &VisionConfig::default(),
            &mut VisionScratch::default(),
        );
        (0..cloud.valid)
            .filter(|&k| cloud.labels[k] == PointLabel::Object)
            .map(|k| cloud.points[k])
            .collect::<Vec<_>>()
    };
    let at_nominal = object_points(task);
    assert!(jittered.iter().any(|&t| object_points(t) != at_nominal));
}
