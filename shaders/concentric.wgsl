// The inverse Shirley-Chiu concentric map (unit disk -> square) and the plane coordinates of
// hemisphere directions built on it.
// CPU twin: crates/btf-core/src/concentric.rs (`disk_to_square`, `hemisphere_to_plane`).
// The forward map (`square_to_disk`, `plane_to_hemisphere`) is not needed per query.

const FRAC_PI_4: f32 = 0.785398163397448309615660845819875721;
const FRAC_PI_2: f32 = 1.57079632679489661923132169163975144;
const PI: f32 = 3.14159265358979323846264338327950288;

// Unit disk -> square [-1, 1]^2. Points outside the disk are first pulled onto its rim.
fn disk_to_square(q: vec2<f32>) -> vec2<f32> {
    let r = min(length(q), 1.0);
    if r == 0.0 {
        return vec2<f32>(0.0, 0.0);
    }
    var phi = atan2(q.y, q.x);
    if phi < -FRAC_PI_4 {
        phi += 2.0 * PI;
    }
    var a: f32;
    var b: f32;
    if phi < FRAC_PI_4 {
        a = r;
        b = phi * a / FRAC_PI_4;
    } else if phi < 3.0 * FRAC_PI_4 {
        b = r;
        a = -(phi - FRAC_PI_2) * b / FRAC_PI_4;
    } else if phi < 5.0 * FRAC_PI_4 {
        a = -r;
        b = (phi - PI) * a / FRAC_PI_4;
    } else {
        b = -r;
        a = -(phi - 3.0 * FRAC_PI_2) * b / FRAC_PI_4;
    }
    return clamp(vec2<f32>(a, b), vec2<f32>(-1.0), vec2<f32>(1.0));
}

// Plane coordinates in [0, 1]^2 of a unit vector on the upper hemisphere (h or d).
fn hemisphere_to_plane(v: vec3<f32>) -> vec2<f32> {
    return disk_to_square(v.xy) * 0.5 + 0.5;
}
