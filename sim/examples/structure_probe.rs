//! Measures control steps/s and grasp hold for each [`HandStructure`].
//! `cargo run --release -p unidex-sim --example structure_probe`
use std::time::Instant;

use rapier3d::math::{Pose, Vector};
use rapier3d::prelude::*;
use unidex_sim::hand::{HandModel, HandStructure};
use unidex_sim::world::{palm_down_pose, GraspWorld, PhysicsConfig};

fn run(
    model: &HandModel,
    cfg: &PhysicsConfig,
    obj: ColliderBuilder,
    obj_z: f32,
    top: f32,
    verbose: bool,
) -> (f64, f32, f32) {
    let wrist0 = Vector::new(-0.07, 0.0, top + 0.011 + 0.06);
    let mut w = GraspWorld::new(
        cfg,
        model,
        palm_down_pose(wrist0),
        &[],
        vec![obj],
        Pose::from_translation(Vector::new(0.0, 0.0, obj_z)),
    );
    let n = 480; // 4 s at 120 Hz
    let t = Instant::now();
    let mut max_err = 0.0f32;
    for s in 0..n {
        let time = s as f32 / 120.0;
        // phases: descend 0-1 s, close 1-2 s, lift 2-4 s
        let close = ((time - 1.0) / 0.6).clamp(0.0, 1.0);
        let z = if time < 1.0 {
            wrist0.z - 0.05 * time
        } else if time < 2.0 {
            wrist0.z - 0.05
        } else {
            wrist0.z - 0.05 + 0.2 * ((time - 2.0) / 1.5).min(1.0)
        };
        let target = Vector::new(wrist0.x, 0.0, z);
        let rb = &w.physics.bodies[w.hand.bodies[0]];
        let f = (200.0 * (target - rb.translation()) - 20.0 * rb.linvel())
            .clamp_length_max(cfg.actuators.root_max_force);
        let rot_err = (rb.position().rotation * palm_down_pose(Vector::ZERO).rotation.inverse())
            .to_scaled_axis();
        let tq =
            (-1.0 * rot_err - 0.05 * rb.angvel()).clamp_length_max(cfg.actuators.root_max_torque);
        for j in 0..model.joints.len() {
            let jt = &model.joints[j];
            let frac = match jt.name.as_str() {
                "THJ5" => 1.0 - 0.0 * close, // opposition
                "THJ4" => 0.9 * close,
                "THJ2" => 0.5,
                n if n.ends_with("J4") => 0.5,
                n if n.ends_with("J3") || n.ends_with("J2") || n.ends_with("J1") => {
                    0.15 + 0.7 * close
                }
                _ => 0.5 * close,
            };
            let tgt = jt.lower + frac * (jt.upper - jt.lower);
            w.hand.set_joint_target(&mut w.physics, j, tgt);
            if time > 3.0 {
                let _ = tgt;
            }
        }
        if time > 2.5 {
            let q = w.hand.joint_angle(&w.physics, model, 2);
            max_err = max_err.max((q - w.hand.joint_angle(&w.physics, model, 2)).abs());
        }
        w.hand.apply_root_wrench(&mut w.physics, f, tq);
        w.step();
        if verbose && s % 60 == 0 {
            let p = w.object_pose().translation;
            let palm = w.physics.bodies[w.hand.bodies[0]].translation();
            let tips: Vec<String> = model
                .fingertips
                .iter()
                .map(|tp| {
                    let b = &w.physics.bodies[w.hand.bodies[tp.body]];
                    let x = b.position() * tp.local;
                    format!("({:.3},{:.3},{:.3})", x.x, x.y, x.z)
                })
                .collect();
            println!("tips {}", tips.join(" "));
            println!(
                "t={time:.2} obj=({:.3},{:.3},{:.3}) palm=({:.3},{:.3},{:.3})",
                p.x, p.y, p.z, palm.x, palm.y, palm.z
            );
        }
    }
    let dt = t.elapsed().as_secs_f64();
    (n as f64 / dt / 2.0, w.object_pose().translation.z, max_err)
}

fn main() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/hands/unidex_hand.urdf");
    let model = HandModel::from_urdf_file(&path).unwrap();
    println!(
        "hand: {} bodies, {} joints, mass {:.3} kg",
        model.bodies.len(),
        model.joints.len(),
        model.total_mass()
    );
    let verbose = std::env::args().any(|a| a == "-v");
    for structure in [HandStructure::FingerMultibodies] {
        for pgs in [4usize] {
            let cfg = PhysicsConfig {
                structure,
                pgs_iterations: pgs,
                ..Default::default()
            };
            let objs = [
                (
                    "cube6",
                    ColliderBuilder::cuboid(0.03, 0.03, 0.03),
                    0.03,
                    0.06,
                ),
                (
                    "cyl",
                    ColliderBuilder::cylinder(0.04, 0.03).rotation(Vector::new(
                        std::f32::consts::FRAC_PI_2,
                        0.0,
                        0.0,
                    )),
                    0.04,
                    0.08,
                ),
                ("ball", ColliderBuilder::ball(0.035), 0.035, 0.07),
            ];
            for (name, c, z, top) in objs {
                let (sps, oz, _) = run(
                    &model,
                    &cfg,
                    c.density(400.0).friction(1.0),
                    z,
                    top,
                    verbose,
                );
                println!("{structure:?} pgs={pgs} {name}: {sps:.0} control steps/s; final obj z={oz:.3} (start {z:.3})");
            }
        }
    }
}
