//! CPU-only checks of every composed shader: naga parses and validates it (all validation flags,
//! all capabilities), and each host struct of `btf_core::gpu_layout` has the size and member
//! offsets of its WGSL twin; constants and bindings shared with the host agree.

use crate::common::{
    HostLayout, bindings, check_layouts, f32_constant, host_layout, owned_bindings, u32_constant, validate,
};
use btf_core::gpu_layout::{
    FILTER_LINEAR, FILTER_NEAREST, GpuEvalParams, GpuLayer, GpuMlpLayers, GpuNeural, GpuPca, GpuPcaParams, GpuPeriod,
    GpuPlane, GpuPlanePoint, GpuPyramid, GpuQuery, GpuSynth, MLP_MAX_LAYERS, PLACEMENT_INSIDE, PLACEMENT_WRAP,
    PYRAMID_MAX_LEVELS, REPR_NEUMIP, REPR_TRIPLE_PLANE,
};
use btf_gpu::shaders::{self, Composed, EVAL_WORKGROUP_SIZE, MlpParams, PositionalSource, ShaderOptions, binding};

/// Widths that cover the granule rounding, the default model and the cap.
const WIDTHS: [u32; 3] = [3, 32, 256];

fn composed() -> Vec<Composed> {
    WIDTHS
        .iter()
        .flat_map(|&w| PositionalSource::ALL.map(|p| (w, p)))
        .flat_map(|(w, positional)| {
            let o = ShaderOptions { positional, ..ShaderOptions::for_width(w).unwrap() };
            // The int8 MLP (`shaders/int8.wgsl`, `dot4I8Packed`) beside the f32 one.
            let o8 = ShaderOptions { mlp: btf_core::model::mlp::MlpArith::Int8, ..o };
            // The f16 MLP (`shaders/mlp_f16.wgsl`, after `enable f16;`).
            let o16 = ShaderOptions { mlp: btf_core::model::mlp::MlpArith::F16, ..o };
            // The weights in uniform memory (the default where they fit), for each arithmetic.
            let uniform = |o: ShaderOptions| ShaderOptions { mlp_params: MlpParams::Uniform { vec4s: 753 }, ..o };
            [
                shaders::eval_shader(o),
                shaders::stage_debug_shader(o),
                shaders::eval_shader(o8),
                shaders::eval_shader(o16),
                shaders::eval_shader(uniform(o)),
                shaders::stage_debug_shader(uniform(o)),
                shaders::eval_shader(uniform(o8)),
                shaders::eval_shader(uniform(o16)),
            ]
        })
        .collect()
}

#[test]
fn every_composed_shader_validates() {
    for c in composed() {
        let m = validate(&c);
        let entries: Vec<&str> = m.entry_points.iter().map(|e| e.name.as_str()).collect();
        assert!(entries.contains(&"eval_main"), "{}: entries {entries:?}", c.label);
        for e in &m.entry_points {
            assert_eq!(e.workgroup_size, [EVAL_WORKGROUP_SIZE, 1, 1], "{}: {}", c.label, e.name);
        }
    }
}

fn host_layouts() -> Vec<HostLayout> {
    vec![
        host_layout!("PlanePoint" = GpuPlanePoint { cell, frac }),
        host_layout!(GpuQuery { pos, view, light }),
        host_layout!(GpuPlane { width, height, channels, offset }),
        host_layout!(GpuLayer { n_in, n_out, weight_offset, bias_offset }),
        host_layout!(GpuMlpLayers { layers }),
        host_layout!(GpuNeural { repr, n_layers, output, parallax, plane_u, plane_h, plane_d, ring_d }),
        host_layout!(GpuEvalParams { n_queries, pad0, pad1, pad2, model, synth }),
        host_layout!(GpuSynth {
            seed,
            placement,
            channels,
            lut_width,
            lut_rows,
            lut_offset,
            mean_offset,
            basis_offset,
            hex_contrast,
            hex_rotation,
            hex_falloff,
            hex_exponent,
            importance_min,
            importance_max,
            quilt_example_width,
            quilt_example_height,
            period,
            lag_prob_offset,
            lag_alias_offset,
            acf_offset,
            structure_grid,
            crop_w,
            crop_h,
            size_w,
            size_h,
            inv_size_w,
            inv_size_h,
            crop_period_w,
            crop_period_h,
            inv_crop_period_w,
            inv_crop_period_h,
            structure_sharpness,
            pad2,
            pyramid,
        }),
        host_layout!(GpuPeriod { u, v, ids_u, inv_u }),
        host_layout!(GpuPyramid { n_levels, filter_mode, side, pad0, levels }),
    ]
}

/// The host structs of the PCA shader (`shaders/pca.wgsl`), which also declares its own
/// `GpuQuery` (it is composed without eval.wgsl).
fn pca_host_layouts() -> Vec<HostLayout> {
    let query = host_layouts().into_iter().filter(|l| matches!(l.0, "GpuQuery" | "GpuPlane" | "PlanePoint"));
    query
        .chain([
            host_layout!(GpuPca {
                k,
                n_views,
                n_lights,
                pad0,
                coeffs,
                mean_offset,
                basis_offset,
                fitted_offset,
                views_offset,
                lights_offset,
                pad1,
                pad2,
                pad3,
            }),
            host_layout!(GpuPcaParams { n_queries, pad0, pad1, pad2, pca }),
        ])
        .collect()
}

/// Coefficient counts of the PCA shader: 3 K for K = 1, 5 (PCA-15, the paper's), 21 (the cap).
const PCA_COEFFICIENTS: [u32; 3] = [3, 15, 63];

#[test]
fn pca_shaders_validate_and_match_the_host() {
    for n in PCA_COEFFICIENTS {
        let c = shaders::pca_shader(n).unwrap();
        let m = validate(&c);
        let entries: Vec<(&str, [u32; 3])> =
            m.entry_points.iter().map(|e| (e.name.as_str(), e.workgroup_size)).collect();
        assert_eq!(entries, vec![("pca_main", [EVAL_WORKGROUP_SIZE, 1, 1])], "{n} coefficients");
        check_layouts(&m, &pca_host_layouts());
        let expected = owned_bindings(&[
            ("params", binding::PARAMS),
            ("queries", binding::QUERIES),
            ("planes", binding::PLANES),
            ("out_rgb", binding::OUT_RGB),
        ]);
        assert_eq!(bindings(&m), expected, "PCA bindings (left) vs btf_gpu::shaders::binding (right)");
    }
    assert!(shaders::pca_shader(0).is_err());
    assert!(shaders::pca_shader(65).is_err());
    // The lookup's constants are the CPU's, to the bit.
    let m = validate(&shaders::pca_shader(15).unwrap());
    assert_eq!(u32_constant(&m, "NEIGHBOURS") as usize, btf_core::lookup::NEIGHBOURS);
    assert_eq!(u32_constant(&m, "EVAL_WORKGROUP_SIZE"), EVAL_WORKGROUP_SIZE);
    for (name, cpu) in [("EXACT_ANGLE", btf_core::lookup::EXACT_ANGLE), ("F32_MAX", f32::MAX)] {
        let gpu = f32_constant(&m, name);
        assert_eq!(gpu.to_bits(), cpu.to_bits(), "{name}: WGSL {gpu:e} vs CPU {cpu:e}");
    }
}

#[test]
fn host_structs_match_naga_layout() {
    let c = shaders::eval_shader(ShaderOptions::for_width(32).unwrap());
    let m = validate(&c);
    check_layouts(&m, &host_layouts());
}

/// The triangle grid's and the hash's constants are the CPU's, to the bit
/// (`shaders/triangle_grid.wgsl`, `shaders/hash.wgsl`).
#[test]
fn synthesis_constants_match_the_cpu_bits() {
    use btf_core::synth::{hash, triangle_grid as tg};
    let m = validate(&shaders::eval_shader(ShaderOptions::for_width(32).unwrap()));
    assert_eq!(u32_constant(&m, "GOLDEN"), hash::GOLDEN);
    assert_eq!(u32_constant(&m, "SCALE_FRAC_FIXED"), tg::SCALE_FRAC_FIXED);
    use btf_core::synth::structure as st;
    assert_eq!(u32_constant(&m, "LAG_SALT"), st::LAG_SALT);
    assert_eq!(u32_constant(&m, "DUAL_SALT"), st::DUAL_SALT);
    assert_eq!(u32_constant(&m, "STRUCTURE_GRID_DUAL_SQUARE"), st::StructureGrid::DualSquare.gpu_id());
    let bits = [
        ("MIN_BLEND_VARIANCE", st::MIN_BLEND_VARIANCE),
        ("GRID_SCALE", tg::GRID_SCALE),
        ("INV_GRID_SCALE", 1.0 / tg::GRID_SCALE),
        ("TILE_RADIUS", tg::TILE_RADIUS),
        // Private on the CPU: sqrt(3) / 2 as f32.
        ("HALF_SQRT3", 0.866_025_4),
        ("GAUSS_MEAN", btf_core::synth::histogram::GAUSS_MEAN),
    ];
    for (name, cpu) in bits {
        let gpu = f32_constant(&m, name);
        assert_eq!(gpu.to_bits(), cpu.to_bits(), "{name}: WGSL {gpu:e} vs CPU {cpu:e}");
    }
}

/// Every other constant a WGSL file says must match the CPU: the parallax offset's
/// (`shaders/neural.wgsl`), the Rusinkiewicz pole rule's (`shaders/rusinkiewicz.wgsl`), the
/// plane addressing codes (`shaders/plane.wgsl`) and the concentric map's angles, to the bit.
#[test]
fn must_match_constants_are_the_cpus() {
    use btf_core::model::neural::{PARALLAX_HEIGHT_SCALE, PARALLAX_MAX_HEIGHT, PARALLAX_MIN_COS};
    use btf_core::model::plane::Addressing;
    use btf_core::rusinkiewicz::{DEGENERATE_HALF_LENGTH, POLE_SIN_THETA_H};
    let m = validate(&shaders::eval_shader(ShaderOptions::for_width(32).unwrap()));
    let bits = [
        ("PARALLAX_MIN_COS", PARALLAX_MIN_COS),
        ("PARALLAX_HEIGHT_SCALE", PARALLAX_HEIGHT_SCALE),
        ("PARALLAX_MAX_HEIGHT", PARALLAX_MAX_HEIGHT),
        ("POLE_SIN_THETA_H", POLE_SIN_THETA_H),
        ("DEGENERATE_HALF_LENGTH", DEGENERATE_HALF_LENGTH),
        ("FRAC_PI_4", std::f32::consts::FRAC_PI_4),
        ("FRAC_PI_2", std::f32::consts::FRAC_PI_2),
        ("PI", std::f32::consts::PI),
    ];
    for (name, cpu) in bits {
        let gpu = f32_constant(&m, name);
        assert_eq!(gpu.to_bits(), cpu.to_bits(), "{name}: WGSL {gpu:e} vs CPU {cpu:e}");
    }
    assert_eq!(u32_constant(&m, "ADDRESSING_WRAP"), Addressing::Wrap.gpu_code());
    assert_eq!(u32_constant(&m, "ADDRESSING_CLAMP"), Addressing::Clamp.gpu_code());
}

#[test]
fn constants_and_bindings_match_the_host() {
    let c = shaders::stage_debug_shader(ShaderOptions::for_width(32).unwrap());
    let m = validate(&c);
    assert_eq!(u32_constant(&m, "REPR_TRIPLE_PLANE"), REPR_TRIPLE_PLANE);
    assert_eq!(u32_constant(&m, "REPR_NEUMIP"), REPR_NEUMIP);
    assert_eq!(u32_constant(&m, "OUTPUT_LINEAR"), btf_core::gpu_layout::OUTPUT_LINEAR);
    assert_eq!(u32_constant(&m, "OUTPUT_RELU"), btf_core::gpu_layout::OUTPUT_RELU);
    assert_eq!(u32_constant(&m, "OUTPUT_SOFTPLUS"), btf_core::gpu_layout::OUTPUT_SOFTPLUS);
    assert_eq!(f32_constant(&m, "POLE_BLEND_TEXELS"), btf_core::model::neural::pole::POLE_BLEND_TEXELS);
    assert_eq!(u32_constant(&m, "EVAL_WORKGROUP_SIZE"), EVAL_WORKGROUP_SIZE);
    assert_eq!(u32_constant(&m, "MLP_MAX_WIDTH"), 32);
    assert_eq!(u32_constant(&m, "MLP_MAX_LAYERS") as usize, MLP_MAX_LAYERS);
    assert_eq!(u32_constant(&m, "PYRAMID_MAX_LEVELS") as usize, PYRAMID_MAX_LEVELS);
    assert_eq!(u32_constant(&m, "FILTER_LINEAR"), FILTER_LINEAR);
    assert_eq!(u32_constant(&m, "FILTER_NEAREST"), FILTER_NEAREST);
    assert_eq!(u32_constant(&m, "PLACEMENT_INSIDE"), PLACEMENT_INSIDE);
    assert_eq!(u32_constant(&m, "PLACEMENT_WRAP"), PLACEMENT_WRAP);
    let expected = [
        ("params", binding::PARAMS),
        ("queries", binding::QUERIES),
        ("planes", binding::PLANES),
        ("mlp_layers", binding::MLP_LAYERS),
        ("mlp_params", binding::MLP_PARAMS),
        ("out_rgb", binding::OUT_RGB),
        ("debug_in", binding::DEBUG_IN),
        ("debug_out", binding::DEBUG_OUT),
    ];
    assert_eq!(bindings(&m), owned_bindings(&expected), "WGSL bindings (left) vs btf_gpu::shaders::binding (right)");
    assert!(m.global_variables.iter().all(|(_, g)| g.binding.as_ref().is_none_or(|b| b.group == 0)));
}
