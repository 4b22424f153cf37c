// Feature planes in one storage buffer, and their bilinear fetch: 4 texels weighted in f32,
// never hardware filtering, so the result equals the CPU's within float rounding.
// CPU twin: crates/btf-core/src/model/plane.rs (`FeaturePlane::taps`, `FeaturePlane::fetch`).
//
// Texel (x, y) has its centre at ((x + 0.5) / width, (y + 0.5) / height). The positional plane
// wraps, the direction planes clamp to the edge.

// `Addressing::Wrap` and `Addressing::Clamp`.
const ADDRESSING_WRAP: u32 = 0u;
const ADDRESSING_CLAMP: u32 = 1u;

// Must match `GpuPlane` in crates/btf-core/src/gpu_layout.rs (16 bytes).
struct GpuPlane {
    width: u32,
    height: u32,
    channels: u32,
    // Index of the plane's first value in `planes`.
    offset: u32,
}

// Every plane's data, row-major, channels innermost (`FeaturePlane::data`).
@group(0) @binding(2) var<storage, read> planes: array<f32>;

// The four texels and weights of one bilinear fetch (`Taps`): offsets are relative to the
// plane's first value.
struct Taps {
    offsets: vec4<u32>,
    weights: vec4<f32>,
}

// i32::rem_euclid for b > 0.
fn rem_euclid(a: i32, b: i32) -> i32 {
    let r = a % b;
    return select(r, r + b, r < 0);
}

// FeaturePlane::taps: bilinear taps at plane coordinates `uv` (1 = the plane's side).
fn taps(plane: GpuPlane, uv: vec2<f32>, addressing: u32) -> Taps {
    let w = i32(plane.width);
    let h = i32(plane.height);
    let p = uv * vec2<f32>(f32(w), f32(h)) - 0.5;
    let p0 = floor(p);
    let f = p - p0;
    let ix = i32(p0.x);
    let iy = i32(p0.y);
    var x0: i32;
    var x1: i32;
    var y0: i32;
    var y1: i32;
    if addressing == ADDRESSING_WRAP {
        x0 = rem_euclid(ix, w);
        y0 = rem_euclid(iy, h);
        x1 = (x0 + 1) % w;
        y1 = (y0 + 1) % h;
    } else {
        x0 = clamp(ix, 0, w - 1);
        x1 = clamp(ix + 1, 0, w - 1);
        y0 = clamp(iy, 0, h - 1);
        y1 = clamp(iy + 1, 0, h - 1);
    }
    let c = plane.channels;
    let offsets = vec4<u32>(
        (u32(y0) * plane.width + u32(x0)) * c,
        (u32(y0) * plane.width + u32(x1)) * c,
        (u32(y1) * plane.width + u32(x0)) * c,
        (u32(y1) * plane.width + u32(x1)) * c,
    );
    let weights = vec4<f32>((1.0 - f.x) * (1.0 - f.y), f.x * (1.0 - f.y), (1.0 - f.x) * f.y, f.x * f.y);
    return Taps(offsets, weights);
}

// FeaturePlane::fetch: writes the bilinear blend of the taps into
// out[out_offset .. out_offset + channels].
fn fetch(plane: GpuPlane, t: Taps, out: ptr<function, Activation>, out_offset: u32) {
    let c = plane.channels;
    for (var ch = 0u; ch < c; ch++) {
        (*out)[out_offset + ch] = 0.0;
    }
    for (var k = 0u; k < 4u; k++) {
        let o = plane.offset + t.offsets[k];
        let w = t.weights[k];
        for (var ch = 0u; ch < c; ch++) {
            (*out)[out_offset + ch] += w * planes[o + ch];
        }
    }
}
