//! A random f32 diffusion student owned by the test, exported to a diffusion blob.

use super::Rng;
use unidex_runtime::diffusion::{
    write_diffusion_blob, BlockSpec, DenseSpec, DiffusionDims, DiffusionLayout, DiffusionSpec,
};

/// Small shapes with the grasp task's action width (24) and several blocks and heads.
pub const SMALL: DiffusionDims = DiffusionDims {
    width: 32,
    blocks: 2,
    heads: 4,
    hidden: 128,
    obs_frames: 2,
    horizon: 4,
    n_obs: 42,
    n_act: 24,
    steps: 5,
};

/// `(weights [out][in], bias)`.
pub type Dense = (Vec<f32>, Vec<f32>);

/// A block: ln1 (γ, β), q k v o, ln2, fc1, fc2.
pub type Block = (
    (Vec<f32>, Vec<f32>),
    [Dense; 4],
    (Vec<f32>, Vec<f32>),
    Dense,
    Dense,
);

/// Every array of a student, at f32.
pub struct Student {
    pub dims: DiffusionDims,
    pub obs: [Vec<f32>; 4],
    pub act: [Vec<f32>; 4],
    pub betas: Vec<f64>,
    pub alpha_bars: Vec<f64>,
    pub step_tokens: Vec<f32>,
    pub positions: Vec<f32>,
    pub obs_in: Dense,
    pub act_in: Dense,
    /// Per block: ln1 (γ, β), q, k, v, o, ln2, fc1, fc2.
    pub blocks: Vec<Block>,
    pub ln: (Vec<f32>, Vec<f32>),
    pub head: Dense,
}

fn dense(rng: &mut Rng, n_in: usize, n_out: usize) -> Dense {
    let a = (3.0 / n_in as f32).sqrt();
    (
        (0..n_in * n_out).map(|_| rng.range(-a, a)).collect(),
        (0..n_out).map(|_| rng.range(-0.1, 0.1)).collect(),
    )
}

fn norm(rng: &mut Rng, d: usize) -> (Vec<f32>, Vec<f32>) {
    (
        (0..d).map(|_| rng.range(0.8, 1.2)).collect(),
        (0..d).map(|_| rng.range(-0.1, 0.1)).collect(),
    )
}

impl Student {
    /// A random student of these shapes; the schedule is the squared-cosine one.
    pub fn random(dims: DiffusionDims, seed: u64) -> Self {
        let mut rng = Rng(seed);
        let (d, o, a) = (dims.width, dims.n_obs, dims.n_act);
        let k = dims.steps;
        let f = |u: f64| {
            (((u + 0.008) / 1.008) * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        let betas: Vec<f64> = (0..k)
            .map(|i| (1.0 - f((i + 1) as f64 / k as f64) / f(i as f64 / k as f64)).min(0.999))
            .collect();
        let mut acc = 1.0;
        let alpha_bars = betas
            .iter()
            .map(|b| {
                acc *= 1.0 - b;
                acc
            })
            .collect();
        let blocks = (0..dims.blocks)
            .map(|_| {
                (
                    norm(&mut rng, d),
                    [(); 4].map(|_| dense(&mut rng, d, d)),
                    norm(&mut rng, d),
                    dense(&mut rng, d, dims.hidden),
                    dense(&mut rng, dims.hidden, d),
                )
            })
            .collect();
        let mut r = |n: usize, lo: f32, hi: f32| -> Vec<f32> {
            (0..n).map(|_| rng.range(lo, hi)).collect()
        };
        let obs = [
            r(o, -1.0, 1.0),
            r(o, 0.5, 2.0),
            vec![-100.0; o],
            vec![100.0; o],
        ];
        let act = [r(a, 0.2, 1.0), r(a, -0.2, 0.2), vec![-2.0; a], vec![2.0; a]];
        let step_tokens = r(k * d, -1.0, 1.0);
        let positions = r((dims.obs_frames + dims.horizon) * d, -0.05, 0.05);
        let mut rng = Rng(seed ^ 0xABCD);
        Student {
            dims,
            obs,
            act,
            betas,
            alpha_bars,
            step_tokens,
            positions,
            obs_in: dense(&mut rng, o, d),
            act_in: dense(&mut rng, a, d),
            blocks,
            ln: norm(&mut rng, d),
            head: dense(&mut rng, d, a),
        }
    }

    /// The blob's bytes.
    pub fn blob(&self) -> Vec<u8> {
        fn ds(x: &Dense) -> DenseSpec<'_> {
            DenseSpec {
                weights: &x.0,
                bias: &x.1,
            }
        }
        let blocks: Vec<BlockSpec<'_>> = self
            .blocks
            .iter()
            .map(|(ln1, qkvo, ln2, fc1, fc2)| BlockSpec {
                ln1: (&ln1.0, &ln1.1),
                qkvo: [ds(&qkvo[0]), ds(&qkvo[1]), ds(&qkvo[2]), ds(&qkvo[3])],
                ln2: (&ln2.0, &ln2.1),
                fc1: ds(fc1),
                fc2: ds(fc2),
            })
            .collect();
        let spec = DiffusionSpec {
            dims: self.dims,
            ln_eps: 1e-5,
            obs_clip: 5.0,
            sample_clip: 1.0,
            obs_mean: &self.obs[0],
            obs_std: &self.obs[1],
            obs_min: &self.obs[2],
            obs_max: &self.obs[3],
            action_scale: &self.act[0],
            action_offset: &self.act[1],
            joint_min: &self.act[2],
            joint_max: &self.act[3],
            betas: &self.betas,
            alpha_bars: &self.alpha_bars,
            step_tokens: &self.step_tokens,
            positions: &self.positions,
            obs_in: ds(&self.obs_in),
            act_in: ds(&self.act_in),
            blocks: &blocks,
            ln: (&self.ln.0, &self.ln.1),
            head: ds(&self.head),
        };
        let mut out = vec![0u8; DiffusionLayout::new(self.dims).unwrap().total];
        let n = write_diffusion_blob(&spec, &mut out).unwrap();
        assert_eq!(n, out.len());
        out
    }

    /// Random raw observation frames (`T_o · O`).
    pub fn frames(&self, seed: u64) -> Vec<f32> {
        let mut rng = Rng(seed);
        (0..self.dims.obs_frames * self.dims.n_obs)
            .map(|_| rng.range(-3.0, 3.0))
            .collect()
    }
}
