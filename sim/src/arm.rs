//! The UniDexFPM arm as the simulator reads it: a serial chain of revolute joints loaded from a
//! URDF (`assets/arms/ur10e.urdf`, written by `assets/arms/make_arm.py`), its forward kinematics
//! and geometric Jacobian computed from the URDF's joint origins and axes, and the damped
//! least-squares IK step on that Jacobian.
//!
//! This is an independent kinematic description of the arm the runtime describes by its DH table
//! ([`unidex_runtime::arm::ArmKinematics`]); `sim/tests/arm_model.rs` checks that the two agree.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix6, Translation3, Unit, UnitQuaternion, Vector3, Vector6};

use crate::error::{Result, SimError};

/// One revolute joint of the chain.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmJoint {
    /// URDF joint name.
    pub name: String,
    /// The joint frame in its parent link's frame (`<origin>`).
    pub origin: Isometry3<f64>,
    /// Rotation axis in the joint frame (`<axis>`, unit length).
    pub axis: Unit<Vector3<f64>>,
    /// Position limits (rad).
    pub lower: f64,
    /// Upper position limit (rad).
    pub upper: f64,
    /// Torque limit (N m).
    pub effort: f64,
    /// Speed limit (rad/s).
    pub velocity: f64,
}

/// A serial revolute arm from its base link to a `flange` link.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmModel {
    /// The revolute joints from the base outward.
    pub joints: Vec<ArmJoint>,
    /// The flange in the last joint's child link frame (the fixed joints after it, composed).
    pub flange: Isometry3<f64>,
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    // URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll).
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

impl ArmModel {
    /// Loads an arm from a URDF file. Errors name the file and the element at fault.
    pub fn from_urdf_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| SimError::io(path, e))?;
        Self::from_urdf_str(&text, path)
    }

    /// Parses an arm from URDF text (`path` only names it in errors): the chain of joints from
    /// the link that is no joint's child to the link named `flange`; every movable joint on it
    /// must be revolute with a finite, non-zero axis and limits.
    pub fn from_urdf_str(text: &str, path: &Path) -> Result<Self> {
        let robot = crate::hand::parse_urdf(text, path)?;
        let err = |element: String, message: &str| SimError::Urdf {
            path: PathBuf::from(path),
            element,
            message: message.into(),
        };
        // Walk back from the flange to the root, then forward.
        let mut chain = Vec::new();
        let mut link = "flange".to_string();
        if !robot.links.iter().any(|l| l.name == link) {
            return Err(err(
                "robot".into(),
                "expected a link named 'flange' at the end of the arm",
            ));
        }
        while let Some(j) = robot.joints.iter().find(|j| j.child.link == link) {
            if chain.len() > robot.joints.len() {
                return Err(err(format!("joint '{}'", j.name), "the joints form a loop"));
            }
            chain.push(j);
            link = j.parent.link.clone();
        }
        chain.reverse();
        let mut joints = Vec::new();
        let mut pending = Isometry3::identity();
        for j in chain {
            let o = &j.origin;
            if !o.xyz.0.iter().chain(&o.rpy.0).all(|v| v.is_finite()) {
                return Err(err(
                    format!("joint '{}' <origin>", j.name),
                    "must be finite numbers",
                ));
            }
            let origin = pending * pose(o);
            match j.joint_type {
                urdf_rs::JointType::Fixed => pending = origin,
                urdf_rs::JointType::Revolute => {
                    let a = Vector3::from(j.axis.xyz.0);
                    let axis = Unit::try_new(a, 1e-9)
                        .filter(|_| a.iter().all(|v| v.is_finite()))
                        .ok_or_else(|| {
                            err(
                                format!("joint '{}' <axis>", j.name),
                                "expected a finite, non-zero axis",
                            )
                        })?;
                    let l = &j.limit;
                    let ok = [l.lower, l.upper, l.effort, l.velocity]
                        .iter()
                        .all(|v| v.is_finite())
                        && l.lower < l.upper
                        && l.effort > 0.0
                        && l.velocity > 0.0;
                    if !ok {
                        return Err(err(
                            format!("joint '{}' <limit>", j.name),
                            "expected finite lower < upper and positive effort and velocity",
                        ));
                    }
                    joints.push(ArmJoint {
                        name: j.name.clone(),
                        origin,
                        axis,
                        lower: l.lower,
                        upper: l.upper,
                        effort: l.effort,
                        velocity: l.velocity,
                    });
                    pending = Isometry3::identity();
                }
                _ => {
                    return Err(err(
                        format!("joint '{}'", j.name),
                        "expected revolute or fixed joints on the arm's chain",
                    ))
                }
            }
        }
        if joints.is_empty() {
            return Err(err(
                "robot".into(),
                "no revolute joint between the base and 'flange'",
            ));
        }
        Ok(ArmModel {
            joints,
            flange: pending,
        })
    }

    /// Number of revolute joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The frame of every joint after its rotation (`frames[i]`, base frame) and the flange pose,
    /// at joint angles `q` (`dof()` values, rad).
    fn frames(&self, q: &[f64]) -> (Vec<Isometry3<f64>>, Isometry3<f64>) {
        let mut t = Isometry3::identity();
        let mut frames = Vec::with_capacity(self.dof());
        for (j, &qi) in self.joints.iter().zip(q) {
            t = t * j.origin * UnitQuaternion::from_axis_angle(&j.axis, qi);
            frames.push(t);
        }
        (frames, t * self.flange)
    }

    /// The flange pose in the base frame at `q` (rad).
    pub fn forward(&self, q: &[f64]) -> Isometry3<f64> {
        self.frames(q).1
    }

    /// The geometric Jacobian of a 6-joint arm at `q` in the base frame (rows: linear velocity of
    /// the flange origin, then angular velocity; column `i`: `(â_i × (p_e − p_i), â_i)` with `â_i`
    /// joint `i`'s axis in the base frame).
    pub fn jacobian(&self, q: &[f64]) -> Matrix6<f64> {
        let (frames, end) = self.frames(q);
        let pe = end.translation.vector;
        let mut jac = Matrix6::zeros();
        for (i, (f, j)) in frames.iter().zip(&self.joints).enumerate().take(6) {
            let a = f.rotation * j.axis.into_inner();
            let v = a.cross(&(pe - f.translation.vector));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&a);
        }
        jac
    }

    /// One damped least-squares step `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` on this model's Jacobian for the
    /// pose error `e = (Δp, ω)` (base frame); zero when it cannot be solved.
    pub fn dls_step(&self, q: &[f64], error: &Vector6<f64>, lambda: f64) -> Vector6<f64> {
        let j = self.jacobian(q);
        let a = j * j.transpose() + Matrix6::identity() * (lambda * lambda);
        a.cholesky()
            .map(|c| j.transpose() * c.solve(error))
            .filter(|dq| dq.iter().all(|v| v.is_finite()))
            .unwrap_or_else(Vector6::zeros)
    }
}

/// The rotation vector (axis × angle, rad) of `Rx(e.x) · Ry(e.y) · Rz(e.z)`: the UniDexFPM wrist
/// action's Euler-XYZ rotation delta, applied in the base frame (`R ← Rx Ry Rz · R`).
pub fn euler_xyz_rotation_vector(e: &nalgebra::Vector3<f64>) -> nalgebra::Vector3<f64> {
    (UnitQuaternion::from_axis_angle(&Vector3::x_axis(), e.x)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), e.y)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), e.z))
    .scaled_axis()
}

/// The pose error `(p_to − p_from, ω)` between two poses of the same frame, `ω` the rotation
/// vector of `R_to · R_fromᵀ` (rad): what [`ArmModel::dls_step`] takes.
pub fn pose_error(from: &Isometry3<f64>, to: &Isometry3<f64>) -> Vector6<f64> {
    let dp = to.translation.vector - from.translation.vector;
    let w = (to.rotation * from.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z)
}
