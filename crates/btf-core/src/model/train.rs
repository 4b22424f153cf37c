//! CPU training of the neural representations from any [`SampleSource`].
//!
//! One step: draw a minibatch of (texel, measured view-light pair) samples from the training
//! pairs; evaluate the model on (optionally blurred) planes; L1 loss; backpropagate by hand
//! through the MLP into the planes; Adam. Written for speed: the batch is cut into chunks (a few
//! per thread where their buffers are cheap, so that work stealing evens out unequal cores:
//! [`auto_chunks`]), each chunk runs the blocked SIMD kernels of [`super::mlp`] with its own
//! gradient buffers (no per-sample allocation), and the chunks' gradients are reduced in chunk
//! order, so a run is deterministic for a given seed and chunk count (recorded in the model).
//!
//! Schedule: the learning rates decay exponentially from their start values to
//! `final_lr_ratio` times them over the run. Coarse to fine: the planes are blurred by a Gaussian
//! whose standard deviation falls linearly from `blur_start` texels to 0 over the first
//! `blur_fraction` of the run (the gradient goes through the blur's adjoint).
//!
//! Validation: a held-out set of (view, light) pairs (never trained on) gives L1 and PSNR
//! (peak 1) on a fixed sample of their texels.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use glam::Vec3;
use rayon::prelude::*;

use super::mlp::{Activations, Kernel, LANES, MlpGrads};
use super::neural::{BlockTaps, DirectionCode, NeuralModel, TrainSample};
use super::plane::{Addressing, blur_adjoint_in_place, blur_into};
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::samples::{SampleIndex, SampleSource};
use crate::split::Split;

/// The training loss on each RGB component's error e = model - target.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Loss {
    /// |e|: the paper's loss (robust to outliers; the default).
    #[default]
    L1,
    /// e^2: what PSNR measures (mean squared error).
    L2,
}

impl Loss {
    /// The command-line name (`l1`, `l2`).
    pub fn name(self) -> &'static str {
        match self {
            Loss::L1 => "l1",
            Loss::L2 => "l2",
        }
    }

    /// The loss of one error and its derivative d loss / d e.
    #[inline]
    pub fn of(self, e: f32) -> (f32, f32) {
        match self {
            Loss::L1 => (
                e.abs(),
                if e > 0.0 {
                    1.0
                } else if e < 0.0 {
                    -1.0
                } else {
                    0.0
                },
            ),
            Loss::L2 => (e * e, 2.0 * e),
        }
    }
}

/// The default weight of the direction planes' roughness prior
/// ([`TrainConfig::dir_smoothness`]), chosen on the validation pairs (seed 1, 1,000 steps, 48^2,
/// the seven built-in materials: 0 / 0.003 / 0.03 / 0.3 / 1 / 3 gave 36.31 / 36.34 / 36.41 /
/// 36.70 / 36.66 / 36.70 dB; the smallest at the plateau). On three seeds' test pairs it gains
/// 0.18 dB mean test PSNR and 0.55 dB off the dome (docs/BENCHMARKS.md).
pub const DIR_SMOOTHNESS: f32 = 0.3;

/// Training hyper-parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    /// Optimiser steps (the run ends at this step or when `time_budget` runs out).
    pub steps: u64,
    /// Wall-clock budget in seconds (None = steps only). The schedules (the plane blur, the
    /// learning-rate decay) follow the larger of the steps' fraction and the budget's, so a run
    /// the clock ends is annealed when it ends ([`schedule_fraction`]); steps beyond what the
    /// budget reaches train for the whole budget.
    pub time_budget_s: Option<f64>,
    /// Samples per step.
    pub batch: usize,
    /// Adam learning rate of the planes at the start.
    pub lr_planes: f32,
    /// Adam learning rate of the MLP at the start.
    pub lr_mlp: f32,
    /// Final learning rate as a fraction of the start.
    pub final_lr_ratio: f32,
    /// Initial blur of the planes, texels (0 = none).
    pub blur_start: f32,
    /// Fraction of the run over which the blur falls to 0.
    pub blur_fraction: f32,
    /// Fraction of measured (view, light) pairs in the test set (never trained on, never
    /// validated on; see [`crate::split`]).
    pub holdout_fraction: f32,
    /// Fraction of measured (view, light) pairs in the validation set (never trained on; the
    /// progress's held-out figures; choices are made on it). Files written before it existed
    /// read as 0 (their held-out pairs were one set).
    #[serde(default)]
    pub validation_fraction: f32,
    /// Seed of initialisation, sampling and the held-out split.
    pub seed: u64,
    /// Chunks per step: each draws its samples from its own seeded stream into its own
    /// gradient buffers, and the chunks' gradients are summed in chunk order, so a run is the
    /// same for a given seed and chunk count whatever the threads. 0 (the default) =
    /// [`auto_chunks`] for the model and this machine's threads, resolved when training starts
    /// ([`Trainer::config`]); model files and checkpoints record the count used, and a resume
    /// keeps it.
    pub chunks: usize,
    /// Validate every this many steps (and at the end).
    pub validate_every: u64,
    /// Held-out samples used for validation.
    pub validation_samples: usize,
    /// The loss (files written before it existed trained with L1).
    #[serde(default)]
    pub loss: Loss,
    /// Weight of the direction planes' roughness prior ([`crate::model::plane::roughness_grad`]:
    /// the mean squared difference of neighbouring texels of f_H and f_D, added to the loss), so
    /// that texels between measured directions follow their neighbours; 0 = none (files
    /// written before it existed).
    #[serde(default)]
    pub dir_smoothness: f32,
    /// Lights each training batch draws per (texel, view): 1 = every sample independent (the
    /// default), 0 = the source's choice ([`SampleSource::lights_per_view_hint`]: the generator
    /// shares its view ray's hit between them, 4; measured sources 1). On the generator at
    /// 400^2, 4 lights per view hit train 1.4x the samples per second but, the samples
    /// correlated, reach the same validation PSNR in the same time (docs/BENCHMARKS.md), so
    /// the default stays independent. Files written before it existed drew independently.
    #[serde(default = "independent_draws")]
    pub lights_per_view: usize,
}

fn independent_draws() -> usize {
    1
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 2000,
            time_budget_s: None,
            batch: 1 << 15,
            lr_planes: 1e-2,
            lr_mlp: 2e-3,
            final_lr_ratio: 0.05,
            blur_start: 2.0,
            blur_fraction: 0.4,
            holdout_fraction: crate::split::TEST_FRACTION,
            validation_fraction: crate::split::VALIDATION_FRACTION,
            seed: 1,
            chunks: 0,
            validate_every: 250,
            validation_samples: 1 << 15,
            loss: Loss::L1,
            dir_smoothness: DIR_SMOOTHNESS,
            lights_per_view: 1,
        }
    }
}

/// [`texel_order_in_place`] into a new vector (for tests).
#[cfg(test)]
fn texel_order(mut drawn: Vec<SampleIndex>, w: u32, h: u32) -> Vec<SampleIndex> {
    texel_order_in_place(&mut drawn, &mut Vec::new(), &mut Vec::new(), w, h);
    drawn
}

/// `items` ordered by texel (row y, then column x; stable: draws of one texel keep their
/// order), by two counting passes (columns, then rows): O(n + w + h), where a comparison sort
/// of a 65,536-sample batch was 3-4 % of a training step. In place, through the buffers `tmp`
/// and `start` (kept by the caller from step to step: a batch's few MB freshly allocated every
/// step cost page faults).
fn texel_order_in_place(
    items: &mut Vec<SampleIndex>,
    tmp: &mut Vec<SampleIndex>,
    start: &mut Vec<usize>,
    w: u32,
    h: u32,
) {
    let mut pass = |from: &[SampleIndex], to: &mut Vec<SampleIndex>, buckets: u32, key: fn(&SampleIndex) -> u32| {
        start.clear();
        start.resize(buckets as usize + 1, 0);
        for i in from {
            start[key(i) as usize + 1] += 1;
        }
        for b in 0..buckets as usize {
            start[b + 1] += start[b];
        }
        // Every place of `to` is written below (a permutation of `from`): sized, not copied.
        to.truncate(from.len());
        to.resize(from.len(), SampleIndex { view: 0, light: 0, x: 0, y: 0 });
        for item in from {
            let b = &mut start[key(item) as usize];
            to[*b] = *item;
            *b += 1;
        }
    };
    pass(items, tmp, w, |i| i.x);
    pass(tmp, items, h, |i| i.y);
}

/// What one draw of a batch writes, kept by a chunk from step to step.
#[derive(Debug, Default)]
struct DrawBuffers {
    /// The draws (a draw's pair is `view * lights + light`).
    drawn: Vec<SampleIndex>,
    tmp: Vec<SampleIndex>,
    start: Vec<usize>,
    values: Vec<Vec3>,
    /// The drawn batch.
    samples: Vec<TrainSample>,
}

/// How far through its schedules (blur, learning-rate decay) a run is, in [0, 1]: the fraction
/// of its steps done or, with a time budget, of the budget spent, whichever is larger. Keyed
/// to steps alone, a run given more steps than its budget reaches would end before its blur
/// had fallen or its learning rate decayed (measured: 30 minutes at 400^2 with a million steps
/// ended 3 % through its schedules, its validation PSNR falling after the first minute).
pub fn schedule_fraction(step: u64, steps: u64, elapsed_s: f64, budget_s: Option<f64>) -> f32 {
    let by_steps = if steps == 0 { 0.0 } else { step as f64 / steps as f64 };
    let by_time = budget_s.filter(|b| *b > 0.0).map_or(0.0, |b| elapsed_s.max(0.0) / b);
    by_steps.max(by_time).min(1.0) as f32
}

/// The longest wall-clock budget accepted, seconds (a year).
pub const MAX_TIME_BUDGET_S: f64 = 365.0 * 24.0 * 3600.0;

/// The largest initial blur accepted, texels of f_U (a blur wider than a plane only averages it).
pub const MAX_BLUR_TEXELS: f32 = 64.0;

impl TrainConfig {
    /// The split of `n_pairs` pairs this configuration trains on (its seed and fractions).
    pub fn split(&self, n_pairs: usize) -> Result<Split> {
        Split::with_fractions(n_pairs, self.holdout_fraction, self.validation_fraction, self.seed)
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidArgument(m));
        if self.steps == 0 && self.time_budget_s.is_none() {
            return bad("training needs --steps > 0 or a --time budget".into());
        }
        if self.lights_per_view > 1024 {
            return bad(format!("{} lights per (texel, view) outside 0..=1024", self.lights_per_view));
        }
        if self.batch < LANES || self.batch > 1 << 24 {
            return bad(format!("batch {} outside {LANES}..=16777216", self.batch));
        }
        if !(self.lr_planes > 0.0 && self.lr_mlp > 0.0 && self.lr_planes < 10.0 && self.lr_mlp < 10.0) {
            return bad(format!("learning rates {} and {} must be in (0, 10)", self.lr_planes, self.lr_mlp));
        }
        if let Some(t) = self.time_budget_s
            && !(t > 0.0 && t <= MAX_TIME_BUDGET_S)
        {
            return bad(format!("time budget {t} s outside (0, {MAX_TIME_BUDGET_S}] (a year)"));
        }
        if !(0.0..=MAX_BLUR_TEXELS).contains(&self.blur_start) {
            return bad(format!("blur {} texels outside 0..={MAX_BLUR_TEXELS}", self.blur_start));
        }
        if !(0.0..=1e3).contains(&self.dir_smoothness) {
            return bad(format!("direction smoothness {} outside 0..=1000", self.dir_smoothness));
        }
        if !(0.0..=1.0).contains(&self.blur_fraction) || !(0.0..=1.0).contains(&self.final_lr_ratio) {
            return bad("blur fraction and final learning-rate ratio must be in [0, 1]".into());
        }
        if self.validation_samples > 1 << 24 {
            return bad(format!("{} validation samples (at most 16777216)", self.validation_samples));
        }
        if !(0.0..1.0).contains(&self.validation_fraction) || self.holdout_fraction + self.validation_fraction >= 1.0 {
            return bad("test and validation fractions must be in [0, 1) and together below 1".into());
        }
        if !(0.0..1.0).contains(&self.holdout_fraction) {
            return bad("holdout fraction must be in [0, 1)".into());
        }
        if self.chunks > MAX_CHUNKS {
            return bad(format!("{} chunks per step (at most {MAX_CHUNKS}; 0 = automatic)", self.chunks));
        }
        Ok(())
    }
}

/// The most chunks a step is cut into ([`TrainConfig::chunks`]).
pub const MAX_CHUNKS: usize = 1024;

/// Chunks per step at most per thread ([`auto_chunks`]).
pub const CHUNKS_PER_THREAD: usize = 4;

/// The chunk count [`TrainConfig::chunks`] = 0 resolves to, for `threads` threads, `batch`
/// samples per step and `grad_values` gradient values per chunk (the planes' and the MLP's:
/// each chunk zeroes and sums its own every step). Up to [`CHUNKS_PER_THREAD`] chunks per thread,
/// so that rayon's work stealing evens out threads that run at different speeds (a shared
/// host's cores, a hybrid CPU's performance and efficiency cores): with one chunk per thread a
/// step waits for its slowest thread, and on Machine C (two vCPUs of a shared host) 300 steps
/// of the dense leather 64^2 averaged 2.10 M samples/s with 2 chunks against 2.37 with 8
/// (docs/BENCHMARKS.md). Each extra chunk's buffers cost about `grad_values / (900 batch)` of a
/// step there (9 % for two more at the 400^2 f_U of UBO2014's materials, batch 32,768), so
/// chunks are added only while the extra ones cost under about 3 %, and only while each chunk
/// keeps 1,024 samples or more. Never fewer chunks than threads (up to [`MAX_CHUNKS`]).
pub fn auto_chunks(threads: usize, batch: usize, grad_values: usize) -> usize {
    let threads = threads.clamp(1, MAX_CHUNKS);
    // Extra chunks e cost e * grad_values / (900 batch) <= 3 %: e <= 27 batch / grad_values.
    let cheap = 1 + 27 * batch / (threads * grad_values.max(1));
    let full = batch / (threads * 1024);
    threads * cheap.min(full).clamp(1, CHUNKS_PER_THREAD).min(MAX_CHUNKS / threads)
}

/// Adam (Kingma and Ba 2015) state of one parameter group.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
}

/// Adam's beta1.
pub const ADAM_BETA1: f32 = 0.9;
/// Adam's beta2.
pub const ADAM_BETA2: f32 = 0.99;
/// Adam's epsilon.
pub const ADAM_EPS: f32 = 1e-8;

impl Adam {
    /// Zero state for `n` parameters.
    pub fn new(n: usize) -> Self {
        Self { m: vec![0.0; n], v: vec![0.0; n] }
    }

    /// One update of `params` with `grads` at step `t` (1-based) and learning rate `lr`.
    pub fn update(&mut self, params: &mut [f32], grads: &[f32], lr: f32, t: u64) {
        let b1t = 1.0 - ADAM_BETA1.powi(t as i32);
        let b2t = 1.0 - ADAM_BETA2.powi(t as i32);
        let step = lr * b2t.sqrt() / b1t;
        params
            .par_chunks_mut(1 << 14)
            .zip(grads.par_chunks(1 << 14))
            .zip(self.m.par_chunks_mut(1 << 14).zip(self.v.par_chunks_mut(1 << 14)))
            .for_each(|((p, g), (m, v))| {
                for i in 0..p.len() {
                    m[i] = ADAM_BETA1 * m[i] + (1.0 - ADAM_BETA1) * g[i];
                    v[i] = ADAM_BETA2 * v[i] + (1.0 - ADAM_BETA2) * g[i] * g[i];
                    p[i] -= step * m[i] / (v[i].sqrt() + ADAM_EPS);
                }
            });
    }
}

/// The two-way split of earlier builds (`n_pairs` pairs, a seeded shuffle, the first `fraction`
/// held out): (training, held-out). The held-out pairs are [`Split`]'s test set of the same seed;
/// new code uses [`Split`] and its three sets.
pub fn heldout_split(n_pairs: usize, fraction: f32, seed: u64) -> (Vec<u32>, Vec<u32>) {
    let mut order: Vec<u32> = (0..n_pairs as u32).collect();
    let mut rng = Rng::new(seed ^ 0x5A17);
    for i in (1..order.len()).rev() {
        order.swap(i, rng.below(i as u32 + 1) as usize);
    }
    let n_held = if fraction > 0.0 && n_pairs > 1 {
        ((n_pairs as f32 * fraction).round() as usize).clamp(1, n_pairs - 1)
    } else {
        0
    };
    (order[n_held..].to_vec(), order[..n_held].to_vec())
}

/// What a progress callback sees.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainStatus {
    /// Steps done.
    pub step: u64,
    /// Steps planned.
    pub total_steps: u64,
    /// Mean L1 of the last step's minibatch.
    pub loss: f64,
    /// Latest validation PSNR (dB, peak 1), if any.
    pub val_psnr: Option<f64>,
    /// Latest validation L1.
    pub val_l1: Option<f64>,
    /// Wall-clock seconds spent training in this process.
    pub elapsed_s: f64,
    /// Training throughput, samples per second (forward + backward + update).
    pub samples_per_s: f64,
}

/// Optimiser state that a checkpoint carries besides the model.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimizerState {
    /// Steps done.
    pub step: u64,
    /// Adam state per parameter group, in [`NeuralModel::param_groups`] order.
    pub adam: Vec<Adam>,
}

/// A training run.
pub struct Trainer<'a> {
    source: &'a dyn SampleSource,
    /// The model being trained.
    pub model: NeuralModel,
    /// Hyper-parameters.
    pub config: TrainConfig,
    state: OptimizerState,
    split: Split,
    codes: Vec<DirectionCode>,
    /// Parallax slope per view.
    slopes: Vec<glam::Vec2>,
    validation: Vec<TrainSample>,
    /// Lights per (texel, view) of the training draws (`TrainConfig::lights_per_view`
    /// resolved), and each view's training lights (for draws of more than one).
    group: usize,
    view_lights: Vec<Vec<u32>>,
    kernel: Kernel,
    last_val: Option<(f64, f64)>,
    best_loss: f64,
    /// Seconds of the time budget spent in this run (set by [`Self::run_with_snapshots`]).
    clock_s: f64,
    /// Where checkpoints go, and how often (steps).
    pub checkpoint: Option<(PathBuf, u64)>,
    buffers: Vec<ChunkBuffers>,
    /// The blurred copy of the model the forward pass reads while the coarse-to-fine blur
    /// runs, and the blur's scratch: kept across steps, so that no plane-sized buffer is
    /// allocated per step.
    blurred: Option<NeuralModel>,
    blur_scratch: Vec<f32>,
    /// The pole's ring points' taps in f_D (its shape's, found at the first step that needs
    /// them): every step's ring table and its adjoint go through them.
    ring_taps: Option<crate::model::neural::pole::RingTaps>,
}

/// Scratch of one chunk of a training step, kept across steps.
struct ChunkBuffers {
    draw: DrawBuffers,
    acts: Activations,
    taps: BlockTaps,
    mg: MlpGrads,
    pg: [Vec<f32>; 4],
    flat: Vec<f32>,
    loss: f64,
}

impl<'a> Trainer<'a> {
    /// Starts from a fresh model (or from `resume`: a model and optimiser state from a
    /// checkpoint) on `source`.
    pub fn new(
        source: &'a dyn SampleSource,
        model: NeuralModel,
        config: TrainConfig,
        resume: Option<OptimizerState>,
    ) -> Result<Self> {
        let mut config = config;
        config.validate()?;
        model.validate()?;
        if config.chunks == 0 {
            let grads = model.param_groups().iter().map(|g| g.1).sum::<usize>();
            config.chunks = auto_chunks(rayon::current_num_threads(), config.batch, grads);
        }
        if model.plane_u.width() != source.width() || model.plane_u.height() != source.height() {
            return Err(Error::ShapeMismatch(format!(
                "model plane is {}x{}, data is {}x{}",
                model.plane_u.width(),
                model.plane_u.height(),
                source.width(),
                source.height()
            )));
        }
        let (nv, nl) = (source.views().len(), source.lights().len());
        let n_pairs = nv * nl;
        if n_pairs > u32::MAX as usize {
            return Err(Error::InvalidSize("too many direction pairs".into()));
        }
        let codes: Vec<DirectionCode> = (0..n_pairs)
            .map(|p| model.direction_code(source.views().directions()[p / nl], source.lights().directions()[p % nl]))
            .collect();
        let split = config.split(n_pairs)?;
        let group = match config.lights_per_view {
            0 => source.lights_per_view_hint().clamp(1, 1024),
            g => g,
        };
        let mut view_lights = Vec::new();
        if group > 1 {
            view_lights = vec![Vec::new(); nv];
            for &p in &split.train {
                view_lights[p as usize / nl].push(p % nl as u32);
            }
        }
        let state = match resume {
            Some(s) => {
                let groups = model.param_groups();
                if s.adam.len() != groups.len()
                    || s.adam.iter().zip(&groups).any(|(a, g)| a.m.len() != g.1 || a.v.len() != g.1)
                {
                    return Err(Error::ShapeMismatch("checkpoint optimiser state does not match the model".into()));
                }
                s
            }
            None => OptimizerState { step: 0, adam: model.param_groups().iter().map(|g| Adam::new(g.1)).collect() },
        };
        let mut t = Self {
            source,
            model,
            config,
            state,
            split,
            codes,
            slopes: source.views().directions().iter().map(|&v| super::neural::parallax_slope(v)).collect(),
            validation: Vec::new(),
            group,
            view_lights,
            kernel: Kernel::detect(),
            last_val: None,
            best_loss: f64::INFINITY,
            clock_s: 0.0,
            checkpoint: None,
            buffers: Vec::new(),
            blurred: None,
            blur_scratch: Vec::new(),
            ring_taps: None,
        };
        t.validation =
            t.draw(&t.split.validation.clone(), t.config.validation_samples, 1, &mut Rng::new(t.config.seed ^ 0xFA11));
        Ok(t)
    }

    /// The configuration this trainer runs (its chunk count resolved: never 0).
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Steps done so far.
    pub fn step(&self) -> u64 {
        self.state.step
    }

    /// The optimiser state (for checkpoints).
    pub fn optimizer_state(&self) -> &OptimizerState {
        &self.state
    }

    /// The split of the data's (view, light) pairs: training draws from `train` only, the
    /// progress's held-out figures come from `validation`, `test` is never touched.
    pub fn split(&self) -> &Split {
        &self.split
    }

    /// `n` random samples (a random texel of a random pair of `pairs`), in groups of `group`
    /// lights per (texel, view) when `group` > 1 (the first pair of a group drawn from `pairs`,
    /// the others' lights from its view's training lights: `pairs` must then be the training
    /// pairs).
    fn draw(&self, pairs: &[u32], n: usize, group: usize, rng: &mut Rng) -> Vec<TrainSample> {
        let mut b = DrawBuffers::default();
        self.draw_into(pairs, n, group, rng, &mut b);
        b.samples
    }

    /// [`Self::draw`] into `b.samples`, through buffers kept from the last draw.
    fn draw_into(&self, pairs: &[u32], n: usize, group: usize, rng: &mut Rng, b: &mut DrawBuffers) {
        b.samples.clear();
        if pairs.is_empty() || n == 0 {
            return;
        }
        let (w, h) = (self.source.width(), self.source.height());
        let nl = self.source.lights().len() as u32;
        let drawn = &mut b.drawn;
        drawn.clear();
        drawn.reserve(n);
        while drawn.len() < n {
            let p = pairs[rng.below(pairs.len() as u32) as usize];
            let first = SampleIndex { view: p / nl, light: p % nl, x: rng.below(w), y: rng.below(h) };
            drawn.push(first);
            if group > 1 {
                let lights = &self.view_lights[first.view as usize];
                for _ in 1..group.min(n - drawn.len() + 1) {
                    let light = lights[rng.below(lights.len() as u32) as usize];
                    drawn.push(SampleIndex { light, ..first });
                }
            }
        }
        // The same draws in texel order: the batch (and so its summed gradient) is the same set,
        // but neighbouring samples now read and scatter into neighbouring texels of the planes
        // (at 400^2 x 8 channels f_U and its gradient are 5 MB each, beyond this CPU's caches:
        // random order made fetch and scatter a third of a step) and of a factorised file.
        texel_order_in_place(drawn, &mut b.tmp, &mut b.start, w, h);
        b.values.clear();
        b.values.resize(n, Vec3::ZERO);
        self.source.sample_batch(drawn, &mut b.values);
        b.samples.extend(drawn.iter().zip(&b.values).map(|(i, &target)| TrainSample {
            uv: super::plane::texel_centre(i.x, i.y, w, h),
            code: self.codes[(i.view * nl + i.light) as usize],
            slope: self.slopes[i.view as usize],
            target,
        }));
    }

    fn progress_fraction(&self) -> f32 {
        schedule_fraction(self.state.step, self.config.steps, self.clock_s, self.config.time_budget_s)
    }

    /// The plane blur at the current step, texels.
    pub fn current_blur(&self) -> f32 {
        let f = self.progress_fraction();
        if self.config.blur_fraction <= 0.0 || f >= self.config.blur_fraction {
            0.0
        } else {
            self.config.blur_start * (1.0 - f / self.config.blur_fraction)
        }
    }

    /// The blur of the direction planes for positional blur `sigma`: direction planes smaller
    /// than f_U are blurred in proportion to their size, larger ones by `sigma` at most (the
    /// blur's cost grows with its width: 512-texel direction planes under a 64-texel f_U would
    /// otherwise take an 8x wider kernel every step, whatever the batch).
    fn direction_blur(&self, sigma: f32) -> f32 {
        let ratio = self.model.config.dir_resolution() as f32 / self.model.plane_u.width().max(1) as f32;
        sigma * ratio.min(1.0)
    }

    /// The learning-rate factor at the current step.
    pub fn lr_factor(&self) -> f32 {
        self.config.final_lr_ratio.powf(self.progress_fraction())
    }

    /// One optimiser step; returns the minibatch's mean L1.
    pub fn train_step(&mut self) -> Result<f64> {
        // Per-chunk buffers live across steps (no page faults on fresh gradient memory).
        let mut buffers = std::mem::take(&mut self.buffers);
        let chunks = self.config.chunks;
        let per_chunk = self.config.batch.div_ceil(chunks);
        let step = self.state.step;
        let sigma = self.current_blur();
        let mut blurred = self.blurred.take();
        let mut scratch = std::mem::take(&mut self.blur_scratch);
        let ring_taps = match (self.ring_taps.take(), &self.model.plane_d) {
            (Some(t), Some(pd)) if t.fits(pd) => Some(t),
            (_, Some(pd)) if self.model.config.pole_blend() => Some(crate::model::neural::pole::RingTaps::new(pd)),
            _ => None,
        };
        let fwd: &NeuralModel = if sigma > 0.0 {
            // The model with blurred planes, written into the copy kept from the last step
            // (made again when there is none or the planes' shapes changed).
            let m = match &mut blurred {
                Some(m)
                    if m.config == self.model.config && m.plane_u.data().len() == self.model.plane_u.data().len() =>
                {
                    m.mlp.clone_from(&self.model.mlp);
                    m
                }
                _ => blurred.insert(self.model.clone()),
            };
            blur_into(&self.model.plane_u, sigma, Addressing::Wrap, &mut scratch, m.plane_u.data_mut());
            let sd = self.direction_blur(sigma);
            for (src, dst) in [(&self.model.plane_h, &mut m.plane_h), (&self.model.plane_d, &mut m.plane_d)] {
                if let (Some(p), Some(q)) = (src, dst.as_mut()) {
                    blur_into(p, sd, Addressing::Clamp, &mut scratch, q.data_mut());
                }
            }
            m.refresh_ring_with(ring_taps.as_ref());
            m
        } else {
            &self.model
        };
        let scale = 1.0 / self.config.batch as f32;
        let sizes = [
            fwd.plane_u.data().len(),
            fwd.plane_h.as_ref().map_or(0, |p| p.data().len()),
            fwd.plane_d.as_ref().map_or(0, |p| p.data().len()),
            fwd.ring_d.as_ref().map_or(0, |p| p.data().len()),
        ];
        let n_mlp = fwd.mlp.param_count();
        let kernel = self.kernel;
        let this = &*self;
        if buffers.len() != chunks || buffers[0].pg[0].len() != sizes[0] {
            buffers = (0..chunks)
                .map(|_| ChunkBuffers {
                    draw: DrawBuffers::default(),
                    acts: Activations::new(&fwd.mlp),
                    taps: BlockTaps::default(),
                    mg: MlpGrads::new(&fwd.mlp),
                    pg: [vec![0.0; sizes[0]], vec![0.0; sizes[1]], vec![0.0; sizes[2]], vec![0.0; sizes[3]]],
                    flat: vec![0.0; n_mlp],
                    loss: 0.0,
                })
                .collect();
        }
        buffers.par_iter_mut().enumerate().for_each(|(c, b)| {
            let n = per_chunk.min(this.config.batch.saturating_sub(c * per_chunk));
            let mut rng = Rng::stream(this.config.seed, step * chunks as u64 + c as u64);
            this.draw_into(&this.split.train, n, this.group, &mut rng, &mut b.draw);
            b.mg.clear();
            b.pg.iter_mut().for_each(|p| p.fill(0.0));
            b.flat.fill(0.0);
            b.loss = 0.0;
            for block in b.draw.samples.chunks(LANES) {
                b.loss += fwd.train_block(
                    kernel,
                    this.config.loss,
                    block,
                    scale,
                    &mut b.acts,
                    &mut b.taps,
                    &mut b.mg,
                    &mut b.pg,
                );
            }
            b.mg.reduce_into(&mut b.flat);
        });
        // Reduce in chunk order (deterministic: every value is the same sum in the same order
        // whatever the threads) into the first chunk's buffers. The plane gradients, as large as
        // the planes (5 MB each for a 400^2 x 8 f_U), are summed and checked for finite values
        // in one pass, in parallel over ranges of values (a non-finite range may stop the pass
        // early: the step then fails and the buffers are dropped).
        let (first, rest) = buffers.split_first_mut().expect("invariant: at least one chunk");
        let mut planes_finite = true;
        for g in 0..4 {
            const RANGE: usize = 1 << 14;
            planes_finite &= first.pg[g].par_chunks_mut(RANGE).enumerate().all(|(r, a)| {
                for b in rest.iter() {
                    a.iter_mut().zip(&b.pg[g][r * RANGE..]).for_each(|(a, x)| *a += x);
                }
                a.iter().all(|v| v.is_finite())
            });
        }
        for b in rest.iter() {
            first.loss += b.loss;
            first.flat.iter_mut().zip(&b.flat).for_each(|(a, x)| *a += x);
        }
        let loss = first.loss;
        let mut pg = std::mem::take(&mut first.pg);
        let mg = std::mem::take(&mut first.flat);
        let mean_loss = loss / (3 * self.config.batch) as f64;
        let finite = mean_loss.is_finite() && mg.iter().all(|g| g.is_finite()) && planes_finite;
        if !finite || mean_loss > 1e3 * self.best_loss.max(1e-6) {
            return Err(Error::Diverged {
                step: step + 1,
                loss: mean_loss,
                checkpoint: self.checkpoint.as_ref().map(|c| c.0.clone()),
            });
        }
        self.best_loss = self.best_loss.min(mean_loss);
        if let Some(pd) = &fwd.plane_d
            && !pg[3].is_empty()
        {
            // The ring table's gradient back to f_D, through the ring points it averages (a ring
            // table exists only with the pole blend, for which the step made the taps fit f_D).
            let t = ring_taps.as_ref().expect("invariant: the pole blend's ring taps were made at the step's start");
            let (d, rest) = pg.split_at_mut(3);
            crate::model::neural::pole::ring_table_adjoint_with(pd, t, &rest[0], &mut d[2]);
            rest[0].fill(0.0);
        }
        if sigma > 0.0 {
            blur_adjoint_in_place(&mut pg[0], &self.model.plane_u, sigma, Addressing::Wrap, &mut scratch);
            let sd = self.direction_blur(sigma);
            if let Some(p) = &self.model.plane_h {
                blur_adjoint_in_place(&mut pg[1], p, sd, Addressing::Clamp, &mut scratch);
            }
            if let Some(p) = &self.model.plane_d {
                blur_adjoint_in_place(&mut pg[2], p, sd, Addressing::Clamp, &mut scratch);
            }
        }
        self.blurred = blurred;
        self.blur_scratch = scratch;
        if self.config.dir_smoothness > 0.0 {
            let w = self.config.dir_smoothness;
            if let Some(p) = &self.model.plane_h {
                crate::model::plane::roughness_grad(p, w, &mut pg[1]);
            }
            if let Some(p) = &self.model.plane_d {
                crate::model::plane::roughness_grad(p, w, &mut pg[2]);
            }
        }
        // Adam per group.
        let t = step + 1;
        let f = self.lr_factor();
        let (lr_p, lr_m) = (self.config.lr_planes * f, self.config.lr_mlp * f);
        let mut g = 0;
        self.state.adam[g].update(self.model.plane_u.data_mut(), &pg[0], lr_p, t);
        g += 1;
        if let Some(p) = self.model.plane_h.as_mut() {
            self.state.adam[g].update(p.data_mut(), &pg[1], lr_p, t);
            g += 1;
        }
        if let Some(p) = self.model.plane_d.as_mut() {
            self.state.adam[g].update(p.data_mut(), &pg[2], lr_p, t);
            g += 1;
        }
        let mut params = self.model.mlp.params();
        self.state.adam[g].update(&mut params, &mg, lr_m, t);
        self.model.mlp.set_params(&params)?;
        self.model.refresh_ring_with(ring_taps.as_ref());
        self.ring_taps = ring_taps;
        self.state.step = t;
        if pg[0].len() == sizes[0] && pg[1].len() == sizes[1] && pg[2].len() == sizes[2] && pg[3].len() == sizes[3] {
            buffers[0].pg = pg;
            buffers[0].flat = mg;
            self.buffers = buffers;
        }
        Ok(mean_loss)
    }

    /// L1 and PSNR (peak 1) on the held-out samples; None without held-out pairs.
    pub fn validate(&mut self) -> Option<(f64, f64)> {
        if self.validation.is_empty() {
            return None;
        }
        let (l1, se) = self
            .validation
            .par_chunks(1024)
            .map(|chunk| {
                let mut acts = Activations::new(&self.model.mlp);
                let mut taps = BlockTaps::default();
                let (mut l1, mut se) = (0.0f64, 0.0f64);
                for block in chunk.chunks(LANES) {
                    let out = self.model.eval_samples(self.kernel, block, &mut acts, &mut taps);
                    for (s, o) in block.iter().zip(out) {
                        let e = o - s.target;
                        l1 += e.abs().element_sum() as f64;
                        se += e.dot(e) as f64;
                    }
                }
                (l1, se)
            })
            .reduce(|| (0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
        let n = (3 * self.validation.len()) as f64;
        let r = (l1 / n, crate::metrics::psnr_from_mse(se / n, 1.0));
        self.last_val = Some(r);
        Some(r)
    }

    /// Runs to the end of the step count or time budget, calling `progress` after each step and
    /// `on_checkpoint` every `checkpoint` interval (and at the end). Returns the final status.
    pub fn run(
        &mut self,
        progress: &mut dyn FnMut(&TrainStatus),
        on_checkpoint: &mut dyn FnMut(&Trainer<'_>) -> Result<()>,
    ) -> Result<TrainStatus> {
        self.run_with_snapshots(progress, on_checkpoint, &[], &mut |_, _| Ok(()))
    }

    /// [`run`](Self::run), also calling `on_snapshot(trainer, at)` after the first step that
    /// ends at or past each of `snapshots_s` (seconds since this run started, ascending; the
    /// model as it is then, for curves of accuracy against training time). Time spent in the
    /// callbacks does not count.
    pub fn run_with_snapshots(
        &mut self,
        progress: &mut dyn FnMut(&TrainStatus),
        on_checkpoint: &mut dyn FnMut(&Trainer<'_>) -> Result<()>,
        snapshots_s: &[f64],
        on_snapshot: &mut dyn FnMut(&Trainer<'_>, f64) -> Result<()>,
    ) -> Result<TrainStatus> {
        let mut pending = snapshots_s.iter().copied().peekable();
        let mut paused = Duration::ZERO;
        let start = Instant::now();
        let budget = self.config.time_budget_s.and_then(|t| Duration::try_from_secs_f64(t).ok());
        let total = self.config.steps;
        let mut status = TrainStatus {
            step: self.state.step,
            total_steps: total,
            loss: f64::NAN,
            val_psnr: None,
            val_l1: None,
            elapsed_s: 0.0,
            samples_per_s: 0.0,
        };
        let steps_at_start = self.state.step;
        while self.state.step < total {
            let spent = start.elapsed().saturating_sub(paused);
            if budget.is_some_and(|b| spent >= b) {
                break;
            }
            self.clock_s = spent.as_secs_f64();
            status.loss = self.train_step()?;
            status.step = self.state.step;
            if self.config.validate_every > 0
                && self.state.step.is_multiple_of(self.config.validate_every)
                && let Some((l1, psnr)) = self.validate()
            {
                status.val_l1 = Some(l1);
                status.val_psnr = Some(psnr);
            }
            status.elapsed_s = start.elapsed().saturating_sub(paused).as_secs_f64();
            status.samples_per_s =
                (self.state.step - steps_at_start) as f64 * self.config.batch as f64 / status.elapsed_s.max(1e-9);
            progress(&status);
            while let Some(at) = pending.next_if(|&at| status.elapsed_s >= at) {
                let t = Instant::now();
                on_snapshot(self, at)?;
                paused += t.elapsed();
            }
            if let Some((_, every)) = &self.checkpoint
                && *every > 0
                && self.state.step.is_multiple_of(*every)
            {
                on_checkpoint(self)?;
            }
        }
        if let Some((l1, psnr)) = self.validate() {
            status.val_l1 = Some(l1);
            status.val_psnr = Some(psnr);
        }
        status.elapsed_s = start.elapsed().saturating_sub(paused).as_secs_f64();
        on_checkpoint(self)?;
        Ok(status)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::neural::{NeuralConfig, NeuralConfigBuilder};
    use crate::samples::{BtfMeta, BtfSamples, Precision};

    fn data() -> BtfSamples {
        let d = crate::DirectionSet::ubo2003();
        let mut b = BtfSamples::zeros(d.clone(), d.clone(), 8, 8, Precision::F32, BtfMeta::new("t")).unwrap();
        for v in 0..d.len() {
            for l in 0..d.len() {
                let k = d.directions()[l].vec().z * (1.0 + d.directions()[v].vec().x);
                for y in 0..8 {
                    for x in 0..8 {
                        b.set(v, l, x, y, Vec3::new(0.1 + 0.05 * x as f32, 0.2 + 0.02 * y as f32, 0.3) * k);
                    }
                }
            }
        }
        b
    }

    fn train(seed: u64, chunks: usize, steps: u64) -> (NeuralModel, f64) {
        train_blur(seed, chunks, steps, TrainConfig::default().blur_start)
    }

    fn train_blur(seed: u64, chunks: usize, steps: u64, blur_start: f32) -> (NeuralModel, f64) {
        let src = data();
        let cfg =
            NeuralConfigBuilder { hidden: vec![16, 16], ..NeuralConfig::triple_plane().to_builder() }.build().unwrap();
        let model = NeuralModel::new(cfg, 8, 8, Vec3::splat(0.2), seed).unwrap();
        let tc =
            TrainConfig { steps, batch: 4096, chunks, seed, validate_every: 0, blur_start, ..TrainConfig::default() };
        let mut t = Trainer::new(&src, model, tc, None).unwrap();
        let status = t.run(&mut |_| {}, &mut |_| Ok(())).unwrap();
        (t.model, status.val_psnr.unwrap())
    }

    #[test]
    fn deterministic_for_seed_and_chunks() {
        let (a, _) = train(3, 2, 12);
        let (b, _) = train(3, 2, 12);
        assert_eq!(a, b, "same seed and chunk count must give the same model");
        let (c, _) = train(4, 2, 12);
        assert_ne!(a, c);
    }

    #[test]
    fn automatic_chunks_balance_threads_while_their_buffers_are_cheap() {
        // The default Triple Plane's gradient values per chunk at 64^2 and UBO2014's 400^2.
        let grads = |size: u32| {
            NeuralModel::new(NeuralConfig::triple_plane(), size, size, Vec3::splat(0.2), 1)
                .unwrap()
                .param_groups()
                .iter()
                .map(|g| g.1)
                .sum::<usize>()
        };
        let (small, seed_scale) = (grads(64), grads(400));
        // 64^2: every thread takes several chunks (work stealing evens out slow cores).
        assert_eq!(auto_chunks(2, 1 << 15, small), 2 * CHUNKS_PER_THREAD);
        assert_eq!(auto_chunks(2, 1 << 16, small), 2 * CHUNKS_PER_THREAD);
        // 400^2: one chunk per thread (each extra one's 5 MB buffers would cost ~4.5 % a step).
        assert_eq!(auto_chunks(2, 1 << 15, seed_scale), 2);
        assert_eq!(auto_chunks(16, 1 << 16, seed_scale), 16);
        // Between: extra chunks while they cost under ~3 % of a step.
        let mid = auto_chunks(2, 1 << 15, grads(160));
        assert!(2 < mid && mid < 2 * CHUNKS_PER_THREAD, "{mid} chunks at 160^2");
        // Small batches keep 1,024 samples a chunk, never fewer chunks than threads.
        assert_eq!(auto_chunks(2, 4096, small), 2 * 2);
        assert_eq!(auto_chunks(4, 256, small), 4);
        assert_eq!(auto_chunks(0, 1 << 15, small), CHUNKS_PER_THREAD);
        assert_eq!(auto_chunks(5000, 1 << 24, small), MAX_CHUNKS);
        assert!(auto_chunks(3, 1 << 16, 0) <= 3 * CHUNKS_PER_THREAD);
    }

    #[test]
    fn the_chunk_count_not_the_threads_fixes_the_model() {
        let src = data();
        let cfg =
            NeuralConfigBuilder { hidden: vec![16, 16], ..NeuralConfig::triple_plane().to_builder() }.build().unwrap();
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let model = NeuralModel::new(cfg.clone(), 8, 8, Vec3::splat(0.2), 6).unwrap();
                let tc = TrainConfig {
                    steps: 4,
                    batch: 4096,
                    chunks: 3,
                    seed: 6,
                    validate_every: 0,
                    ..TrainConfig::default()
                };
                let mut t = Trainer::new(&src, model, tc, None).unwrap();
                t.run(&mut |_| {}, &mut |_| Ok(())).unwrap();
                t.model
            })
        };
        assert_eq!(on(1), on(2), "3 chunks on one thread and on two");
        assert_eq!(on(2), on(5));
    }

    #[test]
    fn automatic_chunks_resolve_when_training_starts() {
        let src = data();
        let cfg =
            NeuralConfigBuilder { hidden: vec![16, 16], ..NeuralConfig::triple_plane().to_builder() }.build().unwrap();
        let model = || NeuralModel::new(cfg.clone(), 8, 8, Vec3::splat(0.2), 2).unwrap();
        let tc = |chunks| TrainConfig {
            steps: 3,
            batch: 4096,
            chunks,
            seed: 2,
            validate_every: 0,
            ..TrainConfig::default()
        };
        assert_eq!(TrainConfig::default().chunks, 0, "automatic by default");
        let mut auto = Trainer::new(&src, model(), tc(0), None).unwrap();
        let grads = auto.model.param_groups().iter().map(|g| g.1).sum::<usize>();
        let resolved = auto_chunks(rayon::current_num_threads(), 4096, grads);
        assert_eq!(auto.config().chunks, resolved);
        // The resolved count trains the model that count gives when asked for.
        let mut explicit = Trainer::new(&src, model(), tc(resolved), None).unwrap();
        auto.run(&mut |_| {}, &mut |_| Ok(())).unwrap();
        explicit.run(&mut |_| {}, &mut |_| Ok(())).unwrap();
        assert_eq!(auto.model, explicit.model);
        let err = TrainConfig { chunks: MAX_CHUNKS + 1, ..TrainConfig::default() }.validate().unwrap_err();
        assert!(err.to_string().contains("chunks"), "{err}");
    }

    /// A smooth BTF is learned: held-out PSNR (peak 1) after 600 steps of 4,096 samples.
    /// Measured here: 15.3 dB after 1 step, 32.2 dB after 600 (27.0 dB without the blur
    /// schedule); the bound leaves 2 dB for platform rounding differences.
    const LEARNS_PSNR_DB: f64 = 30.0;
    /// Gain over the 1-step model, dB.
    const LEARNS_GAIN_DB: f64 = 10.0;

    #[test]
    fn learns_and_resumes() {
        let (_, untrained) = train(5, 2, 1);
        let (_, psnr) = train(5, 2, 600);
        let (_, no_blur) = train_blur(5, 2, 600, 0.0);
        println!(
            "held-out PSNR: {untrained:.2} dB after 1 step, {psnr:.2} dB after 600 (without the blur schedule: {no_blur:.2} dB)"
        );
        assert!(psnr > LEARNS_PSNR_DB, "held-out PSNR {psnr} dB");
        assert!(psnr > untrained + LEARNS_GAIN_DB, "training gained only {} dB", psnr - untrained);
        assert!(psnr > no_blur, "the coarse-to-fine blur should help here: {psnr} vs {no_blur} dB");
        // Resuming from the optimiser state continues exactly where a single run would be.
        let src = data();
        let cfg =
            NeuralConfigBuilder { hidden: vec![16, 16], ..NeuralConfig::triple_plane().to_builder() }.build().unwrap();
        let fresh = || NeuralModel::new(cfg.clone(), 8, 8, Vec3::splat(0.2), 5).unwrap();
        let tc =
            |steps| TrainConfig { steps, batch: 4096, chunks: 2, seed: 5, validate_every: 0, ..TrainConfig::default() };
        let mut whole = Trainer::new(&src, fresh(), tc(20), None).unwrap();
        whole.run(&mut |_| {}, &mut |_| Ok(())).unwrap();
        let mut first = Trainer::new(&src, fresh(), tc(20), None).unwrap();
        for _ in 0..10 {
            first.train_step().unwrap();
        }
        let state = first.optimizer_state().clone();
        let mut second = Trainer::new(&src, first.model.clone(), tc(20), Some(state)).unwrap();
        second.run(&mut |_| {}, &mut |_| Ok(())).unwrap();
        assert_eq!(second.model, whole.model, "resume must reproduce the uninterrupted run");
    }

    /// The draws' grouping: a generated material's batch comes in runs of
    /// `LIGHTS_PER_VIEW_HIT` samples of one texel and view (so its `sample_batch` shares the
    /// view ray's hit), each a training pair, after the texel order too; a dense source (or
    /// `lights_per_view` 1) draws independently, as before; the validation set does not depend
    /// on it.
    #[test]
    fn draws_group_lights_per_texel_and_view_where_the_source_asks() {
        let dirs = crate::DirectionSet::ubo2003();
        let src =
            crate::generate::ProceduralBtf::new(crate::generate::Material::Leather, 16, dirs.clone(), dirs, 1).unwrap();
        let model = || NeuralModel::new(NeuralConfig::triple_plane(), 16, 16, Vec3::splat(0.2), 1).unwrap();
        let config = |g| TrainConfig { steps: 4, batch: 256, lights_per_view: g, ..TrainConfig::default() };
        let grouped = Trainer::new(&src, model(), config(0), None).unwrap();
        let single = Trainer::new(&src, model(), config(1), None).unwrap();
        let g = crate::generate::LIGHTS_PER_VIEW_HIT;
        assert_eq!((grouped.group, single.group), (g, 1));
        assert_eq!(grouped.validation, single.validation);
        let draws = grouped.draw(&grouped.split.train, 400, grouped.group, &mut Rng::new(3));
        assert_eq!(draws.len(), 400);
        // Runs of one texel (uv) and view (slope) of length g, but for one short run (400 is
        // not a multiple of 4 * whatever coincides).
        let mut runs = Vec::new();
        let mut k = 0;
        while k < draws.len() {
            let n = draws[k..].iter().take_while(|s| s.uv == draws[k].uv && s.slope == draws[k].slope).count();
            runs.push(n);
            k += n;
        }
        assert!(runs.iter().filter(|&&n| n % g != 0).count() <= 1, "{runs:?}");
        let codes: std::collections::HashSet<_> =
            grouped.split.train.iter().map(|&p| format!("{:?}", grouped.codes[p as usize])).collect();
        assert!(draws.iter().all(|s| codes.contains(&format!("{:?}", s.code))), "a draw off the training pairs");
        let one = single.draw(&single.split.train, 400, single.group, &mut Rng::new(3));
        let same_texel_and_view = one.windows(2).filter(|w| w[0].uv == w[1].uv && w[0].slope == w[1].slope).count();
        assert!(same_texel_and_view < 10, "independent draws repeat a texel and view {same_texel_and_view} times");
        assert_eq!(
            Trainer::new(
                &data(),
                NeuralModel::new(NeuralConfig::triple_plane(), 8, 8, Vec3::splat(0.2), 1).unwrap(),
                config(0),
                None
            )
            .unwrap()
            .group,
            1
        );
    }

    /// The batch's texel order is a stable sort by (row, column) that keeps every draw.
    #[test]
    fn texel_order_sorts_by_row_then_column_and_keeps_every_draw() {
        let mut r = Rng::new(4);
        let (w, h) = (7, 5);
        let drawn: Vec<SampleIndex> =
            (0..500).map(|p| SampleIndex { view: p, light: 0, x: r.below(w), y: r.below(h) }).collect();
        let sorted = texel_order(drawn.clone(), w, h);
        let mut want = drawn;
        want.sort_by_key(|i| (i.y, i.x)); // stable, as texel_order
        assert_eq!(sorted, want);
    }

    /// The schedules follow the larger of the steps' and the time budget's fraction, so a run the
    /// clock ends is annealed when it ends; without a budget, steps alone.
    #[test]
    fn schedules_follow_steps_or_the_clock() {
        assert_eq!(schedule_fraction(50, 100, 1e9, None), 0.5);
        assert_eq!(schedule_fraction(50, 100, 30.0, Some(60.0)), 0.5);
        assert_eq!(schedule_fraction(10, 1_000_000, 45.0, Some(60.0)), 0.75);
        assert_eq!(schedule_fraction(10, 1_000_000, 90.0, Some(60.0)), 1.0);
        assert_eq!(schedule_fraction(10, 0, -1.0, Some(60.0)), 0.0);
        // A trainer given far more steps than its budget reaches ends with its learning rate
        // decayed and its blur gone (the budget is spent when the loop ends).
        let src = data();
        let cfg =
            NeuralConfigBuilder { hidden: vec![16, 16], ..NeuralConfig::triple_plane().to_builder() }.build().unwrap();
        let model = NeuralModel::new(cfg, 8, 8, Vec3::splat(0.2), 1).unwrap();
        let tc = TrainConfig {
            steps: 1_000_000,
            time_budget_s: Some(1.0),
            batch: 4096,
            chunks: 2,
            validate_every: 0,
            ..TrainConfig::default()
        };
        let mut t = Trainer::new(&src, model, tc, None).unwrap();
        assert_eq!(t.lr_factor(), 1.0);
        t.run(&mut |_| {}, &mut |_| Ok(())).unwrap();
        assert!(t.step() < 1_000_000);
        assert!(t.lr_factor() < 0.2, "learning-rate factor {} at the budget's end", t.lr_factor());
        assert_eq!(t.current_blur(), 0.0);
    }

    #[test]
    fn divergence_is_reported() {
        let src = data();
        let model = NeuralModel::new(NeuralConfig::triple_plane(), 8, 8, Vec3::splat(0.2), 1).unwrap();
        let mut t = Trainer::new(&src, model, TrainConfig { batch: 1024, ..TrainConfig::default() }, None).unwrap();
        t.model.mlp.layers[0].weight[0] = f32::NAN;
        let e = t.train_step().unwrap_err();
        assert!(matches!(e, Error::Diverged { step: 1, .. }), "{e}");
    }

    /// A dark material (channel means 0.004 to 0.02, like the procedural leather) keeps every
    /// output channel alive under the paper's output ReLU: the mean prediction of each channel is
    /// within 30 % of the mean target (a dead channel predicts exactly 0).
    #[test]
    fn dark_channels_stay_alive() {
        const CHANNEL_MEAN_TOLERANCE: f32 = 0.3;
        let d = crate::DirectionSet::ubo2003();
        let mut b = BtfSamples::zeros(d.clone(), d.clone(), 8, 8, Precision::F32, BtfMeta::new("dark")).unwrap();
        for v in 0..d.len() {
            for l in 0..d.len() {
                let k = d.directions()[l].vec().z;
                for y in 0..8 {
                    for x in 0..8 {
                        let t = 1.0 + 0.3 * ((x + 2 * y) % 5) as f32 / 5.0;
                        b.set(v, l, x, y, Vec3::new(0.02, 0.004, 0.015) * k * t);
                    }
                }
            }
        }
        for seed in 1..=4 {
            let model =
                NeuralModel::new(NeuralConfig::triple_plane(), 8, 8, Vec3::new(0.012, 0.0024, 0.009), seed).unwrap();
            let tc = TrainConfig {
                steps: 200,
                batch: 4096,
                chunks: 2,
                seed,
                validate_every: 0,
                validation_samples: 2048,
                ..TrainConfig::default()
            };
            let mut t = Trainer::new(&b, model, tc, None).unwrap();
            t.run(&mut |_| {}, &mut |_| Ok(())).unwrap();
            let (mut got, mut want) = (Vec3::ZERO, Vec3::ZERO);
            for s in &t.validation {
                let mut a = Activations::new(&t.model.mlp);
                let mut taps = BlockTaps::default();
                got += t.model.eval_samples(Kernel::detect(), std::slice::from_ref(s), &mut a, &mut taps)[0];
                want += s.target;
            }
            for c in 0..3 {
                let rel = (got[c] - want[c]).abs() / want[c];
                assert!(
                    rel < CHANNEL_MEAN_TOLERANCE,
                    "seed {seed} channel {c}: mean prediction {} vs target {}",
                    got[c],
                    want[c]
                );
            }
        }
    }
}
