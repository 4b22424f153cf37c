//! Naive linear blending of random patches: the baseline that histogram-preserving blending
//! improves on.
//!
//! GPU twin: `shaders/linear_blend.wgsl`.
//!
//! Same triangle grid, same patches and offsets as [`super::histogram`], but the three fetched
//! example values are blended with the barycentric weights directly: sum_i w_i x_i. Where the
//! weights are mixed (the middle of every triangle: w = 1/3 each) the variance of the blend of
//! independent patches drops to sum_i w_i^2 = 1/3 of the example's, so the histogram contracts
//! towards the mean and contrast visibly pulses with the grid. It exists to measure that: the
//! histogram tests report its Wasserstein distance to the example next to histogram blending's.

use super::patch::{Placement, patch_uv};
use super::period::{Period, periodic_grid};
use super::pyramid::Pyramid;
use crate::model::plane::MAX_CHANNELS;
use crate::position::PlanePoint;

/// The linear blend at `pos` into `out[..channels]` (`side` = max(width, height) of the example).
#[allow(clippy::too_many_arguments, reason = "mirrors the shader entry's inputs")]
#[inline]
pub fn fetch(
    pyramid: &Pyramid,
    side: f32,
    pos: PlanePoint,
    footprint: f32,
    seed: u32,
    placement: Placement,
    period: Period,
    out: &mut [f32],
) {
    let c = pyramid.channels();
    let grid = periodic_grid(pos, period);
    let lod = pyramid.lod(footprint * side);
    let mut x = [0.0f32; MAX_CHANNELS];
    out[..c].fill(0.0);
    for i in 0..3 {
        let uv = patch_uv(grid.vertex[i], grid.rel[i], pos.frac, seed, 0.0, placement);
        pyramid.fetch(uv, lod, placement.addressing(), &mut x);
        for (o, v) in out[..c].iter_mut().zip(&x[..c]) {
            *o += grid.w[i] * v;
        }
    }
}
