//! The point-cloud autoencoder of UniDexGrasp++ (sec. 4.2, appendix A.1): a PointNet encoder `E`
//! maps the object's first-frame cloud `P_{t=0}` to a latent `z` (64-d), an MLP decoder `D` maps `z`
//! back to a point set, trained with the Chamfer distance (eq. 5). The frozen encoder provides the
//! geometry feature of the state-based policy and of GeoClustering.

use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::chamfer::chamfer;
use crate::nn::{join_name, Adam, Init, Layer, Mlp, Param, Parameters, PointNet, Tensor};
use crate::ppo::permutation;

/// Coordinates are fed to the networks in units of `1/INPUT_SCALE` m (decimetres), so the
/// 5–20 cm objects span O(1) values; Chamfer distances are reported in m².
pub const INPUT_SCALE: f32 = 10.0;

/// Sizes and training settings of the autoencoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AeConfig {
    /// Points per input and output cloud.
    pub points: usize,
    /// Per-point widths of the PointNet encoder; the last is the latent size (paper: 1024, 512, 64).
    pub encoder: Vec<usize>,
    /// Hidden widths of the decoder MLP (latent → … → points × 3).
    pub decoder: Vec<usize>,
    /// Passes over the training clouds.
    pub epochs: usize,
    /// Clouds per Adam step.
    pub batch: usize,
    /// Adam learning rate.
    pub learning_rate: f32,
    /// Seed of the initialisation and the batch order.
    pub seed: u64,
}

impl Default for AeConfig {
    fn default() -> Self {
        AeConfig {
            points: 256,
            encoder: vec![1024, 512, 64],
            decoder: vec![256, 256],
            epochs: 200,
            batch: 32,
            learning_rate: 1e-3,
            seed: 0,
        }
    }
}

/// Encoder and decoder.
#[derive(Clone, Debug)]
pub struct PointCloudAe {
    /// `E`: PointNet over `points` points of 3 coordinates.
    pub encoder: PointNet,
    /// `D`: latent → `points × 3` coordinates.
    pub decoder: Mlp,
    /// Points per cloud.
    pub points: usize,
}

impl Parameters for PointCloudAe {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        self.encoder.visit_params(&join_name(prefix, "encoder"), f);
        self.decoder.visit_params(&join_name(prefix, "decoder"), f);
    }
    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.encoder
            .visit_params_mut(&join_name(prefix, "encoder"), f);
        self.decoder
            .visit_params_mut(&join_name(prefix, "decoder"), f);
    }
}

fn scaled(clouds: &[f32], points: usize) -> Tensor {
    assert_eq!(
        clouds.len() % (3 * points),
        0,
        "clouds must have {points} points each"
    );
    let data = clouds.iter().map(|v| v * INPUT_SCALE).collect();
    Tensor::from_vec(clouds.len() / 3, 3, data)
}

impl PointCloudAe {
    /// A fresh autoencoder for `cfg`.
    pub fn new(cfg: &AeConfig) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let latent = *cfg.encoder.last().expect("encoder widths");
        PointCloudAe {
            encoder: PointNet::new(3, &cfg.encoder, cfg.points, &mut rng),
            decoder: Mlp::new(
                latent,
                &cfg.decoder,
                cfg.points * 3,
                Init::Orthogonal { gain: 1.0 },
                &mut rng,
            ),
            points: cfg.points,
        }
    }

    /// Latent size.
    pub fn latent(&self) -> usize {
        self.decoder.inputs()
    }

    /// `z = E(P)` for clouds stored flat (`[n · points · 3]`, metres); returns `[n, latent]`.
    pub fn encode(&mut self, clouds: &[f32], par: Par) -> Tensor {
        self.encoder
            .forward(&scaled(clouds, self.points), par)
            .clone()
    }

    /// `P̂ = D(E(P))` in metres, flat like the input.
    pub fn reconstruct(&mut self, clouds: &[f32], par: Par) -> Vec<f32> {
        let z = self.encode(clouds, par);
        self.decoder
            .forward(&z, par)
            .as_slice()
            .iter()
            .map(|v| v / INPUT_SCALE)
            .collect()
    }

    /// Mean Chamfer distance (m², eq. 5) between each cloud and its reconstruction.
    pub fn mean_chamfer(&mut self, clouds: &[f32], par: Par) -> f64 {
        let n = 3 * self.points;
        let rec = self.reconstruct(clouds, par);
        let k = clouds.len() / n;
        (0..k)
            .map(|i| chamfer(&clouds[i * n..(i + 1) * n], &rec[i * n..(i + 1) * n], None) as f64)
            .sum::<f64>()
            / k as f64
    }

    /// One Adam step on a batch of clouds; returns the batch's mean Chamfer distance (m²).
    pub fn train_step(&mut self, clouds: &[f32], adam: &mut Adam, par: Par) -> f64 {
        let n = 3 * self.points;
        let k = clouds.len() / n;
        let z = self.encode(clouds, par);
        let out = self.decoder.forward(&z, par).clone();
        let mut dy = Tensor::zeros(k, n);
        let mut loss = 0.0f64;
        // Chamfer in the networks' units (dm²), averaged over the batch.
        let target: Vec<f32> = clouds.iter().map(|v| v * INPUT_SCALE).collect();
        for i in 0..k {
            let l = chamfer(&target[i * n..(i + 1) * n], out.row(i), Some(dy.row_mut(i)));
            loss += l as f64;
        }
        dy.as_mut_slice().iter_mut().for_each(|g| *g /= k as f32);
        self.zero_grad();
        let dz = self.decoder.backward(&dy, par).clone();
        self.encoder.backward(&dz, par);
        adam.step(self);
        loss / k as f64 / (INPUT_SCALE * INPUT_SCALE) as f64
    }

    /// Trains on `clouds` (flat, `points` points each) for `cfg.epochs` shuffled passes; returns the
    /// mean training Chamfer distance of each epoch (m²).
    pub fn fit(&mut self, clouds: &[f32], cfg: &AeConfig, par: Par) -> Vec<f64> {
        let mut fit = AeFit::new(cfg);
        while fit.epoch < cfg.epochs {
            self.fit_epoch(clouds, cfg, &mut fit, par);
        }
        fit.curve
    }

    /// One shuffled pass over `clouds`, continuing `fit` (whose epoch it advances); returns the
    /// epoch's mean training Chamfer distance (m²). [`PointCloudAe::fit`] is `cfg.epochs` of these.
    pub fn fit_epoch(&mut self, clouds: &[f32], cfg: &AeConfig, fit: &mut AeFit, par: Par) -> f64 {
        let n = 3 * self.points;
        let k = clouds.len() / n;
        let mut batch = Vec::with_capacity(cfg.batch * n);
        let (mut sum, mut steps) = (0.0, 0);
        for chunk in permutation(k, &mut fit.rng).chunks(cfg.batch.max(1)) {
            batch.clear();
            for &i in chunk {
                batch.extend_from_slice(&clouds[i * n..(i + 1) * n]);
            }
            sum += self.train_step(&batch, &mut fit.adam, par);
            steps += 1;
        }
        let mean = sum / steps as f64;
        fit.curve.push(mean);
        fit.epoch += 1;
        mean
    }
}

/// Where an autoencoder fit stands between epochs: with the network's weights, enough to continue
/// it exactly (the pipeline's geometry stage checkpoints it).
#[derive(Clone, Debug)]
pub struct AeFit {
    /// Epochs completed.
    pub epoch: usize,
    /// The optimiser (no gradient clipping).
    pub adam: Adam,
    /// The batch-order RNG.
    pub rng: ChaCha8Rng,
    /// Mean training Chamfer distance of each completed epoch (m²).
    pub curve: Vec<f64>,
}

impl AeFit {
    /// A fit of `cfg` before its first epoch.
    pub fn new(cfg: &AeConfig) -> Self {
        let mut adam = Adam::new(cfg.learning_rate);
        adam.max_grad_norm = None;
        AeFit {
            epoch: 0,
            adam,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xAE),
            curve: Vec::with_capacity(cfg.epochs),
        }
    }
}

/// The mean-shape baseline: the training cloud with the smallest mean Chamfer distance to all the
/// others (the best single constant prediction among the data), evaluated as the mean Chamfer
/// distance from `test` clouds to it (m²).
pub fn mean_shape_baseline(train: &[f32], test: &[f32], points: usize) -> f64 {
    let n = 3 * points;
    let (kt, ke) = (train.len() / n, test.len() / n);
    fn cloud(s: &[f32], i: usize, n: usize) -> &[f32] {
        &s[i * n..(i + 1) * n]
    }
    let medoid = (0..kt)
        .map(|i| {
            let c: f64 = (0..kt)
                .map(|j| chamfer(cloud(train, j, n), cloud(train, i, n), None) as f64)
                .sum();
            (c, i)
        })
        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
        .1;
    (0..ke)
        .map(|j| chamfer(cloud(test, j, n), cloud(train, medoid, n), None) as f64)
        .sum::<f64>()
        / ke as f64
}
