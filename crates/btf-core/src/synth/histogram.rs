//! Histogram-preserving blending (Heitz and Neyret 2018), on C-channel planes.
//!
//! GPU twin: `shaders/histogram.wgsl`: same names, same step order.
//!
//! # Per query
//!
//! 1. [`periodic_grid`] (the [triangle grid](super::triangle_grid), periodic when asked): the triangle of the query, three vertices and barycentric weights w_i.
//! 2. [`patch_uv`]: each vertex's patch position in the example; fetch the *Gaussianized*,
//!    decorrelated example there, trilinearly at the footprint's level of detail: G_i.
//! 3. Variance-preserving blend in Gaussian space, per channel:
//!    G = sum_i w_i (G_i - mu) / sqrt(sum_i w_i^2) + mu, mu = 0.5.
//! 4. The inverse transform T^-1 through the LUT, per channel, at the same level of detail
//!    (rows interpolated like the levels), then back from the PCA basis to the channels.
//!
//! Linear blending of Gaussian variables keeps them Gaussian, and dividing by sqrt(sum w^2)
//! restores their variance; T^-1 then maps the Gaussian back to the example's exact histogram.
//! Plain linear blending of the example ([`super::linear_blend`]) instead shrinks the variance
//! towards the mean in the middle of every triangle (a washed-out, blurry look), which the
//! histogram tests measure.
//!
//! # Precomputed at load time (never stored in model files; milliseconds for 400 x 400 x 8)
//!
//! - The PCA basis of the channels ([`Decorrelation`]).
//! - The Gaussianization T per decorrelated channel: the texel of rank i (of N) becomes
//!   mu + sigma sqrt(2) erfinv(2U - 1), U = (i + 0.5) / N, mu = 0.5, sigma = 1/6 (ties broken by
//!   texel order, so it is deterministic). Stored as a [`Pyramid`] of the Gaussianized plane.
//!   With [`Placement::Inside`] the ranks are weighted by how often the placement reads each
//!   texel ([`super::patch::coverage`]): U = (weight below + half its own) / total. The values
//!   the blend sees are then Gaussian although central texels are read more often, and the LUT
//!   (built from the unweighted sorted values) returns the example's own histogram. The pyramid
//!   levels and the window variances below are coverage-weighted for the same reason (without
//!   it, the fully minified output missed the mean by 4%).
//! - The inverse LUT, `lut_width` entries per channel: entry k holds sorted[min(floor(U_k N),
//!   N - 1)], U_k = Phi((k + 0.5) / W), Phi the Gaussian CDF with the same mu and sigma. Lookups
//!   interpolate linearly between entries, in f32 (a 2D texture W x rows per channel on the GPU).
//! - Prefiltered rows for minification: row r is row 0 convolved with a Gaussian of variance v_r,
//!   the mean variance of the Gaussianized example inside the 2^r x 2^r windows of pyramid
//!   level r (the same windows, so level and row agree; non-power-of-two sides handled by the
//!   pyramid's grouping). At level r the fetched G_i are window means; their blend lacks exactly
//!   the within-window variance, and E[T^-1(G + X)], X ~ N(0, v_r), is what the window of
//!   T^-1 values averages to. Without it, minified histogram blending converges to T^-1(mu),
//!   the example's *median*, not its mean, and aliases (Heitz and Neyret section 1.5).
//!
//! Memory: the Gaussianized pyramid (4/3 N C floats), LUT rows x C x W floats (9 x 8 x 512
//! x 4 B = 147 KiB for a 400 x 400 x 8 example), the basis. [`HistogramData::bytes`].
//!
//! Rejected: a LUT of 128 entries (the original's 8-bit-texture size; quantises the output
//! visibly on smooth features: the default is 512); sorting-based T per query (not dynamic);
//! per-channel transforms without decorrelation (colour/feature correlations lost: blending
//! independent channels mixes features that never occur together, which the MLP turns into
//! wrong reflectance).

use super::decorrelate::Decorrelation;
use super::patch::{Placement, patch_uv};
use super::period::{Period, periodic_grid};
use super::pyramid::{Pyramid, level_count, parent};
use crate::error::{Error, Result};
use crate::model::plane::{FeaturePlane, MAX_CHANNELS};
use crate::position::PlanePoint;

/// Mean of the Gaussianized channels.
pub const GAUSS_MEAN: f32 = 0.5;
/// Standard deviation of the Gaussianized channels (so [0, 1] is +-3 sigma).
pub const GAUSS_STD: f32 = 1.0 / 6.0;
/// Default number of LUT entries per channel and row.
pub const DEFAULT_LUT_WIDTH: u32 = 512;

/// The fewest LUT entries per channel accepted.
pub const MIN_LUT_WIDTH: u32 = 16;
/// The most LUT entries per channel accepted.
pub const MAX_LUT_WIDTH: u32 = 65536;

/// Everything histogram-preserving blending needs, derived from the example.
#[derive(Clone, Debug, PartialEq)]
pub struct HistogramData {
    decorrelation: Decorrelation,
    gaussian: Pyramid,
    /// Rows x channels x width, row-major.
    lut: Vec<f32>,
    lut_width: u32,
    rows: u32,
    /// Rows x channels: the within-window variance of each row.
    row_variance: Vec<f32>,
    /// max(width, height) of the example, for the level of detail.
    side: f32,
}

impl HistogramData {
    /// Precomputes the PCA basis, the Gaussianized example and its LUTs.
    /// Errors on a LUT width outside 16..=65536.
    pub fn new(example: &FeaturePlane, lut_width: u32, placement: Placement) -> Result<Self> {
        if !(MIN_LUT_WIDTH..=MAX_LUT_WIDTH).contains(&lut_width) {
            return Err(Error::InvalidArgument(format!(
                "LUT width {lut_width} outside {MIN_LUT_WIDTH}..={MAX_LUT_WIDTH}"
            )));
        }
        let decorrelation = Decorrelation::new(example);
        let projected = decorrelation.project_plane(example)?;
        let (w, h, c) = (example.width(), example.height(), example.channels());
        let n = w as usize * h as usize;
        let coverage = super::patch::coverage(w, h, placement);
        let gauss_of_rank = gaussian_of_rank(n);
        let mut gauss = vec![0.0f32; n * c];
        let mut sorted_all = Vec::with_capacity(c);
        for ch in 0..c {
            let mut order: Vec<(f32, u32)> = (0..n).map(|i| (projected.data()[i * c + ch], i as u32)).collect();
            order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            match &coverage {
                None => {
                    for (rank, &(_, i)) in order.iter().enumerate() {
                        gauss[i as usize * c + ch] = gauss_of_rank[rank];
                    }
                }
                Some(cov) => {
                    // Ranks weighted by how often the placement reads each texel, so that the
                    // values the blend actually sees are Gaussian.
                    let total: f64 = cov.iter().map(|&v| v as f64).sum();
                    let mut before = 0.0f64;
                    for &(_, i) in &order {
                        let wgt = cov[i as usize] as f64;
                        let u = ((before + 0.5 * wgt) / total).clamp(0.5 / n as f64, 1.0 - 0.5 / n as f64);
                        gauss[i as usize * c + ch] = gaussian_of_u(u);
                        before += wgt;
                    }
                }
            }
            sorted_all.push(order.into_iter().map(|(v, _)| v).collect::<Vec<f32>>());
        }
        let gauss_plane = FeaturePlane::from_data(w, h, c, gauss)?;
        let rows = level_count(w, h);
        let row_variance = window_variances(&gauss_plane, rows, coverage.as_deref());
        let lw = lut_width as usize;
        let mut lut = vec![0.0f32; rows as usize * c * lw];
        for ch in 0..c {
            let sorted = &sorted_all[ch];
            let row0: Vec<f32> = (0..lw)
                .map(|k| {
                    let u = gauss_cdf((k as f64 + 0.5) / lw as f64);
                    sorted[((u * n as f64) as usize).min(n - 1)]
                })
                .collect();
            for r in 0..rows as usize {
                let sigma = (row_variance[r * c + ch] as f64).sqrt() * lw as f64;
                let dst = &mut lut[(r * c + ch) * lw..(r * c + ch + 1) * lw];
                convolve_clamped(&row0, sigma, dst);
            }
        }
        let gaussian = Pyramid::weighted(gauss_plane, coverage.as_deref())?;
        Ok(Self { decorrelation, gaussian, lut, lut_width, rows, row_variance, side: w.max(h) as f32 })
    }

    /// The same data with the Gaussianized example sampled through `filter`.
    pub fn with_filter(mut self, filter: super::pyramid::Filter) -> Self {
        self.gaussian = self.gaussian.with_filter(filter);
        self
    }

    /// The PCA basis.
    pub fn decorrelation(&self) -> &Decorrelation {
        &self.decorrelation
    }
    /// The Gaussianized, decorrelated example and its levels.
    pub fn gaussian(&self) -> &Pyramid {
        &self.gaussian
    }
    /// LUT entries per channel and row.
    pub fn lut_width(&self) -> u32 {
        self.lut_width
    }
    /// LUT rows (one per pyramid level).
    pub fn lut_rows(&self) -> u32 {
        self.rows
    }
    /// The LUT entries (rows x channels x width, row-major), for the GPU twin.
    pub fn lut(&self) -> &[f32] {
        &self.lut
    }
    /// max(width, height) of the example in texels (for the level of detail).
    pub fn side(&self) -> f32 {
        self.side
    }

    /// Within-window variance of row r, channel c, at `r * channels + c`.
    pub fn row_variance(&self) -> &[f32] {
        &self.row_variance
    }

    /// Bytes of precomputed data beyond the example.
    pub fn bytes(&self) -> u64 {
        let g = self.gaussian.levels()[0].data().len() as u64 * 4 + self.gaussian.added_bytes();
        g + self.lut.len() as u64 * 4 + self.row_variance.len() as u64 * 4 + self.decorrelation.bytes()
    }

    /// T^-1 of channel `ch` at Gaussian value `g`, LUT row `row`.
    #[inline]
    fn lut_row(&self, row: usize, ch: usize, g: f32) -> f32 {
        let c = self.decorrelation.channels();
        let lw = self.lut_width as usize;
        let entries = &self.lut[(row * c + ch) * lw..(row * c + ch + 1) * lw];
        let x = (g * lw as f32 - 0.5).clamp(0.0, (lw - 1) as f32);
        let i0 = x as usize;
        let t = x - i0 as f32;
        let i1 = (i0 + 1).min(lw - 1);
        entries[i0] + t * (entries[i1] - entries[i0])
    }

    /// T^-1 of channel `ch` at Gaussian value `g` and level of detail `lod` (rows interpolated).
    #[inline]
    pub fn lut_lookup(&self, ch: usize, g: f32, lod: f32) -> f32 {
        let r0 = lod as usize;
        let t = lod - r0 as f32;
        let v0 = self.lut_row(r0, ch, g);
        if t > 0.0 && r0 + 1 < self.rows as usize { v0 + t * (self.lut_row(r0 + 1, ch, g) - v0) } else { v0 }
    }

    /// The synthesized features at `pos` (footprint in example widths) into `out[..channels]`.
    #[inline]
    pub fn fetch(
        &self,
        pos: PlanePoint,
        footprint: f32,
        seed: u32,
        placement: Placement,
        period: Period,
        out: &mut [f32],
    ) {
        let grid = periodic_grid(pos, period);
        let lod = self.gaussian.lod(footprint * self.side);
        let addressing = placement.addressing();
        let mut g = [[0.0f32; MAX_CHANNELS]; 3];
        for i in 0..3 {
            let uv = patch_uv(grid.vertex[i], grid.rel[i], pos.frac, seed, 0.0, placement);
            self.gaussian.fetch(uv, lod, addressing, &mut g[i]);
        }
        let [w1, w2, w3] = grid.w;
        let norm = 1.0 / (w1 * w1 + w2 * w2 + w3 * w3).sqrt();
        self.blend(&g, grid.w, norm, lod, out);
    }

    /// The variance-preserving blend of three Gaussianized fetches `g` with weights `w`, scaled
    /// by `norm` (1 / the blend's standard deviation), through T^-1 and back from PCA space into
    /// `out[..channels]`; shared with the structure method, which normalises by its patches'
    /// correlation.
    #[inline]
    pub fn blend(&self, g: &[[f32; MAX_CHANNELS]; 3], w: [f32; 3], norm: f32, lod: f32, out: &mut [f32]) {
        let [w1, w2, w3] = w;
        let mut y = [0.0f32; MAX_CHANNELS];
        for ch in 0..self.decorrelation.channels() {
            let blended = (w1 * (g[0][ch] - GAUSS_MEAN) + w2 * (g[1][ch] - GAUSS_MEAN) + w3 * (g[2][ch] - GAUSS_MEAN))
                * norm
                + GAUSS_MEAN;
            y[ch] = self.lut_lookup(ch, blended, lod);
        }
        self.decorrelation.unproject(&y, out);
    }
}

/// The Gaussianized value of each rank of `n` sorted texels.
fn gaussian_of_rank(n: usize) -> Vec<f32> {
    (0..n).map(|i| gaussian_of_u((i as f64 + 0.5) / n as f64)).collect()
}

/// mu + sigma sqrt(2) erfinv(2u - 1).
fn gaussian_of_u(u: f64) -> f32 {
    (GAUSS_MEAN as f64 + (GAUSS_STD as f64) * std::f64::consts::SQRT_2 * erfinv(2.0 * u - 1.0)) as f32
}

/// Mean within-window variance of each channel at each level (rows x channels): the windows
/// are the pyramid's groups of level-0 texels, whatever the side; texels weighted by `weights`
/// (the placement's coverage) when given, as the pyramid's means are.
fn window_variances(plane: &FeaturePlane, rows: u32, weights: Option<&[f32]>) -> Vec<f32> {
    let (w, h, c) = (plane.width(), plane.height(), plane.channels());
    let wt = |x: u32, y: u32| weights.map_or(1.0, |ws| ws[(y * w + x) as usize] as f64);
    let mut out = vec![0.0f32; rows as usize * c];
    let mut total_sq = vec![0.0f64; c];
    let mut total_w = 0.0f64;
    for y in 0..h {
        for x in 0..w {
            let k = wt(x, y);
            total_w += k;
            for (s, v) in total_sq.iter_mut().zip(plane.texel(x, y)) {
                *s += k * (*v as f64) * (*v as f64);
            }
        }
    }
    if total_w <= 0.0 {
        return out;
    }
    for r in 1..rows {
        let (wr, hr) = (super::pyramid::level_side(w, r), super::pyramid::level_side(h, r));
        let mut sum = vec![0.0f64; wr as usize * hr as usize * c];
        let mut count = vec![0.0f64; wr as usize * hr as usize];
        for y in 0..h {
            let yr = parent(y, r, h);
            for x in 0..w {
                let i = (yr * wr + parent(x, r, w)) as usize;
                let k = wt(x, y);
                count[i] += k;
                for (s, v) in sum[i * c..(i + 1) * c].iter_mut().zip(plane.texel(x, y)) {
                    *s += k * *v as f64;
                }
            }
        }
        for ch in 0..c {
            // Within-window sum of squares = sum w x^2 - sum_windows (sum w x)^2 / sum w.
            let between: f64 = (0..count.len())
                .filter(|&i| count[i] > 0.0)
                .map(|i| sum[i * c + ch] * sum[i * c + ch] / count[i])
                .sum();
            out[r as usize * c + ch] = ((total_sq[ch] - between) / total_w).max(0.0) as f32;
        }
    }
    out
}

/// `dst` = `src` convolved with a Gaussian of `sigma` entries, clamping `src` at its ends
/// (T^-1 is constant beyond the LUT's range). A copy for sigma below a third of an entry.
fn convolve_clamped(src: &[f32], sigma: f64, dst: &mut [f32]) {
    if sigma < 0.3 {
        dst.copy_from_slice(src);
        return;
    }
    let radius = (4.0 * sigma).ceil() as i64;
    let kernel: Vec<f64> = (-radius..=radius).map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let norm: f64 = kernel.iter().sum();
    let last = src.len() as i64 - 1;
    for (k, out) in dst.iter_mut().enumerate() {
        let mut acc = 0.0f64;
        for (t, kw) in kernel.iter().enumerate() {
            let j = (k as i64 + t as i64 - radius).clamp(0, last);
            acc += kw * src[j as usize] as f64;
        }
        *out = (acc / norm) as f32;
    }
}

/// erf(x) to about 1e-15 absolute: (2/sqrt(pi)) exp(-x^2) sum_n 2^n x^(2n+1) / (2n+1)!!, a
/// series of positive terms (no cancellation) that converges for every x.
pub fn erf(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    let a = x.abs();
    if a > 6.0 {
        return x.signum();
    }
    let mut term = a;
    let mut sum = a;
    let two_x2 = 2.0 * a * a;
    let mut n = 0.0;
    while term > 1e-17 * sum {
        term *= two_x2 / (2.0 * n + 3.0);
        sum += term;
        n += 1.0;
    }
    let v = (2.0 / std::f64::consts::PI.sqrt()) * (-a * a).exp() * sum;
    v.min(1.0).copysign(x)
}

/// erf^-1(y) for y in (-1, 1) (+-infinity at +-1): Winitzki's approximation refined by Newton
/// steps on [`erf`].
pub fn erfinv(y: f64) -> f64 {
    if y <= -1.0 {
        return f64::NEG_INFINITY;
    }
    if y >= 1.0 {
        return f64::INFINITY;
    }
    let a = 0.147;
    let l = (1.0 - y * y).ln();
    let t = 2.0 / (std::f64::consts::PI * a) + l / 2.0;
    let mut x = ((t * t - l / a).sqrt() - t).sqrt().copysign(y);
    for _ in 0..8 {
        let e = erf(x) - y;
        let d = (2.0 / std::f64::consts::PI.sqrt()) * (-x * x).exp();
        if d == 0.0 {
            break;
        }
        let step = e / d;
        x -= step;
        if step.abs() < 1e-15 * x.abs().max(1e-300) {
            break;
        }
    }
    x
}

/// The Gaussian CDF with mean [`GAUSS_MEAN`] and deviation [`GAUSS_STD`].
pub fn gauss_cdf(g: f64) -> f64 {
    0.5 * (1.0 + erf((g - GAUSS_MEAN as f64) / (GAUSS_STD as f64 * std::f64::consts::SQRT_2)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;

    #[test]
    fn erf_and_erfinv() {
        // Reference values (Abramowitz and Stegun table 7.1).
        for (x, want) in [(0.0, 0.0), (0.5, 0.520_499_877_8), (1.0, 0.842_700_792_9), (2.0, 0.995_322_265_0)] {
            assert!((erf(x) - want).abs() < 1e-10, "erf({x}) = {}", erf(x));
            assert!((erf(-x) + want).abs() < 1e-10);
        }
        assert!((1.0 - erf(4.0) - 1.541_725_790e-8).abs() < 1e-15);
        for y in [-0.999_999_99, -0.9, -0.3, 0.0, 1e-9, 0.5, 0.99, 0.999_999] {
            let x = erfinv(y);
            assert!((erf(x) - y).abs() < 1e-14, "erfinv({y}) = {x}");
        }
    }

    fn noise_plane(w: u32, h: u32, c: usize, seed: u64) -> FeaturePlane {
        let mut r = crate::rng::Rng::new(seed);
        let data = (0..w * h)
            .flat_map(|_| {
                let a = r.f32().powi(3);
                let b = r.normal();
                (0..c).map(move |ch| a * (ch as f32 + 1.0) + 0.3 * b * ch as f32).collect::<Vec<f32>>()
            })
            .collect();
        FeaturePlane::from_data(w, h, c, data).unwrap()
    }

    #[test]
    fn gaussianized_example_is_gaussian_and_lut_inverts_it() {
        let ex = noise_plane(50, 40, 3, 1);
        let d = HistogramData::new(&ex, 512, Placement::Wrap).unwrap();
        let g = &d.gaussian().levels()[0];
        for ch in 0..3 {
            let vals: Vec<f32> = g.data().chunks(3).map(|t| t[ch]).collect();
            let mean = vals.iter().map(|&v| v as f64).sum::<f64>() / vals.len() as f64;
            let var = vals.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / vals.len() as f64;
            assert!((mean - 0.5).abs() < 1e-4, "mean {mean}");
            // The discrete Gaussianization of 2000 ranks has variance a little under 1/36.
            assert!((var.sqrt() - 1.0 / 6.0).abs() < 0.005, "std {}", var.sqrt());
            // The variance of row 0 is 0 (single texels); the top row holds the full variance.
            assert_eq!(d.row_variance()[ch], 0.0);
            let top = d.row_variance()[(d.lut_rows() as usize - 1) * 3 + ch] as f64;
            assert!((top - var).abs() < 1e-6, "top row variance {top} vs {var}");
        }
        // T^-1(T(x)) = x up to the LUT's resolution, on the projected channels.
        let proj = d.decorrelation().project_plane(&ex).unwrap();
        for ch in 0..3 {
            let vals: Vec<f32> = proj.data().chunks(3).map(|t| t[ch]).collect();
            let range = vals.iter().cloned().fold(f32::MIN, f32::max) - vals.iter().cloned().fold(f32::MAX, f32::min);
            let mut err = 0.0f64;
            for (t, x) in g.data().chunks(3).zip(&vals) {
                err += (d.lut_lookup(ch, t[ch], 0.0) - x).abs() as f64;
            }
            let err = err / vals.len() as f64 / range as f64;
            assert!(err < 0.01, "channel {ch}: mean |T^-1(T(x)) - x| = {err} of the range");
        }
    }

    #[test]
    fn minified_output_tends_to_the_mean_not_the_median() {
        // A skewed distribution: mean and median differ.
        let ex = noise_plane(64, 64, 1, 3);
        let vals: Vec<f32> = ex.data().to_vec();
        let mean = vals.iter().map(|&v| v as f64).sum::<f64>() / vals.len() as f64;
        let mut sorted = vals.clone();
        sorted.sort_by(f32::total_cmp);
        let median = sorted[sorted.len() / 2] as f64;
        assert!((mean - median).abs() > 0.05, "test data must be skewed: {mean} vs {median}");
        let d = HistogramData::new(&ex, 512, Placement::Inside).unwrap();
        let mut out = [0.0f32];
        let mut acc = 0.0;
        for i in 0..50 {
            let pos = PlanePoint::from_uv(Vec2::new(0.37 * i as f32, 0.53 * i as f32));
            d.fetch(pos, 4.0, 1, Placement::Inside, Period::NONE, &mut out);
            acc += out[0] as f64;
        }
        let got = acc / 50.0;
        assert!((got - mean).abs() < 0.02 * mean.abs().max(0.1), "fully minified {got}, mean {mean}, median {median}");
    }

    #[test]
    fn bad_lut_width() {
        let ex = noise_plane(4, 4, 1, 1);
        assert!(HistogramData::new(&ex, 8, Placement::Wrap).is_err());
        assert!(HistogramData::new(&ex, 1 << 20, Placement::Wrap).is_err());
    }
}
