//! Cross-modal DAgger: the vision student learns a fixed state teacher's actions from R_t and the
//! rendered cloud, and the loop is bit-reproducible.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};
use unidex_sim::objects::Split;
use unidex_sim::VisionConfig;
use unidex_trainer::nn::Parameters;
use unidex_trainer::runner::EnvRunner;
use unidex_trainer::train::{fresh_model, load_hand, TrainConfig};
use unidex_trainer::vision::{
    BackboneConfig, PointSetConfig, VisionActor, VisionDagger, VisionDaggerConfig,
    VisionStudentConfig,
};

fn student_cfg() -> VisionStudentConfig {
    VisionStudentConfig {
        points: PointSetConfig {
            robot_points: 32,
            object_points: 32,
            scene_points: 64,
            position_scale: 10.0,
        },
        backbone: BackboneConfig {
            point_widths: vec![16, 32],
            state_hidden: vec![32],
            heads: 2,
            blocks: 1,
            block_hidden: 32,
            head_hidden: vec![32],
            feature_dim: 16,
        },
        policy_hidden: vec![64],
        clip_observations: 5.0,
    }
}

/// `updates` DAgger updates of a fresh student against tiny.toml's fresh (fixed) teacher, whose
/// output layer is scaled up so that its actions are not all near zero. Returns the losses and the
/// sha256 of the student's parameters.
fn run(updates: usize, action_noise: f32) -> (Vec<f64>, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let cfg = TrainConfig::from_toml_file(&path).unwrap();
    let model = load_hand(&cfg).unwrap();
    let set = cfg.tasks.build(Split::Train, "tiny").unwrap();
    let (mut teacher, _) = fresh_model(&cfg);
    let last = teacher.actor.layers.len() - 1;
    for w in teacher.actor.layers[last].weight.value.as_mut_slice() {
        *w *= 40.0;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut student = VisionActor::new(&student_cfg(), &mut rng).unwrap();
    let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model);
    let dcfg = VisionDaggerConfig {
        buffer: 64,
        epochs: 4,
        minibatch: 16,
        learning_rate: 1e-3,
        action_noise,
        ..Default::default()
    };
    let mut dagger = VisionDagger::new(dcfg, VisionConfig::default(), runner.len());
    let par = faer::Par::Seq;
    let losses = (0..updates)
        .map(|_| {
            dagger
                .update(&mut student, &mut teacher, &mut runner, &set, &mut rng, par)
                .unwrap()
                .loss
        })
        .collect();
    let mut h = Sha256::new();
    student.visit_params("", &mut |name, p| {
        h.update(name.as_bytes());
        for v in p.value.as_slice() {
            h.update(v.to_bits().to_le_bytes());
        }
    });
    (losses, format!("{:x}", h.finalize()))
}

#[test]
fn the_vision_student_learns_the_teacher_and_replays_bit_identically() {
    let (losses, hash) = run(24, 0.0);
    let first: f64 = losses[..3].iter().sum::<f64>() / 3.0;
    let last: f64 = losses[losses.len() - 3..].iter().sum::<f64>() / 3.0;
    println!("{losses:?}");
    assert!(last < 0.5 * first, "loss {first} → {last}");
    let (again, hash2) = run(24, 0.0);
    assert_eq!(losses, again);
    assert_eq!(hash, hash2);
}

/// Noise on the executed actions (`dagger.action_noise`) comes from the run's seeded stream: the
/// run still replays bit-identically, and it visits other states than the noise-free run.
#[test]
fn action_noise_is_seeded_and_changes_the_visited_states() {
    let (a, ha) = run(6, 0.3);
    let (b, hb) = run(6, 0.3);
    assert_eq!((a, ha.clone()), (b, hb));
    let (_, clean) = run(6, 0.0);
    assert_ne!(ha, clean);
}
