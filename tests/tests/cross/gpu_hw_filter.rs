//! The evaluator's hardware-filtered fast path (`FetchPath::Hardware`) on the software
//! adapter: the filter precision of the adapter's texture unit (measured here, since the bound
//! depends on it), what the path costs in accuracy against the exact 4-tap path (a briefly
//! trained Triple Plane, max / mean |error| and PSNR over 65,536 queries, a bound derived from
//! the sub-texel weight quantization), a NeuMIP-like model with a padded last texture layer, and
//! the combinations it rejects. The figures printed here are the ones docs/BENCHMARKS.md reports.

use btf_core::model::neural::{NeuralConfig, NeuralConfigBuilder, NeuralModel};
use btf_core::model::plane::FeaturePlane;
use btf_core::model::{Query, Repr};
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer};
use btf_gpu::{EvalOptions, Evaluator, FetchPath, GpuError, PlanePrecision, hardware_texture_format};
use glam::Vec3;

/// The largest error of a hardware bilinear weight the portable bound assumes: 8 bits of
/// sub-texel precision (typical of hardware texture units), truncated or rounded, move a
/// weight by less than 2^-8. What the adapter really does is measured by
/// [`filter_precision`]; [`texture_unit_filter_precision`] fails if it is coarser (Vulkan
/// guarantees only `subTexelPrecisionBits` >= 4).
const HW_WEIGHT_STEP: f32 = 1.0 / 256.0;

/// Weight units the two paths may differ by on top of the measured quantization, from f32
/// coordinates: each computes p = u w - 0.5 in f32, for planes of at most 64 texels p < 64 is
/// rounded at ulp 2^-18 (and u w once more), so the two fractions differ by less than 2^-16.
const F32_COORDINATE_ROUNDING: f32 = 1.0 / 65_536.0;

/// Planes in this file are at most this wide (what [`F32_COORDINATE_ROUNDING`] assumes), texels.
const MAX_PLANE_SIDE: u32 = 64;

/// Binary16's unit roundoff (10 stored mantissa bits): the Rgba16Float fallback rounds each
/// feature by at most 2^-11 of itself.
const F16_UNIT_ROUNDOFF: f32 = 1.0 / 2048.0;

/// Binary16's largest rounding error below its normal range (half of 2^-24), absolute.
const F16_SUBNORMAL_ERROR: f32 = 1.0 / 33_554_432.0;

/// The two paths round their f32 arithmetic differently once their inputs differ: about 1e-7
/// relative per operation over a ~100-operation query on O(1) values, RGB absolute.
const F32_ROUNDING_SLACK: f32 = 1e-5;

/// Samples of the sub-texel fraction in [`filter_precision`]: 2^16, so a quantization to b <= 16
/// bits shows as fewer distinct weights than samples and an error of at least 0.38 x 2^-b.
const FRACTION_SAMPLES: u32 = 65_536;

/// Where in each of the FRACTION_SAMPLES intervals the fraction is sampled: (i + this) /
/// FRACTION_SAMPLES, between any two dyadic weights of up to 16 bits (at dyadic points a
/// quantized filter would look exact), 0.382 from the nearer.
const FRACTION_PHASE: f32 = 0.381_966;

/// The shared query set; point samples.
fn queries(n: usize, seed: u64) -> Vec<Query> {
    btf_tests::spread_queries(n, seed, &[])
}

/// What one texture format's linear filter does at `FRACTION_SAMPLES` sub-texel fractions t
/// between a texel of 0 and one of 1 (exact answer t, in f32).
struct FilterPrecision {
    max_error: f32,
    distinct_levels: usize,
}

/// Samples a 2 x 1 texture (texels 0 and 1) of `format` with a linear ClampToEdge sampler at
/// u = (0.5 + t) / 2, t = (i + FRACTION_PHASE) / FRACTION_SAMPLES, in a compute shader like the
/// evaluator's.
fn filter_precision(gpu: &btf_gpu::Gpu, format: wgpu::TextureFormat) -> FilterPrecision {
    use wgpu::util::DeviceExt;
    let device = &gpu.device;
    let bytes: Vec<u8> = match format {
        wgpu::TextureFormat::Rgba32Float => bytemuck::cast_slice(&[0.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]).to_vec(),
        _ => bytemuck::cast_slice(&[0u16, 0, 0, 0, 0x3c00, 0, 0, 0]).to_vec(),
    };
    let texture = device.create_texture_with_data(
        &gpu.queue,
        &wgpu::TextureDescriptor {
            label: Some("btf.test.filter_precision"),
            size: wgpu::Extent3d { width: 2, height: 1, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        &bytes,
    );
    let view = texture.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    });
    let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        ..Default::default()
    });
    let source = format!(
        "@group(0) @binding(0) var tex: texture_2d_array<f32>;\n\
         @group(0) @binding(1) var smp: sampler;\n\
         @group(0) @binding(2) var<storage, read_write> out: array<f32>;\n\
         @compute @workgroup_size(64)\n\
         fn main(@builtin(global_invocation_id) id: vec3<u32>) {{\n\
             let t = (f32(id.x) + {FRACTION_PHASE}) / {FRACTION_SAMPLES}.0;\n\
             out[id.x] = textureSampleLevel(tex, smp, vec2<f32>((0.5 + t) / 2.0, 0.5), 0u, 0.0).x;\n\
         }}\n"
    );
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("btf.test.filter_precision"),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("btf.test.filter_precision"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let size = (FRACTION_SAMPLES * 4) as u64;
    let out = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("btf.test.filter_precision.out"),
        size,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("btf.test.filter_precision.readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("btf.test.filter_precision"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&view) },
            wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&sampler) },
            wgpu::BindGroupEntry { binding: 2, resource: out.as_entire_binding() },
        ],
    });
    let mut enc = device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(FRACTION_SAMPLES / 64, 1, 1);
    }
    enc.copy_buffer_to_buffer(&out, 0, &readback, 0, size);
    gpu.queue.submit([enc.finish()]);
    readback.slice(..).map_async(wgpu::MapMode::Read, |r| r.expect("mapping the readback"));
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let values: Vec<f32> = bytemuck::pod_collect_to_vec(&readback.slice(..).get_mapped_range().expect("mapped"));
    let max_error = values
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let t = (i as f32 + FRACTION_PHASE) / FRACTION_SAMPLES as f32;
            let u = (0.5 + t) / 2.0;
            // The exact answer at the u the shader sampled (u itself is rounded in f32).
            (v - (u * 2.0 - 0.5)).abs()
        })
        .fold(0.0f32, f32::max);
    let mut levels: Vec<u32> = values.iter().map(|v| v.to_bits()).collect();
    levels.sort_unstable();
    levels.dedup();
    FilterPrecision { max_error, distinct_levels: levels.len() }
}

/// The adapter's linear filter, measured for both texture formats the hardware path uses:
/// its largest weight error between texels 0 and 1, and how many distinct weights it produced
/// from 2^16 fractions (2^b for b < 16 bits of sub-texel precision, 2^16 for finer weights).
/// The portable bound assumes errors below [`HW_WEIGHT_STEP`]; this fails if the adapter is
/// coarser, and reports the format the f32 planes get ([`hardware_texture_format`]).
#[test]
fn texture_unit_filter_precision() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let f32_filterable = gpu.device.features().contains(wgpu::Features::FLOAT32_FILTERABLE);
    let format = hardware_texture_format(&gpu, PlanePrecision::F32);
    println!("{}: FLOAT32_FILTERABLE {f32_filterable}; f32 planes are sampled as {format:?}", gpu.describe());
    assert_eq!(format == wgpu::TextureFormat::Rgba32Float, f32_filterable);
    assert_eq!(hardware_texture_format(&gpu, PlanePrecision::F16), wgpu::TextureFormat::Rgba16Float);
    let mut formats = vec![wgpu::TextureFormat::Rgba16Float];
    if f32_filterable {
        formats.push(wgpu::TextureFormat::Rgba32Float);
    }
    for format in formats {
        let p = filter_precision(&gpu, format);
        let error = match p.max_error {
            0.0 => "0 (exact at every sampled fraction)".to_string(),
            e => format!("{e:.2e} (2^{:.1})", e.log2()),
        };
        let bits = if p.distinct_levels == FRACTION_SAMPLES as usize { "at least " } else { "about " };
        println!(
            "{format:?}: max weight error {error}, {} distinct weights from {FRACTION_SAMPLES} fractions ({bits}{:.1} \
             bits of sub-texel precision)",
            p.distinct_levels,
            (p.distinct_levels as f32).log2()
        );
        assert!(p.distinct_levels >= 16, "{format:?}: only {} weights: below Vulkan's 4 bits", p.distinct_levels);
        assert!(p.distinct_levels <= FRACTION_SAMPLES as usize);
        assert!(
            p.max_error < HW_WEIGHT_STEP,
            "{format:?}: a weight off by {:.2e}, beyond the {HW_WEIGHT_STEP:.2e} the bounds assume",
            p.max_error
        );
    }
}

/// Per channel, the largest difference between horizontally and between vertically neighbouring
/// texels, wrapping at the edges (a superset of the clamped neighbours): D_x, D_y.
fn neighbour_differences(plane: &FeaturePlane) -> Vec<(f32, f32)> {
    let (w, h, c) = (plane.width(), plane.height(), plane.channels());
    let mut d = vec![(0.0f32, 0.0f32); c];
    for y in 0..h {
        for x in 0..w {
            let (t, right, down) = (plane.texel(x, y), plane.texel((x + 1) % w, y), plane.texel(x, (y + 1) % h));
            for ch in 0..c {
                d[ch].0 = d[ch].0.max((t[ch] - right[ch]).abs());
                d[ch].1 = d[ch].1.max((t[ch] - down[ch]).abs());
            }
        }
    }
    d
}

/// Per channel, the largest |value|.
fn channel_max(plane: &FeaturePlane) -> Vec<f32> {
    let c = plane.channels();
    let mut m = vec![0.0f32; c];
    for (i, v) in plane.data().iter().enumerate() {
        m[i % c] = m[i % c].max(v.abs());
    }
    m
}

/// How far each MLP input may move on the hardware path when each bilinear weight is off by
/// at most `weight_error`. A bilinear fetch is a lerp in x of two rows, then a lerp in y:
/// weights off by e_x, e_y move it by at most |e_x| D_x + |e_y| D_y (D the neighbour
/// differences), so by weight_error (D_x + D_y) per channel; Rgba16Float textures add
/// binary16's rounding of the stored values (convex weights keep it below 2^-11 M + 2^-25, M
/// the channel's largest |value|).
fn input_deltas(model: &NeuralModel, weight_error: f32, f16_textures: bool) -> Vec<f32> {
    [Some(model.plane_u()), model.plane_h(), model.plane_d()]
        .into_iter()
        .flatten()
        .flat_map(|p| {
            neighbour_differences(p).into_iter().zip(channel_max(p)).map(move |((dx, dy), m)| {
                let rounding = if f16_textures { F16_UNIT_ROUNDOFF * m + F16_SUBNORMAL_ERROR } else { 0.0 };
                weight_error * (dx + dy) + rounding
            })
        })
        .collect()
}

/// The largest change of any MLP output when input i moves by at most `delta[i]`:
/// |W_L| ... |W_1| delta (ReLU is 1-Lipschitz, biases cancel in a difference). NeuMIP-like
/// models' direction inputs are the same on both paths: their deltas are 0.
fn mlp_output_bound(model: &NeuralModel, delta: &[f32]) -> f32 {
    let mut v = delta.to_vec();
    v.resize(model.mlp().layers()[0].n_in(), 0.0);
    for l in model.mlp().layers() {
        v = l.weight().chunks(l.n_in()).map(|row| row.iter().zip(&v).map(|(w, d)| w.abs() * d).sum()).collect();
    }
    v.into_iter().fold(0.0, f32::max)
}

/// The two bounds of a hardware-vs-exact comparison, RGB absolute: the portable one (weights
/// off by [`HW_WEIGHT_STEP`], any adapter with 8 or more sub-texel bits) and this adapter's
/// (weights off by the error [`filter_precision`] measured, times 2 since sampling may miss
/// the worst fraction, plus [`F32_COORDINATE_ROUNDING`]).
fn bounds(gpu: &btf_gpu::Gpu, model: &NeuralModel, format: wgpu::TextureFormat) -> (f32, f32) {
    for p in [Some(model.plane_u()), model.plane_h(), model.plane_d()].into_iter().flatten() {
        assert!(p.width().max(p.height()) <= MAX_PLANE_SIDE, "a plane wider than F32_COORDINATE_ROUNDING assumes");
    }
    let f16_textures = format == wgpu::TextureFormat::Rgba16Float;
    let measured = filter_precision(gpu, format).max_error;
    let portable = mlp_output_bound(model, &input_deltas(model, HW_WEIGHT_STEP, f16_textures)) + F32_ROUNDING_SLACK;
    let adapter = 2.0 * measured + F32_COORDINATE_ROUNDING;
    let adapter = mlp_output_bound(model, &input_deltas(model, adapter, f16_textures)) + F32_ROUNDING_SLACK;
    (portable, adapter)
}

/// Max, mean |a - b| over RGB values and PSNR (peak 1).
fn error_stats(a: &[Vec3], b: &[Vec3]) -> (f32, f64, f64) {
    let errors: Vec<f32> = a.iter().zip(b).flat_map(|(x, y)| (*x - *y).abs().to_array()).collect();
    assert!(errors.iter().all(|e| e.is_finite()), "non-finite difference");
    let max = errors.iter().copied().fold(0.0f32, f32::max);
    let mean = errors.iter().map(|&e| e as f64).sum::<f64>() / errors.len() as f64;
    let mse = errors.iter().map(|&e| (e as f64).powi(2)).sum::<f64>() / errors.len() as f64;
    (max, mean, -10.0 * mse.log10())
}

/// The accuracy cost of hardware filtering against the exact path on 65,536 queries of a
/// trained Triple Plane (f_U tiled, f_H and f_D clamped), with f32 planes (Rgba32Float where
/// filterable, else the Rgba16Float fallback) and with f16 planes (Rgba16Float): max and mean
/// |hardware - exact| over RGB values, PSNR (peak 1), each within the bound derived from the
/// weight quantization ([`input_deltas`], [`mlp_output_bound`]).
#[test]
fn hardware_filter_accuracy_cost_on_a_trained_model() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let model = btf_tests::trained_leather_model();
    let qs = queries(1 << 16, 9);
    let exact = Evaluator::new(&gpu, &model).unwrap().eval(&qs).unwrap();
    for precision in [PlanePrecision::F32, PlanePrecision::F16] {
        let e = Evaluator::with_options(&gpu, &model, None, EvalOptions::new(precision, FetchPath::Hardware)).unwrap();
        assert_eq!(e.shader_options().fetch, FetchPath::Hardware);
        let format = e.plane_texture_format().expect("the hardware path has a texture format");
        assert_eq!(format, hardware_texture_format(&gpu, precision));
        let fast = e.eval(&qs).unwrap();
        let (max, mean, psnr) = error_stats(&exact, &fast);
        let f16_textures = format == wgpu::TextureFormat::Rgba16Float;
        let (portable, adapter) = bounds(&gpu, &model, format);
        println!(
            "hardware ({} planes, {format:?}) vs exact: max {max:.2e}, mean {mean:.2e}, PSNR {psnr:.1} dB (peak 1) \
             over {} RGB values; bounds: this adapter's {adapter:.2e}, portable (8-bit weights) {portable:.2e}",
            precision.name(),
            3 * qs.len(),
        );
        assert!(max <= adapter, "{format:?}: hardware filtering moved an RGB value by {max:.2e}, beyond {adapter:.2e}");
        assert!(adapter <= portable, "this adapter's weights are coarser than 8 bits");
        if f16_textures {
            assert!(max > 0.0, "f16 textures equal the exact f32 path: the hardware path did not read the textures");
        }
    }
}

/// A NeuMIP-like model (no direction planes: 1 x 1 placeholders are bound) with 6 positional
/// channels (two texture layers, the second half padding) on a 7 x 5 plane of N(0, 1)-sized
/// features: the hardware path stays within its bound of the exact path, and the exact path
/// is unchanged by the option's existence (equal to `Evaluator::new`).
#[test]
fn neumip_with_a_padded_layer_stays_within_the_bound() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let cfg = NeuralConfigBuilder { repr: Repr::NeuMip, u_channels: 6, ..NeuralConfig::neumip().to_builder() }
        .build()
        .unwrap();
    let mut model = NeuralModel::new(cfg, 7, 5, Vec3::splat(0.3), 11).unwrap();
    model.plane_u_values_mut().iter_mut().for_each(|v| *v *= 10.0);
    let qs = queries(8192, 5);
    let exact = Evaluator::new(&gpu, &model).unwrap().eval(&qs).unwrap();
    let default = Evaluator::with_options(&gpu, &model, None, EvalOptions::default()).unwrap();
    assert_eq!(default.plane_texture_format(), None);
    assert_eq!(default.eval(&qs).unwrap(), exact, "the default options are the exact path");
    let e = Evaluator::with_options(&gpu, &model, None, EvalOptions::new(PlanePrecision::F32, FetchPath::Hardware))
        .unwrap();
    let format = e.plane_texture_format().expect("the hardware path has a texture format");
    let fast = e.eval(&qs).unwrap();
    let (max, mean, psnr) = error_stats(&exact, &fast);
    let (_, bound) = bounds(&gpu, &model, format);
    println!(
        "NeuMIP-like, 6 channels, {format:?}, hardware vs exact: max {max:.2e}, mean {mean:.2e}, PSNR {psnr:.1} dB; \
         bound {bound:.2e}"
    );
    assert!(max <= bound, "hardware moved an RGB value by {max:.2e}, beyond {bound:.2e}");
    // What reading the padding instead of the second layer (channels 4, 5 as 0) would give:
    // the comparison must be able to see it.
    let mut wrong = model.clone();
    wrong.plane_u_values_mut().iter_mut().enumerate().filter(|(i, _)| i % 6 >= 4).for_each(|(_, v)| *v = 0.0);
    let wrong_rgb = Evaluator::new(&gpu, &wrong).unwrap().eval(&qs).unwrap();
    let (wrong_max, _, _) = error_stats(&exact, &wrong_rgb);
    println!("  a lost second layer would differ by {wrong_max:.2e}");
    assert!(wrong_max > 100.0 * max, "a lost layer ({wrong_max:.2e}) is not far above the hardware error ({max:.2e})");
}

/// What the hardware path does not cover is a clear `Unsupported` error naming the
/// combination: any synthesis method, and the renderer (which keeps its exact path).
#[test]
fn unsupported_combinations_are_clear_errors() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let model = NeuralModel::new(NeuralConfig::triple_plane(), 16, 16, Vec3::splat(0.3), 2).unwrap();
    let hw = EvalOptions::new(PlanePrecision::F32, FetchPath::Hardware);
    for method in SynthMethod::ALL {
        let synth = Synthesizer::new(model.plane_u().clone(), SynthOptions::new(method)).unwrap();
        let err =
            Evaluator::with_options(&gpu, &model, Some(&synth), hw).err().expect("synthesis has no hardware path");
        let msg = err.to_string();
        assert!(matches!(err, GpuError::Unsupported(_)), "{msg}");
        assert!(msg.contains("FetchPath::Hardware") && msg.contains(&method.to_string()), "{msg}");
        assert!(Evaluator::with_options(&gpu, &model, Some(&synth), EvalOptions::default()).is_ok());
    }
    let mut r = btf_gpu::Renderer::new(&gpu, &model).unwrap();
    let msg = r.set_source(None, hw).expect_err("the renderer has no hardware path").to_string();
    println!("{msg}");
    assert!(msg.contains("FetchPath::Hardware") && msg.contains("renderer"), "{msg}");
    assert_eq!(r.shader_options().fetch, FetchPath::Exact, "a failed switch keeps the exact path");
}
