//! Continuous lookup of measured data at any (u, view, light): the reference against which models
//! are judged at UV scale 1.
//!
//! - Space: bilinear between texel centres, wrapping at the edges (u = (x + 0.5) / width hits
//!   texel x exactly), the same addressing as the positional plane.
//! - Directions: each of view and light is interpolated independently over its measured set by
//!   inverse-squared-angle weighting of the [`NEIGHBOURS`] nearest measured directions. A query
//!   that coincides with a measured direction (within [`EXACT_ANGLE`]) returns that direction's
//!   data exactly. The result for a (view, light) query is the tensor product of both weight
//!   lists: up to 3 x 3 direction pairs x 4 texels = 36 fetches.
//!
//! Rejected alternative: barycentric interpolation on a Delaunay triangulation of the dome. It is
//! smoother between rings, but needs a triangulation per direction set (the UBO domes are not
//! regular), and for the measured (view, light) pairs that judge a model both give the data
//! exactly. Between measured directions, neither is "the truth"; the procedural generator's
//! `evaluate` is, and is used where a continuous truth matters.

use glam::{Vec2, Vec3};

use crate::direction::{Direction, DirectionSet};
use crate::samples::SampleSource;

/// Measured directions blended per query direction.
pub const NEIGHBOURS: usize = 3;

/// Angle (radians) under which a query counts as a measured direction: 1e-4 rad = 0.006 degrees,
/// far below the UBO domes' spacing (>= 7.5 degrees) and above f32 noise in angle (~1e-7).
pub const EXACT_ANGLE: f32 = 1e-4;

/// Interpolation weights of one direction over a measured set: up to [`NEIGHBOURS`] (index,
/// weight) pairs summing to 1.
pub fn direction_weights(set: &DirectionSet, d: Direction) -> ([(usize, f32); NEIGHBOURS], usize) {
    direction_weights_excluding(set, d, None)
}

/// [`direction_weights`] over every measured direction but `exclude` (used to interpolate a
/// held-out direction from its measured neighbours).
pub fn direction_weights_excluding(
    set: &DirectionSet,
    d: Direction,
    exclude: Option<usize>,
) -> ([(usize, f32); NEIGHBOURS], usize) {
    let mut best = [(usize::MAX, f32::MAX); NEIGHBOURS];
    for (i, m) in set.directions().iter().enumerate() {
        if Some(i) == exclude {
            continue;
        }
        let a = m.angle_to(d);
        if a < best[NEIGHBOURS - 1].1 {
            let mut k = NEIGHBOURS - 1;
            while k > 0 && best[k - 1].1 > a {
                best[k] = best[k - 1];
                k -= 1;
            }
            best[k] = (i, a);
        }
    }
    let mut out = [(0usize, 0.0f32); NEIGHBOURS];
    if best[0].1 <= EXACT_ANGLE {
        out[0] = (best[0].0, 1.0);
        return (out, 1);
    }
    let n = best.iter().filter(|b| b.0 != usize::MAX).count();
    let mut total = 0.0;
    for k in 0..n {
        let w = 1.0 / (best[k].1 * best[k].1);
        out[k] = (best[k].0, w);
        total += w;
    }
    for o in out.iter_mut().take(n) {
        o.1 /= total;
    }
    (out, n)
}

/// Bilinear sample of one (view, light) slice at u in example units (wrapping).
pub fn bilinear<S: SampleSource + ?Sized>(src: &S, view: usize, light: usize, uv: Vec2) -> Vec3 {
    let (w, h) = (src.width(), src.height());
    let p = uv * Vec2::new(w as f32, h as f32) - 0.5;
    let p0 = crate::num::floor2(p);
    let f = p - p0;
    let x0 = (p0.x as i64).rem_euclid(w as i64) as u32;
    let y0 = (p0.y as i64).rem_euclid(h as i64) as u32;
    let x1 = (x0 + 1) % w;
    let y1 = (y0 + 1) % h;
    let a = src.sample(view, light, x0, y0).lerp(src.sample(view, light, x1, y0), f.x);
    let b = src.sample(view, light, x0, y1).lerp(src.sample(view, light, x1, y1), f.x);
    a.lerp(b, f.y)
}

/// The continuous reference at (uv, view, light) over any sample source.
pub fn reference<S: SampleSource + ?Sized>(src: &S, uv: Vec2, view: Direction, light: Direction) -> Vec3 {
    let (vw, nv) = direction_weights(src.views(), view);
    let (lw, nl) = direction_weights(src.lights(), light);
    let mut acc = Vec3::ZERO;
    for &(vi, wv) in &vw[..nv] {
        for &(li, wl) in &lw[..nl] {
            acc += wv * wl * bilinear(src, vi, li, uv);
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{BtfMeta, BtfSamples, Precision};

    fn ramp() -> BtfSamples {
        let d = DirectionSet::ubo2003();
        let mut b = BtfSamples::zeros(d.clone(), d, 4, 4, Precision::F32, BtfMeta::new("t")).unwrap();
        for v in 0..81 {
            for l in 0..81 {
                for y in 0..4 {
                    for x in 0..4 {
                        b.set(v, l, x, y, Vec3::new(x as f32, y as f32, (v * 100 + l) as f32));
                    }
                }
            }
        }
        b
    }

    #[test]
    fn measured_points_are_exact() {
        let b = ramp();
        let views = DirectionSet::ubo2003();
        for (v, l) in [(0usize, 0usize), (5, 40), (80, 3)] {
            let uv = Vec2::new(2.5 / 4.0, 1.5 / 4.0);
            let r = reference(&b, uv, views.directions()[v], views.directions()[l]);
            assert_eq!(r, Vec3::new(2.0, 1.0, (v * 100 + l) as f32));
        }
    }

    #[test]
    fn bilinear_wraps_and_interpolates() {
        let b = ramp();
        // Halfway between texel 3 and texel 0 (wrapped).
        let r = bilinear(&b, 0, 0, Vec2::new(4.0 / 4.0, 0.5 / 4.0));
        assert!((r.x - 1.5).abs() < 1e-5, "{r}");
        // Far coordinates wrap the same.
        let far = bilinear(&b, 0, 0, Vec2::new(1.0 + 1000.0, 0.5 / 4.0));
        assert!((far.x - 1.5).abs() < 1e-3, "{far}");
    }

    #[test]
    fn weights_sum_to_one_and_favour_nearest() {
        let set = DirectionSet::ubo2014();
        let d = Direction::from_spherical_deg(40.0, 13.0).unwrap();
        let (w, n) = direction_weights(&set, d);
        assert_eq!(n, NEIGHBOURS);
        let s: f32 = w[..n].iter().map(|x| x.1).sum();
        assert!((s - 1.0).abs() < 1e-6);
        assert_eq!(w[0].0, set.nearest(d));
        assert!(w[0].1 >= w[1].1 && w[1].1 >= w[2].1);
    }
}
