//! Where each vertex's patch reads the example: a random placement, optionally rotated.
//!
//! GPU twin: `shaders/patch.wgsl`.
//!
//! Every blending method covers the plane with patches, one per vertex of the
//! [triangle grid](super::triangle_grid): the query at offset `rel` from the vertex's tile centre
//! reads the example at `origin + R rel`, where `origin` and the rotation R are drawn from the
//! vertex's [hash](super::hash). Two placements:
//!
//! - [`Placement::Inside`] (the default): `origin` is drawn so that the whole patch (the hexagon
//!   of radius [`TILE_RADIUS`] around it, or its circumscribed circle when rotated) lies inside
//!   the example, and fetches clamp to the edge. No patch ever crosses the example's border, so
//!   a non-tileable example (a measured patch) shows no seam anywhere. Cost: origins range over
//!   0.42 x 0.5 example widths instead of the whole example (0.42 x 0.42 with rotation), so the
//!   placement reads central texels more often than border ones ([`coverage`]: the origin range
//!   convolved with the patch, weighted by w^2). Histogram blending compensates exactly: it
//!   Gaussianizes with coverage-weighted ranks, so the values the blend sees are Gaussian and
//!   T^-1 maps them back to the example's *unweighted* histogram (measured: the same W1 as wrap
//!   placement). Linear blending and hex-tiling have no such transform and show a slightly
//!   centre-weighted histogram (hex: W1 0.06 std against 0.04 with wrap on the test stone).
//! - [`Placement::Wrap`]: Heitz and Neyret's and Mikkelsen's original, `uv + hash(vertex)` with
//!   wrapping fetches: every offset of the example is used, but a patch that straddles the
//!   example's border shows the border as a seam unless the example is tileable (the paper
//!   pre-processed its examples to be tileable). Kept for tileable examples and for the seam
//!   tests, which measure exactly this.
//!
//! Rejected: blending the example with its wrapped copy near the border (a "tileable-ised"
//! example) changes the example's content and histogram; searching offsets that avoid the border
//! per query (not dynamic); mirror addressing (mirrored structure is visible on oriented
//! materials and flips the features' meaning relative to the light direction).
//!
//! Rotation (hex-tiling's option) rotates the *positional* features only: a BTF's features also
//! encode how the texel responds to the light direction, and that is not rotated with them
//! (doing so would need one MLP evaluation per patch). It is therefore off by default; on
//! isotropic materials it hides repetition further.

use glam::{IVec2, Vec2};

use super::hash::vertex_random;
pub use super::triangle_grid::TILE_RADIUS;

/// How patches are placed in the example.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Placement {
    /// Each patch lies wholly inside the example (no seams on non-tileable examples).
    #[default]
    Inside,
    /// Offsets over the whole example with wrapping (the original methods; needs a tileable
    /// example to be seamless).
    Wrap,
}

impl Placement {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Placement::Inside => "inside",
            Placement::Wrap => "wrap",
        }
    }

    /// Addressing of the fetches that go with the placement.
    pub fn addressing(self) -> crate::model::plane::Addressing {
        match self {
            Placement::Inside => crate::model::plane::Addressing::Clamp,
            Placement::Wrap => crate::model::plane::Addressing::Wrap,
        }
    }
}

/// sqrt(3) / 2: the hexagon's half-height over its circumradius.
const HALF_SQRT3: f32 = 0.866_025_4;

/// Half-extent of a patch around its origin, example widths: the hexagon's (radius, radius
/// sqrt(3)/2), or its circumscribed circle's when rotated.
#[inline]
pub fn patch_half_extent(rotation: f32) -> Vec2 {
    if rotation > 0.0 { Vec2::splat(TILE_RADIUS) } else { Vec2::new(TILE_RADIUS, TILE_RADIUS * HALF_SQRT3) }
}

/// The example uv that the patch of `vertex` shows at offset `rel` from the vertex's tile
/// centre; `frac` is the query's fractional position (used by [`Placement::Wrap`]). `rotation`
/// in [0, 1] scales a random angle in [-pi, pi).
#[inline]
pub fn patch_uv(vertex: IVec2, rel: Vec2, frac: Vec2, seed: u32, rotation: f32, placement: Placement) -> Vec2 {
    let r = vertex_random(vertex, seed);
    let rel_rot = if rotation > 0.0 {
        let angle = (2.0 * r.z - 1.0) * std::f32::consts::PI * rotation;
        let (si, cs) = angle.sin_cos();
        Vec2::new(cs * rel.x - si * rel.y, si * rel.x + cs * rel.y)
    } else {
        rel
    };
    match placement {
        Placement::Inside => {
            let half = patch_half_extent(rotation);
            let origin = half + (Vec2::ONE - 2.0 * half) * Vec2::new(r.x, r.y);
            origin + rel_rot
        }
        // (uv - cen) R + cen + hash = uv + (R rel - rel) + hash, taken modulo 1 by the fetch.
        Placement::Wrap => frac + (rel_rot - rel) + Vec2::new(r.x, r.y),
    }
}

/// Exponent of the hat weight in [`coverage`]: a variance-preserving blend sees each patch with
/// weight w_i^2 / sum_j w_j^2.
pub const COVERAGE_EXPONENT: i32 = 2;

/// How much each texel of a `width` x `height` example is seen by blended patches under
/// `placement` (relative, mean 1 over the example): the density of origin + rel for an origin
/// uniform over its range and rel over the patch, weighted by the hat weight^[`COVERAGE_EXPONENT`].
/// `None` for [`Placement::Wrap`] (every texel equally). Computed with a summed-area table of
/// the weight on a 256 x 256 grid over the patch, O(1) per texel.
pub fn coverage(width: u32, height: u32, placement: Placement) -> Option<Vec<f32>> {
    if placement == Placement::Wrap {
        return None;
    }
    let half = patch_half_extent(0.0);
    // Weight samples at offsets r = (i + 0.5) * step - half over the patch's bounding box.
    const M: usize = 256;
    let step = 2.0 * half / M as f32;
    let mut sat = vec![0.0f64; (M + 1) * (M + 1)];
    for j in 0..M {
        for i in 0..M {
            let r = Vec2::new((i as f32 + 0.5) * step.x - half.x, (j as f32 + 0.5) * step.y - half.y);
            let p = r * super::triangle_grid::GRID_SCALE;
            let ds = Vec2::new(p.x + super::triangle_grid::SKEW[0][1] * p.y, super::triangle_grid::SKEW[1][1] * p.y);
            let hat = (1.0 - ds.x.abs().max(ds.y.abs()).max((ds.x + ds.y).abs())).max(0.0) as f64;
            let k = hat.powi(COVERAGE_EXPONENT);
            sat[(j + 1) * (M + 1) + i + 1] =
                k + sat[j * (M + 1) + i + 1] + sat[(j + 1) * (M + 1) + i] - sat[j * (M + 1) + i];
        }
    }
    // Sum of samples with index range [i0, i1) x [j0, j1).
    let rect = |i0: usize, i1: usize, j0: usize, j1: usize| {
        if i1 <= i0 || j1 <= j0 {
            0.0
        } else {
            sat[j1 * (M + 1) + i1] - sat[j0 * (M + 1) + i1] - sat[j1 * (M + 1) + i0] + sat[j0 * (M + 1) + i0]
        }
    };
    // Texel p is read at rel = r when the origin p - r lies in [half, 1 - half].
    // Samples i with a <= (i + 0.5) step - half <= b: the index range [first, end).
    let range = |a: f32, b: f32, axis_half: f32, axis_step: f32| {
        let first = ((a + axis_half) / axis_step - 0.5).ceil().clamp(0.0, M as f32) as usize;
        let end = (((b + axis_half) / axis_step - 0.5).floor() + 1.0).clamp(0.0, M as f32) as usize;
        (first, end)
    };
    let mut c = Vec::with_capacity(width as usize * height as usize);
    for y in 0..height {
        let py = (y as f32 + 0.5) / height as f32;
        let (j0, j1) = range(py - (1.0 - half.y), py - half.y, half.y, step.y);
        for x in 0..width {
            let px = (x as f32 + 0.5) / width as f32;
            let (i0, i1) = range(px - (1.0 - half.x), px - half.x, half.x, step.x);
            c.push(rect(i0, i1, j0, j1));
        }
    }
    let mean = c.iter().sum::<f64>() / c.len() as f64;
    Some(c.iter().map(|&v| if mean > 0.0 { (v / mean) as f32 } else { 1.0 }).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::position::PlanePoint;
    use crate::synth::triangle_grid::triangle_grid;

    #[test]
    fn inside_patches_never_leave_the_example() {
        let mut rng = crate::rng::Rng::new(7);
        for rotation in [0.0, 0.5, 1.0] {
            for _ in 0..20_000 {
                let pos = PlanePoint::new(
                    glam::IVec2::new(rng.next_u64() as i32, rng.next_u64() as i32),
                    Vec2::new(rng.f32(), rng.f32()),
                );
                let g = triangle_grid(pos);
                for i in 0..3 {
                    if g.w[i] <= 0.0 {
                        continue;
                    }
                    let uv = patch_uv(g.vertex[i], g.rel[i], pos.frac, 3, rotation, Placement::Inside);
                    assert!(
                        uv.min_element() >= -1e-5 && uv.max_element() <= 1.0 + 1e-5,
                        "rotation {rotation}: patch of {:?} (w {}) reads {uv}",
                        g.vertex[i],
                        g.w[i]
                    );
                }
            }
        }
    }

    #[test]
    fn patches_are_rigid_copies() {
        // Two queries under the same vertex are as far apart in the example as on the plane.
        let a = PlanePoint::from_uv(Vec2::new(0.40, 0.30));
        let b = PlanePoint::from_uv(Vec2::new(0.43, 0.31));
        let (ga, gb) = (triangle_grid(a), triangle_grid(b));
        let (i, j) = (0..9)
            .map(|k| (k / 3, k % 3))
            .find(|&(i, j)| ga.vertex[i] == gb.vertex[j])
            .expect("neighbouring queries share a vertex");
        let v = ga.vertex[i];
        for placement in [Placement::Inside, Placement::Wrap] {
            for rotation in [0.0, 1.0] {
                let ua = patch_uv(v, ga.rel[i], a.frac, 1, rotation, placement);
                let ub = patch_uv(v, gb.rel[j], b.frac, 1, rotation, placement);
                let d = (ub - ua).length() - (b.frac - a.frac).length();
                assert!(d.abs() < 1e-5, "{placement:?} rotation {rotation}: distance changed by {d}");
            }
        }
    }
}
