// The shading pass: one pixel per invocation, the G-buffer's query through the model (any
// positional source the evaluator composes: `positional_fetch`) times the light.
// CPU twin: `shade` / `shade_batch` in crates/btf-core/src/render/mod.rs; host side
// crates/btf-gpu/src/renderer.rs. Composed after the evaluator's files (shaders/eval.wgsl's
// `params: GpuEvalParams` carries the model and the synthesis data).

// Must match `GpuShadeParams` in crates/btf-core/src/render/mod.rs (32 bytes).
struct GpuShadeParams {
    width: u32,
    height: u32,
    exposure: f32,
    pad0: u32,
    // The light's RGB irradiance (directional) or intensity (point).
    color: vec4<f32>,
}

// Bindings: must match `btf_gpu::shaders::render_binding`.
@group(0) @binding(16) var<uniform> shade_params: GpuShadeParams;
@group(0) @binding(17) var gbuffer_pos: texture_2d<u32>;
@group(0) @binding(18) var gbuffer_view: texture_2d<f32>;
@group(0) @binding(19) var gbuffer_light: texture_2d<f32>;
@group(0) @binding(20) var hdr_out: texture_storage_2d<rgba32float, write>;

// Must match RENDER_WORKGROUP_SIDE in crates/btf-gpu/src/shaders.rs.
const RENDER_WORKGROUP_SIDE: u32 = 8u;

@compute @workgroup_size(RENDER_WORKGROUP_SIDE, RENDER_WORKGROUP_SIDE)
fn shade_main(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= shade_params.width || id.y >= shade_params.height {
        return;
    }
    let p = vec2<i32>(id.xy);
    let pos_bits = textureLoad(gbuffer_pos, p, 0);
    let view = textureLoad(gbuffer_view, p, 0);
    let light = textureLoad(gbuffer_light, p, 0);
    var rgb = vec3<f32>(0.0);
    // GBufferTexel::lit: covered (footprint >= 0), view and light above the horizon.
    if view.w >= 0.0 && view.z > 0.0 && light.z > 0.0 {
        let pos = PlanePoint(bitcast<vec2<i32>>(pos_bits.xy), bitcast<vec2<f32>>(pos_bits.zw));
        rgb = neural_eval_one(params.model, pos, view.w, view.xyz, light.xyz) * shade_params.color.xyz * light.w;
    }
    textureStore(hdr_out, p, vec4<f32>(rgb, 1.0));
}
