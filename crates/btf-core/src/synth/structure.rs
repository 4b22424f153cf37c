//! Structure-preserving dynamic synthesis: histogram-preserving blending whose patch offsets are
//! drawn from the example's autocovariance, so that overlapping patches agree with the example's
//! layout where they meet (after Lutz, Sauvage and Dischler 2023, "Preserving the autocovariance
//! of texture tilings using importance sampling", and the "curved ACF" of Xu et al. 2025,
//! "Towards Comprehensive Neural Materials").
//!
//! GPU twin: `shaders/structure.wgsl`: same names, same step order.
//!
//! # The idea
//!
//! Histogram-preserving blending reads each patch at an independent uniform offset, so two
//! patches that overlap show unrelated parts of the example: on bricks the mortar lines of one
//! patch cross the bricks of the next (the seed paper's stated limitation). Here the patch of
//! vertex v reads the example at the query's own tiled position moved by a *lag* tau_v, and tau_v
//! is drawn with probability
//!
//! ```text
//! p(tau) ~ max(0, rho(tau) - threshold)^power     (0 inside the central peak of rho)
//! ```
//!
//! where rho is the example's normalised autocovariance on the torus. Two overlapping patches
//! then differ by tau_i - tau_j, a difference of lags at which the example resembles itself: on
//! a periodic layout, a difference of lattice vectors, so mortar meets mortar. The central peak
//! (the connected region around tau = 0 where rho exceeds the threshold) is excluded, so no patch
//! is the plain tiling; the rest of the example's self-similar lags are what varies from patch to
//! patch. On a stochastic example (leather, stone) rho stays below the threshold outside its
//! central peak, nothing is left to weight, and p is uniform: exactly histogram blending's
//! random offsets. `power` is the curve: larger keeps only the strongest lags (more structure,
//! fewer distinct offsets), smaller spreads the choice.
//!
//! The blend knows how alike its patches are: the variance of sum_i w_i g_i for patches whose
//! lags differ by tau_i - tau_j is sum_ij w_i w_j rho(tau_i - tau_j), not histogram blending's
//! sum_i w_i^2 (which assumes independent patches and would over-amplify correlated ones), so the
//! Gaussianized blend is divided by the square root of that (three lookups of rho per query).
//!
//! # Derived at load time (never stored per position)
//!
//! rho on a [`LAG_GRID`] x [`LAG_GRID`] grid of lags over the torus (the Gaussianized,
//! decorrelated example box-averaged onto the grid, every lag summed directly: 64^4 x C
//! multiply-adds, well under a second), the weights above, and their alias table (Walker's
//! method: one cell from 12 bits of the hash and one comparison, O(1) on CPU and GPU). Lags are
//! the grid's corners (1/64 example width apart; no jitter, so a lag of a lattice vector stays
//! one). Offsets read the example as a torus (like tiling and wrap placement: a non-tileable
//! example's border shows inside the patches that straddle it, softened by the blend).
//!
//! # Cost per query
//!
//! Histogram blending's three fetches, LUT lookups and PCA back, plus three alias-table draws and
//! three lookups of rho: measured by `cargo bench -p btf-core --bench query` (docs/BENCHMARKS.md).
//!
//! # Rejected, and not done
//!
//! - Dynamic Wang tiling (the seed's cited future work: per-cell tile choice from edge colours
//!   by hashing, each tile precomputed by quilting with matching edges): it keeps structure
//!   inside each tile but needs a tile set built offline per example (K^4 tiles for K edge
//!   colours, materialised: against "nothing pre-generated"), and its tile grid is itself a
//!   visible period of edge patterns on structured examples. The lag sampling here needs only
//!   the example's autocovariance.
//! - Uniform jitter of each lag within its grid cell: it would make offsets continuous but move
//!   lattice-vector lags off the lattice by up to a cell (1.5 texels at 96^2, 6 at 400^2).
//! - The dual square tiling of Xu et al. 2025 (two fetches per query instead of three): not
//!   implemented yet; the triangle grid's three patches are kept so the method shares every
//!   other piece (grid, period, LUTs) with histogram blending.

use glam::{IVec2, Vec2};

use super::hash::{GOLDEN, hash_u32, hash_vertex, unit_f32};
use super::histogram::{GAUSS_MEAN, HistogramData};
use super::patch::Placement;
use super::period::{Period, periodic_grid};
use crate::error::{Error, Result};
use crate::model::plane::{Addressing, FeaturePlane, MAX_CHANNELS};
use crate::position::PlanePoint;

/// Side of the grid of lags (a power of two: cells are drawn from 12 bits of the hash).
pub const LAG_GRID: u32 = 64;
/// Bits of the hash that pick a cell: log2(LAG_GRID^2).
const LAG_BITS: u32 = 12;
/// Added to the seed for the lags' hash chain, so lags are independent of other draws.
pub const LAG_SALT: u32 = 0x5bd1_e995;

/// The structure method's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StructureOptions {
    /// Autocovariance below which a lag counts as unrelated content, in [0, 1).
    pub threshold: f32,
    /// The curve's exponent on rho - threshold, in (0, 16].
    pub power: f32,
}

impl Default for StructureOptions {
    fn default() -> Self {
        Self { threshold: DEFAULT_THRESHOLD, power: DEFAULT_POWER }
    }
}

/// Default [`StructureOptions::threshold`].
pub const DEFAULT_THRESHOLD: f32 = 0.2;
/// Default [`StructureOptions::power`].
pub const DEFAULT_POWER: f32 = 2.0;

impl StructureOptions {
    /// Errors on values out of range.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..1.0).contains(&self.threshold) {
            return Err(Error::InvalidArgument(format!(
                "structure threshold {} outside [0, 1): it is an autocovariance",
                self.threshold
            )));
        }
        if !(self.power > 0.0 && self.power <= 16.0) {
            return Err(Error::InvalidArgument(format!("structure power {} outside (0, 16]", self.power)));
        }
        Ok(())
    }
}

/// Everything the structure method needs, derived from the example.
#[derive(Clone, Debug, PartialEq)]
pub struct StructureData {
    histogram: HistogramData,
    /// rho at each lag cell (row-major, LAG_GRID x LAG_GRID), rho(0) = 1.
    acf: Vec<f32>,
    /// Walker alias table: probability of keeping each cell, and its alias.
    alias_prob: Vec<f32>,
    alias_index: Vec<u32>,
    /// The fraction of cells with weight (0: uniform lags, as histogram blending).
    weighted_fraction: f32,
}

impl StructureData {
    /// Precomputes histogram blending's data (wrap placement: lags read the example as a torus),
    /// the autocovariance and the lags' alias table.
    pub fn new(example: &FeaturePlane, lut_width: u32, options: &StructureOptions) -> Result<Self> {
        options.validate()?;
        let histogram = HistogramData::new(example, lut_width, Placement::Wrap)?;
        let acf = autocovariance(&histogram.gaussian().levels()[0]);
        let weights = lag_weights(&acf, options);
        let weighted_fraction = weights.iter().filter(|w| **w > 0.0).count() as f32 / weights.len() as f32;
        let (alias_prob, alias_index) = alias_table(&weights);
        Ok(Self { histogram, acf, alias_prob, alias_index, weighted_fraction })
    }

    /// The same data with the Gaussianized example sampled through `filter`.
    pub fn with_filter(mut self, filter: super::pyramid::Filter) -> Self {
        self.histogram = self.histogram.with_filter(filter);
        self
    }

    /// Histogram blending's part (Gaussianized pyramid, LUTs, PCA basis).
    pub fn histogram(&self) -> &HistogramData {
        &self.histogram
    }

    /// rho on the lag grid (row-major, [`LAG_GRID`]^2, rho(0) = 1).
    pub fn acf(&self) -> &[f32] {
        &self.acf
    }

    /// The alias table: keep probabilities and aliases (row-major cells).
    pub fn alias(&self) -> (&[f32], &[u32]) {
        (&self.alias_prob, &self.alias_index)
    }

    /// The fraction of lag cells that carry weight (0: the example shows no structure above the
    /// threshold and lags are uniform, as histogram blending's offsets).
    pub fn weighted_fraction(&self) -> f32 {
        self.weighted_fraction
    }

    /// Bytes of precomputed data beyond the example.
    pub fn bytes(&self) -> u64 {
        self.histogram.bytes() + (self.acf.len() + self.alias_prob.len() + self.alias_index.len()) as u64 * 4
    }

    /// The lag of `vertex`'s patch, example widths in [0, 1)^2.
    #[inline]
    pub fn lag(&self, vertex: IVec2, seed: u32) -> Vec2 {
        lag_of(&self.alias_prob, &self.alias_index, vertex, seed)
    }

    /// rho at the lag `d` (example widths, any value: taken on the torus, nearest cell).
    #[inline]
    pub fn rho(&self, d: Vec2) -> f32 {
        acf_at(&self.acf, d)
    }

    /// The synthesized features at `pos` (footprint in example widths) into `out[..channels]`.
    #[inline]
    pub fn fetch(&self, pos: PlanePoint, footprint: f32, seed: u32, period: Period, out: &mut [f32]) {
        let h = &self.histogram;
        let c = h.decorrelation().channels();
        let grid = periodic_grid(pos, period);
        let gaussian = h.gaussian();
        let lod = gaussian.lod(footprint * h.side());
        let mut g = [[0.0f32; MAX_CHANNELS]; 3];
        let mut lag = [Vec2::ZERO; 3];
        for i in 0..3 {
            lag[i] = self.lag(grid.vertex[i], seed);
            gaussian.fetch(pos.frac + lag[i], lod, Addressing::Wrap, &mut g[i]);
        }
        let [w1, w2, w3] = grid.w;
        let r12 = self.rho(lag[0] - lag[1]);
        let r13 = self.rho(lag[0] - lag[2]);
        let r23 = self.rho(lag[1] - lag[2]);
        let var = w1 * w1 + w2 * w2 + w3 * w3 + 2.0 * (w1 * w2 * r12 + w1 * w3 * r13 + w2 * w3 * r23);
        let norm = 1.0 / var.max(MIN_BLEND_VARIANCE).sqrt();
        let mut y = [0.0f32; MAX_CHANNELS];
        for ch in 0..c {
            let blended = (w1 * (g[0][ch] - GAUSS_MEAN) + w2 * (g[1][ch] - GAUSS_MEAN) + w3 * (g[2][ch] - GAUSS_MEAN))
                * norm
                + GAUSS_MEAN;
            y[ch] = h.lut_lookup(ch, blended, lod);
        }
        h.decorrelation().unproject(&y, out);
    }
}

/// The smallest blend variance divided by (anticorrelated lags could make it vanish).
pub const MIN_BLEND_VARIANCE: f32 = 1.0 / 3.0;

/// The lag drawn for `vertex` from the alias table: cell = the top 12 bits of the vertex's hash
/// (under the salted seed), kept with the probability of the chain's next round's uniform or
/// replaced by its alias (the first two of `vertex_random`'s numbers, without the other two).
#[inline]
pub fn lag_of(prob: &[f32], alias: &[u32], vertex: IVec2, seed: u32) -> Vec2 {
    let h0 = hash_vertex(vertex, seed.wrapping_add(LAG_SALT));
    let keep = unit_f32(hash_u32(h0.wrapping_add(GOLDEN)));
    let cell = h0 >> (32 - LAG_BITS);
    let cell = if keep < prob[cell as usize] { cell } else { alias[cell as usize] };
    Vec2::new((cell % LAG_GRID) as f32, (cell / LAG_GRID) as f32) * (1.0 / LAG_GRID as f32)
}

/// rho at lag `d` on the torus, nearest cell.
#[inline]
pub fn acf_at(acf: &[f32], d: Vec2) -> f32 {
    let g = LAG_GRID as f32;
    let x = ((d.x - crate::num::floor(d.x)) * g + 0.5) as u32 % LAG_GRID;
    let y = ((d.y - crate::num::floor(d.y)) * g + 0.5) as u32 % LAG_GRID;
    acf[(y * LAG_GRID + x) as usize]
}

/// The normalised autocovariance of `plane` on the torus at every lag of the grid (row-major,
/// rho(0) = 1): the plane box-averaged onto the grid (nearest texel where the plane is smaller),
/// each channel's mean removed, the products summed over channels.
pub fn autocovariance(plane: &FeaturePlane) -> Vec<f32> {
    use rayon::prelude::*;
    let (w, h, c) = (plane.width() as usize, plane.height() as usize, plane.channels());
    let g = LAG_GRID as usize;
    let mut grid = vec![0.0f64; g * g * c];
    let range = |i: usize, n: usize| {
        let (a, b) = (i * n / g, ((i + 1) * n / g).max(i * n / g + 1));
        a..b.min(n)
    };
    for gy in 0..g {
        for gx in 0..g {
            let (ys, xs) = (range(gy, h), range(gx, w));
            let count = (ys.len() * xs.len()) as f64;
            for y in ys {
                for x in xs.clone() {
                    for (ch, v) in plane.texel(x as u32, y as u32).iter().enumerate() {
                        grid[(gy * g + gx) * c + ch] += *v as f64 / count;
                    }
                }
            }
        }
    }
    for ch in 0..c {
        let mean = (0..g * g).map(|i| grid[i * c + ch]).sum::<f64>() / (g * g) as f64;
        (0..g * g).for_each(|i| grid[i * c + ch] -= mean);
    }
    let acf: Vec<f64> = (0..g * g)
        .into_par_iter()
        .map(|lag| {
            let (ly, lx) = (lag / g, lag % g);
            let mut s = 0.0f64;
            for y in 0..g {
                let row = y * g;
                let row2 = ((y + ly) % g) * g;
                for x in 0..g {
                    let a = &grid[(row + x) * c..(row + x + 1) * c];
                    let b = &grid[(row2 + (x + lx) % g) * c..(row2 + (x + lx) % g + 1) * c];
                    s += a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
                }
            }
            s
        })
        .collect();
    let zero = acf[0];
    acf.iter()
        .map(|v| {
            if zero > 0.0 {
                (v / zero) as f32
            } else if v == &acf[0] {
                1.0
            } else {
                0.0
            }
        })
        .collect()
}

/// The lags' weights: max(0, rho - threshold)^power at the peaks of rho (the largest in their
/// [`PEAK_WINDOW`] neighbourhood) outside the central peak (the cells around lag 0 connected
/// to it through cells above the threshold); 0 elsewhere.
pub fn lag_weights(acf: &[f32], options: &StructureOptions) -> Vec<f32> {
    let g = LAG_GRID as usize;
    let mut central = vec![false; g * g];
    let mut stack = vec![0usize];
    central[0] = true;
    while let Some(i) = stack.pop() {
        let (x, y) = (i % g, i / g);
        for (nx, ny) in [((x + 1) % g, y), ((x + g - 1) % g, y), (x, (y + 1) % g), (x, (y + g - 1) % g)] {
            let j = ny * g + nx;
            if !central[j] && acf[j] > options.threshold {
                central[j] = true;
                stack.push(j);
            }
        }
    }
    let peak = |i: usize| {
        let (x, y) = (i % g, i / g);
        (0..PEAK_WINDOW * PEAK_WINDOW).all(|k| {
            let (dx, dy) = (k % PEAK_WINDOW, k / PEAK_WINDOW);
            let (nx, ny) = ((x + g + dx - PEAK_WINDOW / 2) % g, (y + g + dy - PEAK_WINDOW / 2) % g);
            acf[ny * g + nx] <= acf[i]
        })
    };
    (0..g * g)
        .map(|i| if central[i] || !peak(i) { 0.0 } else { (acf[i] - options.threshold).max(0.0).powf(options.power) })
        .collect()
}

/// Side of the neighbourhood a lag must be the largest rho of to be drawn (cells): only the
/// peaks of rho are lags, not the ridges between them (on bricks, the lags that align the
/// horizontal mortar but not the joints).
pub const PEAK_WINDOW: usize = 5;

/// Walker's alias table of `weights` (all zero: uniform). Vose's construction, deterministic.
pub fn alias_table(weights: &[f32]) -> (Vec<f32>, Vec<u32>) {
    let n = weights.len();
    let total: f64 = weights.iter().map(|&w| w as f64).sum();
    let scaled: Vec<f64> =
        if total > 0.0 { weights.iter().map(|&w| w as f64 * n as f64 / total).collect() } else { vec![1.0; n] };
    let mut prob = vec![1.0f32; n];
    let mut alias: Vec<u32> = (0..n as u32).collect();
    let mut p = scaled.clone();
    let (mut small, mut large): (Vec<usize>, Vec<usize>) = (0..n).partition(|&i| scaled[i] < 1.0);
    while let (Some(&s), Some(&l)) = (small.last(), large.last()) {
        small.pop();
        prob[s] = p[s] as f32;
        alias[s] = l as u32;
        p[l] -= 1.0 - p[s];
        if p[l] < 1.0 {
            large.pop();
            small.push(l);
        }
    }
    for i in small.into_iter().chain(large) {
        prob[i] = 1.0;
    }
    (prob, alias)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn the_alias_table_draws_each_cell_by_its_weight() {
        let mut r = Rng::new(2);
        let weights: Vec<f32> = (0..(LAG_GRID * LAG_GRID)).map(|i| if i % 7 == 0 { r.f32() } else { 0.0 }).collect();
        let (prob, alias) = alias_table(&weights);
        // The probability of each cell under the table equals its normalised weight.
        let n = weights.len();
        let total: f64 = weights.iter().map(|&w| w as f64).sum();
        let mut p = vec![0.0f64; n];
        for k in 0..n {
            p[k] += prob[k] as f64 / n as f64;
            p[alias[k] as usize] += (1.0 - prob[k] as f64) / n as f64;
        }
        for k in 0..n {
            assert!(
                (p[k] - weights[k] as f64 / total).abs() < 1e-6,
                "cell {k}: {} vs {}",
                p[k],
                weights[k] as f64 / total
            );
        }
        // All zero: uniform.
        let (prob, alias) = alias_table(&vec![0.0; n]);
        assert!(prob.iter().all(|&p| p == 1.0) && alias.iter().enumerate().all(|(i, &a)| a == i as u32));
    }

    #[test]
    fn the_autocovariance_peaks_at_a_periodic_layout_and_lags_land_on_it() {
        // Stripes with a period of 1/8 example along x: rho(k/8, y) = 1 for every k and y.
        let (w, h) = (96u32, 80u32);
        let data: Vec<f32> =
            (0..w * h).map(|i| ((i % w) as f32 * std::f32::consts::TAU * 8.0 / w as f32).sin()).collect();
        let plane = FeaturePlane::from_data(w, h, 1, data).unwrap();
        let acf = autocovariance(&plane);
        assert!((acf[0] - 1.0).abs() < 1e-6);
        assert!((acf[8] - 1.0).abs() < 1e-3 && acf[4] < -0.9, "{} {}", acf[8], acf[4]);
        let weights = lag_weights(&acf, &StructureOptions::default());
        // The whole column x = 0 is the central ridge (constant along y); the other peaks carry
        // the weight.
        assert!(weights[0] == 0.0 && weights[LAG_GRID as usize * 5] == 0.0 && weights[8] > 0.0);
        let (prob, alias) = alias_table(&weights);
        // Every lag drawn is one where the example resembles itself, and most are near a period.
        let mut mean = 0.0;
        for v in 0..400 {
            let lag = lag_of(&prob, &alias, IVec2::new(v, -v), 3);
            let r = acf_at(&acf, lag);
            assert!(r > StructureOptions::default().threshold, "lag {lag}: rho {r}");
            mean += r / 400.0;
        }
        assert!(mean > 0.8, "mean rho at the drawn lags {mean}");
        assert_eq!(acf_at(&acf, Vec2::new(1.0 + 8.0 / 64.0, -2.0)), acf[8]);
    }

    #[test]
    fn noise_has_no_structure_and_lags_are_uniform() {
        let mut r = Rng::new(5);
        let plane = FeaturePlane::from_data(64, 64, 2, (0..64 * 64 * 2).map(|_| r.f32()).collect()).unwrap();
        let acf = autocovariance(&plane);
        let weights = lag_weights(&acf, &StructureOptions::default());
        assert!(weights.iter().all(|&w| w == 0.0), "white noise has no lag above the threshold");
        let bad = StructureOptions { threshold: 1.0, ..Default::default() };
        assert!(bad.validate().is_err());
        assert!(StructureOptions { power: 0.0, ..Default::default() }.validate().is_err());
    }
}
