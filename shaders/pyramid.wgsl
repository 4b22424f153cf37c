// Prefiltered levels of a plane (a mip pyramid) and trilinear or nearest fetches from it.
// CPU twin: crates/btf-core/src/synth/pyramid.rs (`Pyramid::lod`, `Pyramid::fetch`); host
// layout `GpuPyramid` in crates/btf-core/src/gpu_layout.rs. The levels are planes in `planes`
// (exact window means computed on the CPU at load time), fetched with four taps per level
// weighted in f32 like every plane fetch, never through a sampler.

// Must match PYRAMID_MAX_LEVELS in crates/btf-core/src/gpu_layout.rs.
const PYRAMID_MAX_LEVELS: u32 = 15u;
// `Filter::Linear` and `Filter::Nearest`: must match FILTER_LINEAR and FILTER_NEAREST in
// crates/btf-core/src/gpu_layout.rs.
const FILTER_LINEAR: u32 = 0u;
const FILTER_NEAREST: u32 = 1u;

// Must match `GpuPyramid` in crates/btf-core/src/gpu_layout.rs (256 bytes).
struct GpuPyramid {
    n_levels: u32,
    filter_mode: u32,
    // max(width, height) of level 0, texels.
    side: f32,
    pad0: u32,
    levels: array<GpuPlane, PYRAMID_MAX_LEVELS>,
}

// f32::round (half away from zero) for x >= 0; WGSL's round() rounds half to even.
fn round_half_up(x: f32) -> f32 {
    let r = floor(x);
    return select(r, r + 1.0, x - r >= 0.5);
}

// Pyramid::lod: the level of detail for a footprint of `texels` level-0 texels: log2, clamped
// to the levels (0 for a point sample or a non-finite footprint); rounded for nearest.
fn pyramid_lod(pyramid: GpuPyramid, texels: f32) -> f32 {
    var l = log2(texels);
    let top = f32(pyramid.n_levels - 1u);
    // `if l > 0.0 { l.min(top) } else { 0.0 }`: NaN and -inf give 0.
    l = select(0.0, min(l, top), l > 0.0);
    if pyramid.filter_mode == FILTER_NEAREST {
        return round_half_up(l);
    }
    return l;
}

// Pyramid::fetch: fetch at plane coordinates uv (1 = the plane's side at every level) and level
// of detail lod into out[out_offset .. out_offset + channels].
fn pyramid_fetch(pyramid: GpuPyramid, uv: vec2<f32>, lod: f32, addressing: u32, out: ptr<function, Activation>, out_offset: u32) {
    if pyramid.filter_mode == FILTER_NEAREST {
        let p = pyramid.levels[min(u32(round_half_up(lod)), pyramid.n_levels - 1u)];
        let w = i32(p.width);
        let h = i32(p.height);
        let ix = i32(floor(uv.x * f32(w)));
        let iy = i32(floor(uv.y * f32(h)));
        var x: i32;
        var y: i32;
        if addressing == ADDRESSING_WRAP {
            x = rem_euclid(ix, w);
            y = rem_euclid(iy, h);
        } else {
            x = clamp(ix, 0, w - 1);
            y = clamp(iy, 0, h - 1);
        }
        let c = p.channels;
        let o = p.offset + (u32(y) * p.width + u32(x)) * c;
        for (var ch = 0u; ch < c; ch++) {
            (*out)[out_offset + ch] = plane_value(o + ch);
        }
        return;
    }
    let l0 = u32(lod);
    let t = lod - f32(l0);
    let p0 = pyramid.levels[l0];
    fetch(p0, taps(p0, uv, addressing), out, out_offset);
    if t > 0.0 && l0 + 1u < pyramid.n_levels {
        let c = p0.channels;
        var hi: Activation;
        let p1 = pyramid.levels[l0 + 1u];
        fetch(p1, taps(p1, uv, addressing), &hi, 0u);
        for (var ch = 0u; ch < c; ch++) {
            let o = (*out)[out_offset + ch];
            (*out)[out_offset + ch] = o + t * (hi[ch] - o);
        }
    }
}
