//! Shared fixtures: a seeded RNG, random f32 policies exported to blobs, and hand limits.
#![allow(dead_code, clippy::needless_range_loop)]

pub mod diffusion;

use unidex_runtime::blob::{write_blob, BlobSpec, LayerSpec, Layout};
use unidex_runtime::{Activation, SafetyLimits, Workspace};

/// The paper's MLP: ~300 observations → 1024, 1024, 512, 512 → 24 actions, ELU.
pub const PAPER_DIMS: [usize; 6] = [300, 1024, 1024, 512, 512, 24];
/// A small network with the same action width, for fast tests.
pub const SMALL_DIMS: [usize; 4] = [48, 64, 64, 24];
/// Action width of the grasping hand (6 root DOF + 18 finger joints).
pub const N_ACT: usize = 24;

/// SplitMix64 (Steele, Lea & Flood 2014): tiny, seedable, identical everywhere.
#[derive(Clone, Debug)]
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// An f32 policy owned by the test, with everything a `BlobSpec` borrows.
pub struct Policy {
    pub dims: Vec<usize>,
    pub weights: Vec<Vec<f32>>,
    pub biases: Vec<Vec<f32>>,
    pub acts: Vec<Activation>,
    pub obs_mean: Vec<f32>,
    pub obs_std: Vec<f32>,
    pub obs_min: Vec<f32>,
    pub obs_max: Vec<f32>,
    pub action_scale: Vec<f32>,
    pub action_offset: Vec<f32>,
    pub joint_min: Vec<f32>,
    pub joint_max: Vec<f32>,
    pub calibration: Vec<f32>,
}

impl Policy {
    /// A random ELU MLP with the given widths (seeded; weights ~ U(-√3/√n, √3/√n)).
    pub fn random(dims: &[usize], seed: u64) -> Policy {
        let mut rng = Rng(seed);
        let n_obs = dims[0];
        let n_act = *dims.last().unwrap();
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        let mut acts = Vec::new();
        for l in 0..dims.len() - 1 {
            let (n_in, n_out) = (dims[l], dims[l + 1]);
            // Variance-preserving init (hidden), a smaller output layer as trained policies have.
            let gain = if l + 2 < dims.len() { 1.2 } else { 0.5 };
            let a = 3f32.sqrt() * gain / (n_in as f32).sqrt();
            weights.push((0..n_in * n_out).map(|_| rng.range(-a, a)).collect());
            biases.push((0..n_out).map(|_| rng.range(-0.1, 0.1)).collect());
            acts.push(if l + 2 < dims.len() {
                Activation::Elu
            } else {
                Activation::Identity
            });
        }
        let obs_mean: Vec<f32> = (0..n_obs).map(|_| rng.range(-1.0, 1.0)).collect();
        let obs_std: Vec<f32> = (0..n_obs).map(|_| rng.range(0.2, 2.0)).collect();
        let obs_min = obs_mean
            .iter()
            .zip(&obs_std)
            .map(|(m, s)| m - 20.0 * s)
            .collect();
        let obs_max = obs_mean
            .iter()
            .zip(&obs_std)
            .map(|(m, s)| m + 20.0 * s)
            .collect();
        let limits = hand_limits();
        let joint_min = limits.position_min.to_vec();
        let joint_max = limits.position_max.to_vec();
        let action_scale = joint_min
            .iter()
            .zip(&joint_max)
            .map(|(a, b)| 0.5 * (b - a))
            .collect();
        let action_offset = joint_min
            .iter()
            .zip(&joint_max)
            .map(|(a, b)| 0.5 * (b + a))
            .collect();
        assert_eq!(n_act, N_ACT);
        let mut calibration = Vec::new();
        for _ in 0..64 {
            for i in 0..n_obs {
                calibration.push(obs_mean[i] + obs_std[i] * rng.range(-3.0, 3.0));
            }
        }
        Policy {
            dims: dims.to_vec(),
            weights,
            biases,
            acts,
            obs_mean,
            obs_std,
            obs_min,
            obs_max,
            action_scale,
            action_offset,
            joint_min,
            joint_max,
            calibration,
        }
    }

    pub fn layers(&self) -> Vec<LayerSpec<'_>> {
        (0..self.dims.len() - 1)
            .map(|l| LayerSpec {
                n_in: self.dims[l],
                n_out: self.dims[l + 1],
                weights: &self.weights[l],
                bias: &self.biases[l],
                activation: self.acts[l],
            })
            .collect()
    }

    pub fn spec<'a>(&'a self, layers: &'a [LayerSpec<'a>]) -> BlobSpec<'a> {
        BlobSpec {
            layers,
            obs_mean: &self.obs_mean,
            obs_std: &self.obs_std,
            obs_clip: 5.0,
            obs_min: &self.obs_min,
            obs_max: &self.obs_max,
            action_scale: &self.action_scale,
            action_offset: &self.action_offset,
            joint_min: &self.joint_min,
            joint_max: &self.joint_max,
            calibration: &self.calibration,
        }
    }

    /// Export to a blob.
    pub fn blob(&self) -> Vec<u8> {
        let layers = self.layers();
        let spec = self.spec(&layers);
        let layout = Layout::new(&self.dims).unwrap();
        let mut buf = vec![0u8; layout.total];
        let n = write_blob(&spec, &mut buf).expect("export");
        assert_eq!(n, layout.total);
        buf
    }

    /// A plausible observation (within ±3 std of the mean).
    pub fn observation(&self, rng: &mut Rng) -> Vec<f32> {
        (0..self.dims[0])
            .map(|i| self.obs_mean[i] + self.obs_std[i] * rng.range(-3.0, 3.0))
            .collect()
    }
}

/// Limits of a 24-DOF hand: root x, y, z (m), root roll/pitch/yaw (rad), 18 finger joints (rad).
pub fn hand_limits() -> SafetyLimits<N_ACT> {
    let mut pmin = [0f32; N_ACT];
    let mut pmax = [0f32; N_ACT];
    let mut vmax = [0f32; N_ACT];
    let mut amax = [0f32; N_ACT];
    for j in 0..N_ACT {
        if j < 3 {
            (pmin[j], pmax[j], vmax[j], amax[j]) = (-0.5, 0.5, 0.5, 5.0);
        } else if j < 6 {
            (pmin[j], pmax[j], vmax[j], amax[j]) = (-3.0, 3.0, 2.0, 20.0);
        } else {
            (pmin[j], pmax[j], vmax[j], amax[j]) = (-0.3, 1.6, 4.0, 60.0);
        }
    }
    let mut limits = SafetyLimits::new(pmin, pmax, vmax, amax)
        .with_workspace(Workspace {
            axes: [0, 1, 2],
            min: [-0.4, -0.4, 0.05],
            max: [0.4, 0.4, 0.45],
        })
        .with_cartesian_speed(0.4)
        .with_effort([20.0; N_ACT], [200.0; N_ACT], [2.0; N_ACT]);
    let mut safe = [0f32; N_ACT];
    safe[2] = 0.3;
    limits = limits.with_safe_pose(safe, [0.1; N_ACT]);
    // Distal joint of each finger may not exceed its middle joint by more than 0.2 rad.
    for f in 0..6 {
        let mid = 6 + 3 * f + 1;
        limits = limits.with_coupling(unidex_runtime::Coupling {
            i: (mid + 1) as u16,
            j: mid as u16,
            a_i: 1.0,
            a_j: -1.0,
            bound: 0.2,
        });
    }
    limits.validate().unwrap();
    limits
}

/// FNV-1a over bytes.
pub fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// A UR10e-class arm on joints 0..6 of the command, its wrist kept in a cube of half-width `half`
/// (m) around the wrist at arm joints `q`.
#[cfg(feature = "arm")]
pub fn wrist_box(q: [f64; 6], half: f64) -> unidex_runtime::arm_safety::WristWorkspace {
    let kinematics = unidex_runtime::arm::ArmKinematics::ur10e();
    let p = kinematics.forward(&q).translation.vector;
    unidex_runtime::arm_safety::WristWorkspace {
        kinematics,
        joints: [0, 1, 2, 3, 4, 5],
        min: [p[0] - half, p[1] - half, p[2] - half],
        max: [p[0] + half, p[1] + half, p[2] + half],
        bisection_steps: 16,
    }
}
