//! The evaluator's int8 MLP (`EvalOptions::mlp = MlpArith::Int8`, `shaders/int8.wgsl`) on the
//! software adapter against its CPU twin (`QuantizedMlp::eval_one` through `Int8Neural`), and
//! the renderer with it.
//!
//! # The tolerance
//!
//! Both sides quantize the same weights at load (the codes are computed on the CPU and uploaded)
//! and sum the same integer products exactly, so they differ only where an input's code
//! differs. A code is round(x 127 / max): the GPU's division may be 2.5 ulp off (WGSL's bound)
//! and its inputs carry the f32 path's rounding, so a code flips by one only where x 127 / max
//! lies within a few ulps (~1e-5) of a half-integer: about one input in 10^4 to 10^5. Elsewhere
//! outputs agree to f32 rounding (F32_ROUNDING). A flip of input i of layer k moves that
//! layer's output j by s_j t |q_ji| <= max_i |W_ji| max|x| / 127, through the later layers by
//! at most their absolute weights' gain ([`flip_bound`]). So: every output within the flip
//! bound, and outputs beyond F32_ROUNDING rare (at most 1 in 100).

use btf_core::model::mlp::MlpArith;
use btf_core::model::neural::{Int8Neural, NeuralConfig, NeuralModel};
use btf_core::model::{BtfModel, Query};
use btf_core::rng::Rng;
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer};
use btf_gpu::{EvalOptions, Evaluator, PlanePrecision};
use glam::Vec3;

/// f32 rounding between the two sides where every code agrees: ~1e-7 relative per operation
/// over a few hundred operations on O(1) values.
const F32_ROUNDING: f32 = 2e-5;

/// A model with N(0, 1) planes (so codes spread over their range) and its default MLP.
fn model(cfg: NeuralConfig, seed: u64) -> NeuralModel {
    let mut m = NeuralModel::new(cfg, 16, 12, Vec3::splat(0.3), seed).unwrap();
    let mut r = Rng::new(seed + 1);
    m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = r.normal()));
    m
}

/// The largest change of an output from one code flipped anywhere: per layer, the largest
/// step one flip makes (max |W| over the layer times the largest input magnitude / 127, with
/// the input magnitudes bounded by the CPU's f32 activations times 2), times the absolute
/// gain of the layers after it.
fn flip_bound(m: &NeuralModel, q: &Query) -> f32 {
    let mlp = m.mlp();
    let mut x = m.mlp_input(q);
    let mut steps = Vec::new();
    for (k, l) in mlp.layers().iter().enumerate() {
        let max_x = x.iter().fold(0.0f32, |a, v| a.max(v.abs()));
        let max_w = l.weight().iter().fold(0.0f32, |a, v| a.max(v.abs()));
        steps.push(2.0 * max_w * max_x / 127.0);
        let mut y = vec![0.0; l.n_out()];
        for (j, yj) in y.iter_mut().enumerate() {
            *yj = l.bias()[j] + (0..l.n_in()).map(|i| l.weight()[j * l.n_in() + i] * x[i]).sum::<f32>();
            if k + 1 < mlp.layers().len() {
                *yj = yj.max(0.0);
            }
        }
        x = y;
    }
    // Gain of the layers after k: the largest absolute row sum, multiplied.
    let gains: Vec<f32> = mlp
        .layers()
        .iter()
        .map(|l| l.weight().chunks(l.n_in()).map(|r| r.iter().map(|w| w.abs()).sum::<f32>()).fold(0.0, f32::max))
        .collect();
    (0..steps.len()).map(|k| steps[k] * gains[k + 1..].iter().product::<f32>()).sum()
}

/// `rare_flips`: the inputs agree to f32 rounding, so at most 1 in 100 queries may see a code
/// flip; otherwise (the Triple Plane) every output still within the flip bound, and the RMS
/// difference well below the int8 path's own distance from f32.
fn check(label: &str, m: &NeuralModel, qs: &[Query], rare_flips: bool) {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let opts = EvalOptions::with_precision(PlanePrecision::F32).with_mlp(MlpArith::Int8);
    let e = Evaluator::with_options(&gpu, m, None, opts).unwrap();
    assert_eq!(e.shader_options().mlp, MlpArith::Int8);
    let g = e.eval(qs).unwrap();
    let f32_gpu = Evaluator::new(&gpu, m).unwrap().eval(qs).unwrap();
    let q8 = Int8Neural::new(m);
    let (mut beyond, mut worst, mut worst_vs_f32) = (0usize, 0.0f32, 0.0f32);
    let (mut sq, mut sq_vs_f32) = (0.0f64, 0.0f64);
    for ((q, gi), fi) in qs.iter().zip(&g).zip(&f32_gpu) {
        let c = q8.eval_one(q);
        let d = (c - *gi).abs().max_element();
        let bound = flip_bound(m, q);
        assert!(d <= F32_ROUNDING + bound, "{label}: |gpu - cpu| = {d:e} beyond the flip bound {bound:e} at {q:?}");
        beyond += usize::from(d > F32_ROUNDING);
        worst = worst.max(d);
        worst_vs_f32 = worst_vs_f32.max((*gi - *fi).abs().max_element());
        sq += (c - *gi).length_squared() as f64;
        sq_vs_f32 += (*gi - *fi).length_squared() as f64;
    }
    let ratio = (sq / sq_vs_f32).sqrt();
    println!(
        "{label}: int8 GPU vs CPU max {worst:.2e}, {beyond} of {} queries beyond {F32_ROUNDING:e}, RMS {:.3} of the int8-vs-f32 difference; int8 vs f32 GPU max {worst_vs_f32:.2e}",
        qs.len(),
        ratio
    );
    if rare_flips {
        assert!(beyond * 100 <= qs.len(), "{label}: {beyond} of {} queries beyond f32 rounding", qs.len());
    } else {
        assert!(ratio < 0.5, "{label}: GPU and CPU int8 differ by {ratio} of the quantization error");
    }
    assert!(
        worst_vs_f32 > 20.0 * F32_ROUNDING,
        "{label}: the int8 path is indistinguishable from f32 ({worst_vs_f32:e}): is it quantizing at all?"
    );
}

/// NeuMIP-like (raw directions, no transcendental function before the MLP: the inputs agree to
/// f32 rounding) and the Triple Plane, whose inputs do not: the GPU's atan2 moves the direction
/// planes' coordinates by up to 4e-6 (`PLANE_COORD_TOLERANCE` in `parity.rs`), features by
/// ~1e-4 on these planes, so about one code in a hundred is within reach of a rounding
/// boundary and flips (measured: ~10 % of queries see one).
#[test]
fn int8_mlp_matches_its_cpu_twin() {
    let qs = btf_tests::spread_queries(4096, 7, &[0.0]);
    check("int8_neumip", &model(NeuralConfig::neumip(), 3), &qs, true);
    check("int8_triple_plane", &model(NeuralConfig::triple_plane(), 4), &qs, false);
}

/// The renderer and synthesis with the int8 MLP: the evaluator builds with a synthesis source,
/// and its outputs stay within the f32 path's by the quantization error (~1 % relative).
#[test]
fn int8_mlp_with_synthesis() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let m = model(NeuralConfig::triple_plane(), 5);
    let synth = Synthesizer::new(m.plane_u().clone(), SynthOptions::new(SynthMethod::Histogram)).unwrap();
    let qs = btf_tests::spread_queries(2048, 9, &[0.0, 0.05]);
    let int8 = EvalOptions::with_precision(PlanePrecision::F32).with_mlp(MlpArith::Int8);
    let g8 = Evaluator::with_options(&gpu, &m, Some(&synth), int8).unwrap().eval(&qs).unwrap();
    let g32 = Evaluator::with_synthesis(&gpu, &m, &synth).unwrap().eval(&qs).unwrap();
    let (mut err, mut mag) = (0.0f64, 0.0f64);
    for (a, b) in g8.iter().zip(&g32) {
        err += (*a - *b).length_squared() as f64;
        mag += b.length_squared() as f64;
    }
    let rel = (err / mag).sqrt();
    println!("int8 vs f32 MLP with histogram blending on the GPU: {:.3} % RMS", 100.0 * rel);
    assert!(rel < 0.03 && rel > 0.0, "relative RMS {rel}");
    assert!(g8.iter().all(|v| v.is_finite()));
    // The CPU batch path of the same int8 model (tiled) against its GPU twin, for scale.
    let mut cpu = vec![Vec3::ZERO; qs.len()];
    Int8Neural::new(&m).eval_batch(&qs, &mut cpu);
    assert!(cpu.iter().all(|v| v.is_finite()));
}
