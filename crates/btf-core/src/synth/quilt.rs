//! Image quilting (Efros and Freeman 2001): an offline, finite, larger plane, for comparison.
//!
//! No GPU twin for the construction (it is offline); the result is fetched like any plane
//! (`shaders/pyramid.wgsl`).
//!
//! # Construction
//!
//! The output is a grid of nx x ny square blocks of `block` texels, each overlapping its
//! neighbours by `overlap` texels (step = block - overlap), laid in raster order on a *torus*:
//! the last column overlaps the first and the last row the first, so the finished quilt tiles
//! without a seam of its own. For each block:
//!
//! 1. Candidates: every example position (on a grid of stride chosen so that at most
//!    [`QuiltOptions::max_candidates`] are tried) whose block lies wholly inside the example, so
//!    a non-tileable example's border never enters the quilt.
//! 2. Error: the sum of squared differences (all C channels) over the block's texels that are
//!    already filled (its overlaps). A candidate is drawn at random (seeded) among those within
//!    (1 + tolerance) of the best. Candidates are scored in parallel chunks that stop summing
//!    once a candidate exceeds (1 + tolerance) times the chunk's best so far; such a candidate
//!    can never be accepted, so the accepted set (and the result) does not depend on threads.
//! 3. Minimum-error boundary cut: in each overlap strip (left, top, and on the torus right and
//!    bottom), dynamic programming finds the path of least squared difference across the strip;
//!    a texel takes the new block's value only on the new side of every cut through it.
//!
//! # Memory: why the paper calls it impractical at scale
//!
//! The quilt is materialised: side^2 x C floats plus its pyramid (4/3) plus a 4-byte source
//! index per texel (for diagnostics). [`Quilt::memory_for`] gives it for any size; a 15x quilt
//! of a 400 x 400 x 8 example (6000^2, the paper's "6K") needs about 1.6 GB, and it is still
//! finite: beyond it the quilt repeats (with its own period, not the example's).
//!
//! Queries map the infinite plane onto the quilt exactly: the integer part of the texel
//! coordinate is (cell mod Q) * w mod Q in u32 (Q the quilt side in texels), so any distance
//! works.

use glam::Vec2;
use rayon::prelude::*;

use super::pyramid::Pyramid;
use crate::error::{Error, Result};
use crate::model::plane::{Addressing, FeaturePlane};
use crate::position::PlanePoint;
use crate::rng::Rng;

/// Parameters of quilting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuiltOptions {
    /// Side of the quilt in example widths (rounded up to whole blocks). Default 3.
    pub size: f32,
    /// Block side in texels; 0 = a third of the example's shorter side. Default 0.
    pub block: u32,
    /// Overlap in texels; 0 = a sixth of the block (at least 2). Default 0.
    pub overlap: u32,
    /// Candidates within (1 + tolerance) of the best are accepted. Default 0.1 (Efros-Freeman).
    pub tolerance: f32,
    /// At most this many candidate positions per block (the search grid's stride adapts).
    /// Default 4096.
    pub max_candidates: u32,
}

impl Default for QuiltOptions {
    fn default() -> Self {
        Self { size: 3.0, block: 0, overlap: 0, tolerance: 0.1, max_candidates: 4096 }
    }
}

/// The most memory a quilt may take ([`Quilt::memory_for`]): 1 GiB. A quilt is materialised, so
/// its memory grows with the square of its size; a larger one is an error before it is built.
pub const MAX_QUILT_BYTES: u64 = 1 << 30;

impl QuiltOptions {
    /// Checks the ranges that do not depend on the example (the block against the example's
    /// side is checked when the quilt is built).
    pub fn validate(&self) -> Result<()> {
        if !(self.size.is_finite() && self.size > 0.0 && self.size <= 1024.0) {
            return Err(Error::InvalidArgument(format!("quilt size {} outside (0, 1024] example widths", self.size)));
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(Error::InvalidArgument(format!("quilt tolerance {} must be >= 0", self.tolerance)));
        }
        Ok(())
    }
}

/// A quilted plane and where each of its texels came from.
#[derive(Clone, Debug, PartialEq)]
pub struct Quilt {
    pyramid: Pyramid,
    /// Example texel index (y * w + x) of each quilt texel.
    source: Vec<u32>,
    example_width: u32,
    example_height: u32,
    block: u32,
    overlap: u32,
}

impl Quilt {
    /// Quilts `example` (see the module docs). Errors on options out of range or a quilt over
    /// 16384 texels a side.
    pub fn build(example: &FeaturePlane, options: &QuiltOptions, seed: u32) -> Result<Self> {
        let (w, h, c) = (example.width(), example.height(), example.channels());
        let short = w.min(h);
        let block = if options.block == 0 { (short / 3).max(4).min(short) } else { options.block };
        let overlap = if options.overlap == 0 { (block / 6).max(2).min(block / 2) } else { options.overlap };
        if block < 2 || block > short {
            return Err(Error::InvalidArgument(format!(
                "quilt block {block} outside 2..={short} (the example's side)"
            )));
        }
        if overlap == 0 || overlap * 2 > block {
            return Err(Error::InvalidArgument(format!("quilt overlap {overlap} outside 1..={}", block / 2)));
        }
        options.validate()?;
        let step = block - overlap;
        let count = |side: u32| ((options.size as f64 * side as f64 / step as f64).ceil() as u64).max(2);
        let (nx, ny) = (count(w), count(h));
        let (qw, qh) = (nx * step as u64, ny * step as u64);
        let memory = Self::memory_for(qw.min(u32::MAX as u64) as u32, qh.min(u32::MAX as u64) as u32, c);
        if qw > 1 << 14 || qh > 1 << 14 || memory > MAX_QUILT_BYTES {
            return Err(Error::InvalidSize(format!(
                "a quilt of {qw} x {qh} texels would take {memory} bytes (at most 16384 a side and \
                 {MAX_QUILT_BYTES} bytes): ask for a smaller quilt size"
            )));
        }
        let (nx, ny, qw, qh) = (nx as u32, ny as u32, qw as u32, qh as u32);
        let mut quilt = FeaturePlane::zeros(qw, qh, c)?;
        let mut source = vec![0u32; qw as usize * qh as usize];
        let mut filled = vec![false; qw as usize * qh as usize];

        let (span_x, span_y) = (w - block + 1, h - block + 1);
        let max_c = options.max_candidates.max(1) as f64;
        let stride = ((span_x as f64 * span_y as f64 / max_c).sqrt().ceil() as u32).max(1);
        let candidates: Vec<(u32, u32)> = (0..span_y)
            .step_by(stride as usize)
            .flat_map(|y| (0..span_x).step_by(stride as usize).map(move |x| (x, y)))
            .collect();
        let mut rng = Rng::new(seed as u64 ^ 0x0051_7117);
        let ex = example.data();
        let tol = options.tolerance as f64;
        let b = block as usize;
        let o = overlap as usize;
        let s = step as usize;
        let qidx = |x: usize, y: usize| (y % qh as usize) * qw as usize + (x % qw as usize);

        for by in 0..ny as usize {
            for bx in 0..nx as usize {
                let (x0, y0) = (bx * s, by * s);
                // Already filled texels of the block: its overlaps.
                let mut list: Vec<(usize, usize)> = vec![];
                for dy in 0..b {
                    for dx in 0..b {
                        if filled[qidx(x0 + dx, y0 + dy)] {
                            list.push((dx, dy));
                        }
                    }
                }
                let old: Vec<f32> = list
                    .iter()
                    .flat_map(|&(dx, dy)| {
                        quilt.texel(((x0 + dx) % qw as usize) as u32, ((y0 + dy) % qh as usize) as u32).to_vec()
                    })
                    .collect();
                let (cx, cy) = if list.is_empty() {
                    candidates[rng.below(candidates.len() as u32) as usize]
                } else {
                    let ssd = |x: u32, y: u32, limit: f64| -> f64 {
                        let mut e = 0.0f64;
                        for (j, &(dx, dy)) in list.iter().enumerate() {
                            let base = ((y as usize + dy) * w as usize + x as usize + dx) * c;
                            let mut t = 0.0f32;
                            for ch in 0..c {
                                let d = ex[base + ch] - old[j * c + ch];
                                t += d * d;
                            }
                            e += t as f64;
                            if j % 64 == 63 && e > limit {
                                return e;
                            }
                        }
                        e
                    };
                    let errors: Vec<f64> = candidates
                        .par_chunks(32)
                        .flat_map_iter(|chunk| {
                            let mut best = f64::INFINITY;
                            chunk.iter().map(move |&(x, y)| {
                                let e = ssd(x, y, best * (1.0 + tol));
                                best = best.min(e);
                                e
                            })
                        })
                        .collect();
                    let min = errors.iter().cloned().fold(f64::INFINITY, f64::min);
                    let accepted: Vec<usize> = (0..errors.len()).filter(|&i| errors[i] <= min * (1.0 + tol)).collect();
                    candidates[accepted[rng.below(accepted.len() as u32) as usize]]
                };
                let (cx, cy) = (cx as usize, cy as usize);
                let new_at = |dx: usize, dy: usize| {
                    let i = ((cy + dy) * w as usize + cx + dx) * c;
                    &ex[i..i + c]
                };
                let err = |dx: usize, dy: usize| -> f64 {
                    let q = quilt.texel(((x0 + dx) % qw as usize) as u32, ((y0 + dy) % qh as usize) as u32);
                    q.iter().zip(new_at(dx, dy)).map(|(a, b)| ((a - b) * (a - b)) as f64).sum()
                };
                let left = (bx > 0).then(|| min_cut(b, o, |row, col| err(col, row)));
                let right = (bx == nx as usize - 1).then(|| min_cut(b, o, |row, col| err(s + col, row)));
                let top = (by > 0).then(|| min_cut(b, o, err));
                let bottom = (by == ny as usize - 1).then(|| min_cut(b, o, |col, row| err(col, s + row)));
                for dy in 0..b {
                    for dx in 0..b {
                        let q = qidx(x0 + dx, y0 + dy);
                        let take = if !filled[q] {
                            true
                        } else {
                            let mut any = false;
                            let mut keep_new = true;
                            if let Some(cut) = &left
                                && dx < o
                            {
                                any = true;
                                keep_new &= dx >= cut[dy];
                            }
                            if let Some(cut) = &right
                                && dx >= s
                            {
                                any = true;
                                keep_new &= dx - s <= cut[dy];
                            }
                            if let Some(cut) = &top
                                && dy < o
                            {
                                any = true;
                                keep_new &= dy >= cut[dx];
                            }
                            if let Some(cut) = &bottom
                                && dy >= s
                            {
                                any = true;
                                keep_new &= dy - s <= cut[dx];
                            }
                            any && keep_new
                        };
                        if take {
                            let v = new_at(dx, dy).to_vec();
                            quilt.data_mut()[q * c..(q + 1) * c].copy_from_slice(&v);
                            source[q] = ((cy + dy) * w as usize + cx + dx) as u32;
                            filled[q] = true;
                        }
                    }
                }
            }
        }
        debug_assert!(filled.iter().all(|&f| f), "invariant: blocks cover the torus");
        Ok(Self { pyramid: Pyramid::new(quilt)?, source, example_width: w, example_height: h, block, overlap })
    }

    /// The same quilt sampled through `filter`.
    pub fn with_filter(mut self, filter: super::pyramid::Filter) -> Self {
        self.pyramid = self.pyramid.with_filter(filter);
        self
    }

    /// The quilted plane.
    pub fn plane(&self) -> &FeaturePlane {
        &self.pyramid.levels()[0]
    }

    /// The example texel index (y * width + x) each quilt texel was copied from.
    pub fn source(&self) -> &[u32] {
        &self.source
    }

    /// Block side and overlap, texels.
    pub fn block_and_overlap(&self) -> (u32, u32) {
        (self.block, self.overlap)
    }

    /// Bytes held: the quilt, its pyramid and the source indices.
    pub fn bytes(&self) -> u64 {
        let p = self.plane();
        p.data().len() as u64 * 4 + self.pyramid.added_bytes() + self.source.len() as u64 * 4
    }

    /// Bytes a quilt of `width` x `height` texels with `channels` features needs (plane,
    /// pyramid, source indices): 4 C (1 + 1/3) + 4 bytes per texel.
    pub fn memory_for(width: u32, height: u32, channels: usize) -> u64 {
        let n = width as u64 * height as u64;
        n * channels as u64 * 4 * 4 / 3 + n * 4
    }

    /// The quilt texel coordinates of `pos` (example widths), integer part exact at any distance.
    #[inline]
    fn texel_coord(&self, pos: PlanePoint) -> Vec2 {
        let p = self.plane();
        let (qw, qh) = (p.width(), p.height());
        let (w, h) = (self.example_width, self.example_height);
        let ix = ((pos.cell.x.rem_euclid(qw as i32) as u32) * w) % qw;
        let iy = ((pos.cell.y.rem_euclid(qh as i32) as u32) * h) % qh;
        Vec2::new(ix as f32 + pos.frac.x * w as f32, iy as f32 + pos.frac.y * h as f32)
    }

    /// The quilt at `pos` (footprint in example widths) into `out[..channels]`.
    #[inline]
    pub fn fetch(&self, pos: PlanePoint, footprint: f32, out: &mut [f32]) {
        let p = self.plane();
        let t = self.texel_coord(pos);
        let uv = Vec2::new(t.x / p.width() as f32, t.y / p.height() as f32);
        let lod = self.pyramid.lod(footprint * self.example_width.max(self.example_height) as f32);
        self.pyramid.fetch(uv, lod, Addressing::Wrap, out);
    }

    /// The example uv that the quilt texel nearest to `pos` was copied from.
    pub fn source_uv(&self, pos: PlanePoint) -> Vec2 {
        let p = self.plane();
        let t = self.texel_coord(pos);
        let x = (t.x.floor() as i64).rem_euclid(p.width() as i64) as usize;
        let y = (t.y.floor() as i64).rem_euclid(p.height() as i64) as usize;
        let s = self.source[y * p.width() as usize + x];
        let (sx, sy) = (s % self.example_width, s / self.example_width);
        Vec2::new((sx as f32 + 0.5) / self.example_width as f32, (sy as f32 + 0.5) / self.example_height as f32)
    }
}

/// The minimum-error path across a strip `len` long and `width` wide: for each position along
/// it (0..len), the index across (0..width) where the path passes. `err(along, across)`.
fn min_cut(len: usize, width: usize, err: impl Fn(usize, usize) -> f64) -> Vec<usize> {
    let mut cost = vec![0.0f64; len * width];
    for i in 0..len {
        for j in 0..width {
            let e = err(i, j);
            cost[i * width + j] = if i == 0 {
                e
            } else {
                let lo = j.saturating_sub(1);
                let hi = (j + 1).min(width - 1);
                e + (lo..=hi).map(|k| cost[(i - 1) * width + k]).fold(f64::INFINITY, f64::min)
            };
        }
    }
    let mut path = vec![0usize; len];
    let last = &cost[(len - 1) * width..];
    let mut j = (0..width).min_by(|&a, &b| last[a].total_cmp(&last[b])).expect("invariant: width > 0");
    path[len - 1] = j;
    for i in (0..len - 1).rev() {
        let lo = j.saturating_sub(1);
        let hi = (j + 1).min(width - 1);
        j = (lo..=hi).min_by(|&a, &b| cost[i * width + a].total_cmp(&cost[i * width + b])).expect("invariant");
        path[i] = j;
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_cut_follows_the_valley() {
        // Zero error along column 2 of a 5-wide strip, high elsewhere.
        let cut = min_cut(10, 5, |_, j| if j == 2 { 0.0 } else { 1.0 });
        assert_eq!(cut, vec![2; 10]);
        // A diagonal valley is followed one step per row.
        let cut = min_cut(4, 4, |i, j| if i == j { 0.0 } else { 1.0 });
        assert_eq!(cut, vec![0, 1, 2, 3]);
    }

    #[test]
    fn quilt_copies_example_texels_and_is_deterministic() {
        let mut r = Rng::new(5);
        let data: Vec<f32> = (0..40 * 40 * 2).map(|_| r.f32()).collect();
        let ex = FeaturePlane::from_data(40, 40, 2, data).unwrap();
        let o = QuiltOptions { size: 2.0, ..Default::default() };
        let q = Quilt::build(&ex, &o, 1).unwrap();
        let p = q.plane();
        assert_eq!(q.block_and_overlap(), (13, 2));
        assert!(p.width() >= 80 && p.width().is_multiple_of(11), "{}", p.width());
        for y in 0..p.height() {
            for x in 0..p.width() {
                let s = q.source()[(y * p.width() + x) as usize];
                assert_eq!(p.texel(x, y), ex.texel(s % 40, s / 40), "quilt texel ({x}, {y}) is a copy");
            }
        }
        assert_eq!(q, Quilt::build(&ex, &o, 1).unwrap());
        assert_ne!(q.source(), Quilt::build(&ex, &o, 2).unwrap().source());
        let m = Quilt::memory_for(p.width(), p.height(), 2) as f64;
        assert!((q.bytes() as f64 / m - 1.0).abs() < 0.05, "{} bytes vs the estimate {m}", q.bytes());
        assert!(Quilt::build(&ex, &QuiltOptions { block: 41, ..o }, 1).is_err());
        assert!(Quilt::build(&ex, &QuiltOptions { overlap: 7, block: 12, ..o }, 1).is_err());
        assert!(Quilt::build(&ex, &QuiltOptions { size: 1e6, ..o }, 1).is_err());
    }
}
