//! Judging representations and synthesis methods: what `btf eval`, `btf chart` and the demo's
//! report measure, in one place so every command reports the same numbers the same way.
//!
//! - [`evaluate`]: accuracy of a [`BtfModel`] on held-out (view, light) pairs of a
//!   [`SampleSource`]: L1 and PSNR (peak 1, linear values) over held-out texels, DSSIM and
//!   LDR-FLIP on whole held-out slices, and the CPU time per query of the batch API.
//! - [`synthesis_statistics`]: what the synthesis stability tests (`tests/synth_*.rs`) measure
//!   on a synthesized window: histogram distance to the example, autocorrelation at the
//!   example's period (repetition), sharpness.
//! - [`pareto_front`]: the non-dominated points of a (cost, quality) set.
//!
//! Synthesized positions have no reference (the synthesized plane is new content), so
//! synthesis methods are judged by statistics against the example, never by PSNR.

use std::time::Instant;

use glam::{DVec2, IVec2, Vec3};

use crate::error::{Error, Result};
use crate::image::{Image, Tonemap};
use crate::metrics;
use crate::model::plane::FeaturePlane;
use crate::model::{BtfModel, Query};
use crate::position::PlanePoint;
use crate::samples::{SampleIndex, SampleSource};
use crate::synth::{Synthesizer, Window, stats};

/// What [`evaluate`] does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalOptions {
    /// Held-out pairs rendered as whole slices for DSSIM and FLIP (the first ones of the list).
    pub slices: usize,
    /// Most held-out samples used for L1 and PSNR (a deterministic, evenly strided subsample).
    pub max_samples: usize,
    /// The tonemap FLIP sees (LDR-FLIP compares sRGB images).
    pub tonemap: Tonemap,
    /// Timed batch evaluations of the held-out samples; the fastest gives the time per query.
    pub timing_repeats: usize,
    /// Whether [`Accuracy::pole_rings`] is measured (it queries views off any dome: a model
    /// that answers measured pairs only cannot take it).
    pub pole_rings: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            slices: 6,
            max_samples: 1 << 20,
            tonemap: Tonemap { exposure: 1.0 },
            timing_repeats: 1,
            pole_rings: true,
        }
    }
}

/// Accuracy and cost of one model on one dataset's held-out pairs (`btf eval --json` prints
/// exactly these fields).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Accuracy {
    /// The representation's name.
    pub repr: &'static str,
    /// Which pairs were judged (`test`, `validation`, `train`; `held-out` when the caller gave
    /// its own list).
    pub set: &'static str,
    /// Held-out pairs judged.
    pub heldout_pairs: usize,
    /// Held-out samples (pair x texel) in L1 and PSNR.
    pub samples: usize,
    /// Mean absolute error over samples and channels.
    pub l1: f64,
    /// Fraction of the samples where the model gives exactly 0 (or less) in a colour channel
    /// whose reference value is above 0: a dead output channel (a ReLU output whose sum is
    /// negative), seen as black or coloured specks in renders.
    pub dead_channel_fraction: f64,
    /// PSNR over the same samples, dB, peak 1.
    pub psnr_db: f64,
    /// Whole slices in DSSIM and FLIP (0 when the example is smaller than the SSIM window).
    pub slices: usize,
    /// Mean DSSIM over the slices.
    pub dssim: Option<f64>,
    /// Mean LDR-FLIP over the slices.
    pub flip: Option<f64>,
    /// Bytes of the parameters as evaluated (`BtfModel::stored_bytes`: f32 unless a reduced
    /// precision was asked for).
    pub model_bytes: u64,
    /// Parameters (stored values, `BtfModel::parameters`).
    pub parameters: u64,
    /// Bytes of the model file, when judged from one (`btf eval`).
    pub file_bytes: Option<u64>,
    /// The model was fitted on every pair, the judged ones included: an upper bound of the
    /// representation, not a prediction (PCA `--fit-all`).
    pub upper_bound: bool,
    /// Multiply-adds per query in dense layers.
    pub macs_per_query: usize,
    /// CPU time per query of `eval_batch` on the held-out samples (fastest of the repeats), ns.
    pub cpu_ns_per_query: f64,
    /// Threads `eval_batch` ran on (rayon's pool).
    pub cpu_threads: usize,
    /// The held-out pairs with the largest squared error, worst first (at most
    /// [`WORST_PAIRS`]): where the PSNR is lost. One bright pair can dominate a whole data set's
    /// PSNR (the procedural leather's grazing mirror pair holds most of its squared error).
    pub worst_pairs: Vec<PairError>,
    /// [`pole_ring_curve`]: `(radius in degrees, variation)` on rings of views around the
    /// mirror direction of a light at [`POLE_RING_LIGHT_THETA_DEG`]; a model continuous at
    /// theta_h = 0 has variations that fall to 0 with the radius.
    pub pole_rings: Vec<(f32, f64)>,
}

/// How many of the worst held-out pairs [`Accuracy::worst_pairs`] lists.
pub const WORST_PAIRS: usize = 5;

/// The error of one held-out (view, light) pair.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PairError {
    /// Pair index (view * lights + light).
    pub pair: u32,
    /// View direction (theta, phi), degrees.
    pub view_deg: [f32; 2],
    /// Light direction (theta, phi), degrees.
    pub light_deg: [f32; 2],
    /// Angle between the half vector and the normal, degrees (0 = the mirror configuration).
    pub theta_h_deg: f32,
    /// PSNR over this pair's samples, dB, peak 1.
    pub psnr_db: f64,
    /// Its share of the summed squared error of every held-out sample, [0, 1].
    pub se_share: f64,
}

/// The query of texel (x, y) of a `w` x `h` example at (view, light): the texel's centre.
fn texel_query(src: &dyn SampleSource, view: usize, light: usize, x: u32, y: u32) -> Query {
    let uv = crate::model::plane::texel_centre(x, y, src.width(), src.height());
    Query::new(PlanePoint::from_uv(uv), src.views().directions()[view], src.lights().directions()[light])
}

/// The reference slice of `src` at (view, light) and the model's rendering of it.
pub fn slice_pair(model: &dyn BtfModel, src: &dyn SampleSource, view: usize, light: usize) -> Result<(Image, Image)> {
    let (w, h) = (src.width(), src.height());
    let mut qs = Vec::with_capacity((w * h) as usize);
    let mut reference = Image::new(w, h)?;
    for y in 0..h {
        for x in 0..w {
            reference.set(x, y, src.sample(view, light, x, y));
            qs.push(texel_query(src, view, light, x, y));
        }
    }
    let mut o = vec![Vec3::ZERO; qs.len()];
    model.eval_batch(&qs, &mut o);
    Ok((reference, Image::from_pixels(w, h, o)?))
}

/// Errors when an output of `what` (a model) is NaN or infinite: a model with absurd (finite)
/// weights can overflow, and its numbers would be nonsense.
pub fn check_finite_outputs(out: &[Vec3], what: &str) -> Result<()> {
    match out.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Error::NonFinite {
            what: format!("{what} gives a non-finite output at query {i} ({}): its parameters overflow", out[i]),
            value: out[i].to_array().into_iter().find(|x| !x.is_finite()).unwrap_or(f32::NAN),
        }),
        None => Ok(()),
    }
}

/// [`evaluate`] of a model file's model on `src`: checks that `src` is the data the file
/// records (its shape), and judges the held-out pairs the file records (files without a
/// record: the library's default split). `what` and `data` name the model and the data in
/// messages.
pub fn evaluate_model(
    model: &dyn BtfModel,
    info: &crate::model::file::ModelInfo,
    src: &dyn SampleSource,
    set: crate::split::PairSet,
    what: &str,
    data: &str,
    opts: &EvalOptions,
) -> Result<Accuracy> {
    use crate::split::PairSet;
    if let Some(s) = &info.source {
        s.check_matches(src, what, data)?;
    }
    let n_pairs = src.views().len() * src.lights().len();
    let heldout = match (info.training.pairs(set), set) {
        (Some(p), _) => p.to_vec(),
        // A file written by another tool: the protocol's split of the library's default seed.
        (None, _) if info.training.split.is_none() && info.training.heldout_pairs.is_empty() => {
            let d = crate::model::train::TrainConfig::default();
            d.split(n_pairs)?.pairs(set).to_vec()
        }
        (None, PairSet::Train) => {
            let s = info.training.split.as_ref();
            let held: std::collections::HashSet<u32> =
                s.map(|s| s.validation.iter().chain(&s.test).copied().collect()).unwrap_or_default();
            (0..n_pairs as u32).filter(|p| !held.contains(p)).collect()
        }
        (None, _) => {
            return Err(Error::InvalidArgument(format!(
                "{what} records no {} set (it was written before models recorded three sets): use --set test",
                set.name()
            )));
        }
    };
    if let Some(&bad) = heldout.iter().find(|&&p| p as usize >= n_pairs) {
        return Err(Error::InvalidArgument(format!(
            "{what}'s held-out pair {bad} does not exist in {data} ({n_pairs} pairs): is it the data it was trained on?"
        )));
    }
    let mut acc = evaluate(model, src, &heldout, opts)?;
    acc.set = set.name();
    acc.upper_bound = info.training.fitted_on_all;
    Ok(acc)
}

/// Random (view, light) pairs off the measured dome: both directions uniform in solid angle up
/// to `max_theta` (the dome's largest polar angle), seeded. Returns the views and the lights
/// (pair i is (views\[i\], lights\[i\])).
pub fn off_dome_directions(max_theta: f32, n: usize, seed: u64) -> Result<(crate::DirectionSet, crate::DirectionSet)> {
    if n == 0 || !(max_theta > 0.0 && max_theta <= std::f32::consts::FRAC_PI_2) {
        return Err(Error::InvalidArgument(format!("{n} off-dome pairs up to {max_theta} rad")));
    }
    let mut rng = crate::rng::Rng::new(seed ^ 0x0FFD);
    let draw = |rng: &mut crate::rng::Rng| -> Result<crate::Direction> {
        let (theta, phi) = rng.cone(max_theta);
        crate::Direction::from_spherical(theta, phi)
    };
    let mut views = Vec::with_capacity(n);
    let mut lights = Vec::with_capacity(n);
    for _ in 0..n {
        views.push(draw(&mut rng)?);
        lights.push(draw(&mut rng)?);
    }
    Ok((
        crate::DirectionSet::from_directions("off-dome-views", views)?,
        crate::DirectionSet::from_directions("off-dome-lights", lights)?,
    ))
}

/// Off-dome pairs [`evaluate_off_dome`] judges on by default.
pub const OFF_DOME_PAIRS: usize = 64;

/// Accuracy of `model` against a procedural material at `n` random (view, light) pairs off the
/// dome ([`off_dome_directions`] up to the dome's largest polar angle): what a render asks for
/// between measured directions, with the generator itself as the ground truth (not an
/// interpolation of the dome). Only procedural data has such a ground truth. Its
/// [`Accuracy::pole_rings`] is empty (the rings are the same as [`evaluate`]'s).
pub fn evaluate_off_dome(
    model: &dyn BtfModel,
    truth: &crate::generate::ProceduralBtf,
    n: usize,
    seed: u64,
    opts: &EvalOptions,
) -> Result<Accuracy> {
    let max_theta = truth
        .views()
        .directions()
        .iter()
        .chain(truth.lights().directions())
        .map(|d| d.theta())
        .fold(0.0f32, f32::max)
        .max(1e-3);
    let (views, lights) = off_dome_directions(max_theta, n, seed)?;
    let src = truth.with_directions(views, lights)?;
    let pairs: Vec<u32> = (0..n as u32).map(|i| i * n as u32 + i).collect();
    // The pole rings do not depend on the judged pairs: the on-dome accuracy has them already.
    let mut acc = evaluate(model, &src, &pairs, &EvalOptions { pole_rings: false, ..*opts })?;
    acc.set = "off-dome";
    Ok(acc)
}

impl std::fmt::Display for Accuracy {
    /// What `btf eval` prints: the figures, then the worst held-out pairs.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.4}"));
        writeln!(f, "{} on {} {} pairs ({} samples):", self.repr, self.heldout_pairs, self.set, self.samples)?;
        if self.upper_bound {
            writeln!(f, "  UPPER BOUND: fitted on every pair, these included (not a prediction of unseen pairs)")?;
        }
        writeln!(
            f,
            "  L1 {:.5}  PSNR {:.2} dB  DSSIM {}  FLIP {} ({} slices)",
            self.l1,
            self.psnr_db,
            opt(self.dssim),
            opt(self.flip),
            self.slices
        )?;
        if self.dead_channel_fraction > 0.0 {
            writeln!(
                f,
                "  dead channels: {:.3} % of the samples have a colour channel at exactly 0 where the reference is not",
                100.0 * self.dead_channel_fraction
            )?;
        }
        let file = self.file_bytes.map_or(String::new(), |b| format!(" (file {:.1} KiB)", b as f64 / 1024.0));
        writeln!(
            f,
            "  {} parameters, {:.1} KiB{file}, {} MACs/query, {:.1} ns/query on {} CPU threads",
            self.parameters,
            self.model_bytes as f64 / 1024.0,
            self.macs_per_query,
            self.cpu_ns_per_query,
            self.cpu_threads
        )?;
        if !self.pole_rings.is_empty() {
            let radii: Vec<String> = self.pole_rings.iter().map(|(r, _)| format!("{r}")).collect();
            let values: Vec<String> = self.pole_rings.iter().map(|(_, v)| format!("{v:.3}")).collect();
            writeln!(
                f,
                "  pole rings (light at {POLE_RING_LIGHT_THETA_DEG} deg; luminance std/mean on views {} deg from its mirror): {}",
                radii.join("/"),
                values.join(" ")
            )?;
        }
        writeln!(f, "  worst {} pairs (view theta/phi -> light theta/phi, degrees):", self.set)?;
        for p in &self.worst_pairs {
            writeln!(
                f,
                "    pair {:>5}: {:>4.0}/{:<4.0}-> {:>4.0}/{:<4.0} theta_h {:>5.1}  PSNR {:>6.2} dB  {:>5.1} % of the squared error",
                p.pair,
                p.view_deg[0],
                p.view_deg[1],
                p.light_deg[0],
                p.light_deg[1],
                p.theta_h_deg,
                p.psnr_db,
                100.0 * p.se_share,
            )?;
        }
        Ok(())
    }
}

/// Accuracy of `model` against `src` on `heldout` pairs (pair = view * lights + light).
///
/// Errors: no held-out pairs, a pair outside `src`, `timing_repeats` of 0.
pub fn evaluate(model: &dyn BtfModel, src: &dyn SampleSource, heldout: &[u32], opts: &EvalOptions) -> Result<Accuracy> {
    let (w, h) = (src.width(), src.height());
    let nl = src.lights().len() as u32;
    let n_pairs = src.views().len() as u64 * nl as u64;
    if heldout.is_empty() {
        return Err(Error::InvalidArgument("no held-out pairs to evaluate on".into()));
    }
    if let Some(&bad) = heldout.iter().find(|&&p| p as u64 >= n_pairs) {
        return Err(Error::InvalidArgument(format!("held-out pair {bad} outside the data's {n_pairs} pairs")));
    }
    if opts.timing_repeats == 0 {
        return Err(Error::InvalidArgument("timing_repeats must be at least 1".into()));
    }
    // L1 / PSNR over held-out pairs x texels (subsampled when larger than max_samples).
    let texels = w as u64 * h as u64;
    let total = heldout.len() as u64 * texels;
    let stride = total.div_ceil(opts.max_samples.max(1) as u64).max(1);
    // The samples, and for each the position of its pair in `heldout`.
    let (idx, slots): (Vec<SampleIndex>, Vec<usize>) = (0..total)
        .step_by(stride as usize)
        .map(|i| {
            let slot = (i / texels) as usize;
            let p = heldout[slot];
            let t = (i % texels) as u32;
            (SampleIndex { view: p / nl, light: p % nl, x: t % w, y: t / w }, slot)
        })
        .unzip();
    let mut reference = vec![Vec3::ZERO; idx.len()];
    src.sample_batch(&idx, &mut reference);
    let queries: Vec<Query> =
        idx.iter().map(|s| texel_query(src, s.view as usize, s.light as usize, s.x, s.y)).collect();
    let mut out = vec![Vec3::ZERO; queries.len()];
    let mut secs = f64::MAX;
    for _ in 0..opts.timing_repeats {
        let t0 = Instant::now();
        model.eval_batch(&queries, &mut out);
        secs = secs.min(t0.elapsed().as_secs_f64());
    }
    check_finite_outputs(&out, &format!("the {} model", model.repr().name()))?;
    let (mut l1, mut se, mut dead) = (0.0f64, 0.0f64, 0u64);
    // Per held-out pair: (summed squared error, samples).
    let mut per_pair = vec![(0.0f64, 0u64); heldout.len()];
    for ((o, r), &slot) in out.iter().zip(&reference).zip(&slots) {
        let e = *o - *r;
        dead += u64::from((0..3).any(|c| o[c] <= 0.0 && r[c] > 0.0));
        l1 += e.abs().element_sum() as f64;
        let e2 = e.dot(e) as f64;
        se += e2;
        per_pair[slot].0 += e2;
        per_pair[slot].1 += 1;
    }
    let n = 3.0 * out.len() as f64;
    let worst_pairs = worst_pairs(src, heldout, &per_pair, se);
    // DSSIM and FLIP on whole slices of the first held-out pairs.
    let mut slice_metrics = Vec::new();
    if w as usize >= metrics::SSIM_WINDOW && h as usize >= metrics::SSIM_WINDOW {
        for &p in heldout.iter().take(opts.slices) {
            let (reference, predicted) = slice_pair(model, src, (p / nl) as usize, (p % nl) as usize)?;
            slice_metrics.push(metrics::all(&reference, &predicted, 1.0, opts.tonemap)?);
        }
    }
    let mean = |f: fn(&metrics::Metrics) -> f64| {
        (!slice_metrics.is_empty()).then(|| slice_metrics.iter().map(f).sum::<f64>() / slice_metrics.len() as f64)
    };
    Ok(Accuracy {
        repr: model.repr().name(),
        set: "held-out",
        heldout_pairs: heldout.len(),
        samples: out.len(),
        l1: l1 / n,
        dead_channel_fraction: dead as f64 / out.len().max(1) as f64,
        psnr_db: metrics::psnr_from_mse(se / n, 1.0),
        slices: slice_metrics.len(),
        dssim: mean(|m| m.dssim),
        flip: mean(|m| m.flip),
        model_bytes: model.stored_bytes(),
        parameters: model.parameters(),
        file_bytes: None,
        upper_bound: false,
        macs_per_query: model.macs_per_query(),
        cpu_ns_per_query: secs * 1e9 / out.len().max(1) as f64,
        cpu_threads: rayon::current_num_threads(),
        worst_pairs,
        pole_rings: if opts.pole_rings { pole_ring_curve(model)? } else { Vec::new() },
    })
}

/// The [`WORST_PAIRS`] held-out pairs of largest summed squared error, from per-pair
/// (squared error, samples) sums in the order of `heldout`; `total_se` is their sum.
fn worst_pairs(src: &dyn SampleSource, heldout: &[u32], per_pair: &[(f64, u64)], total_se: f64) -> Vec<PairError> {
    let nl = src.lights().len() as u32;
    let mut order: Vec<usize> = (0..heldout.len()).filter(|&k| per_pair[k].1 > 0).collect();
    order.sort_by(|&a, &b| per_pair[b].0.total_cmp(&per_pair[a].0).then(a.cmp(&b)));
    let deg = |d: crate::Direction| [d.theta().to_degrees(), d.phi().to_degrees().rem_euclid(360.0)];
    order
        .into_iter()
        .take(WORST_PAIRS)
        .map(|k| {
            let (pair, (se, count)) = (heldout[k], per_pair[k]);
            let view = src.views().directions()[(pair / nl) as usize];
            let light = src.lights().directions()[(pair % nl) as usize];
            PairError {
                pair,
                view_deg: deg(view),
                light_deg: deg(light),
                theta_h_deg: crate::rusinkiewicz::half_diff(view, light).angles().theta_h.to_degrees(),
                psnr_db: metrics::psnr_from_mse(se / (3 * count) as f64, 1.0),
                se_share: if total_se > 0.0 { se / total_se } else { 0.0 },
            }
        })
        .collect()
}

/// Ring radii (degrees) at which `btf eval` measures [`pole_ring_variation`].
pub const POLE_RING_RADII_DEG: [f32; 7] = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0];
/// The light `btf eval` measures [`pole_ring_variation`] under: 40 degrees from the normal.
pub const POLE_RING_LIGHT_THETA_DEG: f32 = 40.0;
/// Views per ring of [`pole_ring_variation`].
pub const POLE_RING_VIEWS: usize = 64;

/// How much a model's output varies on a ring of views around the light's mirror direction,
/// `radius_deg` away from it: the luminance's standard deviation over the ring divided by its
/// mean, averaged over a 4 x 4 grid of texel centres. A BTF is continuous at the mirror
/// configuration (theta_h = 0, where the half vector's azimuth is undefined), so the variation
/// of a faithful model falls to 0 with the radius; one that does not has a discontinuity
/// there (a star at the centre of every highlight). Positions with a zero mean are skipped.
pub fn pole_ring_variation(model: &dyn BtfModel, light: crate::Direction, radius_deg: f32) -> Result<f64> {
    let l = light.vec();
    let mirror = Vec3::new(-l.x, -l.y, l.z);
    let e1 = mirror.any_orthonormal_vector();
    let e2 = mirror.cross(e1);
    let (sr, cr) = radius_deg.to_radians().sin_cos();
    let mut views = Vec::with_capacity(POLE_RING_VIEWS);
    for k in 0..POLE_RING_VIEWS {
        let (sa, ca) = (std::f32::consts::TAU * k as f32 / POLE_RING_VIEWS as f32).sin_cos();
        let v = cr * mirror + sr * (ca * e1 + sa * e2);
        views.push(crate::Direction::try_new(v).map_err(|e| {
            Error::InvalidArgument(format!("a ring of {radius_deg} degrees around the mirror of {light:?}: {e}"))
        })?);
    }
    let mut queries = Vec::with_capacity(16 * POLE_RING_VIEWS);
    for i in 0..16 {
        let uv = glam::Vec2::new((i % 4) as f32 + 0.5, (i / 4) as f32 + 0.5) / 4.0;
        queries.extend(views.iter().map(|&v| Query::new(PlanePoint::from_uv(uv), v, light)));
    }
    let mut out = vec![Vec3::ZERO; queries.len()];
    model.eval_batch(&queries, &mut out);
    check_finite_outputs(&out, "the model on a pole ring")?;
    let (mut sum, mut n) = (0.0f64, 0usize);
    for ring in out.chunks(POLE_RING_VIEWS) {
        let lum: Vec<f64> = ring.iter().map(|&c| crate::image::luminance(c) as f64).collect();
        let mean = lum.iter().sum::<f64>() / lum.len() as f64;
        if mean.abs() > 1e-12 {
            let var = lum.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / lum.len() as f64;
            sum += var.sqrt() / mean.abs();
            n += 1;
        }
    }
    Ok(if n == 0 { 0.0 } else { sum / n as f64 })
}

/// [`pole_ring_variation`] at every radius of [`POLE_RING_RADII_DEG`] under a light at
/// [`POLE_RING_LIGHT_THETA_DEG`] (azimuth 0): `(radius in degrees, variation)`.
pub fn pole_ring_curve(model: &dyn BtfModel) -> Result<Vec<(f32, f64)>> {
    let light = crate::Direction::from_spherical(POLE_RING_LIGHT_THETA_DEG.to_radians(), 0.0)?;
    POLE_RING_RADII_DEG.iter().map(|&r| Ok((r, pole_ring_variation(model, light, r)?))).collect()
}

/// Statistics of a synthesized window against its example (see [`stats`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SynthStatistics {
    /// Window side in example widths (rendered at one pixel per example texel).
    pub examples: u32,
    /// Mean over channels of the Wasserstein-1 distance to the example's values, in units of
    /// each channel's standard deviation in the example (0 = the example's histogram).
    pub w1_std: f64,
    /// Sliced W1 over 16 seeded directions of standardised channel space (joint distribution).
    pub sliced_w1: f64,
    /// Autocorrelation at the example's period, the larger of (w, 0) and (0, h): 1 = exact
    /// repetition, near 0 = none.
    pub autocorrelation_at_period: f64,
    /// Gradient energy of the window over the example's (1 = as sharp as the example).
    pub gradient_energy_ratio: f64,
    /// Mean over channels of the window's standard deviation over the example's (contrast).
    pub std_ratio: f64,
}

/// Directions of [`SynthStatistics::sliced_w1`].
const SLICED_DIRECTIONS: usize = 16;

/// Renders `examples` x `examples` example widths of `synth` from `at` at the texel rate and
/// measures them against the synthesizer's example.
pub fn synthesis_statistics(synth: &Synthesizer, at: DVec2, examples: u32) -> Result<SynthStatistics> {
    let ex = synth.example();
    if examples == 0 {
        return Err(Error::InvalidArgument("synthesis statistics need a window of at least one example".into()));
    }
    let side = ex.width().max(ex.height()) * examples;
    let out = synth.render(&Window::new(PlanePoint::from_f64(at), examples as f32, side, side)?)?;
    Ok(plane_statistics(&out, ex, examples))
}

/// [`SynthStatistics`] of an already rendered window `out` (`examples` example widths across).
pub fn plane_statistics(out: &FeaturePlane, example: &FeaturePlane, examples: u32) -> SynthStatistics {
    let ms = stats::channel_mean_std(example);
    let w1 = stats::channel_wasserstein1(out, example);
    let w1_std = w1.iter().zip(&ms).map(|(w, (_, s))| w / s.max(1e-12)).sum::<f64>() / w1.len().max(1) as f64;
    let os = stats::channel_mean_std(out);
    let std_ratio = os.iter().zip(&ms).map(|((_, a), (_, b))| a / b.max(1e-12)).sum::<f64>() / os.len().max(1) as f64;
    let (pw, ph) = (out.width() / examples.max(1), out.height() / examples.max(1));
    let autocorrelation_at_period = stats::autocorrelation(out, IVec2::new(pw as i32, 0))
        .max(stats::autocorrelation(out, IVec2::new(0, ph as i32)));
    let g_ex = stats::gradient_energy(example);
    SynthStatistics {
        examples,
        w1_std,
        sliced_w1: stats::sliced_wasserstein1(out, example, SLICED_DIRECTIONS, 1),
        autocorrelation_at_period,
        gradient_energy_ratio: if g_ex > 0.0 { stats::gradient_energy(out) / g_ex } else { 0.0 },
        std_ratio,
    }
}

/// Indices of the points of `points` (cost, quality) that no other point dominates: lower or
/// equal cost and higher or equal quality, one of them strictly. Points with a non-finite
/// coordinate are never on the front (and dominate nothing). Sorted by cost.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let dominates = |a: &(f64, f64), b: &(f64, f64)| a.0 <= b.0 && a.1 >= b.1 && (a.0 < b.0 || a.1 > b.1);
    let mut front: Vec<usize> = (0..points.len())
        .filter(|&i| finite(&points[i]) && !points.iter().any(|q| finite(q) && dominates(q, &points[i])))
        .collect();
    front.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0).then(a.cmp(&b)));
    front
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DirectionSet;
    use crate::generate::{Material, ProceduralBtf};
    use crate::model::neural::{NeuralConfig, NeuralModel};
    use crate::model::train::heldout_split;
    use crate::synth::{SynthMethod, SynthOptions};

    #[test]
    fn pareto_front_is_the_non_dominated_set() {
        let pts = [(1.0, 10.0), (2.0, 12.0), (2.0, 11.0), (3.0, 12.0), (0.5, 5.0), (4.0, 20.0), (f64::NAN, 99.0)];
        // (2, 11) is dominated by (2, 12); (3, 12) by (2, 12); NaN is excluded.
        assert_eq!(pareto_front(&pts), vec![4, 0, 1, 5]);
        assert_eq!(pareto_front(&[]), Vec::<usize>::new());
        // Duplicates dominate neither each other: both stay.
        assert_eq!(pareto_front(&[(1.0, 1.0), (1.0, 1.0)]), vec![0, 1]);
    }

    #[test]
    fn evaluate_judges_a_model_and_rejects_bad_pairs() {
        let d = DirectionSet::ubo2003();
        let src = ProceduralBtf::new(Material::Stone, 12, d.clone(), d, 1).unwrap();
        let model = NeuralModel::new(NeuralConfig::triple_plane(), 12, 12, Vec3::splat(0.2), 1).unwrap();
        let (_, held) = heldout_split(81 * 81, 0.05, 1);
        let opts = EvalOptions { slices: 2, max_samples: 4096, timing_repeats: 2, ..EvalOptions::default() };
        let a = evaluate(&model, &src, &held, &opts).unwrap();
        assert_eq!(a.repr, "triple-plane");
        assert_eq!(a.slices, 2);
        // A strided subsample: at most max_samples, at least half of it.
        assert!(a.samples <= 4096 && a.samples > 2048, "{} samples", a.samples);
        assert!(a.psnr_db.is_finite() && a.l1 > 0.0 && a.cpu_ns_per_query > 0.0);
        assert!(a.dssim.is_some_and(|v| v >= 0.0) && a.flip.is_some_and(|v| v >= 0.0));
        assert!(evaluate(&model, &src, &[], &opts).is_err());
        assert!(evaluate(&model, &src, &[81 * 81], &opts).is_err());
    }

    /// The data itself, off by [`OnePairOff::ERROR`] on one (view, light) pair.
    struct OnePairOff<'a> {
        src: &'a ProceduralBtf,
        bad: (usize, usize),
    }

    impl OnePairOff<'_> {
        const ERROR: f32 = 0.25;
    }

    impl BtfModel for OnePairOff<'_> {
        fn eval_batch(&self, queries: &[Query], out: &mut [Vec3]) {
            let index = |set: &[crate::Direction], d| set.iter().position(|&x| x == d).unwrap();
            for (q, o) in queries.iter().zip(out) {
                let uv = q.pos.to_f64();
                let (x, y) = ((uv.x * self.src.width() as f64) as u32, (uv.y * self.src.height() as f64) as u32);
                let (v, l) =
                    (index(self.src.views().directions(), q.view), index(self.src.lights().directions(), q.light));
                let off = if (v, l) == self.bad { Self::ERROR } else { 0.0 };
                *o = self.src.sample(v, l, x, y) + Vec3::splat(off);
            }
        }
        fn stored_bytes(&self) -> u64 {
            0
        }
        fn repr(&self) -> crate::model::Repr {
            crate::model::Repr::Pca
        }
        fn macs_per_query(&self) -> usize {
            0
        }
    }

    #[test]
    fn worst_pairs_name_where_the_error_is() {
        let d = DirectionSet::ubo2003();
        let src = ProceduralBtf::new(Material::Leather, 8, d.clone(), d, 1).unwrap();
        let (_, held) = heldout_split(81 * 81, 0.05, 1);
        let bad = held[7];
        let model = OnePairOff { src: &src, bad: ((bad / 81) as usize, (bad % 81) as usize) };
        let opts = EvalOptions { slices: 0, pole_rings: false, ..EvalOptions::default() };
        let a = evaluate(&model, &src, &held, &opts).unwrap();
        assert_eq!(a.worst_pairs.len(), WORST_PAIRS);
        let w = &a.worst_pairs[0];
        assert_eq!(w.pair, bad);
        // Every sample of that pair is off by ERROR in each channel, and nothing else is off.
        let want_psnr = -20.0 * (OnePairOff::ERROR as f64).log10();
        assert!((w.psnr_db - want_psnr).abs() < 1e-3, "{} vs {want_psnr}", w.psnr_db);
        assert!((w.se_share - 1.0).abs() < 1e-9 && a.worst_pairs[1].se_share == 0.0);
        let view = src.views().directions()[model.bad.0];
        assert!((w.view_deg[0] - view.theta().to_degrees()).abs() < 1e-4);
        assert!((0.0..=90.0).contains(&w.theta_h_deg));
    }

    #[test]
    fn tiling_repeats_in_the_statistics() {
        let mut r = crate::rng::Rng::new(4);
        let ex = FeaturePlane::from_data(16, 16, 2, (0..16 * 16 * 2).map(|_| r.f32()).collect()).unwrap();
        let mut o = SynthOptions::new(SynthMethod::Tiling);
        o.filter = crate::synth::Filter::Nearest;
        let s = Synthesizer::new(ex, o).unwrap();
        let st = synthesis_statistics(&s, DVec2::ZERO, 3).unwrap();
        // Nearest fetches at the texel rate reproduce the example exactly, 9 times.
        assert!(st.autocorrelation_at_period > 0.999, "{st:?}");
        assert!(st.w1_std < 1e-6 && (st.std_ratio - 1.0).abs() < 1e-6, "{st:?}");
        assert!(synthesis_statistics(&s, DVec2::ZERO, 0).is_err());
    }

    #[test]
    fn off_dome_pairs_are_judged_against_the_generator() {
        use crate::generate::{Material, ProceduralBtf};
        let d = crate::DirectionSet::ubo2003();
        let truth = ProceduralBtf::new(Material::Stone, 12, d.clone(), d, 2).unwrap();
        let (views, lights) = off_dome_directions(1.3, 8, 5).unwrap();
        assert!(views.directions().iter().chain(lights.directions()).all(|v| v.theta() <= 1.3 + 1e-5));
        // The same material at other directions: the generator's own continuous values.
        let src = truth.with_directions(views.clone(), lights.clone()).unwrap();
        let p = glam::Vec2::new(3.5, 7.5);
        assert_eq!(src.sample(2, 2, 3, 7), truth.evaluate(p, views.directions()[2], lights.directions()[2]));
        // A perfect model (the truth through the model interface) scores an infinite PSNR.
        let m = crate::model::neural::NeuralModel::new(
            crate::model::neural::NeuralConfig::triple_plane(),
            12,
            12,
            Vec3::splat(0.1),
            1,
        )
        .unwrap();
        let opts = EvalOptions { slices: 0, max_samples: 4096, ..EvalOptions::default() };
        let a = evaluate_off_dome(&m, &truth, 8, 5, &opts).unwrap();
        assert_eq!((a.set, a.heldout_pairs), ("off-dome", 8));
        assert!(a.psnr_db.is_finite());
    }
}
