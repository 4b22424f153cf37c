//! Hex-tiling (Mikkelsen 2022, JCGT 11(3)), on C-channel planes.
//!
//! GPU twin: `shaders/hex_tile.wgsl`: same names, same step order.
//!
//! # Per query
//!
//! 1. [`periodic_grid`] (the [triangle grid](super::triangle_grid), periodic when asked; Mikkelsen's branch-free form; his matrix is the correct, equilateral
//!    one): vertices v_i and barycentric weights w_i.
//! 2. [`patch_uv`]: each vertex's hexagonal tile, optionally rotated about its centre by a
//!    hashed angle ([`HexOptions::rotation`]); fetch the example there at the footprint's level
//!    of detail (the footprint is a scalar, so rotating it changes nothing): c_i.
//! 3. Importance D_i: the first principal component of c_i mapped to [0, 1] by the example's
//!    range ([`Decorrelation::importance`]; Mikkelsen uses luminance for colour), softened to
//!    lerp(1, D_i, [`HexOptions::falloff`]).
//! 4. W_i = D_i w_i^[`HexOptions::exponent`], normalised; then the contrast gain g(W; r),
//!    k = log(1 - r) / log(0.5): 0.5 (2x)^k below 0.5, 1 - 0.5 (2 - 2x)^k above; renormalised.
//! 5. The blend sum_i W_i c_i.
//!
//! The w^7 weights make each hexagon's centre show one tile nearly alone and confine the
//! mixing to narrow bands at tile borders, where the importance lets the brighter (larger PC1)
//! sample win instead of averaging: sharper than linear blending, but, unlike histogram
//! blending, the transition bands do shift the histogram a little (measured in the tests).
//!
//! Precomputed: the example's [`Pyramid`] and PCA basis, at load time.
//!
//! Rejected: Mikkelsen's rotation angle from the vertex coordinates (|x y| + |x + y| + pi:
//! overflows and aliases for far vertices) in favour of the vertex hash; luminance weights on
//! feature planes (no meaning for learned features).

use super::decorrelate::Decorrelation;
use super::patch::{Placement, patch_uv};
use super::period::{Period, periodic_grid};
use super::pyramid::Pyramid;
use crate::error::{Error, Result};
use crate::model::plane::MAX_CHANNELS;
use crate::position::PlanePoint;

/// Parameters of hex-tiling (defaults: Mikkelsen's demo, rotation off).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HexOptions {
    /// Contrast r of the weight gain in [0, 1); 0.5 leaves the weights as they are, larger
    /// values sharpen the transitions. Default 0.7.
    pub contrast: f32,
    /// Per-tile rotation strength in [0, 1]: the angle is drawn in [-pi, pi) times this.
    /// Default 0 (rotation rotates features but not their response to light: see
    /// [`super::patch`]).
    pub rotation: f32,
    /// How much the importance counts, in [0, 1]: D = lerp(1, importance, falloff). Default 0.6.
    pub falloff: f32,
    /// Exponent of the barycentric weights, >= 1. Default 7.
    pub exponent: f32,
}

impl Default for HexOptions {
    fn default() -> Self {
        Self { contrast: 0.7, rotation: 0.0, falloff: 0.6, exponent: 7.0 }
    }
}

impl HexOptions {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |what: &str, v: f32, range: &str| Err(Error::InvalidArgument(format!("hex {what} {v} outside {range}")));
        if !(0.0..1.0).contains(&self.contrast) {
            return bad("contrast", self.contrast, "[0, 1)");
        }
        if !(0.0..=1.0).contains(&self.rotation) {
            return bad("rotation", self.rotation, "[0, 1]");
        }
        if !(0.0..=1.0).contains(&self.falloff) {
            return bad("falloff", self.falloff, "[0, 1]");
        }
        if !(1.0..=64.0).contains(&self.exponent) {
            return bad("exponent", self.exponent, "[1, 64]");
        }
        Ok(())
    }
}

/// Mikkelsen's contrast gain of one weight: k = log(1 - r) / log(0.5).
#[inline]
pub fn gain(x: f32, r: f32) -> f32 {
    let k = (1.0 - r).ln() / 0.5f32.ln();
    if x < 0.5 { 0.5 * (2.0 * x).powf(k) } else { 1.0 - 0.5 * (2.0 - 2.0 * x).powf(k) }
}

/// The blend weights from barycentric weights `w` and importances `d` (already in [0, 1]).
#[inline]
pub fn hex_weights(w: [f32; 3], d: [f32; 3], o: &HexOptions) -> [f32; 3] {
    let mut big_w = [0.0f32; 3];
    for i in 0..3 {
        let di = 1.0 + o.falloff * (d[i] - 1.0);
        big_w[i] = di * w[i].max(0.0).powf(o.exponent);
    }
    let s = big_w[0] + big_w[1] + big_w[2];
    for v in &mut big_w {
        *v /= s;
    }
    if o.contrast != 0.5 {
        for v in &mut big_w {
            *v = gain(*v, o.contrast);
        }
        let s = big_w[0] + big_w[1] + big_w[2];
        for v in &mut big_w {
            *v /= s;
        }
    }
    big_w
}

/// Hex-tiling at `pos` into `out[..channels]` (`side` = max(width, height) of the example);
/// returns the blend weights W_i (for diagnostics).
#[allow(clippy::too_many_arguments, reason = "mirrors the shader entry's inputs")]
#[inline]
pub fn fetch(
    pyramid: &Pyramid,
    decorrelation: &Decorrelation,
    side: f32,
    options: &HexOptions,
    pos: PlanePoint,
    footprint: f32,
    seed: u32,
    placement: Placement,
    period: Period,
    out: &mut [f32],
) -> [f32; 3] {
    let c = pyramid.channels();
    let grid = periodic_grid(pos, period);
    let lod = pyramid.lod(footprint * side);
    let mut col = [[0.0f32; MAX_CHANNELS]; 3];
    let mut d = [0.0f32; 3];
    for i in 0..3 {
        let uv = patch_uv(grid.vertex[i], grid.rel[i], pos.frac, seed, options.rotation, placement);
        pyramid.fetch(uv, lod, placement.addressing(), &mut col[i]);
        d[i] = decorrelation.importance(&col[i]);
    }
    let big_w = hex_weights(grid.w, d, options);
    for ch in 0..c {
        out[ch] = big_w[0] * col[0][ch] + big_w[1] * col[1][ch] + big_w[2] * col[2][ch];
    }
    big_w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_and_weights() {
        assert!((gain(0.25, 0.5) - 0.25).abs() < 1e-6, "r = 0.5 is the identity");
        assert!(gain(0.25, 0.7) < 0.25 && gain(0.75, 0.7) > 0.75, "r > 0.5 sharpens");
        assert!((gain(0.5, 0.7) - 0.5).abs() < 1e-6);
        let o = HexOptions::default();
        let w = hex_weights([0.6, 0.3, 0.1], [0.5; 3], &o);
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(w[0] > 0.99, "w^7 makes the nearest tile dominate: {w:?}");
        // Equal barycentric weights: the more important sample wins.
        let w = hex_weights([1.0 / 3.0; 3], [1.0, 0.0, 0.0], &o);
        assert!(w[0] > w[1] && (w[1] - w[2]).abs() < 1e-6, "{w:?}");
        // A vertex with zero weight stays at zero.
        let w = hex_weights([0.5, 0.5, 0.0], [0.2, 0.9, 1.0], &o);
        assert_eq!(w[2], 0.0);
        assert!(HexOptions { contrast: 1.0, ..o }.validate().is_err());
        assert!(HexOptions { exponent: 0.5, ..o }.validate().is_err());
        assert!(o.validate().is_ok());
    }
}
