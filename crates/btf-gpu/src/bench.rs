//! `btf bench --gpu`: the evaluator and the renderer timed on one adapter, into btf-core's
//! [`GpuBench`] schema (what is timed: `btf_core::bench`'s module docs).
//!
//! - `eval` rows: [`Evaluator::eval_timed`] for every positional source (the tiled plane and
//!   each synthesis method), exact f32 and the f16 fast path ([`PlanePrecision::F16`]), the
//!   hardware-filtered fast path of the tiled plane ([`FetchPath::Hardware`], f32 and f16
//!   planes), the int8 MLP (`MlpArith::Int8`, f32 planes) and, where the device has
//!   `SHADER_F16`, the f16 MLP (`MlpArith::F16`) of every source, and PCA. The MLP's
//!   parameters in uniform memory (the default where they fit, [`crate::MlpMemory::Auto`]),
//!   and for the tiled plane and histogram blending also in a storage buffer
//!   ([`crate::MlpMemory::Storage`]: the two memories side by side). One warm-up call, then `repeat` timed calls: median and min. `ms` is the
//!   sum of the compute passes by device timestamps; `wall_ms` adds the upload of the queries,
//!   the readback and the host's conversions.
//! - `render` rows: [`Renderer::render`] of the plane scene (the 2 x 2 plane seen from 55
//!   degrees of elevation and 1.1 units away, filling 99 % of a 16:9 frame; 4 example widths
//!   per plane side) at the same size, per method and precision, deferred (`ms`: the three passes
//!   by device timestamps) and, for the tiled plane and histogram blending, forward (`ms`: the
//!   forward pass and the tonemap); `wall_ms` adds submission and the readback.
//!
//! Without timestamp queries `timing` is wall clock. On a software adapter every figure is CPU
//! time of a driver, never GPU performance; the report says so and judges no target.

use std::time::Instant;

use btf_core::bench::{BenchTarget, EvalRow, GpuBench, RenderRow, RowTimes, Timing, frame_queries, random_pca};
use btf_core::demo::max_abs_diff;
use btf_core::model::BtfModel;
use btf_core::model::neural::NeuralModel;
use btf_core::render::{Camera, Light, RenderSettings};
use btf_core::synth::{StructureGrid, SynthMethod, SynthOptions, Synthesizer};
use glam::Vec3;

use crate::{
    AdapterChoice, EvalOptions, Evaluator, FetchPath, Gpu, GpuError, MlpMemory, MlpParams, PlanePrecision, RenderPath,
    Renderer,
};
use btf_core::model::mlp::MlpArith;

/// The schema of [`GpuBench`].
pub const GPU_BENCH_SCHEMA: &str = "btf.bench.gpu/1";

/// The target `btf bench --gpu` judges: 1920 x 1080 queries with histogram-preserving blending.
pub const TARGET_MS_1080P: f64 = 0.5;

/// Device (or wall, without timestamps) and wall seconds of one row's repeats.
struct Times {
    device: Vec<f64>,
    wall: Vec<f64>,
}

impl Times {
    fn row(mut self, queries: usize) -> RowTimes {
        RowTimes::from_seconds(&mut self.device, &mut self.wall, queries)
    }
}

/// Times the evaluator and renderer on `choice`'s adapter at `w` x `h` queries per batch.
pub fn run(
    model: &NeuralModel,
    (w, h): (u32, u32),
    repeat: usize,
    choice: AdapterChoice,
) -> Result<GpuBench, GpuError> {
    let gpu = Gpu::new(choice)?;
    let timestamps = gpu.has_timestamps();
    let repeat = repeat.max(1);
    let queries = frame_queries(w, h)?;
    let n = queries.len();
    let methods: Vec<(&str, Option<Synthesizer>)> = std::iter::once(Ok(("tiled", None)))
        .chain(
            SynthMethod::ALL
                .into_iter()
                .map(|m| Synthesizer::new(model.plane_u().clone(), SynthOptions::new(m)).map(|s| (m.name(), Some(s)))),
        )
        // The structure method's other grid (the default is the dual square grid).
        .chain(std::iter::once({
            let mut o = SynthOptions::new(SynthMethod::Structure);
            o.structure.grid = StructureGrid::Triangle;
            Synthesizer::new(model.plane_u().clone(), o).map(|s| ("structure-triangle", Some(s)))
        }))
        .collect::<Result<_, _>>()?;
    let precisions = [PlanePrecision::F32, PlanePrecision::F16];
    let seconds = |device: Option<f64>, wall: f64| if timestamps { device.unwrap_or(wall) } else { wall };

    let time_eval = |e: &Evaluator| -> Result<(Times, Vec<Vec3>, usize), GpuError> {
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
    let row = |e: &Evaluator, method: &str, precision: PlanePrecision, fetch: FetchPath| EvalRow {
        method: method.into(),
        precision: precision.name().into(),
        mlp: MlpArith::F32.name().into(),
        fetch: fetch.name().into(),
        texture_format: e.plane_texture_format().map(|f| format!("{f:?}")),
        mlp_memory: e.shader_options().mlp_params.name().into(),
        times: RowTimes::from_seconds(&mut [0.0], &mut [0.0], n),
        dispatches: 0,
        max_abs_diff_vs_f32: None,
    };
    let mut eval_rows = Vec::new();
    let mut max_abs_diff_vs_cpu = None;
    for (name, synth) in &methods {
        let mut exact: Option<Vec<Vec3>> = None;
        let mut default_memory = MlpParams::Storage;
        for precision in precisions {
            let e = Evaluator::with_options(&gpu, model, synth.as_ref(), EvalOptions::with_precision(precision))?;
            default_memory = e.shader_options().mlp_params;
            let (t, rgb, dispatches) = time_eval(&e)?;
            let diff_vs_f32 = exact.as_ref().map(|x| max_abs_diff(x, &rgb));
            if *name == "tiled" && precision == PlanePrecision::F32 {
                let mut cpu = vec![Vec3::ZERO; n];
                model.eval_batch(&queries, &mut cpu);
                max_abs_diff_vs_cpu = Some(max_abs_diff(&cpu, &rgb));
            }
            eval_rows.push(EvalRow {
                times: t.row(n),
                dispatches,
                max_abs_diff_vs_f32: diff_vs_f32,
                ..row(&e, name, precision, FetchPath::Exact)
            });
            if precision == PlanePrecision::F32 {
                exact = Some(rgb);
            }
        }
        // Against the f32 row, f32 planes: the MLP's parameters in a storage buffer beside the
        // default uniform ones (tiled and histogram; not when the default is storage already),
        // the int8 MLP and, where the device has SHADER_F16, the f16 MLP (every method). The
        // default rows come first: a lookup by method, precision, MLP and fetch finds them.
        let base = EvalOptions::with_precision(PlanePrecision::F32);
        let mut variants = Vec::new();
        if matches!(*name, "tiled" | "histogram") && default_memory != MlpParams::Storage {
            variants.push(base.with_mlp_memory(MlpMemory::Storage));
        }
        variants.push(base.with_mlp(MlpArith::Int8));
        if gpu.device.features().contains(wgpu::Features::SHADER_F16) {
            variants.push(base.with_mlp(MlpArith::F16));
        }
        for opts in variants {
            let e = Evaluator::with_options(&gpu, model, synth.as_ref(), opts)?;
            let (t, rgb, dispatches) = time_eval(&e)?;
            eval_rows.push(EvalRow {
                times: t.row(n),
                dispatches,
                max_abs_diff_vs_f32: exact.as_ref().map(|x| max_abs_diff(x, &rgb)),
                mlp: opts.mlp.name().into(),
                ..row(&e, name, PlanePrecision::F32, FetchPath::Exact)
            });
        }
        if synth.is_none() {
            // The hardware-filtered fast path: the tiled plane only (synthesis has none).
            for precision in precisions {
                let e = Evaluator::with_options(&gpu, model, None, EvalOptions::new(precision, FetchPath::Hardware))?;
                let (t, rgb, dispatches) = time_eval(&e)?;
                eval_rows.push(EvalRow {
                    times: t.row(n),
                    dispatches,
                    max_abs_diff_vs_f32: exact.as_ref().map(|x| max_abs_diff(x, &rgb)),
                    ..row(&e, name, precision, FetchPath::Hardware)
                });
            }
        }
    }
    let pca = random_pca(model.plane_u().width(), 11)?;
    let e = Evaluator::with_pca(&gpu, &pca)?;
    let (t, _, dispatches) = time_eval(&e)?;
    eval_rows.push(EvalRow {
        times: t.row(n),
        dispatches,
        mlp_memory: "none".into(),
        ..row(&e, "pca", PlanePrecision::F32, FetchPath::Exact)
    });

    let (render_rows, render_error) = match render_rows(&gpu, model, &methods, (w, h), repeat, timestamps) {
        Ok(rows) => (rows, None),
        Err(e) => (Vec::new(), Some(e.to_string())),
    };
    let histogram = eval_rows
        .iter()
        .find(|r| r.method == "histogram" && r.precision == "f32" && r.mlp == "f32" && r.fetch == "exact")
        .map(|r| r.times.ms_per_1920x1080_median);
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
    Ok(GpuBench {
        schema: GPU_BENCH_SCHEMA.into(),
        adapter: gpu.describe(),
        adapter_name: gpu.info.name.clone(),
        device_type: format!("{:?}", gpu.info.device_type),
        software: gpu.is_software(),
        note,
        timing: if timestamps { Timing::DeviceTimestamps } else { Timing::WallClock },
        width: w,
        height: h,
        queries: n,
        repeats: repeat,
        model: format!(
            "Triple Plane 8+8+8 -> 32 -> 32 -> 32 -> 3{}, 64x64 positional plane, randomly initialised (seed 1), \
             untrained (timing depends on the shape, not the weights); PCA-15 random on the UBO2003 dome",
            if model.config().parallax() { " with the parallax offset" } else { "" }
        ),
        max_abs_diff_vs_cpu,
        eval: eval_rows,
        render: render_rows,
        render_error,
        target: BenchTarget {
            what: format!(
                "1920x1080 queries with histogram-preserving blending in at most {TARGET_MS_1080P} ms on an \
                 H100-class GPU (eval, f32, median by device timestamps)"
            ),
            ms_per_1920x1080: if judged { histogram } else { None },
            met: if judged { histogram.map(|ms| ms <= TARGET_MS_1080P) } else { None },
        },
    })
}

/// The plane scene rendered once per method and precision (f32 and f16 planes with the f32 MLP,
/// f32 planes with the int8 MLP) by the deferred renderer, and by the forward path for the
/// tiled plane and histogram blending (f32), `repeat` timed frames each after a warm-up frame.
fn render_rows(
    gpu: &Gpu,
    model: &NeuralModel,
    methods: &[(&str, Option<Synthesizer>)],
    (w, h): (u32, u32),
    repeat: usize,
    timestamps: bool,
) -> Result<Vec<RenderRow>, GpuError> {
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
        let variants = [
            (EvalOptions::with_precision(PlanePrecision::F32), RenderPath::Deferred),
            (EvalOptions::with_precision(PlanePrecision::F16), RenderPath::Deferred),
            (EvalOptions::with_precision(PlanePrecision::F32).with_mlp(MlpArith::Int8), RenderPath::Deferred),
            (EvalOptions::with_precision(PlanePrecision::F32), RenderPath::Forward),
        ];
        for (options, path) in variants {
            // The forward path beside the deferred one for the tiled plane and histogram
            // blending (each forward pipeline costs a shader compile; the others add nothing).
            if path == RenderPath::Forward && !matches!(*name, "tiled" | "histogram") {
                continue;
            }
            renderer.set_path(path);
            renderer.set_source(synth.as_ref(), options)?;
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
            rows.push(RenderRow {
                method: name.to_string(),
                precision: options.precision.name().into(),
                mlp: options.mlp.name().into(),
                path: path.name().into(),
                scene: "plane".into(),
                times: t.row(w as usize * h as usize),
                covered_fraction: covered as f64 / (w as f64 * h as f64),
            });
        }
        renderer.set_path(RenderPath::Deferred);
    }
    Ok(rows)
}
