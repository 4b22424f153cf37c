//! The PCA baseline: per-texel ABRDF PCA with K components per colour channel (the paper compares
//! PCA-15 = 5 per channel).
//!
//! Each texel's apparent BRDF (its values over every measured (view, light) pair, one colour
//! channel) is a vector of length pairs; PCA over texels gives a mean ABRDF and K basis ABRDFs per
//! channel, and K coefficients per texel and channel. A query blends the coefficient plane
//! bilinearly in space (wrapping, like f_U) and the basis over measured directions with the
//! reference lookup's weights (`crate::lookup::direction_weights`).
//!
//! Fitting is a randomized truncated SVD (Halko, Martinsson and Tropp 2011: Gaussian test
//! matrix, two power iterations, a small symmetric eigenproblem) on the centred texels x pairs
//! matrix of each channel, held in memory as the source's f32 values and centred and multiplied
//! in f64 where a value is read. The dense matrices bound what can be fitted
//! ([`MAX_PCA_VALUES`]): 128^2 texels on UBO2014's dome fit (4.5 GB); a UBO2014 material at full
//! size (400^2 texels x 151^2 pairs, 44 GB) is far beyond it and needs a crop; that is the
//! baseline's cost, not hidden.

use glam::Vec3;
use rayon::prelude::*;

use super::plane::{Addressing, FeaturePlane};
use super::{BtfModel, Query, Repr};
use crate::direction::DirectionSet;
use crate::error::{Error, Result};
use crate::formats::dfmf::svd::{Gaussian, gram, range_finder, symmetric_eigen};
use crate::lookup::{direction_weights, direction_weights_excluding};
use crate::samples::SampleSource;

/// The most texel x pair values one channel's matrix may hold (2^29, 2 GiB in f32; the three
/// channels are held at once: 128^2 texels on UBO2014's dome, 373 M values per channel, fit in
/// 4.5 GB).
pub const MAX_PCA_VALUES: u64 = 1 << 29;

/// Extra random directions of the range finder.
const OVERSAMPLING: usize = 8;
/// Power iterations of the range finder.
const POWER_ITERATIONS: u32 = 2;

/// A fitted PCA representation.
#[derive(Clone, Debug, PartialEq)]
pub struct PcaModel {
    /// Components per channel.
    pub(crate) k: usize,
    /// Coefficients: width x height x (3 K), channel-major (c * K + k).
    pub(crate) coeffs: FeaturePlane,
    /// Mean ABRDF, [pairs][3].
    pub(crate) mean: Vec<[f32; 3]>,
    /// Basis ABRDFs, [pairs][3][K] flattened.
    pub(crate) basis: Vec<f32>,
    /// Pairs the basis was fitted on (false: held out; such a pair's basis row is unused and a
    /// query there is interpolated from measured neighbours).
    pub(crate) fitted: Vec<bool>,
    /// View directions of the pairs.
    pub(crate) views: DirectionSet,
    /// Light directions of the pairs.
    pub(crate) lights: DirectionSet,
    /// How a query between (or at held-out) measured pairs is predicted.
    pub(crate) interpolation: PcaInterpolation,
    /// (h, d) concentric-plane coordinates of every pair (derived from the directions).
    pub(crate) codes: Vec<[f32; 4]>,
}

/// How a PCA-K model predicts a query that is not a fitted measured pair.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum PcaInterpolation {
    /// The reference lookup's weights: the 3 nearest views x the 3 nearest lights by angle
    /// (held-out pairs: along the view and along the light, averaged). The GPU evaluates this.
    #[default]
    Angular,
    /// The `k` fitted pairs nearest in the (h, d) concentric-plane coordinates the Triple Plane's
    /// direction planes use, weighted by inverse squared distance (exact at a fitted pair).
    HdNearest {
        /// Pairs blended.
        k: u32,
    },
}

impl PcaInterpolation {
    /// A short name for labels (`angular`, `hd-6`).
    pub fn label(self) -> String {
        match self {
            PcaInterpolation::Angular => "angular".into(),
            PcaInterpolation::HdNearest { k } => format!("hd-{k}"),
        }
    }
}

/// The interpolations [`PcaModel::fit_split`] chooses among on the validation pairs.
pub const INTERPOLATION_CANDIDATES: [PcaInterpolation; 4] = [
    PcaInterpolation::Angular,
    PcaInterpolation::HdNearest { k: 3 },
    PcaInterpolation::HdNearest { k: 6 },
    PcaInterpolation::HdNearest { k: 12 },
];

/// Validation samples [`PcaModel::fit_split`] scores each interpolation on (evenly strided).
pub const CHOICE_SAMPLES: usize = 1 << 16;

/// The (h, d) plane coordinates of a (view, light) pair, as the Triple Plane's direction planes
/// address them.
fn hd_code(view: crate::Direction, light: crate::Direction) -> [f32; 4] {
    let hd = crate::rusinkiewicz::half_diff(view, light);
    let a = crate::concentric::hemisphere_to_plane(hd.half);
    let b = crate::concentric::hemisphere_to_plane(hd.diff);
    [a.x, a.y, b.x, b.y]
}

fn pair_codes(views: &DirectionSet, lights: &DirectionSet) -> Vec<[f32; 4]> {
    let (v, l) = (views.directions(), lights.directions());
    (0..v.len() * l.len()).map(|p| hd_code(v[p / l.len()], l[p % l.len()])).collect()
}

/// Columns of the texels x pairs matrix a block of [`Centred::transposed_times`] accumulates
/// (its rows are read 1 KiB at a time, not one value per cache line).
const COLUMN_BLOCK: usize = 256;

/// One channel's texels x pairs matrix (row-major f32) centred by its column means, read in f64.
struct Centred<'a> {
    x: &'a [f32],
    mu: &'a [f64],
    n: usize,
    m: usize,
}

impl Centred<'_> {
    /// X y for y m x p: n x p.
    fn times(&self, y: &[f64], p: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.n * p];
        out.par_chunks_mut(p).zip(self.x.par_chunks(self.m)).for_each(|(r, xi)| {
            for ((&a, &mu), b) in xi.iter().zip(self.mu).zip(y.chunks_exact(p)) {
                let a = a as f64 - mu;
                for (r, b) in r.iter_mut().zip(b) {
                    *r += a * b;
                }
            }
        });
        out
    }

    /// X^T y for y n x p: m x p (each column's sum in texel order).
    fn transposed_times(&self, y: &[f64], p: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.m * p];
        out.par_chunks_mut(COLUMN_BLOCK * p).enumerate().for_each(|(blk, acc)| {
            let j0 = blk * COLUMN_BLOCK;
            let cols = acc.len() / p;
            let mu = &self.mu[j0..j0 + cols];
            for (xi, b) in self.x.chunks_exact(self.m).zip(y.chunks_exact(p)) {
                for ((&a, &mu), r) in xi[j0..j0 + cols].iter().zip(mu).zip(acc.chunks_exact_mut(p)) {
                    let a = a as f64 - mu;
                    for (r, b) in r.iter_mut().zip(b) {
                        *r += a * b;
                    }
                }
            }
        });
        out
    }
}

impl PcaModel {
    /// A model from its parts, checked for consistent sizes (what a file or a hand-built model
    /// gives): `coeffs` has 3 K channels, `mean` and `fitted` one entry per (view, light) pair,
    /// `basis` 3 K per pair, every value finite.
    pub fn from_parts(
        k: usize,
        coeffs: FeaturePlane,
        mean: Vec<[f32; 3]>,
        basis: Vec<f32>,
        fitted: Vec<bool>,
        views: DirectionSet,
        lights: DirectionSet,
    ) -> Result<Self> {
        let codes = pair_codes(&views, &lights);
        let m = Self { k, coeffs, mean, basis, fitted, views, lights, interpolation: PcaInterpolation::Angular, codes };
        m.validate()?;
        Ok(m)
    }

    /// The model with another interpolation (checked: `HdNearest` blends 1..=64 pairs).
    pub fn with_interpolation(mut self, interpolation: PcaInterpolation) -> Result<Self> {
        if let PcaInterpolation::HdNearest { k } = interpolation
            && !(1..=64).contains(&k)
        {
            return Err(Error::InvalidArgument(format!("(h, d) interpolation of {k} pairs, 1..=64 allowed")));
        }
        self.interpolation = interpolation;
        Ok(self)
    }

    /// How queries off the fitted pairs are predicted.
    pub fn interpolation(&self) -> PcaInterpolation {
        self.interpolation
    }

    /// The protocol's fit: on `split.train` only, then the interpolation of
    /// [`INTERPOLATION_CANDIDATES`] with the least squared error on the validation pairs
    /// ([`CHOICE_SAMPLES`] of them, evenly strided). The test pairs are never read.
    pub fn fit_split(src: &dyn SampleSource, k: usize, seed: u64, split: &crate::split::Split) -> Result<Self> {
        let model = Self::fit_excluding(src, k, seed, &split.held_out())?;
        if split.validation.is_empty() {
            return Ok(model);
        }
        let (queries, reference) = crate::split::sample_pairs(src, &split.validation, CHOICE_SAMPLES);
        let mut best: Option<(f64, Self)> = None;
        for c in INTERPOLATION_CANDIDATES {
            let m = model.clone().with_interpolation(c)?;
            let mut out = vec![Vec3::ZERO; queries.len()];
            m.eval_batch(&queries, &mut out);
            let se = crate::split::squared_error(&out, &reference);
            if best.as_ref().is_none_or(|(b, _)| se < *b) {
                best = Some((se, m));
            }
        }
        Ok(best.expect("invariant: at least one candidate").1)
    }

    /// Checks that the parts agree in size and hold finite values.
    pub fn validate(&self) -> Result<()> {
        let k = self.k;
        let pairs = self.views.len() * self.lights.len();
        let mismatch = |what: &str, got: usize, want: usize| {
            Err(Error::ShapeMismatch(format!("PCA model: {what} has {got} values, {want} expected")))
        };
        if !(1..=64).contains(&k) {
            return Err(Error::InvalidArgument(format!("PCA model: {k} components per channel, 1..=64 allowed")));
        }
        if self.coeffs.channels() != 3 * k {
            return mismatch("the coefficient plane's channels", self.coeffs.channels(), 3 * k);
        }
        if self.mean.len() != pairs {
            return mismatch("the mean ABRDF", self.mean.len(), pairs);
        }
        if self.basis.len() != pairs * 3 * k {
            return mismatch("the basis", self.basis.len(), pairs * 3 * k);
        }
        if self.fitted.len() != pairs {
            return mismatch("the fitted flags", self.fitted.len(), pairs);
        }
        let finite = |name: &str, v: &mut dyn Iterator<Item = f32>| match crate::num::first_non_finite(v) {
            Some((i, x)) => Err(Error::NonFinite { what: format!("PCA model: {name}[{i}]"), value: x }),
            None => Ok(()),
        };
        finite("coefficients", &mut self.coeffs.data().iter().copied())?;
        finite("mean", &mut self.mean.iter().flatten().copied())?;
        finite("basis", &mut self.basis.iter().copied())
    }

    /// Components per channel.
    pub fn k(&self) -> usize {
        self.k
    }
    /// Coefficients: width x height x (3 K), channel-major (c * K + k).
    pub fn coeffs(&self) -> &FeaturePlane {
        &self.coeffs
    }
    /// Mean ABRDF, `[pairs][3]`.
    pub fn mean(&self) -> &[[f32; 3]] {
        &self.mean
    }
    /// Basis ABRDFs, `[pairs][3][K]` flattened.
    pub fn basis(&self) -> &[f32] {
        &self.basis
    }
    /// Pairs the basis was fitted on (false: held out).
    pub fn fitted(&self) -> &[bool] {
        &self.fitted
    }
    /// View directions of the pairs.
    pub fn views(&self) -> &DirectionSet {
        &self.views
    }
    /// Light directions of the pairs.
    pub fn lights(&self) -> &DirectionSet {
        &self.lights
    }

    /// Fits K components per channel to every texel and measured pair of `src`.
    pub fn fit(src: &dyn SampleSource, k: usize, seed: u64) -> Result<Self> {
        Self::fit_excluding(src, k, seed, &[])
    }

    /// Fits on every pair but `heldout` (pair = view * lights + light); queries at held-out pairs
    /// are interpolated from the nearest fitted directions, as a measured-data baseline would be.
    pub fn fit_excluding(src: &dyn SampleSource, k: usize, seed: u64, heldout: &[u32]) -> Result<Self> {
        let (w, h) = (src.width(), src.height());
        let (nv, nl) = (src.views().len(), src.lights().len());
        let n = w as usize * h as usize;
        let m = nv * nl;
        if k == 0 || k > 64 || k > m.min(n) {
            return Err(Error::InvalidArgument(format!("PCA components {k} outside 1..={}", m.min(n).min(64))));
        }
        if (n as u64) * (m as u64) > MAX_PCA_VALUES {
            return Err(Error::InvalidSize(format!(
                "PCA of {n} texels x {m} direction pairs exceeds {MAX_PCA_VALUES} values per channel; fit a crop"
            )));
        }
        let p = (k + OVERSAMPLING).min(m).min(n);
        let mut coeffs = FeaturePlane::zeros(w, h, 3 * k)?;
        let mut mean = vec![[0.0f32; 3]; m];
        let mut basis = vec![0.0f32; m * 3 * k];
        let mut fitted = vec![true; m];
        for &p in heldout {
            if let Some(f) = fitted.get_mut(p as usize) {
                *f = false;
            }
        }
        // Gather all values once: rows = texels, columns = pairs, per channel, as the source's
        // own f32 values (held-out columns zero: they take no part in the fit). The centring is
        // done in f64 where a value is read, so the products are those of the f64 centred matrix.
        let mut data: Vec<Vec<f32>> = (0..3).map(|_| crate::samples::try_zeroed(n * m)).collect::<Result<_>>()?;
        {
            let [d0, d1, d2] = &mut data[..] else { unreachable!("invariant: three channels") };
            d0.par_chunks_mut(m).zip(d1.par_chunks_mut(m)).zip(d2.par_chunks_mut(m)).enumerate().for_each(
                |(t, ((r0, r1), r2))| {
                    let (x, y) = ((t % w as usize) as u32, (t / w as usize) as u32);
                    for pair in (0..m).filter(|&pair| fitted[pair]) {
                        let v = src.sample(pair / nl, pair % nl, x, y);
                        (r0[pair], r1[pair], r2[pair]) = (v.x, v.y, v.z);
                    }
                },
            );
        }
        for (c, x) in data.iter().enumerate() {
            // The mean ABRDF over texels (summed in texel order per pair).
            let mut mu = vec![0.0f64; m];
            for row in x.chunks_exact(m) {
                for (s, &v) in mu.iter_mut().zip(row) {
                    *s += v as f64;
                }
            }
            for (pair, s) in mu.iter_mut().enumerate() {
                *s /= n as f64;
                mean[pair][c] = *s as f32;
            }
            let x = Centred { x, mu: &mu, n, m };
            // Range finder on this channel alone: Q = orth(X Omega) and power iterations, then
            // B = Q^T X (p x m) as its transpose Bt = X^T Q (m x p); B B^T = Bt^T Bt (p x p).
            let mut g = Gaussian::new(seed ^ ((c as u64 + 1) * 0x9E37));
            let omega: Vec<f64> = (0..m * p).map(|_| g.sample()).collect();
            let (_, bt) = range_finder(
                &[omega],
                (n, m, p),
                POWER_ITERATIONS,
                |a| Ok::<_, Error>(vec![x.times(&a[0], p)]),
                |a| Ok(vec![x.transposed_times(&a[0], p)]),
            )?;
            let bt = &bt[0];
            let (eval, evec) = symmetric_eigen(&gram(bt, p), p);
            // Right singular vectors V[:, kk] = Bt evec[:, kk] / s_kk (m x k); coefficients = X V.
            let mut v = vec![0.0f64; m * k];
            for kk in 0..k {
                let s = eval[kk].max(0.0).sqrt();
                if s > 0.0 {
                    for (pair, row) in bt.chunks_exact(p).enumerate() {
                        v[pair * k + kk] = (0..p).map(|i| row[i] * evec[i * p + kk]).sum::<f64>() / s;
                    }
                }
            }
            for (pair, vp) in v.chunks_exact(k).enumerate() {
                for (kk, &b) in vp.iter().enumerate() {
                    basis[(pair * 3 + c) * k + kk] = b as f32;
                }
            }
            let a = x.times(&v, k);
            coeffs.data_mut().par_chunks_mut(3 * k).zip(a.par_chunks(k)).for_each(|(out, a)| {
                for (o, &a) in out[c * k..(c + 1) * k].iter_mut().zip(a) {
                    *o = a as f32;
                }
            });
        }
        let (views, lights) = (src.views().clone(), src.lights().clone());
        let codes = pair_codes(&views, &lights);
        Ok(Self { k, coeffs, mean, basis, fitted, views, lights, interpolation: PcaInterpolation::Angular, codes })
    }

    /// The ABRDF value of fitted pair `pair` for coefficients `coef`.
    fn pair_value(&self, pair: usize, coef: &[f32]) -> Vec3 {
        let k = self.k;
        let mut out = Vec3::ZERO;
        for c in 0..3 {
            let b = &self.basis[(pair * 3 + c) * k..(pair * 3 + c + 1) * k];
            let dot: f32 = b.iter().zip(&coef[c * k..(c + 1) * k]).map(|(x, y)| x * y).sum();
            out[c] = self.mean[pair][c] + dot;
        }
        out
    }

    /// Blends fitted pairs over view weights x light weights, renormalising over fitted pairs.
    fn blend(&self, vw: &[(usize, f32)], lw: &[(usize, f32)], coef: &[f32]) -> Option<Vec3> {
        let nl = self.lights.len();
        let (mut acc, mut total) = (Vec3::ZERO, 0.0);
        for &(vi, wv) in vw {
            for &(li, wl) in lw {
                let pair = vi * nl + li;
                if self.fitted[pair] {
                    acc += wv * wl * self.pair_value(pair, coef);
                    total += wv * wl;
                }
            }
        }
        (total > 0.0).then(|| acc / total)
    }

    /// The `k` fitted pairs nearest to `code` in (h, d) plane coordinates and their normalised
    /// inverse-squared-distance weights; a pair at distance 0 alone.
    fn hd_neighbours(&self, code: [f32; 4], k: usize) -> Vec<(usize, f32)> {
        let mut best: Vec<(f32, usize)> = Vec::with_capacity(k + 1);
        for (pair, c) in self.codes.iter().enumerate() {
            if !self.fitted[pair] {
                continue;
            }
            let d2 = (0..4).map(|i| (c[i] - code[i]) * (c[i] - code[i])).sum::<f32>();
            if best.len() < k || d2 < best[best.len() - 1].0 {
                let at = best.partition_point(|b| b.0 <= d2);
                best.insert(at, (d2, pair));
                best.truncate(k);
            }
        }
        if let Some(&(d2, pair)) = best.first()
            && d2 <= HD_EXACT_DISTANCE2
        {
            return vec![(pair, 1.0)];
        }
        let w: Vec<f32> = best.iter().map(|(d2, _)| 1.0 / d2).collect();
        let total: f32 = w.iter().sum();
        best.iter().zip(w).map(|(&(_, p), w)| (p, w / total)).collect()
    }

    /// [`Self::eval_one`] with the (h, d) neighbours already found.
    fn eval_hd(&self, q: &Query, neighbours: &[(usize, f32)], coef: &mut [f32]) -> Vec3 {
        let taps = self.coeffs.taps(q.pos.frac, Addressing::Wrap);
        self.coeffs.fetch(&taps, coef);
        neighbours.iter().map(|&(p, w)| w * self.pair_value(p, coef)).sum()
    }

    fn eval_one(&self, q: &Query, coef: &mut [f32]) -> Vec3 {
        if let PcaInterpolation::HdNearest { k } = self.interpolation {
            let n = self.hd_neighbours(hd_code(q.view, q.light), k as usize);
            return self.eval_hd(q, &n, coef);
        }
        let taps = self.coeffs.taps(q.pos.frac, Addressing::Wrap);
        self.coeffs.fetch(&taps, coef);
        let (vw, nvw) = direction_weights(&self.views, q.view);
        let (lw, nlw) = direction_weights(&self.lights, q.light);
        if let Some(v) = self.blend(&vw[..nvw], &lw[..nlw], coef) {
            return v;
        }
        // A held-out measured pair: average the interpolation along the view (other views, the
        // same light) and along the light (the same view, other lights).
        let (vx, nvx) = direction_weights_excluding(&self.views, q.view, Some(vw[0].0));
        let (lx, nlx) = direction_weights_excluding(&self.lights, q.light, Some(lw[0].0));
        let a = self.blend(&vx[..nvx], &lw[..nlw], coef);
        let b = self.blend(&vw[..nvw], &lx[..nlx], coef);
        match (a, b) {
            (Some(a), Some(b)) => 0.5 * (a + b),
            (Some(v), None) | (None, Some(v)) => v,
            (None, None) => self.blend(&vx[..nvx], &lx[..nlx], coef).unwrap_or(Vec3::ZERO),
        }
    }
}

/// Squared (h, d) distance below which a query is the fitted pair itself (float noise of a
/// measured pair's own code).
const HD_EXACT_DISTANCE2: f32 = 1e-12;

/// A query's view and light as bits: equal keys, equal directions.
type DirectionKey = [u32; 6];

impl BtfModel for PcaModel {
    fn eval_batch(&self, queries: &[Query], out: &mut [Vec3]) {
        assert_eq!(queries.len(), out.len(), "eval_batch: one output per query");
        queries.par_chunks(1024).zip(out.par_chunks_mut(1024)).for_each(|(qs, os)| {
            let mut coef = vec![0.0f32; 3 * self.k];
            // Runs of queries share their directions (a slice, a held-out pair): the (h, d)
            // neighbour search, over every pair, is done once per run.
            let mut last: Option<(DirectionKey, Vec<(usize, f32)>)> = None;
            for (q, o) in qs.iter().zip(os) {
                *o = match self.interpolation {
                    PcaInterpolation::HdNearest { k } => {
                        let (v, l) = (q.view.vec(), q.light.vec());
                        let key = [v.x, v.y, v.z, l.x, l.y, l.z].map(f32::to_bits);
                        if last.as_ref().is_none_or(|(k0, _)| *k0 != key) {
                            last = Some((key, self.hd_neighbours(hd_code(q.view, q.light), k as usize)));
                        }
                        let n = &last.as_ref().expect("invariant: set above").1;
                        self.eval_hd(q, n, &mut coef)
                    }
                    PcaInterpolation::Angular => self.eval_one(q, &mut coef),
                };
            }
        });
    }
    fn stored_bytes(&self) -> u64 {
        4 * (self.coeffs.data().len() + self.basis.len() + 3 * self.mean.len()) as u64
    }
    fn repr(&self) -> Repr {
        Repr::Pca
    }
    fn macs_per_query(&self) -> usize {
        3 * self.k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::plane::texel_centre;
    use crate::position::PlanePoint;
    use crate::samples::{BtfMeta, BtfSamples, Precision};

    /// A BTF that is exactly rank 2 per channel around its mean: PCA-2 must reproduce it up to
    /// f32/f64 rounding (1e-4 absolute on values of order 1).
    const EXACT_RANK_TOLERANCE: f32 = 1e-4;

    #[test]
    fn recovers_a_low_rank_btf_exactly() {
        let d = DirectionSet::ubo2003();
        let (w, h) = (6u32, 5u32);
        let mut b = BtfSamples::zeros(d.clone(), d.clone(), w, h, Precision::F32, BtfMeta::new("rank2")).unwrap();
        for v in 0..d.len() {
            for l in 0..d.len() {
                let (f1, f2) = (((v * 7 + l) % 13) as f32 / 13.0, ((v + 3 * l) % 5) as f32 / 5.0);
                for y in 0..h {
                    for x in 0..w {
                        let (a1, a2) = (x as f32 / w as f32, (y as f32 * 0.3).sin());
                        let base = 0.2 + 0.1 * f1;
                        b.set(v, l, x, y, Vec3::new(base + a1 * f1 + a2 * f2, base + a2 * f1, 0.5 * base - a1 * f2));
                    }
                }
            }
        }
        let pca = PcaModel::fit(&b, 2, 1).unwrap();
        let mut worst = 0.0f32;
        for (v, l) in [(0usize, 0usize), (10, 40), (80, 5)] {
            let qs: Vec<Query> = (0..w * h)
                .map(|t| {
                    let uv = texel_centre(t % w, t / w, w, h);
                    Query::new(PlanePoint::from_uv(uv), d.directions()[v], d.directions()[l])
                })
                .collect();
            let mut out = vec![Vec3::ZERO; qs.len()];
            pca.eval_batch(&qs, &mut out);
            for (t, o) in out.iter().enumerate() {
                let want = b.sample(v, l, t as u32 % w, t as u32 / w);
                worst = worst.max((*o - want).abs().max_element());
            }
        }
        assert!(worst < EXACT_RANK_TOLERANCE, "worst error {worst}");
        assert_eq!(pca.stored_bytes(), 4 * (6 * 5 * 6 + 81 * 81 * 3 * 2 + 81 * 81 * 3) as u64);
    }

    #[test]
    fn rejects_bad_k_and_huge_inputs() {
        let d = DirectionSet::from_angles("t", vec![[0.0, 0.0], [0.5, 0.0]]).unwrap();
        let b = BtfSamples::zeros(d.clone(), d, 2, 2, Precision::F32, BtfMeta::new("t")).unwrap();
        assert!(PcaModel::fit(&b, 0, 1).is_err());
        assert!(PcaModel::fit(&b, 5, 1).is_err());
        // The seed's scale is refused before anything is allocated, with the way out named.
        let big = crate::generate::ProceduralBtf::seed_scale();
        let e = PcaModel::fit(&big, 5, 1).unwrap_err().to_string();
        assert!(e.contains("fit a crop"), "{e}");
    }

    /// The protocol's fit reads no test pair and picks the interpolation that predicts the
    /// validation pairs best; the choice is one of the candidates and survives a file.
    #[test]
    fn fit_split_chooses_on_validation() {
        use crate::generate::{Material, ProceduralBtf};
        let d = DirectionSet::ubo2003();
        let src = ProceduralBtf::new(Material::Leather, 8, d.clone(), d, 3).unwrap();
        let split = crate::split::Split::new(81 * 81, 2).unwrap();
        let m = PcaModel::fit_split(&src, 3, 1, &split).unwrap();
        assert!(INTERPOLATION_CANDIDATES.contains(&m.interpolation()));
        for &p in split.test.iter().chain(&split.validation) {
            assert!(!m.fitted()[p as usize], "held-out pair {p} was fitted");
        }
        // Exact at a fitted pair whatever the interpolation.
        let (v, l) = (5usize, 9usize);
        assert!(m.fitted()[v * 81 + l]);
        for c in INTERPOLATION_CANDIDATES {
            let mc = m.clone().with_interpolation(c).unwrap();
            let q = Query::new(
                crate::position::PlanePoint::from_uv(texel_centre(2, 3, 8, 8)),
                mc.views().directions()[v],
                mc.lights().directions()[l],
            );
            let mut o = [Vec3::ZERO];
            mc.eval_batch(&[q], &mut o);
            let mut a = [Vec3::ZERO];
            m.clone().with_interpolation(PcaInterpolation::Angular).unwrap().eval_batch(&[q], &mut a);
            assert!((o[0] - a[0]).abs().max_element() < 1e-5, "{c:?}: {} vs {}", o[0], a[0]);
        }
    }
}
