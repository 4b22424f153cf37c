//! The int8 MLP's AVX512_VNNI kernel: 16 queries per register, one `vpdpbusd` per output
//! neuron and group of four inputs (64 byte products), bit for bit the scalar reference
//! [`QuantizedMlp::eval_one`] (see `int8.rs` for why).
//!
//! Per layer: each lane's max |x| gives its scale t = max / 127 and 1 / t = 127 / max (0 for an
//! all-zero lane; a hidden layer's max is taken while its outputs are written); the inputs are
//! rounded to codes r (ties to even), stored as r + 128 and packed four inputs to a 32-bit word
//! per lane; up to 16 output neurons keep their i32 sums in registers (started at
//! -128 sum_i q_ji) while the packed inputs stream past, each neuron's four codes broadcast from
//! memory. Then the sum, converted to f32 (exact: |sum| <= 127^2 x 256 < 2^24), times s_j t,
//! plus the bias in one fused multiply-add (as the reference's `mul_add`), and ReLU.
//! (`QuantizedMlp::forward` then applies the output activation and gives a lane with a
//! non-finite input NaN outputs, as the reference does.)

use std::arch::x86_64::*;

use super::int8::{QMAX, QuantizedLayer, QuantizedMlp};
use super::{Activations, LANES, Lane};

const _: () = assert!(LANES == 16, "one zmm register holds one Lane");

#[target_feature(enable = "avx512f")]
#[inline]
fn load(l: &Lane) -> __m512 {
    // SAFETY: `l` is 16 readable f32 (64 bytes) and `loadu` has no alignment requirement.
    unsafe { _mm512_loadu_ps(l.as_ptr()) }
}

#[target_feature(enable = "avx512f")]
#[inline]
fn store(l: &mut Lane, v: __m512) {
    // SAFETY: `l` is 16 writable f32 (64 bytes) and `storeu` has no alignment requirement.
    unsafe { _mm512_storeu_ps(l.as_mut_ptr(), v) }
}

/// A lane's scale t = max / 127 and its inverse 127 / max (0 where max is 0).
#[target_feature(enable = "avx512f")]
#[inline]
fn scales(max: __m512) -> (__m512, __m512) {
    let qmax = _mm512_set1_ps(QMAX);
    let positive = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(max, _mm512_setzero_ps());
    (_mm512_div_ps(max, qmax), _mm512_maskz_div_ps(positive, qmax, max))
}

/// The rows' codes r + 128 packed four inputs to a word per lane (`x`, one word per group of
/// four rows; the padding of the last group is code 0, stored as 128, under zero weights).
/// |x| <= max, so x / t rounds into [-127, 127] without a clamp; a NaN (only in a lane whose
/// input is not finite, whose outputs are NaN in the end) becomes some code, kept to its byte.
#[target_feature(enable = "avx512f")]
#[inline]
fn pack(rows: &[Lane], inv: __m512, x: &mut Vec<__m512i>) {
    x.clear();
    let (bias, byte) = (_mm512_set1_epi32(128), _mm512_set1_epi32(0xff));
    for quad in rows.chunks(4) {
        let mut word = _mm512_setzero_si512();
        for (b, row) in quad.iter().enumerate() {
            let r = _mm512_cvt_roundps_epi32::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm512_mul_ps(
                load(row),
                inv,
            ));
            let u = _mm512_and_si512(_mm512_add_epi32(r, bias), byte);
            word = _mm512_or_si512(word, _mm512_sllv_epi32(u, _mm512_set1_epi32(8 * b as i32)));
        }
        for b in quad.len()..4 {
            word = _mm512_or_si512(word, _mm512_set1_epi32(128 << (8 * b)));
        }
        x.push(word);
    }
}

/// Output rows `j0..j0 + R`: bias + (sum - offset) (s_j t), ReLU; returns the rows' max (the
/// next layer's scale, after ReLU).
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,fma")]
#[inline]
fn rows<const R: usize>(
    layer: &QuantizedLayer,
    j0: usize,
    x: &[__m512i],
    t: __m512,
    out: &mut [Lane],
    relu: bool,
) -> __m512 {
    let groups = x.len();
    let w = &layer.packed()[j0 * groups..(j0 + R) * groups];
    let mut acc = [_mm512_setzero_si512(); R];
    for r in 0..R {
        acc[r] = _mm512_set1_epi32(-layer.offset()[j0 + r]);
    }
    for (g, &xg) in x.iter().enumerate() {
        for r in 0..R {
            // SAFETY: r < R and g < groups, so the index is below R * groups = w.len().
            let wg = unsafe { *w.get_unchecked(r * groups + g) };
            acc[r] = _mm512_dpbusd_epi32(acc[r], xg, _mm512_set1_epi32(wg));
        }
    }
    let mut max = _mm512_setzero_ps();
    for r in 0..R {
        let j = j0 + r;
        let st = _mm512_mul_ps(_mm512_set1_ps(layer.scale()[j]), t);
        let mut v = _mm512_fmadd_ps(_mm512_cvtepi32_ps(acc[r]), st, _mm512_set1_ps(layer.bias()[j]));
        if relu {
            v = _mm512_max_ps(v, _mm512_setzero_ps());
        }
        max = _mm512_max_ps(max, v);
        store(&mut out[j], v);
    }
    max
}

/// One layer over the block (inputs packed in `x`, their scales `t`); returns the max of its
/// outputs.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,fma")]
fn layer_forward(layer: &QuantizedLayer, x: &[__m512i], t: __m512, out: &mut [Lane], relu: bool) -> __m512 {
    let mut max = _mm512_setzero_ps();
    let mut j = 0;
    while j < layer.n_out() {
        let left = layer.n_out() - j;
        let (m, r) = if left >= 16 {
            (rows::<16>(layer, j, x, t, out, relu), 16)
        } else if left >= 8 {
            (rows::<8>(layer, j, x, t, out, relu), 8)
        } else if left >= 4 {
            (rows::<4>(layer, j, x, t, out, relu), 4)
        } else if left >= 2 {
            (rows::<2>(layer, j, x, t, out, relu), 2)
        } else {
            (rows::<1>(layer, j, x, t, out, relu), 1)
        };
        max = _mm512_max_ps(max, m);
        j += r;
    }
    max
}

/// Forward pass over one block, before the output activation (see [`QuantizedMlp::forward`]);
/// returns the mask of lanes whose inputs are all finite.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,fma")]
pub(super) fn forward(mlp: &QuantizedMlp, a: &mut Activations) -> u16 {
    let input = &a.acts[0][..mlp.layers()[0].n_in()];
    let (mut max, mut finite) = (_mm512_setzero_ps(), 0xffff_u16);
    for row in input {
        let v = _mm512_abs_ps(load(row));
        max = _mm512_max_ps(max, v);
        finite &= _mm512_cmp_ps_mask::<_CMP_LT_OQ>(v, _mm512_set1_ps(f32::INFINITY));
    }
    let mut x = Vec::with_capacity(super::MAX_WIDTH / 4);
    for (k, layer) in mlp.layers().iter().enumerate() {
        let (lo, hi) = a.acts.split_at_mut(k + 1);
        let (t, inv) = scales(max);
        pack(&lo[k][..layer.n_in()], inv, &mut x);
        // Hidden layers end in ReLU, so their max is the max |v| the next scale needs.
        max = layer_forward(layer, &x, t, &mut hi[0], mlp.relu_after(k));
    }
    finite
}
