//! The block encoder's AVX2 twin (`simd.rs` is the AVX-512 one, and its module doc the
//! method): the 16 queries of a block in pairs of ymm registers, for CPUs without AVX-512 (AMD
//! before Zen 4, most desktop Intel parts). The same operations in the same order as `simd.rs`,
//! step for step; AVX-512's mask registers become all-ones lanes and blends (a masked division
//! is the division's lanes kept by the mask, the others replaced), its masked integer add an
//! AND with the mask. So its inputs agree with the scalar encoder's within the same
//! [`ENCODER_TOLERANCE`](super::simd::ENCODER_TOLERANCE).
//!
//! An 8-channel plane's fetch loads each lane's four texels whole (one ymm register each; 16
//! bytes widened by `vcvtph2ps` from a plane's f16 bits, `FeaturePlane::to_f16`), blends them
//! with the lane's broadcast weights, and transposes the two 8 x 8 results (lanes 0..8 and
//! 8..16) into the channel rows; other channel counts gather.
//!
//! The training encoder ([`fill_samples`]) uses the same taps and fetches on training samples
//! (texel centres, precomputed direction codes) and keeps each lane's taps for the backward
//! pass; it runs on every CPU with AVX2 (AVX-512 ones included).

use std::arch::x86_64::*;

use super::simd::{ATAN, block_queries, scalar_positional};
use super::{BlockTaps, NeuralModel, TrainSample};
use crate::model::PositionalFeatures;
use crate::model::Query;
use crate::model::mlp::avx2::{V, load, splat, store, transpose8};
use crate::model::mlp::{Activations, LANES, Lane};
use crate::model::plane::{FeaturePlane, Taps};
use crate::rusinkiewicz::{DEGENERATE_HALF_LENGTH, POLE_SIN_THETA_H};

const _: () = assert!(LANES == 16, "two ymm registers hold one Lane");

/// Whether this CPU runs this encoder (AVX2, FMA and F16C: every AVX2 CPU has the last).
pub(super) fn supported() -> bool {
    std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
        && std::is_x86_feature_detected!("f16c")
}

// A mask is a `V` with all-ones lanes where true.

/// One [`Lane`] of i32.
#[derive(Clone, Copy)]
struct I(__m256i, __m256i);

/// Lane-wise binary operations of [`V`] (or [`I`]) from their ymm intrinsics.
macro_rules! pairwise {
    ($($name:ident: $t:ident = $op:ident;)*) => {$(
        #[target_feature(enable = "avx2")]
        #[inline]
        fn $name(a: $t, b: $t) -> $t {
            $t($op(a.0, b.0), $op(a.1, b.1))
        }
    )*};
}

pairwise! {
    add: V = _mm256_add_ps;
    sub: V = _mm256_sub_ps;
    mul: V = _mm256_mul_ps;
    div: V = _mm256_div_ps;
    min: V = _mm256_min_ps;
    max: V = _mm256_max_ps;
    and: V = _mm256_and_ps;
    xor: V = _mm256_xor_ps;
    iadd: I = _mm256_add_epi32;
    imul: I = _mm256_mullo_epi32;
    imin: I = _mm256_min_epi32;
    imax: I = _mm256_max_epi32;
}

#[target_feature(enable = "avx2")]
#[inline]
fn isplat(x: i32) -> I {
    I(_mm256_set1_epi32(x), _mm256_set1_epi32(x))
}

/// The lanes where `a P b` (an `_CMP_*` predicate), as a mask.
#[target_feature(enable = "avx2")]
#[inline]
fn cmp<const P: i32>(a: V, b: V) -> V {
    V(_mm256_cmp_ps::<P>(a.0, b.0), _mm256_cmp_ps::<P>(a.1, b.1))
}

/// `b` where `mask`, `a` elsewhere (`_mm512_mask_blend_ps(mask, a, b)`).
#[target_feature(enable = "avx2")]
#[inline]
fn blend(mask: V, a: V, b: V) -> V {
    V(_mm256_blendv_ps(a.0, b.0, mask.0), _mm256_blendv_ps(a.1, b.1, mask.1))
}

/// Whether any lane of `mask` is set.
#[target_feature(enable = "avx2")]
#[inline]
fn any(mask: V) -> bool {
    _mm256_movemask_ps(_mm256_or_ps(mask.0, mask.1)) != 0
}

/// |v|.
#[target_feature(enable = "avx2")]
#[inline]
fn abs(v: V) -> V {
    and(v, V(_mm256_castsi256_ps(_mm256_set1_epi32(i32::MAX)), _mm256_castsi256_ps(_mm256_set1_epi32(i32::MAX))))
}

/// -v (the sign bit flipped).
#[target_feature(enable = "avx2")]
#[inline]
fn neg(v: V) -> V {
    xor(v, splat(-0.0))
}

#[target_feature(enable = "avx2")]
#[inline]
fn sqrt(v: V) -> V {
    V(_mm256_sqrt_ps(v.0), _mm256_sqrt_ps(v.1))
}

/// a / b where `mask`, `src` elsewhere (`_mm512_mask_div_ps`).
#[target_feature(enable = "avx2")]
#[inline]
fn mask_div(src: V, mask: V, a: V, b: V) -> V {
    blend(mask, src, div(a, b))
}

/// a / b where `mask`, 0 elsewhere (`_mm512_maskz_div_ps`).
#[target_feature(enable = "avx2")]
#[inline]
fn maskz_div(mask: V, a: V, b: V) -> V {
    and(mask, div(a, b))
}

/// sqrt(x x + y y), summed as `Vec2::length` does.
#[target_feature(enable = "avx2")]
#[inline]
fn length2(x: V, y: V) -> V {
    sqrt(add(mul(x, x), mul(y, y)))
}

/// atan(t) for t in [-1, 1] (the polynomial of `simd.rs`, fused as there).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn atan_unit(t: V) -> V {
    let s = mul(t, t);
    let mut p = splat(ATAN[8]);
    for &c in ATAN[..8].iter().rev() {
        p = V(_mm256_fmadd_ps(p.0, s.0, _mm256_set1_ps(c)), _mm256_fmadd_ps(p.1, s.1, _mm256_set1_ps(c)));
    }
    mul(t, p)
}

/// `hemisphere_to_plane` of the unit vectors with these x, y (the concentric map's inverse).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn hemisphere_to_plane(x: V, y: V) -> (V, V) {
    let r = min(length2(x, y), splat(1.0));
    let x_major = cmp::<_CMP_GE_OQ>(abs(x), abs(y));
    let num = blend(x_major, x, y);
    let den = blend(x_major, y, x);
    let t = maskz_div(cmp::<_CMP_NEQ_OQ>(den, splat(0.0)), num, den);
    // sign(den) r: den's sign bit on r (r >= 0).
    let major = V(
        _mm256_or_ps(r.0, _mm256_and_ps(den.0, splat(-0.0).0)),
        _mm256_or_ps(r.1, _mm256_and_ps(den.1, splat(-0.0).1)),
    );
    let minor = mul(major, mul(splat(4.0 / std::f32::consts::PI), atan_unit(t)));
    let a = blend(x_major, minor, major);
    let b = blend(x_major, major, minor);
    let clamp = |v: V| min(max(v, splat(-1.0)), splat(1.0));
    let half = splat(0.5);
    (add(mul(clamp(a), half), half), add(mul(clamp(b), half), half))
}

/// Bilinear taps of 16 lanes: the four texels' first-feature offsets and their weights.
struct Taps16 {
    offsets: [I; 4],
    weights: [V; 4],
}

impl Taps16 {
    /// The offsets and weights as arrays, `[tap][lane]`.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn per_lane(&self) -> ([[i32; LANES]; 4], [[f32; LANES]; 4]) {
        let mut off = [[0i32; LANES]; 4];
        let mut w = [[0.0f32; LANES]; 4];
        for k in 0..4 {
            let (lo, hi) = off[k].split_at_mut(8);
            // SAFETY: 8 i32 (32 bytes) written to each half, no alignment requirement.
            unsafe {
                _mm256_storeu_si256(lo.as_mut_ptr().cast(), self.offsets[k].0);
                _mm256_storeu_si256(hi.as_mut_ptr().cast(), self.offsets[k].1);
            }
            store(&mut w[k], self.weights[k]);
        }
        (off, w)
    }
}

/// `texel_taps` of 16 lanes (`wrap` for f_U, clamp otherwise), as `simd::taps`.
#[target_feature(enable = "avx2")]
#[inline]
fn taps(plane: &FeaturePlane, u: V, v: V, wrap: bool) -> Taps16 {
    let (w, h) = (plane.width() as i32, plane.height() as i32);
    let half = splat(0.5);
    let px = sub(mul(u, splat(w as f32)), half);
    let py = sub(mul(v, splat(h as f32)), half);
    let fl = |p: V| V(_mm256_floor_ps(p.0), _mm256_floor_ps(p.1));
    let (x0f, y0f) = (fl(px), fl(py));
    let (fx, fy) = (sub(px, x0f), sub(py, y0f));
    let cvt = |p: V| I(_mm256_cvttps_epi32(p.0), _mm256_cvttps_epi32(p.1));
    let (ix, iy) = (cvt(x0f), cvt(y0f));
    let one = isplat(1);
    let clamp = |i: I, n: i32| imin(imax(i, isplat(0)), isplat(n - 1));
    let (x0, x1, y0, y1) = if wrap {
        // x0 = ix mod w for ix >= -1, x1 = (x0 + 1) mod w; clamped after, so that nothing
        // (a NaN fraction: ix = i32::MIN) leaves the plane.
        let wrap0 = |i: I, n: i32| {
            let below =
                |i: __m256i| _mm256_and_si256(_mm256_cmpgt_epi32(_mm256_setzero_si256(), i), _mm256_set1_epi32(n));
            clamp(iadd(i, I(below(i.0), below(i.1))), n)
        };
        let wrap1 = |i0: I, n: i32| {
            let i1 = iadd(i0, one);
            let keep = |i: __m256i| _mm256_andnot_si256(_mm256_cmpeq_epi32(i, _mm256_set1_epi32(n)), i);
            I(keep(i1.0), keep(i1.1))
        };
        let (x0, y0) = (wrap0(ix, w), wrap0(iy, h));
        (x0, wrap1(x0, w), y0, wrap1(y0, h))
    } else {
        (clamp(ix, w), clamp(iadd(ix, one), w), clamp(iy, h), clamp(iadd(iy, one), h))
    };
    let (c, wi) = (isplat(plane.channels() as i32), isplat(w));
    let off = |x: I, y: I| imul(iadd(imul(y, wi), x), c);
    let one_f = splat(1.0);
    let (gx, gy) = (sub(one_f, fx), sub(one_f, fy));
    Taps16 {
        offsets: [off(x0, y0), off(x1, y0), off(x0, y1), off(x1, y1)],
        weights: [mul(gx, gy), mul(fx, gy), mul(gx, fy), mul(fx, fy)],
    }
}

/// The bilinear blend of the taps, every channel, into `rows[..channels]` (summed as
/// `FeaturePlane::fetch`): 8-channel planes by [`fetch8`] (from the plane's f16 bits when it has
/// them), others by gathers.
#[target_feature(enable = "avx2,f16c")]
#[inline]
fn fetch(plane: &FeaturePlane, t: &Taps16, rows: &mut [Lane]) {
    let data = plane.data();
    assert!(data.len() == plane.width() as usize * plane.height() as usize * plane.channels());
    assert!(data.len() <= i32::MAX as usize, "plane offsets must fit i32 for the gathers");
    if plane.channels() == 8 {
        return match plane.f16_bits() {
            Some(bits) => fetch8(|o| texel8_f16(bits, o), t, rows),
            None => fetch8(|o| texel8_f32(data, o), t, rows),
        };
    }
    for (c, row) in rows[..plane.channels()].iter_mut().enumerate() {
        let ci = isplat(c as i32);
        let mut acc = splat(0.0);
        for k in 0..4 {
            let idx = iadd(t.offsets[k], ci);
            // SAFETY: `t` comes from `taps` on this plane (every caller in this file), whose
            // offsets are (y w + x) C with 0 <= x < w, 0 <= y < h (clamped there; w, h >= 1 by
            // `FeaturePlane::check`), plus c < C: below w h C = data.len() (asserted above).
            let v = unsafe {
                V(_mm256_i32gather_ps::<4>(data.as_ptr(), idx.0), _mm256_i32gather_ps::<4>(data.as_ptr(), idx.1))
            };
            acc = add(acc, mul(t.weights[k], v));
        }
        store(row, acc);
    }
}

/// The 8 channels at offset `o` of an 8-channel plane's f32 values, one ymm register (also the
/// AVX-512 encoder's loader).
#[target_feature(enable = "avx")]
#[inline]
pub(super) fn texel8_f32(data: &[f32], o: usize) -> __m256 {
    let s = &data[o..o + 8];
    // SAFETY: `s` is 8 readable f32 (32 bytes), no alignment requirement.
    unsafe { _mm256_loadu_ps(s.as_ptr()) }
}

/// [`texel8_f32`] from the plane's f16 bits: 16 bytes widened exactly by `vcvtph2ps`.
#[target_feature(enable = "avx,f16c")]
#[inline]
pub(super) fn texel8_f16(bits: &[u16], o: usize) -> __m256 {
    let s = &bits[o..o + 8];
    // SAFETY: `s` is 8 readable u16 (16 bytes), no alignment requirement.
    _mm256_cvtph_ps(unsafe { _mm_loadu_si128(s.as_ptr().cast()) })
}

/// [`fetch`] of an 8-channel plane (see the module doc); `texel(o)` loads the 8 channels at
/// data offset `o` (from f32 values or f16 bits: the same numbers).
#[target_feature(enable = "avx2,f16c")]
#[inline]
fn fetch8(texel: impl Fn(usize) -> __m256, t: &Taps16, rows: &mut [Lane]) {
    let (off, w) = t.per_lane();
    for half in 0..2 {
        // z[i]: the 8 channels of lane 8 half + i.
        let mut z = [_mm256_setzero_ps(); 8];
        for (i, zi) in z.iter_mut().enumerate() {
            let l = 8 * half + i;
            for k in 0..4 {
                *zi = _mm256_add_ps(*zi, _mm256_mul_ps(_mm256_set1_ps(w[k][l]), texel(off[k][l] as usize)));
            }
        }
        // The 8 x 8 transpose: output c is channel c of these 8 lanes.
        for (c, v) in transpose8(z).into_iter().enumerate() {
            // SAFETY: each destination is 8 writable f32 (32 bytes) of a row, no alignment
            // requirement.
            unsafe { _mm256_storeu_ps(rows[c][8 * half..].as_mut_ptr(), v) }
        }
    }
}

/// The MLP input rows of one block (`simd::fill_block` in ymm registers); `qs` holds 1..=16
/// queries, a short block repeating its last.
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn fill_block(m: &NeuralModel, source: &dyn PositionalFeatures, qs: &[Query], acts: &mut Activations) {
    let [vx, vy, vz, lx, ly, lz, fu, fv] = block_queries(qs).each_ref().map(|r| load(r));
    let cu = m.config.u_channels;
    let input = acts.input_mut();
    match source.tiled_plane().filter(|_| !m.config.parallax) {
        Some(p) => fetch(p, &taps(p, fu, fv, true), &mut input[..cu]),
        None => scalar_positional(m, source, qs, &mut input[..cu]),
    }
    let (ph, pd) = match (&m.plane_h, &m.plane_d) {
        (Some(ph), Some(pd)) => (ph, pd),
        _ => {
            for (row, v) in input[cu..cu + 4].iter_mut().zip([vx, vy, lx, ly]) {
                store(row, v);
            }
            return;
        }
    };
    // half_diff
    let (sx, sy, sz) = (add(vx, lx), add(vy, ly), add(vz, lz));
    let len = sqrt(add(add(mul(sx, sx), mul(sy, sy)), mul(sz, sz)));
    let ok = cmp::<_CMP_GE_OQ>(len, splat(DEGENERATE_HALF_LENGTH));
    let hx = maskz_div(ok, sx, len);
    let hy = maskz_div(ok, sy, len);
    let hz = mask_div(splat(1.0), ok, sz, len);
    let sin_h = length2(hx, hy);
    let off_pole = cmp::<_CMP_GE_OQ>(sin_h, splat(POLE_SIN_THETA_H));
    let sin_l = length2(lx, ly);
    let lit = cmp::<_CMP_GT_OQ>(sin_l, splat(0.0));
    let cos_phi = mask_div(mask_div(splat(1.0), lit, lx, sin_l), off_pole, hx, sin_h);
    let sin_phi = mask_div(maskz_div(lit, ly, sin_l), off_pole, hy, sin_h);
    // temp = rotate_z(light, cos_phi, -sin_phi); diff = rotate_y(temp, cos_h, -sin_h)
    let (ns_phi, ns_h) = (neg(sin_phi), neg(sin_h));
    let tx = sub(mul(lx, cos_phi), mul(ly, ns_phi));
    let ty = add(mul(lx, ns_phi), mul(ly, cos_phi));
    let dx = add(mul(tx, hz), mul(lz, ns_h));
    let dy = ty;

    let cd = m.config.dir_channels;
    let (au, av) = hemisphere_to_plane(hx, hy);
    fetch(ph, &taps(ph, au, av, false), &mut input[cu..cu + cd]);
    let (bu, bv) = hemisphere_to_plane(dx, dy);
    let rows_d = &mut input[cu + cd..cu + 2 * cd];
    fetch(pd, &taps(pd, bu, bv, false), rows_d);
    let Some(ring) = m.ring_d.as_ref().filter(|_| m.config.pole_blend) else { return };
    let blend_sin = super::pole::pole_blend_sin(m.config.dir_resolution);
    let t = min(div(sin_h, splat(blend_sin)), splat(1.0));
    let w = sub(splat(1.0), mul(mul(t, t), sub(splat(3.0), add(t, t))));
    let blended = cmp::<_CMP_GT_OQ>(w, splat(0.0));
    if !any(blended) {
        return;
    }
    blend_ring(ring, &taps(ring, length2(dx, dy), splat(0.5), false), w, blended, rows_d);
}

/// `rows` = (1 - w) rows + w R where `mask`, R the ring table's fetch at `t` (the operations of
/// `pole::blend_ring`).
#[target_feature(enable = "avx2,f16c")]
#[inline]
fn blend_ring(ring: &FeaturePlane, t: &Taps16, w: V, mask: V, rows: &mut [Lane]) {
    let mut r = [[0.0f32; LANES]; crate::model::plane::MAX_CHANNELS];
    fetch(ring, t, &mut r[..rows.len()]);
    let keep = sub(splat(1.0), w);
    for (row, rc) in rows.iter_mut().zip(&r) {
        let o = load(row);
        store(row, blend(mask, o, add(mul(keep, o), mul(w, load(rc)))));
    }
}

/// Taps of 16 lanes into the per-lane [`Taps`] the backward pass scatters through.
#[target_feature(enable = "avx2")]
#[inline]
fn store_taps(t: &Taps16, out: &mut [Taps; LANES]) {
    let (off, w) = t.per_lane();
    for (l, o) in out.iter_mut().enumerate() {
        // Offsets are within the plane's data (clamped in `taps`): non-negative.
        *o = Taps { offsets: std::array::from_fn(|k| off[k][l] as u32), weights: std::array::from_fn(|k| w[k][l]) };
    }
}

/// The training encoder (`encode_samples`: texel-centre positions and precomputed direction
/// codes, the taps kept in `bt` for the backward pass) over one block of 1..=16 samples (a
/// short block repeating its last), for models without the parallax offset. The same taps and
/// the same sums in the same order as the scalar code, so the same bits (tested).
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn fill_samples(m: &NeuralModel, samples: &[TrainSample], acts: &mut Activations, bt: &mut BlockTaps) {
    let mut q = [[0.0f32; LANES]; 8];
    for l in 0..LANES {
        let s = &samples[l.min(samples.len() - 1)];
        let (a, b, r) = (s.code.a, s.code.b, s.code.ring);
        for (row, v) in q.iter_mut().zip([s.uv.x, s.uv.y, a.x, a.y, b.x, b.y, r.x, r.y]) {
            row[l] = v;
        }
    }
    let [u, v, ax, ay, bx, by, ring_w, ring_y] = q.each_ref().map(|r| load(r));
    let cu = m.config.u_channels;
    let input = acts.input_mut();
    let tu = taps(&m.plane_u, u, v, true);
    store_taps(&tu, &mut bt.u);
    fetch(&m.plane_u, &tu, &mut input[..cu]);
    let (ph, pd) = match (&m.plane_h, &m.plane_d) {
        (Some(ph), Some(pd)) => (ph, pd),
        _ => {
            for (row, v) in input[cu..cu + 4].iter_mut().zip([ax, ay, bx, by]) {
                store(row, v);
            }
            return;
        }
    };
    let cd = m.config.dir_channels;
    let th = taps(ph, ax, ay, false);
    store_taps(&th, &mut bt.h);
    fetch(ph, &th, &mut input[cu..cu + cd]);
    let td = taps(pd, bx, by, false);
    store_taps(&td, &mut bt.d);
    let rows_d = &mut input[cu + cd..cu + 2 * cd];
    fetch(pd, &td, rows_d);
    bt.ring_w = [0.0; LANES];
    let Some(ring) = m.ring_d.as_ref() else { return };
    let blended = cmp::<_CMP_GT_OQ>(ring_w, splat(0.0));
    if !any(blended) {
        return;
    }
    let tr = taps(ring, ring_y, splat(0.5), false);
    store_taps(&tr, &mut bt.ring);
    store(&mut bt.ring_w, and(blended, ring_w));
    blend_ring(ring, &tr, ring_w, blended, rows_d);
}

/// One 8-channel gradient `g` scattered through `t`'s taps into `grad` (a buffer shaped like
/// the plane's data): [`FeaturePlane::scatter_grad`] with the texel's channels in one ymm
/// register, the same `grad += w * g` (a multiply, then an add) per tap, zero weights skipped.
#[target_feature(enable = "avx2")]
#[inline]
fn scatter8(t: &Taps, g: __m256, grad: &mut [f32]) {
    for (&o, &w) in t.offsets.iter().zip(&t.weights) {
        if w == 0.0 {
            continue;
        }
        let dst: &mut [f32; 8] = (&mut grad[o as usize..o as usize + 8]).try_into().expect("invariant: 8 channels");
        // SAFETY: `dst` is 8 readable and writable f32; `loadu` / `storeu` need no alignment.
        unsafe {
            let sum = _mm256_add_ps(_mm256_loadu_ps(dst.as_ptr()), _mm256_mul_ps(_mm256_set1_ps(w), g));
            _mm256_storeu_ps(dst.as_mut_ptr(), sum);
        }
    }
}

/// The training encoder's adjoint for 8-channel planes, models without the parallax offset:
/// the MLP's input gradient `gin` (one row per input, as [`fill_samples`] wrote them: f_U's
/// channels, then f_H's and f_D's when the model has them) of the block's first `n` lanes
/// scattered into `grads` (f_U, f_H, f_D and the ring table's data-shaped buffers) through the
/// taps `bt` kept, the pole blend's share w of f_D's gradient into the ring table's. Each
/// buffer gets the block's lanes in order, tap by tap, with the scalar scatter's operations (a
/// lane's f_D gradient times 1 - w and w), so the same sums to the bit (tested); the buffers
/// are filled one after another (each group of 8 rows transposed 8 x 8, lanes 0..8, then
/// 8..16, so that a lane's channels are one register), which keeps no block-sized array of
/// transposed gradients (its copy was 1.7 % of a training step).
#[target_feature(enable = "avx2")]
pub(super) fn scatter_samples(m: &NeuralModel, n: usize, gin: &[Lane], bt: &BlockTaps, grads: &mut [Vec<f32>; 4]) {
    let dirs = m.plane_h.is_some() && m.plane_d.is_some();
    debug_assert!(m.config.u_channels == 8 && (!dirs || m.config.dir_channels == 8) && !m.config.parallax);
    let groups = if dirs { 3 } else { 1 };
    let n = n.min(LANES);
    // Group by group (f_U, f_H, f_D: each into its own buffers, so every buffer still gets its
    // lanes in order), 8 lanes at a time: cols[k] holds lane 8 h + k's 8 gradients of the group.
    for g in 0..groups {
        for h in 0..n.div_ceil(8) {
            let rows: [__m256; 8] = std::array::from_fn(|c| {
                let lanes: &[f32; 8] = gin[g * 8 + c][8 * h..8 * h + 8].try_into().expect("invariant: 8 lanes");
                // SAFETY: `lanes` is 8 readable f32 and `loadu` has no alignment requirement.
                unsafe { _mm256_loadu_ps(lanes.as_ptr()) }
            });
            // Not `transpose8_rows`: its 128-bit loads measured 0.98x in training here.
            let cols = transpose8(rows);
            for (k, &col) in cols.iter().enumerate().take(n - 8 * h) {
                let l = 8 * h + k;
                match g {
                    0 => scatter8(&bt.u[l], col, &mut grads[0]),
                    1 => scatter8(&bt.h[l], col, &mut grads[1]),
                    _ => {
                        let mut col = col;
                        let w = bt.ring_w[l];
                        if w > 0.0 && m.ring_d.is_some() {
                            scatter8(&bt.ring[l], _mm256_mul_ps(_mm256_set1_ps(w), col), &mut grads[3]);
                            col = _mm256_mul_ps(col, _mm256_set1_ps(1.0 - w));
                        }
                        scatter8(&bt.d[l], col, &mut grads[2]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;
    use crate::model::neural::NeuralConfig;
    use crate::model::plane::texel_centre;
    use crate::{Direction, rng::Rng};

    /// Training samples of every kind the encoder branches on: random pairs, mirror pairs (h at
    /// the pole: the ring blend), grazing pairs; texel centres over the whole plane.
    fn samples(m: &NeuralModel, w: u32, h: u32) -> Vec<TrainSample> {
        let mut r = Rng::new(3);
        let d = |t: f32, p: f32| Direction::from_spherical(t, p).unwrap();
        (0..200)
            .map(|i| {
                let (t, p) = (r.f32() * 1.5, r.f32() * 6.3);
                let (v, l) = match i % 3 {
                    0 => (d(t, p), d(r.f32() * 1.5, r.f32() * 6.3)),
                    1 => (d(t, p), d(t + 0.02 * (r.f32() - 0.5), p + std::f32::consts::PI + 0.02 * r.f32())),
                    _ => (d(1.57, p), d(1.56, p + 3.0)),
                };
                TrainSample {
                    uv: texel_centre(r.below(w), r.below(h), w, h),
                    code: m.direction_code(v, l),
                    slope: glam::Vec2::ZERO,
                    target: Vec3::ZERO,
                }
            })
            .collect()
    }

    #[test]
    fn the_training_encoder_gives_the_scalar_bits_and_taps() {
        if !supported() {
            eprintln!("no AVX2 here: the training encoder is the scalar one");
            return;
        }
        let tp = NeuralConfig::triple_plane();
        let configs = [
            tp.clone(),
            tp.to_builder().pole_blend(true).build().unwrap(),
            tp.to_builder().pole_blend(false).build().unwrap(),
            tp.to_builder().u_channels(5).dir_channels(3).pole_blend(true).build().unwrap(),
            NeuralConfig::neumip(),
        ];
        for (ci, cfg) in configs.into_iter().enumerate() {
            let (w, h) = (16, 12);
            let mut m = NeuralModel::new(cfg, w, h, Vec3::splat(0.3), 4).unwrap();
            let mut rng = Rng::new(ci as u64);
            m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
            m.refresh_ring();
            let (mut a, mut b) = (Activations::new(&m.mlp), Activations::new(&m.mlp));
            let (mut ta, mut tb) = (BlockTaps::default(), BlockTaps::default());
            let mut blended = 0;
            for block in samples(&m, w, h).chunks(LANES) {
                m.encode_samples_scalar(block, &mut a, &mut ta);
                // SAFETY: `supported()` checked AVX2 and FMA.
                unsafe { fill_samples(&m, block, &mut b, &mut tb) };
                let bits = |x: &Activations| -> Vec<Vec<u32>> {
                    x.acts[0].iter().map(|row| row[..block.len()].iter().map(|v| v.to_bits()).collect()).collect()
                };
                assert_eq!(bits(&a), bits(&b), "config {ci}: inputs");
                for l in 0..block.len() {
                    assert_eq!(ta.u[l], tb.u[l], "config {ci} lane {l}: f_U taps");
                    if m.plane_h.is_some() {
                        assert_eq!((ta.h[l], ta.d[l]), (tb.h[l], tb.d[l]), "config {ci} lane {l}: f_H / f_D taps");
                    }
                    assert_eq!(ta.ring_w[l].to_bits(), tb.ring_w[l].to_bits(), "config {ci} lane {l}: ring weight");
                    if ta.ring_w[l] > 0.0 {
                        blended += 1;
                        assert_eq!(ta.ring[l], tb.ring[l], "config {ci} lane {l}: ring taps");
                    }
                }
            }
            if m.ring_d.is_some() {
                assert!(blended > 0, "config {ci}: no sample in the pole blend");
            }
        }
    }

    /// The AVX2 scatter gives the scalar scatter's plane gradients to the bit: the Triple Plane
    /// with and without the pole blend (the ring table's share), NeuMIP-like; whole and short
    /// blocks; texel centres (one weighted f_U tap) and positions between them (four); summed
    /// twice into the same buffers, so onto gradients already there.
    #[test]
    fn the_training_scatter_gives_the_scalar_bits() {
        if !supported() {
            eprintln!("no AVX2 here: the training scatter is the scalar one");
            return;
        }
        let tp = NeuralConfig::triple_plane();
        let configs = [tp.to_builder().pole_blend(true).build().unwrap(), tp, NeuralConfig::neumip()];
        for (ci, cfg) in configs.into_iter().enumerate() {
            let (w, h) = (16, 12);
            let mut m = NeuralModel::new(cfg, w, h, Vec3::splat(0.3), 4).unwrap();
            let mut rng = Rng::new(ci as u64 + 10);
            m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
            m.refresh_ring();
            let mut all = samples(&m, w, h);
            for s in all.iter_mut().skip(1).step_by(2) {
                s.uv += glam::Vec2::new(0.3 / w as f32, -0.2 / h as f32);
            }
            let zeros = || {
                let len = |p: Option<&crate::model::plane::FeaturePlane>| p.map_or(0, |p| p.data().len());
                [
                    vec![0.0f32; m.plane_u.data().len()],
                    vec![0.0; len(m.plane_h.as_ref())],
                    vec![0.0; len(m.plane_d.as_ref())],
                    vec![0.0; len(m.ring_d.as_ref())],
                ]
            };
            let (mut simd, mut scalar) = (zeros(), zeros());
            let mut acts = Activations::new(&m.mlp);
            let mut taps = BlockTaps::default();
            for (b, block) in all.chunks(LANES).enumerate() {
                let block = if b % 3 == 2 { &block[..5] } else { block };
                m.encode_samples_scalar(block, &mut acts, &mut taps);
                let gin: Vec<Lane> = (0..m.mlp.n_in()).map(|_| std::array::from_fn(|_| rng.normal())).collect();
                for _ in 0..2 {
                    // SAFETY: `supported()` checked AVX2.
                    unsafe { scatter_samples(&m, block.len(), &gin, &taps, &mut simd) };
                    m.scatter_samples_scalar(block.len(), &gin, &taps, &mut scalar);
                }
            }
            for (g, (a, b)) in simd.iter().zip(&scalar).enumerate() {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(a), bits(b), "config {ci}: gradient buffer {g}");
                assert_eq!(a.iter().any(|v| *v != 0.0), !a.is_empty(), "config {ci}: buffer {g} received nothing");
            }
        }
    }
}
