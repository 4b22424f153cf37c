//! Feature planes: 2D grids of C-channel features with bilinear fetches and their gradients.
//!
//! Texel (x, y) has its centre at ((x + 0.5) / width, (y + 0.5) / height) in plane coordinates, so
//! a fetch at a texel centre returns that texel exactly. The positional plane f_U wraps (the
//! example is treated as periodic); the direction planes f_H and f_D clamp to the edge.
//! The four taps are weighted in f32 (never hardware filtering), so the GPU twin
//! `shaders/plane.wgsl` gives the same result within float rounding.

use glam::Vec2;

use crate::error::{Error, Result};

/// The plane coordinates of texel (x, y)'s centre in a `width` x `height` grid:
/// ((x + 0.5) / width, (y + 0.5) / height), where a fetch returns the texel exactly.
pub fn texel_centre(x: u32, y: u32, width: u32, height: u32) -> Vec2 {
    Vec2::new((x as f32 + 0.5) / width as f32, (y as f32 + 0.5) / height as f32)
}

/// Bilinear taps of a `width` x `height` grid at plane coordinates `uv` (1 = the grid's side):
/// offsets are texel indices (row-major), weights sum to 1. [`FeaturePlane::taps`] scales the
/// offsets by its channels; per-texel data of any layout (the SH baseline's) indexes by texel.
#[inline]
pub fn texel_taps(width: u32, height: u32, uv: Vec2, addressing: Addressing) -> Taps {
    let (w, h) = (width as i32, height as i32);
    let p = uv * Vec2::new(w as f32, h as f32) - 0.5;
    let p0 = crate::num::floor2(p);
    let f = p - p0;
    let (ix, iy) = (p0.x as i32, p0.y as i32);
    let (x0, x1, y0, y1) = match addressing {
        Addressing::Wrap => {
            let x0 = ix.rem_euclid(w);
            let y0 = iy.rem_euclid(h);
            (x0, (x0 + 1) % w, y0, (y0 + 1) % h)
        }
        Addressing::Clamp => {
            (ix.clamp(0, w - 1), (ix + 1).clamp(0, w - 1), iy.clamp(0, h - 1), (iy + 1).clamp(0, h - 1))
        }
    };
    let off = |x: i32, y: i32| y as u32 * width + x as u32;
    Taps {
        offsets: [off(x0, y0), off(x1, y0), off(x0, y1), off(x1, y1)],
        weights: [(1.0 - f.x) * (1.0 - f.y), f.x * (1.0 - f.y), (1.0 - f.x) * f.y, f.x * f.y],
    }
}

/// How coordinates outside [0, 1) are addressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Addressing {
    /// Periodic (the positional plane).
    Wrap,
    /// Clamp to the edge texel (the direction planes).
    Clamp,
}

impl Addressing {
    /// The code the WGSL fetch takes. Must match `ADDRESSING_WRAP` and `ADDRESSING_CLAMP` in
    /// `shaders/plane.wgsl`.
    pub const fn gpu_code(self) -> u32 {
        match self {
            Addressing::Wrap => 0,
            Addressing::Clamp => 1,
        }
    }
}

/// How the feature planes are stored and read at evaluation: f32 as trained, or binary16
/// ([`FeaturePlane::to_f16`] on the CPU, `btf eval --planes f16`, `btf bench`; on the GPU
/// `btf_gpu::PlanePrecision`, this type, and the generated `plane_value`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum PlanePrecision {
    /// f32 storage, the 4 taps of every fetch weighted in f32: the exact path (the default).
    #[default]
    F32,
    /// Values stored as binary16, arithmetic in f32: half the plane memory traffic, each stored
    /// value moved by at most 2^-11 of itself (on the GPU two per u32, unpacked by
    /// `unpack2x16float`; on the CPU widened by `vcvtph2ps`). Its measured accuracy cost is in
    /// docs/BENCHMARKS.md (`tests/tests/cross/gpu_f16.rs` on the GPU).
    F16,
}

impl PlanePrecision {
    /// `"f32"` or `"f16"` (as `btf bench` prints it).
    pub fn name(self) -> &'static str {
        match self {
            PlanePrecision::F32 => "f32",
            PlanePrecision::F16 => "f16",
        }
    }
}

/// The most features a plane texel may carry.
pub const MAX_CHANNELS: usize = 64;

/// A width x height grid of `channels` f32 features, stored row-major with channels innermost.
///
/// A plane made by [`FeaturePlane::to_f16`] also holds its values as binary16 bits
/// ([`FeaturePlane::f16_bits`]): its f32 values are then exactly the f16 ones, the scalar paths
/// read them, and the block encoders' 8-channel fetch reads the bits (16 bytes per texel instead
/// of 32 through the caches; `vcvtph2ps` widens them exactly, so both give the same features).
/// Any edit through [`FeaturePlane::data_mut`] drops the bits.
#[derive(Clone, Debug, PartialEq)]
pub struct FeaturePlane {
    width: u32,
    height: u32,
    channels: usize,
    data: Vec<f32>,
    half: Option<Vec<u16>>,
}

/// The four texels and weights of one bilinear fetch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Taps {
    /// Offsets of the first feature of each texel in the plane's data.
    pub offsets: [u32; 4],
    /// Bilinear weights, summing to 1.
    pub weights: [f32; 4],
}

impl FeaturePlane {
    /// A zero plane. Errors on zero or oversized dimensions.
    pub fn zeros(width: u32, height: u32, channels: usize) -> Result<Self> {
        Self::check(width, height, channels)?;
        let n = width as usize * height as usize * channels;
        Ok(Self { width, height, channels, data: crate::samples::try_zeroed(n)?, half: None })
    }

    /// A plane around existing data (row-major, channels innermost).
    pub fn from_data(width: u32, height: u32, channels: usize, data: Vec<f32>) -> Result<Self> {
        Self::check(width, height, channels)?;
        if data.len() != width as usize * height as usize * channels {
            return Err(Error::ShapeMismatch(format!("{} values for a {width}x{height}x{channels} plane", data.len())));
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { what: format!("feature plane value #{i}"), value: data[i] });
        }
        Ok(Self { width, height, channels, data, half: None })
    }

    /// This plane with every value rounded to IEEE binary16 (nearest, ties to even: a normal
    /// value moves by at most 2^-11 of itself), holding the f16 bits beside the rounded f32
    /// values (see the type's doc): the CPU twin of the GPU's f16 planes
    /// (`btf_gpu::PlanePrecision::F16`). Errors on a value beyond f16's range (|x| > 65504).
    pub fn to_f16(&self) -> Result<Self> {
        let what = format!("a {}x{}x{} feature plane", self.width, self.height, self.channels);
        let bits = crate::num::f16_bits(&self.data, &what, "keep the planes in f32")?;
        let data = bits.iter().map(|&b| half::f16::from_bits(b).to_f32()).collect();
        Ok(Self { data, half: Some(bits), ..*self })
    }

    /// The values as binary16 bits, when the plane was made by [`FeaturePlane::to_f16`] and not
    /// edited since.
    pub fn f16_bits(&self) -> Option<&[u16]> {
        self.half.as_deref()
    }

    /// Bytes per stored value: 2 with f16 bits, else 4.
    pub fn bytes_per_value(&self) -> usize {
        if self.half.is_some() { 2 } else { 4 }
    }

    fn check(width: u32, height: u32, channels: usize) -> Result<()> {
        if width == 0 || height == 0 || width > 1 << 14 || height > 1 << 14 {
            return Err(Error::InvalidSize(format!("feature plane {width}x{height} (sides 1..=16384)")));
        }
        if channels == 0 || channels > MAX_CHANNELS {
            return Err(Error::InvalidSize(format!("{channels} feature channels (1..={MAX_CHANNELS})")));
        }
        Ok(())
    }

    /// Width in texels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in texels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// Features per texel.
    pub fn channels(&self) -> usize {
        self.channels
    }
    /// The data, row-major, channels innermost.
    pub fn data(&self) -> &[f32] {
        &self.data
    }
    /// The data, mutable. Drops the f16 bits, if any (they would no longer match).
    pub fn data_mut(&mut self) -> &mut [f32] {
        self.half = None;
        &mut self.data
    }

    /// The features of texel (x, y).
    pub fn texel(&self, x: u32, y: u32) -> &[f32] {
        let o = (y as usize * self.width as usize + x as usize) * self.channels;
        &self.data[o..o + self.channels]
    }

    /// Bilinear taps at plane coordinates `uv` (1 = the plane's side).
    #[inline]
    pub fn taps(&self, uv: Vec2, addressing: Addressing) -> Taps {
        let mut t = texel_taps(self.width, self.height, uv, addressing);
        let c = self.channels as u32;
        for o in &mut t.offsets {
            *o *= c;
        }
        t
    }

    /// Writes the bilinear blend of the taps into `out` (length = channels).
    #[inline]
    pub fn fetch(&self, taps: &Taps, out: &mut [f32]) {
        let c = self.channels;
        out[..c].fill(0.0);
        for k in 0..4 {
            let o = taps.offsets[k] as usize;
            let w = taps.weights[k];
            for (dst, src) in out[..c].iter_mut().zip(&self.data[o..o + c]) {
                *dst += w * src;
            }
        }
    }

    /// Channel `c` of the bilinear blend of the taps.
    #[inline]
    pub fn fetch_channel(&self, taps: &Taps, c: usize) -> f32 {
        (0..4).map(|k| taps.weights[k] * self.data[taps.offsets[k] as usize + c]).sum()
    }

    /// The derivative of `grad . fetch(position)` along `dir` (texels), at the taps' position:
    /// the bilinear blend's slope within the tapped cell (piecewise constant across cells).
    #[inline]
    pub fn directional_grad(&self, taps: &Taps, grad: &[f32], dir: Vec2) -> f32 {
        let w = &taps.weights;
        let (fx, fy) = (w[1] + w[3], w[2] + w[3]);
        let t = |k: usize| &self.data[taps.offsets[k] as usize..taps.offsets[k] as usize + self.channels];
        let (t0, t1, t2, t3) = (t(0), t(1), t(2), t(3));
        let mut sum = 0.0;
        for c in 0..self.channels {
            let dx = (1.0 - fy) * (t1[c] - t0[c]) + fy * (t3[c] - t2[c]);
            let dy = (1.0 - fx) * (t2[c] - t0[c]) + fx * (t3[c] - t1[c]);
            sum += grad[c] * (dx * dir.x + dy * dir.y);
        }
        sum
    }

    /// Adds `grad` times the taps' weights into channel `c` of `plane_grad`.
    #[inline]
    pub fn scatter_channel_grad(&self, taps: &Taps, c: usize, grad: f32, plane_grad: &mut [f32]) {
        for k in 0..4 {
            plane_grad[taps.offsets[k] as usize + c] += taps.weights[k] * grad;
        }
    }

    /// Adds the gradient of a fetch (d loss / d features = `grad`) into `plane_grad`, a buffer
    /// shaped like this plane's data.
    ///
    /// A tap of weight 0 is skipped: it would add only zeros (three of the four taps at a
    /// texel centre, where every training sample of f_U lies), so no sum changes but the sign
    /// of a zero, and a non-finite `grad` still reaches the taps that carry the weight.
    #[inline]
    pub fn scatter_grad(&self, taps: &Taps, grad: &[f32], plane_grad: &mut [f32]) {
        let c = self.channels;
        for k in 0..4 {
            let w = taps.weights[k];
            if w == 0.0 {
                continue;
            }
            let o = taps.offsets[k] as usize;
            if c == 8 {
                // The default planes' width as fixed-size arrays: two SSE multiply-adds, no loop.
                let dst: &mut [f32; 8] = (&mut plane_grad[o..o + 8]).try_into().expect("invariant: 8 channels");
                let g: &[f32; 8] = grad[..8].try_into().expect("invariant: 8 channels");
                for (d, g) in dst.iter_mut().zip(g) {
                    *d += w * g;
                }
            } else {
                for (dst, g) in plane_grad[o..o + c].iter_mut().zip(&grad[..c]) {
                    *dst += w * g;
                }
            }
        }
    }
}

/// The widest blur kernel, taps either side of the centre.
pub const MAX_KERNEL_RADIUS: u32 = 1 << 12;

/// Adds to `grad` (the plane's shape) `weight` times the gradient of the plane's roughness,
/// the mean over 4-neighbour texel pairs and channels of (f_i - f_j)^2 (the edges clamp: no
/// pair across them), and returns that roughness. A prior between measured directions for the
/// direction planes: texels that no training pair reaches follow their neighbours.
pub fn roughness_grad(plane: &FeaturePlane, weight: f32, grad: &mut [f32]) -> f64 {
    let (w, h, c) = (plane.width() as usize, plane.height() as usize, plane.channels());
    let pairs = ((w - 1) * h + w * (h - 1)) * c;
    if pairs == 0 {
        return 0.0;
    }
    let scale = 2.0 * weight / pairs as f32;
    let d = plane.data();
    let mut sum = 0.0f64;
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) * c;
            for j in [(x + 1 < w).then(|| i + c), (y + 1 < h).then(|| i + w * c)].into_iter().flatten() {
                for k in 0..c {
                    let e = d[i + k] - d[j + k];
                    sum += (e * e) as f64;
                    grad[i + k] += scale * e;
                    grad[j + k] -= scale * e;
                }
            }
        }
    }
    sum / pairs as f64
}

/// Separable Gaussian blur of a plane's data (standard deviation `sigma` texels, kernel radius
/// ceil(3 sigma)), with the plane's addressing at the borders. The kernel is symmetric, so the
/// same function blurs gradients (the adjoint of a symmetric blur is itself, for wrap; for clamp
/// it is the transpose, applied by [`blur_adjoint`]).
pub fn blur(plane: &FeaturePlane, sigma: f32, addressing: Addressing) -> FeaturePlane {
    let mut out = plane.clone();
    if sigma > 0.0 {
        blur_into(plane, sigma, addressing, &mut Vec::new(), out.data_mut());
    }
    out
}

/// [`blur`] of `plane`'s values into `out` (as long as the plane's data), the first pass's
/// values in `scratch` (resized as needed): what a training step calls every step, so that no
/// plane-sized buffer is allocated (at 400^2 x 8, fresh 5 MB buffers every step cost more in
/// page faults and unmapping than the blur itself). `sigma <= 0` copies.
pub fn blur_into(plane: &FeaturePlane, sigma: f32, addressing: Addressing, scratch: &mut Vec<f32>, out: &mut [f32]) {
    assert_eq!(out.len(), plane.data.len(), "blur_into: the output has the plane's shape");
    if sigma <= 0.0 {
        out.copy_from_slice(&plane.data);
        return;
    }
    let k = gaussian(sigma);
    scratch.resize(plane.data.len(), 0.0);
    let (w, h, c) = (plane.width, plane.height, plane.channels);
    pass(&plane.data, scratch, w, h, c, &k, addressing, true, false);
    pass(scratch, out, w, h, c, &k, addressing, false, false);
}

/// The adjoint (transpose) of [`blur`] applied to a gradient buffer shaped like `plane`.
pub fn blur_adjoint(grad: &[f32], plane: &FeaturePlane, sigma: f32, addressing: Addressing) -> Vec<f32> {
    let mut out = grad.to_vec();
    blur_adjoint_in_place(&mut out, plane, sigma, addressing, &mut Vec::new());
    out
}

/// [`blur_adjoint`] in place, the first pass's values in `scratch` (resized as needed; see
/// [`blur_into`]). `sigma <= 0` leaves `grad` as it is.
pub fn blur_adjoint_in_place(
    grad: &mut [f32],
    plane: &FeaturePlane,
    sigma: f32,
    addressing: Addressing,
    scratch: &mut Vec<f32>,
) {
    assert_eq!(grad.len(), plane.data.len(), "blur_adjoint_in_place: the gradient has the plane's shape");
    if sigma <= 0.0 {
        return;
    }
    let k = gaussian(sigma);
    scratch.resize(grad.len(), 0.0);
    let (w, h, c) = (plane.width, plane.height, plane.channels);
    pass(grad, scratch, w, h, c, &k, addressing, false, true);
    pass(scratch, grad, w, h, c, &k, addressing, true, true);
}

/// The normalised kernel of `sigma`, radius ceil(3 sigma) but at most [`MAX_KERNEL_RADIUS`]
/// (wider kernels only average the planes blurred with it, which are at most 2^14 texels a side,
/// and would take memory and time without bound: a blur of 1e9 texels is a kernel of 6e9 taps).
fn gaussian(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().min(MAX_KERNEL_RADIUS as f32) as i32;
    let mut k: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// For each output index of a 1D pass over `n` samples, its (input index, weight) terms in the
/// order the scatter / gather formulation adds them (so every sum keeps its order and its bits).
fn pass_terms(n: i32, k: &[f32], addressing: Addressing, adjoint: bool) -> Vec<Vec<(usize, f32)>> {
    let r = (k.len() / 2) as i32;
    let map = |i: i32| -> usize {
        (match addressing {
            Addressing::Wrap => i.rem_euclid(n),
            Addressing::Clamp => i.clamp(0, n - 1),
        }) as usize
    };
    let mut terms = vec![Vec::with_capacity(k.len()); n as usize];
    for i in 0..n {
        for (t, &kw) in k.iter().enumerate() {
            let j = map(i + t as i32 - r);
            if adjoint { terms[j].push((i as usize, kw)) } else { terms[i as usize].push((j, kw)) }
        }
    }
    terms
}

/// One 1D pass along x (`horizontal`) or y from `src` into `dst` (same length; overwritten).
/// `adjoint` scatters instead of gathering, which is the transpose for clamped borders (for
/// wrap both coincide). Written as a gather over each output's terms ([`pass_terms`]: the
/// addressing resolved once per pass, not per tap) and run over rows in parallel; the sums are
/// the scatter's, in its order (from 0, one multiply and one add per term).
#[allow(clippy::too_many_arguments, reason = "a private helper with one caller pattern")]
fn pass(
    src: &[f32],
    dst: &mut [f32],
    w: u32,
    h: u32,
    c: usize,
    k: &[f32],
    addressing: Addressing,
    horizontal: bool,
    adjoint: bool,
) {
    use rayon::prelude::*;
    let (w, h) = (w as usize, h as usize);
    let row = w * c;
    debug_assert_eq!(src.len(), dst.len());
    if horizontal {
        let terms = pass_terms(w as i32, k, addressing, adjoint);
        dst.par_chunks_mut(row).zip(src.par_chunks(row)).for_each(|(out, inp)| {
            for (x, t) in terms.iter().enumerate() {
                let o = &mut out[x * c..(x + 1) * c];
                if c == 8 {
                    // The default planes' width as fixed-size arrays: two SSE multiplies and
                    // adds per term, no loop.
                    let o: &mut [f32; 8] = o.try_into().expect("invariant: 8 channels");
                    let mut acc = [0.0f32; 8];
                    for &(from, kw) in t {
                        let s: &[f32; 8] = inp[from * 8..from * 8 + 8].try_into().expect("invariant: 8 channels");
                        for (v, s) in acc.iter_mut().zip(s) {
                            *v += kw * s;
                        }
                    }
                    *o = acc;
                } else {
                    o.fill(0.0);
                    for &(from, kw) in t {
                        for (v, s) in o.iter_mut().zip(&inp[from * c..(from + 1) * c]) {
                            *v += kw * s;
                        }
                    }
                }
            }
        });
    } else {
        let terms = pass_terms(h as i32, k, addressing, adjoint);
        dst.par_chunks_mut(row).enumerate().for_each(|(y, out)| {
            out.fill(0.0);
            for &(from, kw) in &terms[y] {
                for (v, s) in out.iter_mut().zip(&src[from * row..(from + 1) * row]) {
                    *v += kw * s;
                }
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: u32, h: u32, c: usize) -> FeaturePlane {
        let data = (0..w * h).flat_map(|i| (0..c).map(move |ch| (i * 10 + ch as u32) as f32)).collect();
        FeaturePlane::from_data(w, h, c, data).unwrap()
    }

    /// `to_f16` rounds every value to binary16 (within 2^-11 of itself, subnormals within
    /// 2^-25), keeps the bits of exactly those values, halves the bytes per value; an edit or a
    /// blur drops the bits; a value f16 cannot hold is an error naming the plane.
    #[test]
    fn f16_planes_hold_rounded_values_and_their_bits() {
        let mut rng = crate::rng::Rng::new(3);
        let mut values: Vec<f32> = (0..96).map(|_| rng.normal() * 10.0).collect();
        values[..4].copy_from_slice(&[0.0, -0.0, 1e-6, 65504.0]);
        let p = FeaturePlane::from_data(4, 3, 8, values.clone()).unwrap();
        let h = p.to_f16().unwrap();
        assert_eq!((h.width(), h.height(), h.channels(), h.bytes_per_value(), p.bytes_per_value()), (4, 3, 8, 2, 4));
        let bits = h.f16_bits().unwrap();
        for ((&v, &r), &b) in values.iter().zip(h.data()).zip(bits) {
            assert_eq!(half::f16::from_bits(b).to_f32().to_bits(), r.to_bits());
            assert!((v - r).abs() <= (v.abs() * 2f32.powi(-11)).max(2f32.powi(-25)), "{v} -> {r}");
        }
        assert!(h.to_f16().unwrap() == h, "rounding twice changes nothing");
        let mut edited = h.clone();
        edited.data_mut()[0] = 0.5;
        assert!(edited.f16_bits().is_none() && edited.bytes_per_value() == 4);
        assert!(blur(&h, 1.0, Addressing::Wrap).f16_bits().is_none());
        assert!(blur(&h, 0.0, Addressing::Wrap).f16_bits().is_some(), "no blur, the same values");
        values[50] = 7e4;
        let e = FeaturePlane::from_data(4, 3, 8, values).unwrap().to_f16().unwrap_err().to_string();
        assert!(e.contains("index 50") && e.contains("4x3x8 feature plane") && e.contains("65504"), "{e}");
    }

    #[test]
    fn roughness_gradient_matches_finite_differences() {
        let mut rng = crate::rng::Rng::new(12);
        let p = FeaturePlane::from_data(5, 4, 3, (0..60).map(|_| rng.normal()).collect()).unwrap();
        let mut g = vec![0.0f32; 60];
        let r = roughness_grad(&p, 2.0, &mut g);
        let flat = FeaturePlane::from_data(5, 4, 3, vec![0.4; 60]).unwrap();
        assert_eq!(roughness_grad(&flat, 2.0, &mut vec![0.0; 60]), 0.0, "a constant plane is smooth");
        for k in [0, 7, 31, 59] {
            let step = 1e-3;
            let at = |d: f32| {
                let mut q = p.clone();
                q.data_mut()[k] += d;
                2.0 * roughness_grad(&q, 0.0, &mut vec![0.0; 60])
            };
            let fd = (at(step) - at(-step)) / (2.0 * step as f64);
            assert!((fd - g[k] as f64).abs() < 1e-3 * fd.abs().max(1.0), "texel value {k}: {} vs {fd}", g[k]);
        }
        assert!(r > 0.0);
    }

    #[test]
    fn texel_centres_are_exact() {
        let p = ramp(5, 4, 2);
        let mut out = [0.0; 2];
        for y in 0..4 {
            for x in 0..5 {
                let uv = Vec2::new((x as f32 + 0.5) / 5.0, (y as f32 + 0.5) / 4.0);
                for a in [Addressing::Wrap, Addressing::Clamp] {
                    p.fetch(&p.taps(uv, a), &mut out);
                    assert_eq!(&out[..], p.texel(x, y), "({x}, {y}) {a:?}");
                }
            }
        }
    }

    #[test]
    fn wrap_and_clamp_differ_at_the_border() {
        let p = ramp(4, 1, 1);
        let mut out = [0.0];
        p.fetch(&p.taps(Vec2::new(1.0, 0.5), Addressing::Wrap), &mut out);
        assert!((out[0] - 15.0).abs() < 1e-4, "halfway between texel 3 (30) and 0 (0): {}", out[0]);
        p.fetch(&p.taps(Vec2::new(1.0, 0.5), Addressing::Clamp), &mut out);
        assert!((out[0] - 30.0).abs() < 1e-4);
    }

    #[test]
    fn blur_adjoint_is_the_transpose() {
        // <blur(a), b> = <a, blur_adjoint(b)> for both addressings.
        for addr in [Addressing::Wrap, Addressing::Clamp] {
            let a = ramp(7, 5, 2);
            let b = FeaturePlane::from_data(7, 5, 2, (0..70).map(|i| ((i * 37) % 11) as f32).collect()).unwrap();
            let lhs: f64 = blur(&a, 1.3, addr).data().iter().zip(b.data()).map(|(x, y)| (*x * *y) as f64).sum();
            let adj = blur_adjoint(b.data(), &a, 1.3, addr);
            let rhs: f64 = a.data().iter().zip(&adj).map(|(x, y)| (*x * *y) as f64).sum();
            assert!((lhs - rhs).abs() < 1e-6 * lhs.abs().max(1.0), "{addr:?}: {lhs} vs {rhs}");
        }
    }

    #[test]
    fn bad_shapes() {
        assert!(FeaturePlane::zeros(0, 3, 2).is_err());
        assert!(FeaturePlane::zeros(3, 3, 0).is_err());
        assert!(FeaturePlane::from_data(2, 2, 1, vec![0.0; 3]).is_err());
        assert!(FeaturePlane::from_data(1, 1, 1, vec![f32::NAN]).is_err());
    }
}
