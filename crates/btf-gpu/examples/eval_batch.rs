//! Evaluates a batch of queries with a Triple Plane model on the software adapter (Mesa
//! lavapipe) and compares it with the CPU reference.
//!
//! ```text
//! cargo run --release -p btf-gpu --example eval_batch [-- QUERIES]
//! ```
//!
//! The model is freshly initialised (no training needed); the queries are seeded. The same batch
//! then runs on the f16 fast path (`EvalOptions::with_precision(PlanePrecision::F16)`: feature
//! planes stored as binary16), and its largest difference from the exact path is printed. The printed
//! throughput is the software adapter's: a CPU running a Vulkan driver, never a GPU figure.
//! `tests/tests/gpu_eval.rs` runs [`run`] on a small batch.

use std::time::Instant;

use btf_core::Direction;
use btf_core::model::neural::{NeuralConfig, NeuralModel};
use btf_core::model::{BtfModel, Query};
use btf_core::position::PlanePoint;
use btf_core::rng::Rng;
use btf_gpu::{AdapterChoice, EvalOptions, Evaluator, Gpu, PlanePrecision};
use glam::{IVec2, Vec2, Vec3};

/// What [`run`] measured.
pub(crate) struct Report {
    /// The adapter, as [`Gpu::describe`] gives it.
    pub(crate) adapter: String,
    /// Queries evaluated.
    pub(crate) queries: usize,
    /// Largest |GPU - CPU| over every RGB value.
    pub(crate) max_abs_diff: f32,
    /// Queries per second of `Evaluator::eval` (upload, dispatch, readback), wall clock.
    pub(crate) queries_per_second: f64,
    /// Seconds of the compute passes by the device's timestamps, when it has them.
    pub(crate) gpu_seconds: Option<f64>,
    /// Largest |f16 path - exact path| over every RGB value.
    pub(crate) max_abs_diff_f16: f32,
}

/// Evaluates `n` seeded queries on the software adapter and on the CPU.
pub(crate) fn run(n: usize) -> Result<Report, Box<dyn std::error::Error>> {
    let gpu = Gpu::new(AdapterChoice::Software)?;
    // The paper's shape: 8 + 8 + 8 -> 32 -> 32 -> 32 -> 3, a 64 x 64 positional plane.
    let model = NeuralModel::new(NeuralConfig::triple_plane(), 64, 64, Vec3::splat(0.3), 1)?;
    let evaluator = Evaluator::new(&gpu, &model)?;

    let mut rng = Rng::new(7);
    let mut queries = Vec::with_capacity(n);
    for _ in 0..n {
        // Anywhere on the infinite plane (cells up to 2^20 example widths away).
        let cell = IVec2::new(rng.below(1 << 21) as i32 - (1 << 20), rng.below(1 << 21) as i32 - (1 << 20));
        let pos = PlanePoint::new(cell, Vec2::new(rng.f32(), rng.f32()));
        let view = Direction::from_spherical(rng.f32() * 1.5, rng.f32() * std::f32::consts::TAU)?;
        let light = Direction::from_spherical(rng.f32() * 1.5, rng.f32() * std::f32::consts::TAU)?;
        queries.push(Query::new(pos, view, light));
    }

    // Warm up (pipeline caches, first mapping), then time one batch.
    evaluator.eval(&queries[..n.min(1024)])?;
    let start = Instant::now();
    let timed = evaluator.eval_timed(&queries)?;
    let seconds = start.elapsed().as_secs_f64();

    let mut cpu = vec![Vec3::ZERO; n];
    model.eval_batch(&queries, &mut cpu);
    let max_abs_diff = cpu.iter().zip(&timed.rgb).map(|(c, g)| (*c - *g).abs().max_element()).fold(0.0, f32::max);

    // The f16 fast path: same model and queries, planes stored as binary16.
    let f16 = Evaluator::with_options(&gpu, &model, None, EvalOptions::with_precision(PlanePrecision::F16))?;
    let fast = f16.eval(&queries)?;
    let max_abs_diff_f16 = fast.iter().zip(&timed.rgb).map(|(f, e)| (*f - *e).abs().max_element()).fold(0.0, f32::max);
    Ok(Report {
        adapter: gpu.describe(),
        queries: n,
        max_abs_diff,
        queries_per_second: n as f64 / seconds,
        gpu_seconds: timed.gpu_seconds,
        max_abs_diff_f16,
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n = match std::env::args().nth(1) {
        Some(a) => a.parse()?,
        None => 1 << 18,
    };
    let r = run(n)?;
    println!("adapter: {} (software: timings are not GPU performance)", r.adapter);
    println!("{} queries, max |GPU - CPU| = {:.2e}", r.queries, r.max_abs_diff);
    println!("f16 planes: max |f16 - f32| = {:.2e}", r.max_abs_diff_f16);
    println!("eval: {:.3} M queries/s wall clock (upload + dispatch + readback)", r.queries_per_second * 1e-6);
    if let Some(s) = r.gpu_seconds {
        println!("compute passes by device timestamps: {:.1} ms", s * 1e3);
    }
    Ok(())
}
