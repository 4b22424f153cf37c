//! Rusinkiewicz half/difference coordinates, in the MERL BRDF code's convention.
//!
//! h = normalize(view + light); theta_h, phi_h are its spherical angles; d is `light` rotated
//! about z by -phi_h, then about y by -theta_h. Then d.z = h . light >= 0, so theta_d lies in
//! [0, pi/2]. GPU twin: `shaders/rusinkiewicz.wgsl` (same names, same order).
//!
//! Angles are computed with atan2 of (sine, cosine) pairs rather than acos, which would lose about
//! half of the f32 digits near the pole (acos(1 - e) ~ sqrt(2e)).
//!
//! Degenerate cases (documented, tested):
//! - h at (or within rounding of) the pole, |h.xy| < [`POLE_SIN_THETA_H`] (0.006 degrees): phi_h
//!   is undefined there, and we take it to be the light's azimuth, so d = (sin theta_l, 0,
//!   cos theta_l): every mirror pair of a given theta meets at one point of the difference plane,
//!   the limit approached in the plane of incidence. The pair's common azimuth is not
//!   represented in (h, d) there, and [`from_half_diff`] returns the pair turned to azimuth 0.
//!   Why a rule at all: exact mirror pairs are in every measured dome (views and lights share one
//!   direction set, so every view has one), and there view + light has an xy part of rounding
//!   noise only (about 1e-7), whose direction, the phi_h a plain atan2 gives, is random; d's
//!   azimuth followed it, and the Triple Plane's difference plane saw those pairs at random
//!   points. Rejected: phi_h = 0 (d = light, which keeps the azimuth). It puts each mirror pair
//!   at its own point of the difference plane, five texels from the next, and a held-out one
//!   learns nothing from its neighbours: on the procedural wood (2,000 steps, default network)
//!   held-out PSNR 10.5 dB against 16.5 with this rule, whose grazing mirror pair dominates it.
//! - view = -light: possible for validated directions only when both lie on the horizon. h is then
//!   undefined; we return h = the normal (0, 0, 1), and the pole rule gives d = (1, 0, 0).
//! - directions below the horizon or NaN cannot reach this code: [`Direction`] rejects them.

use glam::Vec3;

use crate::direction::Direction;

/// |view + light| below which h is taken to be the normal (see the module docs).
pub const DEGENERATE_HALF_LENGTH: f32 = 1e-6;

/// sin(theta_h) = |h.xy| below which h is taken to be at the pole, phi_h = the light's azimuth
/// (see the module docs). Bounded below by the rounding of two f32 unit vectors built from f32
/// angles (a few 1e-7, divided by |view + light| = 2 cos(theta_d) >= 0.35 up to theta_d = 80
/// degrees) and above by the finest direction sampling anyone measures (UBO2014's dome: about 7
/// degrees = 0.12).
pub const POLE_SIN_THETA_H: f32 = 1e-4;

/// Half and difference vectors of a (view, light) pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfDiff {
    /// Half vector h, a unit vector with h.z >= 0.
    pub half: Vec3,
    /// Difference vector d, a unit vector with d.z >= 0.
    pub diff: Vec3,
}

/// The four Rusinkiewicz angles, radians.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfDiffAngles {
    /// Polar angle of h, [0, pi/2].
    pub theta_h: f32,
    /// Azimuth of h, (-pi, pi].
    pub phi_h: f32,
    /// Polar angle of d, [0, pi/2].
    pub theta_d: f32,
    /// Azimuth of d, (-pi, pi].
    pub phi_d: f32,
}

/// Rotates `v` about the z axis by angle with cosine `c` and sine `s`.
#[inline]
fn rotate_z(v: Vec3, c: f32, s: f32) -> Vec3 {
    Vec3::new(v.x * c - v.y * s, v.x * s + v.y * c, v.z)
}

/// Rotates `v` about the y axis by angle with cosine `c` and sine `s`
/// (Rodrigues with k = (0, 1, 0): v cos a + (k x v) sin a, since k.v (1 - cos a) only touches y).
#[inline]
fn rotate_y(v: Vec3, c: f32, s: f32) -> Vec3 {
    Vec3::new(v.x * c + v.z * s, v.y, v.z * c - v.x * s)
}

/// (view, light) -> (h, d).
#[inline]
pub fn half_diff(view: Direction, light: Direction) -> HalfDiff {
    let view = view.vec();
    let light = light.vec();
    let sum = view + light;
    let len = sum.length();
    let half = if len < DEGENERATE_HALF_LENGTH { Vec3::Z } else { sum / len };
    // cos/sin of theta_h and phi_h without acos: sin_theta_h = |h.xy|.
    let sin_theta_h = half.truncate().length();
    let cos_theta_h = half.z;
    let (cos_phi_h, sin_phi_h) = if sin_theta_h >= POLE_SIN_THETA_H {
        (half.x / sin_theta_h, half.y / sin_theta_h)
    } else {
        // The pole: phi_h = the light's azimuth (0 when the light is at the pole too).
        let sin_theta_l = light.truncate().length();
        if sin_theta_l > 0.0 { (light.x / sin_theta_l, light.y / sin_theta_l) } else { (1.0, 0.0) }
    };
    // d = Ry(-theta_h) Rz(-phi_h) light.
    let temp = rotate_z(light, cos_phi_h, -sin_phi_h);
    let diff = rotate_y(temp, cos_theta_h, -sin_theta_h);
    HalfDiff { half, diff }
}

/// (h, d) -> (view, light): light = Rz(phi_h) Ry(theta_h) d, view = the reflection of light
/// about h. At the pole (|h.xy| < [`POLE_SIN_THETA_H`]) phi_h = 0: the pair's azimuth is not in
/// (h, d) there, so a mirror pair comes back turned to azimuth 0. The results are unit vectors
/// but may point below the horizon for (h, d) pairs that do not come from two upper-hemisphere
/// directions; validate them with [`Direction::try_new`].
#[inline]
pub fn from_half_diff(half: Vec3, diff: Vec3) -> (Vec3, Vec3) {
    let sin_theta_h = half.truncate().length();
    let cos_theta_h = half.z;
    let (cos_phi_h, sin_phi_h) =
        if sin_theta_h >= POLE_SIN_THETA_H { (half.x / sin_theta_h, half.y / sin_theta_h) } else { (1.0, 0.0) };
    let temp = rotate_y(diff, cos_theta_h, sin_theta_h);
    let light = rotate_z(temp, cos_phi_h, sin_phi_h);
    let view = 2.0 * half.dot(light) * half - light;
    (view, light)
}

impl HalfDiff {
    /// The four angles.
    pub fn angles(&self) -> HalfDiffAngles {
        let h = self.half;
        let d = self.diff;
        HalfDiffAngles {
            theta_h: h.truncate().length().atan2(h.z),
            phi_h: h.y.atan2(h.x),
            theta_d: d.truncate().length().atan2(d.z),
            phi_d: d.y.atan2(d.x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_incidence_mirror() {
        let v = Direction::NORMAL;
        let hd = half_diff(v, v);
        assert!((hd.half - Vec3::Z).length() < 1e-7);
        assert!((hd.diff - Vec3::Z).length() < 1e-7);
    }

    #[test]
    fn opposite_horizon_directions_are_documented() {
        let v = Direction::try_new(Vec3::X).unwrap();
        let l = Direction::try_new(-Vec3::X).unwrap();
        let hd = half_diff(v, l);
        assert_eq!(hd.half, Vec3::Z);
        assert!((hd.diff - Vec3::X).length() < 1e-7, "{:?}", hd.diff);
        assert!(hd.half.is_finite() && hd.diff.is_finite());
    }
}
