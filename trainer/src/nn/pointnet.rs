//! PointNet: a shared per-point MLP followed by a max over the points.

use super::param::join;
use super::{Init, Layer, Linear, Mlp, Param, Parameters, Tensor};
use faer::Par;
use rand_chacha::ChaCha8Rng;

/// `f_b = max_p φ(x_{b,p})`, elementwise max over the `points` rows of each sample, where `φ` is an MLP
/// with ELU after every layer, shared by all points (Qi et al. 2017, the point-cloud encoder of
/// UniDexGrasp++ sec. 4.2).
///
/// Input `[batch · points, 3 + c]` (point `p` of sample `b` is row `b·points + p`), output
/// `[batch, widths.last()]`. Backward sends each output gradient to the point that won the max (the first
/// one on ties), then through `φ`.
#[derive(Clone, Debug)]
pub struct PointNet {
    /// The shared per-point MLP `φ`.
    pub mlp: Mlp,
    /// Points per sample.
    pub points: usize,
    argmax: Vec<usize>,
    out: Tensor,
    dfeat: Tensor,
}

impl PointNet {
    /// A PointNet over `points` points of `inputs` channels with per-point widths `widths` (e.g. `[64, 128,
    /// 256]`), all layers orthogonal with gain `√2`.
    pub fn new(inputs: usize, widths: &[usize], points: usize, rng: &mut ChaCha8Rng) -> Self {
        assert!(
            !widths.is_empty() && points > 0,
            "PointNet: needs a layer and a point"
        );
        let mut prev = inputs;
        let layers = widths
            .iter()
            .map(|&w| {
                let l = Linear::new(
                    prev,
                    w,
                    Init::Orthogonal {
                        gain: std::f32::consts::SQRT_2,
                    },
                    rng,
                );
                prev = w;
                l
            })
            .collect();
        Self {
            mlp: Mlp::from_layers(layers, true),
            points,
            argmax: Vec::new(),
            out: Tensor::zeros(0, 0),
            dfeat: Tensor::zeros(0, 0),
        }
    }
}

impl Parameters for PointNet {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        self.mlp.visit_params(&join(prefix, "mlp"), f);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.mlp.visit_params_mut(&join(prefix, "mlp"), f);
    }
}

impl Layer for PointNet {
    fn forward(&mut self, x: &Tensor, par: Par) -> &Tensor {
        let p = self.points;
        assert_eq!(
            x.rows() % p,
            0,
            "PointNet: {} rows is not a whole number of {p}-point clouds",
            x.rows()
        );
        let batch = x.rows() / p;
        let feat = self.mlp.forward(x, par);
        let width = feat.cols();
        self.out.resize(batch, width);
        self.argmax.clear();
        self.argmax.resize(batch * width, 0);
        for b in 0..batch {
            let best = self.out.row_mut(b);
            best.copy_from_slice(feat.row(b * p));
            let arg = &mut self.argmax[b * width..(b + 1) * width];
            arg.fill(b * p);
            for row in b * p + 1..(b + 1) * p {
                for (j, v) in feat.row(row).iter().enumerate() {
                    if *v > best[j] {
                        best[j] = *v;
                        arg[j] = row;
                    }
                }
            }
        }
        &self.out
    }

    fn backward(&mut self, dy: &Tensor, par: Par) -> &Tensor {
        assert_eq!(
            dy.shape(),
            self.out.shape(),
            "PointNet::backward: gradient shape differs from the output"
        );
        let width = dy.cols();
        self.dfeat.resize(dy.rows() * self.points, width);
        self.dfeat.fill_zero();
        for b in 0..dy.rows() {
            for (j, g) in dy.row(b).iter().enumerate() {
                let row = self.argmax[b * width + j];
                self.dfeat.row_mut(row)[j] = *g;
            }
        }
        let dfeat = std::mem::replace(&mut self.dfeat, Tensor::zeros(0, 0));
        self.mlp.backward(&dfeat, par);
        self.dfeat = dfeat;
        self.mlp.input_grad()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{check_every_param_gets_gradient, check_layer};
    use rand::SeedableRng;

    #[test]
    fn pointnet_is_invariant_to_point_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut net = PointNet::new(3, &[8, 5], 4, &mut rng);
        let x = crate::nn::gradcheck::random(8, 3, &mut rng);
        let y = net.forward(&x, Par::Seq).clone();
        let order = [3, 1, 0, 2, 6, 7, 5, 4];
        let shuffled = Tensor::from_fn(8, 3, |r, c| x.get(order[r], c));
        assert_eq!(net.forward(&shuffled, Par::Seq), &y);
    }

    #[test]
    fn pointnet_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut net = PointNet::new(4, &[6, 5], 3, &mut rng);
        check_layer(&mut net, 6, 4, 51);
    }

    #[test]
    fn pointnet_every_parameter_gets_a_gradient() {
        // Enough points per cloud that every output channel's max lands on different points.
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut net = PointNet::new(4, &[6, 5], 8, &mut rng);
        check_every_param_gets_gradient(&mut net, 32, 4, 52);
    }
}
