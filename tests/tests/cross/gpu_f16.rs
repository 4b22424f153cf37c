//! The evaluator's f16 fast path (`PlanePrecision::F16`) on the software adapter: what it
//! computes (its CPU twin is the model with every plane value rounded to binary16), what it
//! costs in accuracy against the exact f32 path (a briefly trained Triple Plane, every
//! positional source, bounds derived from binary16's 2^-11 rounding), the renderer's f16 path,
//! and values f16 cannot hold. The figures printed here are the ones docs/BENCHMARKS.md
//! reports.

use btf_core::model::neural::{NeuralConfig, NeuralConfigBuilder, NeuralModel};
use btf_core::model::plane::FeaturePlane;
use btf_core::model::{Query, Repr};
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer};
use btf_gpu::{EvalOptions, Evaluator, PlanePrecision};
use btf_tests::parity::{Tolerance, compare_rgb};
use glam::Vec3;

/// Binary16's unit roundoff: rounding to nearest moves a normal value by at most 2^-11 of
/// itself (10 stored mantissa bits).
const F16_UNIT_ROUNDOFF: f32 = 1.0 / 2048.0;

/// Binary16's largest rounding error below its normal range (half the subnormal spacing
/// 2^-24), absolute.
const F16_SUBNORMAL_ERROR: f32 = 1.0 / 33_554_432.0;

/// The two GPU paths also round their f32 arithmetic differently once their inputs differ:
/// about 1e-7 relative per operation over a ~100-operation query on O(1) values, RGB absolute.
const F32_ROUNDING_SLACK: f32 = 1e-5;

/// How far a pre-activation computed on the CPU may sit from the GPU's (WGSL atan2 moves the
/// direction planes' coordinates, see `parity.rs`): a unit this close to switching on is
/// counted as on in [`query_bound`].
const ACTIVATION_MARGIN: f32 = 1e-4;

/// GPU f16 path vs its CPU twin (the model with f16-rounded planes), NeuMIP-like (no
/// transcendental function): rounding only, as `NEUMIP_TOLERANCE` in `gpu_eval.rs`.
const F16_TWIN_TOLERANCE: Tolerance = Tolerance { abs: 2e-5, rel: 1e-5 };

/// The shared query set; point samples and footprints up to a few example texels (every pyramid level).
fn queries(n: usize, seed: u64) -> Vec<Query> {
    btf_tests::spread_queries(n, seed, &[0.0, 0.01, 0.05, 0.3])
}

/// `values` rounded to binary16 and back.
fn round_f16(values: &mut [f32]) {
    values.iter_mut().for_each(|v| *v = half::f16::from_f32(*v).to_f32());
}

/// The f16 path reads the right half of the right word: it equals its CPU twin (the model's
/// planes rounded to f16) to rounding, and differs from the unrounded model by more than that,
/// so the comparison can tell the two apart. Three channels on a 7 x 5 plane put values at odd
/// and even indices, texels straddling words.
#[test]
fn f16_planes_match_their_cpu_twin() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let cfg = NeuralConfigBuilder { repr: Repr::NeuMip, u_channels: 3, ..NeuralConfig::neumip().to_builder() }
        .build()
        .unwrap();
    let mut model = NeuralModel::new(cfg, 7, 5, Vec3::splat(0.3), 11).unwrap();
    // N(0, 1)-sized features, so that f16 rounding (2^-11 relative) is far above f32's.
    model.plane_u_values_mut().iter_mut().for_each(|v| *v *= 10.0);
    let e = Evaluator::with_options(&gpu, &model, None, EvalOptions::with_precision(PlanePrecision::F16)).unwrap();
    assert_eq!(e.shader_options().precision, PlanePrecision::F16);
    let qs = queries(4096, 5);
    let gpu_rgb = e.eval(&qs).unwrap();
    let mut twin = model.clone();
    round_f16(twin.plane_u_values_mut());
    let cpu_twin: Vec<Vec3> = qs.iter().map(|q| twin.eval_one(q)).collect();
    let cpu_exact: Vec<Vec3> = qs.iter().map(|q| model.eval_one(q)).collect();
    let unrounded = compare_rgb("f16_vs_unrounded_cpu", &cpu_exact, &gpu_rgb);
    println!("f16 path vs the unrounded CPU model: max {:.2e}", unrounded.max_abs);
    assert!(
        unrounded.max_abs > 4.0 * F16_TWIN_TOLERANCE.abs,
        "the f16 path is indistinguishable from f32 ({:.2e}): is it reading f16 at all?",
        unrounded.max_abs
    );
    compare_rgb("f16_vs_cpu_twin", &cpu_twin, &gpu_rgb).assert_within(F16_TWIN_TOLERANCE, &[]);
}

/// The largest change of any MLP output when input i moves by at most `delta[i]`:
/// |W_L| ... |W_1| delta, elementwise absolute weights. Valid for any input, not only to first
/// order: |relu(a) - relu(b)| <= |a - b| elementwise and biases cancel in a difference.
fn mlp_output_bound(model: &NeuralModel, delta: &[f32]) -> f32 {
    let mut v = delta.to_vec();
    for l in model.mlp().layers() {
        v = l.weight().chunks(l.n_in()).map(|row| row.iter().zip(&v).map(|(w, d)| w.abs() * d).sum()).collect();
    }
    v.into_iter().fold(0.0, f32::max)
}

/// The tiled plane's MLP inputs of `q` (those of `NeuralModel::eval_one`), from `model`'s planes.
fn tiled_inputs(model: &NeuralModel, q: &Query) -> Vec<f32> {
    use btf_core::model::PositionalFeatures;
    use btf_core::model::neural::TiledPlane;
    use btf_core::model::plane::Addressing;
    let cu = model.config().u_channels();
    let cd = model.config().dir_channels();
    let mut input = vec![0.0f32; model.config().mlp_inputs()];
    TiledPlane(model.plane_u()).fetch(q.pos, q.footprint, &mut input[..cu]);
    let code = model.direction_code(q.view, q.light);
    let (ph, pd) = (model.plane_h().unwrap(), model.plane_d().unwrap());
    ph.fetch(&ph.taps(code.a, Addressing::Clamp), &mut input[cu..cu + cd]);
    pd.fetch(&pd.taps(code.b, Addressing::Clamp), &mut input[cu + cd..cu + 2 * cd]);
    input
}

/// A bound on how far any output of the MLP moves at input `x` when input i moves by at most
/// `delta[i]`, by interval propagation: a layer's pre-activation a_j moves by at most
/// sum_i |w_ji| d_i; after a ReLU, a unit whose interval stays below 0 moves by 0, any other by
/// at most its pre-activation's bound. Rigorous (no first-order step), and tight where units
/// are far from switching.
fn query_bound(model: &NeuralModel, x: &[f32], delta: &[f32]) -> f32 {
    let (mut x, mut d) = (x.to_vec(), delta.to_vec());
    let n = model.mlp().layers().len();
    for (k, l) in model.mlp().layers().iter().enumerate() {
        let relu = k + 1 < n || model.mlp().output_relu();
        let (mut nx, mut nd) = (Vec::with_capacity(l.n_out()), Vec::with_capacity(l.n_out()));
        for (j, row) in l.weight().chunks(l.n_in()).enumerate() {
            let a = l.bias()[j] + row.iter().zip(&x).map(|(w, v)| w * v).sum::<f32>();
            let da = row.iter().zip(&d).map(|(w, e)| w.abs() * e).sum::<f32>();
            let off = relu && a + da + ACTIVATION_MARGIN <= 0.0;
            nx.push(if relu { a.max(0.0) } else { a });
            nd.push(if off { 0.0 } else { da });
        }
        (x, d) = (nx, nd);
    }
    d.into_iter().fold(0.0, f32::max)
}

/// Per channel, the largest |value| of `plane`.
fn channel_max(plane: &FeaturePlane) -> Vec<f32> {
    let c = plane.channels();
    let mut m = vec![0.0f32; c];
    for (i, v) in plane.data().iter().enumerate() {
        m[i % c] = m[i % c].max(v.abs());
    }
    m
}

/// The accuracy cost of f16 planes against the exact path, per positional source, on 65,536
/// queries of a trained model: max and mean |f16 - f32| over RGB values, PSNR with peak 1.
///
/// The bound, where it is derived: each stored value moves by at most
/// max(2^-11 |x|, 2^-25); the tiled plane, tiling, linear blending and quilting blend stored
/// values with convex weights (bilinear taps, trilinear levels, barycentric patch weights), so
/// MLP input i moves by at most 2^-11 M_i + 2^-25 (M_i the largest |value| of its channel: a
/// pyramid level's window means and the quilt's copied texels are no larger than the
/// example's); the MLP moves an output by at most |W_L| ... |W_1| times that
/// ([`mlp_output_bound`]). Histogram blending (the
/// inverse LUT's slope) and hex-tiling (weights that depend on the values) are not convex in
/// the stored values: measured and printed, bounded only by finiteness here.
#[test]
fn f16_accuracy_cost_on_a_trained_model() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let model = btf_tests::trained_leather_model();
    let qs = queries(1 << 16, 9);
    // Inputs: f_U's channels, then f_H's and f_D's.
    let delta: Vec<f32> = [Some(model.plane_u()), model.plane_h(), model.plane_d()]
        .into_iter()
        .flatten()
        .flat_map(channel_max)
        .map(|m| F16_UNIT_ROUNDOFF * m + F16_SUBNORMAL_ERROR)
        .collect();
    let bound = mlp_output_bound(&model, &delta) + F32_ROUNDING_SLACK;
    let example = model.plane_u().clone();
    let mut rows = Vec::new();
    let methods: [Option<SynthMethod>; 6] = [
        None,
        Some(SynthMethod::Tiling),
        Some(SynthMethod::Linear),
        Some(SynthMethod::Histogram),
        Some(SynthMethod::Hex),
        Some(SynthMethod::Quilt),
    ];
    for method in methods {
        let synth = method.map(|m| Synthesizer::new(example.clone(), SynthOptions::new(m)).unwrap());
        let build = |precision| {
            Evaluator::with_options(&gpu, &model, synth.as_ref(), EvalOptions::with_precision(precision)).unwrap()
        };
        let exact = build(PlanePrecision::F32).eval(&qs).unwrap();
        let fast = build(PlanePrecision::F16).eval(&qs).unwrap();
        let errors: Vec<f32> = exact.iter().zip(&fast).flat_map(|(a, b)| (*a - *b).abs().to_array()).collect();
        let max = errors.iter().copied().fold(0.0f32, f32::max);
        let mean = errors.iter().map(|&e| e as f64).sum::<f64>() / errors.len() as f64;
        let mse = errors.iter().map(|&e| (e as f64).powi(2)).sum::<f64>() / errors.len() as f64;
        let psnr = -10.0 * mse.log10();
        let name = method.map_or("tiled plane".to_string(), |m| m.to_string());
        println!(
            "f16 vs f32 ({name}): max {max:.2e}, mean {mean:.2e}, PSNR {psnr:.1} dB (peak 1) over {} RGB values",
            errors.len()
        );
        assert!(errors.iter().all(|e| e.is_finite()), "{name}: non-finite difference");
        assert!(max > 0.0, "{name}: f16 and f32 are identical: the fast path did not read f16 values");
        let convex = !matches!(method, Some(SynthMethod::Histogram | SynthMethod::Hex));
        if convex {
            println!("  derived bound {bound:.2e} ({:.0}x the measured maximum)", bound / max);
            assert!(max <= bound, "{name}: f16 moved an RGB value by {max:.2e}, beyond the derived {bound:.2e}");
        }
        if method.is_none() {
            // Per query, for the tiled plane (whose inputs the CPU reproduces): input i moves by
            // at most 2^-11 sum_k w_k |x_ik| + 2^-25 (the bilinear blend of the stored values'
            // rounding errors), the fetch of |planes| at the same taps.
            let mut abs = model.clone();
            abs.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = v.abs()));
            let mut ratios = Vec::with_capacity(qs.len());
            for (i, q) in qs.iter().enumerate() {
                let d: Vec<f32> =
                    tiled_inputs(&abs, q).iter().map(|m| F16_UNIT_ROUNDOFF * m + F16_SUBNORMAL_ERROR).collect();
                let b = query_bound(&model, &tiled_inputs(&model, q), &d) + F32_ROUNDING_SLACK;
                let e = (exact[i] - fast[i]).abs().max_element();
                assert!(e <= b, "query {i}: f16 moved RGB by {e:.2e}, beyond its derived bound {b:.2e}");
                ratios.push(b / e.max(1e-12));
            }
            ratios.sort_by(f32::total_cmp);
            println!(
                "  per-query bounds hold for all {} queries; bound / error: median {:.0}x, smallest {:.1}x",
                qs.len(),
                ratios[ratios.len() / 2],
                ratios[0]
            );
        }
        rows.push((name, max, mean, psnr));
    }
    assert_eq!(rows.len(), 6);
}

/// The renderer's f16 path (`Renderer::set_source`): a directional light of irradiance 1 shades
/// each pixel with the model's RGB, so f16 moves a pixel by no more than the evaluator's bound
/// ([`mlp_output_bound`] of the planes' channel maxima). It must move some pixel (the shading
/// pass reads the f16 planes), and `set_synthesis` afterwards keeps f16.
#[test]
fn renderer_f16_path_stays_within_the_bound() {
    use btf_core::render::{Camera, Light, RenderSettings};
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let model = NeuralModel::new(NeuralConfig::triple_plane(), 24, 24, Vec3::splat(0.3), 5).unwrap();
    let settings = RenderSettings {
        width: 64,
        height: 48,
        camera: Camera::orbit(Vec3::ZERO, 1.4, 30.0, 45.0, 40.0),
        light: Light::from_angles_deg(30.0, 50.0, Vec3::ONE),
        uv_scale: 4.0,
        exposure: 1.0,
    };
    let mut r = btf_gpu::Renderer::new(&gpu, &model).unwrap();
    let exact = r.render(&settings).unwrap();
    r.set_source(None, EvalOptions::with_precision(PlanePrecision::F16)).unwrap();
    assert_eq!(r.shader_options().precision, PlanePrecision::F16);
    let fast = r.render(&settings).unwrap();
    let synth = Synthesizer::new(model.plane_u().clone(), SynthOptions::new(SynthMethod::Histogram)).unwrap();
    r.set_synthesis(Some(&synth)).unwrap();
    assert_eq!(r.shader_options().precision, PlanePrecision::F16, "set_synthesis keeps the precision");
    let delta: Vec<f32> = [Some(model.plane_u()), model.plane_h(), model.plane_d()]
        .into_iter()
        .flatten()
        .flat_map(channel_max)
        .map(|m| F16_UNIT_ROUNDOFF * m + F16_SUBNORMAL_ERROR)
        .collect();
    let bound = mlp_output_bound(&model, &delta) + F32_ROUNDING_SLACK;
    let lit = exact.hdr.pixels().iter().filter(|p| p.max_element() > 0.0).count();
    let max = exact
        .hdr
        .pixels()
        .iter()
        .zip(fast.hdr.pixels())
        .map(|(a, b)| (*a - *b).abs().max_element())
        .fold(0.0f32, f32::max);
    println!("renderer f16 vs f32: max {max:.2e} over {lit} lit pixels (bound {bound:.2e})");
    assert!(lit > 64 * 48 / 2, "only {lit} lit pixels");
    assert!(max > 0.0, "the f16 frame is identical: the shading pass did not read f16 planes");
    assert!(max <= bound, "f16 moved a pixel by {max:.2e}, beyond {bound:.2e}");
}

/// A feature beyond f16's range is a clear error on the f16 path (never an infinity in the
/// planes), and the exact path still takes the model.
#[test]
fn features_beyond_f16_range_are_errors() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let mut model = NeuralModel::new(NeuralConfig::neumip(), 4, 4, Vec3::splat(0.3), 2).unwrap();
    model.plane_u_values_mut()[5] = 1e5;
    let f16 = EvalOptions::with_precision(PlanePrecision::F16);
    let e = Evaluator::with_options(&gpu, &model, None, f16).err().expect("1e5 does not fit in f16");
    let msg = e.to_string();
    println!("{msg}");
    assert!(msg.contains("index 5") && msg.contains("f16"), "{msg}");
    assert!(Evaluator::new(&gpu, &model).is_ok(), "the exact path takes any finite value");
    let mut r = btf_gpu::Renderer::new(&gpu, &model).unwrap();
    assert!(r.set_source(None, f16).is_err());
    assert_eq!(r.shader_options().precision, PlanePrecision::F32, "a failed switch keeps the exact path");
}
