//! The vision backbone of UniDexGrasp++ appendix B.2: three PointNets and a state MLP make four
//! tokens, Transformer blocks mix them, attention pooling and an MLP give the visual feature.

use faer::Par;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::input::{VisionBatch, POINT_CHANNELS, ROBOT_DIM};
use crate::nn::{
    join_name, AttentionPool, Init, Layer, Mlp, Param, Parameters, PointNet, Tensor,
    TransformerBlock,
};
use crate::{Result, TrainError};

/// Tokens per sample: robot points, object points, whole cloud, robot state.
pub const TOKENS: usize = 4;

/// Sizes of the backbone. The paper's are the defaults except where noted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BackboneConfig {
    /// Per-point widths of each PointNet; the last is the token width. Default [64, 128, 256].
    pub point_widths: Vec<usize>,
    /// Hidden widths of the robot-state MLP (its output is the token width). Default [256].
    pub state_hidden: Vec<usize>,
    /// Attention heads. Default 4.
    pub heads: usize,
    /// Transformer blocks. Default 2.
    pub blocks: usize,
    /// Hidden width of each block's MLP. Default 512.
    pub block_hidden: usize,
    /// Hidden widths of the MLP after pooling. Default [128] (B.2: [256, 128, feature_dim]).
    pub head_hidden: Vec<usize>,
    /// Width of the visual feature. Default 64.
    pub feature_dim: usize,
}

impl Default for BackboneConfig {
    fn default() -> Self {
        BackboneConfig {
            point_widths: vec![64, 128, 256],
            state_hidden: vec![256],
            heads: 4,
            blocks: 2,
            block_hidden: 512,
            head_hidden: vec![128],
            feature_dim: 64,
        }
    }
}

impl BackboneConfig {
    /// The token width (the PointNets' last width).
    pub fn dim(&self) -> usize {
        self.point_widths.last().copied().unwrap_or(0)
    }

    fn check(&self) -> Result<()> {
        let dim = self.dim();
        if dim == 0 || self.heads == 0 || !dim.is_multiple_of(self.heads) || self.feature_dim == 0 {
            return Err(TrainError::InvalidNetwork(format!(
                "vision backbone: token width {dim} (the last point width) must be positive and \
                 divisible by {} heads, and feature_dim {} positive",
                self.heads, self.feature_dim
            )));
        }
        Ok(())
    }
}

/// `f = MLP(pool(blocks([PN_robot(P_robot), PN_object(P_object), PN_scene(P), MLP(R̂)])))`, with `R̂`
/// the normalised robot state; `[batch, feature_dim]`.
///
/// Every point set is batched over the samples (`[batch · points, 4]`, one matmul per PointNet
/// layer for the whole batch); attention runs over the four tokens of each sample, never over
/// points.
#[derive(Clone, Debug)]
pub struct VisionBackbone {
    /// PointNet of the hand points.
    pub robot_points: PointNet,
    /// PointNet of the object points.
    pub object_points: PointNet,
    /// PointNet of the whole cloud.
    pub scene_points: PointNet,
    /// MLP of the normalised robot state.
    pub state: Mlp,
    /// Transformer encoder blocks over the tokens.
    pub blocks: Vec<TransformerBlock>,
    /// Attention pooling of the tokens.
    pub pool: AttentionPool,
    /// MLP from the pooled token to the feature.
    pub head: Mlp,
    tokens: Tensor,
    dtokens: Tensor,
}

impl VisionBackbone {
    /// A backbone for batches of `cfg`'s shapes with `robot_points` / `object_points` /
    /// `scene_points` points per set.
    pub fn new(cfg: &BackboneConfig, points: [usize; 3], rng: &mut ChaCha8Rng) -> Result<Self> {
        cfg.check()?;
        let dim = cfg.dim();
        let pn = |n: usize, rng: &mut ChaCha8Rng| {
            PointNet::new(POINT_CHANNELS, &cfg.point_widths, n, rng)
        };
        let robot_points = pn(points[0], rng);
        let object_points = pn(points[1], rng);
        let scene_points = pn(points[2], rng);
        let state = Mlp::new(
            ROBOT_DIM,
            &cfg.state_hidden,
            dim,
            Init::Orthogonal { gain: 1.0 },
            rng,
        );
        let blocks = (0..cfg.blocks)
            .map(|_| TransformerBlock::new(dim, cfg.heads, cfg.block_hidden, TOKENS, rng))
            .collect::<Result<Vec<_>>>()?;
        let pool = AttentionPool::new(dim, cfg.heads, TOKENS, rng)?;
        let head = Mlp::new(
            dim,
            &cfg.head_hidden,
            cfg.feature_dim,
            Init::Orthogonal { gain: 1.0 },
            rng,
        );
        Ok(VisionBackbone {
            robot_points,
            object_points,
            scene_points,
            state,
            blocks,
            pool,
            head,
            tokens: Tensor::zeros(0, 0),
            dtokens: Tensor::zeros(0, 0),
        })
    }

    /// The feature `[batch, feature_dim]` of `batch`, whose robot state `robot` is already normalised.
    pub fn forward(&mut self, batch: &VisionBatch, robot: &Tensor, par: Par) -> &Tensor {
        let b = batch.len();
        let dim = self.state.outputs();
        self.tokens.resize(b * TOKENS, dim);
        put_token(
            &mut self.tokens,
            self.robot_points.forward(&batch.robot_points, par),
            0,
        );
        put_token(
            &mut self.tokens,
            self.object_points.forward(&batch.object_points, par),
            1,
        );
        put_token(
            &mut self.tokens,
            self.scene_points.forward(&batch.scene_points, par),
            2,
        );
        put_token(&mut self.tokens, self.state.forward(robot, par), 3);
        let mut x = self.tokens.clone();
        for block in &mut self.blocks {
            x = block.forward(&x, par).clone();
        }
        let pooled = self.pool.forward(&x, par).clone();
        self.head.forward(&pooled, par)
    }

    /// Accumulates every parameter's gradient for `dfeature = ∂L/∂f` of the last forward. The inputs
    /// get no gradient (points and robot state are data).
    pub fn backward(&mut self, dfeature: &Tensor, par: Par) {
        let dpooled = self.head.backward(dfeature, par).clone();
        let mut d = self.pool.backward(&dpooled, par).clone();
        for block in self.blocks.iter_mut().rev() {
            d = block.backward(&d, par).clone();
        }
        self.dtokens = d;
        let b = dfeature.rows();
        let dim = self.dtokens.cols();
        let part =
            |k: usize, dt: &Tensor| Tensor::from_fn(b, dim, |s, c| dt.get(s * TOKENS + k, c));
        let (d0, d1, d2, d3) = (
            part(0, &self.dtokens),
            part(1, &self.dtokens),
            part(2, &self.dtokens),
            part(3, &self.dtokens),
        );
        self.robot_points.backward(&d0, par);
        self.object_points.backward(&d1, par);
        self.scene_points.backward(&d2, par);
        self.state.backward_params(&d3, par);
    }
}

/// Writes `part` (`[batch, dim]`) as token `k` of every sample of `tokens` (`[batch · TOKENS, dim]`).
fn put_token(tokens: &mut Tensor, part: &Tensor, k: usize) {
    for s in 0..part.rows() {
        tokens.row_mut(s * TOKENS + k).copy_from_slice(part.row(s));
    }
}

impl Parameters for VisionBackbone {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        let p = |n: &str| join_name(prefix, n);
        self.robot_points.visit_params(&p("robot_points"), f);
        self.object_points.visit_params(&p("object_points"), f);
        self.scene_points.visit_params(&p("scene_points"), f);
        self.state.visit_params(&p("state"), f);
        for (i, b) in self.blocks.iter().enumerate() {
            b.visit_params(&p(&format!("blocks.{i}")), f);
        }
        self.pool.visit_params(&p("pool"), f);
        self.head.visit_params(&p("head"), f);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        let p = |n: &str| join_name(prefix, n);
        self.robot_points.visit_params_mut(&p("robot_points"), f);
        self.object_points.visit_params_mut(&p("object_points"), f);
        self.scene_points.visit_params_mut(&p("scene_points"), f);
        self.state.visit_params_mut(&p("state"), f);
        for (i, b) in self.blocks.iter_mut().enumerate() {
            b.visit_params_mut(&p(&format!("blocks.{i}")), f);
        }
        self.pool.visit_params_mut(&p("pool"), f);
        self.head.visit_params_mut(&p("head"), f);
    }
}
