//! scripted_check with policy parameters from the command line (key=value ...), for tuning.
use rand::{Rng, SeedableRng};
use rapier3d::parry::shape::SharedShape;
use std::sync::Arc;
use unidex_sim::hand::HandModel;
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::task::{Task, TaskObject};
use unidex_sim::{EnvConfig, GraspEnv};

fn main() {
    let mut cfg = EnvConfig::default();
    let mut pol0 = ScriptedGrasp::default();
    let mut n = 10usize;
    let mut verbose = false;
    for a in std::env::args().skip(1) {
        let (k, v) = a.split_once('=').unwrap_or((a.as_str(), ""));
        let f: Vec<f32> = v
            .split(',')
            .filter(|s| !s.is_empty())
            .map(|s| s.parse().unwrap())
            .collect();
        match k {
            "n" => n = f[0] as usize,
            "v" => verbose = true,
            "ox" => pol0.wrist_offset_x = f[0],
            "ohx" => pol0.wrist_offset_per_hx = f[0],
            "oy" => pol0.wrist_offset_y = f[0],
            "press" => pol0.press_depth = f[0],
            "close" => pol0.close_steps = f[0] as usize,
            "lift" => pol0.lift_steps = f[0] as usize,
            "app" => pol0.approach_steps = f[0] as usize,
            "desc" => pol0.descend_steps = f[0] as usize,
            "th" => pol0.thumb.copy_from_slice(&f),
            "fi" => pol0.fingers.copy_from_slice(&f),
            "mph" => pol0.mcp_per_half = f[0],
            "reach" => pol0.thumb_reach = f[0],
            "yawm" => pol0.yaw_margin = f[0],
            "clear" => pol0.approach_clearance = f[0],
            "pgs" => cfg.physics.pgs_iterations = f[0] as usize,
            "stiff" => cfg.physics.actuators.finger_stiffness = f[0],
            _ => panic!("unknown {k}"),
        }
    }
    let model = Arc::new(
        HandModel::from_urdf_file(&unidex_sim::config::asset_path(&cfg.hand_urdf)).unwrap(),
    );
    let mut env = GraspEnv::new(cfg, model);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let t0 = std::time::Instant::now();
    let mut steps = 0;
    let mut line = String::new();
    for kind in ["box", "cylinder", "sphere"] {
        let mut ok = 0;
        for i in 0..n {
            let s: f32 = rng.random_range(0.025..0.04);
            let shape = match kind {
                "box" => SharedShape::cuboid(
                    s,
                    rng.random_range(0.025..0.045),
                    rng.random_range(0.025..0.04),
                ),
                "cylinder" => SharedShape::cylinder(rng.random_range(0.03..0.06), s),
                _ => SharedShape::ball(s),
            };
            let obj = TaskObject {
                name: format!("{kind}{i}"),
                category: kind.into(),
                shape,
                mass: 0.1,
                friction: 1.0,
                content_hash: [i as u8; 32],
            };
            let task = Task::random(0, &mut rng);
            let mut obs = env.reset(task, &obj);
            let mut pol = pol0;
            pol.reset(&env);
            let mut success = false;
            let mut zmax = 0.0f32;
            let o0 = [obs[191], obs[192], obs[193]];
            let mut d75 = [0.0f32; 3];
            let mut d110 = [0.0f32; 3];
            for t in 0..200 {
                let a = pol.act(&env, &obs, t);
                let (r, o) = env.step(&a).unwrap();
                obs = o;
                steps += 1;
                success = r.success;
                if t == 110 {
                    zmax = obs[193];
                }
                if t == 74 {
                    for k in 0..3 {
                        d75[k] = obs[191 + k] - o0[k];
                    }
                }
                if t == 109 {
                    for k in 0..3 {
                        d110[k] = obs[191 + k] - o0[k];
                    }
                }
            }
            ok += success as usize;
            if verbose {
                let w = env.world().unwrap();
                let a = w.physics.colliders[w.object_colliders[0]].compute_aabb();
                let (yaw, ha) = pol.grasp_frame();
                println!("{kind}{i} yaw={:.0} ha={ha:.3} d75=({:.3},{:.3},{:.3}) d110=({:.3},{:.3},{:.3})", yaw.to_degrees(), d75[0], d75[1], d75[2], d110[0], d110[1], d110[2]);
                println!("   {kind}{i} half=({:.3},{:.3},{:.3}) ok={success} obj=({:.3},{:.3},{:.3}) z@110={zmax:.3} target={:.3}", 0.5*(a.maxs.x-a.mins.x), 0.5*(a.maxs.y-a.mins.y), 0.5*(a.maxs.z-a.mins.z), obs[191], obs[192], obs[193], env.target().z);
            }
        }
        line += &format!("{kind}: {ok}/{n}  ");
    }
    println!(
        "{line} {:.0} steps/s",
        steps as f64 / t0.elapsed().as_secs_f64()
    );
}
