//! The exploration probe: what zero-mean Gaussian actions (PPO's exploration at its initial σ) do
//! to the hand root. A rig on which noise carries the wrist far from the object, or tumbles the
//! palm, makes PPO's exploration useless; this measures it for any actuation config.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::Vector;

use crate::env::GraspEnv;
use crate::error::Result;
use crate::observation::ACTION_DIM;
use crate::task::{Task, TaskObject};

/// Median and 95th percentile of a sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spread {
    /// Median.
    pub median: f32,
    /// 95th percentile (nearest rank).
    pub p95: f32,
}

impl Spread {
    /// The spread of `values` (zeros for an empty sample).
    pub fn of(values: &mut [f32]) -> Spread {
        if values.is_empty() {
            return Spread::default();
        }
        values.sort_by(f32::total_cmp);
        let at =
            |q: f32| values[((q * values.len() as f32).ceil() as usize).clamp(1, values.len()) - 1];
        Spread {
            median: at(0.5),
            p95: at(0.95),
        }
    }
}

/// What the probe measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ProbeReport {
    /// Episodes run.
    pub episodes: usize,
    /// Palm angular speed over all steps (rad/s).
    pub angular_speed: Spread,
    /// Angle of the palm normal from palm-down over all steps (degrees).
    pub tilt_deg: Spread,
    /// Largest angle from palm-down per episode (degrees).
    pub max_tilt_deg: Spread,
    /// Wrist distance from its start at the episode's end (m).
    pub final_drift: Spread,
    /// Largest wrist distance from its start per episode (m).
    pub max_drift: Spread,
}

/// The probe's action noise: every entry `σ ε_t` with `ε_t = ρ ε_{t−1} + √(1 − ρ²) ξ_t`,
/// `ξ_t ~ N(0, 1)` (fresh at each episode start), `ρ = root_rho` on the six root channels and
/// `finger_rho` on the fingers — PPO's exploration at its initial σ, white with both ρ = 0
/// (`ppo.root_noise_correlation` and `ppo.noise_correlation` of the trainer).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProbeNoise {
    /// Standard deviation of every entry (PPO's initial σ is 0.8).
    pub sigma: f32,
    /// Step-to-step correlation of the root channels' noise, in `[0, 1)`.
    pub root_rho: f32,
    /// Step-to-step correlation of the finger channels' noise, in `[0, 1)`.
    pub finger_rho: f32,
}

/// Runs `episodes` episodes of `task` on `env` under the actions of `noise` (clipped to [-1, 1]
/// by the env, as PPO's sampled actions are), seeded by `seed`.
pub fn exploration_probe(
    env: &mut GraspEnv,
    task: Task,
    object: &TaskObject,
    episodes: usize,
    noise: ProbeNoise,
    seed: u64,
) -> Result<ProbeReport> {
    let root_channels = ACTION_DIM - crate::observation::NUM_FINGER_JOINTS;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = |rng: &mut ChaCha8Rng| {
        // Box-Muller.
        let (u1, u2): (f32, f32) = (rng.random::<f32>().max(1e-12), rng.random());
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    };
    let (mut speed, mut tilt, mut max_tilt, mut final_drift, mut max_drift) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..episodes {
        env.reset(task, object);
        let start = palm(env).0;
        let (mut ep_tilt, mut ep_drift) = (0.0f32, 0.0f32);
        let mut eps = [0.0f32; ACTION_DIM];
        for t in 0..env.config().episode_length {
            for (j, e) in eps.iter_mut().enumerate() {
                let rho = if j < root_channels {
                    noise.root_rho
                } else {
                    noise.finger_rho
                };
                let xi = normal(&mut rng);
                *e = if t == 0 || rho == 0.0 {
                    xi
                } else {
                    rho * *e + (1.0 - rho * rho).sqrt() * xi
                };
            }
            let a: [f32; ACTION_DIM] = std::array::from_fn(|j| noise.sigma * eps[j]);
            env.step(&a)?;
            let (p, down, w) = palm(env);
            let t = down
                .dot(Vector::new(0.0, 0.0, -1.0))
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            let d = (p - start).length();
            speed.push(w);
            tilt.push(t);
            ep_tilt = ep_tilt.max(t);
            ep_drift = ep_drift.max(d);
        }
        final_drift.push((palm(env).0 - start).length());
        max_tilt.push(ep_tilt);
        max_drift.push(ep_drift);
    }
    Ok(ProbeReport {
        episodes,
        angular_speed: Spread::of(&mut speed),
        tilt_deg: Spread::of(&mut tilt),
        max_tilt_deg: Spread::of(&mut max_tilt),
        final_drift: Spread::of(&mut final_drift),
        max_drift: Spread::of(&mut max_drift),
    })
}

/// The wrist position, the palm normal (the hand's −y axis) in the world, and the palm's angular
/// speed.
fn palm(env: &GraspEnv) -> (Vector, Vector, f32) {
    let w = env.world().expect("reset first");
    let rb = &w.physics.bodies[w.hand.bodies[0]];
    let down = rb.position().rotation * Vector::new(0.0, -1.0, 0.0);
    (rb.translation(), down, rb.angvel().length())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_uses_nearest_rank() {
        let mut v: Vec<f32> = (1..=100).rev().map(|i| i as f32).collect();
        assert_eq!(
            Spread::of(&mut v),
            Spread {
                median: 50.0,
                p95: 95.0
            }
        );
        assert_eq!(Spread::of(&mut []), Spread::default());
    }
}
