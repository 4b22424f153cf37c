//! Integer hashing and lattice noise for the procedural materials.
//!
//! Everything here is a pure function of integer lattice coordinates and a 32-bit seed, mixed
//! with Chris Wellons' `lowbias32` finaliser (an xorshift-multiply avalanche with a measured bias
//! of about 0.17 for 32-bit inputs). No `rand`, no wall clock, no `sin()` hash (which breaks at
//! large coordinates and differs between GPUs), so a seed gives the same field on every machine
//! and, later, in WGSL.
//!
//! A [`Lattice`] is one grid of cells (possibly anisotropic, possibly periodic). Periodicity
//! (for tileable fields) comes from wrapping the integer cell coordinates before hashing: the
//! cell count per period is snapped to an integer, so a noise of nominal cell size `c` gets the
//! nearest size that divides the period.

use glam::Vec2;

/// `lowbias32` (Wellons, "Hash function prospector"): a bijective 32-bit avalanche.
#[inline]
pub(crate) fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Hash of an integer lattice point and a seed. Each coordinate passes through its own
/// avalanche round, so neighbouring points and neighbouring seeds are uncorrelated.
#[inline]
pub(crate) fn hash2(ix: i32, iy: i32, seed: u32) -> u32 {
    mix32((ix as u32).wrapping_add(mix32((iy as u32).wrapping_add(mix32(seed)))))
}

/// The top 24 bits of a hash as a float in [0, 1).
#[inline]
pub(crate) fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// A further independent value in [0, 1) from a hash (`k` picks which).
#[inline]
pub(crate) fn unit_k(h: u32, k: u32) -> f32 {
    unit(mix32(h ^ k.wrapping_mul(0x9e37_79b9)))
}

/// A 32-bit seed for one use (`tag`) of a 64-bit user seed (SplitMix64 finaliser, folded).
pub(crate) fn derive_seed(seed: u64, tag: u32) -> u32 {
    let mut z = seed ^ (tag as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z ^ (z >> 32)) as u32
}

/// Quintic fade 6t^5 - 15t^4 + 10t^3 (C2 at the cell borders).
#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Hermite smoothstep of `x` between `e0` and `e1` (either order).
#[inline]
pub(crate) fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A cell length that divides `period` texels: the nearest integer count of cells of nominal
/// length `len` per period (at least one), or `len` itself when there is no period.
pub(crate) fn snap_length(len: f32, period: Option<u32>) -> f32 {
    match period {
        Some(n) => {
            let count = (n as f32 / len).round().max(1.0);
            n as f32 / count
        }
        None => len,
    }
}

/// The result of a cellular (Worley) query.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Cell {
    /// Distance to the nearest feature point, texels.
    pub(crate) f1: f32,
    /// Distance to the second nearest feature point, texels.
    pub(crate) f2: f32,
    /// Hash of the nearest feature's (wrapped) cell.
    pub(crate) id: u32,
}

/// One lattice of cells over the texel plane.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Lattice {
    /// Cells per texel along x and y.
    freq: Vec2,
    /// Cells per period along x and y; 0 means not periodic.
    wrap: [i32; 2],
    seed: u32,
}

impl Lattice {
    /// Cells of nominal size `cell` texels (per axis); with `period` the counts per period are
    /// snapped to integers so that the lattice repeats every `period` texels.
    pub(crate) fn new(cell: Vec2, period: Option<u32>, seed: u32) -> Self {
        match period {
            Some(n) => {
                let kx = (n as f32 / cell.x).round().max(1.0);
                let ky = (n as f32 / cell.y).round().max(1.0);
                Self { freq: Vec2::new(kx, ky) / n as f32, wrap: [kx as i32, ky as i32], seed }
            }
            None => Self { freq: cell.recip(), wrap: [0, 0], seed },
        }
    }

    /// Isotropic cells of `cell` texels.
    pub(crate) fn square(cell: f32, period: Option<u32>, seed: u32) -> Self {
        Self::new(Vec2::splat(cell), period, seed)
    }

    /// The same lattice with cells 2^-k as large (the k-th fBm octave) and a derived seed.
    fn octave(&self, k: u32) -> Self {
        let s = (1u32 << k) as f32;
        Self {
            freq: self.freq * s,
            wrap: [self.wrap[0] << k, self.wrap[1] << k],
            seed: mix32(self.seed.wrapping_add(k.wrapping_mul(0x68e3_1da4))),
        }
    }

    /// Wraps integer cell coordinates into the period.
    #[inline]
    fn wrapped(&self, ix: i32, iy: i32) -> (i32, i32) {
        let x = if self.wrap[0] > 0 { ix.rem_euclid(self.wrap[0]) } else { ix };
        let y = if self.wrap[1] > 0 { iy.rem_euclid(self.wrap[1]) } else { iy };
        (x, y)
    }

    #[inline]
    fn hash(&self, ix: i32, iy: i32) -> u32 {
        let (x, y) = self.wrapped(ix, iy);
        hash2(x, y, self.seed)
    }

    /// Cell coordinates and the position inside the cell, in cell units.
    #[inline]
    fn locate(&self, p: Vec2) -> (i32, i32, Vec2) {
        let q = p * self.freq;
        let f = crate::num::floor2(q);
        (f.x as i32, f.y as i32, q - f)
    }

    /// Value noise in [-1, 1] (hashed lattice values, quintic interpolation).
    pub(crate) fn value(&self, p: Vec2) -> f32 {
        let (ix, iy, f) = self.locate(p);
        let v = |dx: i32, dy: i32| unit(self.hash(ix + dx, iy + dy)) * 2.0 - 1.0;
        let (u, w) = (fade(f.x), fade(f.y));
        let a = v(0, 0) + (v(1, 0) - v(0, 0)) * u;
        let b = v(0, 1) + (v(1, 1) - v(0, 1)) * u;
        a + (b - a) * w
    }

    /// Gradient (Perlin-style) noise, roughly in [-1, 1], zero at lattice points.
    pub(crate) fn gradient(&self, p: Vec2) -> f32 {
        let (ix, iy, f) = self.locate(p);
        let g = |dx: i32, dy: i32| {
            let a = unit(self.hash(ix + dx, iy + dy)) * std::f32::consts::TAU;
            let (s, c) = a.sin_cos();
            let d = f - Vec2::new(dx as f32, dy as f32);
            c * d.x + s * d.y
        };
        let (u, w) = (fade(f.x), fade(f.y));
        let a = g(0, 0) + (g(1, 0) - g(0, 0)) * u;
        let b = g(0, 1) + (g(1, 1) - g(0, 1)) * u;
        // The 2D Perlin range is [-sqrt(1/2), sqrt(1/2)]; scale to about [-1, 1].
        (a + (b - a) * w) * std::f32::consts::SQRT_2
    }

    /// Fractional Brownian motion of gradient noise: `octaves` octaves, each with cells half as
    /// large and amplitude `gain` times the previous, normalised by the sum of amplitudes.
    pub(crate) fn fbm(&self, p: Vec2, octaves: u32, gain: f32) -> f32 {
        let (mut sum, mut amp, mut norm) = (0.0, 1.0, 0.0);
        for k in 0..octaves {
            sum += amp * self.octave(k).gradient(p);
            norm += amp;
            amp *= gain;
        }
        if norm > 0.0 { sum / norm } else { 0.0 }
    }

    /// The jittered feature point of cell (ix, iy) in texels, and the cell's hash.
    #[inline]
    fn feature(&self, ix: i32, iy: i32, jitter: f32) -> (Vec2, u32) {
        let h = self.hash(ix, iy);
        let j = Vec2::new(unit_k(h, 1), unit_k(h, 2)) - 0.5;
        let c = (Vec2::new(ix as f32, iy as f32) + 0.5 + j * jitter) / self.freq;
        (c, h)
    }

    /// The feature points (texels) and hashes of the 3 x 3 cells around `p`; `jitter` in [0, 1]
    /// is how far a point may leave its cell centre (1 = anywhere in the cell).
    pub(crate) fn features(&self, p: Vec2, jitter: f32) -> [(Vec2, u32); 9] {
        let (ix, iy, _) = self.locate(p);
        let mut out = [(Vec2::ZERO, 0); 9];
        let mut k = 0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                out[k] = self.feature(ix + dx, iy + dy, jitter);
                k += 1;
            }
        }
        out
    }

    /// Cellular (Worley) noise: the two nearest feature distances in texels and the nearest id.
    pub(crate) fn worley(&self, p: Vec2, jitter: f32) -> Cell {
        let mut best = Cell { f1: f32::MAX, f2: f32::MAX, id: 0 };
        for (c, h) in self.features(p, jitter) {
            let d = p.distance(c);
            if d < best.f1 {
                best.f2 = best.f1;
                best.f1 = d;
                best.id = h;
            } else if d < best.f2 {
                best.f2 = d;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Noise values may overshoot their nominal [-1, 1] by this much (unitless): the gradient
    /// noise scale factor sqrt(2) maps its exact 2D bound sqrt(1/2) onto 1, and rounding adds a
    /// few ulps.
    const RANGE_SLACK: f32 = 1e-4;

    #[test]
    fn noises_stay_in_range_and_are_seeded() {
        let a = Lattice::square(5.0, None, 1);
        let b = Lattice::square(5.0, None, 2);
        let mut differs = 0;
        for i in 0..400 {
            let p = Vec2::new(i as f32 * 0.37 - 50.0, i as f32 * 0.91 - 123.0);
            for v in [a.value(p), a.gradient(p), a.fbm(p, 5, 0.5)] {
                assert!(v.abs() <= 1.0 + RANGE_SLACK, "noise {v} at {p}");
            }
            if a.value(p) != b.value(p) {
                differs += 1;
            }
        }
        assert!(differs > 390, "seeds 1 and 2 agree at {} of 400 points", 400 - differs);
    }

    /// Largest difference of fBm values one period apart (noise units): the hashed corners repeat
    /// exactly; the fractional cell position of p and p + period rounds differently, by a few
    /// ulps of coordinates up to about 80 texels.
    const PERIODIC_VALUE_TOLERANCE: f32 = 1e-4;
    /// The same for Worley distances (texels): a distance of a few texels carries the rounding
    /// of both the point and the feature position.
    const PERIODIC_DISTANCE_TOLERANCE: f32 = 1e-3;

    #[test]
    fn periodic_lattices_repeat() {
        let n = 37;
        let l = Lattice::new(Vec2::new(6.0, 2.5), Some(n), 9);
        for i in 0..50 {
            let p = Vec2::new(i as f32 * 0.75, i as f32 * 0.5);
            let q = p + Vec2::new(n as f32, -(n as f32));
            assert!((l.fbm(p, 4, 0.5) - l.fbm(q, 4, 0.5)).abs() < PERIODIC_VALUE_TOLERANCE);
            assert!((l.worley(p, 0.8).f1 - l.worley(q, 0.8).f1).abs() < PERIODIC_DISTANCE_TOLERANCE);
        }
        assert_eq!(snap_length(7.0, Some(40)), 40.0 / 6.0);
        assert_eq!(snap_length(7.0, None), 7.0);
    }
}
