//! PCA decorrelation of the C channels of an example (colour or learned features).
//!
//! GPU twin: the projection in `shaders/histogram.wgsl` and `shaders/hex_tile.wgsl`:
//! a C x C matrix in a uniform buffer, applied in f32.
//!
//! Histogram-preserving blending transforms each channel on its own, which preserves the
//! *joint* distribution only if the channels are independent. Heitz and Neyret decorrelate the
//! colour channels first: the eigenvectors of the channel covariance give an orthonormal basis
//! in which the channels are uncorrelated (independence is approximated by decorrelation). For
//! a learned feature plane the same holds with C = 8 (or any count up to 64). Hex-tiling uses
//! the first principal component as its per-sample importance (Mikkelsen uses luminance for
//! colour; on a colour texture PC1 is close to it, and on features it is the direction of
//! largest variation, the natural stand-in).
//!
//! Derived at load time from the example (C x C covariance in f64, cyclic Jacobi
//! eigen-decomposition [`symmetric_eigen`]): a few milliseconds for a 400 x 400 x 8 plane, so it
//! is never stored in model files.
//!
//! Conventions: eigenvectors sorted by decreasing variance; each one's sign is chosen so that
//! its components sum to a non-negative number (PC1 of a colour texture is then "brightness",
//! not its negative), which also makes the basis deterministic. Per-axis minima and maxima of
//! the projected example are kept (for the importance's normalisation and for any 8-bit
//! storage); running maxima start at the most negative float (a known pitfall: starting
//! them at `f32::MIN_POSITIVE` breaks on all-negative axes, which PCA axes usually have).

use crate::formats::dfmf::svd::symmetric_eigen;
use crate::model::plane::FeaturePlane;

/// An orthonormal channel basis and the example's statistics in it.
#[derive(Clone, Debug, PartialEq)]
pub struct Decorrelation {
    channels: usize,
    mean: Vec<f32>,
    /// Row k is eigenvector k (C x C, row-major).
    basis: Vec<f32>,
    variance: Vec<f32>,
    axis_min: Vec<f32>,
    axis_max: Vec<f32>,
}

impl Decorrelation {
    /// The PCA basis of `example`'s channels.
    pub fn new(example: &FeaturePlane) -> Self {
        let c = example.channels();
        let n = example.data().len() / c;
        let mut mean = vec![0.0f64; c];
        for t in example.data().chunks_exact(c) {
            for (m, v) in mean.iter_mut().zip(t) {
                *m += *v as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n as f64);
        let mut cov = vec![0.0f64; c * c];
        for t in example.data().chunks_exact(c) {
            for i in 0..c {
                let di = t[i] as f64 - mean[i];
                for j in i..c {
                    cov[i * c + j] += di * (t[j] as f64 - mean[j]);
                }
            }
        }
        for i in 0..c {
            for j in i..c {
                cov[i * c + j] /= n as f64;
                cov[j * c + i] = cov[i * c + j];
            }
        }
        let (values, vectors) = symmetric_eigen(&cov, c);
        // vectors: eigenvector k is column k; store it as row k with the sign convention.
        let mut basis = vec![0.0f32; c * c];
        for k in 0..c {
            let sum: f64 = (0..c).map(|i| vectors[i * c + k]).sum();
            let sign = if sum < 0.0 { -1.0 } else { 1.0 };
            for i in 0..c {
                basis[k * c + i] = (sign * vectors[i * c + k]) as f32;
            }
        }
        let mut d = Self {
            channels: c,
            mean: mean.iter().map(|&m| m as f32).collect(),
            basis,
            variance: values.iter().map(|&v| v.max(0.0) as f32).collect(),
            axis_min: vec![f32::MAX; c],
            axis_max: vec![f32::MIN; c],
        };
        let mut y = vec![0.0f32; c];
        for t in example.data().chunks_exact(c) {
            d.project(t, &mut y);
            for k in 0..c {
                d.axis_min[k] = d.axis_min[k].min(y[k]);
                d.axis_max[k] = d.axis_max[k].max(y[k]);
            }
        }
        d
    }

    /// Channels.
    pub fn channels(&self) -> usize {
        self.channels
    }
    /// The example's channel means.
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }
    /// The basis, row k = eigenvector k (C x C, row-major).
    pub fn basis(&self) -> &[f32] {
        &self.basis
    }
    /// The variance along each axis (the eigenvalues), decreasing.
    pub fn variance(&self) -> &[f32] {
        &self.variance
    }
    /// The smallest projected value of the example on each axis.
    pub fn axis_min(&self) -> &[f32] {
        &self.axis_min
    }
    /// The largest projected value of the example on each axis.
    pub fn axis_max(&self) -> &[f32] {
        &self.axis_max
    }

    /// `y_k = sum_c basis[k][c] (x_c - mean_c)`, for `x` and `y` of at least C values.
    #[inline]
    pub fn project(&self, x: &[f32], y: &mut [f32]) {
        let c = self.channels;
        for k in 0..c {
            let row = &self.basis[k * c..(k + 1) * c];
            y[k] = row.iter().zip(&x[..c]).zip(&self.mean).map(|((b, x), m)| b * (x - m)).sum();
        }
    }

    /// `x_c = mean_c + sum_k basis[k][c] y_k` (the inverse of [`Decorrelation::project`]).
    #[inline]
    pub fn unproject(&self, y: &[f32], x: &mut [f32]) {
        let c = self.channels;
        x[..c].copy_from_slice(&self.mean);
        for k in 0..c {
            let yk = y[k];
            for (xi, b) in x[..c].iter_mut().zip(&self.basis[k * c..(k + 1) * c]) {
                *xi += b * yk;
            }
        }
    }

    /// The first principal component of `x` mapped to [0, 1] by the example's range on that
    /// axis (hex-tiling's importance); 0.5 for a constant example.
    #[inline]
    pub fn importance(&self, x: &[f32]) -> f32 {
        let c = self.channels;
        let pc1: f32 = self.basis[..c].iter().zip(&x[..c]).zip(&self.mean).map(|((b, x), m)| b * (x - m)).sum();
        let range = self.axis_max[0] - self.axis_min[0];
        if range > 0.0 { ((pc1 - self.axis_min[0]) / range).clamp(0.0, 1.0) } else { 0.5 }
    }

    /// The example projected onto the basis, texel by texel.
    pub fn project_plane(&self, plane: &FeaturePlane) -> crate::Result<FeaturePlane> {
        let c = self.channels;
        let mut data = vec![0.0f32; plane.data().len()];
        for (src, dst) in plane.data().chunks_exact(c).zip(data.chunks_exact_mut(c)) {
            self.project(src, dst);
        }
        FeaturePlane::from_data(plane.width(), plane.height(), c, data)
    }

    /// Bytes of the precomputed data (mean, basis, variances, ranges).
    pub fn bytes(&self) -> u64 {
        ((self.channels * self.channels + 4 * self.channels) * 4) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decorrelates_round_trips_and_ranges_all_negative_axes() {
        // Correlated 3-channel data, all values negative.
        let mut r = crate::rng::Rng::new(1);
        let data: Vec<f32> = (0..4000)
            .flat_map(|_| {
                let (a, b) = (r.normal(), r.normal());
                [-5.0 + a, -5.0 + 0.8 * a + 0.2 * b, -6.0 - 0.3 * b]
            })
            .collect();
        let plane = FeaturePlane::from_data(40, 100, 3, data).unwrap();
        let d = Decorrelation::new(&plane);
        let p = d.project_plane(&plane).unwrap();
        // Projected covariance is diagonal.
        let n = 4000.0;
        for i in 0..3 {
            for j in 0..3 {
                let cov: f64 = p.data().chunks(3).map(|t| (t[i] * t[j]) as f64).sum::<f64>() / n;
                if i == j {
                    assert!((cov - d.variance()[i] as f64).abs() < 1e-3 * (1.0 + cov), "var {i}: {cov}");
                } else {
                    assert!(cov.abs() < 1e-4, "cov {i}{j} = {cov}");
                }
            }
        }
        assert!(d.variance().windows(2).all(|v| v[0] >= v[1]));
        let mut back = [0.0; 3];
        for (x, y) in plane.data().chunks(3).zip(p.data().chunks(3)) {
            d.unproject(y, &mut back);
            for k in 0..3 {
                assert!((back[k] - x[k]).abs() < 1e-4);
            }
        }
        // Ranges are the true extremes (not clipped at 0 or at the smallest positive float).
        for k in 0..3 {
            let lo = p.data().chunks(3).map(|t| t[k]).fold(f32::INFINITY, f32::min);
            let hi = p.data().chunks(3).map(|t| t[k]).fold(f32::NEG_INFINITY, f32::max);
            assert_eq!((d.axis_min()[k], d.axis_max()[k]), (lo, hi));
            assert!(lo < 0.0 && hi > 0.0);
        }
        // PC1 points towards "more of every channel".
        assert!(d.basis()[..3].iter().sum::<f32>() > 0.0);
        let bright = [-3.0, -3.0, -5.0];
        let dark = [-7.0, -7.0, -7.0];
        assert!(d.importance(&bright) > d.importance(&dark));
    }

    #[test]
    fn constant_example() {
        let plane = FeaturePlane::from_data(2, 2, 2, vec![1.0; 8]).unwrap();
        let d = Decorrelation::new(&plane);
        assert_eq!(d.importance(&[1.0, 1.0]), 0.5);
        let mut y = [0.0; 2];
        d.project(&[1.0, 1.0], &mut y);
        assert_eq!(y, [0.0, 0.0]);
    }
}
