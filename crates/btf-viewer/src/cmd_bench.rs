//! `btf bench`: measured speed of the CPU paths, each with what it computes (and, for the
//! representation, the accuracy the speed buys, via `btf eval`), and with `--gpu` the GPU
//! evaluator and renderer.
//!
//! # `--gpu`: what is timed
//!
//! A frame's worth of queries (`--size`, default 1920x1080 = 2,073,600) laid out as an image of
//! the plane: pixel (x, y) looks at plane position ((x + 0.5) / H, (y + 0.5) / H) x 8 example
//! widths with a one-pixel footprint (8 / H), the view tilting from 20 to 49 degrees down the
//! frame and turning +-8.6 degrees across it, one fixed light: neighbouring queries are
//! neighbours on the plane, as in a rendered frame. The model is the default Triple Plane shape
//! (8 + 8 + 8 -> 32 -> 32 -> 32 -> 3, a 64 x 64 positional plane), randomly initialised (seed 1)
//! and untrained: the shaders' cost depends on the shape, not on the weights. PCA-15 (K = 5) is
//! likewise random, on the UBO2003 dome (81 x 81 directions: each query searches both sets).
//!
//! - `eval` rows: [`btf_gpu::Evaluator::eval_timed`] for every positional source (the tiled
//!   plane and each synthesis method: tiling, linear, histogram, hex, quilt), exact f32 and the
//!   f16 fast path ([`btf_gpu::PlanePrecision::F16`]), the hardware-filtered fast path of the
//!   tiled plane ([`btf_gpu::FetchPath::Hardware`], f32 and f16 planes: textures sampled
//!   through a linear sampler, `texture_format` says which), and PCA. One warm-up call, then
//!   `--repeat` timed calls: median and min. `ms` is the sum of the compute passes by device
//!   timestamps (the batch runs in dispatches of at most 2^18 queries); `wall_ms` adds the
//!   upload of the queries (48 bytes each), the readback and the host's conversions.
//! - `render` rows: [`btf_gpu::Renderer::render`] of the plane scene (the 2 x 2 plane seen from
//!   55 degrees of elevation and 1.1 units away, filling 99 % of a 16:9 frame; 4 example widths
//!   per plane side) at the same size, per method and precision:
//!   `ms` is the three passes (G-buffer, shading, tonemap) by device timestamps
//!   ([`btf_gpu::Frame::gpu_seconds`]), `wall_ms` adds submission and the readback of the HDR
//!   and 8-bit images.
//!
//! Without timestamp queries on the adapter, `timing` is `"wall_clock"` and `ms` is the wall
//! time. On a software adapter (`software: true`, Mesa lavapipe) every figure is CPU time of a
//! driver, never GPU performance; the output says so.
//!
//! # JSON schema of `gpu` (`btf bench --gpu --json`; `null` without `--gpu`)
//!
//! ```text
//! {
//!   "schema": "btf.bench.gpu/1",
//!   "adapter": "NAME (BACKEND, TYPE)", "adapter_name": "NAME", "device_type": "DiscreteGpu" | "Cpu" | ...,
//!   "software": bool,                      // true: not GPU performance
//!   "note": string,                        // what the figures are (software / wall-clock caveats)
//!   "timing": "device_timestamps" | "wall_clock",
//!   "width": W, "height": H, "queries": W*H, "repeats": N,
//!   "model": string,                       // the model and that it is untrained
//!   "max_abs_diff_vs_cpu": f32,            // tiled f32 path vs the CPU reference, same queries
//!   "eval": [ { "method": "tiled" | "tiling" | "linear" | "histogram" | "hex" | "quilt" | "pca",
//!               "precision": "f32" | "f16",
//!               "fetch": "exact" | "hardware",              // hardware: method "tiled" only
//!               "texture_format": "Rgba32Float" | "Rgba16Float" | null,  // hardware rows only
//!               "ms_median": f64, "ms_min": f64,            // by `timing`
//!               "wall_ms_median": f64, "wall_ms_min": f64,
//!               "ms_per_1920x1080_median": f64, "ms_per_1920x1080_min": f64,  // scaled by 2073600 / (W*H)
//!               "dispatches": usize,
//!               "max_abs_diff_vs_f32": f32 | null } ],      // f16 and hardware rows: vs the same
//!                                                           // method's exact f32 row
//!   "render": [ { "method": ..., "precision": ..., "scene": "plane",
//!                 "ms_median", "ms_min", "wall_ms_median", "wall_ms_min",
//!                 "ms_per_1920x1080_median", "ms_per_1920x1080_min",
//!                 "covered_fraction": f64 } ],              // pixels with non-zero radiance
//!   "render_error": string | null,          // why the renderer could not run on this device
//!   "target": { "what": string, "ms_per_1920x1080": f64 | null, "met": bool | null }
//!                                           // null on a software adapter or without timestamps
//! }
//! ```

use std::time::Instant;

use anyhow::Result;
use btf_core::Direction;
use btf_core::model::neural::{NeuralConfig, NeuralModel};
use btf_core::model::train::{TrainConfig, Trainer};
use btf_core::model::{BtfModel, Query};
use btf_core::position::PlanePoint;
use btf_core::rng::Rng;
use clap::Args;
use glam::{Vec2, Vec3};
use serde_json::json;

/// Arguments of `btf bench`.
#[derive(Args)]
pub(crate) struct BenchArgs {
    /// Queries per inference batch (default: one 1920x1080 frame).
    #[arg(long, default_value_t = 1920 * 1080)]
    queries: usize,
    /// Samples per training step.
    #[arg(long, default_value_t = 1 << 16)]
    batch: usize,
    /// Repetitions of each measurement (CPU: the best is reported; --gpu: after one warm-up,
    /// median and min).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Also time the GPU evaluator (every synthesis method, f32 and f16, PCA) and the renderer
    /// (plane scene) on the high-performance adapter: device timestamps of --size queries and
    /// frames, with the adapter's name (see the module docs for the JSON schema).
    #[arg(long)]
    gpu: bool,
    /// With --gpu: queries per evaluator batch and renderer frame size, WxH.
    #[arg(long, default_value = "1920x1080", value_parser = parse_size)]
    size: (u32, u32),
    /// With --gpu: use the software adapter (lavapipe) instead; its timings are labelled as such
    /// and are never GPU performance.
    #[arg(long)]
    software: bool,
    /// Bench the model with the parallax offset (`btf train --parallax`): a second positional
    /// fetch per query, and its gradient in training.
    #[arg(long)]
    parallax: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// The CPU's name as /proc/cpuinfo gives it (also in `btf chart` and the demo's report).
pub(crate) fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

pub(crate) fn run(a: BenchArgs) -> Result<()> {
    let threads = rayon::current_num_threads();
    let kernel = btf_core::model::mlp::Kernel::detect();
    let size = 64;
    let config = NeuralConfig { parallax: a.parallax, ..NeuralConfig::triple_plane() };
    let model = NeuralModel::new(config, size, size, Vec3::splat(0.2), 1)?;
    let with = if a.parallax { " with the parallax offset (2 positional fetches)" } else { "" };
    let macs = model.mlp.macs() as f64;
    let mut rng = Rng::new(5);
    let queries: Vec<Query> = (0..a.queries)
        .map(|_| {
            let v =
                Direction::from_spherical(rng.f32() * 1.3, rng.f32() * std::f32::consts::TAU).expect("valid angles");
            let l =
                Direction::from_spherical(rng.f32() * 1.3, rng.f32() * std::f32::consts::TAU).expect("valid angles");
            Query::new(PlanePoint::from_uv(Vec2::new(rng.f32(), rng.f32())), v, l)
        })
        .collect();
    let mut out = vec![Vec3::ZERO; queries.len()];
    let mut best_inf = f64::MAX;
    for _ in 0..a.repeat.max(1) {
        let t = Instant::now();
        model.eval_batch(&queries, &mut out);
        best_inf = best_inf.min(t.elapsed().as_secs_f64());
    }
    let qps = a.queries as f64 / best_inf;

    let src = btf_core::generate::ProceduralBtf::new(
        btf_core::generate::Material::Leather,
        size,
        btf_core::DirectionSet::ubo2003(),
        btf_core::DirectionSet::ubo2003(),
        1,
    )?;
    let dense = btf_core::generate::generate(&src, btf_core::Precision::F16, &btf_core::no_progress)?;
    let cfg =
        TrainConfig { steps: 1 << 30, batch: a.batch, blur_start: 0.0, validate_every: 0, ..TrainConfig::default() };
    let mut trainer = Trainer::new(&dense, model.clone(), cfg, None)?;
    trainer.train_step()?; // warm-up
    let mut best_train = f64::MAX;
    for _ in 0..a.repeat.max(1) {
        let t = Instant::now();
        trainer.train_step()?;
        best_train = best_train.min(t.elapsed().as_secs_f64());
    }
    let sps = a.batch as f64 / best_train;
    let gpu = if a.gpu { Some(gpu_bench(&model, a.size, a.repeat, a.software)?) } else { None };
    let r = json!({
        "gpu": gpu,
        "machine": { "cpu": cpu_name(), "threads": threads, "kernel": format!("{kernel:?}") },
        "inference": {
            "what": format!("Triple Plane 8+8+8 -> 32 -> 32 -> 32 -> 3{with}, full query (Rusinkiewicz, plane fetches, MLP)"),
            "parallax": a.parallax,
            "queries": a.queries,
            "seconds": best_inf,
            "queries_per_s": qps,
            "mlp_gflops": qps * macs * 2.0 / 1e9,
        },
        "training": {
            "what": "one Adam step: sample, forward, L1, backward, plane scatter, update (no blur)",
            "batch": a.batch,
            "seconds_per_step": best_train,
            "samples_per_s": sps,
            "mlp_gflops_fwd_bwd": sps * macs * 2.0 * 3.0 / 1e9,
        },
    });
    if a.json {
        crate::print_stdout(&format!("{}\n", serde_json::to_string_pretty(&r)?))
    } else {
        if let Some(g) = r["gpu"].as_object() {
            print_gpu(g);
        }
        crate::print_stdout(&format!(
            "[cpu] {} ({} threads, kernel {:?})\n  inference: {:.2} M queries/s ({} queries in {:.3} s; MLP {:.1} GFLOP/s)\n  training:  {:.2} M samples/s (batch {} in {:.3} s; MLP fwd+bwd {:.1} GFLOP/s)\n",
            cpu_name(),
            threads,
            kernel,
            qps / 1e6,
            a.queries,
            best_inf,
            qps * macs * 2.0 / 1e9,
            sps / 1e6,
            a.batch,
            best_train,
            sps * macs * 6.0 / 1e9
        ))
    }
}

/// `WxH`, both in 1..=16384.
fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let bad = || format!("'{s}': expected WxH, e.g. 1920x1080 (each 1 to 16384)");
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    let (w, h): (u32, u32) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if !(1..=16384).contains(&w) || !(1..=16384).contains(&h) {
        return Err(bad());
    }
    Ok((w, h))
}

/// Queries of one 1920x1080 frame: what `ms_per_1920x1080` scales to.
const FRAME_QUERIES: f64 = 1920.0 * 1080.0;

/// Example widths across the height of the frame-like batch.
const BENCH_UV_SCALE: f32 = 8.0;

/// The frame-like batch of the module docs: pixel (x, y) of a `w` x `h` image.
fn frame_queries(w: u32, h: u32) -> Result<Vec<Query>> {
    let light = Direction::from_spherical(0.8, 2.0)?;
    let mut out = Vec::with_capacity(w as usize * h as usize);
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = ((x as f32 + 0.5) / w as f32, (y as f32 + 0.5) / h as f32);
            let view = Direction::from_spherical(0.35 + 0.5 * fy, 0.3 * (fx - 0.5))?;
            let uv = Vec2::new(x as f32 + 0.5, y as f32 + 0.5) / h as f32 * BENCH_UV_SCALE;
            let mut q = Query::new(PlanePoint::new(uv.floor().as_ivec2(), uv - uv.floor()), view, light);
            q.footprint = BENCH_UV_SCALE / h as f32;
            out.push(q);
        }
    }
    Ok(out)
}

/// Median and min of `v` (not empty).
fn median_min(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0])
}

/// One row's timings: device (or wall, without timestamps) and wall seconds per repeat.
struct Times {
    device: Vec<f64>,
    wall: Vec<f64>,
}

impl Times {
    fn json(mut self, queries: usize) -> serde_json::Value {
        let scale = FRAME_QUERIES / queries as f64;
        let (dm, dn) = median_min(&mut self.device);
        let (wm, wn) = median_min(&mut self.wall);
        json!({
            "ms_median": dm * 1e3,
            "ms_min": dn * 1e3,
            "wall_ms_median": wm * 1e3,
            "wall_ms_min": wn * 1e3,
            "ms_per_1920x1080_median": dm * 1e3 * scale,
            "ms_per_1920x1080_min": dn * 1e3 * scale,
        })
    }
}

/// Merges the fields of `b` into the object `a`.
fn merged(mut a: serde_json::Value, b: serde_json::Value) -> serde_json::Value {
    if let (Some(a), serde_json::Value::Object(b)) = (a.as_object_mut(), b) {
        a.extend(b);
    }
    a
}

/// A random PCA-15 (K = 5) on the UBO2003 dome with a 64 x 64 coefficient plane: the shape of
/// the accuracy table's PCA baseline (timing does not depend on the values).
fn random_pca(size: u32, rng: &mut Rng) -> Result<btf_core::model::pca::PcaModel> {
    let k = 5;
    let dome = btf_core::DirectionSet::ubo2003();
    let pairs = dome.len() * dome.len();
    let mut r = || rng.f32() - 0.5;
    let coeffs = btf_core::model::plane::FeaturePlane::from_data(
        size,
        size,
        3 * k,
        (0..size as usize * size as usize * 3 * k).map(|_| r()).collect(),
    )?;
    Ok(btf_core::model::pca::PcaModel {
        k,
        coeffs,
        mean: (0..pairs).map(|_| [r(), r(), r()]).collect(),
        basis: (0..pairs * 3 * k).map(|_| r()).collect(),
        fitted: vec![true; pairs],
        views: dome.clone(),
        lights: dome,
    })
}

/// Times the GPU evaluator and renderer (see the module docs).
fn gpu_bench(model: &NeuralModel, (w, h): (u32, u32), repeat: usize, software: bool) -> Result<serde_json::Value> {
    use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer};
    use btf_gpu::{EvalOptions, Evaluator, FetchPath, PlanePrecision};
    let choice = if software { btf_gpu::AdapterChoice::Software } else { btf_gpu::AdapterChoice::HighPerformance };
    let gpu = btf_gpu::Gpu::new(choice)?;
    let timestamps = gpu.has_timestamps();
    let repeat = repeat.max(1);
    let queries = frame_queries(w, h)?;
    let n = queries.len();
    let methods: Vec<(&str, Option<Synthesizer>)> = std::iter::once(Ok(("tiled", None)))
        .chain(
            SynthMethod::ALL
                .into_iter()
                .map(|m| Synthesizer::new(model.plane_u.clone(), SynthOptions::new(m)).map(|s| (m.name(), Some(s)))),
        )
        .collect::<std::result::Result<_, _>>()?;
    let precisions = [PlanePrecision::F32, PlanePrecision::F16];
    let seconds = |device: Option<f64>, wall: f64| if timestamps { device.unwrap_or(wall) } else { wall };

    let time_eval = |e: &Evaluator| -> Result<(Times, Vec<Vec3>, usize)> {
        e.eval_timed(&queries)?; // warm-up: first upload, driver caches
        let mut t = Times { device: Vec::new(), wall: Vec::new() };
        let mut last = (Vec::new(), 0);
        for _ in 0..repeat {
            let start = Instant::now();
            let r = e.eval_timed(&queries)?;
            let wall = start.elapsed().as_secs_f64();
            t.device.push(seconds(r.gpu_seconds, wall));
            t.wall.push(wall);
            last = (r.rgb, r.dispatches);
        }
        Ok((t, last.0, last.1))
    };
    let mut eval_rows = Vec::new();
    let mut max_abs_diff_vs_cpu = None;
    for (name, synth) in &methods {
        let mut exact: Option<Vec<Vec3>> = None;
        for precision in precisions {
            let e = Evaluator::with_options(&gpu, model, synth.as_ref(), EvalOptions::with_precision(precision))?;
            let (t, rgb, dispatches) = time_eval(&e)?;
            let diff_vs_f32 = exact.as_ref().map(|x| max_abs_diff(x, &rgb));
            if *name == "tiled" && precision == PlanePrecision::F32 {
                let mut cpu = vec![Vec3::ZERO; n];
                model.eval_batch(&queries, &mut cpu);
                max_abs_diff_vs_cpu = Some(max_abs_diff(&cpu, &rgb));
            }
            eval_rows.push(merged(
                json!({ "method": name, "precision": precision.name(), "fetch": FetchPath::Exact.name(),
                        "texture_format": null, "dispatches": dispatches, "max_abs_diff_vs_f32": diff_vs_f32 }),
                t.json(n),
            ));
            if precision == PlanePrecision::F32 {
                exact = Some(rgb);
            }
        }
        if synth.is_none() {
            // The hardware-filtered fast path: the tiled plane only (synthesis has none).
            for precision in precisions {
                let options = EvalOptions::new(precision, FetchPath::Hardware);
                let e = Evaluator::with_options(&gpu, model, None, options)?;
                let (t, rgb, dispatches) = time_eval(&e)?;
                let format = e.plane_texture_format().map(|f| format!("{f:?}"));
                eval_rows.push(merged(
                    json!({ "method": name, "precision": precision.name(), "fetch": FetchPath::Hardware.name(),
                            "texture_format": format, "dispatches": dispatches,
                            "max_abs_diff_vs_f32": exact.as_ref().map(|x| max_abs_diff(x, &rgb)) }),
                    t.json(n),
                ));
            }
        }
    }
    let pca = random_pca(model.plane_u.width(), &mut Rng::new(11))?;
    let (t, _, dispatches) = time_eval(&Evaluator::with_pca(&gpu, &pca)?)?;
    eval_rows.push(merged(
        json!({ "method": "pca", "precision": "f32", "fetch": "exact", "texture_format": null,
                "dispatches": dispatches, "max_abs_diff_vs_f32": null }),
        t.json(n),
    ));

    let (render_rows, render_error) = match render_bench(&gpu, model, &methods, (w, h), repeat, timestamps) {
        Ok(rows) => (rows, None),
        Err(e) => (Vec::new(), Some(format!("{e:#}"))),
    };
    let histogram = eval_rows
        .iter()
        .find(|r| r["method"] == "histogram" && r["precision"] == "f32" && r["fetch"] == "exact")
        .and_then(|r| r["ms_per_1920x1080_median"].as_f64());
    let judged = !gpu.is_software() && timestamps;
    let mut note = String::new();
    if gpu.is_software() {
        note.push_str(
            "SOFTWARE ADAPTER: every figure is CPU time of a Vulkan driver on this machine's cores, never GPU \
             performance. ",
        );
    }
    note.push_str(if timestamps {
        "ms: device timestamps around the compute passes (eval) or the three render passes; wall_ms adds uploads \
         and readbacks."
    } else {
        "This adapter has no timestamp queries: ms is WALL-CLOCK time (uploads and readbacks included)."
    });
    if (w, h) != (1920, 1080) {
        note.push_str(&format!(" Measured at {w}x{h}; ms_per_1920x1080 is scaled linearly."));
    }
    Ok(json!({
        "schema": "btf.bench.gpu/1",
        "adapter": gpu.describe(),
        "adapter_name": gpu.info.name,
        "device_type": format!("{:?}", gpu.info.device_type),
        "software": gpu.is_software(),
        "note": note,
        "timing": if timestamps { "device_timestamps" } else { "wall_clock" },
        "width": w,
        "height": h,
        "queries": n,
        "repeats": repeat,
        "model": format!(
            "Triple Plane 8+8+8 -> 32 -> 32 -> 32 -> 3{}, 64x64 positional plane, randomly initialised (seed 1), \
             untrained (timing depends on the shape, not the weights); PCA-15 random on the UBO2003 dome",
            if model.config.parallax { " with the parallax offset" } else { "" }
        ),
        "max_abs_diff_vs_cpu": max_abs_diff_vs_cpu,
        "eval": eval_rows,
        "render": render_rows,
        "render_error": render_error,
        "target": {
            "what": "1920x1080 queries with histogram-preserving blending in at most 0.5 ms on an H100-class GPU \
                     (eval, f32, median by device timestamps)",
            "ms_per_1920x1080": if judged { histogram } else { None },
            "met": if judged { histogram.map(|ms| ms <= 0.5) } else { None },
        },
    }))
}

/// Renders the plane scene once per method and precision, `repeat` timed frames each after a
/// warm-up frame.
fn render_bench(
    gpu: &btf_gpu::Gpu,
    model: &NeuralModel,
    methods: &[(&str, Option<btf_core::synth::Synthesizer>)],
    (w, h): (u32, u32),
    repeat: usize,
    timestamps: bool,
) -> Result<Vec<serde_json::Value>> {
    use btf_core::render::{Camera, Light, RenderSettings};
    use btf_gpu::{EvalOptions, PlanePrecision, Renderer};
    let settings = RenderSettings {
        width: w,
        height: h,
        camera: Camera::orbit(Vec3::ZERO, 1.1, 30.0, 55.0, 40.0),
        light: Light::from_angles_deg(30.0, 50.0, Vec3::ONE),
        uv_scale: 4.0,
        exposure: 1.0,
    };
    let mut renderer = Renderer::new(gpu, model)?;
    let mut rows = Vec::new();
    for (name, synth) in methods {
        for precision in [PlanePrecision::F32, PlanePrecision::F16] {
            renderer.set_source(synth.as_ref(), EvalOptions::with_precision(precision))?;
            let frame = renderer.render(&settings)?; // warm-up: targets, driver caches
            let covered = frame.hdr.pixels().iter().filter(|p| p.max_element() > 0.0).count();
            let mut t = Times { device: Vec::new(), wall: Vec::new() };
            for _ in 0..repeat {
                let start = Instant::now();
                let f = renderer.render(&settings)?;
                let wall = start.elapsed().as_secs_f64();
                t.device.push(if timestamps { f.gpu_seconds.unwrap_or(wall) } else { wall });
                t.wall.push(wall);
            }
            rows.push(merged(
                json!({ "method": name, "precision": precision.name(), "scene": "plane",
                        "covered_fraction": covered as f64 / (w as f64 * h as f64) }),
                t.json(w as usize * h as usize),
            ));
        }
    }
    Ok(rows)
}

fn max_abs_diff(a: &[Vec3], b: &[Vec3]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (*x - *y).abs().max_element()).fold(0.0, f32::max)
}

/// The human-readable report of `gpu` (stderr, before the CPU's lines on stdout).
fn print_gpu(g: &serde_json::Map<String, serde_json::Value>) {
    let software = g["software"].as_bool() == Some(true);
    let label = if software { "[software adapter: NOT GPU performance]" } else { "[gpu]" };
    eprintln!(
        "{label} {} ({} timing), {}x{} = {} queries, {} repeats",
        g["adapter"].as_str().unwrap_or("?"),
        g["timing"].as_str().unwrap_or("?"),
        g["width"],
        g["height"],
        g["queries"],
        g["repeats"]
    );
    eprintln!("  {}", g["note"].as_str().unwrap_or(""));
    eprintln!("  max |GPU - CPU| (tiled, f32): {:.2e}", g["max_abs_diff_vs_cpu"].as_f64().unwrap_or(f64::NAN));
    let f = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    for (kind, rows) in [("eval", &g["eval"]), ("render", &g["render"])] {
        for r in rows.as_array().into_iter().flatten() {
            let extra = r["max_abs_diff_vs_f32"].as_f64().map_or(String::new(), |d| format!(", vs f32 {d:.1e}"));
            let fetch = match r["texture_format"].as_str() {
                Some(format) => format!(" hw {format}"),
                None => String::new(),
            };
            eprintln!(
                "  {kind:6} {:10} {}{fetch}: {:9.3} ms median, {:9.3} min; per 1920x1080 {:9.3} ms median (wall {:.3} ms){extra}",
                r["method"].as_str().unwrap_or("?"),
                r["precision"].as_str().unwrap_or("?"),
                f(r, "ms_median"),
                f(r, "ms_min"),
                f(r, "ms_per_1920x1080_median"),
                f(r, "wall_ms_median"),
            );
        }
    }
    if let Some(e) = g["render_error"].as_str() {
        eprintln!("  renderer: {e}");
    }
    let t = &g["target"];
    match t["met"].as_bool() {
        Some(met) => eprintln!(
            "  target ({}): {:.3} ms, {}",
            t["what"].as_str().unwrap_or(""),
            f(t, "ms_per_1920x1080"),
            if met { "met" } else { "NOT met" }
        ),
        None => eprintln!("  target: not judged (software adapter or no timestamps)"),
    }
}
