//! The Shirley-Chiu concentric map between the square and the unit disk, and the plane
//! coordinates of hemisphere directions built on it.
//!
//! The direction planes f_H and f_D are indexed by a unit vector on the upper hemisphere: its
//! (x, y) lies on the unit disk, and the inverse concentric map takes the disk to [0, 1]^2 with
//! even texel density over the hemisphere (as in the paper's runtime code). GPU twin:
//! `shaders/concentric.wgsl`.

use glam::{Vec2, Vec3};
use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// Square [-1, 1]^2 -> unit disk (Shirley and Chiu 1997).
#[inline]
pub fn square_to_disk(p: Vec2) -> Vec2 {
    let (a, b) = (p.x, p.y);
    if a == 0.0 && b == 0.0 {
        return Vec2::ZERO;
    }
    let (r, phi) = if a * a > b * b { (a, FRAC_PI_4 * (b / a)) } else { (b, FRAC_PI_2 - FRAC_PI_4 * (a / b)) };
    let (s, c) = phi.sin_cos();
    Vec2::new(r * c, r * s)
}

/// Unit disk -> square [-1, 1]^2, the inverse of [`square_to_disk`]. Points outside the disk are
/// first pulled onto its rim, so the result always lies in the square.
#[inline]
pub fn disk_to_square(q: Vec2) -> Vec2 {
    let r = q.length().min(1.0);
    if r == 0.0 {
        return Vec2::ZERO;
    }
    let mut phi = q.y.atan2(q.x);
    if phi < -FRAC_PI_4 {
        phi += 2.0 * PI;
    }
    let (a, b);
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
    Vec2::new(a, b).clamp(Vec2::splat(-1.0), Vec2::splat(1.0))
}

/// Plane coordinates in [0, 1]^2 of a unit vector on the upper hemisphere (h or d).
#[inline]
pub fn hemisphere_to_plane(v: Vec3) -> Vec2 {
    disk_to_square(v.truncate()) * 0.5 + 0.5
}

/// The unit vector on the upper hemisphere at plane coordinates `uv` in [0, 1]^2 (clamped).
#[inline]
pub fn plane_to_hemisphere(uv: Vec2) -> Vec3 {
    let q = square_to_disk(uv.clamp(Vec2::ZERO, Vec2::ONE) * 2.0 - 1.0);
    let z = (1.0 - q.length_squared()).max(0.0).sqrt();
    Vec3::new(q.x, q.y, z)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Round-trip error of the concentric map in square units: a few f32 ulps of the angle
    /// through atan2 and sin_cos, amplified by at most 4/pi.
    const ROUND_TRIP_TOLERANCE: f32 = 2e-6;

    #[test]
    fn square_disk_round_trip_grid() {
        let n = 101;
        for i in 0..n {
            for j in 0..n {
                let p = Vec2::new(i as f32, j as f32) / (n - 1) as f32 * 2.0 - 1.0;
                let q = square_to_disk(p);
                assert!(q.length() <= 1.0 + 1e-6);
                let back = disk_to_square(q);
                assert!(
                    (back - p).abs().max_element() < ROUND_TRIP_TOLERANCE,
                    "p {p:?} -> {q:?} -> {back:?} (tolerance {ROUND_TRIP_TOLERANCE})"
                );
            }
        }
    }

    #[test]
    fn corners_and_centre() {
        assert_eq!(hemisphere_to_plane(Vec3::Z), Vec2::splat(0.5));
        let rim = hemisphere_to_plane(Vec3::X);
        assert!((rim - Vec2::new(1.0, 0.5)).length() < 1e-6, "{rim:?}");
        // The square's corner maps to the disk at 45 degrees.
        let q = square_to_disk(Vec2::ONE);
        assert!((q - Vec2::splat(std::f32::consts::FRAC_1_SQRT_2)).length() < 1e-6);
    }

    #[test]
    fn outside_disk_is_clamped() {
        let s = disk_to_square(Vec2::new(3.0, 0.1));
        assert!(s.abs().max_element() <= 1.0);
    }
}
