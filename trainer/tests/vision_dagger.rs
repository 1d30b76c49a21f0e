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
    BackboneConfig, PointSetConfig, VisionActor, VisionCritic, VisionDagger, VisionDaggerConfig,
    VisionStudentConfig, VisionTeacher,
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
        critic_hidden: vec![32],
    }
}

/// What a DAgger run of [`run_with`] gives: the action losses, the value losses, and the sha256 of
/// the student's and of the critic's parameters.
struct Outcome {
    losses: Vec<f64>,
    value_losses: Vec<Option<f64>>,
    student: String,
    critic: Option<String>,
}

fn hash(p: &dyn Parameters) -> String {
    let mut h = Sha256::new();
    p.visit_params("", &mut |name, p| {
        h.update(name.as_bytes());
        for v in p.value.as_slice() {
            h.update(v.to_bits().to_le_bytes());
        }
    });
    format!("{:x}", h.finalize())
}

/// `updates` DAgger updates of a fresh student without a critic (see [`run_with`]).
fn run(updates: usize, action_noise: f32) -> (Vec<f64>, String) {
    let o = run_with(updates, action_noise, 0.0);
    (o.losses, o.student)
}

/// `updates` DAgger updates of a fresh student against tiny.toml's fresh (fixed) teacher, whose
/// output layer is scaled up so that its actions are not all near zero; eq. 1's value term with
/// weight `value_coef` (0: no critic) over return windows of 4 steps.
fn run_with(updates: usize, action_noise: f32, value_coef: f32) -> Outcome {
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
        value_coef,
        gae_horizon: 4,
        ..Default::default()
    };
    let critic = (value_coef > 0.0).then(|| VisionCritic::new(16, &[32], 5));
    let mut dagger = VisionDagger::new(dcfg, VisionConfig::default(), runner.len(), critic);
    let par = faer::Par::Seq;
    let (mut losses, mut value_losses) = (Vec::new(), Vec::new());
    for _ in 0..updates {
        let st = dagger
            .update(
                &mut student,
                &mut VisionTeacher::State(&mut teacher),
                &mut runner,
                &set,
                &mut rng,
                par,
            )
            .unwrap();
        losses.push(st.loss);
        value_losses.push(st.value_loss);
    }
    Outcome {
        losses,
        value_losses,
        student: hash(&student),
        critic: dagger.critic.as_ref().map(|(c, _)| hash(c)),
    }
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

/// Eq. 1's value term trains the critic head alone: with it the student's weights and action losses
/// are bit-identical to a run without it, the critic's loss falls, and the run replays bit-exactly.
#[test]
fn the_value_term_trains_the_critic_and_leaves_the_actor_bit_identical() {
    let plain = run_with(40, 0.3, 0.0);
    let with = run_with(40, 0.3, 1.0);
    assert_eq!(plain.losses, with.losses);
    assert_eq!(plain.student, with.student);
    assert!(plain.value_losses.iter().all(Option::is_none));
    // The first window of 4 steps closes at the fifth step: no return before.
    assert!(with.value_losses[..4].iter().all(Option::is_none));
    let v: Vec<f64> = with.value_losses.iter().flatten().copied().collect();
    println!("{v:?}");
    assert_eq!(v.len(), 36);
    let first: f64 = v[..3].iter().sum::<f64>() / 3.0;
    let last: f64 = v[v.len() - 3..].iter().sum::<f64>() / 3.0;
    assert!(last < 0.5 * first, "value loss {first} → {last}");
    let again = run_with(40, 0.3, 1.0);
    assert_eq!(again.value_losses, with.value_losses);
    assert_eq!(again.critic, with.critic);
}
