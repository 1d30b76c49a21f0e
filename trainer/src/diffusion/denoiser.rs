//! The noise-prediction network: a transformer over condition tokens and action tokens.

use faer::Par;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::nn::TransformerBlock;
use crate::nn::{join_name, normal, Init, Layer, LayerNorm, Linear, Param, Parameters, Tensor};
use crate::Result;

/// Shapes of the denoiser (defaults: the CPU size of issue 16; the release is larger).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DenoiserConfig {
    /// Token width. Default 256.
    #[serde(default = "d_width")]
    pub width: usize,
    /// Transformer blocks. Default 4.
    #[serde(default = "d_layers")]
    pub layers: usize,
    /// Attention heads. Default 4.
    #[serde(default = "d_heads")]
    pub heads: usize,
    /// Observation frames the action sequence is conditioned on (`T_o`). Default 2.
    #[serde(default = "d_obs_frames")]
    pub obs_frames: usize,
    /// Predicted actions per sample (`T_p`). Default 4.
    #[serde(default = "d_horizon")]
    pub horizon: usize,
}

fn d_width() -> usize {
    256
}
fn d_layers() -> usize {
    4
}
fn d_heads() -> usize {
    4
}
fn d_obs_frames() -> usize {
    2
}
fn d_horizon() -> usize {
    4
}

impl Default for DenoiserConfig {
    fn default() -> Self {
        Self {
            width: d_width(),
            layers: d_layers(),
            heads: d_heads(),
            obs_frames: d_obs_frames(),
            horizon: d_horizon(),
        }
    }
}

/// The sinusoidal embedding of diffusion step `k` (Vaswani et al. 2017, sec. 3.5, as the Diffusion
/// Policy code embeds its step): `[sin(k·ω_0) … sin(k·ω_{h−1}), cos(k·ω_0) … cos(k·ω_{h−1})]` with
/// `h = width/2`, `ω_i = 10000^(−i/(h−1))`, in `f64` then rounded.
pub fn step_embedding(k: usize, width: usize, out: &mut [f32]) {
    let h = width / 2;
    for i in 0..h {
        let w = if h > 1 {
            (-(10000f64.ln()) * i as f64 / (h - 1) as f64).exp()
        } else {
            1.0
        };
        let a = k as f64 * w;
        out[i] = a.sin() as f32;
        out[h + i] = a.cos() as f32;
    }
    for o in out.iter_mut().skip(2 * h) {
        *o = 0.0;
    }
}

/// `ε̂ = ε_θ(x_k, k, O)`: the noise predictor of a DDPM policy (Chi et al. 2023's transformer
/// variant; UniDexFPM sec. IV-B, eq. 9).
///
/// Tokens per sample, `1 + T_o + T_p` of width `D`: the step token `W_k·sin/cos(k) + b_k`, one token
/// per observation frame `W_o·o_i + b_o`, one per noisy action `W_a·a_j + b_a`, each plus a learned
/// position embedding. The condition tokens (step and observations) attend to each other only; action
/// token `j` attends to every condition token and to the action tokens `≤ j` (causal). After the
/// pre-norm blocks, a final LayerNorm and `W_h` map the action tokens to `ε̂`.
///
/// Inputs: noisy actions `[B, T_p·A]` (sample-major, action `j` in columns `j·A…`), observation
/// frames `[B, T_o·O]` (oldest first), steps `[B]`. Output `[B, T_p·A]`.
#[derive(Clone, Debug)]
pub struct Denoiser {
    /// Shapes.
    pub config: DenoiserConfig,
    /// Action width `A`.
    pub action_dim: usize,
    /// Observation width `O`.
    pub obs_dim: usize,
    /// Step embedding `[D, D]`.
    pub step_in: Linear,
    /// Observation embedding `[O, D]`.
    pub obs_in: Linear,
    /// Action embedding `[A, D]`.
    pub act_in: Linear,
    /// Position embedding `[1 + T_o + T_p, D]`.
    pub pos: Param,
    /// The transformer blocks.
    pub blocks: Vec<TransformerBlock>,
    /// The final norm.
    pub ln: LayerNorm,
    /// Output head `[D, A]`.
    pub head: Linear,
    cache: Cache,
}

#[derive(Clone, Debug, Default)]
struct Cache {
    batch: usize,
    steps_in: Tensor,
    obs_in: Tensor,
    act_in: Tensor,
    e_step: Tensor,
    e_obs: Tensor,
    e_act: Tensor,
    tokens: Tensor,
    act_rows: Tensor,
    out: Tensor,
}

impl Denoiser {
    /// A denoiser for `obs_dim`-wide observations and `action_dim`-wide actions, initialised from
    /// `rng`: embeddings orthogonal with gain 1, positions N(0, 0.02²), the head orthogonal with gain
    /// 0.01 (so `ε̂ ≈ 0` at the start).
    pub fn new(
        config: &DenoiserConfig,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let d = config.width;
        let (to, tp) = (config.obs_frames, config.horizon);
        if d < 2 || to == 0 || tp == 0 || config.layers == 0 {
            return Err(crate::TrainError::InvalidNetwork(format!(
                "denoiser needs width >= 2 and obs_frames, horizon, layers >= 1 (got {d}, {to}, {tp}, {})",
                config.layers
            )));
        }
        let tokens = 1 + to + tp;
        let cond = 1 + to;
        let orth = Init::Orthogonal { gain: 1.0 };
        let step_in = Linear::new(d, d, orth, rng);
        let obs_in = Linear::new(obs_dim, d, orth, rng);
        let act_in = Linear::new(action_dim, d, orth, rng);
        let pos = Param::new(Tensor::from_fn(tokens, d, |_, _| {
            (0.02 * normal(rng)) as f32
        }));
        let mut blocks = Vec::with_capacity(config.layers);
        for _ in 0..config.layers {
            let b = TransformerBlock::new(d, config.heads, 4 * d, tokens, rng)?
                .with_mask(move |i, j| if i < cond { j < cond } else { j <= i })?;
            blocks.push(b);
        }
        let head = Linear::new(d, action_dim, Init::Orthogonal { gain: 0.01 }, rng);
        Ok(Self {
            config: config.clone(),
            action_dim,
            obs_dim,
            step_in,
            obs_in,
            act_in,
            pos,
            blocks,
            ln: LayerNorm::new(d),
            head,
            cache: Cache::default(),
        })
    }

    fn tokens(&self) -> usize {
        1 + self.config.obs_frames + self.config.horizon
    }

    /// `ε̂` for a batch (shapes in the type's doc). Caches what [`Denoiser::backward`] needs.
    pub fn forward(&mut self, noisy: &Tensor, obs: &Tensor, steps: &[usize], par: Par) -> &Tensor {
        let (d, to, tp) = (
            self.config.width,
            self.config.obs_frames,
            self.config.horizon,
        );
        let (a, o) = (self.action_dim, self.obs_dim);
        let b = steps.len();
        assert!(
            noisy.shape() == [b, tp * a] && obs.shape() == [b, to * o],
            "Denoiser: inputs {:?} / {:?} for {b} steps, expected [{b}, {}] / [{b}, {}]",
            noisy.shape(),
            obs.shape(),
            tp * a,
            to * o
        );
        let t = self.tokens();
        let c = &mut self.cache;
        c.batch = b;
        c.steps_in.resize(b, d);
        for (r, &k) in steps.iter().enumerate() {
            step_embedding(k, d, c.steps_in.row_mut(r));
        }
        c.obs_in = Tensor::from_vec(b * to, o, obs.as_slice().to_vec());
        c.act_in = Tensor::from_vec(b * tp, a, noisy.as_slice().to_vec());
        self.step_in.apply(&c.steps_in, &mut c.e_step, par);
        self.obs_in.apply(&c.obs_in, &mut c.e_obs, par);
        self.act_in.apply(&c.act_in, &mut c.e_act, par);
        c.tokens.resize(b * t, d);
        for s in 0..b {
            for i in 0..t {
                let src = if i == 0 {
                    c.e_step.row(s)
                } else if i <= to {
                    c.e_obs.row(s * to + i - 1)
                } else {
                    c.e_act.row(s * tp + i - 1 - to)
                };
                let p = self.pos.value.row(i);
                for ((x, e), q) in c.tokens.row_mut(s * t + i).iter_mut().zip(src).zip(p) {
                    *x = e + q;
                }
            }
        }
        let mut h = c.tokens.clone();
        for blk in self.blocks.iter_mut() {
            h = blk.forward(&h, par).clone();
        }
        let n = self.ln.forward(&h, par);
        c.act_rows.resize(b * tp, d);
        for s in 0..b {
            for j in 0..tp {
                c.act_rows
                    .row_mut(s * tp + j)
                    .copy_from_slice(n.row(s * t + 1 + to + j));
            }
        }
        let mut out = Tensor::zeros(0, 0);
        self.head.apply(&c.act_rows, &mut out, par);
        c.out = Tensor::from_vec(b, tp * a, out.into_vec());
        &c.out
    }

    /// Backward from `∂L/∂ε̂` (`[B, T_p·A]`): adds every parameter's gradient and returns the
    /// gradients at the noisy actions and the observations.
    pub fn backward(&mut self, dout: &Tensor, par: Par) -> (Tensor, Tensor) {
        let (d, to, tp) = (
            self.config.width,
            self.config.obs_frames,
            self.config.horizon,
        );
        let (a, o) = (self.action_dim, self.obs_dim);
        let t = self.tokens();
        let b = self.cache.batch;
        let dy = Tensor::from_vec(b * tp, a, dout.as_slice().to_vec());
        let mut d_rows = Tensor::zeros(0, 0);
        self.head
            .backward_from(&self.cache.act_rows, &dy, Some(&mut d_rows), par);
        let mut dn = Tensor::zeros(b * t, d);
        for s in 0..b {
            for j in 0..tp {
                dn.row_mut(s * t + 1 + to + j)
                    .copy_from_slice(d_rows.row(s * tp + j));
            }
        }
        let mut dh = self.ln.backward(&dn, par).clone();
        for blk in self.blocks.iter_mut().rev() {
            dh = blk.backward(&dh, par).clone();
        }
        let (mut ds, mut dob, mut da) = (
            Tensor::zeros(b, d),
            Tensor::zeros(b * to, d),
            Tensor::zeros(b * tp, d),
        );
        let dpos = self.pos.grad.as_mut_slice();
        for s in 0..b {
            for i in 0..t {
                let g = dh.row(s * t + i);
                for (acc, v) in dpos[i * d..(i + 1) * d].iter_mut().zip(g) {
                    *acc += v;
                }
                let dst = if i == 0 {
                    ds.row_mut(s)
                } else if i <= to {
                    dob.row_mut(s * to + i - 1)
                } else {
                    da.row_mut(s * tp + i - 1 - to)
                };
                dst.copy_from_slice(g);
            }
        }
        let c = &self.cache;
        self.step_in.backward_from(&c.steps_in, &ds, None, par);
        let (mut dxo, mut dxa) = (Tensor::zeros(0, 0), Tensor::zeros(0, 0));
        self.obs_in
            .backward_from(&c.obs_in, &dob, Some(&mut dxo), par);
        self.act_in
            .backward_from(&c.act_in, &da, Some(&mut dxa), par);
        (
            Tensor::from_vec(b, tp * a, dxa.into_vec()),
            Tensor::from_vec(b, to * o, dxo.into_vec()),
        )
    }
}

impl Parameters for Denoiser {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        self.step_in.visit_params(&join_name(prefix, "step_in"), f);
        self.obs_in.visit_params(&join_name(prefix, "obs_in"), f);
        self.act_in.visit_params(&join_name(prefix, "act_in"), f);
        f(&join_name(prefix, "pos"), &self.pos);
        for (i, blk) in self.blocks.iter().enumerate() {
            blk.visit_params(&join_name(prefix, &format!("blocks.{i}")), f);
        }
        self.ln.visit_params(&join_name(prefix, "ln"), f);
        self.head.visit_params(&join_name(prefix, "head"), f);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.step_in
            .visit_params_mut(&join_name(prefix, "step_in"), f);
        self.obs_in
            .visit_params_mut(&join_name(prefix, "obs_in"), f);
        self.act_in
            .visit_params_mut(&join_name(prefix, "act_in"), f);
        f(&join_name(prefix, "pos"), &mut self.pos);
        for (i, blk) in self.blocks.iter_mut().enumerate() {
            blk.visit_params_mut(&join_name(prefix, &format!("blocks.{i}")), f);
        }
        self.ln.visit_params_mut(&join_name(prefix, "ln"), f);
        self.head.visit_params_mut(&join_name(prefix, "head"), f);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn tiny(rng: &mut ChaCha8Rng) -> Denoiser {
        let cfg = DenoiserConfig {
            width: 8,
            layers: 2,
            heads: 2,
            obs_frames: 2,
            horizon: 3,
        };
        let mut dn = Denoiser::new(&cfg, 3, 2, rng).unwrap();
        // A head of gain 1 and non-zero biases, so every gradient is checked away from zero.
        dn.head = Linear::new(8, 2, Init::Orthogonal { gain: 1.0 }, rng);
        dn.visit_params_mut("", &mut |name, p| {
            if name.ends_with("bias") || name.ends_with("beta") {
                let n = p.value.as_slice().len();
                p.value = Tensor::from_fn(1, n, |_, _| rng.random::<f32>() - 0.5);
            }
        });
        dn
    }

    fn loss(y: &Tensor, r: &Tensor) -> f64 {
        y.as_slice()
            .iter()
            .zip(r.as_slice())
            .map(|(a, b)| *a as f64 * *b as f64)
            .sum()
    }

    fn rand_t(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Tensor {
        Tensor::from_fn(rows, cols, |_, _| rng.random::<f32>() * 2.0 - 1.0)
    }

    /// Central differences on every parameter and input scalar against `backward`, with the
    /// tolerance of `nn::gradcheck` (`|num − ana| ≤ 2e-3 + 1e-2·|ana|`, ε = 1e-3).
    #[test]
    fn denoiser_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let mut dn = tiny(&mut rng);
        let b = 2;
        let x = rand_t(b, 6, &mut rng);
        let o = rand_t(b, 6, &mut rng);
        let steps = [3usize, 7];
        let y = dn.forward(&x, &o, &steps, Par::Seq).clone();
        let r = rand_t(y.rows(), y.cols(), &mut rng);
        dn.zero_grad();
        let (dx, dobs) = dn.backward(&r, Par::Seq);
        let close = |num: f64, ana: f64| (num - ana).abs() <= 2e-3 + 1e-2 * ana.abs();
        let eps = 1e-3f32;
        let mut grads = Vec::new();
        dn.visit_params("", &mut |n, p| {
            grads.push((n.to_string(), p.grad.as_slice().to_vec()))
        });
        let mut checked = 0;
        for (name, g) in &grads {
            for (i, &ana) in g.iter().enumerate() {
                let at = |delta: f32| {
                    let mut m = dn.clone();
                    m.visit_params_mut("", &mut |n, p| {
                        if n == name {
                            p.value.as_mut_slice()[i] += delta;
                        }
                    });
                    loss(m.forward(&x, &o, &steps, Par::Seq), &r)
                };
                let num = (at(eps) - at(-eps)) / (2.0 * eps as f64);
                assert!(close(num, ana as f64), "{name}[{i}]: {num} vs {ana}");
                checked += 1;
            }
        }
        assert!(checked > 1000, "{checked}");
        for (which, input, grad) in [("noisy", &x, &dx), ("obs", &o, &dobs)] {
            for i in 0..input.as_slice().len() {
                let at = |delta: f32| {
                    let mut xi = input.clone();
                    xi.as_mut_slice()[i] += delta;
                    let mut m = dn.clone();
                    let (xx, oo) = if which == "noisy" {
                        (&xi, &o)
                    } else {
                        (&x, &xi)
                    };
                    loss(m.forward(xx, oo, &steps, Par::Seq), &r)
                };
                let num = (at(eps) - at(-eps)) / (2.0 * eps as f64);
                let ana = grad.as_slice()[i] as f64;
                assert!(close(num, ana), "{which}[{i}]: {num} vs {ana}");
            }
        }
    }

    /// The causal mask: action `j`'s prediction does not depend on the noisy actions after it, and
    /// samples do not see each other.
    #[test]
    fn later_actions_do_not_change_earlier_predictions() {
        let mut rng = ChaCha8Rng::seed_from_u64(32);
        let mut dn = tiny(&mut rng);
        let x = rand_t(2, 6, &mut rng);
        let o = rand_t(2, 6, &mut rng);
        let y = dn.forward(&x, &o, &[1, 2], Par::Seq).clone();
        let mut x2 = x.clone();
        x2.row_mut(0)[5] += 0.7; // the last action of sample 0
        let y2 = dn.forward(&x2, &o, &[1, 2], Par::Seq).clone();
        assert_eq!(&y2.row(0)[..4], &y.row(0)[..4]);
        assert_ne!(&y2.row(0)[4..], &y.row(0)[4..]);
        assert_eq!(y2.row(1), y.row(1));
        // The step matters.
        let y3 = dn.forward(&x, &o, &[5, 2], Par::Seq).clone();
        assert_ne!(y3.row(0), y.row(0));
    }
}
