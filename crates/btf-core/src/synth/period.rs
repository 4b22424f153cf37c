//! Periodic synthesis: a synthesized plane that repeats after a whole number of example widths
//! along u and/or v, so that a closed surface whose uv wraps (a sphere's longitude, a cylinder,
//! the cube sphere's belt of four faces) shows no seam where u = 0 meets u = 1.
//!
//! GPU twin: `shaders/period.wgsl`: same names, same step order.
//!
//! # What repeats
//!
//! Every blending method draws its patches from the hash of the [triangle grid]'s vertex ids.
//! A period (P_u, P_v) (example widths, 0 = not periodic along that axis) makes both the grid
//! and the ids periodic:
//!
//! - **along v** the grid already repeats: moving by P_v example widths moves skewed space by
//!   (-2 P_v, 4 P_v), an integer vector. The query's cell.y is taken modulo P_v and vertex ids
//!   are reduced to the representative with 0 <= id.y < 4 P_v ([`canonical_vertex`]).
//! - **along u** one example width is 2 sqrt(3) vertex steps, not a whole number, so the grid is
//!   rescaled along u to N_u = round(2 sqrt(3) P_u) steps per period ([`Period::ids_u`]): a
//!   stretch of the patches along u by at most 0.144 / P_u (14 % at P_u = 1, 1 % at P_u = 15,
//!   the built-in sphere's default), and their ids are taken modulo N_u. The skewed coordinate
//!   N_u cell.x / P_u is formed in integers (quotient and remainder), so it is exact like the
//!   aperiodic grid's fixed point; cell.x is first taken modulo P_u.
//!
//! A query and the same query moved by a period meet the same vertices with the same weights,
//! offsets and hashes, so the output is bit-identical (tested), and the plane is continuous
//! across u = P_u exactly as it is everywhere else (the seam test measures gradient energy across
//! the wrap against the interior's). Plain tiling repeats with any whole period by itself.
//! Quilting's quilt is a finite torus of its own size: a period with quilting is refused.
//!
//! Rejected: wrapping only the query's cell (the grid then restarts at the wrap: a seam of
//! mismatched triangles), a period in fractions of example widths (tiling and the
//! non-tileable-example placements only repeat after whole widths), and one global period
//! stored in model files (a period belongs to the surface, not to the material).
//!
//! [triangle grid]: super::triangle_grid

use glam::{IVec2, Vec2};

use super::triangle_grid::{GRID_SCALE, TriangleGrid, skewed_coord, split_skewed, triangle_grid, triangle_of};
use crate::error::{Error, Result};
use crate::position::PlanePoint;

/// The longest period along either axis, example widths (the integer skewed coordinate
/// N_u cell.x then stays below 2^26).
pub const MAX_PERIOD: u32 = 4096;

/// A synthesis period in whole example widths along u and v (0 = not periodic along it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Period {
    u: u32,
    v: u32,
    ids_u: u32,
    inv_u: f32,
}

impl Period {
    /// Not periodic (the default).
    pub const NONE: Period = Period { u: 0, v: 0, ids_u: 0, inv_u: 0.0 };

    /// A period of `u` x `v` example widths (0 = not periodic along that axis). Errors beyond
    /// [`MAX_PERIOD`].
    pub fn new(u: u32, v: u32) -> Result<Self> {
        if u > MAX_PERIOD || v > MAX_PERIOD {
            return Err(Error::InvalidArgument(format!(
                "synthesis period {u} x {v} example widths: at most {MAX_PERIOD} along each axis"
            )));
        }
        let ids_u = if u > 0 { ((GRID_SCALE as f64 * u as f64).round() as u32).max(1) } else { 0 };
        let inv_u = if u > 0 { 1.0 / u as f32 } else { 0.0 };
        Ok(Self { u, v, ids_u, inv_u })
    }

    /// The period along u, example widths (0: none).
    pub fn u(&self) -> u32 {
        self.u
    }

    /// The period along v, example widths (0: none).
    pub fn v(&self) -> u32 {
        self.v
    }

    /// Vertex steps of the triangle grid per period along u: round(2 sqrt(3) P_u) (0: none).
    pub fn ids_u(&self) -> u32 {
        self.ids_u
    }

    /// 1 / P_u in f32 (0: none), as the GPU reads it.
    pub fn inv_u(&self) -> f32 {
        self.inv_u
    }

    /// Whether neither axis is periodic.
    pub fn is_none(&self) -> bool {
        self.u == 0 && self.v == 0
    }

    /// The grid's scale along u against the aperiodic grid: N_u / (2 sqrt(3) P_u) (1 without a
    /// period along u). Patches are stretched along u by its inverse.
    pub fn grid_scale_u(&self) -> f32 {
        if self.u == 0 { 1.0 } else { (self.ids_u as f64 / (GRID_SCALE as f64 * self.u as f64)) as f32 }
    }
}

impl std::fmt::Display for Period {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let axis = |p: u32| if p == 0 { "-".to_string() } else { p.to_string() };
        write!(f, "{} x {}", axis(self.u), axis(self.v))
    }
}

/// a modulo b in [0, b) (b > 0).
#[inline]
fn rem_floor(a: i32, b: i32) -> i32 {
    let r = a % b;
    if r < 0 { r + b } else { r }
}

/// floor and fract of the skewed coordinates of `pos` on the periodic grid (see the module
/// docs): cell.y modulo P_v, cell.x modulo P_u, and along u the rescaled grid's
/// N_u cell.x / P_u as an integer quotient plus its remainder.
#[inline]
pub fn periodic_coord(pos: PlanePoint, period: Period) -> (IVec2, Vec2) {
    let cell_y = if period.v > 0 { rem_floor(pos.cell.y, period.v as i32) } else { pos.cell.y };
    if period.u == 0 {
        return skewed_coord(PlanePoint { cell: IVec2::new(pos.cell.x, cell_y), frac: pos.frac });
    }
    let cell_x = rem_floor(pos.cell.x, period.u as i32) as u32;
    let num = period.ids_u * cell_x;
    let quotient = num / period.u;
    let remainder = num - quotient * period.u;
    let rate = period.ids_u as f32 * period.inv_u;
    let tx = remainder as f32 * period.inv_u + rate * pos.frac.x - 2.0 * pos.frac.y;
    let int_x = (quotient as i32).wrapping_sub(cell_y.wrapping_mul(2));
    let int_y = cell_y.wrapping_mul(4);
    split_skewed(IVec2::new(int_x, int_y), Vec2::new(tx, 4.0 * pos.frac.y))
}

/// The representative of `vertex` under the period: 0 <= id.y < 4 P_v (moving id.x by 2 P_v per
/// 4 P_v in id.y), then id.x modulo N_u.
#[inline]
pub fn canonical_vertex(vertex: IVec2, period: Period) -> IVec2 {
    let mut id = vertex;
    if period.v > 0 {
        let rows = 4 * period.v as i32;
        let y = rem_floor(id.y, rows);
        let turns = (id.y - y) / rows;
        id = IVec2::new(id.x.wrapping_add(turns.wrapping_mul(2 * period.v as i32)), y);
    }
    if period.u > 0 {
        id.x = rem_floor(id.x, period.ids_u as i32);
    }
    id
}

/// The triangle of `pos` on the periodic grid, with canonical vertex ids (the aperiodic
/// [`triangle_grid`] when `period` is [`Period::NONE`]).
#[inline]
pub fn periodic_grid(pos: PlanePoint, period: Period) -> TriangleGrid {
    if period.is_none() {
        return triangle_grid(pos);
    }
    let (base_id, f) = periodic_coord(pos, period);
    let mut g = triangle_of(base_id, f);
    for i in 0..3 {
        g.vertex[i] = canonical_vertex(g.vertex[i], period);
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn point(x: f64, y: f64) -> PlanePoint {
        PlanePoint::from_f64(glam::DVec2::new(x, y))
    }

    #[test]
    fn a_query_and_its_translate_by_a_period_meet_the_same_patches() {
        let mut r = Rng::new(3);
        for (u, v) in [(1, 0), (0, 1), (3, 2), (15, 0), (7, 9), (MAX_PERIOD, MAX_PERIOD)] {
            let p = Period::new(u, v).unwrap();
            for _ in 0..500 {
                let (x, y) = (r.f32() as f64 * 40.0 - 20.0, r.f32() as f64 * 40.0 - 20.0);
                let (k, l) = ((r.next_u64() % 7) as f64 - 3.0, (r.next_u64() % 7) as f64 - 3.0);
                let a = periodic_grid(point(x, y), p);
                let b = periodic_grid(point(x + k * u as f64, y + l * v as f64), p);
                // The fraction is the same f32 only when the translate is exact in f64 -> f32.
                let (pa, pb) = (point(x, y), point(x + k * u as f64, y + l * v as f64));
                if pa.frac == pb.frac {
                    assert_eq!(a, b, "period {p} at ({x}, {y}) + ({k}, {l}) periods");
                }
            }
        }
    }

    #[test]
    fn the_grid_is_continuous_across_the_wrap() {
        // Just below P_u and just above 0 (wrapped): the same vertices, weights and offsets as
        // the continuous plane would have there, within f32 rounding.
        for u in [1u32, 2, 5, 15, 64] {
            let p = Period::new(u, 0).unwrap();
            for y in [0.1f64, 0.37, 0.8] {
                let eps = 1e-4;
                let below = periodic_grid(point(u as f64 - eps, y), p);
                let above = periodic_grid(point(eps, y), p);
                let at = periodic_grid(point(0.0, y), p);
                for g in [below, above] {
                    let shared = g.vertex.iter().filter(|v| at.vertex.contains(v)).count();
                    assert!(shared >= 2, "period {u}: {g:?} vs {at:?}");
                }
            }
            assert!((p.grid_scale_u() - 1.0).abs() <= 0.145 / u as f32, "{}", p.grid_scale_u());
        }
        // Along v the grid is not rescaled.
        let p = Period::new(0, 3).unwrap();
        let a = periodic_grid(point(0.4, 3.0 - 1e-5), p);
        let b = periodic_grid(point(0.4, 0.0), p);
        assert!(a.vertex.iter().filter(|v| b.vertex.contains(v)).count() >= 2, "{a:?} {b:?}");
    }

    #[test]
    fn no_period_is_the_aperiodic_grid_and_bad_periods_are_refused() {
        let q = point(1e6, -3.25);
        assert_eq!(periodic_grid(q, Period::NONE), triangle_grid(q));
        assert!(Period::new(MAX_PERIOD + 1, 0).is_err());
        assert_eq!(Period::new(1, 0).unwrap().ids_u(), 3);
        assert_eq!(Period::new(15, 0).unwrap().ids_u(), 52);
        assert_eq!(Period::new(4, 0).unwrap().to_string(), "4 x -");
        // Weights stay a partition of unity on the rescaled grid.
        let p = Period::new(2, 5).unwrap();
        let mut r = Rng::new(1);
        for _ in 0..200 {
            let g = periodic_grid(point(r.f32() as f64 * 100.0 - 50.0, r.f32() as f64 * 100.0 - 50.0), p);
            assert!((g.w.iter().sum::<f32>() - 1.0).abs() < 1e-5 && g.w.iter().all(|w| *w >= -1e-6), "{g:?}");
            assert!(g.vertex.iter().all(|v| (0..p.ids_u() as i32).contains(&v.x) && (0..20).contains(&v.y)), "{g:?}");
        }
    }
}
