//! The exported diffusion student as a rollout policy: the runtime's int8 [`DiffusionSampler`]
//! acting on every env step (`unidex rollout --policy R/student.udxd`).

use unidex_runtime::diffusion::{
    DiffusionBlob, DiffusionHost, DiffusionSampler, DiffusionScratch, SamplerState,
    DEFAULT_UNIT_MACS, DIFFUSION_MAGIC,
};
use unidex_runtime::VerifiedKernel;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::rollout::Policy;
use unidex_sim::GraspEnv;

use crate::{Result, TrainError};

/// Whether `bytes` start like a diffusion blob (`UDXDIFFN`), not an MLP policy blob.
pub fn is_diffusion_blob(bytes: &[u8]) -> bool {
    bytes.starts_with(&DIFFUSION_MAGIC)
}

/// The runtime's diffusion sampler driving the sim: at every env step the observation joins the
/// `T_o`-frame history (repeated at an episode's start), one whole sample runs (its `K` passes in
/// `ticks` calls of the tick share, as a 1 kHz host would spread them over a policy period), and the
/// first action of the sequence is the env's action (`[−1, 1]`, the student's own output; T_a = 1).
/// The noise is the sampler's seeded stream, one sample index per env step, so two rollouts with the
/// same seed are bit-identical.
pub struct DiffusionRuntimePolicy {
    sampler: DiffusionSampler<'static, 'static>,
    ticks: u32,
    started: bool,
    /// The most ticks one sample took (≤ `ticks`).
    pub max_ticks_used: u32,
}

impl DiffusionRuntimePolicy {
    /// Parses `bytes` (leaked for the life of the process, as the sampler borrows its blob and
    /// scratch) for the grasping env, seeding the noise with `seed`; each sample is spread over
    /// `ticks` calls (≥ 1).
    pub fn new(bytes: Vec<u8>, source: &str, seed: u64, ticks: u32) -> Result<Self> {
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        let blob = DiffusionBlob::parse(bytes).map_err(|e| TrainError::RunDir {
            path: source.into(),
            message: format!("not a valid diffusion blob: {e}"),
        })?;
        let d = blob.dims();
        if d.n_obs != OBS_DIM || d.n_act != ACTION_DIM {
            return Err(TrainError::RunDir {
                path: source.into(),
                message: format!(
                    "the student maps {} observations to {} actions; the grasping env needs {OBS_DIM} → {ACTION_DIM}",
                    d.n_obs, d.n_act
                ),
            });
        }
        let scratch: &'static mut DiffusionScratch = Box::leak(Box::new(DiffusionScratch::new()));
        let sampler = DiffusionSampler::new(
            blob,
            VerifiedKernel::best(),
            scratch,
            seed,
            DEFAULT_UNIT_MACS,
        );
        Ok(Self {
            sampler,
            ticks: ticks.max(1),
            started: false,
            max_ticks_used: 0,
        })
    }

    /// Units of work per sample and per tick.
    pub fn schedule(&self) -> (usize, usize) {
        (
            self.sampler.units_per_sample(),
            self.sampler.units_per_tick(self.ticks),
        )
    }
}

impl Policy for DiffusionRuntimePolicy {
    fn reset(&mut self, _env: &GraspEnv) {
        self.started = true;
    }

    fn act(&mut self, _env: &GraspEnv, obs: &[f32; OBS_DIM], _t: usize) -> [f32; ACTION_DIM] {
        // An observation the blob refuses (non-finite or out of its range) keeps the history; the
        // sample then acts on the frames it has.
        let _ = self.sampler.push_observation(obs, self.started);
        self.started = false;
        let mut a = [0.0f32; ACTION_DIM];
        if self.sampler.begin().is_err() {
            return a;
        }
        let share = self.sampler.units_per_tick(self.ticks);
        let mut used = 0;
        while self.sampler.advance(share) == SamplerState::Running {
            used += 1;
        }
        self.max_ticks_used = self.max_ticks_used.max(used + 1);
        if let Some(seq) = self.sampler.sequence() {
            for (o, &v) in a.iter_mut().zip(seq) {
                *o = v.clamp(-1.0, 1.0);
            }
        }
        a
    }

    fn name(&self) -> String {
        "runtime-diffusion-int8".into()
    }
}

/// One runtime sampler per env of a batched evaluation (`EnvRunner::evaluate_with`): each env's
/// student keeps its own history and noise stream (`seed` mixed with the env index), and a whole
/// sample runs per env step; the envs' samples run in parallel on the current rayon pool.
pub struct RuntimeStudents<'b, 's> {
    samplers: Vec<DiffusionSampler<'b, 's>>,
}

impl<'b, 's> RuntimeStudents<'b, 's> {
    /// One sampler of `blob` per element of `scratch` (one per env).
    pub fn new(
        blob: DiffusionBlob<'b>,
        scratch: &'s mut [Box<DiffusionScratch>],
        seed: u64,
    ) -> Self {
        let samplers = scratch
            .iter_mut()
            .enumerate()
            .map(|(e, s)| {
                let env_seed = seed ^ (e as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                DiffusionSampler::new(blob, VerifiedKernel::best(), s, env_seed, DEFAULT_UNIT_MACS)
            })
            .collect();
        Self { samplers }
    }

    /// Writes every env's action (its sample's first action) into `actions` (`envs × 24`) for the
    /// raw observations `obs` (`envs × OBS_DIM`); `started[e]` marks an episode's first step. An
    /// observation the blob refuses gives a zero action.
    pub fn act(&mut self, obs: &[f32], started: &[bool], actions: &mut [f32]) {
        use rayon::prelude::*;
        self.samplers
            .par_iter_mut()
            .zip(actions.par_chunks_mut(ACTION_DIM))
            .enumerate()
            .for_each(|(e, (s, a))| {
                a.fill(0.0);
                let o = &obs[e * OBS_DIM..(e + 1) * OBS_DIM];
                if s.push_observation(o, started[e]).is_err() || s.begin().is_err() {
                    return;
                }
                s.finish();
                if let Some(seq) = s.sequence() {
                    for (o, &v) in a.iter_mut().zip(seq) {
                        *o = v.clamp(-1.0, 1.0);
                    }
                }
            });
    }
}

/// The exported student in the 1 kHz loop, for the software-in-the-loop host: a [`DiffusionHost`]
/// over a controller with the blob's joint ranges ([`crate::runtime_policy::wide_controller`]),
/// ticking at `tick_hz` with a sample per policy period of an env at `control_hz`, its noise
/// seeded by `seed`; with the blob's action scaling (`scale`, `offset`: command = offset +
/// scale · action). `bytes` and the scratch are leaked for the life of the process.
#[allow(clippy::type_complexity)]
pub fn diffusion_host(
    bytes: Vec<u8>,
    source: &str,
    control_hz: f32,
    tick_hz: u32,
    seed: u64,
) -> Result<(
    Box<DiffusionHost<'static, 'static, ACTION_DIM, { crate::runtime_policy::MAX_WIDTH }>>,
    [f32; ACTION_DIM],
    [f32; ACTION_DIM],
)> {
    let probe = DiffusionRuntimePolicy::new(bytes, source, seed, 1)?;
    let blob = *probe.sampler.blob();
    let (mut lo, mut hi) = ([0.0f32; ACTION_DIM], [0.0f32; ACTION_DIM]);
    let (mut scale, mut offset) = ([0.0f32; ACTION_DIM], [0.0f32; ACTION_DIM]);
    for j in 0..ACTION_DIM {
        (scale[j], offset[j], lo[j], hi[j]) = blob.act_channel(j);
    }
    let controller = crate::runtime_policy::wide_controller(lo, hi, control_hz, tick_hz);
    let host = DiffusionHost::new(*controller, probe.sampler).map_err(|e| TrainError::RunDir {
        path: source.into(),
        message: format!("the runtime refused the student: {e:?}"),
    })?;
    Ok((Box::new(host), scale, offset))
}
