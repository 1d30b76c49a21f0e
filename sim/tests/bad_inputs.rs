//! Broken URDFs, configs and actions give errors that name the element or field.
mod common;

use std::path::Path;

use unidex_sim::hand::HandModel;
use unidex_sim::{EnvConfig, GraspEnv, SimError};

fn load(text: &str) -> String {
    HandModel::from_urdf_str(text, Path::new("broken.urdf"))
        .unwrap_err()
        .to_string()
}

#[test]
fn project_hand_has_18_actuated_joints_and_five_tips() {
    let m = common::model();
    assert_eq!(m.num_joints(), 18);
    assert_eq!(m.bodies.len(), 19);
    assert!(m.total_mass() > 0.5 && m.total_mass() < 1.2);
    for j in &m.joints {
        assert!(j.lower < j.upper && j.effort > 0.0, "{}", j.name);
    }
}

#[test]
fn broken_urdfs_name_the_element() {
    let good = common::urdf_text();
    let e = load("<robot name='x'><link name='a'></robot>");
    assert!(
        e.contains("broken.urdf") && e.contains("not a valid URDF"),
        "{e}"
    );
    let e = load(&good.replacen("<child link=\"ffknuckle\"/>", "<child link=\"nope\"/>", 1));
    assert!(e.contains("joint 'FFJ4'") && e.contains("nope"), "{e}");
    let e = load(&good.replacen("type=\"floating\"", "type=\"fixed\"", 1));
    assert!(e.contains("floating"), "{e}");
    let e = load(&good.replacen(
        "<limit lower=\"-0.349066\" upper=\"0.349066\"",
        "<limit lower=\"0.5\" upper=\"0.1\"",
        1,
    ));
    assert!(e.contains("joint 'FFJ4' <limit>"), "{e}");
    let mimic = good.replacen("<limit lower=\"-0.349066\" upper=\"0.349066\" effort=\"2\" velocity=\"2\"/>", "<limit lower=\"-0.349066\" upper=\"0.349066\" effort=\"2\" velocity=\"2\"/><mimic joint=\"MFJ4\"/>", 1);
    let e = load(&mimic);
    assert!(e.contains("<mimic>") && e.contains("not supported"), "{e}");
    let e = load(&good.replacen("<capsule radius=\"0.0095\"", "<capsule radius=\"-1\"", 1));
    assert!(e.contains("<collision>") && e.contains("radius"), "{e}");
    let e = load(
        &good
            .replacen("<link name=\"fftip\">", "<link name=\"fftipx\">", 1)
            .replacen("child link=\"fftip\"", "child link=\"fftipx\"", 1),
    );
    assert!(e.contains("fftip"), "{e}");
}

#[test]
fn unknown_or_mistyped_config_fields_are_named() {
    let e = EnvConfig::from_toml_str("episode_lenght = 10", "quick.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("quick.toml") && e.contains("episode_lenght"),
        "{e}"
    );
    let e = EnvConfig::from_toml_str("[physics]\nphysics_hz = \"fast\"", "quick.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("physics_hz") || e.contains("fast"), "{e}");
    let e = EnvConfig::from_toml_str("episode_length = 0", "quick.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("`episode_length`"), "{e}");
    let e = EnvConfig::from_toml_str("[reward]\nw_action_rate = -0.1", "quick.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("reward.w_action_rate") && e.contains(">= 0"),
        "{e}"
    );
    for (line, field) in [
        ("w_grip = -0.5", "reward.released.w_grip"),
        ("grip_rise = -0.01", "reward.released.grip_rise"),
    ] {
        let e = EnvConfig::from_toml_str(&format!("[reward.released]\n{line}"), "quick.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("quick.toml") && e.contains(field) && e.contains(">= 0"),
            "{e}"
        );
    }
    let ok = EnvConfig::from_toml_str(
        "episode_length = 50\n[reward]\nw_reach = 0.25",
        "quick.toml",
    )
    .unwrap();
    assert_eq!(ok.episode_length, 50);
    assert_eq!(ok.reward.w_reach, 0.25);
    // Round trip: the config embedded in logs parses back.
    let text = toml::to_string(&ok).unwrap();
    assert_eq!(
        EnvConfig::from_toml_str(&text, "x").unwrap().episode_length,
        50
    );
}

#[test]
fn bad_actions_are_rejected_not_simulated() {
    let mut env = GraspEnv::new(EnvConfig::default(), common::model());
    assert!(
        matches!(env.step(&[0.0; 24]), Err(SimError::InvalidInput { .. })),
        "step before reset"
    );
    env.reset(
        unidex_sim::Task::new(0, [0.0, 0.0, 0.0, 1.0]),
        &common::cube(0.03),
    );
    let before = env.state_hash();
    assert!(env
        .step(&[0.0; 23])
        .unwrap_err()
        .to_string()
        .contains("expected 24"));
    let mut a = [0.0f32; 24];
    a[5] = f32::NAN;
    assert!(env.step(&a).unwrap_err().to_string().contains("action[5]"));
    assert_eq!(
        env.state_hash(),
        before,
        "a rejected action must not advance the world"
    );
}
