//! CPU-only checks of the renderer's shaders (`shaders/gbuffer.wgsl`, `shaders/shade.wgsl`
//! composed for every positional source, `shaders/tonemap.wgsl`): naga parses and validates
//! them with every flag, the host structs of `btf_core::render` have the sizes and member
//! offsets of their WGSL twins, and the constants and bindings agree with the host.

use std::mem::{offset_of, size_of};

use btf_core::render::{GpuGBufferParams, GpuShadeParams, LIGHT_DIRECTIONAL, LIGHT_POINT};
use btf_gpu::shaders::{
    self, Composed, PositionalSource, RENDER_WORKGROUP_SIDE, ShaderOptions, binding, render_binding,
};
use naga::valid::{Capabilities, ValidationFlags, Validator};

/// Parses and validates, or panics with naga's report and the `shaders/` file and line.
fn validate(c: &Composed) -> naga::Module {
    let located = |loc: Option<naga::SourceLocation>| {
        loc.and_then(|l| c.locate(l.line_number as usize))
            .map(|(file, line)| format!("at {file}:{line}"))
            .unwrap_or_else(|| "(no location)".into())
    };
    let module = naga::front::wgsl::parse_str(&c.source).unwrap_or_else(|e| {
        panic!("{}: WGSL parse error {}\n{}", c.label, located(e.location(&c.source)), e.emit_to_string(&c.source))
    });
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

fn struct_layout(m: &naga::Module, name: &str) -> (usize, Vec<(String, usize)>) {
    let ty =
        m.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("no struct {name}")).1;
    let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("{name} is not a struct") };
    (*span as usize, members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize)).collect())
}

fn u32_constant(m: &naga::Module, name: &str) -> u32 {
    let (_, c) =
        m.constants.iter().find(|(_, c)| c.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("no {name}"));
    match m.global_expressions[c.init] {
        naga::Expression::Literal(naga::Literal::U32(v)) => v,
        ref e => panic!("{name} is {e:?}, not a u32 literal"),
    }
}

fn bindings(m: &naga::Module) -> Vec<(String, u32)> {
    let mut b: Vec<(String, u32)> = m
        .global_variables
        .iter()
        .filter_map(|(_, g)| g.binding.as_ref().map(|b| (g.name.clone().unwrap_or_default(), b.binding)))
        .collect();
    b.sort_by_key(|(_, n)| *n);
    b
}

fn owned(v: &[(&str, usize)]) -> Vec<(String, usize)> {
    v.iter().map(|(n, o)| (n.to_string(), *o)).collect()
}

#[test]
fn gbuffer_shader_validates_and_matches_the_host() {
    let m = validate(&shaders::gbuffer_shader());
    let entries: Vec<&str> = m.entry_points.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(entries, ["gbuffer_vs", "gbuffer_fs"]);
    assert_eq!(
        struct_layout(&m, "GpuGBufferParams"),
        (
            size_of::<GpuGBufferParams>(),
            owned(&[
                ("view_proj", offset_of!(GpuGBufferParams, view_proj)),
                ("eye", offset_of!(GpuGBufferParams, eye)),
                ("light", offset_of!(GpuGBufferParams, light)),
                ("light_kind", offset_of!(GpuGBufferParams, light_kind)),
                ("uv_scale", offset_of!(GpuGBufferParams, uv_scale)),
                ("pad0", offset_of!(GpuGBufferParams, pad0)),
                ("pad1", offset_of!(GpuGBufferParams, pad1)),
            ])
        )
    );
    assert_eq!(u32_constant(&m, "LIGHT_DIRECTIONAL"), LIGHT_DIRECTIONAL);
    assert_eq!(u32_constant(&m, "LIGHT_POINT"), LIGHT_POINT);
    assert_eq!(bindings(&m), [("gbuffer_params".to_string(), 0)]);
}

fn shade_params_layout() -> (usize, Vec<(String, usize)>) {
    (
        size_of::<GpuShadeParams>(),
        owned(&[
            ("width", offset_of!(GpuShadeParams, width)),
            ("height", offset_of!(GpuShadeParams, height)),
            ("exposure", offset_of!(GpuShadeParams, exposure)),
            ("pad0", offset_of!(GpuShadeParams, pad0)),
            ("color", offset_of!(GpuShadeParams, color)),
        ]),
    )
}

#[test]
fn shade_shader_validates_for_every_positional_source() {
    for positional in PositionalSource::ALL {
        for width in [3, 32, 256] {
            let o = ShaderOptions { positional, ..ShaderOptions::for_width(width).unwrap() };
            let m = validate(&shaders::shade_shader(o));
            let e = m.entry_points.iter().find(|e| e.name == "shade_main").expect("shade_main");
            assert_eq!(e.workgroup_size, [RENDER_WORKGROUP_SIDE, RENDER_WORKGROUP_SIDE, 1]);
            assert_eq!(u32_constant(&m, "RENDER_WORKGROUP_SIDE"), RENDER_WORKGROUP_SIDE);
            assert_eq!(struct_layout(&m, "GpuShadeParams"), shade_params_layout());
            let b = bindings(&m);
            for (name, n) in [
                ("params", binding::PARAMS),
                ("planes", binding::PLANES),
                ("mlp_layers", binding::MLP_LAYERS),
                ("mlp_params", binding::MLP_PARAMS),
                ("shade_params", render_binding::SHADE_PARAMS),
                ("gbuffer_pos", render_binding::GBUFFER_POS),
                ("gbuffer_view", render_binding::GBUFFER_VIEW),
                ("gbuffer_light", render_binding::GBUFFER_LIGHT),
                ("hdr_out", render_binding::HDR_OUT),
            ] {
                assert!(b.contains(&(name.to_string(), n)), "{positional:?}: {name} not at binding {n}: {b:?}");
            }
        }
    }
}

#[test]
fn tonemap_shader_validates_and_matches_the_host() {
    let m = validate(&shaders::tonemap_shader());
    let e = m.entry_points.iter().find(|e| e.name == "tonemap_main").expect("tonemap_main");
    assert_eq!(e.workgroup_size, [RENDER_WORKGROUP_SIDE, RENDER_WORKGROUP_SIDE, 1]);
    assert_eq!(u32_constant(&m, "TONEMAP_WORKGROUP_SIDE"), RENDER_WORKGROUP_SIDE);
    assert_eq!(struct_layout(&m, "GpuShadeParams"), shade_params_layout());
    assert_eq!(
        bindings(&m),
        [("tonemap_params".to_string(), 0), ("hdr_in".to_string(), 1), ("ldr_out".to_string(), 2)]
    );
}
