//! The neural query's encoder over a block of [`LANES`] queries in AVX-512 registers: the twin
//! of the scalar encoder (`NeuralModel::fill_block`: `positional_features`, `direction_code`,
//! `encode_directions`), one lane per query, step for step.
//!
//! - Rusinkiewicz (`half_diff`, the pole rule included), the pole blend's ring weight and ring
//!   coordinate, as in `rusinkiewicz.rs` and `pole.rs`, with the same roundings (no fused
//!   multiply-adds), masks where the scalar code branches.
//! - The concentric map without a scalar `atan2`: in the sector where |x| >= |y| the square's
//!   coordinates are sign(x) r (1, (4 / pi) atan(y / x)), in the other sign(y) r
//!   ((4 / pi) atan(x / y), 1), the same map as `disk_to_square`'s four sectors; atan on
//!   [-1, 1] by an odd polynomial of degree 17 (least-squares minimax fit, at most 1.0e-7 rad
//!   from atan in f32, libm's `atan2f` is within one ulp, 6e-8 at pi/4).
//! - Bilinear taps (`texel_taps`: clamp for f_H / f_D and the ring table, wrap for f_U, whose
//!   query fractions are in [0, 1)) and the fetches, summed in the scalar fetch's order: an
//!   8-channel plane (the paper's) by whole-texel loads and a transpose (`fetch8`; a plane's
//!   f16 bits, `FeaturePlane::to_f16`, by 16-byte loads widened by `vcvtph2ps`), others by
//!   gathers. Texel coordinates are clamped into the plane first, so no input (NaN included)
//!   reads outside it.
//!
//! Where the positional source is not a tiled plane (a synthesis method) or the model has the
//! parallax offset, the positional features come from the scalar `positional_features` per
//! lane; the directions are encoded here either way. Inputs agree with the scalar encoder's to
//! within [`ENCODER_TOLERANCE`]: everything but the concentric map is the same operations, and
//! there the scalar code's angle (atan2 up to 2 pi, then phi - pi and the like: one ulp of pi
//! is 2.4e-7) differs from the polynomial's atan(y / x) by up to ~7e-7 of a plane coordinate.

use std::arch::x86_64::*;

use super::NeuralModel;
use super::simd_avx2::{texel8_f16, texel8_f32};
use crate::model::mlp::{Activations, LANES, Lane};
use crate::model::plane::FeaturePlane;
use crate::model::{PositionalFeatures, Query};
use crate::rusinkiewicz::{DEGENERATE_HALF_LENGTH, POLE_SIN_THETA_H};

use crate::model::mlp::{load_lane as load, store_lane as store};

const _: () = assert!(LANES == 16, "one zmm register holds one Lane");

/// How far the block encoder's MLP inputs may be from the scalar encoder's, absolute, for
/// features of order 1 on planes of up to 64 texels a side: up to 7e-7 of a plane coordinate
/// (see the module doc) times the side (64) times the plane's slope (a few units per texel);
/// measured 4.3e-5 on 12 x 16 texel N(0, 1) planes. Larger direction planes (up to 1024 a side)
/// scale the difference with their side.
pub const ENCODER_TOLERANCE: f32 = 1e-4;

/// Whether this CPU runs the block encoder (AVX-512F, FMA and F16C, which every AVX-512 CPU
/// has).
pub fn supported() -> bool {
    std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("fma")
        && std::is_x86_feature_detected!("f16c")
}

/// Coefficients of atan(t) / t as a polynomial in t^2 on [0, 1] (lowest first).
pub(super) const ATAN: [f32; 9] = [
    1.0,
    -0.333_330_93,
    0.199_930_49,
    -0.142_071_05,
    0.106_545_9,
    -0.075_335_264,
    0.043_037_955,
    -0.016_282_322,
    0.002_903_422,
];

#[target_feature(enable = "avx512f")]
#[inline]
fn splat(x: f32) -> __m512 {
    _mm512_set1_ps(x)
}

/// sqrt(x x + y y), summed as `Vec2::length` does.
#[target_feature(enable = "avx512f")]
#[inline]
fn length2(x: __m512, y: __m512) -> __m512 {
    _mm512_sqrt_ps(_mm512_add_ps(_mm512_mul_ps(x, x), _mm512_mul_ps(y, y)))
}

/// atan(t) for t in [-1, 1].
#[target_feature(enable = "avx512f,fma")]
#[inline]
fn atan_unit(t: __m512) -> __m512 {
    let s = _mm512_mul_ps(t, t);
    let mut p = splat(ATAN[8]);
    for &c in ATAN[..8].iter().rev() {
        p = _mm512_fmadd_ps(p, s, splat(c));
    }
    _mm512_mul_ps(t, p)
}

/// `hemisphere_to_plane` of the unit vectors with these x, y (the concentric map's inverse).
#[target_feature(enable = "avx512f,fma")]
#[inline]
fn hemisphere_to_plane(x: __m512, y: __m512) -> (__m512, __m512) {
    let r = _mm512_min_ps(length2(x, y), splat(1.0));
    let (ax, ay) = (_mm512_abs_ps(x), _mm512_abs_ps(y));
    let x_major = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(ax, ay);
    let num = _mm512_mask_blend_ps(x_major, x, y);
    let den = _mm512_mask_blend_ps(x_major, y, x);
    let nonzero = _mm512_cmp_ps_mask::<_CMP_NEQ_OQ>(den, _mm512_setzero_ps());
    let t = _mm512_maskz_div_ps(nonzero, num, den);
    // sign(den) r: den's sign bit on r (r >= 0).
    let sign = _mm512_and_si512(_mm512_castps_si512(den), _mm512_set1_epi32(i32::MIN));
    let major = _mm512_castsi512_ps(_mm512_or_si512(_mm512_castps_si512(r), sign));
    let minor = _mm512_mul_ps(major, _mm512_mul_ps(splat(4.0 / std::f32::consts::PI), atan_unit(t)));
    let a = _mm512_mask_blend_ps(x_major, minor, major);
    let b = _mm512_mask_blend_ps(x_major, major, minor);
    let clamp = |v: __m512| _mm512_min_ps(_mm512_max_ps(v, splat(-1.0)), splat(1.0));
    let half = splat(0.5);
    (_mm512_add_ps(_mm512_mul_ps(clamp(a), half), half), _mm512_add_ps(_mm512_mul_ps(clamp(b), half), half))
}

/// Bilinear taps of 16 lanes: the four texels' first-feature offsets and their weights.
struct Taps16 {
    offsets: [__m512i; 4],
    weights: [__m512; 4],
}

/// `texel_taps` of 16 lanes (`wrap`: the query fractions are in [0, 1), so a texel index is
/// at least -1; clamp otherwise), offsets in floats of the plane's data.
#[target_feature(enable = "avx512f")]
#[inline]
fn taps(plane: &FeaturePlane, u: __m512, v: __m512, wrap: bool) -> Taps16 {
    let (w, h) = (plane.width() as i32, plane.height() as i32);
    let half = splat(0.5);
    let px = _mm512_sub_ps(_mm512_mul_ps(u, splat(w as f32)), half);
    let py = _mm512_sub_ps(_mm512_mul_ps(v, splat(h as f32)), half);
    let fl = |p: __m512| _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(p);
    let (x0f, y0f) = (fl(px), fl(py));
    let (fx, fy) = (_mm512_sub_ps(px, x0f), _mm512_sub_ps(py, y0f));
    let (ix, iy) = (_mm512_cvttps_epi32(x0f), _mm512_cvttps_epi32(y0f));
    let one = _mm512_set1_epi32(1);
    let clamp =
        |i: __m512i, n: i32| _mm512_min_epi32(_mm512_max_epi32(i, _mm512_setzero_si512()), _mm512_set1_epi32(n - 1));
    let (x0, x1, y0, y1) = if wrap {
        // x0 = ix mod w for ix >= -1, x1 = (x0 + 1) mod w; clamped after, so that nothing
        // (a NaN fraction: ix = i32::MIN) leaves the plane.
        let wrap0 = |i: __m512i, n: i32| {
            let neg = _mm512_cmplt_epi32_mask(i, _mm512_setzero_si512());
            clamp(_mm512_mask_add_epi32(i, neg, i, _mm512_set1_epi32(n)), n)
        };
        let wrap1 = |i0: __m512i, n: i32| {
            let i1 = _mm512_add_epi32(i0, one);
            let full = _mm512_cmpeq_epi32_mask(i1, _mm512_set1_epi32(n));
            _mm512_mask_mov_epi32(i1, full, _mm512_setzero_si512())
        };
        let (x0, y0) = (wrap0(ix, w), wrap0(iy, h));
        (x0, wrap1(x0, w), y0, wrap1(y0, h))
    } else {
        (clamp(ix, w), clamp(_mm512_add_epi32(ix, one), w), clamp(iy, h), clamp(_mm512_add_epi32(iy, one), h))
    };
    let c = _mm512_set1_epi32(plane.channels() as i32);
    let wi = _mm512_set1_epi32(w);
    let off = |x: __m512i, y: __m512i| _mm512_mullo_epi32(_mm512_add_epi32(_mm512_mullo_epi32(y, wi), x), c);
    let one_f = splat(1.0);
    let (gx, gy) = (_mm512_sub_ps(one_f, fx), _mm512_sub_ps(one_f, fy));
    Taps16 {
        offsets: [off(x0, y0), off(x1, y0), off(x0, y1), off(x1, y1)],
        weights: [_mm512_mul_ps(gx, gy), _mm512_mul_ps(fx, gy), _mm512_mul_ps(gx, fy), _mm512_mul_ps(fx, fy)],
    }
}

/// The bilinear blend of the taps, every channel, into `rows[..channels]` (summed as
/// `FeaturePlane::fetch`): 8-channel planes by [`fetch8`] (from the plane's f16 bits when it has
/// them), others by gathers.
#[target_feature(enable = "avx512f,f16c")]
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
        let ci = _mm512_set1_epi32(c as i32);
        let mut acc = _mm512_setzero_ps();
        for k in 0..4 {
            let idx = _mm512_add_epi32(t.offsets[k], ci);
            // SAFETY: `t` comes from `taps` on this plane (every caller in this file), whose
            // offsets are (y w + x) C with 0 <= x < w, 0 <= y < h (clamped there; w, h >= 1 by
            // `FeaturePlane::check`), plus c < C: below w h C = data.len() (asserted above).
            let v = unsafe { _mm512_i32gather_ps::<4>(idx, data.as_ptr()) };
            acc = _mm512_add_ps(acc, _mm512_mul_ps(t.weights[k], v));
        }
        store(row, acc);
    }
}

/// [`fetch`] of an 8-channel plane: each lane's four texels are loaded whole (256 bits each,
/// two lanes per register), blended, and the 16 x 8 result transposed into the 8 rows
/// (sixteen gathers of 16 values per row cost about 4x more here: load ports). `texel(o)` loads
/// the 8 channels at data offset `o` (from f32 values or f16 bits: the same numbers).
#[target_feature(enable = "avx512f,f16c")]
#[inline]
fn fetch8(texel: impl Fn(usize) -> __m256, t: &Taps16, rows: &mut [Lane]) {
    let mut off = [[0i32; LANES]; 4];
    let mut w = [[0.0f32; LANES]; 4];
    for k in 0..4 {
        // SAFETY: 16 i32 (64 bytes) written to `off[k]`, no alignment requirement.
        unsafe { _mm512_storeu_si512(off[k].as_mut_ptr().cast(), t.offsets[k]) };
        store(&mut w[k], t.weights[k]);
    }
    let weights = w.each_ref().map(|x| load(x));
    // Z_i = (lane 2i's 8 channels, lane 2i + 1's), channel pairs interleaved:
    // (c0 of 2i, c0 of 2i + 1, c1 of 2i, ...), as 8 f64-sized pairs.
    let interleave = _mm512_setr_epi32(0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15);
    let mut z = [_mm512_setzero_pd(); 8];
    for (i, zi) in z.iter_mut().enumerate() {
        let (a, b) = (2 * i as i32, 2 * i as i32 + 1);
        let spread = _mm512_setr_epi32(a, a, a, a, a, a, a, a, b, b, b, b, b, b, b, b);
        let mut acc = _mm512_setzero_ps();
        for k in 0..4 {
            let lo = _mm512_castps256_ps512(texel(off[k][2 * i] as usize));
            let both = _mm512_castpd_ps(_mm512_insertf64x4::<1>(
                _mm512_castps_pd(lo),
                _mm256_castps_pd(texel(off[k][2 * i + 1] as usize)),
            ));
            acc = _mm512_add_ps(acc, _mm512_mul_ps(_mm512_permutexvar_ps(spread, weights[k]), both));
        }
        *zi = _mm512_castps_pd(_mm512_permutexvar_ps(interleave, acc));
    }
    // An 8 x 8 transpose of the pairs: row i of z holds pair c of lanes (2i, 2i + 1) at c.
    let lo_idx = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13);
    let hi_idx = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
    let mut u = [_mm512_setzero_pd(); 8];
    for half in 0..2 {
        let r = &z[4 * half..4 * half + 4];
        let s = [
            _mm512_unpacklo_pd(r[0], r[1]),
            _mm512_unpackhi_pd(r[0], r[1]),
            _mm512_unpacklo_pd(r[2], r[3]),
            _mm512_unpackhi_pd(r[2], r[3]),
        ];
        // Columns (0, 4), (2, 6), (1, 5), (3, 7) of rows 4 half .. 4 half + 4.
        u[4 * half] = _mm512_permutex2var_pd(s[0], lo_idx, s[2]);
        u[4 * half + 1] = _mm512_permutex2var_pd(s[0], hi_idx, s[2]);
        u[4 * half + 2] = _mm512_permutex2var_pd(s[1], lo_idx, s[3]);
        u[4 * half + 3] = _mm512_permutex2var_pd(s[1], hi_idx, s[3]);
    }
    for (m, (c_lo, c_hi)) in [(0, 4), (2, 6), (1, 5), (3, 7)].into_iter().enumerate() {
        store(&mut rows[c_lo], _mm512_castpd_ps(_mm512_shuffle_f64x2::<0x44>(u[m], u[4 + m])));
        store(&mut rows[c_hi], _mm512_castpd_ps(_mm512_shuffle_f64x2::<0xEE>(u[m], u[4 + m])));
    }
}

/// A block's queries as rows of lanes: view x, y, z, light x, y, z, the positional fraction's
/// u and v (a short block repeats its last query).
#[inline]
pub(super) fn block_queries(qs: &[Query]) -> [Lane; 8] {
    let mut q = [[0.0f32; LANES]; 8];
    for l in 0..LANES {
        let x = &qs[l.min(qs.len() - 1)];
        let (v, li) = (x.view.vec(), x.light.vec());
        for (row, val) in q.iter_mut().zip([v.x, v.y, v.z, li.x, li.y, li.z, x.pos.frac.x, x.pos.frac.y]) {
            row[l] = val;
        }
    }
    q
}

/// The positional features of each lane by the scalar `positional_features` into `rows` (one
/// per channel): where the source is not a tiled plane or the model has the parallax offset.
pub(super) fn scalar_positional(m: &NeuralModel, source: &dyn PositionalFeatures, qs: &[Query], rows: &mut [Lane]) {
    let mut f = [0.0f32; crate::model::plane::MAX_CHANNELS];
    for l in 0..LANES {
        m.positional_features(source, &qs[l.min(qs.len() - 1)], &mut f);
        for (row, v) in rows.iter_mut().zip(&f) {
            row[l] = *v;
        }
    }
}

/// The MLP input rows of one block (see the module doc); `qs` holds 1..=16 queries, a short
/// block repeating its last.
#[target_feature(enable = "avx512f,fma,f16c")]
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
    let (sx, sy, sz) = (_mm512_add_ps(vx, lx), _mm512_add_ps(vy, ly), _mm512_add_ps(vz, lz));
    let len = _mm512_sqrt_ps(_mm512_add_ps(
        _mm512_add_ps(_mm512_mul_ps(sx, sx), _mm512_mul_ps(sy, sy)),
        _mm512_mul_ps(sz, sz),
    ));
    let ok = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(len, splat(DEGENERATE_HALF_LENGTH));
    let hx = _mm512_maskz_div_ps(ok, sx, len);
    let hy = _mm512_maskz_div_ps(ok, sy, len);
    let hz = _mm512_mask_div_ps(splat(1.0), ok, sz, len);
    let sin_h = length2(hx, hy);
    let off_pole = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(sin_h, splat(POLE_SIN_THETA_H));
    let sin_l = length2(lx, ly);
    let lit = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(sin_l, _mm512_setzero_ps());
    let cos_phi = _mm512_mask_div_ps(_mm512_mask_div_ps(splat(1.0), lit, lx, sin_l), off_pole, hx, sin_h);
    let sin_phi = _mm512_mask_div_ps(_mm512_maskz_div_ps(lit, ly, sin_l), off_pole, hy, sin_h);
    let neg = |v: __m512| _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(v), _mm512_set1_epi32(i32::MIN)));
    // temp = rotate_z(light, cos_phi, -sin_phi); diff = rotate_y(temp, cos_h, -sin_h)
    let (ns_phi, ns_h) = (neg(sin_phi), neg(sin_h));
    let tx = _mm512_sub_ps(_mm512_mul_ps(lx, cos_phi), _mm512_mul_ps(ly, ns_phi));
    let ty = _mm512_add_ps(_mm512_mul_ps(lx, ns_phi), _mm512_mul_ps(ly, cos_phi));
    let dx = _mm512_add_ps(_mm512_mul_ps(tx, hz), _mm512_mul_ps(lz, ns_h));
    let dy = ty;

    let cd = m.config.dir_channels;
    let (au, av) = hemisphere_to_plane(hx, hy);
    fetch(ph, &taps(ph, au, av, false), &mut input[cu..cu + cd]);
    let (bu, bv) = hemisphere_to_plane(dx, dy);
    let rows_d = &mut input[cu + cd..cu + 2 * cd];
    fetch(pd, &taps(pd, bu, bv, false), rows_d);
    let Some(ring) = m.ring_d.as_ref().filter(|_| m.config.pole_blend) else { return };
    let blend_sin = super::pole::pole_blend_sin(m.config.dir_resolution);
    let t = _mm512_min_ps(_mm512_div_ps(sin_h, splat(blend_sin)), splat(1.0));
    let w =
        _mm512_sub_ps(splat(1.0), _mm512_mul_ps(_mm512_mul_ps(t, t), _mm512_sub_ps(splat(3.0), _mm512_add_ps(t, t))));
    let blend = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(w, _mm512_setzero_ps());
    if blend == 0 {
        return;
    }
    let mut r = [[0.0f32; LANES]; crate::model::plane::MAX_CHANNELS];
    fetch(ring, &taps(ring, length2(dx, dy), splat(0.5), false), &mut r[..cd]);
    let keep = _mm512_sub_ps(splat(1.0), w);
    for (row, rc) in rows_d.iter_mut().zip(&r) {
        let o = load(row);
        let mixed = _mm512_add_ps(_mm512_mul_ps(keep, o), _mm512_mul_ps(w, load(rc)));
        store(row, _mm512_mask_blend_ps(blend, o, mixed));
    }
}

#[cfg(test)]
mod tests {
    use glam::{Vec2, Vec3};

    use super::*;
    use crate::model::neural::{BlockEncoder, BlockTaps, NeuralConfig, TiledPlane};
    use crate::position::PlanePoint;
    use crate::synth::{SynthMethod, SynthOptions, Synthesizer};
    use crate::{Direction, rng::Rng};

    /// Random queries, then the places where the encoder branches: the pole of h (mirror
    /// pairs), the light at the pole too, view = light, grazing pairs, near-opposite azimuths.
    fn queries() -> Vec<Query> {
        let mut r = Rng::new(17);
        let d = |t: f32, p: f32| Direction::from_spherical(t, p).unwrap();
        let mut pairs: Vec<(Direction, Direction)> =
            (0..150).map(|_| (d(r.f32() * 1.55, r.f32() * 6.3), d(r.f32() * 1.55, r.f32() * 6.3))).collect();
        for k in 0..12 {
            let (t, p) = (k as f32 * 0.13, k as f32 * 0.7);
            pairs.push((d(t, p), d(t, p + std::f32::consts::PI))); // h at the pole
            pairs.push((d(t, p), d(t, p))); // view = light
            let g = std::f32::consts::FRAC_PI_2 - 1e-4;
            pairs.push((d(g, p), d(g, p + 3.1))); // grazing, nearly opposite
        }
        pairs.push((Direction::try_new(Vec3::Z).unwrap(), Direction::try_new(Vec3::Z).unwrap()));
        pairs
            .into_iter()
            .map(|(v, l)| {
                let pos = PlanePoint::from_uv(Vec2::new(r.f32() * 9.0 - 4.0, r.f32() * 3.0 - 1.0));
                Query::new(pos, v, l)
            })
            .collect()
    }

    #[test]
    fn the_block_encoders_give_the_scalar_encoders_inputs() {
        let encoders: Vec<BlockEncoder> =
            [BlockEncoder::Avx512, BlockEncoder::Avx2].into_iter().filter(|e| e.is_supported()).collect();
        eprintln!("SIMD block encoders on this CPU: {encoders:?}");
        let qs = queries();
        let tp = NeuralConfig::triple_plane();
        let configs = [
            tp.clone(),
            tp.to_builder().pole_blend(true).build().unwrap(),
            tp.to_builder().pole_blend(false).build().unwrap(),
            tp.to_builder().parallax(true).build().unwrap(),
            // Channel counts other than 8: the gathered fetch.
            tp.to_builder().u_channels(5).dir_channels(3).pole_blend(true).build().unwrap(),
            NeuralConfig::neumip(),
        ];
        let mut worst = 0.0f32;
        for (ci, cfg) in configs.into_iter().enumerate() {
            let mut m = NeuralModel::new(cfg, 16, 12, Vec3::splat(0.3), 4).unwrap();
            let mut rng = Rng::new(ci as u64);
            m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
            let synth = Synthesizer::new(m.plane_u.clone(), SynthOptions::new(SynthMethod::Histogram)).unwrap();
            let tiled = TiledPlane(&m.plane_u);
            let sources: [&dyn PositionalFeatures; 2] = [&tiled, &synth];
            for source in sources {
                let (mut a, mut b) = (Activations::new(&m.mlp), Activations::new(&m.mlp));
                let mut taps = BlockTaps::default();
                for block in qs.chunks(LANES) {
                    m.fill_block(source, block, &mut a, &mut taps);
                    for &e in &encoders {
                        m.fill_block_with(e, source, block, &mut b, &mut taps);
                        for (c, (ra, rb)) in a.input_mut().iter().zip(b.input_mut().iter()).enumerate() {
                            for l in 0..block.len() {
                                let d = (ra[l] - rb[l]).abs();
                                worst = worst.max(d);
                                assert!(
                                    d <= ENCODER_TOLERANCE,
                                    "{e:?} config {ci} row {c} lane {l}: {} vs {}",
                                    ra[l],
                                    rb[l]
                                );
                            }
                        }
                    }
                }
            }
        }
        eprintln!("largest input difference {worst:e}");
    }

    /// A model with f16 planes (`with_f16_planes`) is read from its bits by the 8-channel
    /// fetches: every SIMD encoder gives the very inputs it gives from the same values held as
    /// f32 (`vcvtph2ps` is exact), with the tiled plane and with a synthesis source.
    #[test]
    fn f16_planes_read_from_their_bits_give_the_f32_values_inputs() {
        let encoders: Vec<BlockEncoder> =
            [BlockEncoder::Avx512, BlockEncoder::Avx2].into_iter().filter(|e| e.is_supported()).collect();
        let qs = queries();
        let tp = NeuralConfig::triple_plane();
        for (ci, cfg) in
            [tp.to_builder().pole_blend(true).build().unwrap(), NeuralConfig::neumip()].into_iter().enumerate()
        {
            let mut m = NeuralModel::new(cfg, 16, 12, Vec3::splat(0.3), 4).unwrap();
            let mut rng = Rng::new(40 + ci as u64);
            m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
            let half = m.with_f16_planes().unwrap();
            assert!(half.has_f16_planes() && !m.has_f16_planes());
            // The same values without the bits: data_mut drops them.
            let mut plain = half.clone();
            plain.plane_u.data_mut();
            for p in [plain.plane_h.as_mut(), plain.plane_d.as_mut(), plain.ring_d.as_mut()].into_iter().flatten() {
                p.data_mut();
            }
            assert!(!plain.has_f16_planes());
            let synth = Synthesizer::new(half.plane_u.clone(), SynthOptions::new(SynthMethod::Histogram)).unwrap();
            let tiled = TiledPlane(&half.plane_u);
            let sources: [&dyn PositionalFeatures; 2] = [&tiled, &synth];
            for source in sources {
                let (mut a, mut b) = (Activations::new(&m.mlp), Activations::new(&m.mlp));
                let mut taps = BlockTaps::default();
                for block in qs.chunks(LANES) {
                    for &e in &encoders {
                        half.fill_block_with(e, source, block, &mut a, &mut taps);
                        plain.fill_block_with(e, source, block, &mut b, &mut taps);
                        for (c, (ra, rb)) in a.input_mut().iter().zip(b.input_mut().iter()).enumerate() {
                            for l in 0..block.len() {
                                assert_eq!(ra[l].to_bits(), rb[l].to_bits(), "{e:?} config {ci} row {c} lane {l}");
                            }
                        }
                    }
                }
            }
        }
    }
}
