//! The DDPM reverse process in the runtime, cut into units of work.
//!
//! A sample is `K` denoiser passes (UniDexFPM eq. 9, Ho et al. 2020 eqs. 6-7): per pass the action
//! tokens are embedded, the `L` pre-norm blocks run over all `1 + T_o + T_p` tokens, the head
//! predicts `ε̂`, and the reverse step moves `x_k` to `x_{k−1}`. Each dense layer is split by output
//! rows into chunks of about `unit_macs` multiply-adds (whole row groups of 8); one chunk is one
//! *unit*. The work between dense layers (LayerNorm, attention's scores and softmax, the
//! quantisation of a layer's input) runs in the unit that first needs it. A host spreads a sample
//! over the ticks of a policy period with a fixed schedule: [`DiffusionSampler::advance_work`]
//! with [`DiffusionSampler::work_per_tick`] (units until a share of the modelled work is done: the
//! even split, what [`super::DiffusionHost`] uses), or [`DiffusionSampler::advance`] with
//! [`DiffusionSampler::units_per_tick`] (a count of units). Either way the sample ends within the
//! period and its bits do not depend on the cut.

use super::layout::{DenseLayout, DiffusionDims};
use super::math::{dequantise, elu, lane_dot, layer_norm, quantise_token, softmax};
use super::noise::NoiseStream;
use super::reader::DiffusionBlob;
use super::{MAX_FRAMES_LEN, MAX_HIDDEN, MAX_SEQUENCE, MAX_TOKENS, MAX_WIDTH};
use crate::blob::{row_len, row_stride};
use crate::kernel::{CpuFeatures, Kernel, VerifiedKernel};
use crate::softmath::sqrt_f32;

/// Multiply-adds per unit of [`DiffusionSampler::new`]'s default (`65,536`: a few µs on one core).
pub const DEFAULT_UNIT_MACS: usize = 65_536;

/// Why the sampler refused an input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum SampleError {
    /// The observation is not `n_obs` long.
    ObservationShape,
    /// A NaN or infinite observation value.
    NonFiniteObservation,
    /// An observation outside the blob's valid range, at this channel.
    ObservationOutOfRange(usize),
    /// [`DiffusionSampler::begin`] before any observation was pushed.
    NoObservation,
    /// An output slice of the wrong length.
    OutputShape,
}

/// Where the sampler stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SamplerState {
    /// No sample started since construction.
    Idle,
    /// A sample is in progress.
    Running,
    /// The last sample finished; its actions are readable.
    Done,
}

/// All activations of a sample, sized for the runtime's limits (about 400 KB; `const fn new`, so it
/// can live in a `static`).
pub struct DiffusionScratch {
    h: [f32; MAX_TOKENS * MAX_WIDTH],
    qkv: [[f32; MAX_TOKENS * MAX_WIDTH]; 3],
    tmp: [f32; MAX_TOKENS * MAX_WIDTH],
    f: [f32; MAX_TOKENS * MAX_HIDDEN],
    e_obs: [f32; MAX_TOKENS * MAX_WIDTH],
    history: [f32; MAX_FRAMES_LEN],
    frames: [f32; MAX_FRAMES_LEN],
    x: [f32; MAX_SEQUENCE],
    eps: [f32; MAX_SEQUENCE],
    /// The reverse step's noise `z` of the current pass, drawn ahead unit by unit.
    z: [f32; MAX_SEQUENCE],
    xq: [i8; MAX_TOKENS * MAX_HIDDEN],
    xs: [f32; MAX_TOKENS],
    /// Two tokens' integer sums (token pairs share a weight pass), `MAX_HIDDEN` apart.
    acc: [i32; 2 * MAX_HIDDEN],
    w_scale: [f32; MAX_HIDDEN],
    w_bias: [f32; MAX_HIDDEN],
    scores: [f32; MAX_TOKENS],
}

impl Default for DiffusionScratch {
    fn default() -> Self {
        Self::new()
    }
}

impl DiffusionScratch {
    /// Zeroed scratch.
    #[must_use]
    pub const fn new() -> Self {
        DiffusionScratch {
            h: [0.0; MAX_TOKENS * MAX_WIDTH],
            qkv: [[0.0; MAX_TOKENS * MAX_WIDTH]; 3],
            tmp: [0.0; MAX_TOKENS * MAX_WIDTH],
            f: [0.0; MAX_TOKENS * MAX_HIDDEN],
            e_obs: [0.0; MAX_TOKENS * MAX_WIDTH],
            history: [0.0; MAX_FRAMES_LEN],
            frames: [0.0; MAX_FRAMES_LEN],
            x: [0.0; MAX_SEQUENCE],
            eps: [0.0; MAX_SEQUENCE],
            z: [0.0; MAX_SEQUENCE],
            xq: [0; MAX_TOKENS * MAX_HIDDEN],
            xs: [0.0; MAX_TOKENS],
            acc: [0; 2 * MAX_HIDDEN],
            w_scale: [0.0; MAX_HIDDEN],
            w_bias: [0.0; MAX_HIDDEN],
            scores: [0.0; MAX_TOKENS],
        }
    }
}

/// One dense layer of a denoiser pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Op {
    ObsEmbed,
    ActEmbed,
    /// Block `b`, projection `r`: 0 q, 1 k, 2 v, 3 o, 4 fc1, 5 fc2.
    Block(usize, usize),
    Head,
}

/// Dense layers per pass: the two embeddings, six per block, the head.
pub(crate) const fn ops_per_pass(blocks: usize) -> usize {
    3 + 6 * blocks
}

pub(crate) fn op_at(j: usize, blocks: usize) -> Op {
    match j {
        0 => Op::ObsEmbed,
        1 => Op::ActEmbed,
        _ if j == 2 + 6 * blocks => Op::Head,
        _ => Op::Block((j - 2) / 6, (j - 2) % 6),
    }
}

/// The op's dense layer and the tokens it runs on (first, count).
pub(crate) fn op_shape(blob: &DiffusionBlob<'_>, op: Op) -> (DenseLayout, usize, usize) {
    let l = blob.layout();
    let d = l.dims;
    match op {
        Op::ObsEmbed => (l.obs_in, 0, d.obs_frames),
        Op::ActEmbed => (l.act_in, 0, d.horizon),
        Op::Block(b, r) => {
            let blk = &l.blocks[b];
            let dense = [blk.q, blk.k, blk.v, blk.o, blk.fc1, blk.fc2][r];
            (dense, 0, d.tokens())
        }
        Op::Head => (l.head, 0, d.horizon),
    }
}

/// Quantises `rows` tokens of `width` values (`src` rows `stride_src` apart) into `xq`.
#[inline(always)]
fn quantise_rows(s: &mut DiffusionScratch, src: Source, rows: usize, width: usize) {
    let stride = row_stride(width);
    for t in 0..rows {
        let x = match src {
            Source::Tmp(w) => &s.tmp[t * w..t * w + width],
            Source::F(w) => &s.f[t * w..t * w + width],
            Source::Frames(w) => &s.frames[t * w..t * w + width],
            Source::X(w) => &s.x[t * w..t * w + width],
        };
        s.xs[t] = quantise_token(x, &mut s.xq[t * stride..(t + 1) * stride]);
    }
}

#[derive(Clone, Copy)]
enum Source {
    Tmp(usize),
    F(usize),
    Frames(usize),
    X(usize),
}

/// Multi-head attention of block input `q, k, v` (`T × D` each) into `tmp`, with the denoiser's
/// mask: the step and observation tokens attend to each other, action token `j` to them and to the
/// action tokens `≤ j`. Scores `q·k / √d_h` in f32, softmax over the allowed tokens.
#[inline(always)]
fn attention(s: &mut DiffusionScratch, d: DiffusionDims) {
    let (t, w, heads) = (d.tokens(), d.width, d.heads);
    let dh = w / heads;
    let cond = 1 + d.obs_frames;
    let scale = 1.0 / sqrt_f32(dh as f32);
    let [q, k, v] = &s.qkv;
    for hd in 0..heads {
        let c0 = hd * dh;
        for i in 0..t {
            let n = if i < cond { cond } else { i + 1 };
            let qi = &q[i * w + c0..i * w + c0 + dh];
            for j in 0..n {
                let kj = &k[j * w + c0..j * w + c0 + dh];
                s.scores[j] = lane_dot(qi, kj) * scale;
            }
            softmax(&mut s.scores[..n]);
            // out[c] = Σ_j p_j v_j[c], summed in j order for every c.
            let out = &mut s.tmp[i * w + c0..i * w + c0 + dh];
            out.fill(0.0);
            for j in 0..n {
                let p = s.scores[j];
                for (o, x) in out.iter_mut().zip(&v[j * w + c0..j * w + c0 + dh]) {
                    *o += p * x;
                }
            }
        }
    }
}

/// LayerNorm (γ, β at byte `at` of the blob) of the residual tokens `first .. first + count` into
/// rows `0 .. count` of `tmp`.
#[inline(always)]
fn norm_tokens(
    blob: &DiffusionBlob<'_>,
    s: &mut DiffusionScratch,
    at: usize,
    first: usize,
    count: usize,
) {
    let w = blob.dims().width;
    let (gb, eps) = (blob.layer_norm(at), blob.ln_eps());
    for j in 0..count {
        let i = first + j;
        layer_norm(
            &s.h[i * w..(i + 1) * w],
            gb,
            eps,
            &mut s.tmp[j * w..(j + 1) * w],
        );
    }
}

/// The work before an op's first unit: build and quantise its input tokens.
#[inline(always)]
pub(crate) fn prepare(blob: &DiffusionBlob<'_>, s: &mut DiffusionScratch, op: Op, k: usize) {
    let l = blob.layout();
    let d = l.dims;
    let (w, t) = (d.width, d.tokens());
    match op {
        Op::ObsEmbed => quantise_rows(s, Source::Frames(d.n_obs), d.obs_frames, d.n_obs),
        Op::ActEmbed => {
            for c in 0..w {
                s.h[c] = blob.step_token(k, c);
            }
            s.h[w..(1 + d.obs_frames) * w].copy_from_slice(&s.e_obs[..d.obs_frames * w]);
            quantise_rows(s, Source::X(d.n_act), d.horizon, d.n_act);
        }
        Op::Block(b, 0) | Op::Block(b, 4) => {
            let at = if matches!(op, Op::Block(_, 0)) {
                l.blocks[b].ln1
            } else {
                l.blocks[b].ln2
            };
            norm_tokens(blob, s, at, 0, t);
            quantise_rows(s, Source::Tmp(w), t, w);
        }
        // k and v read q's input.
        Op::Block(_, 1) | Op::Block(_, 2) => {}
        Op::Block(_, 3) => {
            attention(s, d);
            quantise_rows(s, Source::Tmp(w), t, w);
        }
        Op::Block(_, _) => quantise_rows(s, Source::F(d.hidden), t, d.hidden),
        Op::Head => {
            norm_tokens(blob, s, l.ln, 1 + d.obs_frames, d.horizon);
            quantise_rows(s, Source::Tmp(w), d.horizon, w);
        }
    }
}

/// Where output `o` of token `t` of an op goes.
#[inline(always)]
pub(crate) fn store(
    blob: &DiffusionBlob<'_>,
    s: &mut DiffusionScratch,
    op: Op,
    t: usize,
    o: usize,
    y: f32,
) {
    let d = blob.dims();
    let w = d.width;
    match op {
        Op::ObsEmbed => s.e_obs[t * w + o] = y + blob.position(t, o),
        Op::ActEmbed => {
            s.h[(1 + d.obs_frames + t) * w + o] = y + blob.position(d.obs_frames + t, o);
        }
        Op::Block(_, r @ 0..=2) => s.qkv[r][t * w + o] = y,
        Op::Block(_, 3) | Op::Block(_, 5) => s.h[t * w + o] += y,
        Op::Block(_, _) => s.f[t * d.hidden + o] = elu(y),
        Op::Head => s.eps[t * d.n_act + o] = y,
    }
}

/// [`store`] for outputs `o0 .. o0 + r` of token `t` at once, from the sums in slot `slot` of
/// `acc` and the
/// weight scales and biases copied to `w_scale`, `w_bias` (the same arithmetic per output).
#[inline(always)]
fn store_rows(
    blob: &DiffusionBlob<'_>,
    s: &mut DiffusionScratch,
    op: Op,
    t: usize,
    o0: usize,
    r: usize,
    slot: usize,
) {
    let d = blob.dims();
    let w = d.width;
    let DiffusionScratch {
        h,
        qkv,
        f,
        e_obs,
        eps,
        xs,
        acc,
        w_scale,
        w_bias,
        ..
    } = s;
    let xs = xs[t];
    let acc = &acc[slot * MAX_HIDDEN..slot * MAX_HIDDEN + r];
    let (w_scale, w_bias) = (&w_scale[..r], &w_bias[..r]);
    let y = |i: usize| dequantise(acc[i], xs, w_scale[i], w_bias[i]);
    match op {
        Op::ObsEmbed => {
            for i in 0..r {
                e_obs[t * w + o0 + i] = y(i) + blob.position(t, o0 + i);
            }
        }
        Op::ActEmbed => {
            let row = (1 + d.obs_frames + t) * w + o0;
            for i in 0..r {
                h[row + i] = y(i) + blob.position(d.obs_frames + t, o0 + i);
            }
        }
        Op::Block(_, q @ 0..=2) => {
            let dst = &mut qkv[q][t * w + o0..t * w + o0 + r];
            for i in 0..r {
                dst[i] = y(i);
            }
        }
        Op::Block(_, 3) | Op::Block(_, 5) => {
            let dst = &mut h[t * w + o0..t * w + o0 + r];
            for i in 0..r {
                dst[i] += y(i);
            }
        }
        Op::Block(_, _) => {
            let dst = &mut f[t * d.hidden + o0..t * d.hidden + o0 + r];
            for i in 0..r {
                dst[i] = elu(y(i));
            }
        }
        Op::Head => {
            let dst = &mut eps[t * d.n_act + o0..t * d.n_act + o0 + r];
            for i in 0..r {
                dst[i] = y(i);
            }
        }
    }
}

/// The reverse step after a pass's head: `x̂₀ = clip((x − √(1−ᾱ_k)·ε̂)/√ᾱ_k)`,
/// `x ← c0·x̂₀ + c1·x (+ σ·z_i for k > 0)`, with `z` the `T_p · A` values in the scratch (the
/// next ones of the sample's noise stream, drawn ahead); a non-finite result (only from a
/// corrupted blob) becomes 0.
#[inline(always)]
pub(crate) fn reverse_step(blob: &DiffusionBlob<'_>, s: &mut DiffusionScratch, k: usize) {
    let d = blob.dims();
    let [sa, sb, c0, c1, sigma] = blob.schedule(k);
    let clip = blob.sample_clip();
    for i in 0..d.horizon * d.n_act {
        let x = s.x[i];
        let x0 = ((x - sb * s.eps[i]) / sa).clamp(-clip, clip);
        let mut next = c0 * x0 + c1 * x;
        if k > 0 {
            next += sigma * s.z[i];
        }
        // Finite for every blob the exporter writes; a corrupted one that passes validation (a
        // weight scale near the f32 maximum) can still overflow: a non-finite value restarts from
        // 0, so a sample's actions are always finite.
        s.x[i] = if next.is_finite() { next } else { 0.0 };
    }
}

/// Normalises the raw history into `frames`: `clamp((x − mean)/std, ±obs_clip)`.
pub(crate) fn normalise_frames(blob: &DiffusionBlob<'_>, s: &mut DiffusionScratch) {
    let d = blob.dims();
    let clip = blob.obs_clip();
    for f in 0..d.obs_frames {
        for i in 0..d.n_obs {
            let (mean, std, _, _) = blob.obs_channel(i);
            let v = s.history[f * d.n_obs + i];
            s.frames[f * d.n_obs + i] = ((v - mean) / std).clamp(-clip, clip);
        }
    }
}

/// Rows per unit of each op of a pass, the number of units, and the work model of
/// [`DiffusionSampler::advance_work`].
#[derive(Clone, Copy, Debug)]
struct Plan {
    rows: [usize; 3 + 6 * super::MAX_BLOCKS],
    chunks: [usize; 3 + 6 * super::MAX_BLOCKS],
    units: usize,
    /// Work of each op's preparation (and, for the head, the reverse step), in [`work`] units.
    prepare: [u64; 3 + 6 * super::MAX_BLOCKS],
    /// Noise values each unit of a pass with `k > 0` draws ahead for its reverse step
    /// (`⌈T_p·A / units per pass⌉`; the head's last unit draws what is left).
    noise_per_unit: usize,
    /// Work of a whole sample.
    total_work: u64,
}

/// The work model of a unit, in multiply-add equivalents: one int8 multiply-add of the products
/// is 1; one dequantised, stored output 76; one quantised input value 56; one LayerNorm value 75;
/// one attention score-and-sum term (a token pair times a head's width) 100; one reverse-step value
/// 200; one noise draw 3,500. The weights are this project's measurements (perf and per-unit
/// timings on the width-128 student, AVX2 and AVX-512 machines, `docs/benchmarks.md`); they only
/// shape the fixed schedule, never the arithmetic.
mod work {
    pub const OUT: u64 = 76;
    pub const QUANT: u64 = 56;
    pub const LN: u64 = 75;
    pub const ATTN: u64 = 100;
    pub const REVERSE: u64 = 200;
    /// A draw of the polar method (SplitMix64 pairs, `ln` and `√` in f64 by series): about 35 ns
    /// on the AVX-512 machine of 2026-12-24's second measurement.
    pub const NOISE: u64 = 3_500;
}

/// Work of the preparation of op `j` (what [`prepare`] does before its first unit).
fn prepare_work(d: DiffusionDims, op: Op) -> u64 {
    let (t, w) = (d.tokens() as u64, d.width as u64);
    match op {
        Op::ObsEmbed => work::QUANT * (d.obs_frames * d.n_obs) as u64,
        Op::ActEmbed => work::QUANT * (d.horizon * d.n_act) as u64 + (1 + d.obs_frames as u64) * w,
        Op::Block(_, 0) | Op::Block(_, 4) => (work::LN + work::QUANT) * t * w,
        Op::Block(_, 1) | Op::Block(_, 2) => 0,
        Op::Block(_, 3) => {
            let cond = 1 + d.obs_frames as u64;
            let pairs = cond * cond + (cond + 1..=t).sum::<u64>();
            work::ATTN * pairs * w + work::QUANT * t * w
        }
        Op::Block(_, _) => work::QUANT * t * d.hidden as u64,
        Op::Head => {
            (work::LN + work::QUANT) * d.horizon as u64 * w
                + work::REVERSE * (d.horizon * d.n_act) as u64
        }
    }
}

fn plan(blob: &DiffusionBlob<'_>, unit_macs: usize) -> Plan {
    let d = blob.dims();
    let mut p = Plan {
        rows: [0; 3 + 6 * super::MAX_BLOCKS],
        chunks: [0; 3 + 6 * super::MAX_BLOCKS],
        units: 0,
        prepare: [0; 3 + 6 * super::MAX_BLOCKS],
        noise_per_unit: 0,
        total_work: 0,
    };
    let mut per_pass = 0;
    for j in 0..ops_per_pass(d.blocks) {
        let (dense, _, tokens) = op_shape(blob, op_at(j, d.blocks));
        let per_row = (dense.n_in * tokens).max(1);
        let cap = dense.n_out.div_ceil(8) * 8;
        let rows = (unit_macs / per_row).div_ceil(8).max(1) * 8;
        let rows = rows.min(cap);
        p.rows[j] = rows;
        p.chunks[j] = dense.n_out.div_ceil(rows);
        if j > 0 {
            per_pass += p.chunks[j];
        }
    }
    p.units = p.chunks[0] + d.steps * per_pass;
    let n = d.horizon * d.n_act;
    p.noise_per_unit = n.div_ceil(per_pass.max(1));
    let mut pass_work = 0;
    for j in 0..ops_per_pass(d.blocks) {
        let op = op_at(j, d.blocks);
        p.prepare[j] = prepare_work(d, op);
        let (dense, _, tokens) = op_shape(blob, op);
        let op_work =
            p.prepare[j] + ((dense.n_in as u64 + work::OUT) * tokens as u64) * dense.n_out as u64;
        if j == 0 {
            p.total_work += op_work;
        } else {
            pass_work += op_work;
        }
    }
    p.total_work += d.steps as u64 * pass_work;
    // Every pass but the last (k = 0) draws its step's noise.
    p.total_work += work::NOISE * (d.steps.saturating_sub(1) * n) as u64;
    p
}

/// The no-alloc DDPM sampler of a [`DiffusionBlob`] (see the module doc).
pub struct DiffusionSampler<'b, 's> {
    blob: DiffusionBlob<'b>,
    kernel: VerifiedKernel,
    /// The f32 work between the products compiled for AVX2 (8 lanes), with any SIMD kernel: the
    /// same bits as the baseline build (only IEEE adds, multiplies, divides and square roots,
    /// never fused), which the tests check against the plain reference on every kernel.
    wide: bool,
    s: &'s mut DiffusionScratch,
    seed: u64,
    next_index: u64,
    noise: NoiseStream,
    state: SamplerState,
    have_obs: bool,
    plan: Plan,
    // Cursor: pass `pass` (k = K − 1 − pass), op `op` of it, unit `chunk` of that op.
    pass: usize,
    op: usize,
    chunk: usize,
    done_units: usize,
    /// Noise values of the current pass drawn into the scratch's `z` so far.
    z_drawn: usize,
}

impl<'b, 's> DiffusionSampler<'b, 's> {
    /// A sampler of `blob` on `kernel`, with its noise seeded by `seed`, units of about
    /// `unit_macs` multiply-adds (at least one row group; [`DEFAULT_UNIT_MACS`]).
    #[must_use]
    pub fn new(
        blob: DiffusionBlob<'b>,
        kernel: VerifiedKernel,
        scratch: &'s mut DiffusionScratch,
        seed: u64,
        unit_macs: usize,
    ) -> Self {
        let plan = plan(&blob, unit_macs);
        DiffusionSampler {
            blob,
            kernel,
            wide: cfg!(target_arch = "x86_64")
                && kernel.kernel() != Kernel::Portable
                && CpuFeatures::detect().avx2,
            s: scratch,
            seed,
            next_index: 0,
            noise: NoiseStream::for_sample(seed, 0),
            state: SamplerState::Idle,
            have_obs: false,
            plan,
            pass: 0,
            op: 0,
            chunk: 0,
            done_units: 0,
            z_drawn: 0,
        }
    }

    /// The blob.
    #[must_use]
    pub fn blob(&self) -> &DiffusionBlob<'b> {
        &self.blob
    }

    /// Units of work in one sample (all `K` passes).
    #[must_use]
    pub fn units_per_sample(&self) -> usize {
        self.plan.units
    }

    /// Units per tick that finish a sample in `ticks` ticks (`⌈units / ticks⌉`, `ticks ≥ 1`).
    #[must_use]
    pub fn units_per_tick(&self, ticks: u32) -> usize {
        self.plan.units.div_ceil(ticks.max(1) as usize)
    }

    /// Work of one sample in the model of [`Self::advance_work`] (multiply-add equivalents).
    #[must_use]
    pub fn work_per_sample(&self) -> u64 {
        self.plan.total_work
    }

    /// Work per tick that finishes a sample in `ticks` ticks with [`Self::advance_work`]
    /// (`⌈work / ticks⌉`, `ticks ≥ 1`).
    #[must_use]
    pub fn work_per_tick(&self, ticks: u32) -> u64 {
        self.plan.total_work.div_ceil(ticks.max(1) as u64)
    }

    /// Runs units of the current sample until their modelled work reaches `budget` (at least one
    /// unit; a unit's work is its multiply-adds, its outputs, and the preparation it starts with);
    /// returns the state after them. Every call but a sample's last does at least `budget`, so
    /// `budget = work_per_tick(n)` finishes a sample within `n` calls, and each does at most
    /// `budget` plus one unit: the work is spread more evenly over the ticks than by a count of
    /// units, whose work differs (a layer's first unit prepares its input).
    pub fn advance_work(&mut self, budget: u64) -> SamplerState {
        let mut done = 0u64;
        while self.state == SamplerState::Running && (done == 0 || done < budget) {
            done += self.next_unit_work();
            self.run_unit();
        }
        self.state
    }

    /// Modelled work of the unit the next [`Self::advance`] or [`Self::advance_work`] runs
    /// (multiply-add equivalents; what [`Self::advance_work`] counts against its budget). A host
    /// or benchmark can time units against it to check the model on its CPU.
    #[must_use]
    pub fn next_unit_work(&self) -> u64 {
        let d = self.blob.dims();
        let op = op_at(self.op, d.blocks);
        let (dense, _, tokens) = op_shape(&self.blob, op);
        let rows = self.plan.rows[self.op];
        let o0 = self.chunk * rows;
        let r = (o0 + rows).min(dense.n_out) - o0;
        let mut w = (dense.n_in as u64 + work::OUT) * (tokens * r) as u64;
        if self.chunk == 0 {
            w += self.plan.prepare[self.op];
        }
        w + work::NOISE * self.unit_draws() as u64
    }

    /// Noise values the next unit draws ahead: `noise_per_unit` in a pass with `k > 0` until the
    /// pass has its `T_p · A`, and at the pass's last unit (the head's last chunk) all that is
    /// left. The draws come from the sample's stream in its order, so the values are those of
    /// drawing them all at the reverse step.
    fn unit_draws(&self) -> usize {
        let d = self.blob.dims();
        if self.pass + 1 >= d.steps {
            return 0;
        }
        let left = d.horizon * d.n_act - self.z_drawn;
        let last =
            op_at(self.op, d.blocks) == Op::Head && self.chunk + 1 == self.plan.chunks[self.op];
        if last {
            left
        } else {
            left.min(self.plan.noise_per_unit)
        }
    }

    /// Where the sampler stands.
    #[must_use]
    pub fn state(&self) -> SamplerState {
        self.state
    }

    /// Units done in the current sample.
    #[must_use]
    pub fn done_units(&self) -> usize {
        self.done_units
    }

    /// The index the next [`Self::begin`] gives its sample (its noise stream is
    /// `NoiseStream::for_sample(seed, index)`).
    #[must_use]
    pub fn next_sample_index(&self) -> u64 {
        self.next_index
    }

    /// Records an observation frame. At an episode's start every one of the `T_o` frames becomes
    /// `obs` (as the trainer's student does); otherwise the oldest frame drops out.
    ///
    /// # Errors
    /// The length, a non-finite value or a value outside the blob's valid range; the history is then
    /// unchanged.
    pub fn push_observation(
        &mut self,
        obs: &[f32],
        episode_start: bool,
    ) -> Result<(), SampleError> {
        let d = self.blob.dims();
        if obs.len() != d.n_obs {
            return Err(SampleError::ObservationShape);
        }
        for (i, &v) in obs.iter().enumerate() {
            if !v.is_finite() {
                return Err(SampleError::NonFiniteObservation);
            }
            let (_, _, lo, hi) = self.blob.obs_channel(i);
            if v < lo || v > hi {
                return Err(SampleError::ObservationOutOfRange(i));
            }
        }
        let (o, to) = (d.n_obs, d.obs_frames);
        let h = &mut self.s.history[..o * to];
        if episode_start || !self.have_obs {
            for f in 0..to {
                h[f * o..(f + 1) * o].copy_from_slice(obs);
            }
        } else {
            h.copy_within(o.., 0);
            h[(to - 1) * o..].copy_from_slice(obs);
        }
        self.have_obs = true;
        Ok(())
    }

    /// Starts a sample from the pushed frames (abandoning one in progress): normalises them, draws
    /// `x_{K−1} ~ N(0, I)` from the sample's noise stream. No dense layer runs yet.
    ///
    /// # Errors
    /// [`SampleError::NoObservation`].
    pub fn begin(&mut self) -> Result<(), SampleError> {
        if !self.have_obs {
            return Err(SampleError::NoObservation);
        }
        let d = self.blob.dims();
        normalise_frames(&self.blob, self.s);
        self.noise = NoiseStream::for_sample(self.seed, self.next_index);
        self.next_index = self.next_index.wrapping_add(1);
        self.noise.fill(&mut self.s.x[..d.horizon * d.n_act]);
        self.state = SamplerState::Running;
        self.pass = 0;
        self.op = 0;
        self.chunk = 0;
        self.done_units = 0;
        self.z_drawn = 0;
        Ok(())
    }

    /// Runs up to `max_units` units of the current sample; returns the state after them.
    pub fn advance(&mut self, max_units: usize) -> SamplerState {
        let mut n = 0;
        while n < max_units && self.state == SamplerState::Running {
            self.run_unit();
            n += 1;
        }
        self.state
    }

    /// Runs the current sample to its end.
    pub fn finish(&mut self) -> SamplerState {
        self.advance(usize::MAX)
    }

    fn run_unit(&mut self) {
        #[cfg(target_arch = "x86_64")]
        if self.wide {
            // SAFETY: `wide` is set only when CPUID reported AVX2 with OS support.
            unsafe { self.run_unit_avx2() };
            return;
        }
        self.run_unit_body();
    }

    /// [`Self::run_unit_body`] with everything it inlines compiled for AVX2.
    ///
    /// # Safety
    /// The CPU and OS must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_unit_avx2(&mut self) {
        self.run_unit_body();
    }

    #[inline(always)]
    fn run_unit_body(&mut self) {
        let d = self.blob.dims();
        let k = d.steps - 1 - self.pass;
        let op = op_at(self.op, d.blocks);
        if self.chunk == 0 {
            prepare(&self.blob, self.s, op, k);
        }
        let draws = self.unit_draws();
        self.noise
            .fill(&mut self.s.z[self.z_drawn..self.z_drawn + draws]);
        self.z_drawn += draws;
        let (dense, first, tokens) = op_shape(&self.blob, op);
        let rows = self.plan.rows[self.op];
        let o0 = self.chunk * rows;
        let o1 = (o0 + rows).min(dense.n_out);
        let view = self.blob.dense(&dense);
        let len = row_len(dense.n_in);
        let stride = row_stride(dense.n_in);
        let w = &view.weights[o0 * len..];
        let r = o1 - o0;
        view.scales_and_biases(o0, &mut self.s.w_scale[..r], &mut self.s.w_bias[..r]);
        // Tokens in pairs: one pass over the unit's weights for two inputs.
        let mut t = first;
        while t < first + tokens {
            let (a0, a1) = self.s.acc.split_at_mut(MAX_HIDDEN);
            if t + 1 < first + tokens {
                let (x0, x1) = (
                    &self.s.xq[t * stride..(t + 1) * stride],
                    &self.s.xq[(t + 1) * stride..(t + 2) * stride],
                );
                self.kernel
                    .dot_rows2(w, dense.n_in, x0, x1, &mut a0[..r], &mut a1[..r]);
                store_rows(&self.blob, self.s, op, t, o0, r, 0);
                store_rows(&self.blob, self.s, op, t + 1, o0, r, 1);
                t += 2;
            } else {
                let x = &self.s.xq[t * stride..(t + 1) * stride];
                self.kernel.dot_rows(w, dense.n_in, x, &mut a0[..r]);
                store_rows(&self.blob, self.s, op, t, o0, r, 0);
                t += 1;
            }
        }
        self.done_units += 1;
        self.chunk += 1;
        if self.chunk < self.plan.chunks[self.op] {
            return;
        }
        self.chunk = 0;
        if op == Op::Head {
            reverse_step(&self.blob, self.s, k);
            self.z_drawn = 0;
            if k == 0 {
                self.state = SamplerState::Done;
                return;
            }
            self.pass += 1;
            self.op = 1; // the observation tokens' embedding is the same for every pass
        } else {
            self.op += 1;
        }
    }

    /// The finished sample's action sequence `x₀` (`T_p · A` values in `[−1, 1]`, action `j` at
    /// `j·A`), or `None` before a sample finished.
    #[must_use]
    pub fn sequence(&self) -> Option<&[f32]> {
        let d = self.blob.dims();
        (self.state == SamplerState::Done).then(|| &self.s.x[..d.horizon * d.n_act])
    }

    /// The first action of the finished sample (`T_a = 1`) as joint targets:
    /// `clamp(offset + scale · a, joint min, joint max)`; `false` (and `out` untouched) before a
    /// sample finished.
    ///
    /// # Errors
    /// [`SampleError::OutputShape`] unless `out` is `n_act` long.
    pub fn targets(&self, out: &mut [f32]) -> Result<bool, SampleError> {
        let d = self.blob.dims();
        if out.len() != d.n_act {
            return Err(SampleError::OutputShape);
        }
        let Some(seq) = self.sequence() else {
            return Ok(false);
        };
        for (j, t) in out.iter_mut().enumerate() {
            let (scale, offset, lo, hi) = self.blob.act_channel(j);
            *t = (offset + scale * seq[j]).clamp(lo, hi);
        }
        Ok(true)
    }
}

impl DiffusionScratch {
    pub(crate) fn history_mut(&mut self) -> &mut [f32] {
        &mut self.history
    }

    pub(crate) fn x_mut(&mut self) -> &mut [f32] {
        &mut self.x
    }

    pub(crate) fn z_mut(&mut self) -> &mut [f32] {
        &mut self.z
    }

    pub(crate) fn xq_row(&self, t: usize, stride: usize) -> &[i8] {
        &self.xq[t * stride..(t + 1) * stride]
    }

    pub(crate) fn token_scale(&self, t: usize) -> f32 {
        self.xs[t]
    }
}
