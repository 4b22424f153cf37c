// The forward path: the whole BTF query (synthesis, fetches, MLP) in the fragment shader of the
// mesh's own draw, one function a user's pipeline can call (`btf_radiance`). CPU twin: the same
// rule as the deferred path, `gbuffer_texel` then `shade` in crates/btf-core/src/render/mod.rs;
// host side crates/btf-gpu/src/forward.rs (`forward_layout`, `ForwardMaterial`) and
// crates/btf-gpu/src/renderer.rs (`RenderPath::Forward`).
//
// Composed after the evaluator's files, shaders/shade.wgsl and shaders/gbuffer.wgsl
// (`shaders::forward_shader`). Bindings (the material's, group 0, visible to the fragment stage;
// numbers from `btf_gpu::shaders::binding` and `render_binding`):
//   0  params: GpuEvalParams (uniform)      the model's shape and the synthesis data
//   2  planes: array<f32> (storage, read)   every feature plane (and the synthesis example)
//   3  mlp_layers: GpuMlpLayers (uniform)   the MLP's layer table
//   4  mlp_params                          weights and biases (int8: codes, biases, scales):
//      uniform array<vec4<f32>, N> where they fit in 64 KiB (the seed's decoder: 12 KiB), else
//      storage array<f32> (`ForwardMaterial::mlp_params`, `btf_gpu::MlpParams`)
//   8  planes_f16: array<u32> (storage)     the planes in binary16 (f16 precision only)
//   16 shade_params: GpuShadeParams (uniform)  the light's colour
// and the scene's, group 1 binding 0: gbuffer_params: GpuGBufferParams (view_proj, eye, light,
// uv scale), the vertex and fragment stages.

// The radiance the material sends along `view` under unit light from `light` (both in the
// surface's tangent frame) at plane point `pos`, `footprint` example widths per pixel: black
// below the horizon, as `GBufferTexel::lit` and `shade` on the CPU.
fn btf_radiance(pos: PlanePoint, footprint: f32, view: vec3<f32>, light: vec3<f32>) -> vec3<f32> {
    if view.z > 0.0 && light.z > 0.0 {
        return neural_eval_one(params.model, pos, footprint, view, light);
    }
    return vec3<f32>(0.0);
}

@fragment
fn forward_fs(s: SurfacePoint) -> @location(0) vec4<f32> {
    let q = surface_query(s, surface_footprint(s));
    let pos = PlanePoint(bitcast<vec2<i32>>(q.pos.xy), bitcast<vec2<f32>>(q.pos.zw));
    let rgb = btf_radiance(pos, q.view.w, q.view.xyz, q.light.xyz) * shade_params.color.xyz * q.light.w;
    return vec4<f32>(rgb, 1.0);
}
