//! The vision student's critic: a value head on the student's own joint input `[f(P_t, R̂_t), R̂_t]`
//! (UniDexGrasp++ sec. 4.3, eq. 1's value term), so a distilled vision generalist comes with a
//! critic for the PPO fine-tuning of vision GiGSL (appendix B.2: the backbone frozen there).
//!
//! The head reads the backbone's feature *detached*: its loss trains the head only. The visual
//! feature is shaped by the action term alone, as in a distillation without the critic, so adding
//! the value term leaves every actor and backbone weight bit-identical (a test checks it), and the
//! PPO fine-tuning, which freezes the backbone, trains this head on exactly the feature it was
//! distilled on. The head has its own Adam: the actor's global-norm clipping never sees its
//! gradient.

use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::input::ROBOT_DIM;
use crate::nn::{join_name, Init, Layer, Mlp, Param, Parameters, Tensor};

/// ChaCha stream of the critic's initialisation (the run's own stream, 0, is left untouched, so a
/// run draws the same numbers with and without a critic).
const CRITIC_INIT_STREAM: u64 = 0x0056_4352_4954_4943; // "VCRITIC"

/// `V(S^V) = MLP([f, R̂_t])`, in reward units (output head gain 1, like the state critic).
#[derive(Clone, Debug)]
pub struct VisionCritic {
    /// The value MLP, `feature_dim + ROBOT_DIM → hidden… → 1` (ELU).
    pub mlp: Mlp,
}

impl VisionCritic {
    /// A fresh head for a student of `feature_dim` features with `hidden` widths, initialised from
    /// `seed` on its own ChaCha stream.
    pub fn new(feature_dim: usize, hidden: &[usize], seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(CRITIC_INIT_STREAM);
        VisionCritic {
            mlp: Mlp::new(
                feature_dim + ROBOT_DIM,
                hidden,
                1,
                Init::Orthogonal { gain: 1.0 },
                &mut rng,
            ),
        }
    }

    /// Values (reward units) of the rows of `joint` (`[b, feature_dim + ROBOT_DIM]`, the student's
    /// [`super::VisionActor::joint`] after a forward pass).
    pub fn value(&mut self, joint: &Tensor, par: Par) -> Vec<f32> {
        self.mlp.forward(joint, par).as_slice().to_vec()
    }

    /// One step of eq. 1's value term on the rows `rows` of `joint` with targets `returns`:
    /// `L_V = mean (V − R̂)²` (R̂ from GAE over the student's own rollouts), gradient into the head
    /// only, scaled by `coef`. Returns `L_V` before the step.
    pub fn step(
        &mut self,
        adam: &mut crate::nn::Adam,
        joint: &Tensor,
        rows: &[usize],
        returns: &[f32],
        coef: f32,
        par: Par,
    ) -> f64 {
        let cols = joint.cols();
        let x = Tensor::from_fn(rows.len(), cols, |r, c| joint.get(rows[r], c));
        let v = self.mlp.forward(&x, par).as_slice().to_vec();
        let scale = 2.0 * coef / rows.len() as f32;
        let mut loss = 0.0f64;
        let dv = Tensor::from_fn(rows.len(), 1, |r, _| {
            let e = v[r] - returns[r];
            loss += (e * e) as f64;
            scale * e
        });
        self.zero_grad();
        self.mlp.backward_params(&dv, par);
        adam.step(self);
        loss / rows.len() as f64
    }
}

impl Parameters for VisionCritic {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        self.mlp.visit_params(&join_name(prefix, "critic"), f);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.mlp.visit_params_mut(&join_name(prefix, "critic"), f);
    }
}
