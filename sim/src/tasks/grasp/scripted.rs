//! A scripted top-down grasp (approach, descend, close, lift) that uses the
//! privileged object state. It is the built-in demo policy and a physics check:
//! if it cannot lift boxes, cylinders and spheres, the hand or contacts are wrong.
//!
//! Strategy: the hand yaws about world z so that its fingers point across the
//! object's narrowest horizontal extent (read from the collider shapes at reset),
//! the palm comes down on the object's top with the fingers on its far side and
//! the thumb (pre-shaped under the palm: THJ5 at its lower limit, THJ4 near its
//! upper, THJ1 flexed) against its near side. The wrist offset, the finger MCP
//! closure and the wrist height (so the thumb tip clears the table) adapt to the
//! object's size. The fingers hook the far side while the thumb swings (THJ2)
//! toward them, then the hand lifts along a smooth ramp to the target and holds.

use rapier3d::math::{Rotation, Vector};

use crate::env::{finger_action, GraspEnv};
use crate::observation::{layout, ACTION_DIM, OBS_DIM};
use crate::world::palm_down_pose;

/// Gains, posture and timing of the scripted grasp (control steps at 60 Hz).
#[derive(Clone, Copy, Debug)]
pub struct ScriptedGrasp {
    /// Wrist offset from the object centre along the finger direction (m), for an object of zero half extent.
    pub wrist_offset_x: f32,
    /// Extra wrist offset along the fingers per metre of the object's half extent along them.
    pub wrist_offset_per_hx: f32,
    /// Wrist offset from the object centre toward the thumb side (m).
    pub wrist_offset_y: f32,
    /// Clearance of the palm above the object top during the approach (m).
    pub approach_clearance: f32,
    /// How far the palm underside presses below the object top at the grasp (m).
    pub press_depth: f32,
    /// Steps of the approach phase.
    pub approach_steps: usize,
    /// Steps of the descent phase.
    pub descend_steps: usize,
    /// Steps of the closing phase.
    pub close_steps: usize,
    /// Steps of the lift ramp.
    pub lift_steps: usize,
    /// Root position gain (N/m).
    pub kp: f32,
    /// Root damping (N s/m).
    pub kd: f32,
    /// Thumb joint fractions of range: THJ5, THJ4, THJ3, THJ1 (held), THJ2 open and closed.
    pub thumb: [f32; 6],
    /// Finger fractions: MCP (J3) open, MCP closed (for a 3.5 cm half extent), PIP (J2) closed, abduction (J4).
    pub fingers: [f32; 4],
    /// Change of the closed MCP fraction per metre of object half extent along the fingers
    /// beyond 3.5 cm (negative: larger objects get straighter fingers that reach around them).
    pub mcp_per_half: f32,
    /// Lowest wrist height above the object's bottom (m), so the thumb tip clears the table.
    pub thumb_reach: f32,
    /// Finger spread: abduction fraction added to FFJ4, subtracted from LFJ4 (half of it from RFJ4), so the fingers fan out.
    pub spread: f32,
    /// A yawed hand is used only when it narrows the object's half extent along the fingers by more than this (m).
    pub yaw_margin: f32,
    /// 0 (default): the phases follow the control step alone. Positive: the descent starts as soon
    /// as the wrist is within this distance (m) of the approach point, and not before, and every
    /// later phase keeps its length from there; the phase then depends on the state the hand
    /// reached rather than on the clock, which a policy that sees only the state can imitate.
    pub approach_tolerance: f32,
    descent_shift: Option<isize>,
    lift_start: Option<Vector>,
    yaw: f32,
    object_bottom: f32,
    object_top: f32,
    object_half: Vector,
    half_along: f32,
}

impl Default for ScriptedGrasp {
    fn default() -> Self {
        ScriptedGrasp {
            wrist_offset_x: -0.0592,
            wrist_offset_per_hx: -1.2,
            wrist_offset_y: 0.0,
            approach_clearance: 0.03,
            press_depth: 0.004,
            approach_steps: 45,
            descend_steps: 30,
            close_steps: 44,
            lift_steps: 50,
            kp: 200.0,
            kd: 20.0,
            thumb: [0.0, 0.974, 0.707, 1.0, 0.511, 0.627],
            fingers: [0.0, 0.388, 1.0, 0.534],
            mcp_per_half: -12.0,
            thumb_reach: 0.06,
            spread: 0.18,
            yaw_margin: 0.005,
            approach_tolerance: 0.0,
            descent_shift: None,
            lift_start: None,
            yaw: 0.0,
            object_bottom: 0.0,
            object_top: 0.0,
            object_half: Vector::ZERO,
            half_along: 0.0,
        }
    }
}

/// Palm half thickness of the unidex hand (m): the palm underside is this far below the wrist.
const PALM_HALF_THICKNESS: f32 = 0.011;

impl ScriptedGrasp {
    /// Starts a new episode: reads the object's top height and extents from the world.
    pub fn reset(&mut self, env: &GraspEnv) {
        let w = env.world().expect("reset the env first");
        let (mut lo, mut hi) = (Vector::splat(f32::MAX), Vector::splat(f32::MIN));
        for &c in &w.object_colliders {
            let a = w.physics.colliders[c].compute_aabb();
            lo = lo.min(a.mins);
            hi = hi.max(a.maxs);
        }
        self.object_top = hi.z;
        self.object_bottom = lo.z;
        self.object_half = 0.5 * (hi - lo);
        // Grasp across the narrowest horizontal extent: try hand yaws in [-90, 90) degrees (5 degree steps)
        // and keep the one with the smallest object half extent along the fingers; yaw 0
        // wins unless another is narrower by `yaw_margin`.
        self.yaw = 0.0;
        self.half_along = self.object_half.x;
        for k in -18i32..18 {
            let yaw = k as f32 * std::f32::consts::PI / 36.0;
            let inv = Rotation::from_rotation_z(-yaw);
            let mut hx = 0.0f32;
            for &c in &w.object_colliders {
                let col = &w.physics.colliders[c];
                let pose = rapier3d::math::Pose::from_rotation(inv) * *col.position();
                let a = col.shape().compute_aabb(&pose);
                hx = hx.max(0.5 * (a.maxs.x - a.mins.x));
            }
            if hx + self.yaw_margin < self.half_along {
                self.half_along = hx;
                self.yaw = yaw;
            }
        }
        self.lift_start = None;
        self.descent_shift = None;
    }

    /// Hand yaw about world z chosen at reset (rad) and the object half extent along the fingers (m).
    pub fn grasp_frame(&self) -> (f32, f32) {
        (self.yaw, self.half_along)
    }

    /// The action for the current observation at control step `t`.
    pub fn act(&mut self, env: &GraspEnv, obs: &[f32; OBS_DIM], t: usize) -> [f32; ACTION_DIM] {
        let v3 = |r: std::ops::Range<usize>| {
            Vector::new(obs[r.start], obs[r.start + 1], obs[r.start + 2])
        };
        let obj = v3(layout::OBJ_POS);
        let wrist = v3(layout::ROOT_POS);
        let above = self.object_top + PALM_HALF_THICKNESS;
        let (t_app, t_desc, t_close) = (
            self.approach_steps,
            self.approach_steps + self.descend_steps,
            self.approach_steps + self.descend_steps + self.close_steps,
        );
        let grasp_z = (above - self.press_depth).max(self.object_bottom + self.thumb_reach);
        let yaw_rot = Rotation::from_rotation_z(self.yaw);
        // Finger direction u and thumb direction v in the world (hand z and x).
        let (u, v) = (yaw_rot * Vector::X, yaw_rot * Vector::Y);
        let half_along = self.half_along;
        let g = obj
            + u * (self.wrist_offset_x + self.wrist_offset_per_hx * half_along)
            + v * self.wrist_offset_y;
        let (gx, gy) = (g.x, g.y);
        let approach = Vector::new(gx, gy, above + self.approach_clearance);
        let t = if self.approach_tolerance > 0.0 {
            if self.descent_shift.is_none() && (wrist - approach).length() < self.approach_tolerance
            {
                self.descent_shift = Some(t_app as isize - t as isize);
            }
            match self.descent_shift {
                Some(shift) => (t as isize + shift).max(0) as usize,
                None => t.min(t_app.saturating_sub(1)),
            }
        } else {
            t
        };
        let target = if t < t_app {
            Vector::new(gx, gy, above + self.approach_clearance)
        } else if t < t_desc {
            let s = (t - t_app) as f32 / self.descend_steps as f32;
            Vector::new(
                gx,
                gy,
                above + self.approach_clearance * (1.0 - s) - self.press_depth * s,
            )
        } else if t < t_close {
            Vector::new(gx, gy, grasp_z)
        } else {
            // The object follows a smooth ramp from where it was at the first lift step to
            // the target; the wrist is steered by the object's error from it.
            let start = *self.lift_start.get_or_insert(obj);
            let s = ((t - t_close) as f32 / self.lift_steps as f32).min(1.0);
            let s = s * s * (3.0 - 2.0 * s);
            let desired = start * (1.0 - s) + env.target() * s;
            wrist + (desired - obj)
        };
        // Root wrench from a PD law on the wrist pose, normalised to the actuator limits.
        let act = env.config().physics.actuators;
        let linvel = {
            let w = env.world().expect("reset first");
            w.physics.bodies[w.hand.bodies[0]].linvel()
        };
        let f = (self.kp * (target - wrist) - self.kd * linvel) / act.root_max_force;
        let rot = Rotation::from_mat3(&rapier3d::math::Matrix::from_cols(
            Vector::new(
                obs[layout::ROOT_ROT.start],
                obs[layout::ROOT_ROT.start + 3],
                obs[layout::ROOT_ROT.start + 6],
            ),
            Vector::new(
                obs[layout::ROOT_ROT.start + 1],
                obs[layout::ROOT_ROT.start + 4],
                obs[layout::ROOT_ROT.start + 7],
            ),
            Vector::new(
                obs[layout::ROOT_ROT.start + 2],
                obs[layout::ROOT_ROT.start + 5],
                obs[layout::ROOT_ROT.start + 8],
            ),
        ));
        let err =
            (rot * (yaw_rot * palm_down_pose(Vector::ZERO).rotation).inverse()).to_scaled_axis();
        let angvel = {
            let w = env.world().expect("reset first");
            w.physics.bodies[w.hand.bodies[0]].angvel()
        };
        let tq = (-1.0 * err - 0.05 * angvel) / act.root_max_torque;
        let (f, tq) = if act.root_control == crate::hand::RootControl::Target {
            // The actions move the env's wrist target: step it toward this step's wrist goal and
            // the palm-down, yawed orientation within one control step.
            let dt = 1.0 / env.config().control_hz;
            let now = env.root_target();
            let lin = (target - now.translation) / (act.root_target_speed * dt);
            let want = yaw_rot * palm_down_pose(Vector::ZERO).rotation;
            let mut turn = want * now.rotation.inverse();
            if turn.w < 0.0 {
                turn = -turn;
            }
            (lin, turn.to_scaled_axis() / (act.root_target_rate * dt))
        } else {
            (f, tq)
        };
        let mut a = [0.0f32; ACTION_DIM];
        for (i, v) in [f.x, f.y, f.z, tq.x, tq.y, tq.z].into_iter().enumerate() {
            a[i] = v.clamp(-1.0, 1.0);
        }
        let close = if t < t_desc {
            0.0
        } else {
            ((t - t_desc) as f32 / (0.6 * self.close_steps as f32)).min(1.0)
        };
        let [th5, th4, th3, th1, th2o, th2c] = self.thumb;
        let [m0, m1, p1, ab] = self.fingers;
        let m1 = (m1 + self.mcp_per_half * (self.half_along - 0.035)).clamp(0.0, 1.0);
        let spread = self.spread;
        for (j, joint) in env.model().joints.iter().enumerate() {
            let frac = match joint.name.as_str() {
                "THJ5" => th5,
                "THJ4" => th4,
                "THJ3" => th3,
                "THJ2" => th2o + (th2c - th2o) * close,
                "THJ1" => th1,
                "LFJ5" => 0.0,
                "FFJ4" => (ab + spread).clamp(0.0, 1.0),
                "RFJ4" => (ab - 0.5 * spread).clamp(0.0, 1.0),
                "LFJ4" => (ab - spread).clamp(0.0, 1.0),
                n if n.ends_with("J4") => ab,
                n if n.ends_with("J3") => m0 + (m1 - m0) * close,
                n if n.ends_with("J2") => p1 * close,
                _ => 0.0,
            };
            let q = joint.lower + frac * (joint.upper - joint.lower);
            a[6 + j] = finger_action(q, joint.lower, joint.upper);
        }
        a
    }
}
