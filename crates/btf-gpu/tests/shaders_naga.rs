//! CPU-only checks of every composed shader: naga parses and validates it (all validation flags,
//! all capabilities), and each host struct of `btf_core::gpu_layout` has the size and member
//! offsets of its WGSL twin; constants and bindings shared with the host agree.

use std::mem::{offset_of, size_of};

use btf_core::gpu_layout::{
    FILTER_LINEAR, FILTER_NEAREST, GpuEvalParams, GpuLayer, GpuMlpLayers, GpuNeural, GpuPca, GpuPcaParams, GpuPlane,
    GpuPlanePoint, GpuPyramid, GpuQuery, GpuSynth, MLP_MAX_LAYERS, PLACEMENT_INSIDE, PLACEMENT_WRAP,
    PYRAMID_MAX_LEVELS, REPR_NEUMIP, REPR_TRIPLE_PLANE,
};
use btf_gpu::shaders::{self, Composed, EVAL_WORKGROUP_SIZE, PositionalSource, ShaderOptions, binding};
use naga::valid::{Capabilities, ValidationFlags, Validator};

/// Widths that cover the granule rounding, the default model and the cap.
const WIDTHS: [u32; 3] = [3, 32, 256];

/// Parses and validates, or panics with naga's report and the `shaders/` file and line.
fn validate(c: &Composed) -> naga::Module {
    let located = |loc: Option<naga::SourceLocation>| {
        loc.and_then(|l| c.locate(l.line_number as usize))
            .map(|(file, line)| format!("at {file}:{line}"))
            .unwrap_or_else(|| "(no location)".into())
    };
    let module = match naga::front::wgsl::parse_str(&c.source) {
        Ok(m) => m,
        Err(e) => {
            panic!("{}: WGSL parse error {}\n{}", c.label, located(e.location(&c.source)), e.emit_to_string(&c.source))
        }
    };
    if let Err(e) = Validator::new(ValidationFlags::all(), Capabilities::all()).validate(&module) {
        panic!(
            "{}: naga validation error {}\n{}",
            c.label,
            located(e.location(&c.source)),
            e.emit_to_string(&c.source)
        );
    }
    module
}

fn composed() -> Vec<Composed> {
    WIDTHS
        .iter()
        .flat_map(|&w| PositionalSource::ALL.map(|p| (w, p)))
        .flat_map(|(w, positional)| {
            let o = ShaderOptions { positional, ..ShaderOptions::for_width(w).unwrap() };
            [shaders::eval_shader(o), shaders::stage_debug_shader(o)]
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

/// A WGSL struct name, the host twin's size, and its member names and byte offsets in
/// declaration order.
type HostLayout = (&'static str, usize, Vec<(&'static str, usize)>);

fn host_layouts() -> Vec<HostLayout> {
    vec![
        (
            "PlanePoint",
            size_of::<GpuPlanePoint>(),
            vec![("cell", offset_of!(GpuPlanePoint, cell)), ("frac", offset_of!(GpuPlanePoint, frac))],
        ),
        (
            "GpuQuery",
            size_of::<GpuQuery>(),
            vec![
                ("pos", offset_of!(GpuQuery, pos)),
                ("view", offset_of!(GpuQuery, view)),
                ("light", offset_of!(GpuQuery, light)),
            ],
        ),
        (
            "GpuPlane",
            size_of::<GpuPlane>(),
            vec![
                ("width", offset_of!(GpuPlane, width)),
                ("height", offset_of!(GpuPlane, height)),
                ("channels", offset_of!(GpuPlane, channels)),
                ("offset", offset_of!(GpuPlane, offset)),
            ],
        ),
        (
            "GpuLayer",
            size_of::<GpuLayer>(),
            vec![
                ("n_in", offset_of!(GpuLayer, n_in)),
                ("n_out", offset_of!(GpuLayer, n_out)),
                ("weight_offset", offset_of!(GpuLayer, weight_offset)),
                ("bias_offset", offset_of!(GpuLayer, bias_offset)),
            ],
        ),
        ("GpuMlpLayers", size_of::<GpuMlpLayers>(), vec![("layers", offset_of!(GpuMlpLayers, layers))]),
        (
            "GpuNeural",
            size_of::<GpuNeural>(),
            vec![
                ("repr", offset_of!(GpuNeural, repr)),
                ("n_layers", offset_of!(GpuNeural, n_layers)),
                ("output_relu", offset_of!(GpuNeural, output_relu)),
                ("pad0", offset_of!(GpuNeural, pad0)),
                ("plane_u", offset_of!(GpuNeural, plane_u)),
                ("plane_h", offset_of!(GpuNeural, plane_h)),
                ("plane_d", offset_of!(GpuNeural, plane_d)),
            ],
        ),
        (
            "GpuEvalParams",
            size_of::<GpuEvalParams>(),
            vec![
                ("n_queries", offset_of!(GpuEvalParams, n_queries)),
                ("pad0", offset_of!(GpuEvalParams, pad0)),
                ("pad1", offset_of!(GpuEvalParams, pad1)),
                ("pad2", offset_of!(GpuEvalParams, pad2)),
                ("model", offset_of!(GpuEvalParams, model)),
                ("synth", offset_of!(GpuEvalParams, synth)),
            ],
        ),
        (
            "GpuSynth",
            size_of::<GpuSynth>(),
            vec![
                ("seed", offset_of!(GpuSynth, seed)),
                ("placement", offset_of!(GpuSynth, placement)),
                ("channels", offset_of!(GpuSynth, channels)),
                ("lut_width", offset_of!(GpuSynth, lut_width)),
                ("lut_rows", offset_of!(GpuSynth, lut_rows)),
                ("lut_offset", offset_of!(GpuSynth, lut_offset)),
                ("mean_offset", offset_of!(GpuSynth, mean_offset)),
                ("basis_offset", offset_of!(GpuSynth, basis_offset)),
                ("hex_contrast", offset_of!(GpuSynth, hex_contrast)),
                ("hex_rotation", offset_of!(GpuSynth, hex_rotation)),
                ("hex_falloff", offset_of!(GpuSynth, hex_falloff)),
                ("hex_exponent", offset_of!(GpuSynth, hex_exponent)),
                ("importance_min", offset_of!(GpuSynth, importance_min)),
                ("importance_max", offset_of!(GpuSynth, importance_max)),
                ("quilt_example_width", offset_of!(GpuSynth, quilt_example_width)),
                ("quilt_example_height", offset_of!(GpuSynth, quilt_example_height)),
                ("pyramid", offset_of!(GpuSynth, pyramid)),
            ],
        ),
        (
            "GpuPyramid",
            size_of::<GpuPyramid>(),
            vec![
                ("n_levels", offset_of!(GpuPyramid, n_levels)),
                ("filter_mode", offset_of!(GpuPyramid, filter_mode)),
                ("side", offset_of!(GpuPyramid, side)),
                ("pad0", offset_of!(GpuPyramid, pad0)),
                ("levels", offset_of!(GpuPyramid, levels)),
            ],
        ),
    ]
}

/// The host structs of the PCA shader (`shaders/pca.wgsl`), which also declares its own
/// `GpuQuery` (it is composed without eval.wgsl).
fn pca_host_layouts() -> Vec<HostLayout> {
    let query = host_layouts().into_iter().filter(|l| matches!(l.0, "GpuQuery" | "GpuPlane" | "PlanePoint"));
    query
        .chain([
            (
                "GpuPca",
                size_of::<GpuPca>(),
                vec![
                    ("k", offset_of!(GpuPca, k)),
                    ("n_views", offset_of!(GpuPca, n_views)),
                    ("n_lights", offset_of!(GpuPca, n_lights)),
                    ("pad0", offset_of!(GpuPca, pad0)),
                    ("coeffs", offset_of!(GpuPca, coeffs)),
                    ("mean_offset", offset_of!(GpuPca, mean_offset)),
                    ("basis_offset", offset_of!(GpuPca, basis_offset)),
                    ("fitted_offset", offset_of!(GpuPca, fitted_offset)),
                    ("views_offset", offset_of!(GpuPca, views_offset)),
                    ("lights_offset", offset_of!(GpuPca, lights_offset)),
                    ("pad1", offset_of!(GpuPca, pad1)),
                    ("pad2", offset_of!(GpuPca, pad2)),
                    ("pad3", offset_of!(GpuPca, pad3)),
                ],
            ),
            (
                "GpuPcaParams",
                size_of::<GpuPcaParams>(),
                vec![
                    ("n_queries", offset_of!(GpuPcaParams, n_queries)),
                    ("pad0", offset_of!(GpuPcaParams, pad0)),
                    ("pad1", offset_of!(GpuPcaParams, pad1)),
                    ("pad2", offset_of!(GpuPcaParams, pad2)),
                    ("pca", offset_of!(GpuPcaParams, pca)),
                ],
            ),
        ])
        .collect()
}

/// Coefficient counts of the PCA shader: 3 K for K = 1, 5 (PCA-15, the seed's), 21 (the cap).
const PCA_COEFFICIENTS: [u32; 3] = [3, 15, 63];

#[test]
fn pca_shaders_validate_and_match_the_host() {
    for n in PCA_COEFFICIENTS {
        let c = shaders::pca_shader(n).unwrap();
        let m = validate(&c);
        let entries: Vec<(&str, [u32; 3])> =
            m.entry_points.iter().map(|e| (e.name.as_str(), e.workgroup_size)).collect();
        assert_eq!(entries, vec![("pca_main", [EVAL_WORKGROUP_SIZE, 1, 1])], "{n} coefficients");
        check_layouts(&m, pca_host_layouts());
        let mut found: Vec<(String, u32)> = m
            .global_variables
            .iter()
            .filter_map(|(_, g)| g.binding.as_ref().map(|b| (g.name.clone().unwrap_or_default(), b.binding)))
            .collect();
        found.sort_by_key(|(_, b)| *b);
        let expected: Vec<(String, u32)> = [
            ("params", binding::PARAMS),
            ("queries", binding::QUERIES),
            ("planes", binding::PLANES),
            ("out_rgb", binding::OUT_RGB),
        ]
        .iter()
        .map(|(n, b)| (n.to_string(), *b))
        .collect();
        assert_eq!(found, expected, "PCA bindings (left) vs btf_gpu::shaders::binding (right)");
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
    check_layouts(&m, host_layouts());
}

/// Each host layout's size and members against the struct of that name in `m`.
fn check_layouts(m: &naga::Module, layouts: Vec<HostLayout>) {
    for (name, size, members) in layouts {
        let ty = m
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no struct {name} in the composed shader"))
            .1;
        let naga::TypeInner::Struct { members: wgsl, span } = &ty.inner else {
            panic!("{name} is not a struct");
        };
        assert_eq!(*span as usize, size, "{name}: naga span {span} bytes, host struct {size} bytes");
        let wgsl: Vec<(&str, usize)> =
            wgsl.iter().map(|m| (m.name.as_deref().unwrap_or("?"), m.offset as usize)).collect();
        assert_eq!(wgsl, members, "{name}: WGSL members (left) vs host members (right), name and byte offset");
    }
}

fn u32_constant(m: &naga::Module, name: &str) -> u32 {
    let (_, c) = m
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no constant {name}"));
    match m.global_expressions[c.init] {
        naga::Expression::Literal(naga::Literal::U32(v)) => v,
        ref e => panic!("{name} is {e:?}, not a u32 literal"),
    }
}

fn f32_constant(m: &naga::Module, name: &str) -> f32 {
    let (_, c) = m
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no constant {name}"));
    match m.global_expressions[c.init] {
        naga::Expression::Literal(naga::Literal::F32(v)) => v,
        ref e => panic!("{name} is {e:?}, not an f32 literal"),
    }
}

/// The triangle grid's and the hash's constants are the CPU's, to the bit
/// (`shaders/triangle_grid.wgsl`, `shaders/hash.wgsl`).
#[test]
fn synthesis_constants_match_the_cpu_bits() {
    use btf_core::synth::{hash, triangle_grid as tg};
    let m = validate(&shaders::eval_shader(ShaderOptions::for_width(32).unwrap()));
    assert_eq!(u32_constant(&m, "GOLDEN"), hash::GOLDEN);
    assert_eq!(u32_constant(&m, "SCALE_FRAC_FIXED"), tg::SCALE_FRAC_FIXED);
    let bits = [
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

#[test]
fn constants_and_bindings_match_the_host() {
    let c = shaders::stage_debug_shader(ShaderOptions::for_width(32).unwrap());
    let m = validate(&c);
    assert_eq!(u32_constant(&m, "REPR_TRIPLE_PLANE"), REPR_TRIPLE_PLANE);
    assert_eq!(u32_constant(&m, "REPR_NEUMIP"), REPR_NEUMIP);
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
    let mut found: Vec<(String, u32)> = m
        .global_variables
        .iter()
        .filter_map(|(_, g)| g.binding.as_ref().map(|b| (g.name.clone().unwrap_or_default(), b.binding)))
        .collect();
    found.sort_by_key(|(_, b)| *b);
    let expected: Vec<(String, u32)> = expected.iter().map(|(n, b)| (n.to_string(), *b)).collect();
    assert_eq!(found, expected, "WGSL bindings (left) vs btf_gpu::shaders::binding (right)");
    assert!(m.global_variables.iter().all(|(_, g)| g.binding.as_ref().is_none_or(|b| b.group == 0)));
}
