//! Continuity at the pole of the half vector: f_D blended toward its ring mean as theta_h -> 0.
//! GPU twin: `shaders/pole.wgsl` (same names, same order).
//!
//! At theta_h = 0, the centre of every highlight, the MERL parametrisation's phi_h is
//! undefined: there d = Rz(-phi_h) light, so as h circles the normal at a small theta_h, d
//! sweeps the whole ring |d.xy| = sin theta_d of f_D's plane while h barely moves. A Triple
//! Plane whose f_D varies along that ring is discontinuous at the pole (a radial star with
//! coloured specks at the centre of every highlight); a physical BTF is not, since at
//! theta_h = 0 its value cannot depend on phi_h.
//!
//! The rule: the f_D features fed to the MLP are
//!
//! ```text
//! (1 - w) f_D(d) + w R(|d.xy|),   w = 1 - smoothstep(0, 1, |h.xy| / s0)
//! ```
//!
//! where R(rho) is the mean of f_D over the ring of radius rho (the concentric map's square of
//! half-side rho), and s0 = [`POLE_BLEND_TEXELS`] texels of f_H at its centre (sin theta_h of
//! 3.6 degrees for the default 32-texel planes: below it f_H cannot tell directions apart
//! anyway). At theta_h = 0 the features depend on theta_d alone, so the model is continuous
//! there; w reaches 0 at s0 with zero slope, and beyond it the model is the paper's. R is
//! tabulated from f_D whenever f_D changes ([`ring_table`]: `dir_resolution` entries, entry i
//! at rho = (i + 0.5) / n, each the mean of [`RING_SAMPLES_PER_ENTRY`] x n bilinear fetches
//! of f_D around its ring), kept as a plane of n x 1 texels and fetched like any plane (clamp,
//! at (rho, 0.5)). Nothing is stored per position or per query.
//!
//! Training sees the same rule: the gradient reaching R goes back to f_D through the ring
//! points it averaged ([`ring_table_adjoint`]), so the exact mirror pairs a dome measures
//! (which the pole rule of `rusinkiewicz.rs` puts at azimuth 0 of d) are fitted through R.
//!
//! Rejected: a continuity penalty on f_D's azimuthal variation (f_D is shared by every
//! theta_h, so it would flatten anisotropy and every off-pole effect too); blending at inference
//! only (the mirror pairs were fitted at one point of the ring, R differs from it).
//! Files record the rule (`config.pole_blend`); older files have none and evaluate as before.

use glam::{Vec2, Vec3};
use rayon::prelude::*;

use crate::concentric::disk_to_square;
use crate::model::plane::{Addressing, FeaturePlane, Taps};

/// Where the blend ends, in texels of f_H at its centre: w = 0 from |h.xy| = this many texels'
/// width of the concentric disk (2 / dir_resolution per texel).
pub const POLE_BLEND_TEXELS: f32 = 1.0;

/// Bilinear fetches of f_D per ring-table entry, per entry of the table (the outermost ring's
/// square has a perimeter of 4 planes' sides: 4 fetches per texel it crosses).
pub const RING_SAMPLES_PER_ENTRY: u32 = 4;

/// sin(theta_h) at which the blend ends for direction planes of `dir_resolution` texels.
#[inline]
pub fn pole_blend_sin(dir_resolution: u32) -> f32 {
    2.0 * POLE_BLEND_TEXELS / dir_resolution as f32
}

/// The ring weight w of a half vector (1 at the pole, 0 from `blend_sin` on; smoothstep).
#[inline]
pub fn ring_weight(half: Vec3, blend_sin: f32) -> f32 {
    let t = (half.truncate().length() / blend_sin).min(1.0);
    1.0 - t * t * (3.0 - 2.0 * t)
}

/// Plane coordinates of d's ring in the ring table: (|d.xy|, 0.5).
#[inline]
pub fn ring_coord(diff: Vec3) -> Vec2 {
    Vec2::new(diff.truncate().length(), 0.5)
}

/// The unit vectors of the `samples` ring points, point m at azimuth 2 pi (m + 0.5) / samples:
/// the same for every entry of the table.
fn ring_directions(samples: u32) -> Vec<Vec2> {
    (0..samples)
        .map(|m| {
            let phi = std::f32::consts::TAU * (m as f32 + 0.5) / samples as f32;
            let (s, c) = phi.sin_cos();
            Vec2::new(c, s)
        })
        .collect()
}

/// The taps in f_D of every ring point of ring-table entry `i` of `n` (the ring of radius
/// [`entry_radius`]), in point order.
fn entry_taps(plane_d: &FeaturePlane, dirs: &[Vec2], i: u32, n: u32) -> impl Iterator<Item = Taps> {
    let rho = entry_radius(i, n);
    dirs.iter().map(move |&u| plane_d.taps(disk_to_square(u * rho) * 0.5 + 0.5, Addressing::Clamp))
}

/// The radius of ring-table entry `i` of `n`.
#[inline]
fn entry_radius(i: u32, n: u32) -> f32 {
    (i as f32 + 0.5) / n as f32
}

/// The taps in f_D of every ring point of every ring-table entry (entry i's points at
/// `i * points..`): what [`ring_table`] fetches and its adjoint scatters through. They depend
/// on f_D's shape alone, so a trainer finds them once and keeps them (`RING_SAMPLES_PER_ENTRY`
/// n^2 taps of 32 bytes: 128 KB for the default 32-texel f_D), where each step's table
/// otherwise found them again (a concentric map and an atan2 a point).
#[derive(Clone, Debug, PartialEq)]
pub struct RingTaps {
    shape: (u32, u32, usize),
    points: usize,
    taps: Vec<Taps>,
}

impl RingTaps {
    /// The taps for `plane_d`'s shape, found in parallel over entries.
    pub fn new(plane_d: &FeaturePlane) -> Self {
        let n = plane_d.width();
        let dirs = ring_directions(RING_SAMPLES_PER_ENTRY * n);
        let points = dirs.len();
        let mut taps = vec![Taps { offsets: [0; 4], weights: [0.0; 4] }; n as usize * points];
        taps.par_chunks_mut(points.max(1)).enumerate().for_each(|(i, row)| {
            for (t, p) in row.iter_mut().zip(entry_taps(plane_d, &dirs, i as u32, n)) {
                *t = p;
            }
        });
        Self { shape: (plane_d.width(), plane_d.height(), plane_d.channels()), points, taps }
    }

    /// Whether these are `plane_d`'s taps (its shape).
    pub fn fits(&self, plane_d: &FeaturePlane) -> bool {
        self.shape == (plane_d.width(), plane_d.height(), plane_d.channels())
    }

    /// Entry `i`'s points' taps.
    fn entry(&self, i: usize) -> &[Taps] {
        &self.taps[i * self.points..(i + 1) * self.points]
    }
}

/// R: the ring means of `plane_d`, a plane of `plane_d.width()` x 1 texels with its channels.
pub fn ring_table(plane_d: &FeaturePlane) -> FeaturePlane {
    ring_table_with(plane_d, &RingTaps::new(plane_d))
}

/// [`ring_table`] through taps found before (`taps` must fit `plane_d`: [`RingTaps::fits`]).
/// The entries in parallel (each the same sum in the same order whatever the threads).
///
/// # Panics
/// If `taps` are another shape's.
pub fn ring_table_with(plane_d: &FeaturePlane, taps: &RingTaps) -> FeaturePlane {
    assert!(taps.fits(plane_d), "ring taps of another f_D shape");
    let n = plane_d.width();
    let c = plane_d.channels();
    let mut table =
        FeaturePlane::zeros(n, 1, c).expect("invariant: the table has f_D's width and channels, both valid");
    let inv = 1.0 / taps.points as f32;
    table.data_mut().par_chunks_mut(c).enumerate().for_each(|(i, row)| {
        let mut f = [0.0f32; crate::model::plane::MAX_CHANNELS];
        let mut sum = [0.0f32; crate::model::plane::MAX_CHANNELS];
        for t in taps.entry(i) {
            plane_d.fetch(t, &mut f[..c]);
            for k in 0..c {
                sum[k] += f[k];
            }
        }
        for k in 0..c {
            row[k] = sum[k] * inv;
        }
    });
    table
}

/// The adjoint of [`ring_table`]: adds to `grad_d` (f_D-shaped) what a gradient `grad_table`
/// (table-shaped) on R means for f_D.
pub fn ring_table_adjoint(plane_d: &FeaturePlane, grad_table: &[f32], grad_d: &mut [f32]) {
    ring_table_adjoint_with(plane_d, &RingTaps::new(plane_d), grad_table, grad_d);
}

/// [`ring_table_adjoint`] through taps found before (`taps` must fit `plane_d`), in entry and
/// point order.
///
/// # Panics
/// If `taps` are another shape's.
pub fn ring_table_adjoint_with(plane_d: &FeaturePlane, taps: &RingTaps, grad_table: &[f32], grad_d: &mut [f32]) {
    assert!(taps.fits(plane_d), "ring taps of another f_D shape");
    let c = plane_d.channels();
    let inv = 1.0 / taps.points as f32;
    let mut g = [0.0f32; crate::model::plane::MAX_CHANNELS];
    for (i, row) in grad_table.chunks_exact(c).enumerate().take(plane_d.width() as usize) {
        if row.iter().all(|v| *v == 0.0) {
            continue;
        }
        for k in 0..c {
            g[k] = row[k] * inv;
        }
        for t in taps.entry(i) {
            plane_d.scatter_grad(t, &g[..c], grad_d);
        }
    }
}

/// `out = (1 - w) out + w R(taps)`: f_D's features blended toward the ring mean.
#[inline]
pub fn blend_ring(ring: &FeaturePlane, taps: &Taps, w: f32, out: &mut [f32]) {
    let mut r = [0.0f32; crate::model::plane::MAX_CHANNELS];
    let c = ring.channels();
    ring.fetch(taps, &mut r[..c]);
    for k in 0..c {
        out[k] = (1.0 - w) * out[k] + w * r[k];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::pole_ring_variation;
    use crate::model::neural::{NeuralConfig, NeuralModel};

    /// A Triple Plane with N(0, 1) planes (f_D varies along every ring), with or without the
    /// blend, the same parameters.
    fn model(pole_blend: bool) -> NeuralModel {
        let config = NeuralConfig::triple_plane()
            .to_builder()
            .output(crate::model::mlp::Output::Softplus)
            .pole_blend(pole_blend)
            .build()
            .unwrap();
        let mut m = NeuralModel::new(config, 8, 8, Vec3::splat(0.3), 3).unwrap();
        let mut rng = crate::rng::Rng::new(4);
        m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = 0.5 * rng.normal()));
        m
    }

    #[test]
    fn the_blend_makes_the_model_continuous_at_the_pole() {
        let light = crate::Direction::from_spherical_deg(40.0, 0.0).unwrap();
        let radii = [0.05f32, 0.25, 1.0, 2.0, 8.0];
        let (plain, blended) = (model(false), model(true));
        let curve = |m: &NeuralModel| -> Vec<f64> {
            radii.iter().map(|&r| pole_ring_variation(m, light, r).unwrap()).collect()
        };
        let (p, b) = (curve(&plain), curve(&blended));
        println!("ring variation at {radii:?} degrees: plain {p:.4?}, blended {b:.4?}");
        // Without the blend the variation does not fall with the radius: a discontinuity.
        assert!(p[0] > 0.5 * p[4], "plain: {p:?}");
        // With it the variation falls to 0 with the radius (what is left near the pole is f_H's
        // own variation, linear in the radius: continuous), and outside the blend (theta_h of
        // 4 degrees > 3.6) the model is the plain one.
        assert!(b[0] < 0.05 * p[0] && b[1] < 0.15 * p[1], "blended {b:?} against plain {p:?}");
        assert!(b[0] < b[1] && b[1] < b[2] && b[2] < b[3], "blended: {b:?}");
        assert!((b[4] - p[4]).abs() < 1e-9, "outside the blend: {} vs {}", b[4], p[4]);
    }

    #[test]
    fn kept_ring_taps_serve_only_their_shape() {
        let mut m = model(true);
        let want = m.ring_d().unwrap().clone();
        let pd = m.plane_d().unwrap().clone();
        let kept = RingTaps::new(&pd);
        assert!(kept.fits(&pd));
        m.refresh_ring_with(Some(&kept));
        assert_eq!(m.ring_d().unwrap(), &want);
        // Taps of another shape do not fit; the model then finds its own.
        let other = RingTaps::new(&FeaturePlane::zeros(pd.width() + 1, pd.height() + 1, pd.channels()).unwrap());
        assert!(!other.fits(&pd));
        let fewer = FeaturePlane::zeros(pd.width(), pd.height(), pd.channels() - 1).unwrap();
        assert!(!RingTaps::new(&fewer).fits(&pd), "the channel count is part of the shape");
        m.refresh_ring_with(Some(&other));
        assert_eq!(m.ring_d().unwrap(), &want);
    }

    #[test]
    fn the_ring_table_is_the_ring_mean_and_its_adjoint_its_transpose() {
        let m = model(true);
        let (pd, r) = (m.plane_d().unwrap(), m.ring_d().unwrap());
        assert_eq!((r.width(), r.height(), r.channels()), (pd.width(), 1, pd.channels()));
        // A constant f_D has its constant as every ring mean.
        let c = FeaturePlane::from_data(4, 4, 2, [0.7f32, -0.2].repeat(16)).unwrap();
        for v in ring_table(&c).data().chunks(2) {
            assert!((v[0] - 0.7).abs() < 1e-6 && (v[1] + 0.2).abs() < 1e-6, "{v:?}");
        }
        // <A x, y> = <x, A^T y> for random x (f_D) and y (table gradient).
        let mut rng = crate::rng::Rng::new(9);
        let x = FeaturePlane::from_data(6, 6, 3, (0..108).map(|_| rng.normal()).collect()).unwrap();
        let y: Vec<f32> = (0..18).map(|_| rng.normal()).collect();
        let ax = ring_table(&x);
        let lhs: f64 = ax.data().iter().zip(&y).map(|(a, b)| (a * b) as f64).sum();
        let mut aty = vec![0.0f32; 108];
        ring_table_adjoint(&x, &y, &mut aty);
        let rhs: f64 = x.data().iter().zip(&aty).map(|(a, b)| (a * b) as f64).sum();
        assert!((lhs - rhs).abs() < 1e-4 * lhs.abs().max(1.0), "{lhs} vs {rhs}");
    }
}
