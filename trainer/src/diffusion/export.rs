//! Export of a diffusion student to the runtime's diffusion blob (`docs/policy-format.md`,
//! "Diffusion blob"): the f32 denoiser, its noise schedule and observation normaliser, quantised by
//! [`unidex_runtime::diffusion::write_diffusion_blob`].

use faer::Par;
use serde::{Deserialize, Serialize};
use unidex_runtime::diffusion::{
    reference_sample, write_diffusion_blob, BlockSpec, DenseSpec, DiffusionBlob, DiffusionDims,
    DiffusionLayout, DiffusionScratch, DiffusionSpec, NoiseStream,
};

use super::dataset::ObsNormalizer;
use super::denoiser::step_embedding;
use super::policy::DiffusionPolicy;
use crate::export::OBS_LIMIT;
use crate::nn::{Linear, Tensor};
use crate::{Result, TrainError};

/// The trainer's normalised observations are clipped to this many standard deviations
/// ([`ObsNormalizer::apply`]).
pub const OBS_CLIP: f32 = 5.0;

/// A linear layer's `[in, out]` weights as row-major `[out][in]`, and its bias.
fn rows(l: &Linear) -> (Vec<f32>, Vec<f32>) {
    let (n_in, n_out) = (l.inputs(), l.outputs());
    let mut w = vec![0.0f32; n_in * n_out];
    for i in 0..n_in {
        for o in 0..n_out {
            w[o * n_in + i] = l.weight.value.get(i, o);
        }
    }
    (w, l.bias.value.as_slice().to_vec())
}

fn dense(x: &(Vec<f32>, Vec<f32>)) -> DenseSpec<'_> {
    DenseSpec {
        weights: &x.0,
        bias: &x.1,
    }
}

/// The blob of `policy` with its normaliser `norm` and the env's physical action scaling
/// `scaling` (`[scale, offset, min, max]` per action channel, [`crate::export::action_scaling`]).
/// Observations outside `±OBS_LIMIT` are rejected by the runtime.
pub fn diffusion_blob(
    policy: &DiffusionPolicy,
    norm: &ObsNormalizer,
    scaling: &[Vec<f32>; 4],
) -> Result<Vec<u8>> {
    let dn = &policy.denoiser;
    let c = &dn.config;
    let bad = |m: String| TrainError::InvalidNetwork(format!("diffusion export: {m}"));
    if norm.mean.len() != dn.obs_dim || norm.std.len() != dn.obs_dim {
        return Err(bad(format!(
            "the normaliser has {} channels, the denoiser reads {}",
            norm.mean.len(),
            dn.obs_dim
        )));
    }
    if scaling.iter().any(|s| s.len() != dn.action_dim) {
        return Err(bad(format!(
            "the action scaling is not {} wide",
            dn.action_dim
        )));
    }
    let d = c.width;
    let hidden = dn.blocks.first().map_or(0, |b| b.mlp.layers[0].outputs());
    let dims = DiffusionDims {
        width: d,
        blocks: c.layers,
        heads: c.heads,
        hidden,
        obs_frames: c.obs_frames,
        horizon: c.horizon,
        n_obs: dn.obs_dim,
        n_act: dn.action_dim,
        steps: policy.schedule.steps(),
    };
    let layout = DiffusionLayout::new(dims).map_err(|field| {
        bad(format!(
            "`{field}` is outside the runtime's limits ({dims:?})"
        ))
    })?;
    // Step tokens: the trainer's own step embedding through its step layer, plus position 0.
    let k = dims.steps;
    let mut emb = Tensor::zeros(k, d);
    for s in 0..k {
        // A respaced schedule's step `s` is the denoiser's step `τ_s`.
        step_embedding(policy.schedule.denoiser_steps[s], d, emb.row_mut(s));
    }
    let mut steps = Tensor::zeros(0, 0);
    dn.step_in.apply(&emb, &mut steps, Par::Seq);
    let pos = &dn.pos.value;
    let mut step_tokens = Vec::with_capacity(k * d);
    for s in 0..k {
        for (e, p) in steps.row(s).iter().zip(pos.row(0)) {
            step_tokens.push(e + p);
        }
    }
    let positions: Vec<f32> = (1..1 + c.obs_frames + c.horizon)
        .flat_map(|i| pos.row(i).to_vec())
        .collect();
    let obs_in = rows(&dn.obs_in);
    let act_in = rows(&dn.act_in);
    let head = rows(&dn.head);
    let blocks: Vec<_> = dn
        .blocks
        .iter()
        .map(|b| {
            (
                [&b.attn.q, &b.attn.k, &b.attn.v, &b.attn.o].map(rows),
                rows(&b.mlp.layers[0]),
                rows(&b.mlp.layers[1]),
            )
        })
        .collect();
    let block_specs: Vec<BlockSpec<'_>> = dn
        .blocks
        .iter()
        .zip(&blocks)
        .map(|(b, (qkvo, fc1, fc2))| BlockSpec {
            ln1: (b.ln1.gamma.value.as_slice(), b.ln1.beta.value.as_slice()),
            qkvo: [
                dense(&qkvo[0]),
                dense(&qkvo[1]),
                dense(&qkvo[2]),
                dense(&qkvo[3]),
            ],
            ln2: (b.ln2.gamma.value.as_slice(), b.ln2.beta.value.as_slice()),
            fc1: dense(fc1),
            fc2: dense(fc2),
        })
        .collect();
    let n = dn.obs_dim;
    let (lo, hi) = (vec![-OBS_LIMIT; n], vec![OBS_LIMIT; n]);
    let spec = DiffusionSpec {
        dims,
        ln_eps: dn.ln.eps,
        obs_clip: OBS_CLIP,
        sample_clip: 1.0,
        obs_mean: &norm.mean,
        obs_std: &norm.std,
        obs_min: &lo,
        obs_max: &hi,
        action_scale: &scaling[0],
        action_offset: &scaling[1],
        joint_min: &scaling[2],
        joint_max: &scaling[3],
        betas: &policy.schedule.betas,
        alpha_bars: &policy.schedule.alpha_bars,
        step_tokens: &step_tokens,
        positions: &positions,
        obs_in: dense(&obs_in),
        act_in: dense(&act_in),
        blocks: &block_specs,
        ln: (dn.ln.gamma.value.as_slice(), dn.ln.beta.value.as_slice()),
        head: dense(&head),
    };
    let mut out = vec![0u8; layout.total];
    write_diffusion_blob(&spec, &mut out).map_err(|e| bad(e.to_string()))?;
    Ok(out)
}

/// Golden vectors of a diffusion blob: for each case, the raw observation frames, the runtime's
/// int8 sample ([`unidex_runtime::diffusion::reference_sample`] with the noise of
/// `NoiseStream::for_sample(seed, index)`) and the trainer's f32 sample on the same noise. A host
/// checks its build of the runtime against `int8` bit for bit; `f32` shows what quantisation costs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiffusionGolden {
    /// The sampler seed of every case.
    pub seed: u64,
    /// The cases.
    pub cases: Vec<GoldenSample>,
    /// Largest `|int8 − f32|` over every case's sequence.
    pub max_abs_diff: f32,
    /// Mean `|int8 − f32|`.
    pub mean_abs_diff: f32,
}

/// One case of [`DiffusionGolden`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GoldenSample {
    /// The sample index (its noise stream).
    pub index: u64,
    /// Raw observation frames, oldest first (`T_o · O`).
    pub frames: Vec<f32>,
    /// The int8 sequence (`T_p · A`).
    pub int8: Vec<f32>,
    /// The f32 sequence on the same noise.
    pub f32: Vec<f32>,
}

/// The golden vectors of `blob` (exported from `policy` with `norm`) for the raw frame sets `frames`
/// (each `T_o · O`), sample `i` using index `i`.
pub fn diffusion_golden(
    policy: &mut DiffusionPolicy,
    norm: &ObsNormalizer,
    blob: &[u8],
    frames: &[Vec<f32>],
    seed: u64,
) -> Result<DiffusionGolden> {
    let blob = DiffusionBlob::parse(blob)
        .map_err(|e| TrainError::InvalidNetwork(format!("diffusion golden vectors: {e}")))?;
    let d = blob.dims();
    let mut scratch = Box::new(DiffusionScratch::new());
    let (mut worst, mut sum, mut n) = (0.0f32, 0.0f64, 0usize);
    let mut cases = Vec::with_capacity(frames.len());
    for (i, f) in frames.iter().enumerate() {
        let index = i as u64;
        let mut int8 = vec![0.0f32; d.horizon * d.n_act];
        reference_sample(&blob, f, seed, index, &mut scratch, &mut int8).map_err(|e| {
            TrainError::InvalidNetwork(format!("diffusion golden vectors: case {i}: {e:?}"))
        })?;
        let mut x = Tensor::from_vec(1, f.len(), f.clone());
        norm.apply(x.as_mut_slice());
        let mut noise = NoiseStream::for_sample(seed, index);
        let want = policy.sample_with_noise(&x, &mut |out| noise.fill(out), Par::Seq);
        for (a, b) in int8.iter().zip(want.as_slice()) {
            worst = worst.max((a - b).abs());
            sum += (a - b).abs() as f64;
            n += 1;
        }
        cases.push(GoldenSample {
            index,
            frames: f.clone(),
            int8,
            f32: want.into_vec(),
        });
    }
    Ok(DiffusionGolden {
        seed,
        cases,
        max_abs_diff: worst,
        mean_abs_diff: (sum / n.max(1) as f64) as f32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::{Denoiser, DenoiserConfig, NoiseSchedule};
    use crate::nn::{Init, Parameters};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use unidex_runtime::diffusion::{DiffusionSampler, SamplerState, DEFAULT_UNIT_MACS};
    use unidex_runtime::VerifiedKernel;

    /// A random student with a full-gain head and random biases and norms (so `ε̂` is not ≈ 0 and
    /// every part of the network matters).
    fn student(seed: u64, obs: usize, act: usize) -> (DiffusionPolicy, ObsNormalizer) {
        let cfg = DenoiserConfig {
            width: 32,
            layers: 2,
            heads: 4,
            obs_frames: 2,
            horizon: 4,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut dn = Denoiser::new(&cfg, obs, act, &mut rng).unwrap();
        dn.head = Linear::new(32, act, Init::Orthogonal { gain: 1.0 }, &mut rng);
        dn.visit_params_mut("", &mut |name, p| {
            let n = p.value.as_slice().len();
            if name.ends_with("bias") || name.ends_with("beta") {
                p.value = Tensor::from_fn(1, n, |_, _| 0.2 * (rng.random::<f32>() - 0.5));
            } else if name.ends_with("gamma") {
                p.value = Tensor::from_fn(1, n, |_, _| 0.8 + 0.4 * rng.random::<f32>());
            }
        });
        let norm = ObsNormalizer {
            mean: (0..obs).map(|i| (i as f32 * 0.37).sin()).collect(),
            std: (0..obs).map(|i| 0.5 + (i % 3) as f32 * 0.5).collect(),
        };
        let policy = DiffusionPolicy {
            denoiser: dn,
            schedule: NoiseSchedule::squared_cosine(10).unwrap(),
        };
        (policy, norm)
    }

    fn scaling(act: usize) -> [Vec<f32>; 4] {
        [
            vec![1.0; act],
            vec![0.0; act],
            vec![-1.0; act],
            vec![1.0; act],
        ]
    }

    /// The exported int8 student samples close to the trainer's f32 student when both draw the same
    /// noise (the runtime's stream): over 20 observations × 96 sequence values of a random
    /// untrained student (full-gain head), mean |Δa| < 0.02 and the 99th percentile < 0.15 (the
    /// figures are printed and in `docs/policy-format.md`).
    ///
    /// The same for the student respaced to 5 of its 10 steps (`sampling_steps`; p99 < 0.25): its
    /// blob has 5 passes whose step tokens are those of the denoiser's steps 0, 2, 5, 7, 9.
    #[test]
    fn the_int8_student_follows_the_f32_student_on_the_same_noise() {
        for steps in [10usize, 5] {
            int8_follows_f32(steps);
        }
    }

    fn int8_follows_f32(steps: usize) {
        let (obs_dim, act) = (40, 24);
        let (policy, norm) = student(3, obs_dim, act);
        let mut policy = policy.respaced(steps).unwrap();
        let bytes = diffusion_blob(&policy, &norm, &scaling(act)).unwrap();
        let blob = DiffusionBlob::parse(&bytes).unwrap();
        assert_eq!(blob.dims().steps, steps);
        // Pass j's step token is the full schedule's token of the denoiser's step τ_j.
        let full_bytes = diffusion_blob(&student(3, obs_dim, act).0, &norm, &scaling(act)).unwrap();
        let full = DiffusionBlob::parse(&full_bytes).unwrap();
        for (j, &t) in policy.schedule.denoiser_steps.iter().enumerate() {
            for c in 0..blob.dims().width {
                assert_eq!(
                    blob.step_token(j, c).to_bits(),
                    full.step_token(t, c).to_bits()
                );
            }
        }
        let mut scratch = Box::new(DiffusionScratch::new());
        let mut s = DiffusionSampler::new(
            blob,
            VerifiedKernel::best(),
            &mut scratch,
            17,
            DEFAULT_UNIT_MACS,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (mut worst, mut sum, mut n) = (0.0f32, 0.0f64, 0usize);
        let mut all = Vec::new();
        for index in 0..20u64 {
            let frames: Vec<f32> = (0..2 * obs_dim)
                .map(|_| 4.0 * (rng.random::<f32>() - 0.5))
                .collect();
            s.push_observation(&frames[..obs_dim], true).unwrap();
            s.push_observation(&frames[obs_dim..], false).unwrap();
            s.begin().unwrap();
            assert_eq!(s.finish(), SamplerState::Done);
            let mut x = Tensor::from_vec(1, 2 * obs_dim, frames.clone());
            norm.apply(x.as_mut_slice());
            let mut noise = NoiseStream::for_sample(17, index);
            let want = policy.sample_with_noise(&x, &mut |out| noise.fill(out), Par::Seq);
            for (a, b) in s.sequence().unwrap().iter().zip(want.as_slice()) {
                let e = (a - b).abs();
                worst = worst.max(e);
                all.push(e);
                sum += e as f64;
                n += 1;
            }
        }
        let mean = sum / n as f64;
        all.sort_by(f32::total_cmp);
        let q = |p: f64| all[((all.len() - 1) as f64 * p) as usize];
        println!(
            "|Δa| p50 {} p90 {} p99 {} p99.9 {}",
            q(0.5),
            q(0.9),
            q(0.99),
            q(0.999)
        );
        println!(
            "int8 vs f32 student, same noise, {steps} sampling steps: max |Δa| {worst:.4}, mean {mean:.5}"
        );
        // Measured: mean 0.0100, p99 0.100, max 0.285 (half the values equal: both at the ±1
        // clip); with the attention mask removed from the int8 side, mean 0.19 and p99 1.4.
        // Respaced to 5 steps, each reverse step's larger jump amplifies the int8 error: mean
        // 0.0140, p99 0.160, max 1.20.
        let p99_bound = if steps == 10 { 0.15 } else { 0.25 };
        assert!(
            mean < 0.02 && q(0.99) < p99_bound,
            "{steps} steps: mean {mean}, p99 {}",
            q(0.99)
        );
    }

    #[test]
    fn a_normaliser_of_another_width_is_refused() {
        let (policy, mut norm) = student(5, 40, 24);
        norm.mean.pop();
        let e = diffusion_blob(&policy, &norm, &scaling(24)).unwrap_err();
        assert!(e.to_string().contains("normaliser has 39 channels"), "{e}");
    }
}
