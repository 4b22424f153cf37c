//! The virtual gonioreflectometer: heightfield ray marching and the microfacet shading.
//!
//! Geometry (texel units): the material is a heightfield z = h(x, y) with h in [0, relief]
//! above the reference plane z = 0, the plane the measurement is rectified to (the sample holder,
//! i.e. the base of the relief). Texel p of a (view, light) image is the point where the view
//! ray meets that plane. The ray is marched down from z = relief to its first intersection q with
//! the heightfield (parallax and masking), the shading normal at q comes from the interpolated
//! height gradient, and a second march from q towards the light gives the (slightly soft)
//! visibility (self-shadowing).
//!
//! Heights and material parameters are stored on grid nodes at texel centres and interpolated
//! bilinearly. Two node sources implement [`Nodes`]: the precomputed [`Grid`] around the patch
//! and [`OnDemand`], which evaluates the analytic field node by node anywhere on the infinite
//! plane (about a hundred times slower) and agrees with the grid where both exist.

use glam::{Vec2, Vec3};

use super::materials::{Field, Surface};
use crate::direction::Direction;
use crate::error::Result;

/// Horizontal march step of both rays, texels. Bounds how thin a feature may be and still be
/// hit; bilinear heights on a one-texel grid have no features much thinner than a texel.
pub(crate) const STEP: f32 = 0.5;
/// Bisection steps after the march brackets the hit (each halves the bracket; a final secant
/// step makes the hit exact on a locally planar surface).
const REFINE: u32 = 4;
/// Most march steps of one ray (reached only by directions within a few degrees of the horizon).
const MAX_STEPS: u32 = 512;
/// Smallest |z| of a direction used for tracing: directions flatter than 88 degrees from the
/// normal are traced as if at 88 degrees (their shading uses the true direction).
pub(crate) const MIN_TRACE_Z: f32 = 0.034_899_5; // cos(88 deg)
/// Slack above the top and below the base of the relief where the view march starts and ends, texels.
const EPS: f32 = 1e-3;
/// Height the shadow ray starts above the hit point, texels: hides the difference between the
/// bilinear surface and the interpolated normal.
const SHADOW_BIAS: f32 = 0.02;
/// Penumbra half-width at the occluder, texels, and its growth per texel of distance
/// (tan of the light's apparent radius, about 2.3 degrees): the shadow is soft over
/// [-PENUMBRA_0 - PENUMBRA_SLOPE t, +...] of clearance, which keeps edges from aliasing.
const PENUMBRA_0: f32 = 0.12;
const PENUMBRA_SLOPE: f32 = 0.04;
/// Smallest GGX alpha a material may use (keeps the highlight peak, 1 / (pi alpha^2), finite
/// and below about 800).
pub(crate) const MIN_ALPHA: f32 = 0.02;
/// Roughness of the sheen (Charlie) lobe.
const SHEEN_ROUGHNESS: f32 = 0.4;

/// Interpolated shading attributes of one grid node or hit point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Attr {
    /// albedo r, g, b; alpha; f0; sheen; dh/dx; dh/dy (texels per texel).
    pub(crate) v: [f32; 8],
}

impl Attr {
    fn from_surface(s: &Surface, grad: Vec2) -> Self {
        Self { v: [s.albedo.x, s.albedo.y, s.albedo.z, s.alpha, s.f0, s.sheen, grad.x, grad.y] }
    }

    pub(crate) fn albedo(&self) -> Vec3 {
        Vec3::new(self.v[0], self.v[1], self.v[2])
    }

    /// The unit shading normal of the heightfield with this gradient.
    pub(crate) fn normal(&self) -> Vec3 {
        Vec3::new(-self.v[6], -self.v[7], 1.0).normalize()
    }

    /// Bilinear blend of four nodes (weights of the standard tensor-product form).
    #[inline]
    fn bilinear(a: &Attr, b: &Attr, c: &Attr, d: &Attr, fx: f32, fy: f32) -> Attr {
        let mut out = Attr::default();
        for k in 0..8 {
            let top = a.v[k] + (b.v[k] - a.v[k]) * fx;
            let bot = c.v[k] + (d.v[k] - c.v[k]) * fx;
            out.v[k] = top + (bot - top) * fy;
        }
        out
    }
}

/// A source of node heights and attributes, interpolated bilinearly at texel positions p
/// (node (i, j) sits at the texel centre (i + 0.5, j + 0.5)).
pub(crate) trait Nodes {
    /// Height at p, texels.
    fn height(&self, p: Vec2) -> f32;
    /// Attributes at p.
    fn attr(&self, p: Vec2) -> Attr;
}

/// Splits a texel position into the lower node index and the fraction towards the next node.
#[inline]
fn split(p: f32) -> (i32, f32) {
    let u = p - 0.5;
    let f = crate::num::floor(u);
    (f as i32, u - f)
}

/// Precomputed nodes over [-pad, size + pad)^2, addressed clamp-to-edge.
#[derive(Clone)]
pub(crate) struct Grid {
    pad: i32,
    side: usize,
    heights: Vec<f32>,
    attrs: Vec<Attr>,
}

impl Grid {
    /// Evaluates `field` at every node of a `size` + 2 `pad` square (heights scaled by `relief`),
    /// in parallel over rows, then the central-difference gradients.
    pub(crate) fn build(field: &Field, size: u32, pad: u32, relief: f32) -> Result<Self> {
        use rayon::prelude::*;
        let side = size as usize + 2 * pad as usize;
        let n = side * side;
        let pad_i = pad as i32;
        let mut heights: Vec<f32> = crate::samples::try_zeroed(n)?;
        let mut attrs: Vec<Attr> = crate::samples::try_zeroed(n)?;
        heights.par_chunks_mut(side).zip(attrs.par_chunks_mut(side)).enumerate().for_each(|(y, (hrow, arow))| {
            let j = y as i32 - pad_i;
            for (x, (h, a)) in hrow.iter_mut().zip(arow.iter_mut()).enumerate() {
                let s = field.node(x as i32 - pad_i, j);
                *h = s.height * relief;
                *a = Attr::from_surface(&s, Vec2::ZERO);
            }
        });
        // Central differences (one-sided on the outermost nodes, which evaluations avoid).
        attrs.par_chunks_mut(side).enumerate().for_each(|(y, row)| {
            let h = |xx: usize, yy: usize| heights[yy * side + xx];
            let (y0, y1) = (y.saturating_sub(1), (y + 1).min(side - 1));
            for (x, a) in row.iter_mut().enumerate() {
                let (x0, x1) = (x.saturating_sub(1), (x + 1).min(side - 1));
                a.v[6] = (h(x1, y) - h(x0, y)) / (x1 - x0).max(1) as f32;
                a.v[7] = (h(x, y1) - h(x, y0)) / (y1 - y0).max(1) as f32;
            }
        });
        Ok(Self { pad: pad_i, side, heights, attrs })
    }

    /// Positions p whose bilinear stencil, including the gradients' own stencil, lies inside
    /// the grid: [lo, hi] on both axes.
    pub(crate) fn interior(&self) -> (f32, f32) {
        (-(self.pad as f32) + 1.5, (self.side as i32 - self.pad) as f32 - 2.0)
    }

    /// Clamped node index and fraction along one axis: the same float operations as
    /// [`split`], so that the grid and [`OnDemand`] agree bit for bit.
    #[inline]
    fn axis(&self, p: f32) -> (usize, f32) {
        let u = p - 0.5;
        let f = crate::num::floor(u);
        let i = (f as i32).saturating_add(self.pad);
        let max = self.side as i32 - 2;
        if i < 0 {
            (0, 0.0)
        } else if i > max {
            (max as usize, 1.0)
        } else {
            (i as usize, u - f)
        }
    }

    /// Node height at grid index (x, y) (not texel coordinates).
    pub(crate) fn node_height(&self, x: usize, y: usize) -> f32 {
        self.heights[y * self.side + x]
    }

    /// Node attributes at grid index (x, y).
    pub(crate) fn node_attr(&self, x: usize, y: usize) -> Attr {
        self.attrs[y * self.side + x]
    }

    /// Grid index of the node at the centre of texel (x, y) of the patch.
    pub(crate) fn index_of_texel(&self, x: u32, y: u32) -> (usize, usize) {
        (x as usize + self.pad as usize, y as usize + self.pad as usize)
    }
}

impl Nodes for Grid {
    #[inline]
    fn height(&self, p: Vec2) -> f32 {
        let (x, fx) = self.axis(p.x);
        let (y, fy) = self.axis(p.y);
        let i = y * self.side + x;
        let h = &self.heights;
        let top = h[i] + (h[i + 1] - h[i]) * fx;
        let bot = h[i + self.side] + (h[i + self.side + 1] - h[i + self.side]) * fx;
        top + (bot - top) * fy
    }

    #[inline]
    fn attr(&self, p: Vec2) -> Attr {
        let (x, fx) = self.axis(p.x);
        let (y, fy) = self.axis(p.y);
        let i = y * self.side + x;
        let a = &self.attrs;
        Attr::bilinear(&a[i], &a[i + 1], &a[i + self.side], &a[i + self.side + 1], fx, fy)
    }
}

/// Nodes computed from the analytic field when asked (anywhere on the infinite plane).
pub(crate) struct OnDemand<'a> {
    pub(crate) field: &'a Field,
    pub(crate) relief: f32,
}

impl OnDemand<'_> {
    fn h(&self, i: i32, j: i32) -> f32 {
        self.field.node(i, j).height * self.relief
    }

    fn node_attr(&self, i: i32, j: i32) -> Attr {
        let gx = (self.h(i + 1, j) - self.h(i - 1, j)) * 0.5;
        let gy = (self.h(i, j + 1) - self.h(i, j - 1)) * 0.5;
        Attr::from_surface(&self.field.node(i, j), Vec2::new(gx, gy))
    }
}

impl Nodes for OnDemand<'_> {
    fn height(&self, p: Vec2) -> f32 {
        let (x, fx) = split(p.x);
        let (y, fy) = split(p.y);
        let top = self.h(x, y) + (self.h(x + 1, y) - self.h(x, y)) * fx;
        let bot = self.h(x, y + 1) + (self.h(x + 1, y + 1) - self.h(x, y + 1)) * fx;
        top + (bot - top) * fy
    }

    fn attr(&self, p: Vec2) -> Attr {
        let (x, fx) = split(p.x);
        let (y, fy) = split(p.y);
        Attr::bilinear(
            &self.node_attr(x, y),
            &self.node_attr(x + 1, y),
            &self.node_attr(x, y + 1),
            &self.node_attr(x + 1, y + 1),
            fx,
            fy,
        )
    }
}

/// Per-(view, light) constants of the two marches.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Setup {
    /// Unit view direction (shading).
    pub(crate) v: Vec3,
    /// Unit light direction (shading).
    pub(crate) l: Vec3,
    /// Horizontal offset of the view ray per unit of height, texels per texel.
    dv: Vec2,
    /// Horizontal offset of the light ray per unit of height.
    dl: Vec2,
    /// The farthest any lookup of one evaluation lies from p, texels (per axis and overall).
    pub(crate) reach: f32,
    /// The same for the view's half alone ([`view_hit`]).
    pub(crate) view_reach: f32,
    relief: f32,
}

impl Setup {
    pub(crate) fn new(view: Direction, light: Direction, relief: f32) -> Self {
        let (v, l) = (view.vec(), light.vec());
        let slope = |d: Vec3| d.truncate() / d.z.max(MIN_TRACE_Z);
        let (dv, dl) = (slope(v), slope(l));
        let reach = (dv.length() + dl.length()) * (relief + 2.0 * EPS + SHADOW_BIAS) + 1e-3;
        let view_reach = dv.length() * (relief + 2.0 * EPS + SHADOW_BIAS) + 1e-3;
        Self { v, l, dv, dl, reach, view_reach, relief }
    }

    /// Grid padding (texels) that holds every lookup of an evaluation inside the patch for
    /// view and light directions whose slope tan(theta) is at most `max_tan`.
    pub(crate) fn padding(relief: f32, max_tan: f32) -> u32 {
        (2.0 * (relief + 2.0 * EPS + SHADOW_BIAS) * max_tan).ceil() as u32 + 3
    }
}

/// Everything one evaluation found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Trace {
    pub(crate) position: Vec3,
    pub(crate) normal: Vec3,
    pub(crate) visibility: f32,
    pub(crate) albedo: Vec3,
    pub(crate) value: Vec3,
}

/// Marches the view ray through texel position `p` of the reference plane down to its first hit.
#[inline]
fn hit_point<N: Nodes>(nodes: &N, s: &Setup, p: Vec2) -> Vec3 {
    let (z0, z1) = (s.relief + EPS, -EPS);
    let f = |z: f32| z - nodes.height(p + s.dv * z);
    let len = s.dv.length() * (z0 - z1);
    let n = ((len / STEP).ceil().min(MAX_STEPS as f32) as u32).max(1);
    let (mut za, mut fa) = (z0, f(z0));
    let (mut zb, mut fb) = (z1, f(z1));
    for k in 1..=n {
        let z = z0 + (z1 - z0) * (k as f32 / n as f32);
        let fz = f(z);
        if fz <= 0.0 {
            (zb, fb) = (z, fz);
            break;
        }
        (za, fa) = (z, fz);
    }
    // fa > 0 >= fb: the hit lies in (zb, za].
    for _ in 0..REFINE {
        let zm = 0.5 * (za + zb);
        let fm = f(zm);
        if fm > 0.0 {
            (za, fa) = (zm, fm);
        } else {
            (zb, fb) = (zm, fm);
        }
    }
    let t = if fa - fb > 0.0 { fa / (fa - fb) } else { 0.0 };
    let z = za + (zb - za) * t;
    (p + s.dv * z).extend(z)
}

/// Fraction of the light that reaches `q` (1 = lit, 0 = in shadow), soft at the edges.
#[inline]
fn visibility<N: Nodes>(nodes: &N, s: &Setup, q: Vec3) -> f32 {
    let climb = s.relief + EPS - q.z;
    let t_len = s.dl.length() * climb;
    if climb <= 0.0 || t_len < 1e-6 {
        return 1.0;
    }
    let n = ((t_len / STEP).ceil().min(MAX_STEPS as f32) as u32).max(1);
    let mut min_r = f32::MAX;
    for k in 1..=n {
        let a = k as f32 / n as f32;
        let z = q.z + SHADOW_BIAS + climb * a;
        let c = z - nodes.height(q.truncate() + s.dl * (climb * a));
        min_r = min_r.min(c / (PENUMBRA_0 + PENUMBRA_SLOPE * t_len * a));
        if min_r <= -1.0 {
            return 0.0;
        }
    }
    let x = (0.5 + 0.5 * min_r).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// BRDF times max(0, n.l): Lambert + GGX (Trowbridge-Reitz D, height-correlated Smith G,
/// Schlick F) + an optional Charlie sheen lobe (Estevez and Kulla 2017, with Neubelt and
/// Pettineo's visibility). Finite for every pair of unit vectors with n.z > 0.
#[inline]
pub(crate) fn brdf_cos(a: &Attr, n: Vec3, v: Vec3, l: Vec3) -> Vec3 {
    let nl = n.dot(l);
    if nl <= 0.0 {
        return Vec3::ZERO;
    }
    let nv = n.dot(v).clamp(0.0, 1.0);
    let sum = v + l;
    let h = if sum.length_squared() > 1e-12 { sum.normalize() } else { n };
    let nh = n.dot(h).clamp(0.0, 1.0);
    let vh = v.dot(h).clamp(0.0, 1.0);
    let alpha = a.v[3].max(MIN_ALPHA);
    let a2 = alpha * alpha;
    let dd = nh * nh * (a2 - 1.0) + 1.0;
    let d = a2 / (std::f32::consts::PI * dd * dd);
    // V = G / (4 n.l n.v), height-correlated Smith (Heitz 2014); the denominator is at least
    // n.l * alpha > 0.
    let vis = 0.5 / (nl * (nv * nv * (1.0 - a2) + a2).sqrt() + nv * (nl * nl * (1.0 - a2) + a2).sqrt());
    let f0 = a.v[4];
    let fresnel = f0 + (1.0 - f0) * (1.0 - vh).powi(5);
    let mut f = a.albedo() * std::f32::consts::FRAC_1_PI + Vec3::splat(d * vis * fresnel);
    let sheen = a.v[5];
    if sheen > 0.0 {
        let inv_r = 1.0 / SHEEN_ROUGHNESS;
        let sin_h = (1.0 - nh * nh).max(0.0).sqrt();
        let dc = (2.0 + inv_r) * sin_h.powf(inv_r) / std::f32::consts::TAU;
        let vc = 1.0 / (4.0 * (nl + nv - nl * nv));
        f += sheen * (0.5 + 0.5 * a.albedo()) * (dc * vc);
    }
    f * nl
}

/// The view's half of an evaluation at texel position `p`: the hit point of the view ray, its
/// attributes and normal. It does not depend on the light, so a dense generation computes it
/// once per (view, texel) and shares it between the lights ([`shade_hit`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct ViewHit {
    pub(crate) position: Vec3,
    pub(crate) attr: Attr,
    pub(crate) normal: Vec3,
}

/// [`ViewHit`] at `p` (only `s`'s view and relief are read).
#[inline]
pub(crate) fn view_hit<N: Nodes>(nodes: &N, s: &Setup, p: Vec2) -> ViewHit {
    let q = hit_point(nodes, s, p);
    let attr = nodes.attr(q.truncate());
    ViewHit { position: q, attr, normal: attr.normal() }
}

/// The light's half: shadow and BRDF at the view's hit. With `early_out`, points facing away
/// from the light skip the shadow march (their value is zero either way).
#[inline]
pub(crate) fn shade_hit<N: Nodes>(nodes: &N, s: &Setup, h: &ViewHit, early_out: bool) -> Trace {
    let (q, a, n) = (h.position, &h.attr, h.normal);
    let facing = n.dot(s.l) > 0.0;
    let visibility = if early_out && !facing { 0.0 } else { visibility(nodes, s, q) };
    let value = if facing && visibility > 0.0 { brdf_cos(a, n, s.v, s.l) * visibility } else { Vec3::ZERO };
    Trace { position: q, normal: n, visibility, albedo: a.albedo(), value }
}

/// One full evaluation at texel position `p`: [`view_hit`] then [`shade_hit`].
#[inline]
pub(crate) fn trace<N: Nodes>(nodes: &N, s: &Setup, p: Vec2, early_out: bool) -> Trace {
    shade_hit(nodes, s, &view_hit(nodes, s, p), early_out)
}
