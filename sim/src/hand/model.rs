//! The hand as a tree of rigid bodies and actuated revolute joints, loaded from URDF.
//!
//! URDF links joined by `fixed` joints are merged into one body (their shapes and
//! inertias are combined), so the model holds one [`HandBody`] per moving part and
//! one [`HandJoint`] per actuated revolute joint. The URDF root link must be joined
//! to a `world` link by a `floating` joint: that is the 6-DOF hand root, actuated by
//! force and torque (UniDexGrasp++ B.1), not by a joint motor.

use std::path::Path;

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::MassProperties;

use crate::error::{Result, SimError};

/// A collision primitive of a hand body, in that body's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HandShape {
    /// Capsule along the local z axis: half length of the segment and radius (m).
    CapsuleZ { half_height: f32, radius: f32 },
    /// Box with half extents (m).
    Cuboid { half_extents: Vector },
    /// Sphere of the given radius (m).
    Ball { radius: f32 },
    /// Cylinder along the local z axis (URDF convention): half height and radius (m).
    CylinderZ { half_height: f32, radius: f32 },
}

/// One rigid part of the hand (one or more URDF links merged through fixed joints).
#[derive(Clone, Debug)]
pub struct HandBody {
    /// Name of the first URDF link of this body.
    pub name: String,
    /// Pose of the body frame in the hand (palm) frame at zero joint angles.
    pub rest_pose: Pose,
    /// Mass properties in the body frame (kg, m, kg m²).
    pub mass: MassProperties,
    /// Collision shapes with their poses in the body frame.
    pub shapes: Vec<(Pose, HandShape)>,
    /// Index of the joint that connects this body to its parent (`None` for the palm).
    pub parent_joint: Option<usize>,
}

/// One actuated revolute joint.
#[derive(Clone, Debug)]
pub struct HandJoint {
    /// URDF joint name.
    pub name: String,
    /// Parent body index.
    pub parent: usize,
    /// Child body index.
    pub child: usize,
    /// Joint origin in the parent body frame (m). The joint frame has the same
    /// orientation as the parent body frame plus the URDF `rpy`.
    pub origin: Pose,
    /// Unit rotation axis in the joint frame.
    pub axis: Vector,
    /// Lower position limit (rad).
    pub lower: f32,
    /// Upper position limit (rad).
    pub upper: f32,
    /// Effort limit (N m).
    pub effort: f32,
    /// Velocity limit (rad/s).
    pub velocity: f32,
}

/// A point fixed on a body: a fingertip.
#[derive(Clone, Copy, Debug)]
pub struct BodyPoint {
    /// Body index.
    pub body: usize,
    /// Position in that body's frame (m).
    pub local: Vector,
}

/// The whole hand: bodies (index 0 is the palm), actuated joints in URDF order,
/// and the five fingertips (thumb last, as FF, MF, RF, LF, TH).
#[derive(Clone, Debug)]
pub struct HandModel {
    /// Robot name from the URDF.
    pub name: String,
    /// Bodies; `bodies[0]` is the palm (the floating root).
    pub bodies: Vec<HandBody>,
    /// Actuated revolute joints, in the order they appear in the URDF.
    pub joints: Vec<HandJoint>,
    /// Fingertip points, in the order of [`FINGERTIP_LINKS`].
    pub fingertips: [BodyPoint; 5],
}

/// URDF link names of the fingertip frames, in observation order.
pub const FINGERTIP_LINKS: [&str; 5] = ["fftip", "mftip", "rftip", "lftip", "thtip"];

fn urdf_pose(p: &urdf_rs::Pose) -> Pose {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    // URDF rpy: fixed-axis roll (x), pitch (y), yaw (z) => R = Rz * Ry * Rx.
    let rot = Rotation::from_rotation_z(ya as f32)
        * Rotation::from_rotation_y(pi as f32)
        * Rotation::from_rotation_x(r as f32);
    Pose::from_parts(Vector::new(x as f32, y as f32, z as f32), rot)
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Parses URDF text into `urdf_rs`'s robot; `path` names the file in the error.
pub(crate) fn parse_urdf(text: &str, path: &Path) -> Result<urdf_rs::Robot> {
    urdf_rs::read_from_string(text).map_err(|e| SimError::UrdfParse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

impl HandModel {
    /// Loads a hand from a URDF file. Errors name the file and the element at fault.
    pub fn from_urdf_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| SimError::io(path, e))?;
        Self::from_urdf_str(&text, path)
    }

    /// Parses a hand from URDF text; `path` is only used in error messages.
    pub fn from_urdf_str(text: &str, path: &Path) -> Result<Self> {
        let robot = parse_urdf(text, path)?;
        let err = |element: String, message: String| SimError::Urdf {
            path: path.to_path_buf(),
            element,
            message,
        };
        let link_index = |name: &str| robot.links.iter().position(|l| l.name == name);
        for j in &robot.joints {
            for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if link_index(name).is_none() {
                    return Err(err(
                        format!("joint '{}' <{role} link=\"{name}\">", j.name),
                        "names a link that does not exist".into(),
                    ));
                }
            }
            if j.mimic.is_some() {
                return Err(err(
                    format!("joint '{}' <mimic>", j.name),
                    "coupled (mimic) joints are not supported; fuse the coupled link with a fixed joint or actuate it".into(),
                ));
            }
            if !finite(&j.origin.xyz.0) || !finite(&j.origin.rpy.0) {
                return Err(err(
                    format!("joint '{}' <origin>", j.name),
                    "must be finite numbers".into(),
                ));
            }
        }
        // The root: the child of the floating joint from `world`.
        let root_joint = robot
            .joints
            .iter()
            .find(|j| matches!(j.joint_type, urdf_rs::JointType::Floating))
            .ok_or_else(|| {
                err(
                    "robot".into(),
                    "expected one <joint type=\"floating\"> from link 'world' to the palm (the 6-DOF hand root)".into(),
                )
            })?;
        let root_link = root_joint.child.link.clone();

        let mut bodies: Vec<HandBody> = Vec::new();
        let mut joints: Vec<HandJoint> = Vec::new();
        // (link name, body index, pose of link in its body frame, pose of link in hand frame)
        let mut placed: Vec<(String, usize, Pose, Pose)> = Vec::new();
        let root_mass = Self::link_mass(&robot, &root_link, &Pose::IDENTITY, path)?;
        bodies.push(HandBody {
            name: root_link.clone(),
            rest_pose: Pose::IDENTITY,
            mass: root_mass,
            shapes: Self::link_shapes(&robot, &root_link, &Pose::IDENTITY, path)?,
            parent_joint: None,
        });
        placed.push((root_link.clone(), 0, Pose::IDENTITY, Pose::IDENTITY));
        // Breadth-first over the URDF tree, in file order (deterministic).
        let mut cursor = 0;
        while cursor < placed.len() {
            let (parent_link, parent_body, link_in_body, link_in_hand) = placed[cursor].clone();
            cursor += 1;
            for j in robot.joints.iter().filter(|j| j.parent.link == parent_link) {
                let origin = urdf_pose(&j.origin);
                let child = j.child.link.clone();
                if placed.iter().any(|p| p.0 == child) {
                    return Err(err(
                        format!("joint '{}'", j.name),
                        "closes a kinematic loop".into(),
                    ));
                }
                match j.joint_type {
                    urdf_rs::JointType::Fixed => {
                        let in_body = link_in_body * origin;
                        let mp = Self::link_mass(&robot, &child, &in_body, path)?;
                        let shapes = Self::link_shapes(&robot, &child, &in_body, path)?;
                        let b = &mut bodies[parent_body];
                        b.mass += mp;
                        b.shapes.extend(shapes);
                        placed.push((child, parent_body, in_body, link_in_hand * origin));
                    }
                    urdf_rs::JointType::Revolute => {
                        let axis = j.axis.xyz.0;
                        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
                        if !finite(&axis) || n < 1e-6 {
                            return Err(err(
                                format!("joint '{}' <axis>", j.name),
                                "expected a non-zero finite axis".into(),
                            ));
                        }
                        let l = &j.limit;
                        if !(l.lower.is_finite() && l.upper.is_finite() && l.lower < l.upper) {
                            return Err(err(
                                format!("joint '{}' <limit>", j.name),
                                format!(
                                    "expected finite lower < upper, got lower={} upper={}",
                                    l.lower, l.upper
                                ),
                            ));
                        }
                        if !(l.effort > 0.0 && l.velocity > 0.0) {
                            return Err(err(
                                format!("joint '{}' <limit>", j.name),
                                "expected positive effort and velocity".into(),
                            ));
                        }
                        let body_index = bodies.len();
                        let joint_index = joints.len();
                        let rest_pose = link_in_hand * origin;
                        bodies.push(HandBody {
                            name: child.clone(),
                            rest_pose,
                            mass: Self::link_mass(&robot, &child, &Pose::IDENTITY, path)?,
                            shapes: Self::link_shapes(&robot, &child, &Pose::IDENTITY, path)?,
                            parent_joint: Some(joint_index),
                        });
                        joints.push(HandJoint {
                            name: j.name.clone(),
                            parent: parent_body,
                            child: body_index,
                            origin: link_in_body * origin,
                            axis: Vector::new(
                                (axis[0] / n) as f32,
                                (axis[1] / n) as f32,
                                (axis[2] / n) as f32,
                            ),
                            lower: l.lower as f32,
                            upper: l.upper as f32,
                            effort: l.effort as f32,
                            velocity: l.velocity as f32,
                        });
                        placed.push((child, body_index, Pose::IDENTITY, rest_pose));
                    }
                    ref other => {
                        return Err(err(
                            format!("joint '{}' type=\"{other:?}\"", j.name),
                            "only revolute and fixed joints are supported below the floating root"
                                .into(),
                        ))
                    }
                }
            }
        }
        // Sort joints into URDF file order (the BFS visits them by depth).
        let mut order: Vec<usize> = (0..joints.len()).collect();
        let file_pos = |name: &str| {
            robot
                .joints
                .iter()
                .position(|j| j.name == name)
                .unwrap_or(usize::MAX)
        };
        order.sort_by_key(|&i| file_pos(&joints[i].name));
        let mut remap = vec![0; joints.len()];
        for (new, &old) in order.iter().enumerate() {
            remap[old] = new;
        }
        let joints: Vec<HandJoint> = order.iter().map(|&i| joints[i].clone()).collect();
        for b in &mut bodies {
            if let Some(j) = b.parent_joint.as_mut() {
                *j = remap[*j];
            }
        }
        for (i, b) in bodies.iter().enumerate() {
            if b.mass.mass() <= 0.0 {
                return Err(err(
                    format!("link '{}' <inertial>", b.name),
                    "a moving body needs a positive mass".into(),
                ));
            }
            let _ = i;
        }
        let mut fingertips = [BodyPoint {
            body: 0,
            local: Vector::ZERO,
        }; 5];
        for (k, tip) in FINGERTIP_LINKS.iter().enumerate() {
            let p = placed.iter().find(|p| p.0 == *tip).ok_or_else(|| {
                err(
                    format!("link '{tip}'"),
                    "expected a fingertip link with this name (fixed to the distal phalanx)".into(),
                )
            })?;
            fingertips[k] = BodyPoint {
                body: p.1,
                local: p.2.translation,
            };
        }
        Ok(HandModel {
            name: robot.name.clone(),
            bodies,
            joints,
            fingertips,
        })
    }

    fn link<'a>(robot: &'a urdf_rs::Robot, name: &str) -> &'a urdf_rs::Link {
        robot
            .links
            .iter()
            .find(|l| l.name == name)
            .expect("link existence checked before")
    }

    fn link_mass(
        robot: &urdf_rs::Robot,
        name: &str,
        in_body: &Pose,
        path: &Path,
    ) -> Result<MassProperties> {
        let l = Self::link(robot, name);
        let i = &l.inertial;
        let m = i.mass.value;
        let t = &i.inertia;
        let vals = [m, t.ixx, t.iyy, t.izz, t.ixy, t.ixz, t.iyz];
        if !finite(&vals) || m < 0.0 || t.ixx < 0.0 || t.iyy < 0.0 || t.izz < 0.0 {
            return Err(SimError::Urdf {
                path: path.to_path_buf(),
                element: format!("link '{name}' <inertial>"),
                message: "expected finite, non-negative mass and inertia".into(),
            });
        }
        if m == 0.0 {
            return Ok(MassProperties::default());
        }
        let mat = rapier3d::math::Matrix::from_cols_array(&[
            t.ixx as f32,
            t.ixy as f32,
            t.ixz as f32,
            t.ixy as f32,
            t.iyy as f32,
            t.iyz as f32,
            t.ixz as f32,
            t.iyz as f32,
            t.izz as f32,
        ]);
        let origin = urdf_pose(&i.origin);
        let local = MassProperties::with_inertia_matrix(Vector::ZERO, m as f32, mat);
        Ok(local.transform_by(&(*in_body * origin)))
    }

    fn link_shapes(
        robot: &urdf_rs::Robot,
        name: &str,
        in_body: &Pose,
        path: &Path,
    ) -> Result<Vec<(Pose, HandShape)>> {
        let l = Self::link(robot, name);
        let mut out = Vec::new();
        for (k, c) in l.collision.iter().enumerate() {
            let element = format!("link '{name}' <collision> #{k}");
            let bad = |message: &str| SimError::Urdf {
                path: path.to_path_buf(),
                element: element.clone(),
                message: message.into(),
            };
            let pose = *in_body * urdf_pose(&c.origin);
            let shape = match &c.geometry {
                urdf_rs::Geometry::Capsule { radius, length } => {
                    if !(*radius > 0.0 && *length >= 0.0) {
                        return Err(bad("capsule needs radius > 0 and length >= 0"));
                    }
                    HandShape::CapsuleZ { half_height: (*length / 2.0) as f32, radius: *radius as f32 }
                }
                urdf_rs::Geometry::Box { size } => {
                    let s = size.0;
                    if !s.iter().all(|v| *v > 0.0 && v.is_finite()) {
                        return Err(bad("box size must be three positive numbers"));
                    }
                    HandShape::Cuboid { half_extents: Vector::new(s[0] as f32 / 2.0, s[1] as f32 / 2.0, s[2] as f32 / 2.0) }
                }
                urdf_rs::Geometry::Sphere { radius } => {
                    if !(*radius > 0.0) {
                        return Err(bad("sphere needs radius > 0"));
                    }
                    HandShape::Ball { radius: *radius as f32 }
                }
                urdf_rs::Geometry::Cylinder { radius, length } => {
                    if !(*radius > 0.0 && *length > 0.0) {
                        return Err(bad("cylinder needs radius > 0 and length > 0"));
                    }
                    HandShape::CylinderZ { half_height: (*length / 2.0) as f32, radius: *radius as f32 }
                }
                urdf_rs::Geometry::Mesh { filename, .. } => {
                    return Err(bad(&format!(
                        "mesh collision '{filename}' is not supported for the hand; use capsule, box, sphere or cylinder"
                    )))
                }
            };
            out.push((pose, shape));
        }
        Ok(out)
    }

    /// Number of actuated finger joints.
    pub fn num_joints(&self) -> usize {
        self.joints.len()
    }

    /// Total mass of the hand (kg).
    pub fn total_mass(&self) -> f32 {
        self.bodies.iter().map(|b| b.mass.mass()).sum()
    }
}
