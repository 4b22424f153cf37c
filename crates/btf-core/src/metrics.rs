//! Image quality metrics on linear RGB images: L1, MSE, RMSE, PSNR, SSIM, DSSIM and FLIP.
//!
//! - L1, MSE, RMSE: means over every pixel and channel of the linear values.
//! - PSNR = 10 log10(peak^2 / MSE) with a caller-given peak (the reference's dynamic range;
//!   [`psnr`] documents the default used by the command line). Identical images give +inf.
//! - SSIM (Wang et al. 2004): Gaussian window sigma = 1.5 px truncated to 11 x 11, constants
//!   C1 = (0.01 L)^2, C2 = (0.03 L)^2 with dynamic range L = peak, computed per channel on the
//!   linear values over the "valid" region (windows fully inside the image, as in the authors'
//!   MATLAB code), then averaged over pixels and channels.
//! - DSSIM = (1 - SSIM) / 2, the paper's definition. (The `dssim` crate defines a different
//!   quantity and is AGPL; it is not used.)
//! - FLIP (Andersson et al. 2020): NVIDIA's LDR-FLIP through the `nv-flip` crate on the 8-bit sRGB
//!   tonemap of both images ([`crate::image::Tonemap`]), at 67 pixels per degree; we report the
//!   mean of the error map. HDR-FLIP is not wrapped by that crate; LDR on the documented tonemap
//!   is what the paper's tables report too.

use crate::error::{Error, Result};
use crate::image::{Image, Tonemap};

/// Standard deviation of the SSIM Gaussian window, pixels.
pub const SSIM_SIGMA: f32 = 1.5;
/// Side of the SSIM window, pixels.
pub const SSIM_WINDOW: usize = 11;

fn same_shape(a: &Image, b: &Image) -> Result<()> {
    if a.width() != b.width() || a.height() != b.height() {
        return Err(Error::ShapeMismatch(format!(
            "images are {}x{} and {}x{}",
            a.width(),
            a.height(),
            b.width(),
            b.height()
        )));
    }
    Ok(())
}

/// Mean absolute difference over pixels and channels.
pub fn l1(a: &Image, b: &Image) -> Result<f64> {
    same_shape(a, b)?;
    let s: f64 = a.pixels().iter().zip(b.pixels()).map(|(p, q)| (*p - *q).abs().element_sum() as f64).sum();
    Ok(s / (a.pixels().len() * 3) as f64)
}

/// Mean squared difference over pixels and channels.
pub fn mse(a: &Image, b: &Image) -> Result<f64> {
    same_shape(a, b)?;
    let s: f64 = a
        .pixels()
        .iter()
        .zip(b.pixels())
        .map(|(p, q)| {
            let d = (*p - *q).as_dvec3();
            d.dot(d)
        })
        .sum();
    Ok(s / (a.pixels().len() * 3) as f64)
}

/// Root mean squared difference.
pub fn rmse(a: &Image, b: &Image) -> Result<f64> {
    Ok(mse(a, b)?.sqrt())
}

/// PSNR in dB for values whose range is `peak` (for data in [0, 1], peak = 1). +inf when the
/// images are identical. The command line uses peak = 1 for reflectance data, and says so.
pub fn psnr(a: &Image, b: &Image, peak: f64) -> Result<f64> {
    if !(peak > 0.0 && peak.is_finite()) {
        return Err(Error::InvalidArgument(format!("PSNR peak must be positive, got {peak}")));
    }
    let m = mse(a, b)?;
    Ok(if m == 0.0 { f64::INFINITY } else { 10.0 * (peak * peak / m).log10() })
}

/// PSNR from a mean squared error, for callers that accumulate MSE themselves.
pub fn psnr_from_mse(mse: f64, peak: f64) -> f64 {
    if mse == 0.0 { f64::INFINITY } else { 10.0 * (peak * peak / mse).log10() }
}

fn gaussian_kernel() -> [f64; SSIM_WINDOW] {
    let mut k = [0.0; SSIM_WINDOW];
    let c = (SSIM_WINDOW / 2) as f64;
    let s2 = 2.0 * (SSIM_SIGMA as f64).powi(2);
    for (i, v) in k.iter_mut().enumerate() {
        *v = (-((i as f64 - c).powi(2)) / s2).exp();
    }
    let sum: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

/// "Valid" separable filtering of one plane of `w` x `h` values: output (w-10) x (h-10).
fn filter_valid(x: &[f64], w: usize, h: usize, k: &[f64; SSIM_WINDOW]) -> Vec<f64> {
    let ow = w + 1 - SSIM_WINDOW;
    let oh = h + 1 - SSIM_WINDOW;
    let mut tmp = vec![0.0; ow * h];
    for y in 0..h {
        for ox in 0..ow {
            tmp[y * ow + ox] = (0..SSIM_WINDOW).map(|i| k[i] * x[y * w + ox + i]).sum();
        }
    }
    let mut out = vec![0.0; ow * oh];
    for oy in 0..oh {
        for ox in 0..ow {
            out[oy * ow + ox] = (0..SSIM_WINDOW).map(|i| k[i] * tmp[(oy + i) * ow + ox]).sum();
        }
    }
    out
}

/// Mean SSIM over channels and valid window positions, dynamic range `peak`. Errors when either
/// side is smaller than the 11-pixel window.
pub fn ssim(a: &Image, b: &Image, peak: f64) -> Result<f64> {
    same_shape(a, b)?;
    let (w, h) = (a.width() as usize, a.height() as usize);
    if w < SSIM_WINDOW || h < SSIM_WINDOW {
        return Err(Error::InvalidSize(format!(
            "SSIM needs images of at least {SSIM_WINDOW}x{SSIM_WINDOW} pixels, got {w}x{h}"
        )));
    }
    if !(peak > 0.0 && peak.is_finite()) {
        return Err(Error::InvalidArgument(format!("SSIM dynamic range must be positive, got {peak}")));
    }
    let k = gaussian_kernel();
    let c1 = (0.01 * peak).powi(2);
    let c2 = (0.03 * peak).powi(2);
    let mut total = 0.0;
    let mut count = 0usize;
    for c in 0..3 {
        let x: Vec<f64> = a.pixels().iter().map(|p| p[c] as f64).collect();
        let y: Vec<f64> = b.pixels().iter().map(|p| p[c] as f64).collect();
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p * q).collect();
        let mx = filter_valid(&x, w, h, &k);
        let my = filter_valid(&y, w, h, &k);
        let sxx = filter_valid(&xx, w, h, &k);
        let syy = filter_valid(&yy, w, h, &k);
        let sxy = filter_valid(&xy, w, h, &k);
        for i in 0..mx.len() {
            let (mx, my) = (mx[i], my[i]);
            let vx = sxx[i] - mx * mx;
            let vy = syy[i] - my * my;
            let cxy = sxy[i] - mx * my;
            total += ((2.0 * mx * my + c1) * (2.0 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2));
            count += 1;
        }
    }
    Ok(total / count as f64)
}

/// DSSIM = (1 - SSIM) / 2.
pub fn dssim(a: &Image, b: &Image, peak: f64) -> Result<f64> {
    Ok((1.0 - ssim(a, b, peak)?) / 2.0)
}

/// Mean LDR-FLIP error of `test` against `reference`, both tonemapped with `tonemap`
/// (0 = identical, 1 = maximal). Needs the `flip` feature (on by default).
#[cfg(feature = "flip")]
pub fn flip(reference: &Image, test: &Image, tonemap: Tonemap) -> Result<f64> {
    same_shape(reference, test)?;
    let (w, h) = (reference.width(), reference.height());
    let r = nv_flip::FlipImageRgb8::with_data(w, h, &reference.to_srgb8(tonemap));
    let t = nv_flip::FlipImageRgb8::with_data(w, h, &test.to_srgb8(tonemap));
    let map = nv_flip::flip(r, t, nv_flip::DEFAULT_PIXELS_PER_DEGREE);
    Ok(nv_flip::FlipPool::from_image(&map).mean() as f64)
}

/// Without the `flip` feature: an error saying how to get it.
#[cfg(not(feature = "flip"))]
pub fn flip(_reference: &Image, _test: &Image, _tonemap: Tonemap) -> Result<f64> {
    Err(Error::InvalidArgument("FLIP needs btf-core's `flip` feature".into()))
}

/// Every metric at once, for reports.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// Mean absolute error.
    pub l1: f64,
    /// Root mean squared error.
    pub rmse: f64,
    /// PSNR in dB (peak as given).
    pub psnr: f64,
    /// DSSIM = (1 - SSIM) / 2.
    pub dssim: f64,
    /// Mean LDR-FLIP.
    pub flip: f64,
}

/// All metrics of `test` against `reference`.
pub fn all(reference: &Image, test: &Image, peak: f64, tonemap: Tonemap) -> Result<Metrics> {
    Ok(Metrics {
        l1: l1(reference, test)?,
        rmse: rmse(reference, test)?,
        psnr: psnr(reference, test, peak)?,
        dssim: dssim(reference, test, peak)?,
        flip: flip(reference, test, tonemap)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// Seeded xorshift noise in [0, 1).
    fn noise(seed: u64, n: usize) -> Vec<f32> {
        let mut s = seed.max(1);
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 40) as f32 / (1u64 << 24) as f32
            })
            .collect()
    }

    fn textured(w: u32, h: u32, seed: u64) -> Image {
        let n = noise(seed, (w * h) as usize);
        let px = (0..(w * h) as usize)
            .map(|i| {
                let (x, y) = ((i as u32 % w) as f32, (i as u32 / w) as f32);
                let v = 0.5 + 0.25 * (x * 0.3).sin() * (y * 0.2).cos() + 0.1 * n[i];
                Vec3::new(v, v * 0.8, v * 0.6)
            })
            .collect();
        Image::from_pixels(w, h, px).unwrap()
    }

    /// Tolerance for metrics of identical images: exact up to f64 rounding of sums over
    /// ~10^4 terms.
    const IDENTICAL_TOLERANCE: f64 = 1e-12;

    #[test]
    fn identical_images() {
        let a = textured(40, 32, 1);
        assert_eq!(l1(&a, &a).unwrap(), 0.0);
        assert_eq!(psnr(&a, &a, 1.0).unwrap(), f64::INFINITY);
        assert!((ssim(&a, &a, 1.0).unwrap() - 1.0).abs() < IDENTICAL_TOLERANCE);
        assert!(dssim(&a, &a, 1.0).unwrap().abs() < IDENTICAL_TOLERANCE);
        assert!(flip(&a, &a, Tonemap::default()).unwrap().abs() < IDENTICAL_TOLERANCE);
    }

    /// Relative tolerance of the PSNR of uniform noise against its analytic value: the sample
    /// variance of 3 * 64 * 64 draws has relative standard error ~ sqrt(1.8 / N) ~ 2%, so 0.2 dB
    /// is about 2 standard errors.
    const NOISE_PSNR_TOLERANCE_DB: f64 = 0.2;

    #[test]
    fn noise_of_known_variance() {
        let a = textured(64, 64, 2);
        let amp = 0.1f32;
        let n = noise(99, 64 * 64 * 3);
        let px = a
            .pixels()
            .iter()
            .enumerate()
            .map(|(i, p)| *p + Vec3::new(n[3 * i] - 0.5, n[3 * i + 1] - 0.5, n[3 * i + 2] - 0.5) * amp)
            .collect();
        let b = Image::from_pixels(64, 64, px).unwrap();
        // Uniform on [-amp/2, amp/2]: variance amp^2 / 12, mean |x| = amp / 4.
        let expected_psnr = 10.0 * (12.0 / (amp as f64).powi(2)).log10();
        let got = psnr(&a, &b, 1.0).unwrap();
        assert!((got - expected_psnr).abs() < NOISE_PSNR_TOLERANCE_DB, "PSNR {got} vs {expected_psnr}");
        let l = l1(&a, &b).unwrap();
        assert!((l - amp as f64 / 4.0).abs() < 0.05 * amp as f64 / 4.0, "L1 {l}");
        let s = ssim(&a, &b, 1.0).unwrap();
        assert!(s < 0.99 && s > 0.3, "SSIM of noisy image {s}");
        assert!(flip(&a, &b, Tonemap::default()).unwrap() > 0.0);
    }

    #[test]
    fn known_shift_hurts_ssim_more_than_brightness() {
        let a = textured(64, 64, 3);
        let mut shifted = Image::new(64, 64).unwrap();
        for y in 0..64 {
            for x in 0..64 {
                shifted.set(x, y, a.get((x + 3) % 64, y));
            }
        }
        let brighter = Image::from_pixels(64, 64, a.pixels().iter().map(|p| *p * 1.02).collect()).unwrap();
        let s_shift = ssim(&a, &shifted, 1.0).unwrap();
        let s_bright = ssim(&a, &brighter, 1.0).unwrap();
        assert!(s_shift < s_bright, "shift {s_shift} vs brightness {s_bright}");
        assert!(s_bright > 0.99, "a 2% gain keeps structure: {s_bright}");
        assert!(dssim(&a, &shifted, 1.0).unwrap() > dssim(&a, &brighter, 1.0).unwrap());
    }

    #[test]
    fn mismatched_and_tiny_images_are_errors() {
        let a = textured(16, 16, 4);
        let b = textured(16, 15, 4);
        assert!(matches!(l1(&a, &b), Err(Error::ShapeMismatch(_))));
        let t = textured(8, 8, 4);
        assert!(matches!(ssim(&t, &t, 1.0), Err(Error::InvalidSize(_))));
        assert!(psnr(&a, &a, 0.0).is_err());
    }
}
