//! The arm's two kinematic descriptions agree: the simulator's, read from the URDF
//! (`assets/arms/ur10e.urdf`, joint origins and axes), and the runtime's DH table
//! (`unidex_runtime::arm::ArmKinematics::ur10e`). Forward kinematics, Jacobians and the damped
//! least-squares IK step are compared over 10^4 random joint configurations; bad URDFs are
//! errors naming the file and element.

use std::path::{Path, PathBuf};

use nalgebra::{Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unidex_runtime::arm::{euler_xyz_rotation_vector, pose_error, ArmKinematics, ARM_JOINTS};
use unidex_sim::arm::ArmModel;

fn urdf() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/arms/ur10e.urdf")
}

#[test]
fn urdf_and_dh_kinematics_agree_and_so_do_their_ik_steps() {
    let sim = ArmModel::from_urdf_file(&urdf()).unwrap();
    let rt = ArmKinematics::ur10e();
    assert_eq!(sim.dof(), ARM_JOINTS);
    for (i, j) in sim.joints.iter().enumerate() {
        // The URDF writes 9 significant digits.
        assert!((j.lower - rt.lower[i]).abs() < 1e-8 && (j.upper - rt.upper[i]).abs() < 1e-8);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut worst_fk, mut worst_j, mut worst_dq) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..10_000 {
        let q: [f64; ARM_JOINTS] = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
        let e = pose_error(&rt.forward(&q), &sim.forward(&q));
        worst_fk = worst_fk.max(e.norm());
        worst_j = worst_j.max((rt.jacobian(&q) - sim.jacobian(&q)).amax());
        // One UniDexFPM action: at most 3.33 cm and pi/30 rad per Euler angle in a step.
        let dp = Vector3::from_fn(|_, _| rng.random_range(-0.0333..0.0333));
        let dr = Vector3::from_fn(|_, _| rng.random_range(-0.105..0.105));
        let w = euler_xyz_rotation_vector(&dr);
        let err = Vector6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z);
        let (a, b) = (rt.dls_step(&q, &err, 0.05), sim.dls_step(&q, &err, 0.05));
        worst_dq = worst_dq.max((a - b).amax());
    }
    println!(
        "worst over 10^4: FK {worst_fk:.2e}, Jacobian {worst_j:.2e}, DLS step {worst_dq:.2e} rad"
    );
    assert!(worst_fk < 1e-7, "{worst_fk}");
    assert!(worst_j < 1e-7, "{worst_j}");
    assert!(worst_dq < 1e-6, "{worst_dq}");
}

#[test]
fn bad_arm_urdfs_name_the_file_and_element() {
    let text = std::fs::read_to_string(urdf()).unwrap();
    let p = Path::new("arm.urdf");
    let cases = [
        (
            text.replace("<link name=\"flange\"/>", "<link name=\"tool\"/>")
                .replace("<child link=\"flange\"/>", "<child link=\"tool\"/>"),
            "'flange'",
        ),
        (
            text.replacen("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 0\"/>", 1),
            "joint 'shoulder_joint' <axis>",
        ),
        (
            text.replacen("effort=\"330\"", "effort=\"0\"", 1),
            "joint 'shoulder_joint' <limit>",
        ),
        (
            text.replacen("type=\"revolute\"", "type=\"prismatic\"", 1),
            "joint 'shoulder_joint'",
        ),
        (text.replace("</robot>", ""), "arm.urdf"),
    ];
    for (bad, want) in cases {
        let e = ArmModel::from_urdf_str(&bad, p).unwrap_err().to_string();
        assert!(e.contains("arm.urdf") && e.contains(want), "{want}: {e}");
    }
}
