//! The speed-accuracy sweep behind `btf chart` and the demo's chart: every representation and
//! every synthesis method on one built-in procedural material, each point measured by the
//! functions `btf eval` uses ([`crate::evaluate`]), into a [`ChartReport`] (the schema of
//! `chart.json`: the structs below are the schema, their docs its documentation).
//!
//! What is measured:
//! - **Representations**: Triple Plane with several positional-channel counts, hidden widths and
//!   direction-plane resolutions (one change at a time from the paper's 8 / 32,32,32 / 32), the
//!   paper's network with the parallax offset (`tp-par`), the NeuMIP-like model, PCA with
//!   several K, 3-band SH per texel and view. All are trained or fitted on the same dense copy of the material and judged on
//!   the same held-out (view, light) pairs ([`evaluate`]: PSNR and L1 over held-out texels,
//!   DSSIM and LDR-FLIP on whole held-out slices, CPU ns per query of `eval_batch`, fastest of
//!   the repeats).
//! - **Synthesis methods** on the baseline Triple Plane's positional plane: the statistics of
//!   the stability tests ([`synthesis_statistics`]: W1 to the example in example standard
//!   deviations, sliced W1, autocorrelation at the example's period, gradient energy and
//!   contrast ratios) on the synthesized f_U and on a rendered slice (RGB at view 0, light
//!   50 deg, against the model's own rendering of the example at that pair; the mean W1 to the
//!   reference slice, in linear units, beside it), and the CPU ns per full BTF query through
//!   `eval_batch_with`. Synthesized positions have no reference, so these points have no PSNR.
//! - **GPU**: ms for 1920 x 1080 queries through a [`GpuTimer`] (btf-gpu implements it), only
//!   on a hardware adapter; otherwise the figure is absent and the reason recorded (a software
//!   adapter's timings are CPU time of a driver). The f16 fast path is timed beside the exact
//!   one (`gpu_ms_1080p_f16`), not as a point of its own.
//!
//! The charts themselves (SVG, PNG) are drawn by the command line from the report.

use std::collections::BTreeMap;
use std::time::Instant;

use glam::{DVec2, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::bench::Machine;
use crate::direction::{Direction, DirectionSet, Dome};
use crate::error::{Error, Result};
use crate::evaluate::{EvalOptions, SynthStatistics, evaluate, pareto_front, plane_statistics, synthesis_statistics};
use crate::generate::{Material, ProceduralBtf, generate};
use crate::image::Tonemap;
use crate::model::file::AnyModel;
use crate::model::neural::{NeuralConfig, NeuralModel};
use crate::model::pca::PcaModel;
use crate::model::sh::ShModel;
use crate::model::train::{TrainConfig, TrainStatus, Trainer};
use crate::model::{BtfModel, Query, Repr};
use crate::position::PlanePoint;
use crate::rng::Rng;
use crate::samples::{BtfSamples, Precision, SampleSource};
use crate::synth::{SynthMethod, SynthOptions, Synthesizer, Window, render_window};

/// The `schema` of a chart report this build writes and reads.
pub const CHART_SCHEMA: &str = "btf-chart/1";

/// Queries of one 1920 x 1080 frame: what the GPU times.
pub const GPU_QUERIES: usize = 1920 * 1080;

/// Which sweep ran.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SweepMode {
    /// `btf chart --quick`: seconds.
    Quick,
    /// `btf chart`: minutes on 2 cores.
    Full,
    /// The sweep inside `btf demo`.
    Demo,
}

/// What one sweep measures.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepConfig {
    /// Which sweep (recorded in the report).
    pub mode: SweepMode,
    /// The built-in material.
    pub material: Material,
    /// Its side, texels.
    pub size: u32,
    /// Training steps of each neural representation.
    pub steps: u64,
    /// Samples per training step.
    pub batch: usize,
    /// Seed of the material, training and the held-out split.
    pub seed: u64,
    /// Held-out slices rendered whole for DSSIM and FLIP.
    pub slices: usize,
    /// Most held-out samples in L1 and PSNR.
    pub max_samples: usize,
    /// Timed repeats (the fastest counts).
    pub timing_repeats: usize,
    /// Synthesis statistics over this many example widths squared.
    pub synth_examples: u32,
    /// Side in pixels of the window of full queries timed per synthesis method.
    pub synth_window: u32,
}

impl SweepConfig {
    /// The sweep of `btf chart --quick`: seconds in a test build.
    pub fn quick(material: Material) -> Self {
        Self {
            mode: SweepMode::Quick,
            material,
            size: 12,
            steps: 30,
            batch: 2048,
            seed: 1,
            slices: 2,
            max_samples: 1 << 15,
            timing_repeats: 2,
            synth_examples: 3,
            synth_window: 64,
        }
    }

    /// The default sweep of `btf chart`: minutes on 2 cores.
    pub fn full(material: Material) -> Self {
        Self {
            mode: SweepMode::Full,
            size: 32,
            steps: 1500,
            batch: 1 << 14,
            slices: 6,
            max_samples: 1 << 18,
            timing_repeats: 3,
            synth_window: 256,
            ..Self::quick(material)
        }
    }

    /// The small sweep of `btf demo` on a `size`-texel material (clamped to the SSIM window
    /// and [`DEMO_SWEEP_MAX_SIZE`]), `steps` per neural model.
    pub fn demo(material: Material, size: u32, steps: u64) -> Self {
        Self {
            mode: SweepMode::Demo,
            size: size.clamp(crate::metrics::SSIM_WINDOW as u32, DEMO_SWEEP_MAX_SIZE),
            steps,
            batch: 1 << 13,
            slices: 3,
            ..Self::quick(material)
        }
    }

    /// Checks what the sweep cannot run with.
    pub fn validate(&self) -> Result<()> {
        if !(crate::metrics::SSIM_WINDOW as u32..=256).contains(&self.size) {
            return Err(Error::InvalidArgument(format!(
                "--size must be {}..=256 texels (DSSIM needs {}), got {}",
                crate::metrics::SSIM_WINDOW,
                crate::metrics::SSIM_WINDOW,
                self.size
            )));
        }
        if self.steps == 0 {
            return Err(Error::InvalidArgument("--steps must be at least 1".into()));
        }
        if self.timing_repeats == 0 || self.synth_examples == 0 || self.synth_window == 0 || self.batch == 0 {
            return Err(Error::InvalidArgument("timing repeats, windows and batch must be at least 1".into()));
        }
        Ok(())
    }
}

/// The largest material side of the demo's sweep (it trains eight neural models).
pub const DEMO_SWEEP_MAX_SIZE: u32 = 24;

/// A GPU that times batches of queries for the sweep; btf-gpu implements it for its device,
/// so the sweep never touches wgpu.
pub trait GpuTimer {
    /// Times `queries` through `job`: device milliseconds (fastest of 3 after a warm-up) and
    /// wall milliseconds. The error says why the job could not run.
    fn time(&self, job: GpuJob<'_>, queries: &[Query]) -> std::result::Result<GpuTime, String>;
}

/// What a [`GpuTimer`] evaluates.
#[derive(Clone, Copy)]
pub enum GpuJob<'a> {
    /// A neural model, its f_U tiled or through `synth`; `f16`: the f16-plane fast path.
    Neural {
        /// The model.
        model: &'a NeuralModel,
        /// The synthesis method, if any.
        synth: Option<&'a Synthesizer>,
        /// Planes stored and fetched as binary16.
        f16: bool,
    },
    /// The PCA-K baseline.
    Pca(&'a PcaModel),
}

/// One GPU timing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GpuTime {
    /// Device milliseconds by timestamps.
    pub device_ms: f64,
    /// Wall milliseconds (uploads and readbacks included).
    pub wall_ms: f64,
}

/// The GPU the sweep may time on: a timer on a hardware adapter, or why there is none.
pub struct GpuProbe<'a> {
    /// The timer (`None`: [`GpuStatus::reason`] says why).
    pub timer: Option<&'a dyn GpuTimer>,
    /// What the report records.
    pub status: GpuStatus,
}

impl GpuProbe<'_> {
    /// No GPU, for `reason`.
    pub fn none(reason: impl Into<String>) -> Self {
        Self { timer: None, status: GpuStatus { hardware: false, adapter: None, reason: Some(reason.into()) } }
    }
}

/// chart.json's `gpu`: whether GPU figures were taken, on which adapter, or why not.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GpuStatus {
    /// A hardware adapter with timestamps timed the points.
    pub hardware: bool,
    /// The adapter's description, if one was found.
    pub adapter: Option<String>,
    /// Why there are no GPU figures (`None` when `hardware`).
    pub reason: Option<String>,
}

/// chart.json: everything one sweep measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChartReport {
    /// [`CHART_SCHEMA`].
    pub schema: String,
    /// Which sweep ran.
    pub mode: SweepMode,
    /// The machine the CPU figures were measured on.
    pub machine: Machine,
    /// The material and its held-out pairs.
    pub data: ChartData,
    /// How the neural representations were trained.
    pub training: ChartTraining,
    /// How points were judged.
    pub evaluation: ChartEvaluation,
    /// Whether GPU figures were taken.
    pub gpu: GpuStatus,
    /// What is not charted, and why.
    pub notes: Vec<String>,
    /// Every measured point.
    pub points: Vec<ChartPoint>,
    /// The non-dominated points' ids.
    pub pareto: Pareto,
    /// The chart files drawn from the report, by chart name (empty when `png_error` is set or
    /// before they are drawn).
    #[serde(default)]
    pub charts: BTreeMap<String, ChartFiles>,
    /// Why no chart (SVG or PNG) was drawn.
    #[serde(default)]
    pub png_error: Option<String>,
}

/// chart.json's `data`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChartData {
    /// The material's name.
    pub material: String,
    /// Its side, texels.
    pub size: u32,
    /// The dome (views = lights).
    pub dirs: String,
    /// Views.
    pub views: usize,
    /// Lights.
    pub lights: usize,
    /// Storage of the dense copy every representation trains on.
    pub precision: String,
    /// Seed of the material, training and split.
    pub seed: u64,
    /// Test (view, light) pairs the accuracy is measured on (choices were made on as many
    /// validation pairs; neither set is trained on).
    pub heldout_pairs: usize,
}

/// chart.json's `training`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChartTraining {
    /// Steps per neural representation.
    pub steps: u64,
    /// Samples per step.
    pub batch: usize,
}

/// chart.json's `evaluation`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChartEvaluation {
    /// Held-out slices in DSSIM and FLIP.
    pub slices: usize,
    /// Most held-out samples in L1 and PSNR.
    pub max_samples: usize,
    /// Timed repeats.
    pub timing_repeats: usize,
    /// Peak of the PSNR (linear values).
    pub psnr_peak: f64,
    /// Exposure of the tonemap FLIP sees.
    pub flip_exposure: f64,
    /// Synthesis statistics over this many example widths squared.
    pub synthesis_examples: u32,
    /// Side of the timed synthesis window, pixels.
    pub synthesis_window: u32,
}

/// A point's kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PointKind {
    /// A representation of the BTF (judged by held-out accuracy).
    Representation,
    /// A synthesis method (judged by statistics against the example).
    Synthesis,
}

/// What a point is, beyond its id and label.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PointParams {
    /// A neural representation's configuration.
    Neural(NeuralConfig),
    /// PCA-K.
    Pca {
        /// Components per colour channel.
        k_per_channel: usize,
    },
    /// SH per texel and view.
    Sh {
        /// The ridge chosen on validation.
        ridge: f32,
    },
    /// A synthesis method.
    Synthesis {
        /// The method's name.
        method: String,
        /// What the synthesizer derived.
        describe: String,
    },
}

/// One point of the sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChartPoint {
    /// Unique id (`tp`, `pca-15`, `synth-hex`, ...).
    pub id: String,
    /// Representation or synthesis method.
    pub kind: PointKind,
    /// `triple-plane`, `neumip`, `pca`, `sh` or `synthesis`.
    pub family: String,
    /// Human-readable label.
    pub label: String,
    /// The numeric path (every point is the exact f32 path).
    pub path: String,
    /// What the point is.
    pub params: PointParams,
    /// Held-out accuracy (representations only).
    pub accuracy: Option<PointAccuracy>,
    /// Why there is no accuracy.
    pub accuracy_absent: Option<String>,
    /// Synthesis statistics (synthesis methods only).
    pub synthesis: Option<PointSynthesis>,
    /// What the point costs.
    pub cost: PointCost,
}

/// A representation's held-out accuracy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointAccuracy {
    /// PSNR, dB, peak 1.
    pub psnr_db: f64,
    /// Mean absolute error.
    pub l1: f64,
    /// Mean DSSIM over the slices.
    pub dssim: Option<f64>,
    /// Mean LDR-FLIP over the slices.
    pub flip: Option<f64>,
    /// Held-out pairs.
    pub heldout_pairs: usize,
    /// Held-out samples.
    pub samples: usize,
    /// Slices in DSSIM and FLIP.
    pub slices: usize,
}

/// A synthesis method's statistics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointSynthesis {
    /// The method's name.
    pub method: String,
    /// On the synthesized f_U against the example.
    pub plane: SynthStatistics,
    /// On the rendered slice against the model's own rendering of the example.
    pub rendered: SynthStatistics,
    /// The (view, light) indices of the rendered slice.
    pub rendered_pair: RenderedPair,
    /// Mean W1 of the rendered slice to the reference slice, linear units.
    pub rendered_w1_vs_reference: f64,
}

/// Dome indices of a rendered slice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RenderedPair {
    /// View index.
    pub view: usize,
    /// Light index.
    pub light: usize,
}

/// What a point costs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointCost {
    /// CPU ns per full query.
    pub cpu_ns_per_query: f64,
    /// Threads the CPU figure ran on.
    pub cpu_threads: usize,
    /// Queries timed.
    pub cpu_queries_timed: usize,
    /// Bytes of parameters.
    pub model_bytes: u64,
    /// A synthesis method's derived data, bytes (0 for representations).
    pub precomputed_bytes: u64,
    /// Seconds to train or fit (synthesis: none).
    pub train_s: Option<f64>,
    /// GPU ms per 1920 x 1080 queries, exact path, by device timestamps.
    pub gpu_ms_1080p: Option<f64>,
    /// The same, wall clock.
    pub gpu_wall_ms_1080p: Option<f64>,
    /// Why there is no GPU figure.
    pub gpu_absent: Option<String>,
    /// GPU ms per 1920 x 1080 queries on the f16-plane fast path.
    pub gpu_ms_1080p_f16: Option<f64>,
    /// Why there is no f16 figure.
    pub gpu_f16_absent: Option<String>,
}

/// The Pareto fronts (ids of non-dominated points, in order of cost).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pareto {
    /// Representations: lower CPU ns and higher PSNR.
    pub psnr_vs_ns: Vec<String>,
    /// Representations: fewer bytes and higher PSNR.
    pub psnr_vs_bytes: Vec<String>,
    /// Synthesis: lower CPU ns and lower f_U autocorrelation at the example period (W1 is in
    /// the table and the legend: tiling's is 0 by construction, so a W1 front would be tiling
    /// alone).
    pub synthesis_repetition_vs_ns: Vec<String>,
}

/// The files of one drawn chart, relative to chart.json.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChartFiles {
    /// The SVG.
    pub svg: String,
    /// The PNG.
    pub png: String,
}

impl ChartReport {
    /// Reads a chart report, checking its schema.
    pub fn from_json(text: &str, what: &str) -> Result<Self> {
        #[derive(Deserialize)]
        struct Schema {
            schema: String,
        }
        let s: Schema = serde_json::from_str(text)
            .map_err(|e| Error::format(what, format!("not a chart report (chart.json): {e}")))?;
        if s.schema != CHART_SCHEMA {
            return Err(Error::format(what, format!("not a {CHART_SCHEMA} file (schema {})", s.schema)));
        }
        serde_json::from_str(text).map_err(|e| Error::format(what, format!("chart.json: {e}")))
    }

    /// The points of `kind`.
    pub fn points_of(&self, kind: PointKind) -> impl Iterator<Item = &ChartPoint> {
        self.points.iter().filter(move |p| p.kind == kind)
    }

    /// The point called `id`.
    pub fn point(&self, id: &str) -> Option<&ChartPoint> {
        self.points.iter().find(|p| p.id == id)
    }
}

/// One representation of the sweep.
#[derive(Clone, Debug)]
enum ReprSpec {
    Neural { id: &'static str, label: &'static str, config: NeuralConfig },
    Pca { id: &'static str, k: usize },
    Sh,
}

/// The representations every sweep measures: the paper's Triple Plane, one change at a time,
/// NeuMIP-like, PCA-K.
fn repr_specs() -> Result<Vec<ReprSpec>> {
    let tp = NeuralConfig::triple_plane();
    let n = |id, label, config| ReprSpec::Neural { id, label, config };
    Ok(vec![
        n("tp", "Triple Plane 8u, 32x3, dir 32", tp.clone()),
        n("tp-u4", "Triple Plane 4u", tp.to_builder().u_channels(4).build()?),
        n("tp-u16", "Triple Plane 16u", tp.to_builder().u_channels(16).build()?),
        n("tp-h16", "Triple Plane 16x3 hidden", tp.to_builder().hidden(&[16, 16, 16]).build()?),
        n("tp-h64", "Triple Plane 64x3 hidden", tp.to_builder().hidden(&[64, 64, 64]).build()?),
        n("tp-d16", "Triple Plane dir 16", tp.to_builder().dir_resolution(16).build()?),
        n("tp-d64", "Triple Plane dir 64", tp.to_builder().dir_resolution(64).build()?),
        n("tp-par", "Triple Plane + parallax offset", tp.to_builder().parallax(true).build()?),
        n("neumip", "NeuMIP-like 8u, 32x3", NeuralConfig::neumip()),
        ReprSpec::Pca { id: "pca-3", k: 1 },
        ReprSpec::Pca { id: "pca-9", k: 3 },
        ReprSpec::Pca { id: "pca-15", k: 5 },
        ReprSpec::Pca { id: "pca-24", k: 8 },
        ReprSpec::Sh,
    ])
}

/// Progress of a sweep: called with (steps done, steps in all, what runs now).
pub type SweepProgress<'a> = &'a mut dyn FnMut(u64, u64, &str);

/// The exact path and the f16 path of one point on the GPU, or why each is absent.
fn gpu_costs(
    gpu: &GpuProbe<'_>,
    f32_job: Option<GpuJob<'_>>,
    f16_job: Option<GpuJob<'_>>,
    queries: &[Query],
) -> (Option<GpuTime>, Option<String>, Option<GpuTime>, Option<String>) {
    let Some(timer) = gpu.timer else {
        let absent = gpu.status.reason.clone();
        return (None, absent.clone(), None, absent);
    };
    let run = |job: GpuJob<'_>| match timer.time(job, queries) {
        Ok(t) => (Some(t), None),
        Err(e) => (None, Some(format!("GPU evaluation failed: {e}"))),
    };
    let (t32, a32) = match f32_job {
        Some(job) => run(job),
        None => (None, Some("this representation has no GPU path".to_string())),
    };
    let (t16, a16) = match f16_job {
        Some(job) => run(job),
        None => (None, Some("this representation has no f16 path".to_string())),
    };
    (t32, a32, t16, a16)
}

/// Runs the sweep `cfg`: trains and fits every representation, judges it, runs every synthesis
/// method on the baseline's f_U. The report has no `charts` yet (the caller draws them).
pub fn run(cfg: &SweepConfig, gpu: &GpuProbe<'_>, progress: SweepProgress<'_>) -> Result<ChartReport> {
    cfg.validate()?;
    let specs = repr_specs()?;
    let n_steps = 1 + specs.len() as u64 + SynthMethod::ALL.len() as u64;
    let mut done = 0u64;
    progress(done, n_steps, &format!("{} {}x{}", cfg.material.name(), cfg.size, cfg.size));
    let dome = Dome::Ubo81;
    let dirs = DirectionSet::dome(dome);
    let procedural = ProceduralBtf::new(cfg.material, cfg.size, dirs.clone(), dirs.clone(), cfg.seed)?;
    let data: BtfSamples = generate(&procedural, Precision::F16, &crate::no_progress)?;
    let src: &dyn SampleSource = &data;
    let n_pairs = src.views().len() * src.lights().len();
    let train =
        TrainConfig { steps: cfg.steps, batch: cfg.batch, seed: cfg.seed, validate_every: 0, ..TrainConfig::default() };
    // Choices (PCA's interpolation) on validation; every figure on the test pairs.
    let split = train.split(n_pairs)?;
    let heldout = split.test.clone();
    let eval_opts = EvalOptions {
        slices: cfg.slices,
        max_samples: cfg.max_samples,
        tonemap: Tonemap { exposure: 1.0 },
        timing_repeats: cfg.timing_repeats,
        pole_rings: true,
    };
    done += 1;
    // The GPU's 1920x1080 queries: texels and held-out pairs drawn with a fixed seed.
    let gpu_queries: Vec<Query> = if gpu.timer.is_some() {
        let mut rng = Rng::new(9);
        let nl = src.lights().len() as u32;
        (0..GPU_QUERIES)
            .map(|_| {
                let p = heldout[rng.below(heldout.len() as u32) as usize];
                let uv = Vec2::new(rng.f32(), rng.f32());
                Query::new(
                    PlanePoint::from_uv(uv),
                    src.views().directions()[(p / nl) as usize],
                    src.lights().directions()[(p % nl) as usize],
                )
            })
            .collect()
    } else {
        Vec::new()
    };
    let mean = crate::samples::mean_rgb(src);
    let mut points = Vec::new();
    let mut baseline: Option<NeuralModel> = None;
    for spec in &specs {
        let t0 = Instant::now();
        let (id, family, label, params, model) = match spec {
            ReprSpec::Neural { id, label, config } => {
                progress(done, n_steps, &format!("train {id}"));
                let model = NeuralModel::new(config.clone(), src.width(), src.height(), mean, cfg.seed)?;
                let mut trainer = Trainer::new(src, model, train.clone(), None)?;
                if *trainer.split() != split {
                    return Err(Error::InvalidArgument(
                        "invariant: the trainer's held-out pairs differ from the sweep's".into(),
                    ));
                }
                trainer.run(
                    &mut |s: &TrainStatus| progress(done, n_steps, &format!("train {id} {}/{}", s.step, s.total_steps)),
                    &mut |_| Ok(()),
                )?;
                let m = trainer.model;
                if *id == "tp" {
                    baseline = Some(m.clone());
                }
                let family = m.config().repr().name();
                (*id, family, label.to_string(), PointParams::Neural(m.config().clone()), AnyModel::Neural(m))
            }
            ReprSpec::Pca { id, k } => {
                progress(done, n_steps, &format!("fit {id}"));
                let m = PcaModel::fit_split(src, *k, cfg.seed, &split)?;
                let label = format!("PCA-{} ({k} per channel)", 3 * k);
                (*id, Repr::Pca.name(), label, PointParams::Pca { k_per_channel: *k }, AnyModel::Pca(m))
            }
            ReprSpec::Sh => {
                progress(done, n_steps, "fit sh");
                let m = ShModel::fit_split(src, &split)?;
                let params = PointParams::Sh { ridge: m.ridge() };
                ("sh", Repr::Sh.name(), "SH, 3 bands per texel and view".to_string(), params, AnyModel::Sh(m))
            }
        };
        let train_s = t0.elapsed().as_secs_f64();
        progress(done, n_steps, &format!("eval {id}"));
        let acc = evaluate(model.as_model(), src, &heldout, &eval_opts)?;
        let (f32_job, f16_job) = match &model {
            AnyModel::Neural(m) => (
                Some(GpuJob::Neural { model: m, synth: None, f16: false }),
                Some(GpuJob::Neural { model: m, synth: None, f16: true }),
            ),
            AnyModel::Pca(m) => (Some(GpuJob::Pca(m)), None),
            AnyModel::Sh(_) => (None, None),
        };
        let (t32, a32, t16, a16) = gpu_costs(gpu, f32_job, f16_job, &gpu_queries);
        points.push(ChartPoint {
            id: id.to_string(),
            kind: PointKind::Representation,
            family: family.to_string(),
            label,
            path: "f32".into(),
            params,
            accuracy: Some(PointAccuracy {
                psnr_db: acc.psnr_db,
                l1: acc.l1,
                dssim: acc.dssim,
                flip: acc.flip,
                heldout_pairs: acc.heldout_pairs,
                samples: acc.samples,
                slices: acc.slices,
            }),
            accuracy_absent: None,
            synthesis: None,
            cost: PointCost {
                cpu_ns_per_query: acc.cpu_ns_per_query,
                cpu_threads: acc.cpu_threads,
                cpu_queries_timed: acc.samples,
                model_bytes: acc.model_bytes,
                precomputed_bytes: 0,
                train_s: Some(train_s),
                gpu_ms_1080p: t32.map(|t| t.device_ms),
                gpu_wall_ms_1080p: t32.map(|t| t.wall_ms),
                gpu_absent: a32,
                gpu_ms_1080p_f16: t16.map(|t| t.device_ms),
                gpu_f16_absent: a16,
            },
        });
        done += 1;
    }
    let model = baseline
        .ok_or_else(|| Error::InvalidArgument("invariant: the sweep trains the baseline Triple Plane".into()))?;
    // Synthesis: every method on the baseline's f_U. The rendered slice is lit from the side
    // (view at the normal, light 50 deg from azimuth 30, nearest dome directions) and compared
    // with the model's own rendering of the example at the same pair, so the statistics measure
    // what synthesis changes, not the model's error (W1 to the reference is given beside it).
    let pv = src.views().nearest(Direction::from_spherical_deg(0.0, 0.0)?);
    let pl = src.lights().nearest(Direction::from_spherical_deg(50.0, 30.0)?);
    let (view, light) = (src.views().directions()[pv], src.lights().directions()[pl]);
    let (reference, own) = crate::evaluate::slice_pair(&model, src, pv, pl)?;
    let (reference, own) = (crate::synth::plane_from_image(&reference)?, crate::synth::plane_from_image(&own)?);
    let at = DVec2::new(-7.0, 21.0);
    for method in SynthMethod::ALL {
        progress(done, n_steps, &format!("synthesis {method}"));
        let synth = Synthesizer::new(model.plane_u().clone(), SynthOptions::new(method))?;
        let plane = synthesis_statistics(&synth, at, cfg.synth_examples)?;
        // The rendered slice: the same window through the model, against the model's example slice.
        let side = src.width().max(src.height()) * cfg.synth_examples;
        let win = Window::new(PlanePoint::from_f64(at), cfg.synth_examples as f32, side, side)?;
        let rgb = crate::synth::plane_from_image(&render_window(&model, &synth, &win, view, light)?)?;
        let rendered = plane_statistics(&rgb, &own, cfg.synth_examples);
        let w1_ref = crate::synth::stats::channel_wasserstein1(&rgb, &reference);
        let w1_ref = w1_ref.iter().sum::<f64>() / w1_ref.len() as f64;
        // CPU cost: full queries of a minified window (4 example widths across), the same pair.
        let win = Window::new(PlanePoint::from_f64(at), 4.0, cfg.synth_window, cfg.synth_window)?;
        let queries = win.queries(view, light);
        let mut out = vec![Vec3::ZERO; queries.len()];
        let mut secs = f64::MAX;
        for _ in 0..cfg.timing_repeats {
            let t = Instant::now();
            model.eval_batch_with(&synth, &queries, &mut out);
            secs = secs.min(t.elapsed().as_secs_f64());
        }
        let gpu_window = if gpu.timer.is_some() {
            Window::new(PlanePoint::from_f64(at), 4.0, 1920, 1080)?.queries(view, light)
        } else {
            Vec::new()
        };
        let (t32, a32, t16, a16) = gpu_costs(
            gpu,
            Some(GpuJob::Neural { model: &model, synth: Some(&synth), f16: false }),
            Some(GpuJob::Neural { model: &model, synth: Some(&synth), f16: true }),
            &gpu_window,
        );
        points.push(ChartPoint {
            id: format!("synth-{method}"),
            kind: PointKind::Synthesis,
            family: "synthesis".into(),
            label: format!("{method} on Triple Plane f_U"),
            path: "f32".into(),
            params: PointParams::Synthesis { method: method.name().into(), describe: synth.describe() },
            accuracy: None,
            accuracy_absent: Some(
                "synthesized positions have no reference: judged by statistics against the example".into(),
            ),
            synthesis: Some(PointSynthesis {
                method: method.name().into(),
                plane,
                rendered,
                rendered_pair: RenderedPair { view: pv, light: pl },
                rendered_w1_vs_reference: w1_ref,
            }),
            cost: PointCost {
                cpu_ns_per_query: secs * 1e9 / queries.len() as f64,
                cpu_threads: rayon::current_num_threads(),
                cpu_queries_timed: queries.len(),
                model_bytes: model.stored_bytes(),
                precomputed_bytes: synth.precomputed_bytes(),
                train_s: None,
                gpu_ms_1080p: t32.map(|t| t.device_ms),
                gpu_wall_ms_1080p: t32.map(|t| t.wall_ms),
                gpu_absent: a32,
                gpu_ms_1080p_f16: t16.map(|t| t.device_ms),
                gpu_f16_absent: a16,
            },
        });
        done += 1;
    }
    progress(done, n_steps, "done");
    let pareto = pareto_of(&points);
    Ok(ChartReport {
        schema: CHART_SCHEMA.into(),
        mode: cfg.mode,
        machine: Machine::detect(),
        data: ChartData {
            material: cfg.material.name().into(),
            size: cfg.size,
            dirs: dome.name().into(),
            views: src.views().len(),
            lights: src.lights().len(),
            precision: "f16".into(),
            seed: cfg.seed,
            heldout_pairs: heldout.len(),
        },
        training: ChartTraining { steps: cfg.steps, batch: cfg.batch },
        evaluation: ChartEvaluation {
            slices: cfg.slices,
            max_samples: cfg.max_samples,
            timing_repeats: cfg.timing_repeats,
            psnr_peak: 1.0,
            flip_exposure: 1.0,
            synthesis_examples: cfg.synth_examples,
            synthesis_window: cfg.synth_window,
        },
        gpu: gpu.status.clone(),
        notes: vec![
            "Every point is the exact f32 path. The CPU has no f16 path; the GPU's f16 fast path (planes stored \
             as binary16) is timed as gpu_ms_1080p_f16 on a hardware adapter only, and is not a separate point. \
             Hardware texture filtering (tiled plane only) is not a point: see btf bench --gpu."
                .into(),
            "Synthesis points have no PSNR: synthesized positions have no reference. They are judged by W1 to \
             the example (in example standard deviations) and autocorrelation at the example's period."
                .into(),
            "CPU timings share the machine with whatever else runs on it; the thread count is recorded per point."
                .into(),
        ],
        points,
        pareto,
        charts: BTreeMap::new(),
        png_error: None,
    })
}

/// The Pareto fronts of `points`.
pub fn pareto_of(points: &[ChartPoint]) -> Pareto {
    let front = |kind: PointKind, x: &dyn Fn(&ChartPoint) -> Option<f64>, y: &dyn Fn(&ChartPoint) -> Option<f64>| {
        let sel: Vec<&ChartPoint> = points.iter().filter(|p| p.kind == kind).collect();
        let xy: Vec<(f64, f64)> = sel.iter().map(|p| (x(p).unwrap_or(f64::NAN), y(p).unwrap_or(f64::NAN))).collect();
        pareto_front(&xy).into_iter().map(|i| sel[i].id.clone()).collect()
    };
    let psnr = |p: &ChartPoint| p.accuracy.as_ref().map(|a| a.psnr_db);
    Pareto {
        psnr_vs_ns: front(PointKind::Representation, &|p| Some(p.cost.cpu_ns_per_query), &psnr),
        psnr_vs_bytes: front(PointKind::Representation, &|p| Some(p.cost.model_bytes as f64), &psnr),
        synthesis_repetition_vs_ns: front(PointKind::Synthesis, &|p| Some(p.cost.cpu_ns_per_query), &|p| {
            p.synthesis.as_ref().map(|s| -s.plane.autocorrelation_at_period)
        }),
    }
}
