//! CPU-only checks of the renderer's shaders (`shaders/gbuffer.wgsl`, `shaders/shade.wgsl`
//! composed for every positional source, `shaders/tonemap.wgsl`): naga parses and validates
//! them with every flag, the host structs of `btf_core::render` have the sizes and member
//! offsets of their WGSL twins, and the constants and bindings agree with the host.

use crate::common::{HostLayout, bindings, check_layouts, host_layout, owned_bindings, u32_constant, validate};
use btf_core::render::{GpuGBufferParams, GpuShadeParams, LIGHT_DIRECTIONAL, LIGHT_POINT};
use btf_gpu::shaders::{
    self, MlpParams, PositionalSource, RENDER_WORKGROUP_SIDE, ShaderOptions, binding, render_binding,
};

/// Where the renderer and a forward material read the MLP's weights: a storage buffer, and the
/// uniform array they use by default where the weights fit (the default decoder's 753 vec4s).
const MEMORIES: [MlpParams; 2] = [MlpParams::Storage, MlpParams::Uniform { vec4s: 753 }];

#[test]
fn gbuffer_shader_validates_and_matches_the_host() {
    let m = validate(&shaders::gbuffer_shader());
    let entries: Vec<&str> = m.entry_points.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(entries, ["gbuffer_vs", "gbuffer_fs"]);
    check_layouts(&m, &[host_layout!(GpuGBufferParams { view_proj, eye, light, light_kind, uv_scale, pad0, pad1 })]);
    assert_eq!(u32_constant(&m, "LIGHT_DIRECTIONAL"), LIGHT_DIRECTIONAL);
    assert_eq!(u32_constant(&m, "LIGHT_POINT"), LIGHT_POINT);
    assert_eq!(bindings(&m), owned_bindings(&[("gbuffer_params", 0)]));
}

fn shade_params_layout() -> HostLayout {
    host_layout!(GpuShadeParams { width, height, exposure, pad0, color })
}

#[test]
fn shade_shader_validates_for_every_positional_source() {
    for (positional, mlp_params) in PositionalSource::ALL.into_iter().flat_map(|p| MEMORIES.map(|m| (p, m))) {
        for width in [3, 32, 256] {
            let o = ShaderOptions { positional, mlp_params, ..ShaderOptions::for_width(width).unwrap() };
            let m = validate(&shaders::shade_shader(o));
            let e = m.entry_points.iter().find(|e| e.name == "shade_main").expect("shade_main");
            assert_eq!(e.workgroup_size, [RENDER_WORKGROUP_SIDE, RENDER_WORKGROUP_SIDE, 1]);
            assert_eq!(u32_constant(&m, "RENDER_WORKGROUP_SIDE"), RENDER_WORKGROUP_SIDE);
            check_layouts(&m, &[shade_params_layout()]);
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

/// The forward path's shader for every positional source and both MLP arithmetics: its entry
/// points, the material's bindings in group 0 (the numbers `shaders/forward.wgsl` documents and
/// `forward_layout` binds; `planes_f16` is declared for f16 planes only) and the scene's uniforms alone in group 1.
#[test]
fn forward_shader_validates_with_the_documented_bindings() {
    for (positional, mlp_params) in PositionalSource::ALL.into_iter().flat_map(|p| MEMORIES.map(|m| (p, m))) {
        for mlp in [btf_core::model::mlp::MlpArith::F32, btf_core::model::mlp::MlpArith::Int8] {
            let o = ShaderOptions { positional, mlp, mlp_params, ..ShaderOptions::for_width(32).unwrap() };
            let m = validate(&shaders::forward_shader(o));
            for entry in ["gbuffer_vs", "forward_fs"] {
                assert!(m.entry_points.iter().any(|e| e.name == entry), "{positional:?}: no {entry}");
            }
            let groups: Vec<(String, u32, u32)> = m
                .global_variables
                .iter()
                .filter_map(|(_, g)| {
                    g.binding.as_ref().map(|b| (g.name.clone().unwrap_or_default(), b.group, b.binding))
                })
                .collect();
            for (name, group, n) in [
                ("params", 0, binding::PARAMS),
                ("planes", 0, binding::PLANES),
                ("mlp_layers", 0, binding::MLP_LAYERS),
                ("mlp_params", 0, binding::MLP_PARAMS),
                ("shade_params", 0, render_binding::SHADE_PARAMS),
                ("gbuffer_params", 1, 0),
            ] {
                assert!(
                    groups.contains(&(name.to_string(), group, n)),
                    "{positional:?}: {name} not at ({group}, {n}): {groups:?}"
                );
            }
            assert_eq!(groups.iter().filter(|(_, g, _)| *g == 1).count(), 1, "group 1 is the scene's: {groups:?}");
        }
    }
}

#[test]
fn tonemap_shader_validates_and_matches_the_host() {
    let m = validate(&shaders::tonemap_shader());
    let e = m.entry_points.iter().find(|e| e.name == "tonemap_main").expect("tonemap_main");
    assert_eq!(e.workgroup_size, [RENDER_WORKGROUP_SIDE, RENDER_WORKGROUP_SIDE, 1]);
    assert_eq!(u32_constant(&m, "TONEMAP_WORKGROUP_SIDE"), RENDER_WORKGROUP_SIDE);
    check_layouts(&m, &[shade_params_layout()]);
    assert_eq!(bindings(&m), owned_bindings(&[("tonemap_params", 0), ("hdr_in", 1), ("ldr_out", 2)]));
}
