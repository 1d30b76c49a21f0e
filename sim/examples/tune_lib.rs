//! The `unidex rollout` loop on the procedural library with scripted-grasp and actuator
//! parameters from the command line (key=value ...), for tuning. `v` prints every episode.
use rand::{Rng, SeedableRng};
use std::sync::Arc;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::{Category, LibraryConfig, ObjectLibrary, Split};
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::task::{Task, TaskObject};
use unidex_sim::{EnvConfig, GraspEnv};

fn main() {
    let mut cfg = EnvConfig::default();
    let mut pol0 = ScriptedGrasp::default();
    let (mut n, mut seeds, mut verbose) = (40usize, vec![1u64, 2, 3], false);
    let mut only: Option<(u64, usize)> = None;
    let mut ha_range = (0.0f32, 1.0f32);
    for a in std::env::args().skip(1) {
        let (k, v) = a.split_once('=').unwrap_or((a.as_str(), ""));
        let f: Vec<f32> = v
            .split(',')
            .filter(|s| !s.is_empty())
            .map(|s| s.parse().unwrap())
            .collect();
        match k {
            "n" => n = f[0] as usize,
            "seeds" => seeds = f.iter().map(|&s| s as u64).collect(),
            "v" => verbose = true,
            "only" => only = Some((f[0] as u64, f[1] as usize)),
            "ox" => pol0.wrist_offset_x = f[0],
            "ohx" => pol0.wrist_offset_per_hx = f[0],
            "oy" => pol0.wrist_offset_y = f[0],
            "press" => pol0.press_depth = f[0],
            "close" => pol0.close_steps = f[0] as usize,
            "lift" => pol0.lift_steps = f[0] as usize,
            "app" => pol0.approach_steps = f[0] as usize,
            "desc" => pol0.descend_steps = f[0] as usize,
            "kp" => pol0.kp = f[0],
            "kd" => pol0.kd = f[0],
            "th" => pol0.thumb.copy_from_slice(&f),
            "fi" => pol0.fingers.copy_from_slice(&f),
            "mph" => pol0.mcp_per_half = f[0],
            "reach" => pol0.thumb_reach = f[0],
            "spread" => pol0.spread = f[0],
            "ha" => ha_range = (f[0], f[1]),
            "yawm" => pol0.yaw_margin = f[0],
            "clear" => pol0.approach_clearance = f[0],
            "pgs" => cfg.physics.pgs_iterations = f[0] as usize,
            "stiff" => cfg.physics.actuators.finger_stiffness = f[0],
            "damp" => cfg.physics.actuators.finger_damping = f[0],
            "force" => cfg.physics.actuators.root_max_force = f[0],
            "torque" => cfg.physics.actuators.root_max_torque = f[0],
            _ => panic!("unknown {k}"),
        }
    }
    let model = Arc::new(
        HandModel::from_urdf_file(&unidex_sim::config::asset_path(&cfg.hand_urdf)).unwrap(),
    );
    let cats = [Category::Box, Category::Cylinder, Category::Sphere];
    let cache = unidex_sim::objects::default_cache_dir();
    let mut env = GraspEnv::new(cfg, model);
    let mut total = 0;
    let mut total_n = 0;
    let mut line = String::new();
    for &seed in &seeds {
        let lib = ObjectLibrary::generate(&LibraryConfig {
            seed,
            ..Default::default()
        })
        .unwrap();
        let pool: Vec<_> = lib
            .split(Split::Train)
            .filter(|s| s.category.is_some_and(|c| cats.contains(&c)))
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut ok = 0;
        let mut cnt = 0;
        for k in 0..n {
            let spec = pool[rng.random_range(0..pool.len())];
            let object = TaskObject::from_spec(spec, Some(&cache)).unwrap();
            let task = Task::random(0, &mut rng);
            let trace = only == Some((seed, k));
            if only.is_some() && !trace {
                continue;
            }
            let mut obs = env.reset(task, &object);
            let mut pol = pol0;
            pol.reset(&env);
            let ha = pol.grasp_frame().1;
            if ha < ha_range.0 || ha > ha_range.1 {
                continue;
            }
            cnt += 1;
            let o0 = [obs[191], obs[192], obs[193]];
            let mut zs = [0.0f32; 3];
            let mut success = false;
            for t in 0..env.config().episode_length {
                let a = pol.act(&env, &obs, t);
                let (r, o) = env.step(&a).unwrap();
                obs = o;
                success = r.success;
                if trace && t % 10 == 9 {
                    let (yaw, _) = pol.grasp_frame();
                    let (c, sn) = (yaw.cos(), yaw.sin());
                    let rel = |i: usize| {
                        let d = [
                            obs[i] - obs[191],
                            obs[i + 1] - obs[192],
                            obs[i + 2] - obs[193],
                        ];
                        format!(
                            "({:.3},{:.3},{:.3})",
                            c * d[0] + sn * d[1],
                            -sn * d[0] + c * d[1],
                            d[2]
                        )
                    };
                    let tips: Vec<String> = (0..5).map(|j| rel(60 + 3 * j)).collect();
                    println!(
                        "t={t} wrist={} tips={} obj=({:.3},{:.3},{:.3})",
                        rel(155),
                        tips.join(" "),
                        obs[191],
                        obs[192],
                        obs[193]
                    );
                }
                match t {
                    109 => zs[0] = obs[193] - o0[2],
                    159 => zs[1] = obs[193] - o0[2],
                    _ => {}
                }
            }
            zs[2] = obs[193] - o0[2];
            ok += success as usize;
            if verbose || !success {
                let w = env.world().unwrap();
                let (mut lo, mut hi) = (
                    rapier3d::math::Vector::splat(f32::MAX),
                    rapier3d::math::Vector::splat(f32::MIN),
                );
                for &c in &w.object_colliders {
                    let a = w.physics.colliders[c].compute_aabb();
                    lo = lo.min(a.mins);
                    hi = hi.max(a.maxs);
                }
                let (yaw, ha) = pol.grasp_frame();
                let h = 0.5 * (hi - lo);
                println!(
                    "s{seed} ep{k} {:<14} ok={success} half=({:.3},{:.3},{:.3}) m={:.3} mu={:.2} z0={:.3} yaw={:.0} ha={ha:.3} dz@109={:.3} dz@159={:.3} dz@end={:.3} dxy=({:.3},{:.3})",
                    object.name,
                    h.x,
                    h.y,
                    h.z,
                    object.mass,
                    object.friction,
                    o0[2],
                    yaw.to_degrees(),
                    zs[0],
                    zs[1],
                    zs[2],
                    obs[191] - o0[0],
                    obs[192] - o0[1],
                );
            }
        }
        total += ok;
        total_n += cnt;
        line += &format!("seed {seed}: {ok}/{cnt}  ");
    }
    println!("{line} total {total}/{total_n}");
}
