//! Positions on the infinite plane, exact at any distance.
//!
//! A position is an integer cell (which copy of the example, i32 per axis: +-2^31 example widths)
//! plus a fractional part in [0, 1) within it. f32 uv would lose every texel of a 400-texel
//! example beyond ~2^15 example widths; this representation keeps the same precision at 2^30
//! widths as at the origin, and its integer part feeds integer hashes identically on CPU and GPU.

use glam::{DVec2, IVec2, Vec2};

/// A point on the infinite plane in example units (1 = one example width).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanePoint {
    /// Integer part.
    pub cell: IVec2,
    /// Fractional part, each component in [0, 1).
    pub frac: Vec2,
}

impl PlanePoint {
    /// The origin.
    pub const ORIGIN: PlanePoint = PlanePoint { cell: IVec2::ZERO, frac: Vec2::ZERO };

    /// From a cell and any offset (carried into the cell so frac ends in [0, 1)).
    #[inline]
    pub fn new(cell: IVec2, offset: Vec2) -> Self {
        let fl = crate::num::floor2(offset);
        let mut frac = offset - fl;
        let mut cell = cell + fl.as_ivec2();
        // offset - floor(offset) can round up to exactly 1.0 for tiny negative offsets.
        if frac.x >= 1.0 {
            frac.x = 0.0;
            cell.x += 1;
        }
        if frac.y >= 1.0 {
            frac.y = 0.0;
            cell.y += 1;
        }
        Self { cell, frac }
    }

    /// From f64 coordinates (exact to 2^-22 example widths up to 2^30 widths).
    pub fn from_f64(p: DVec2) -> Self {
        let fl = p.floor();
        Self::new(fl.as_ivec2(), (p - fl).as_vec2())
    }

    /// From f32 coordinates near the origin.
    pub fn from_uv(uv: Vec2) -> Self {
        Self::new(IVec2::ZERO, uv)
    }

    /// As f64 coordinates.
    pub fn to_f64(self) -> DVec2 {
        self.cell.as_dvec2() + self.frac.as_dvec2()
    }

    /// This point moved by `delta` example widths.
    #[inline]
    pub fn offset(self, delta: Vec2) -> Self {
        Self::new(self.cell, self.frac + delta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalises_and_round_trips() {
        let p = PlanePoint::new(IVec2::new(3, -2), Vec2::new(2.25, -0.5));
        assert_eq!(p.cell, IVec2::new(5, -3));
        assert_eq!(p.frac, Vec2::new(0.25, 0.5));
        let far = PlanePoint::from_f64(DVec2::new((1u64 << 30) as f64 + 0.125, -((1u64 << 30) as f64) + 0.75));
        assert_eq!(far.cell, IVec2::new(1 << 30, -(1 << 30)));
        assert_eq!(far.frac, Vec2::new(0.125, 0.75));
        let tiny = PlanePoint::new(IVec2::ZERO, Vec2::new(-1e-9, 0.0));
        assert!(tiny.frac.x < 1.0 && tiny.frac.x >= 0.0);
    }
}
