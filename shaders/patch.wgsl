// Where each vertex's patch reads the example: a random placement, optionally rotated.
// CPU twin: crates/btf-core/src/synth/patch.rs (`patch_half_extent`, `patch_uv`); same names,
// same step order (PI is concentric.wgsl's). Without rotation every step is exact f32 arithmetic on the hash's exact
// 24-bit fractions; the rotation (hex-tiling's option) goes through WGSL sin/cos.

// `Placement::Inside` and `Placement::Wrap`: must match PLACEMENT_INSIDE and PLACEMENT_WRAP in
// crates/btf-core/src/gpu_layout.rs.
const PLACEMENT_INSIDE: u32 = 0u;
const PLACEMENT_WRAP: u32 = 1u;

// patch_half_extent: half-extent of a patch around its origin, example widths: the hexagon's
// (radius, radius sqrt(3)/2), or its circumscribed circle's when rotated.
fn patch_half_extent(rotation: f32) -> vec2<f32> {
    if rotation > 0.0 {
        return vec2<f32>(TILE_RADIUS);
    }
    return vec2<f32>(TILE_RADIUS, TILE_RADIUS * HALF_SQRT3);
}

// patch_uv: the example uv that the patch of `vertex` shows at offset `rel` from the vertex's
// tile centre; `frac` is the query's fractional position (used by the wrap placement).
fn patch_uv(vertex: vec2<i32>, rel: vec2<f32>, frac: vec2<f32>, seed: u32, rotation: f32, placement: u32) -> vec2<f32> {
    let r = vertex_random(vertex, seed);
    var rel_rot = rel;
    if rotation > 0.0 {
        let angle = (2.0 * r.z - 1.0) * PI * rotation;
        let si = sin(angle);
        let cs = cos(angle);
        rel_rot = vec2<f32>(cs * rel.x - si * rel.y, si * rel.x + cs * rel.y);
    }
    if placement == PLACEMENT_INSIDE {
        let half = patch_half_extent(rotation);
        let origin = half + (vec2<f32>(1.0) - 2.0 * half) * vec2<f32>(r.x, r.y);
        return origin + rel_rot;
    }
    // (uv - cen) R + cen + hash = uv + (R rel - rel) + hash, taken modulo 1 by the fetch.
    return frac + (rel_rot - rel) + vec2<f32>(r.x, r.y);
}

// Placement::addressing: the fetches that go with the placement.
fn placement_addressing(placement: u32) -> u32 {
    return select(ADDRESSING_WRAP, ADDRESSING_CLAMP, placement == PLACEMENT_INSIDE);
}
