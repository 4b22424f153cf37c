//! The GPU evaluator on the software adapter: the crate's example, batches larger than one
//! dispatch, and errors instead of panics. Parity stage by stage is in `parity.rs`.

use std::time::Instant;

use btf_core::Direction;
use btf_core::model::mlp::{Layer, Mlp};
use btf_core::model::neural::{NeuralConfig, NeuralModel};
use btf_core::model::{Query, Repr};
use btf_core::position::PlanePoint;
use btf_core::rng::Rng;
use btf_gpu::{Evaluator, GpuError};
use btf_tests::parity::{Tolerance, compare_rgb};
use glam::{IVec2, Vec2, Vec3};

#[path = "../../../crates/btf-gpu/examples/eval_batch.rs"]
#[allow(dead_code, reason = "the example's main is not called here; run() is")]
mod eval_batch;

/// The example compares against the CPU's batched (SIMD, FMA) path: rounding only, through
/// the concentric map's atan2 (see `parity.rs`, QUERY_TOLERANCE and the coordinate allowance)
/// on the example's small-noise planes (features ~0.1, so the allowance is ~50x smaller).
const EXAMPLE_TOLERANCE: f32 = 1e-4;

/// NeuMIP-like full queries: no transcendental function, so the GPU matches the CPU's scalar
/// path to rounding (measured: bit-identical on lavapipe); see MLP_TOLERANCE in `parity.rs`.
const NEUMIP_TOLERANCE: Tolerance = Tolerance { abs: 2e-5, rel: 1e-5 };

#[test]
fn crate_example_runs_on_the_software_adapter() {
    if btf_tests::software_gpu().is_none() {
        return;
    }
    let r = eval_batch::run(4096).expect("the example runs");
    println!("example: {} queries on {}, max |GPU - CPU| {:.2e}", r.queries, r.adapter, r.max_abs_diff);
    assert!(r.max_abs_diff < EXAMPLE_TOLERANCE, "{} (tolerance {EXAMPLE_TOLERANCE})", r.max_abs_diff);
}

fn queries(n: usize, seed: u64) -> Vec<Query> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|i| {
            let cell = IVec2::new(i as i32, -(i as i32) * 3);
            let pos = PlanePoint::new(cell, Vec2::new(rng.f32(), rng.f32()));
            let v = Direction::from_spherical(rng.f32() * std::f32::consts::FRAC_PI_2, rng.f32() * 6.3).unwrap();
            let l = Direction::from_spherical(rng.f32() * std::f32::consts::FRAC_PI_2, rng.f32() * 6.3).unwrap();
            Query::new(pos, v, l)
        })
        .collect()
}

/// More queries than one dispatch holds: chunk boundaries, every query in order. Prints the
/// software adapter's throughput (never a GPU figure; no assertion on speed).
#[test]
fn batches_larger_than_a_dispatch() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let m = NeuralModel::new(NeuralConfig::neumip(), 40, 40, Vec3::splat(0.3), 3).unwrap();
    let e = Evaluator::new(&gpu, &m).unwrap();
    let n = e.chunk_len() + 1000;
    let qs = queries(n, 1);
    e.eval(&qs[..64]).unwrap();
    let start = Instant::now();
    let t = e.eval_timed(&qs).unwrap();
    let wall = start.elapsed().as_secs_f64();
    assert_eq!((t.rgb.len(), t.dispatches), (n, 2));
    println!(
        "software adapter {} (not GPU performance): {n} NeuMIP-like queries in {:.3} s = {:.2} M queries/s wall clock; \
         device timestamps {}",
        gpu.describe(),
        wall,
        n as f64 / wall * 1e-6,
        t.gpu_seconds.map_or("unavailable".to_string(), |s| format!("{:.3} s", s))
    );
    // Both ends of both chunks against the CPU's scalar twin.
    let c = e.chunk_len();
    let picks: Vec<usize> = (0..500).chain(c - 500..c + 500).chain(n - 500..n).collect();
    let cpu: Vec<Vec3> = picks.iter().map(|&i| m.eval_one(&qs[i])).collect();
    let gpu_rgb: Vec<Vec3> = picks.iter().map(|&i| t.rgb[i]).collect();
    compare_rgb("chunked_neumip", &cpu, &gpu_rgb).assert_within(NEUMIP_TOLERANCE, &[]);
    assert!(e.eval(&[]).unwrap().is_empty());
}

#[test]
fn triple_plane_timing_on_the_software_adapter() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let m = NeuralModel::new(NeuralConfig::triple_plane(), 400, 400, Vec3::splat(0.3), 3).unwrap();
    let e = Evaluator::new(&gpu, &m).unwrap();
    let qs = queries(1 << 17, 2);
    e.eval(&qs[..64]).unwrap();
    let start = Instant::now();
    let t = e.eval_timed(&qs).unwrap();
    let wall = start.elapsed().as_secs_f64();
    println!(
        "software adapter {} (not GPU performance): {} Triple Plane queries (400 x 400 x 8 plane, 24-32-32-32-3) in {:.3} s \
         = {:.2} M queries/s wall clock; device timestamps {}",
        gpu.describe(),
        qs.len(),
        wall,
        qs.len() as f64 / wall * 1e-6,
        t.gpu_seconds.map_or("unavailable".to_string(), |s| format!("{:.3} s", s))
    );
}

#[test]
fn bad_models_and_lost_devices_are_errors() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    // Inconsistent models cannot be built at all: the constructors check what packing relied on.
    assert!(NeuralConfig::neumip().to_builder().repr(Repr::Pca).build().is_err(), "a PCA config");
    assert!(Layer::new(4, 2, vec![0.0; 8], vec![0.0]).is_err(), "a bias one short");
    let l = |i, o| Layer::new(i, o, vec![0.1; i * o], vec![0.0; o]).unwrap();
    assert!(
        Mlp::from_layers(vec![l(4, 3), l(2, 3)], btf_core::model::mlp::Output::Relu).is_err(),
        "a broken layer chain"
    );

    let m = NeuralModel::new(NeuralConfig::neumip(), 4, 4, Vec3::splat(0.3), 3).unwrap();
    let e = Evaluator::new(&gpu, &m).unwrap();
    gpu.device.destroy();
    let r = e.eval(&queries(100, 3));
    println!("after destroy: {r:?}");
    assert!(matches!(r, Err(GpuError::DeviceLost { .. })), "a destroyed device: {r:?}");
    assert!(gpu.lost_reason().is_some());
    assert!(Evaluator::new(&gpu, &m).is_err(), "building on a lost device");
}

/// The MLP's parameters from uniform memory (the default where they fit) and from a storage
/// buffer: the same weights and arithmetic, so the same values within rounding, and either
/// against the CPU's scalar twin; uniform memory refused, with the limit named, for weights
/// over it (a 60-channel NeuMIP-like with two 256-wide hidden layers: 333 KB of weights).
#[test]
fn mlp_params_in_uniform_or_storage_memory() {
    use btf_gpu::{EvalOptions, MlpMemory, MlpParams};
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let m = NeuralModel::new(NeuralConfig::neumip(), 16, 16, Vec3::splat(0.3), 5).unwrap();
    let qs = queries(2000, 4);
    let cpu: Vec<Vec3> = qs.iter().map(|q| m.eval_one(q)).collect();
    let mut outputs = Vec::new();
    for memory in [MlpMemory::Auto, MlpMemory::Uniform, MlpMemory::Storage] {
        let e = Evaluator::with_options(&gpu, &m, None, EvalOptions::default().with_mlp_memory(memory)).unwrap();
        let want_uniform = memory != MlpMemory::Storage;
        assert_eq!(matches!(e.shader_options().mlp_params, MlpParams::Uniform { .. }), want_uniform, "{memory:?}");
        let rgb = e.eval(&qs).unwrap();
        compare_rgb(&format!("mlp_params_{memory:?}"), &cpu, &rgb).assert_within(NEUMIP_TOLERANCE, &[]);
        outputs.push(rgb);
    }
    let worst = outputs[0].iter().zip(&outputs[2]).map(|(a, b)| (*a - *b).abs().max_element()).fold(0.0, f32::max);
    assert!(worst <= 1e-6, "uniform and storage weights differ by {worst}");

    let wide = NeuralConfig::neumip().to_builder().u_channels(60).hidden(&[256, 256]).build().unwrap();
    let w = NeuralModel::new(wide, 4, 4, Vec3::splat(0.3), 1).unwrap();
    let auto = Evaluator::new(&gpu, &w).unwrap();
    assert_eq!(auto.shader_options().mlp_params, MlpParams::Storage, "333 KB of weights stay in storage");
    let forced = Evaluator::with_options(&gpu, &w, None, EvalOptions::default().with_mlp_memory(MlpMemory::Uniform));
    match forced {
        Err(GpuError::TooLarge { what, limit, .. }) => {
            assert!(what.contains("uniform"), "{what}");
            assert!(limit <= 64 << 10, "{limit}");
        }
        other => panic!("uniform memory for 333 KB of weights: {:?}", other.map(|_| ())),
    }
}
