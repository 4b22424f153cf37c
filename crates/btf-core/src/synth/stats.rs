//! Statistics of synthesized planes: what the stability tests measure, reusable by reports.
//!
//! All work on [`FeaturePlane`]s (a synthesized window is a plane: `Synthesizer::render`), per
//! channel, in f64.
//!
//! - [`wasserstein1`]: the earth mover's distance between two 1D value distributions, the
//!   integral of |Q_a(u) - Q_b(u)| over quantiles u (histogram preservation).
//! - [`autocorrelation`]: the Pearson correlation between a plane and itself shifted by a
//!   vector, pooled over channels (repetition at the example's period; structure at a layout
//!   period).
//! - [`sliced_wasserstein1`]: the mean W1 of the planes projected on random directions of
//!   (standardised) channel space: sensitive to the *joint* distribution of the channels, which
//!   per-channel distances miss (colours or feature combinations that do not occur in the
//!   example).
//! - [`gradient_energy`]: the mean squared difference of neighbouring texels over the variance
//!   (sharpness; 2 for white noise, near 0 for smooth data).

use glam::IVec2;

use crate::model::plane::FeaturePlane;

/// The values of channel `ch` of a plane.
pub fn channel(plane: &FeaturePlane, ch: usize) -> Vec<f32> {
    plane.data().iter().skip(ch).step_by(plane.channels()).copied().collect()
}

/// Mean and standard deviation of each channel.
pub fn channel_mean_std(plane: &FeaturePlane) -> Vec<(f64, f64)> {
    (0..plane.channels())
        .map(|ch| {
            let v = channel(plane, ch);
            let n = v.len() as f64;
            let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
            let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
            (mean, var.sqrt())
        })
        .collect()
}

/// Wasserstein-1 distance between the empirical distributions of `a` and `b` (any lengths),
/// evaluated at max(len) quantiles.
pub fn wasserstein1(a: &[f32], b: &[f32]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    let mut a = a.to_vec();
    let mut b = b.to_vec();
    a.sort_by(f32::total_cmp);
    b.sort_by(f32::total_cmp);
    let m = a.len().max(b.len());
    let q = |s: &[f32], i: usize| s[((i as f64 + 0.5) / m as f64 * s.len() as f64) as usize] as f64;
    (0..m).map(|i| (q(&a, i) - q(&b, i)).abs()).sum::<f64>() / m as f64
}

/// Per-channel Wasserstein-1 distances between two planes with the same channel count.
pub fn channel_wasserstein1(a: &FeaturePlane, b: &FeaturePlane) -> Vec<f64> {
    (0..a.channels().min(b.channels())).map(|ch| wasserstein1(&channel(a, ch), &channel(b, ch))).collect()
}

/// Mean Wasserstein-1 distance between `a` and `b` projected onto `directions` seeded random
/// unit directions of channel space, after dividing each channel by `b`'s standard deviation.
pub fn sliced_wasserstein1(a: &FeaturePlane, b: &FeaturePlane, directions: usize, seed: u64) -> f64 {
    let c = a.channels().min(b.channels());
    let scale: Vec<f64> = channel_mean_std(b).iter().map(|(_, s)| if *s > 0.0 { 1.0 / s } else { 1.0 }).collect();
    let mut rng = crate::rng::Rng::new(seed);
    let project = |p: &FeaturePlane, d: &[f64]| -> Vec<f32> {
        p.data()
            .chunks(p.channels())
            .map(|t| (0..c).map(|k| t[k] as f64 * scale[k] * d[k]).sum::<f64>() as f32)
            .collect()
    };
    let mut total = 0.0;
    for _ in 0..directions {
        let mut d: Vec<f64> = (0..c).map(|_| rng.normal() as f64).collect();
        let n = d.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
        d.iter_mut().for_each(|v| *v /= n);
        total += wasserstein1(&project(a, &d), &project(b, &d));
    }
    total / directions.max(1) as f64
}

/// Pearson correlation of `plane` with itself shifted by `shift` texels (over the overlap),
/// pooled over channels: sum_c cov_c / sum_c sqrt(var_c var'_c). 0 when there is no overlap.
pub fn autocorrelation(plane: &FeaturePlane, shift: IVec2) -> f64 {
    let (w, h, c) = (plane.width() as i32, plane.height() as i32, plane.channels());
    let (x0, x1) = (0.max(-shift.x), w.min(w - shift.x));
    let (y0, y1) = (0.max(-shift.y), h.min(h - shift.y));
    if x1 <= x0 || y1 <= y0 {
        return 0.0;
    }
    let n = ((x1 - x0) * (y1 - y0)) as f64;
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for ch in 0..c {
        let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
        for y in y0..y1 {
            for x in x0..x1 {
                let a = plane.texel(x as u32, y as u32)[ch] as f64;
                let b = plane.texel((x + shift.x) as u32, (y + shift.y) as u32)[ch] as f64;
                sa += a;
                sb += b;
                saa += a * a;
                sbb += b * b;
                sab += a * b;
            }
        }
        let cov = sab / n - sa / n * (sb / n);
        let va = (saa / n - (sa / n).powi(2)).max(0.0);
        let vb = (sbb / n - (sb / n).powi(2)).max(0.0);
        num += cov;
        den += (va * vb).sqrt();
    }
    if den > 0.0 { num / den } else { 0.0 }
}

/// Mean squared difference between horizontally and vertically neighbouring texels, summed
/// over channels, divided by the summed channel variances (sharpness, unitless).
pub fn gradient_energy(plane: &FeaturePlane) -> f64 {
    let (w, h, c) = (plane.width(), plane.height(), plane.channels());
    let var: f64 = channel_mean_std(plane).iter().map(|(_, s)| s * s).sum();
    let (mut e, mut n) = (0.0f64, 0u64);
    for y in 0..h {
        for x in 0..w {
            let p = plane.texel(x, y);
            for q in [(x + 1 < w).then(|| plane.texel(x + 1, y)), (y + 1 < h).then(|| plane.texel(x, y + 1))]
                .into_iter()
                .flatten()
            {
                e += p.iter().zip(q).take(c).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>();
                n += 1;
            }
        }
    }
    if var > 0.0 && n > 0 { e / n as f64 / var } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wasserstein_of_shifted_and_scaled_distributions() {
        let a: Vec<f32> = (0..1000).map(|i| i as f32 / 1000.0).collect();
        let b: Vec<f32> = a.iter().map(|v| v + 0.25).collect();
        assert!((wasserstein1(&a, &b) - 0.25).abs() < 1e-6);
        assert!(wasserstein1(&a, &a) < 1e-12);
        // Different lengths, same distribution.
        let c: Vec<f32> = (0..250).map(|i| (i as f32 + 0.5) / 250.0).collect();
        assert!(wasserstein1(&a, &c) < 0.003);
    }

    #[test]
    fn autocorrelation_of_a_periodic_plane() {
        let data: Vec<f32> = (0..64 * 16).map(|i| (((i % 64) % 8) as f32 * 0.7).sin()).collect();
        let p = FeaturePlane::from_data(64, 16, 1, data).unwrap();
        assert!((autocorrelation(&p, IVec2::new(8, 0)) - 1.0).abs() < 1e-9);
        assert!(autocorrelation(&p, IVec2::new(4, 0)) < 0.0);
        assert!((autocorrelation(&p, IVec2::new(0, 3)) - 1.0).abs() < 1e-9, "constant along y");
        assert_eq!(autocorrelation(&p, IVec2::new(64, 0)), 0.0);
        let g = gradient_energy(&p);
        assert!(g > 0.0 && g.is_finite());
    }
}
