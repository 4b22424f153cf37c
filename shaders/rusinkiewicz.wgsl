// Rusinkiewicz half/difference vectors in the MERL BRDF code's convention.
// CPU twin: crates/btf-core/src/rusinkiewicz.rs (`half_diff`; same names, same order).
//
// h = normalize(view + light); d = light rotated about z by -phi_h, then about y by -theta_h.
// No acos/atan2: cos/sin of theta_h and phi_h come from h directly. At the pole (|h.xy| <
// POLE_SIN_THETA_H: the exact mirror pairs of a measured dome) phi_h is the light's azimuth, so
// d = (sin theta_l, 0, cos theta_l); view = -light (both on the horizon) gives h = the normal and
// then d = (1, 0, 0), as on the CPU.

// |view + light| below which h is taken to be the normal (`DEGENERATE_HALF_LENGTH`).
const DEGENERATE_HALF_LENGTH: f32 = 1e-6;
// |h.xy| below which h is taken to be at the pole, phi_h = the light's azimuth (`POLE_SIN_THETA_H`).
const POLE_SIN_THETA_H: f32 = 1e-4;

struct HalfDiff {
    half: vec3<f32>,
    diff: vec3<f32>,
}

// Rotates `v` about the z axis by the angle with cosine `c` and sine `s`.
fn rotate_z(v: vec3<f32>, c: f32, s: f32) -> vec3<f32> {
    return vec3<f32>(v.x * c - v.y * s, v.x * s + v.y * c, v.z);
}

// Rotates `v` about the y axis by the angle with cosine `c` and sine `s`.
fn rotate_y(v: vec3<f32>, c: f32, s: f32) -> vec3<f32> {
    return vec3<f32>(v.x * c + v.z * s, v.y, v.z * c - v.x * s);
}

// (view, light) -> (h, d); both inputs unit vectors with z >= 0.
fn half_diff(view: vec3<f32>, light: vec3<f32>) -> HalfDiff {
    let sum = view + light;
    let len = length(sum);
    let half = select(sum / len, vec3<f32>(0.0, 0.0, 1.0), len < DEGENERATE_HALF_LENGTH);
    // cos/sin of theta_h and phi_h without acos: sin_theta_h = |h.xy|.
    let sin_theta_h = length(half.xy);
    let cos_theta_h = half.z;
    var cos_phi_h = 1.0;
    var sin_phi_h = 0.0;
    if sin_theta_h >= POLE_SIN_THETA_H {
        cos_phi_h = half.x / sin_theta_h;
        sin_phi_h = half.y / sin_theta_h;
    } else {
        // The pole: phi_h = the light's azimuth (0 when the light is at the pole too).
        let sin_theta_l = length(light.xy);
        if sin_theta_l > 0.0 {
            cos_phi_h = light.x / sin_theta_l;
            sin_phi_h = light.y / sin_theta_l;
        }
    }
    // d = Ry(-theta_h) Rz(-phi_h) light.
    let temp = rotate_z(light, cos_phi_h, -sin_phi_h);
    let diff = rotate_y(temp, cos_theta_h, -sin_theta_h);
    return HalfDiff(half, diff);
}
