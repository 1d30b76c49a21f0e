//! UniDexFPM goal synthesis (issue 15): kept goals are force-closed grasps that held under gravity,
//! on a part of their object, deterministic from the seed, and cached under their key.

mod common;

use sha2::{Digest, Sha256};
use unidex_sim::hand::HandModel;
use unidex_sim::objects::{Category, LibraryConfig, ObjectLibrary, ObjectSpec};
use unidex_sim::tasks::fpm::goals::cache_file;
use unidex_sim::tasks::fpm::{functional_parts, GoalConfig, GoalSynthesis};
use unidex_sim::world::PhysicsConfig;

fn spec(cat: Category) -> ObjectSpec {
    let lib = ObjectLibrary::generate(&LibraryConfig::default()).unwrap();
    lib.specs
        .iter()
        .find(|s| s.category == Some(cat))
        .unwrap()
        .clone()
}

fn synth(model: &HandModel, config: GoalConfig) -> GoalSynthesis<'_> {
    GoalSynthesis {
        model,
        model_fingerprint: Sha256::digest(common::urdf_text()).into(),
        physics: PhysicsConfig::default(),
        config,
        seed: 7,
    }
}

fn small() -> GoalConfig {
    GoalConfig {
        per_object: 3,
        max_candidates: 30,
        ..Default::default()
    }
}

#[test]
fn kept_goals_held_under_gravity_on_a_part_of_their_object_within_the_joint_limits() {
    let model = common::model();
    let cfg = small();
    let s = synth(&model, cfg.clone());
    let sp = spec(Category::Mug);
    let g = sp.geometry(None).unwrap();
    let out = s.synthesize(&sp, &g).unwrap();
    assert!(!out.goals.is_empty(), "{:?}", out.stats);
    let st = out.stats;
    assert_eq!(
        st.candidates,
        st.no_point + st.start_collision + st.few_contacts + st.wrench + st.slipped + st.accepted
    );
    assert_eq!(st.accepted, out.goals.len());
    let parts: Vec<&str> = functional_parts(&sp.params, &g)
        .iter()
        .map(|p| p.name)
        .collect();
    for goal in &out.goals {
        assert_eq!(goal.object, sp.name);
        assert!(parts.contains(&goal.part.as_str()), "{}", goal.part);
        assert!(goal.contacts >= cfg.min_contacts && goal.bodies >= cfg.min_bodies);
        assert!(goal.slip[0] <= cfg.max_slip && goal.slip[1] <= cfg.max_rotation_slip);
        for (j, joint) in model.joints.iter().enumerate() {
            let (q, t) = (goal.grasp.joints[j], goal.targets[j]);
            assert!(
                joint.lower - 0.05 <= q && q <= joint.upper + 0.05,
                "{} {q}",
                joint.name
            );
            assert!(joint.lower <= t && t <= joint.upper, "{} {t}", joint.name);
        }
        // The object sits in front of the palm, within the hand's reach.
        let p = goal.grasp.position;
        assert!(
            (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() < 0.25,
            "{p:?}"
        );
        let r = goal.grasp.rotation;
        assert!(
            ((r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]).sqrt() - 1.0).abs() < 1e-4
        );
    }
}

#[test]
fn synthesis_is_deterministic_and_the_cache_returns_it_until_its_key_changes() {
    let model = common::model();
    let s = synth(&model, small());
    let sp = spec(Category::Box);
    let g = sp.geometry(None).unwrap();
    let a = s.synthesize(&sp, &g).unwrap();
    let b = s.synthesize(&sp, &g).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    let dir = std::env::temp_dir().join(format!("unidex-goals-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let first = s.cached(&sp, None, &dir).unwrap();
    assert_eq!(first, a);
    let path = cache_file(&dir, &sp.name, &a.key);
    assert!(path.exists());
    // A cached file is read, not recomputed: a marker written into it comes back.
    let mut marked = a.clone();
    marked.stats.no_point = 12_345;
    std::fs::write(&path, serde_json::to_string(&marked).unwrap()).unwrap();
    assert_eq!(s.cached(&sp, None, &dir).unwrap().stats.no_point, 12_345);
    // Another seed is another key: synthesised afresh.
    let other = GoalSynthesis {
        seed: 8,
        ..synth(&model, small())
    };
    assert_ne!(other.key(&sp), a.key);
    let c = other.cached(&sp, None, &dir).unwrap();
    assert_eq!(c.stats.no_point, 0);
    // A corrupt file is replaced by a fresh synthesis.
    std::fs::write(&path, "{ not json").unwrap();
    assert_eq!(s.cached(&sp, None, &dir).unwrap(), a);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_goal_config_names_its_field() {
    let model = common::model();
    for (cfg, field) in [
        (
            GoalConfig {
                per_object: 0,
                ..Default::default()
            },
            "per_object",
        ),
        (
            GoalConfig {
                gravity_directions: 7,
                ..Default::default()
            },
            "gravity_directions",
        ),
        (
            GoalConfig {
                max_slip: f32::NAN,
                ..Default::default()
            },
            "max_slip",
        ),
        (
            GoalConfig {
                finger_shift: [0.1, 0.0],
                ..Default::default()
            },
            "finger_shift",
        ),
        (
            GoalConfig {
                torque_ball: -1.0,
                ..Default::default()
            },
            "torque_ball",
        ),
    ] {
        let sp = spec(Category::Sphere);
        let g = sp.geometry(None).unwrap();
        let e = synth(&model, cfg)
            .synthesize(&sp, &g)
            .unwrap_err()
            .to_string();
        assert!(e.contains(field) && e.contains("[goals]"), "{e}");
    }
}

/// The cloud of a goal grasp (for the goal clustering) holds the hand and the object: points near
/// the palm and points around the object's position in the palm frame; it is the same bits every
/// time, and another goal gives another cloud.
#[test]
fn a_goal_cloud_sees_the_hand_and_the_object_in_the_palm_frame_deterministically() {
    use unidex_sim::task::TaskObject;
    use unidex_sim::tasks::fpm::goal_cloud;
    use unidex_sim::{VisionConfig, VisionScratch};
    let model = common::model();
    let s = synth(&model, small());
    let sp = spec(Category::Box);
    let out = s.synthesize(&sp, &sp.geometry(None).unwrap()).unwrap();
    assert!(out.goals.len() >= 2, "{:?}", out.stats);
    let object = TaskObject::from_spec(&sp, None).unwrap();
    let vision = VisionConfig::default();
    let mut scratch = VisionScratch::default();
    let physics = PhysicsConfig::default();
    let mut cloud =
        |g| goal_cloud(&model, &physics, &object, g, &vision, 256, &mut scratch).unwrap();
    let (a, b) = (cloud(&out.goals[0]), cloud(&out.goals[1]));
    assert_eq!(a.len(), 256 * 3);
    assert_eq!(a, cloud(&out.goals[0]), "same goal, same bits");
    assert_ne!(a, b, "another goal, another cloud");
    let pts: Vec<[f32; 3]> = a.chunks(3).map(|p| [p[0], p[1], p[2]]).collect();
    let dist = |p: &[f32; 3], q: [f32; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let centre = out.goals[0].grasp.position;
    let near_palm = pts.iter().filter(|p| dist(p, [0.0; 3]) < 0.06).count();
    let near_object = pts.iter().filter(|p| dist(p, centre) < 0.06).count();
    assert!(
        near_palm > 10 && near_object > 10,
        "{near_palm} / {near_object} of 256"
    );
    let extent = pts.iter().map(|p| dist(p, [0.0; 3])).fold(0.0f32, f32::max);
    assert!(extent < 0.4, "a point {extent} m from the palm");
}
