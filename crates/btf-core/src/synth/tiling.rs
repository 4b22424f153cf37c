//! Plain tiling: the example repeated periodically (the baseline every other method improves on).
//!
//! GPU twin: `shaders/tiling.wgsl`; the positional plane's default fetch
//! ([`crate::model::neural::TiledPlane`]) is the same thing at level of detail 0.
//!
//! The query's fractional position is the example uv, exactly at any distance (the integer cell
//! is dropped). Fetches wrap, so a non-tileable example shows its border as a seam once per
//! example width, and the output repeats with the example's period: both are what the seam and
//! repetition tests measure against. Minification goes through the example's [`Pyramid`]
//! (wrapping at every level).

use super::pyramid::Pyramid;
use crate::model::plane::Addressing;
use crate::position::PlanePoint;

/// The tiled example at `pos` (footprint in example widths; `side` = max(width, height) of the
/// example in texels) into `out[..channels]`.
#[inline]
pub fn fetch(pyramid: &Pyramid, side: f32, pos: PlanePoint, footprint: f32, out: &mut [f32]) {
    let lod = pyramid.lod(footprint * side);
    pyramid.fetch(pos.frac, lod, Addressing::Wrap, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::plane::FeaturePlane;
    use glam::{IVec2, Vec2};

    #[test]
    fn periodic_and_exact_at_texel_centres_far_away() {
        let data: Vec<f32> = (0..20).map(|i| i as f32).collect();
        let p = Pyramid::new(FeaturePlane::from_data(5, 4, 1, data).unwrap()).unwrap();
        let mut a = [0.0];
        for cell in [IVec2::ZERO, IVec2::new(1 << 30, -(1 << 30)), IVec2::new(i32::MAX, i32::MIN)] {
            fetch(&p, 5.0, PlanePoint::new(cell, Vec2::new(0.5 / 5.0, 1.5 / 4.0)), 0.0, &mut a);
            assert_eq!(a[0], 5.0, "texel (0, 1) at cell {cell}");
        }
    }
}
