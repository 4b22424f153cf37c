// The neural representations: Triple Plane and NeuMIP-like, one query per invocation.
// CPU twin: crates/btf-core/src/model/neural.rs (`NeuralModel::direction_code`,
// `NeuralModel::eval_one`, `TiledPlane`).
//
// MLP inputs, in this order:
// 1. f_U at the query position (u channels), through `positional_fetch` (the plane tiled,
//    `tiled_plane_fetch`, or a synthesis method: the composer picks the definition); with a
//    parallax offset, fetched again where channel 0's height moves the view ray;
// 2. Triple Plane: f_H at the concentric-map coordinates of h, then f_D at those of d (clamp,
//    through the generated `direction_fetch_h` / `direction_fetch_d`);
//    NeuMIP-like: view.x, view.y, light.x, light.y.

// `Repr` codes: must match REPR_TRIPLE_PLANE and REPR_NEUMIP in crates/btf-core/src/gpu_layout.rs.
const REPR_TRIPLE_PLANE: u32 = 0u;
const REPR_NEUMIP: u32 = 1u;

// Must match `GpuNeural` in crates/btf-core/src/gpu_layout.rs (80 bytes).
struct GpuNeural {
    repr: u32,
    n_layers: u32,
    // OUTPUT_LINEAR, OUTPUT_RELU or OUTPUT_SOFTPLUS (mlp.wgsl).
    output: u32,
    // 1: channel 0 of f_U is a parallax height, PARALLAX_HEIGHT_SCALE texels per unit
    // (`NeuralConfig::parallax`).
    parallax: u32,
    plane_u: GpuPlane,
    plane_h: GpuPlane,
    plane_d: GpuPlane,
    // R, f_D's ring means (pole.wgsl); width 0 without the pole blend.
    ring_d: GpuPlane,
}

// `DirectionCode`: plane coordinates of h and d (Triple Plane), or view.xy and light.xy; the
// pole blend's (w, |d.xy|), w = 0 without it.
struct DirectionCode {
    a: vec2<f32>,
    b: vec2<f32>,
    ring: vec2<f32>,
}

// NeuralModel::direction_code.
fn direction_code(model: GpuNeural, view: vec3<f32>, light: vec3<f32>) -> DirectionCode {
    if model.repr == REPR_TRIPLE_PLANE {
        let hd = half_diff(view, light);
        var ring = vec2<f32>(0.0, 0.0);
        if model.ring_d.width != 0u {
            let w = ring_weight(hd.half, pole_blend_sin(model.plane_h.width));
            ring = vec2<f32>(w, ring_coord(hd.diff).x);
        }
        return DirectionCode(hemisphere_to_plane(hd.half), hemisphere_to_plane(hd.diff), ring);
    }
    return DirectionCode(view.xy, light.xy, vec2<f32>(0.0, 0.0));
}

// Must match PARALLAX_MIN_COS, PARALLAX_HEIGHT_SCALE and PARALLAX_MAX_HEIGHT in
// crates/btf-core/src/model/neural.rs: the steepest view the offset follows, texels of height
// per unit of f_U's channel 0, and the largest |channel 0| followed.
const PARALLAX_MIN_COS: f32 = 0.25;
const PARALLAX_HEIGHT_SCALE: f32 = 32.0;
const PARALLAX_MAX_HEIGHT: f32 = 32.0;

// parallax_slope: texels the fetch moves per unit of channel 0.
fn parallax_slope(view: vec3<f32>) -> vec2<f32> {
    return PARALLAX_HEIGHT_SCALE * view.xy / max(view.z, PARALLAX_MIN_COS);
}

// TiledPlane::fetch: the example plane repeated; only the fraction of the position matters,
// so the result is exact at any distance.
fn tiled_plane_fetch(plane_u: GpuPlane, pos: PlanePoint, out: ptr<function, Activation>, out_offset: u32) {
    fetch(plane_u, taps(plane_u, pos.frac, ADDRESSING_WRAP), out, out_offset);
}

// NeuralModel::eval_one: one query -> RGB.
fn neural_eval_one(model: GpuNeural, pos: PlanePoint, footprint: f32, view: vec3<f32>, light: vec3<f32>) -> vec3<f32> {
    var input: Activation;
    positional_fetch(model.plane_u, pos, footprint, &input, 0u);
    if model.parallax != 0u {
        // parallax_shift: channel 0 along the slope, in example widths and heights.
        let size = vec2<f32>(f32(model.plane_u.width), f32(model.plane_u.height));
        let height = clamp(input[0], -PARALLAX_MAX_HEIGHT, PARALLAX_MAX_HEIGHT);
        let shift = height * parallax_slope(view) / size;
        positional_fetch(model.plane_u, plane_point_offset(pos, shift), footprint, &input, 0u);
    }
    let code = direction_code(model, view, light);
    let cu = model.plane_u.channels;
    if model.repr == REPR_TRIPLE_PLANE {
        let cd = model.plane_h.channels;
        // Generated (crates/btf-gpu/src/shaders.rs): the exact 4-tap `fetch` with clamped
        // taps, or the hardware-filtered `plane_texture_fetch` (`FetchPath`).
        direction_fetch_h(model.plane_h, code.a, &input, cu);
        direction_fetch_d(model.plane_d, code.b, &input, cu + cd);
        if code.ring.x > 0.0 {
            let t = taps(model.ring_d, vec2<f32>(code.ring.y, 0.5), ADDRESSING_CLAMP);
            blend_ring(model.ring_d, t, code.ring.x, &input, cu + cd);
        }
    } else {
        input[cu] = code.a.x;
        input[cu + 1u] = code.a.y;
        input[cu + 2u] = code.b.x;
        input[cu + 3u] = code.b.y;
    }
    // Generated (crates/btf-gpu/src/shaders.rs): the f32 `mlp_eval_one` or `int8_eval_one`.
    mlp_eval(&input, model.n_layers, model.output);
    return vec3<f32>(input[0], input[1], input[2]);
}
