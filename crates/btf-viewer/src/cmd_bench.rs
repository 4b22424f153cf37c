//! `btf bench`: measured speed of the CPU paths, each with what it computes (and, for the
//! representation, the accuracy the speed buys, via `btf eval`).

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
    /// Repetitions of each measurement (the best is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Also time the GPU evaluator (1920x1080 queries) on the high-performance adapter, with
    /// device timestamps and its maximum difference from the CPU reference.
    #[arg(long)]
    gpu: bool,
    /// With --gpu: use the software adapter (lavapipe) instead; its timings are labelled as such
    /// and are never GPU performance.
    #[arg(long)]
    software: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn cpu_name() -> String {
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
    let model = NeuralModel::new(NeuralConfig::triple_plane(), size, size, Vec3::splat(0.2), 1)?;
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
    let gpu = if a.gpu { Some(gpu_bench(&model, &queries, &out, a.repeat, a.software)?) } else { None };
    let r = json!({
        "gpu": gpu,
        "machine": { "cpu": cpu_name(), "threads": threads, "kernel": format!("{kernel:?}") },
        "inference": {
            "what": "Triple Plane 8+8+8 -> 32 -> 32 -> 32 -> 3, full query (Rusinkiewicz, 3 plane fetches, MLP)",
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
        if let Some(g) = &r["gpu"].as_object() {
            eprintln!(
                "[{}] {}: {} queries in {:.3} ms (device timestamps: {}), max |GPU - CPU| {:.2e}",
                if g["software"].as_bool() == Some(true) { "software adapter, not GPU performance" } else { "gpu" },
                g["adapter"].as_str().unwrap_or("?"),
                g["queries"],
                g["wall_ms"].as_f64().unwrap_or(f64::NAN),
                g["device_ms"].as_f64().map_or("none".to_string(), |v| format!("{v:.3} ms")),
                g["max_abs_diff_vs_cpu"].as_f64().unwrap_or(f64::NAN)
            );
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

/// Times the GPU evaluator on `queries` (best of `repeat`), and compares with the CPU results.
fn gpu_bench(
    model: &NeuralModel,
    queries: &[Query],
    cpu: &[Vec3],
    repeat: usize,
    software: bool,
) -> Result<serde_json::Value> {
    let choice = if software { btf_gpu::AdapterChoice::Software } else { btf_gpu::AdapterChoice::HighPerformance };
    let gpu = btf_gpu::Gpu::new(choice)?;
    let eval = btf_gpu::Evaluator::new(&gpu, model)?;
    let _ = eval.eval_timed(queries)?; // warm-up: pipeline creation, first upload
    let (mut wall, mut device) = (f64::MAX, None::<f64>);
    let mut rgb = Vec::new();
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        let r = eval.eval_timed(queries)?;
        wall = wall.min(t.elapsed().as_secs_f64());
        if let Some(s) = r.gpu_seconds {
            device = Some(device.map_or(s, |d: f64| d.min(s)));
        }
        rgb = r.rgb;
    }
    let diff = rgb.iter().zip(cpu).map(|(g, c)| (*g - *c).abs().max_element()).fold(0.0f32, f32::max);
    Ok(json!({
        "adapter": gpu.describe(),
        "software": gpu.is_software(),
        "what": "Triple Plane full query, tiled positional plane, exact f32 fetches (compute)",
        "queries": queries.len(),
        "wall_ms": wall * 1e3,
        "device_ms": device.map(|d| d * 1e3),
        "queries_per_s_device": device.map(|d| queries.len() as f64 / d),
        "max_abs_diff_vs_cpu": diff,
    }))
}
