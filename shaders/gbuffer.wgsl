// The G-buffer pass: rasterises the mesh and writes, per pixel, the BTF query the shading
// pass evaluates (position on the plane, footprint, local view and light, light scale).
// CPU twin: crates/btf-core/src/render/mod.rs (`gbuffer_texel`, `fallback_tangent`); host
// side crates/btf-gpu/src/renderer.rs. Composed after shaders/position.wgsl.

// `GpuGBufferParams::light_kind`: must match LIGHT_DIRECTIONAL and LIGHT_POINT in
// crates/btf-core/src/render/mod.rs.
const LIGHT_DIRECTIONAL: u32 = 0u;
const LIGHT_POINT: u32 = 1u;

// Must match `GpuGBufferParams` in crates/btf-core/src/render/mod.rs (112 bytes).
struct GpuGBufferParams {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    // Directional: unit direction towards the light; point: its position.
    light: vec4<f32>,
    light_kind: u32,
    uv_scale: f32,
    pad0: u32,
    pad1: u32,
}

// `gbuffer_params: GpuGBufferParams` is declared by the composer (crates/btf-gpu/src/shaders.rs):
// group 0 binding 0 in the G-buffer pass, group 1 binding 0 in the forward pass.

// `GpuVertex` in crates/btf-core/src/render/mod.rs (48 bytes a vertex).
struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) tangent: vec4<f32>,
    @location(3) uv: vec2<f32>,
}

// `SurfacePoint`: what the fragment shader gets, interpolated.
struct SurfacePoint {
    @builtin(position) clip: vec4<f32>,
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) tangent: vec4<f32>,
    @location(3) uv: vec2<f32>,
}

@vertex
fn gbuffer_vs(v: VertexIn) -> SurfacePoint {
    var s: SurfacePoint;
    s.clip = gbuffer_params.view_proj * vec4<f32>(v.position, 1.0);
    s.position = v.position;
    s.normal = v.normal;
    s.tangent = v.tangent;
    s.uv = v.uv;
    return s;
}

// `GpuGBufferTexel` in crates/btf-core/src/render/mod.rs: three RGBA32 targets.
struct GBufferTexel {
    // cell.x, cell.y (i32 bits), frac.x, frac.y (f32 bits).
    @location(0) pos: vec4<u32>,
    // Local view, footprint (the clear value -1 marks uncovered pixels).
    @location(1) view: vec4<f32>,
    // Local light, light scale.
    @location(2) light: vec4<f32>,
}

// fallback_tangent: a tangent orthogonal to n when the interpolated one is parallel to it.
fn fallback_tangent(n: vec3<f32>) -> vec3<f32> {
    var a = vec3<f32>(0.0, 1.0, 0.0);
    if abs(n.x) < 0.9 {
        a = vec3<f32>(1.0, 0.0, 0.0);
    }
    return normalize(a - n * dot(n, a));
}

// gbuffer_texel: the BTF query of the surface point this pixel sees, `footprint` example widths
// per pixel (taken where control flow is uniform, see gbuffer_fs).
fn surface_query(s: SurfacePoint, footprint: f32) -> GBufferTexel {
    let uvs = s.uv * gbuffer_params.uv_scale;
    let n = normalize(s.normal);
    let t0 = s.tangent.xyz - n * dot(n, s.tangent.xyz);
    var t = fallback_tangent(n);
    if dot(t0, t0) > 1e-12 {
        t = normalize(t0);
    }
    var w = 1.0;
    if s.tangent.w < 0.0 {
        w = -1.0;
    }
    let b = cross(n, t) * w;
    let v = normalize(gbuffer_params.eye.xyz - s.position);
    var l = normalize(gbuffer_params.light.xyz);
    var light_scale = 1.0;
    if gbuffer_params.light_kind == LIGHT_POINT {
        let d = gbuffer_params.light.xyz - s.position;
        let r2 = max(dot(d, d), 1e-12);
        l = d / sqrt(r2);
        light_scale = 1.0 / r2;
    }
    let pos = plane_point_new(vec2<i32>(0, 0), uvs);
    var o: GBufferTexel;
    o.pos = vec4<u32>(bitcast<vec2<u32>>(pos.cell), bitcast<vec2<u32>>(pos.frac));
    o.view = vec4<f32>(dot(v, t), dot(v, b), dot(v, n), footprint);
    o.light = vec4<f32>(dot(l, t), dot(l, b), dot(l, n), light_scale);
    return o;
}

// Example widths per pixel: the longer screen-axis derivative of uv * uv_scale (in uniform
// control flow).
fn surface_footprint(s: SurfacePoint) -> f32 {
    let uvs = s.uv * gbuffer_params.uv_scale;
    return max(length(dpdxFine(uvs)), length(dpdyFine(uvs)));
}

@fragment
fn gbuffer_fs(s: SurfacePoint) -> GBufferTexel {
    return surface_query(s, surface_footprint(s));
}
