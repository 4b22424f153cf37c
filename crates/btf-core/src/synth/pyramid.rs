//! Prefiltered levels of a plane (a mip pyramid) and trilinear fetches from it.
//!
//! GPU twin: `shaders/pyramid.wgsl`. The levels are appended to the evaluator's one `planes`
//! storage buffer (located by `GpuPyramid`, with a GPU mip chain's sizes: side_r =
//! max(1, side >> r)) and fetched with four taps per level weighted in f32 like every plane
//! fetch, never through a sampler (a sampler's 8-bit weights would break exact parity).
//!
//! Level r groups level-0 texels by [`parent`]: texel x belongs to min(x >> r, side_r - 1), so
//! every level-r texel is the *exact mean* of a 2^r x 2^r window of the example, the last
//! row and column of windows absorbing the remainder when the side is not a power of two (a
//! 400-texel side: 400, 200, 100, 50, 25, 12 (the last window 3 wide at that level), 6, 3, 1).
//! Each level is computed from level 0 directly in f64, so no error accumulates. The same
//! grouping defines the window variances of the histogram method's prefiltered LUT rows, so the
//! two agree at every level.
//!
//! Two filters ([`Filter`]), the two a texture sampler would offer: trilinear (the default:
//! four taps per level, two levels) and nearest (one texel of the nearest level: exact example
//! texels at any sub-texel position, for measurements of the methods without the variance that
//! bilinear resampling of noisy data removes, and for pixel-art textures).
//!
//! Rejected: building each level from the one above with 2x2 boxes (with odd sides the windows
//! are not uniform means of the example any more, and the LUT variances would not match), and
//! full-resolution sliding windows (memory x levels).

use glam::Vec2;

use crate::error::Result;
use crate::model::plane::{Addressing, FeaturePlane, MAX_CHANNELS};

/// Side of level r of a side-`side` plane.
#[inline]
pub fn level_side(side: u32, r: u32) -> u32 {
    (side >> r.min(31)).max(1)
}

/// The level-r texel (along one axis) that level-0 texel `x` belongs to.
#[inline]
pub fn parent(x: u32, r: u32, side: u32) -> u32 {
    (x >> r.min(31)).min(level_side(side, r) - 1)
}

/// Number of levels of a width x height plane: down to 1 x 1.
pub fn level_count(width: u32, height: u32) -> u32 {
    32 - width.max(height).max(1).leading_zeros()
}

/// How a [`Pyramid`] is sampled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Filter {
    /// Bilinear within a level, linear between levels (trilinear).
    #[default]
    Linear,
    /// The texel containing uv, at the nearest level.
    Nearest,
}

impl Filter {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Filter::Linear => "linear",
            Filter::Nearest => "nearest",
        }
    }
}

/// The prefiltered levels of a plane, level 0 first, and how they are sampled.
#[derive(Clone, Debug, PartialEq)]
pub struct Pyramid {
    levels: Vec<FeaturePlane>,
    filter: Filter,
}

impl Pyramid {
    /// The pyramid of `base` (see the module docs).
    pub fn new(base: FeaturePlane) -> Result<Self> {
        Self::weighted(base, None)
    }

    /// The pyramid of `base` with texel weights (one per texel, >= 0): level-r texels are the
    /// weighted means of their windows (the plain mean where a window's weights sum to 0).
    /// Histogram blending weights by how often its placement reads each texel.
    pub fn weighted(base: FeaturePlane, weights: Option<&[f32]>) -> Result<Self> {
        let (w, h, c) = (base.width(), base.height(), base.channels());
        let mut levels = vec![];
        for r in 1..level_count(w, h) {
            let (wr, hr) = (level_side(w, r), level_side(h, r));
            let mut sum = vec![0.0f64; wr as usize * hr as usize * c];
            let mut wsum = vec![0.0f64; wr as usize * hr as usize * c];
            let mut total = vec![0.0f64; wr as usize * hr as usize];
            let mut count = vec![0u32; wr as usize * hr as usize];
            for y in 0..h {
                let yr = parent(y, r, h);
                for x in 0..w {
                    let i = (yr * wr + parent(x, r, w)) as usize;
                    let wt = weights.map_or(1.0, |ws| ws[(y * w + x) as usize] as f64);
                    count[i] += 1;
                    total[i] += wt;
                    for (k, v) in base.texel(x, y).iter().enumerate() {
                        sum[i * c + k] += *v as f64;
                        wsum[i * c + k] += wt * *v as f64;
                    }
                }
            }
            let data = (0..sum.len())
                .map(|k| {
                    let i = k / c;
                    if total[i] > 0.0 { (wsum[k] / total[i]) as f32 } else { (sum[k] / count[i] as f64) as f32 }
                })
                .collect();
            levels.push(FeaturePlane::from_data(wr, hr, c, data)?);
        }
        levels.insert(0, base);
        Ok(Self { levels, filter: Filter::Linear })
    }

    /// The same pyramid sampled with `filter`.
    pub fn with_filter(mut self, filter: Filter) -> Self {
        self.filter = filter;
        self
    }

    /// The filter.
    pub fn filter(&self) -> Filter {
        self.filter
    }

    /// The levels, level 0 (the plane itself) first.
    pub fn levels(&self) -> &[FeaturePlane] {
        &self.levels
    }

    /// Channels per texel.
    pub fn channels(&self) -> usize {
        self.levels[0].channels()
    }

    /// Bytes held by the levels above level 0 (the prefiltered data this pyramid adds).
    pub fn added_bytes(&self) -> u64 {
        self.levels[1..].iter().map(|l| l.data().len() as u64 * 4).sum()
    }

    /// The level of detail for a footprint of `texels` level-0 texels: log2, clamped to the
    /// levels (0 for a point sample or a non-finite footprint); rounded to a whole level for
    /// [`Filter::Nearest`].
    #[inline]
    pub fn lod(&self, texels: f32) -> f32 {
        let l = texels.log2();
        let top = (self.levels.len() - 1) as f32;
        let l = if l > 0.0 { l.min(top) } else { 0.0 };
        match self.filter {
            Filter::Linear => l,
            Filter::Nearest => l.round(),
        }
    }

    /// Trilinear fetch at plane coordinates `uv` (1 = the plane's side at every level) and
    /// level of detail `lod`, into `out[..channels]`.
    #[inline]
    pub fn fetch(&self, uv: Vec2, lod: f32, addressing: Addressing, out: &mut [f32]) {
        if self.filter == Filter::Nearest {
            let p = &self.levels[(lod.round() as usize).min(self.levels.len() - 1)];
            let (w, h) = (p.width() as i32, p.height() as i32);
            let (ix, iy) = ((uv.x * w as f32).floor() as i32, (uv.y * h as f32).floor() as i32);
            let (x, y) = match addressing {
                Addressing::Wrap => (ix.rem_euclid(w), iy.rem_euclid(h)),
                Addressing::Clamp => (ix.clamp(0, w - 1), iy.clamp(0, h - 1)),
            };
            let c = self.channels();
            out[..c].copy_from_slice(p.texel(x as u32, y as u32));
            return;
        }
        let l0 = lod as usize;
        let t = lod - l0 as f32;
        let p0 = &self.levels[l0];
        p0.fetch(&p0.taps(uv, addressing), out);
        if t > 0.0 && l0 + 1 < self.levels.len() {
            let c = self.channels();
            let mut hi = [0.0f32; MAX_CHANNELS];
            let p1 = &self.levels[l0 + 1];
            p1.fetch(&p1.taps(uv, addressing), &mut hi);
            for (o, h) in out[..c].iter_mut().zip(&hi[..c]) {
                *o += t * (h - *o);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_exact_window_means_for_non_power_of_two_sides() {
        let (w, h) = (25u32, 12u32);
        let data: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 101) as f32).collect();
        let base = FeaturePlane::from_data(w, h, 1, data.clone()).unwrap();
        let p = Pyramid::new(base).unwrap();
        assert_eq!(p.levels().len(), 5);
        let sides: Vec<(u32, u32)> = p.levels().iter().map(|l| (l.width(), l.height())).collect();
        assert_eq!(sides, [(25, 12), (12, 6), (6, 3), (3, 1), (1, 1)]);
        for (r, level) in p.levels().iter().enumerate() {
            let r = r as u32;
            for yr in 0..level.height() {
                for xr in 0..level.width() {
                    let (mut s, mut n) = (0.0f64, 0);
                    for y in 0..h {
                        for x in 0..w {
                            if parent(x, r, w) == xr && parent(y, r, h) == yr {
                                s += data[(y * w + x) as usize] as f64;
                                n += 1;
                            }
                        }
                    }
                    let want = (s / n as f64) as f32;
                    assert!((level.texel(xr, yr)[0] - want).abs() < 1e-4, "level {r} ({xr}, {yr})");
                }
            }
        }
        // The top level is the mean of everything.
        let mean = data.iter().map(|&v| v as f64).sum::<f64>() / data.len() as f64;
        assert!((p.levels()[4].texel(0, 0)[0] as f64 - mean).abs() < 1e-4);
    }

    #[test]
    fn lod_and_trilinear_fetch() {
        let base = FeaturePlane::from_data(4, 4, 1, (0..16).map(|i| i as f32).collect()).unwrap();
        let p = Pyramid::new(base).unwrap();
        assert_eq!(p.lod(0.0), 0.0);
        assert_eq!(p.lod(f32::NAN), 0.0);
        assert_eq!(p.lod(2.0), 1.0);
        assert_eq!(p.lod(1e9), 2.0);
        let mut a = [0.0];
        let mut b = [0.0];
        let mut m = [0.0];
        let uv = Vec2::new(0.3, 0.6);
        p.fetch(uv, 1.0, Addressing::Clamp, &mut a);
        p.fetch(uv, 2.0, Addressing::Clamp, &mut b);
        p.fetch(uv, 1.25, Addressing::Clamp, &mut m);
        assert!((m[0] - (0.75 * a[0] + 0.25 * b[0])).abs() < 1e-5);
        assert!((b[0] - 7.5).abs() < 1e-5);
        let n = p.clone().with_filter(Filter::Nearest);
        assert_eq!(n.lod(2.9), 2.0);
        n.fetch(Vec2::new(0.49, 0.26), 0.2, Addressing::Clamp, &mut a);
        assert_eq!(a[0], 5.0, "texel (1, 1)");
        n.fetch(Vec2::new(-0.01, 0.0), 0.0, Addressing::Wrap, &mut a);
        assert_eq!(a[0], 3.0, "wraps to texel (3, 0)");
    }
}
