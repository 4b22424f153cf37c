//! The equilateral triangle grid shared by histogram-preserving blending and hex-tiling.
//!
//! GPU twin: `shaders/triangle_grid.wgsl`: same names, same step order.
//!
//! # The grid
//!
//! A query uv (example widths) is scaled by 2 sqrt(3) into *grid space*, where the triangles
//! have edges of length 1, then skewed into *skewed space* by
//!
//! ```text
//! s = M p,   M = [[1, -1/sqrt(3)], [0, 2/sqrt(3)]]   (rows),  p = 2 sqrt(3) uv
//! ```
//!
//! so that the triangle vertices are the integer points of skewed space. With b = floor(s),
//! f = fract(s), z = 1 - f.x - f.y, the query lies in the lower triangle (b, b+(0,1), b+(1,0))
//! with weights (z, f.y, f.x) when z > 0, else in the upper one (b+(1,1), b+(1,0), b+(0,1))
//! with weights (-z, 1-f.y, 1-f.x) (Heitz and Neyret 2018). [`triangle_grid`] computes the same
//! thing in Mikkelsen's (2022) branch-free form. Each vertex's weight
//! is a hat function whose support is the hexagon of its six triangles: radius
//! [`TILE_RADIUS`] = 1/(2 sqrt(3)) example widths, so a patch spans 0.58 x 0.5 examples.
//!
//! Pitfall: several public ports write M transposed, which still tiles the plane with triangles
//! but not equilateral ones (edges 1.118, 0.866, 1.065). The tests check edges 1, 1, 1 and that
//! the transposed matrix fails that check.
//!
//! # Exact far from the origin
//!
//! uv is a [`PlanePoint`] (integer cell + fraction). Of the skewed coordinates
//! s.x = 2 sqrt(3) uv.x - 2 uv.y and s.y = 4 uv.y, only 2 sqrt(3) cell.x is not an integer
//! combination of the cell. It is computed in 32.32 fixed point: 2 sqrt(3) = 3 +
//! [`SCALE_FRAC_FIXED`] / 2^32 (exact to 9e-12, i.e. the grid is equilateral to 3e-12), with the
//! 64-bit product formed from 16-bit limbs in u32 arithmetic ([`mul_wide_u32`], as WGSL must).
//! The integer parts of s are wrapping i32 vertex ids; only O(1) fractions go through f32. So a
//! query at 2^30 example widths gets the same sub-texel precision as one at the origin, and the
//! grid is continuous across cell boundaries (to 2e-8 example widths, the f32 rounding of
//! 2 sqrt(3)).
//!
//! Vertex ids are 32-bit and wrap: the id lattice repeats after 2^32 vertices per axis, i.e.
//! along y every 2^30 example widths (combined with a shift of 2^31 ids along x) and along x
//! after about 1.24e9 widths (with a fractional shift, so not exactly). At a 400-texel, 1 mm per
//! texel example that is over 400,000 km.
//!
//! Rejected: f32 uv (beyond 2^15 example widths a 400-texel example has no texel precision left;
//! at 1e7 the whole example collapses to one value), f64 per query (GPUs have none or slow
//! ones), and restarting the grid in each cell (seams at every example boundary).

use glam::{IVec2, Vec2};

use crate::position::PlanePoint;

/// 2 sqrt(3): uv (example widths) times this is grid space, where triangle edges are 1 long.
pub const GRID_SCALE: f32 = 3.464_101_6;

/// The skew from grid space to skewed space, rows: s = SKEW p.
pub const SKEW: [[f32; 2]; 2] = [[1.0, -0.577_350_26], [0.0, 1.154_700_5]];

/// The fractional part of 2 sqrt(3) in 0.32 fixed point: 2 sqrt(3) = 3 + this / 2^32.
pub const SCALE_FRAC_FIXED: u32 = 0x76cf_5d0b;

/// Circumradius of a vertex's hexagonal support (its patch), example widths: 1 / (2 sqrt(3)).
pub const TILE_RADIUS: f32 = 0.288_675_13;

/// sqrt(3) / 2, the height of a unit equilateral triangle.
const HALF_SQRT3: f32 = 0.866_025_4;

/// The triangle that contains a query: three vertices, their weights, and where the query lies
/// relative to each vertex's tile centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleGrid {
    /// Barycentric weights (w1, w2, w3): non-negative, summing to 1.
    pub w: [f32; 3],
    /// Vertex ids (integer points of skewed space, wrapping i32).
    pub vertex: [IVec2; 3],
    /// uv minus the tile centre of each vertex, example widths (|rel| <= [`TILE_RADIUS`] where
    /// the weight is non-zero).
    pub rel: [Vec2; 3],
}

/// The 64-bit product of two u32 as (high word, low word), in u32 arithmetic only.
#[inline]
pub fn mul_wide_u32(a: u32, b: u32) -> (u32, u32) {
    let (a0, a1) = (a & 0xffff, a >> 16);
    let (b0, b1) = (b & 0xffff, b >> 16);
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16) + (p01 & 0xffff) + (p10 & 0xffff);
    let lo = (p00 & 0xffff) | (mid << 16);
    let hi = p11 + (p01 >> 16) + (p10 >> 16) + (mid >> 16);
    (hi, lo)
}

/// floor and fract of the skewed coordinates of `pos`, exactly (see the module docs).
#[inline]
pub fn skewed_coord(pos: PlanePoint) -> (IVec2, Vec2) {
    // 2 sqrt(3) cell.x = 3 cell.x + (SCALE_FRAC_FIXED cell.x) / 2^32, the product in 32.32.
    let cx = pos.cell.x;
    let (mut hi, mut lo) = mul_wide_u32(SCALE_FRAC_FIXED, cx.unsigned_abs());
    if cx < 0 {
        let borrow = u32::from(lo == 0);
        lo = (!lo).wrapping_add(1);
        hi = (!hi).wrapping_add(borrow);
    }
    let int_x = cx.wrapping_mul(3).wrapping_add(hi as i32).wrapping_sub(pos.cell.y.wrapping_mul(2));
    let lo_frac = (lo >> 8) as f32 * (1.0 / 16_777_216.0);
    let tx = lo_frac + GRID_SCALE * pos.frac.x - 2.0 * pos.frac.y;
    let int_y = pos.cell.y.wrapping_mul(4);
    let ty = 4.0 * pos.frac.y;
    split_skewed(IVec2::new(int_x, int_y), Vec2::new(tx, ty))
}

/// floor and fract of the skewed coordinates `whole + t` (integer part, O(1) f32 part), with
/// wrapping vertex ids.
#[inline]
pub fn split_skewed(whole: IVec2, t: Vec2) -> (IVec2, Vec2) {
    let (int_x, int_y) = (whole.x, whole.y);
    let fl = crate::num::floor2(t);
    let mut f = t - fl;
    let mut base = IVec2::new(int_x.wrapping_add(fl.x as i32), int_y.wrapping_add(fl.y as i32));
    // t - floor(t) rounds up to 1.0 for tiny negative t.
    if f.x >= 1.0 {
        f.x = 0.0;
        base.x = base.x.wrapping_add(1);
    }
    if f.y >= 1.0 {
        f.y = 0.0;
        base.y = base.y.wrapping_add(1);
    }
    (base, f)
}

/// A skewed-space offset (vertex to query) back in uv units: the inverse skew, then the scale.
#[inline]
fn unskew(ds: Vec2) -> Vec2 {
    Vec2::new(ds.x + 0.5 * ds.y, HALF_SQRT3 * ds.y) * (1.0 / GRID_SCALE)
}

/// The triangle of `pos`, its vertices, weights and offsets from the tile centres (Mikkelsen's
/// branch-free form: s = step(0, -z), s2 = 2s - 1).
#[inline]
pub fn triangle_grid(pos: PlanePoint) -> TriangleGrid {
    let (base_id, f) = skewed_coord(pos);
    triangle_of(base_id, f)
}

/// The triangle at skewed coordinates `base_id + f` (`f` in [0, 1)^2).
#[inline]
pub fn triangle_of(base_id: IVec2, f: Vec2) -> TriangleGrid {
    let z = 1.0 - f.x - f.y;
    let s = if -z >= 0.0 { 1.0f32 } else { 0.0 };
    let s2 = 2.0 * s - 1.0;
    let w1 = -z * s2;
    let w2 = s - f.y * s2;
    let w3 = s - f.x * s2;
    let si = s as i32;
    let d1 = IVec2::new(si, si);
    let d2 = IVec2::new(si, 1 - si);
    let d3 = IVec2::new(1 - si, si);
    let vertex1 = IVec2::new(base_id.x.wrapping_add(d1.x), base_id.y.wrapping_add(d1.y));
    let vertex2 = IVec2::new(base_id.x.wrapping_add(d2.x), base_id.y.wrapping_add(d2.y));
    let vertex3 = IVec2::new(base_id.x.wrapping_add(d3.x), base_id.y.wrapping_add(d3.y));
    TriangleGrid {
        w: [w1, w2, w3],
        vertex: [vertex1, vertex2, vertex3],
        rel: [unskew(f - d1.as_vec2()), unskew(f - d2.as_vec2()), unskew(f - d3.as_vec2())],
    }
}

/// The tile centre of a vertex in uv (f32, for positions near the origin and for tests):
/// ((v.x + 0.5 v.y), (sqrt(3)/2) v.y) / (2 sqrt(3)).
pub fn tile_centre(vertex: IVec2) -> Vec2 {
    unskew(vertex.as_vec2())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    /// f32 rounding of lengths of order 1.
    const EDGE_TOL: f32 = 1e-6;

    /// The grid-space position of a skewed-space point under a skew matrix (inverse of m).
    fn unskew_with(m: [[f32; 2]; 2], s: Vec2) -> Vec2 {
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        Vec2::new(m[1][1] * s.x - m[0][1] * s.y, -m[1][0] * s.x + m[0][0] * s.y) / det
    }

    fn edges(m: [[f32; 2]; 2]) -> [f32; 3] {
        let [a, b, c] = [Vec2::ZERO, Vec2::X, Vec2::Y].map(|s| unskew_with(m, s));
        [(b - a).length(), (c - a).length(), (c - b).length()]
    }

    #[test]
    fn triangles_are_equilateral_and_the_transposed_skew_is_not() {
        for e in edges(SKEW) {
            assert!((e - 1.0).abs() < EDGE_TOL, "edges {:?} (expected 1, 1, 1 within {EDGE_TOL})", edges(SKEW));
        }
        // The same for the upper triangle (1,1), (1,0), (0,1).
        let [a, b, c] = [Vec2::ONE, Vec2::X, Vec2::Y].map(|s| unskew_with(SKEW, s));
        for e in [(b - a).length(), (c - a).length(), (c - b).length()] {
            assert!((e - 1.0).abs() < EDGE_TOL, "upper triangle edge {e}");
        }
        let transposed = [[SKEW[0][0], SKEW[1][0]], [SKEW[0][1], SKEW[1][1]]];
        let t = edges(transposed);
        for (got, want) in t.iter().zip([1.118, 0.866, 1.065]) {
            assert!((got - want).abs() < 1e-3, "transposed skew edges {t:?}");
        }
        assert!(t.iter().any(|e| (e - 1.0).abs() > 0.1), "the transposed skew must fail the edge test: {t:?}");
        // The skew matrix is the one the exact path uses: s.x = 2 sqrt(3) u - 2 v, s.y = 4 v.
        assert!((SKEW[0][1] * GRID_SCALE + 2.0).abs() < EDGE_TOL && (SKEW[1][1] * GRID_SCALE - 4.0).abs() < 1e-5);
        assert!(((3.0 + SCALE_FRAC_FIXED as f64 / 2f64.powi(32)) - 12f64.sqrt()).abs() < 1e-11);
        assert!((TILE_RADIUS - 1.0 / GRID_SCALE).abs() < 1e-7);
    }

    #[test]
    fn mul_wide_matches_u64() {
        let mut r = crate::rng::Rng::new(4);
        for _ in 0..10_000 {
            let (a, b) = (r.next_u64() as u32, r.next_u64() as u32);
            let p = a as u64 * b as u64;
            assert_eq!(mul_wide_u32(a, b), ((p >> 32) as u32, p as u32), "{a} * {b}");
        }
        assert_eq!(mul_wide_u32(u32::MAX, u32::MAX), (u32::MAX - 1, 1));
    }

    /// Heitz and Neyret's branchy form, for comparison with the branch-free one.
    fn reference(f: Vec2) -> ([f32; 3], [IVec2; 3]) {
        let z = 1.0 - f.x - f.y;
        if z > 0.0 {
            ([z, f.y, f.x], [IVec2::ZERO, IVec2::new(0, 1), IVec2::new(1, 0)])
        } else {
            ([-z, 1.0 - f.y, 1.0 - f.x], [IVec2::ONE, IVec2::new(1, 0), IVec2::new(0, 1)])
        }
    }

    #[test]
    fn branch_free_matches_heitz_neyret_and_rel_is_consistent() {
        let mut r = crate::rng::Rng::new(2);
        for _ in 0..20_000 {
            let uv = Vec2::new(r.f32() * 8.0 - 4.0, r.f32() * 8.0 - 4.0);
            let pos = PlanePoint::from_uv(uv);
            let g = triangle_grid(pos);
            let (b, f) = skewed_coord(pos);
            let (w, d) = reference(f);
            for i in 0..3 {
                assert!((g.w[i] - w[i]).abs() < 1e-6, "{uv}: weights {:?} vs {w:?}", g.w);
                assert_eq!(g.vertex[i], b + d[i]);
                // rel = uv - centre, and the weight is the hat function of rel.
                let want = uv - tile_centre(g.vertex[i]);
                assert!((g.rel[i] - want).length() < 1e-5, "{uv}: rel {} vs {want}", g.rel[i]);
                if g.w[i] > 1e-4 {
                    assert!(g.rel[i].length() <= TILE_RADIUS * 1.0001, "support radius {}", g.rel[i].length());
                }
            }
            assert!((g.w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            assert!(g.w.iter().all(|&w| w >= -1e-7));
        }
    }

    /// Positions d + t along a line, as exact plane points, at several distances d.
    #[test]
    fn far_from_the_origin_the_grid_is_as_fine_and_continuous() {
        for d in [0.0, 1e5, 1e7, (1u64 << 30) as f64, -((1u64 << 30) as f64)] {
            let mut last: Option<TriangleGrid> = None;
            let n = 4000;
            let mut max_step = 0.0f32;
            for i in 0..n {
                // Crosses the cell boundary at d + 1 (x) and d + 1 (y).
                let t = 0.5 + 1.0 * i as f64 / n as f64;
                let pos = PlanePoint::from_f64(DVec2::new(d + t, d + 0.3 * t + 0.5));
                let g = triangle_grid(pos);
                if let Some(p) = last {
                    // Weights of vertices present in both: a step of 1/n example widths moves
                    // barycentric weights by at most 2 sqrt(3) * 2 / n.
                    for i in 0..3 {
                        for j in 0..3 {
                            if g.vertex[i] == p.vertex[j] {
                                max_step = max_step.max((g.w[i] - p.w[j]).abs());
                            }
                        }
                    }
                }
                last = Some(g);
            }
            let bound = 2.0 * GRID_SCALE * 2.0 / n as f32;
            assert!(max_step < bound, "d = {d}: weight step {max_step} > {bound} (discontinuity or blockiness)");
        }
        // The same offset within a cell gives the same weights and rel at every distance.
        let near = triangle_grid(PlanePoint::new(IVec2::ZERO, Vec2::new(0.3, 0.7)));
        let far = triangle_grid(PlanePoint::new(IVec2::new(1 << 30, 0), Vec2::new(0.3, 0.7)));
        // The grid is not periodic in x, so only the weights' precision can be compared: both
        // are exact to f32 rounding of O(1) numbers.
        assert!(near.w.iter().chain(&far.w).all(|w| w.is_finite()));
        let far_y = triangle_grid(PlanePoint::new(IVec2::new(0, 1 << 28), Vec2::new(0.3, 0.7)));
        // Along y the grid is periodic with period 1 (4 ids per cell): identical weights.
        assert_eq!(near.w, far_y.w);
        assert_eq!(near.rel, far_y.rel);
    }
}
