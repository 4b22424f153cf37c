//! `btf chart`: a sweep that charts speed against accuracy, for every representation and every
//! synthesis method, on one built-in procedural material.
//!
//! What is measured (all by btf-core's own functions, as `btf eval` measures them):
//! - **Representations**: Triple Plane with several positional-channel counts, hidden widths and
//!   direction-plane resolutions (one change at a time from the seed's 8 / 32,32,32 / 32), the
//!   seed's network with the parallax offset (`tp-par`), the NeuMIP-like model, PCA with
//!   several K. All are trained or fitted on the same dense copy of
//!   the material and judged on the same held-out (view, light) pairs
//!   (`btf_core::evaluate::evaluate`: PSNR and L1 over held-out texels, DSSIM and LDR-FLIP on
//!   whole held-out slices, CPU ns per query of `eval_batch`, fastest of the repeats).
//! - **Synthesis methods** (tiling, linear, histogram, hex, quilt) on the baseline Triple
//!   Plane's positional plane: the statistics of the stability tests
//!   (`btf_core::evaluate::synthesis_statistics`: W1 to the example in example standard
//!   deviations, sliced W1, autocorrelation at the example's period, gradient energy and
//!   contrast ratios) on the synthesized f_U and on a rendered slice (RGB at view 0, light
//!   50 deg, against the model's own rendering of the example at that pair; the mean W1 to the
//!   reference slice, in linear units, beside it), and the CPU ns per full BTF query through
//!   `eval_batch_with`. Synthesized positions have no reference, so these points have no PSNR.
//! - **GPU**: ms for 1920 x 1080 queries by device timestamps (`btf_gpu::Evaluator::eval_timed`)
//!   only on a hardware adapter; on a software adapter or none the figure is absent and the
//!   reason is recorded (a software adapter's timings are CPU time of a driver).
//! - Every point is the exact f32 path. The CPU has no f16 path; the GPU's f16 fast path
//!   (`PlanePrecision::F16`: planes stored as binary16) is timed beside the f32 path on a
//!   hardware adapter (`gpu_ms_1080p_f16`), not as a point of its own (its accuracy cost is
//!   measured in `tests/tests/gpu_f16.rs`). Hardware texture filtering (`FetchPath::Hardware`,
//!   tiled plane only) is not a point either: it is timed by `btf bench --gpu` and its accuracy
//!   cost measured in `tests/tests/gpu_hw_filter.rs`; a note in the output says so.
//!
//! # Output (`-o DIR`)
//!
//! `chart.json`, schema `btf-chart/1`:
//!
//! ```text
//! schema       "btf-chart/1"
//! mode         "quick" | "full" | "demo" (the sweep inside `btf demo`)
//! machine      { cpu, threads, kernel }
//! data         { material, size, dirs, views, lights, precision, seed, heldout_pairs }
//! training     { steps, batch }                      (neural representations)
//! evaluation   { slices, max_samples, timing_repeats, psnr_peak, flip_exposure,
//!                synthesis_examples, synthesis_window }
//! gpu          { hardware: bool, adapter: string|null, reason: string|null }
//! notes        [string]                              (what is not charted, and why)
//! points       [{ id, kind: "representation"|"synthesis", family, label, path: "f32",
//!                 params: {..},
//!                 accuracy: { psnr_db, l1, dssim, flip, heldout_pairs, samples, slices } | null,
//!                 accuracy_absent: string|null,
//!                 synthesis: { method, plane: Stats, rendered: Stats, rendered_pair: { view, light },
//!                              rendered_w1_vs_reference } | null,
//!                 cost: { cpu_ns_per_query, cpu_threads, cpu_queries_timed, model_bytes,
//!                         precomputed_bytes (a synthesis method's derived data),
//!                         train_s (PCA-K: fit; synthesis: null), gpu_ms_1080p: number|null,
//!                         gpu_wall_ms_1080p: number|null, gpu_absent: string|null,
//!                         gpu_ms_1080p_f16: number|null, gpu_f16_absent: string|null } }]
//!              Stats = { examples, w1_std, sliced_w1, autocorrelation_at_period,
//!                        gradient_energy_ratio, std_ratio }
//! pareto       { psnr_vs_ns: [id], psnr_vs_bytes: [id], synthesis_repetition_vs_ns: [id] }
//!              (non-dominated: lower cost and higher PSNR / lower f_U autocorrelation at the
//!              example period; W1 is in the table and the legend: tiling's is 0 by
//!              construction, so a W1 front would be tiling alone)
//! charts       { NAME: { svg: file, png: file } }  (empty when png_error is set)
//! png_error    string|null                           (why no chart, SVG or PNG, was drawn)
//! ```
//!
//! and the charts `psnr-vs-ns`, `psnr-vs-bytes` and `synthesis-repetition-vs-ns` as `.svg` and `.png`
//! (log x, Pareto front drawn as a dashed line through ringed points, legend). Every file is
//! written atomically.
//!
//! # Fonts
//!
//! plotters draws text through `ab_glyph` from a TrueType file read at run time: `BTF_FONT`
//! when set, else DejaVu Sans where Debian's `fonts-dejavu-core` (and other distributions)
//! put it. Rejected: plotters' `ttf` feature (font-kit links fontconfig and freetype, C
//! libraries and their -dev packages), rendering the SVG with resvg (a second renderer and font
//! database for the same text), a font embedded in the binary (700 KB of data in the repository).
//! Without a font, `chart.json` is still written and the error says what to install.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use btf_core::evaluate::{
    EvalOptions, SynthStatistics, evaluate, pareto_front, plane_statistics, synthesis_statistics,
};
use btf_core::generate::{Material, ProceduralBtf, generate};
use btf_core::image::Tonemap;
use btf_core::model::file::AnyModel;
use btf_core::model::neural::{NeuralConfig, NeuralModel};
use btf_core::model::pca::PcaModel;
use btf_core::model::train::{TrainConfig, Trainer, heldout_split};
use btf_core::model::{BtfModel, Query, Repr};
use btf_core::position::PlanePoint;
use btf_core::rng::Rng;
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer, Window};
use btf_core::{BtfSamples, DirectionSet, Precision, SampleSource};
use clap::Args;
use glam::{DVec2, Vec2, Vec3};
use indicatif::ProgressBar;
use serde_json::{Value, json};

use crate::progress;

/// Arguments of `btf chart`.
#[derive(Args)]
pub(crate) struct ChartArgs {
    /// Output folder (chart.json, SVG and PNG charts).
    #[arg(short, long, default_value_os_t = crate::default_out_dir().join("chart"))]
    output: PathBuf,
    /// A tiny sweep (12x12 texels, a few training steps): seconds, for tests and a first look.
    #[arg(long)]
    quick: bool,
    /// Built-in procedural material.
    #[arg(long, default_value = "leather")]
    material: String,
    /// Side of the material in texels (default 32; 12 with --quick).
    #[arg(long)]
    size: Option<u32>,
    /// Training steps of each neural representation (default 1500; 30 with --quick).
    #[arg(long)]
    steps: Option<u64>,
    /// Do not look for a GPU adapter (GPU figures are then absent with that reason).
    #[arg(long)]
    no_gpu: bool,
    /// Redraw the charts of an existing chart.json into the output folder (no sweep).
    #[arg(long, value_name = "CHART_JSON")]
    redraw: Option<PathBuf>,
}

/// What one sweep measures.
#[derive(Clone, Debug)]
pub(crate) struct SweepConfig {
    /// "quick", "full" or "demo".
    pub(crate) mode: &'static str,
    pub(crate) material: Material,
    pub(crate) size: u32,
    pub(crate) steps: u64,
    pub(crate) batch: usize,
    pub(crate) seed: u64,
    pub(crate) slices: usize,
    pub(crate) max_samples: usize,
    pub(crate) timing_repeats: usize,
    /// Synthesis statistics over this many example widths squared.
    pub(crate) synth_examples: u32,
    /// Side in pixels of the window of full queries timed per synthesis method.
    pub(crate) synth_window: u32,
    pub(crate) probe_gpu: bool,
}

impl SweepConfig {
    /// The sweep of `btf chart --quick`: seconds in a test build.
    pub(crate) fn quick(material: Material) -> Self {
        Self {
            mode: "quick",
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
            probe_gpu: true,
        }
    }

    /// The default sweep of `btf chart`: minutes on 2 cores.
    pub(crate) fn full(material: Material) -> Self {
        Self {
            mode: "full",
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
}

/// One representation of the sweep.
#[derive(Clone, Debug)]
enum ReprSpec {
    Neural { id: &'static str, label: &'static str, config: NeuralConfig },
    Pca { id: &'static str, k: usize },
}

fn repr_specs() -> Vec<ReprSpec> {
    let tp = NeuralConfig::triple_plane();
    let with = |f: &dyn Fn(&mut NeuralConfig)| {
        let mut c = tp.clone();
        f(&mut c);
        c
    };
    let n = |id, label, config| ReprSpec::Neural { id, label, config };
    vec![
        n("tp", "Triple Plane 8u, 32x3, dir 32", tp.clone()),
        n("tp-u4", "Triple Plane 4u", with(&|c| c.u_channels = 4)),
        n("tp-u16", "Triple Plane 16u", with(&|c| c.u_channels = 16)),
        n("tp-h16", "Triple Plane 16x3 hidden", with(&|c| c.hidden = vec![16, 16, 16])),
        n("tp-h64", "Triple Plane 64x3 hidden", with(&|c| c.hidden = vec![64, 64, 64])),
        n("tp-d16", "Triple Plane dir 16", with(&|c| c.dir_resolution = 16)),
        n("tp-d64", "Triple Plane dir 64", with(&|c| c.dir_resolution = 64)),
        n("tp-par", "Triple Plane + parallax offset", with(&|c| c.parallax = true)),
        n("neumip", "NeuMIP-like 8u, 32x3", NeuralConfig::neumip()),
        ReprSpec::Pca { id: "pca-3", k: 1 },
        ReprSpec::Pca { id: "pca-9", k: 3 },
        ReprSpec::Pca { id: "pca-15", k: 5 },
        ReprSpec::Pca { id: "pca-24", k: 8 },
    ]
}

/// The hardware GPU for timings, or why there is none.
fn hardware_gpu(probe: bool) -> (Option<btf_gpu::Gpu>, Value) {
    if !probe {
        return (None, json!({ "hardware": false, "adapter": null, "reason": "not probed (--no-gpu)" }));
    }
    match btf_gpu::Gpu::new(btf_gpu::AdapterChoice::HighPerformance) {
        Ok(g) if g.is_software() => {
            let reason = format!(
                "only a software adapter ({}): its timings are CPU time of a driver, not GPU figures",
                g.describe()
            );
            (None, json!({ "hardware": false, "adapter": g.describe(), "reason": reason }))
        }
        Ok(g) if !g.has_timestamps() => {
            let reason = format!("{} has no timestamp queries", g.describe());
            (None, json!({ "hardware": false, "adapter": g.describe(), "reason": reason }))
        }
        Ok(g) => {
            let d = g.describe();
            (Some(g), json!({ "hardware": true, "adapter": d, "reason": null }))
        }
        Err(e) => (None, json!({ "hardware": false, "adapter": null, "reason": format!("no adapter: {e}") })),
    }
}

/// 1920 x 1080 GPU queries: device ms (fastest of 3 after a warm-up) and wall ms.
fn gpu_time(eval: &btf_gpu::Evaluator, queries: &[Query]) -> Result<(f64, f64)> {
    eval.eval_timed(queries)?;
    let (mut device, mut wall) = (f64::MAX, f64::MAX);
    for _ in 0..3 {
        let t = Instant::now();
        let r = eval.eval_timed(queries)?;
        wall = wall.min(t.elapsed().as_secs_f64());
        device = device.min(r.gpu_seconds.ok_or_else(|| anyhow!("the adapter returned no timestamps"))?);
    }
    Ok((device * 1e3, wall * 1e3))
}

const GPU_QUERIES: usize = 1920 * 1080;

/// (device ms, wall ms, why absent) of one GPU path of a point.
type GpuCost = (Option<f64>, Option<f64>, Option<String>);

/// Times `eval` on `queries`, or says why it could not.
fn timed(eval: Result<btf_gpu::Evaluator, btf_gpu::GpuError>, queries: &[Query]) -> GpuCost {
    match eval.map_err(anyhow::Error::from).and_then(|e| gpu_time(&e, queries)) {
        Ok((d, w)) => (Some(d), Some(w), None),
        Err(e) => (None, None, Some(format!("GPU evaluation failed: {e:#}"))),
    }
}

/// The evaluator options of the GPU's f16 fast path (planes stored and fetched as binary16).
fn f16_options() -> btf_gpu::EvalOptions {
    btf_gpu::EvalOptions::with_precision(btf_gpu::PlanePrecision::F16)
}

fn stats_json(s: &SynthStatistics) -> Value {
    serde_json::to_value(s).expect("invariant: statistics serialize")
}

/// Runs the sweep `cfg`, reporting on `pb`: chart.json's content, without `charts` and
/// `png_error` (which [`write_outputs`] adds).
pub(crate) fn sweep(cfg: &SweepConfig, pb: &ProgressBar) -> Result<Value> {
    let specs = repr_specs();
    let n_steps = 1 + specs.len() as u64 + SynthMethod::ALL.len() as u64;
    pb.set_length(n_steps);
    pb.set_position(0);
    pb.set_message(format!("{} {}x{}", cfg.material.name(), cfg.size, cfg.size));
    let dirs = DirectionSet::ubo2003();
    let procedural = ProceduralBtf::new(cfg.material, cfg.size, dirs.clone(), dirs.clone(), cfg.seed)?;
    let data: BtfSamples = generate(&procedural, Precision::F16, &btf_core::no_progress)?;
    let src: &dyn SampleSource = &data;
    let n_pairs = src.views().len() * src.lights().len();
    let train =
        TrainConfig { steps: cfg.steps, batch: cfg.batch, seed: cfg.seed, validate_every: 0, ..TrainConfig::default() };
    let (_, heldout) = heldout_split(n_pairs, train.holdout_fraction, train.seed);
    let eval_opts = EvalOptions {
        slices: cfg.slices,
        max_samples: cfg.max_samples,
        tonemap: Tonemap { exposure: 1.0 },
        timing_repeats: cfg.timing_repeats,
    };
    pb.inc(1);
    let (gpu, gpu_json) = hardware_gpu(cfg.probe_gpu);
    let gpu_absent = gpu_json["reason"].as_str().map(str::to_string);
    // The GPU's 1920x1080 queries: texels and held-out pairs drawn with a fixed seed.
    let gpu_queries: Vec<Query> = if gpu.is_some() {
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
    let mean = btf_core::samples::mean_rgb(src);
    let mut points = Vec::new();
    let mut baseline: Option<NeuralModel> = None;
    for spec in &specs {
        let t0 = Instant::now();
        let (id, family, label, params, model) = match spec {
            ReprSpec::Neural { id, label, config } => {
                pb.set_message(format!("train {id}"));
                let model = NeuralModel::new(config.clone(), src.width(), src.height(), mean, cfg.seed)?;
                let mut trainer = Trainer::new(src, model, train.clone(), None)?;
                if trainer.heldout_pairs() != heldout.as_slice() {
                    bail!("invariant: the trainer's held-out pairs differ from the sweep's");
                }
                let progress = &mut |s: &btf_core::model::train::TrainStatus| {
                    pb.set_message(format!("train {id} {}/{}", s.step, s.total_steps))
                };
                trainer.run(progress, &mut |_| Ok(()))?;
                let m = trainer.model;
                if *id == "tp" {
                    baseline = Some(m.clone());
                }
                (*id, m.config.repr.name(), label.to_string(), serde_json::to_value(&m.config)?, AnyModel::Neural(m))
            }
            ReprSpec::Pca { id, k } => {
                pb.set_message(format!("fit {id}"));
                let m = PcaModel::fit_excluding(src, *k, cfg.seed, &heldout)?;
                let label = format!("PCA-{} ({k} per channel)", 3 * k);
                (*id, Repr::Pca.name(), label, json!({ "k_per_channel": k }), AnyModel::Pca(m))
            }
        };
        let train_s = t0.elapsed().as_secs_f64();
        pb.set_message(format!("eval {id}"));
        let acc = evaluate(model.as_model(), src, &heldout, &eval_opts)?;
        let (f32_path, f16_path) = match (&gpu, &model) {
            (Some(g), AnyModel::Neural(m)) => (
                timed(btf_gpu::Evaluator::new(g, m), &gpu_queries),
                timed(btf_gpu::Evaluator::with_options(g, m, None, f16_options()), &gpu_queries),
            ),
            (Some(g), AnyModel::Pca(m)) => (
                timed(btf_gpu::Evaluator::with_pca(g, m), &gpu_queries),
                (None, None, Some("PCA-K has no f16 path".to_string())),
            ),
            (None, _) => ((None, None, gpu_absent.clone()), (None, None, gpu_absent.clone())),
        };
        let ((gpu_ms, gpu_wall, absent), (f16_ms, _, f16_absent)) = (f32_path, f16_path);
        points.push(json!({
            "id": id,
            "kind": "representation",
            "family": family,
            "label": label,
            "path": "f32",
            "params": params,
            "accuracy": {
                "psnr_db": acc.psnr_db, "l1": acc.l1, "dssim": acc.dssim, "flip": acc.flip,
                "heldout_pairs": acc.heldout_pairs, "samples": acc.samples, "slices": acc.slices,
            },
            "accuracy_absent": null,
            "synthesis": null,
            "cost": {
                "cpu_ns_per_query": acc.cpu_ns_per_query,
                "cpu_threads": acc.cpu_threads,
                "cpu_queries_timed": acc.samples,
                "model_bytes": acc.model_bytes,
                "precomputed_bytes": 0,
                "train_s": train_s,
                "gpu_ms_1080p": gpu_ms,
                "gpu_wall_ms_1080p": gpu_wall,
                "gpu_absent": absent,
                "gpu_ms_1080p_f16": f16_ms,
                "gpu_f16_absent": f16_absent,
            },
        }));
        pb.inc(1);
    }
    let model = baseline.ok_or_else(|| anyhow!("invariant: the sweep trains the baseline Triple Plane"))?;
    // Synthesis: every method on the baseline's f_U. The rendered slice is lit from the side
    // (view at the normal, light 50 deg from azimuth 30, nearest dome directions) and compared
    // with the model's own rendering of the example at the same pair, so the statistics measure
    // what synthesis changes, not the model's error (W1 to the reference is given beside it).
    let pv = src.views().nearest(btf_core::Direction::from_spherical_deg(0.0, 0.0)?);
    let pl = src.lights().nearest(btf_core::Direction::from_spherical_deg(50.0, 30.0)?);
    let (view, light) = (src.views().directions()[pv], src.lights().directions()[pl]);
    let (reference, own) = btf_core::evaluate::slice_pair(&model, src, pv, pl)?;
    let (reference, own) = (btf_core::synth::plane_from_image(&reference)?, btf_core::synth::plane_from_image(&own)?);
    let at = DVec2::new(-7.0, 21.0);
    for method in SynthMethod::ALL {
        pb.set_message(format!("synthesis {method}"));
        let synth = Synthesizer::new(model.plane_u.clone(), SynthOptions::new(method))?;
        let plane = synthesis_statistics(&synth, at, cfg.synth_examples)?;
        // The rendered slice: the same window through the model, against the model's example slice.
        let side = src.width().max(src.height()) * cfg.synth_examples;
        let win = Window::new(PlanePoint::from_f64(at), cfg.synth_examples as f32, side, side)?;
        let rgb = crate::cmd_synth::render(&model, &synth, &win, view, light)?;
        let rgb = btf_core::synth::plane_from_image(&rgb)?;
        let rendered = plane_statistics(&rgb, &own, cfg.synth_examples);
        let w1_ref = btf_core::synth::stats::channel_wasserstein1(&rgb, &reference);
        let w1_ref = w1_ref.iter().sum::<f64>() / w1_ref.len() as f64;
        // CPU cost: full queries of a minified window (4 example widths across), the same pair.
        let win = Window::new(PlanePoint::from_f64(at), 4.0, cfg.synth_window, cfg.synth_window)?;
        let queries: Vec<Query> = (0..win.width * win.height)
            .map(|i| Query {
                pos: win.position(i % win.width, i / win.width),
                view,
                light,
                footprint: win.pixel_size(),
            })
            .collect();
        let mut out = vec![Vec3::ZERO; queries.len()];
        let mut secs = f64::MAX;
        for _ in 0..cfg.timing_repeats {
            let t = Instant::now();
            model.eval_batch_with(&synth, &queries, &mut out);
            secs = secs.min(t.elapsed().as_secs_f64());
        }
        let ((gpu_ms, gpu_wall, absent), (f16_ms, _, f16_absent)) = match &gpu {
            Some(g) => {
                let win = Window::new(PlanePoint::from_f64(at), 4.0, 1920, 1080)?;
                let qs: Vec<Query> = (0..GPU_QUERIES as u32)
                    .map(|i| Query { pos: win.position(i % 1920, i / 1920), view, light, footprint: win.pixel_size() })
                    .collect();
                (
                    timed(btf_gpu::Evaluator::with_synthesis(g, &model, &synth), &qs),
                    timed(btf_gpu::Evaluator::with_options(g, &model, Some(&synth), f16_options()), &qs),
                )
            }
            None => ((None, None, gpu_absent.clone()), (None, None, gpu_absent.clone())),
        };
        points.push(json!({
            "id": format!("synth-{method}"),
            "kind": "synthesis",
            "family": "synthesis",
            "label": format!("{method} on Triple Plane f_U"),
            "path": "f32",
            "params": { "method": method.name(), "describe": synth.describe() },
            "accuracy": null,
            "accuracy_absent": "synthesized positions have no reference: judged by statistics against the example",
            "synthesis": {
                "method": method.name(),
                "plane": stats_json(&plane),
                "rendered": stats_json(&rendered),
                "rendered_pair": { "view": pv, "light": pl },
                "rendered_w1_vs_reference": w1_ref,
            },
            "cost": {
                "cpu_ns_per_query": secs * 1e9 / queries.len() as f64,
                "cpu_threads": rayon::current_num_threads(),
                "cpu_queries_timed": queries.len(),
                "model_bytes": model.stored_bytes(),
                "precomputed_bytes": synth.precomputed_bytes(),
                "train_s": null,
                "gpu_ms_1080p": gpu_ms,
                "gpu_wall_ms_1080p": gpu_wall,
                "gpu_absent": absent,
                "gpu_ms_1080p_f16": f16_ms,
                "gpu_f16_absent": f16_absent,
            },
        }));
        pb.inc(1);
    }
    let pareto = pareto_of(&points);
    let json = json!({
        "schema": "btf-chart/1",
        "mode": cfg.mode,
        "machine": {
            "cpu": crate::cmd_bench::cpu_name(),
            "threads": rayon::current_num_threads(),
            "kernel": format!("{:?}", btf_core::model::mlp::Kernel::detect()),
        },
        "data": {
            "material": cfg.material.name(), "size": cfg.size, "dirs": "ubo81",
            "views": src.views().len(), "lights": src.lights().len(), "precision": "f16",
            "seed": cfg.seed, "heldout_pairs": heldout.len(),
        },
        "training": { "steps": cfg.steps, "batch": cfg.batch },
        "evaluation": {
            "slices": cfg.slices, "max_samples": cfg.max_samples, "timing_repeats": cfg.timing_repeats,
            "psnr_peak": 1.0, "flip_exposure": 1.0,
            "synthesis_examples": cfg.synth_examples, "synthesis_window": cfg.synth_window,
        },
        "gpu": gpu_json,
        "notes": [
            "Every point is the exact f32 path. The CPU has no f16 path; the GPU's f16 fast path (planes stored as binary16, btf_gpu::PlanePrecision::F16) is timed as gpu_ms_1080p_f16 on a hardware adapter only, and is not a separate point. Hardware texture filtering (btf_gpu::FetchPath::Hardware, tiled plane only) is not a point: see btf bench --gpu and tests/tests/gpu_hw_filter.rs.",
            "Synthesis points have no PSNR: synthesized positions have no reference. They are judged by W1 to the example (in example standard deviations) and autocorrelation at the example's period.",
            "CPU timings share the machine with whatever else runs on it; the thread count is recorded per point.",
        ],
        "points": points,
        "pareto": pareto,
    });
    Ok(json)
}

/// Pareto fronts of the points (ids), as in chart.json's `pareto`.
pub(crate) fn pareto_of(points: &[Value]) -> Value {
    let front = |kind: &str, x: &dyn Fn(&Value) -> Option<f64>, y: &dyn Fn(&Value) -> Option<f64>| -> Vec<String> {
        let sel: Vec<&Value> = points.iter().filter(|p| p["kind"] == kind).collect();
        let xy: Vec<(f64, f64)> = sel.iter().map(|p| (x(p).unwrap_or(f64::NAN), y(p).unwrap_or(f64::NAN))).collect();
        pareto_front(&xy).into_iter().map(|i| sel[i]["id"].as_str().unwrap_or("?").to_string()).collect()
    };
    json!({
        "psnr_vs_ns": front("representation", &|p| p["cost"]["cpu_ns_per_query"].as_f64(), &|p| p["accuracy"]["psnr_db"].as_f64()),
        "psnr_vs_bytes": front("representation", &|p| p["cost"]["model_bytes"].as_f64(), &|p| p["accuracy"]["psnr_db"].as_f64()),
        "synthesis_repetition_vs_ns": front(
            "synthesis",
            &|p| p["cost"]["cpu_ns_per_query"].as_f64(),
            &|p| p["synthesis"]["plane"]["autocorrelation_at_period"].as_f64().map(|v| -v)
        ),
    })
}

pub(crate) fn run(a: ChartArgs) -> Result<()> {
    if let Some(path) = &a.redraw {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let json: Value = serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
        if json["schema"] != "btf-chart/1" {
            bail!("{}: not a btf-chart/1 file (schema {})", path.display(), json["schema"]);
        }
        let written = write_outputs(json, &a.output)?;
        for p in &written.files {
            println!("{}", p.display());
        }
        if let Some(e) = written.png_error {
            bail!("the charts could not be drawn: {e}");
        }
        return Ok(());
    }
    let material = Material::by_name(&a.material)?;
    let mut cfg = if a.quick { SweepConfig::quick(material) } else { SweepConfig::full(material) };
    if let Some(s) = a.size {
        if !(11..=256).contains(&s) {
            bail!("--size must be 11..=256 texels (DSSIM needs 11), got {s}");
        }
        cfg.size = s;
    }
    if let Some(s) = a.steps {
        if s == 0 {
            bail!("--steps must be at least 1");
        }
        cfg.steps = s;
    }
    cfg.probe_gpu = !a.no_gpu;
    let t0 = Instant::now();
    eprintln!(
        "[cpu] chart sweep ({}): {} {}x{} on the UBO2003 dome, {} steps x {} samples per neural model, {} threads",
        cfg.mode,
        material.name(),
        cfg.size,
        cfg.size,
        cfg.steps,
        cfg.batch,
        rayon::current_num_threads()
    );
    let pb = progress::bar(0, "chart");
    let r = sweep(&cfg, &pb);
    pb.finish_and_clear();
    let written = write_outputs(r?, &a.output)?;
    for p in &written.files {
        println!("{}", p.display());
    }
    eprintln!("chart sweep done in {:.1} s", t0.elapsed().as_secs_f64());
    if let Some(e) = written.png_error {
        bail!("chart.json is written, the SVG and PNG charts are not: {e}");
    }
    Ok(())
}

/// What [`write_outputs`] wrote.
pub(crate) struct Written {
    /// chart.json, then every chart file.
    pub(crate) files: Vec<PathBuf>,
    /// The final chart.json content.
    pub(crate) json: Value,
    /// Why the charts could not be drawn (no font), if so.
    pub(crate) png_error: Option<String>,
}

/// Draws the charts of `json` into `dir` and writes chart.json (with `charts` and `png_error`).
pub(crate) fn write_outputs(mut json: Value, dir: &Path) -> Result<Written> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut files = Vec::new();
    let mut charts = serde_json::Map::new();
    let png_error = match font_once().as_ref() {
        Ok(_) => {
            for spec in specs(&json) {
                let (svg, png) = draw(&spec, dir)?;
                charts.insert(spec.name.to_string(), json!({ "svg": file_name(&svg), "png": file_name(&png) }));
                files.push(svg);
                files.push(png);
            }
            None
        }
        Err(e) => Some(e.clone()),
    };
    json["charts"] = Value::Object(charts);
    json["png_error"] = json!(png_error);
    let path = dir.join("chart.json");
    btf_core::fs::write_bytes_atomic(&path, format!("{}\n", serde_json::to_string_pretty(&json)?).as_bytes())?;
    files.insert(0, path);
    Ok(Written { files, json, png_error })
}

fn file_name(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// The registered font, once per process.
pub(crate) fn font_once() -> &'static Result<PathBuf, String> {
    static FONT: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    FONT.get_or_init(register_system_font)
}

/// Where Linux distributions put DejaVu Sans (Debian and Ubuntu: `fonts-dejavu-core`).
const FONT_CANDIDATES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Reads `BTF_FONT` or the first DejaVu Sans found and registers it as plotters' "sans-serif".
fn register_system_font() -> Result<PathBuf, String> {
    let env = std::env::var_os("BTF_FONT").map(PathBuf::from);
    let candidates: Vec<PathBuf> = match &env {
        Some(p) => vec![p.clone()],
        None => FONT_CANDIDATES.iter().map(PathBuf::from).collect(),
    };
    let Some((path, bytes)) = candidates.iter().find_map(|p| std::fs::read(p).ok().map(|b| (p.clone(), b))) else {
        return Err(match env {
            Some(p) => format!("BTF_FONT={} cannot be read", p.display()),
            None => format!(
                "no TrueType font for the chart text: install Debian's fonts-dejavu-core (looked in {}) or set BTF_FONT=/path/to/font.ttf",
                FONT_CANDIDATES.join(", ")
            ),
        });
    };
    // plotters keeps fonts for the life of the process: one file, read once.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, bytes)
        .map_err(|_| format!("{} is not a TrueType/OpenType font", path.display()))?;
    Ok(path)
}

/// One chart: series of labelled points on a log x axis, and its Pareto front.
/// A series: legend label, colour, points (x, y, point label).
type Series = (String, plotters::style::RGBColor, Vec<(f64, f64, String)>);

struct ChartSpec {
    name: &'static str,
    title: String,
    x_desc: &'static str,
    y_desc: &'static str,
    series: Vec<Series>,
    front: Vec<(f64, f64)>,
    /// Where the legend goes (away from where the points usually are).
    legend: plotters::chart::SeriesLabelPosition,
}

const FAMILY_COLOURS: [(&str, &str, plotters::style::RGBColor); 3] = [
    ("triple-plane", "Triple Plane", plotters::style::RGBColor(31, 119, 180)),
    ("neumip", "NeuMIP-like", plotters::style::RGBColor(255, 127, 14)),
    ("pca", "PCA-K", plotters::style::RGBColor(44, 160, 44)),
];

const METHOD_COLOURS: [plotters::style::RGBColor; 5] = [
    plotters::style::RGBColor(127, 127, 127),
    plotters::style::RGBColor(140, 86, 75),
    plotters::style::RGBColor(214, 39, 40),
    plotters::style::RGBColor(148, 103, 189),
    plotters::style::RGBColor(23, 190, 207),
];

/// The charts of a chart.json value.
fn specs(json: &Value) -> Vec<ChartSpec> {
    let points = json["points"].as_array().cloned().unwrap_or_default();
    let data = &json["data"];
    let what = format!(
        "{} {}x{}, {} held-out pairs, {} threads",
        data["material"].as_str().unwrap_or("?"),
        data["size"],
        data["size"],
        data["heldout_pairs"],
        json["machine"]["threads"]
    );
    let by_id = |id: &str| points.iter().find(|p| p["id"] == id);
    let repr_chart = |name, title: &str, x_desc, x: &dyn Fn(&Value) -> Option<f64>, key: &str| {
        let y = |p: &Value| p["accuracy"]["psnr_db"].as_f64();
        let series = FAMILY_COLOURS
            .iter()
            .map(|(family, label, colour)| {
                let pts = points
                    .iter()
                    .filter(|p| p["kind"] == "representation" && p["family"] == *family)
                    .filter_map(|p| Some((x(p)?, y(p)?, p["id"].as_str().unwrap_or("?").to_string())))
                    .collect();
                (label.to_string(), *colour, pts)
            })
            .collect();
        let front = json["pareto"][key]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|id| by_id(id.as_str()?).and_then(|p| Some((x(p)?, y(p)?))))
            .collect();
        ChartSpec {
            name,
            title: format!("{title} ({what})"),
            x_desc,
            y_desc: "held-out PSNR, dB",
            series,
            front,
            legend: plotters::chart::SeriesLabelPosition::LowerRight,
        }
    };
    let ns = |p: &Value| p["cost"]["cpu_ns_per_query"].as_f64();
    let bytes = |p: &Value| p["cost"]["model_bytes"].as_f64();
    let rho = |p: &Value| p["synthesis"]["plane"]["autocorrelation_at_period"].as_f64();
    let synth_series = points
        .iter()
        .filter(|p| p["kind"] == "synthesis")
        .enumerate()
        .filter_map(|(i, p)| {
            let m = p["synthesis"]["method"].as_str().unwrap_or("?");
            let w1 = p["synthesis"]["plane"]["w1_std"].as_f64().unwrap_or(f64::NAN);
            let label = format!("{m} (f_U W1 {w1:.2} std)");
            Some((label, METHOD_COLOURS[i % METHOD_COLOURS.len()], vec![(ns(p)?, rho(p)?, m.to_string())]))
        })
        .collect();
    let synth_front = json["pareto"]["synthesis_repetition_vs_ns"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|id| by_id(id.as_str()?).and_then(|p| Some((ns(p)?, rho(p)?))))
        .collect();
    vec![
        repr_chart(CHART_NAMES[0], "Accuracy vs CPU cost", "CPU ns per query (log scale)", &ns, "psnr_vs_ns"),
        repr_chart(CHART_NAMES[1], "Accuracy vs storage", "model bytes (log scale)", &bytes, "psnr_vs_bytes"),
        ChartSpec {
            name: CHART_NAMES[2],
            title: format!("Synthesis: repetition vs CPU cost ({what})"),
            x_desc: "CPU ns per full BTF query (log scale)",
            y_desc: "f_U autocorrelation at the example period (1 = repeats)",
            series: synth_series,
            front: synth_front,
            legend: plotters::chart::SeriesLabelPosition::UpperRight,
        },
    ]
}

/// The charts, in the order they are drawn (file stems).
pub(crate) const CHART_NAMES: [&str; 3] = ["psnr-vs-ns", "psnr-vs-bytes", "synthesis-repetition-vs-ns"];

/// Chart size in pixels (SVG user units and PNG pixels).
const CHART_SIZE: (u32, u32) = (960, 640);

/// Draws `spec` as DIR/NAME.svg and DIR/NAME.png (atomically).
fn draw(spec: &ChartSpec, dir: &Path) -> Result<(PathBuf, PathBuf)> {
    use plotters::prelude::*;
    let svg_path = dir.join(format!("{}.svg", spec.name));
    let png_path = dir.join(format!("{}.png", spec.name));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, CHART_SIZE).into_drawing_area();
        draw_on(&root, spec).map_err(|e| anyhow!("drawing {}: {e}", svg_path.display()))?;
        root.present().map_err(|e| anyhow!("drawing {}: {e}", svg_path.display()))?;
    }
    btf_core::fs::write_bytes_atomic(&svg_path, svg.as_bytes())?;
    let (w, h) = CHART_SIZE;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, CHART_SIZE).into_drawing_area();
        draw_on(&root, spec).map_err(|e| anyhow!("drawing {}: {e}", png_path.display()))?;
        root.present().map_err(|e| anyhow!("drawing {}: {e}", png_path.display()))?;
    }
    btf_core::fs::write_atomic(&png_path, |f| {
        let enc = image::codecs::png::PngEncoder::new(f);
        image::ImageEncoder::write_image(enc, &rgb, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })?;
    Ok((svg_path, png_path))
}

/// The x range of a log axis around `xs`: from a power of ten (plotters places log ticks from
/// the first power of ten inside the range on, so a range starting mid-decade would have no
/// label before it) to 1, 2 or 5 times a power of ten.
fn log_range(xs: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) =
        xs.filter(|x| x.is_finite() && *x > 0.0).fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    if lo > hi {
        return 1.0..10.0;
    }
    let (lo, hi) = (lo / 1.2, hi * 1.2);
    let e = hi.log10().floor();
    let end = [1.0, 2.0, 5.0, 10.0].map(|m| m * 10f64.powf(e)).into_iter().find(|v| *v >= hi);
    10f64.powf(lo.log10().floor())..end.unwrap_or(hi)
}

/// Tick labels of a log axis: 1, 2 and 5 times a power of ten (others blank), with k / M.
fn log_label(x: &f64) -> String {
    let e = x.log10().floor();
    let m = x / 10f64.powf(e);
    if ![1.0, 2.0, 5.0].iter().any(|k| (m - k).abs() < 1e-6) {
        return String::new();
    }
    match *x {
        x if x >= 1e6 => format!("{}M", x / 1e6),
        x if x >= 1e4 => format!("{}k", x / 1e3),
        x if x >= 1.0 => format!("{x:.0}"),
        x => format!("{x}"),
    }
}

/// A linear range around `ys` with 8 % margin (at least 0.5 units).
fn lin_range(ys: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = ys.filter(|y| y.is_finite()).fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
    if lo > hi {
        return 0.0..1.0;
    }
    let m = ((hi - lo) * 0.08).max(0.5 * if hi.abs() > 2.0 { 1.0 } else { 0.02 });
    lo - m..hi + m
}

fn draw_on<DB: plotters::prelude::DrawingBackend>(
    root: &plotters::drawing::DrawingArea<DB, plotters::coord::Shift>,
    spec: &ChartSpec,
) -> Result<(), plotters::drawing::DrawingAreaErrorKind<DB::ErrorType>> {
    use plotters::prelude::*;
    root.fill(&WHITE)?;
    let all = || spec.series.iter().flat_map(|s| s.2.iter());
    let xr = log_range(all().map(|p| p.0));
    let yr = lin_range(all().map(|p| p.1));
    let mut chart = ChartBuilder::on(root)
        .caption(&spec.title, ("sans-serif", 20))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(xr.log_scale(), yr)?;
    chart
        .configure_mesh()
        .x_desc(spec.x_desc)
        .y_desc(spec.y_desc)
        .x_labels(40)
        .x_label_formatter(&log_label)
        .x_max_light_lines(0)
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()?;
    if spec.front.len() > 1 {
        chart
            .draw_series(DashedLineSeries::new(spec.front.iter().copied(), 8, 5, BLACK.stroke_width(2)))?
            .label("Pareto front")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    }
    let ring = chart.draw_series(spec.front.iter().map(|&p| Circle::new(p, 9, BLACK.stroke_width(2))))?;
    if spec.front.len() <= 1 {
        ring.label("Pareto front").legend(|(x, y)| Circle::new((x + 10, y), 6, BLACK.stroke_width(2)));
    }
    for (label, colour, pts) in &spec.series {
        if pts.is_empty() {
            continue;
        }
        let c = *colour;
        chart
            .draw_series(pts.iter().map(|(x, y, _)| Circle::new((*x, *y), POINT_RADIUS_PX, c.filled())))?
            .label(label.as_str())
            .legend(move |(x, y)| Circle::new((x + 10, y), POINT_RADIUS_PX, c.filled()));
    }
    // Point labels, placed so that they overlap neither each other nor the points.
    let font: TextStyle = ("sans-serif", 13).into_font().into();
    let named: Vec<(f64, f64, &String)> =
        spec.series.iter().flat_map(|s| s.2.iter()).map(|(x, y, n)| (*x, *y, n)).collect();
    let at: Vec<(i32, i32)> = named.iter().map(|(x, y, _)| chart.backend_coord(&(*x, *y))).collect();
    let sizes: Vec<(i32, i32)> = named
        .iter()
        .map(|(_, _, n)| root.estimate_text_size(n, &font).map(|(w, h)| (w as i32, h as i32)).unwrap_or((0, 0)))
        .collect();
    let offsets = place_labels(&at, &sizes);
    chart.draw_series(
        named
            .iter()
            .zip(offsets)
            .map(|((x, y, n), off)| EmptyElement::at((*x, *y)) + Text::new(n.to_string(), off, font.clone())),
    )?;
    chart
        .configure_series_labels()
        .position(spec.legend.clone())
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Radius of a chart point, pixels.
const POINT_RADIUS_PX: i32 = 5;

/// Label offsets (from the point to the label's top-left corner, pixels): for each point in turn
/// the first of a ring of candidate positions whose box misses every point and every label
/// placed before it; the first candidate when none does. `at` are the points' pixel positions,
/// `sizes` the labels' (width, height).
fn place_labels(at: &[(i32, i32)], sizes: &[(i32, i32)]) -> Vec<(i32, i32)> {
    type Rect = (i32, i32, i32, i32); // x0, y0, x1, y1
    let overlaps = |a: Rect, b: Rect| a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3;
    let r = POINT_RADIUS_PX + 1;
    let dots: Vec<Rect> = at.iter().map(|&(x, y)| (x - r, y - r, x + r, y + r)).collect();
    let mut placed: Vec<Rect> = Vec::with_capacity(at.len());
    at.iter()
        .zip(sizes)
        .map(|(&(x, y), &(w, h))| {
            let gap = POINT_RADIUS_PX + 2;
            let candidates = [
                (gap, -h - 2),
                (gap, 2),
                (-gap - w, -h - 2),
                (-gap - w, 2),
                (gap, -h / 2),
                (-gap - w, -h / 2),
                (-w / 2, -h - gap),
                (-w / 2, gap),
                (gap, -2 * h - 4),
                (gap, h + 4),
                (-gap - w, -2 * h - 4),
                (-gap - w, h + 4),
            ];
            let rect = |(dx, dy): (i32, i32)| (x + dx, y + dy, x + dx + w, y + dy + h);
            let free = |c: &(i32, i32)| {
                let b = rect(*c);
                !placed.iter().chain(&dots).any(|&o| overlaps(b, o))
            };
            let choice = candidates.iter().copied().find(free).unwrap_or(candidates[0]);
            placed.push(rect(choice));
            choice
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn crowded_labels_do_not_overlap() {
        // Four points a few pixels apart (as PCA-3/9/15/24 sit on the CPU-cost chart), labels
        // 40 x 13 pixels: every label box must miss the others and every point.
        let at = [(100, 100), (104, 96), (108, 104), (160, 100)];
        let sizes = [(40, 13); 4];
        let off = super::place_labels(&at, &sizes);
        let rects: Vec<_> =
            at.iter().zip(&off).map(|(&(x, y), &(dx, dy))| (x + dx, y + dy, x + dx + 40, y + dy + 13)).collect();
        for (i, a) in rects.iter().enumerate() {
            for b in &rects[i + 1..] {
                assert!(!(a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3), "labels {a:?} and {b:?} overlap");
            }
            for &(x, y) in &at {
                let r = super::POINT_RADIUS_PX;
                assert!(
                    !(a.0 < x + r && x - r < a.2 && a.1 < y + r && y - r < a.3),
                    "label {a:?} covers the point at ({x}, {y})"
                );
            }
        }
    }

    use super::*;

    #[test]
    fn log_axes_start_and_end_on_labelled_ticks() {
        assert_eq!(log_range([92.0, 5250.0].into_iter()), 10.0..10000.0);
        assert_eq!(log_range([150.0, 700.0].into_iter()), 100.0..1000.0);
        assert_eq!(log_range([15116.0, 722412.0].into_iter()), 10000.0..1e6);
        assert_eq!(log_range([f64::NAN, -1.0].into_iter()), 1.0..10.0);
        assert_eq!(log_label(&200.0), "200");
        assert_eq!(log_label(&300.0), "");
        assert_eq!(log_label(&50000.0), "50k");
        assert_eq!(log_label(&2e6), "2M");
    }
}
