// Continuity at the pole of the half vector: f_D's features blended toward their ring mean R
// as theta_h -> 0. CPU twin: crates/btf-core/src/model/neural/pole.rs (`ring_weight`,
// `ring_coord`, `blend_ring`; the ring table R itself is built on the CPU, `ring_table`, and
// packed as one more plane).

// Must match POLE_BLEND_TEXELS in crates/btf-core/src/model/neural/pole.rs.
const POLE_BLEND_TEXELS: f32 = 1.0;

// pole_blend_sin: sin(theta_h) at which the blend ends for direction planes of that side.
fn pole_blend_sin(dir_resolution: u32) -> f32 {
    return 2.0 * POLE_BLEND_TEXELS / f32(dir_resolution);
}

// ring_weight: 1 at the pole, 0 from |h.xy| = blend_sin on (smoothstep).
fn ring_weight(half: vec3<f32>, blend_sin: f32) -> f32 {
    let t = min(length(half.xy) / blend_sin, 1.0);
    return 1.0 - t * t * (3.0 - 2.0 * t);
}

// ring_coord: plane coordinates of d's ring in the ring table.
fn ring_coord(diff: vec3<f32>) -> vec2<f32> {
    return vec2<f32>(length(diff.xy), 0.5);
}

// blend_ring: out[out_offset ..] = (1 - w) out + w R(taps).
fn blend_ring(ring: GpuPlane, t: Taps, w: f32, out: ptr<function, Activation>, out_offset: u32) {
    let c = ring.channels;
    for (var ch = 0u; ch < c; ch++) {
        var r = 0.0;
        for (var k = 0u; k < 4u; k++) {
            r += t.weights[k] * plane_value(ring.offset + t.offsets[k] + ch);
        }
        (*out)[out_offset + ch] = (1.0 - w) * (*out)[out_offset + ch] + w * r;
    }
}
