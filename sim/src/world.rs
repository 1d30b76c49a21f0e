//! One physics world: table, hand and one object.

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;

use crate::hand::{
    ActuatorConfig, HandModel, HandRig, HandStructure, GROUP_HAND, GROUP_OBJECT, GROUP_TABLE,
};

/// Physics parameters of a world.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Physics rate (Hz). Default 120.
    pub physics_hz: f32,
    /// Rapier solver iterations per physics step. Default 1.
    pub solver_iterations: usize,
    /// Internal PGS iterations per solver iteration. Default 4.
    pub pgs_iterations: usize,
    /// Contact spring natural frequency (Hz): stiffer contacts penetrate less. Default 60.
    pub contact_natural_frequency: f32,
    /// Contact damping ratio. Default 5.
    pub contact_damping_ratio: f32,
    /// Gravity along -z (m/s²). Default 9.81.
    pub gravity: f32,
    /// Hand structure. Default: one multibody per finger.
    pub structure: HandStructure,
    /// Hand actuators.
    pub actuators: ActuatorConfig,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            physics_hz: 120.0,
            solver_iterations: 1,
            pgs_iterations: 4,
            contact_natural_frequency: 60.0,
            contact_damping_ratio: 5.0,
            gravity: 9.81,
            structure: HandStructure::FingerMultibodies,
            actuators: ActuatorConfig::default(),
        }
    }
}

/// Half extents of the table top (m); its top surface is the plane z = 0 and the
/// world origin is the table centre (UniDexGrasp++ B.1).
pub const TABLE_HALF_EXTENTS: [f32; 3] = [0.6, 0.6, 0.05];

/// A world holding the table, the hand and the object.
pub struct GraspWorld {
    /// The rapier world.
    pub physics: PhysicsWorld,
    /// The hand in it.
    pub hand: HandRig,
    /// The object body.
    pub object: RigidBodyHandle,
    /// The object's colliders.
    pub object_colliders: Vec<ColliderHandle>,
}

impl GraspWorld {
    /// Feeds every body's pose and velocity (bit patterns, in arena order) to `h`: the dynamic
    /// part of a task's state hash.
    pub fn hash_bodies(&self, h: &mut sha2::Sha256) {
        use sha2::Digest;
        for (_, b) in self.physics.bodies.iter() {
            let p = b.position();
            let v = b.linvel();
            let av = b.angvel();
            for x in [
                p.translation.x,
                p.translation.y,
                p.translation.z,
                p.rotation.x,
                p.rotation.y,
                p.rotation.z,
                p.rotation.w,
                v.x,
                v.y,
                v.z,
                av.x,
                av.y,
                av.z,
            ] {
                h.update(x.to_bits().to_le_bytes());
            }
        }
    }

    /// Builds a world with the hand at `palm_pose`, joints at `q`, and an object made
    /// of `object_parts` (colliders in the object frame) at `object_pose`.
    pub fn new(
        config: &PhysicsConfig,
        model: &HandModel,
        palm_pose: Pose,
        q: &[f32],
        object_parts: Vec<ColliderBuilder>,
        object_pose: Pose,
    ) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -config.gravity);
        let ip = &mut physics.integration_parameters;
        ip.dt = 1.0 / config.physics_hz;
        ip.num_solver_iterations = config.solver_iterations.max(1);
        ip.num_internal_pgs_iterations = config.pgs_iterations.max(1);
        ip.contact_softness = SpringCoefficients::new(
            config.contact_natural_frequency,
            config.contact_damping_ratio,
        );
        insert_table(&mut physics);
        let object = physics.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(object_pose)
                .can_sleep(false),
        );
        let groups = InteractionGroups::new(
            GROUP_OBJECT,
            GROUP_HAND | GROUP_TABLE,
            InteractionTestMode::And,
        );
        let object_colliders = object_parts
            .into_iter()
            .map(|c| physics.insert_collider(c.collision_groups(groups), Some(object)))
            .collect();
        let hand = HandRig::build(
            &mut physics,
            model,
            palm_pose,
            q,
            config.structure,
            config.actuators,
        );
        GraspWorld {
            physics,
            hand,
            object,
            object_colliders,
        }
    }

    /// Advances one physics step.
    pub fn step(&mut self) {
        self.physics.step();
    }

    /// Object pose in the world.
    pub fn object_pose(&self) -> Pose {
        *self.physics.bodies[self.object].position()
    }
}

/// The palm pose that faces the palm down (hand -y → world -z) with the fingers
/// pointing along world +x, the wrist at `wrist` (m).
pub fn palm_down_pose(wrist: Vector) -> Pose {
    // Columns: images of hand x, y, z = world y, z, x.
    let m = rapier3d::math::Matrix::from_cols(Vector::Y, Vector::Z, Vector::X);
    Pose::from_parts(wrist, Rotation::from_mat3(&m))
}

/// Drops `object` with `rotation` so its lowest point starts `drop_height` (m) above the table at
/// `xy` (m), on an empty table, and steps it (at `physics.physics_hz`, gravity `physics.gravity`)
/// until it has fallen at least half the drop height and rests (|v| < 1 mm/s, |ω| < 0.01 rad/s),
/// or for `max_steps`; returns its pose.
pub fn drop_onto_table(
    object: &crate::task::TaskObject,
    rotation: Rotation,
    xy: [f32; 2],
    drop_height: f32,
    physics_cfg: &PhysicsConfig,
    max_steps: usize,
) -> Pose {
    let z0 = -crate::task::lowest_z(&object.shape, rotation) + drop_height;
    let mut physics = PhysicsWorld::new();
    physics.gravity = Vector::new(0.0, 0.0, -physics_cfg.gravity);
    physics.integration_parameters.dt = 1.0 / physics_cfg.physics_hz;
    insert_table(&mut physics);
    let body = physics.insert_body(
        RigidBodyBuilder::dynamic().pose(Pose::from_parts(Vector::new(xy[0], xy[1], z0), rotation)),
    );
    physics.insert_collider(crate::env::object_collider(object), Some(body));
    for _ in 0..max_steps {
        physics.step();
        let b = &physics.bodies[body];
        if b.linvel().length() < 1e-3
            && b.angvel().length() < 1e-2
            && b.translation().z < z0 - 0.5 * drop_height
        {
            break;
        }
    }
    *physics.bodies[body].position()
}

/// Inserts the fixed table (top surface at z = 0, [`TABLE_HALF_EXTENTS`]) into `physics`.
pub fn insert_table(physics: &mut PhysicsWorld) {
    let [hx, hy, hz] = TABLE_HALF_EXTENTS;
    let table =
        physics.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -hz)));
    physics.insert_collider(
        ColliderBuilder::cuboid(hx, hy, hz)
            .friction(1.0)
            .collision_groups(InteractionGroups::new(
                GROUP_TABLE,
                GROUP_HAND | GROUP_OBJECT,
                InteractionTestMode::And,
            )),
        Some(table),
    );
}
