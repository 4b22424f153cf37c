//! The int8 MLP's AVX512_VNNI kernel: 16 queries per register, one `vpdpbusd` per output
//! neuron and group of four inputs (64 byte products), bit for bit the scalar reference
//! [`QuantizedMlp::eval_one`] (see `int8.rs` for the quantization and why the bits agree).
//!
//! - First layer's input: each row times its channel's 1 / t_i, clamped to +-127, rounded
//!   (ties to even), stored as r + 128 and packed four inputs to a 32-bit word per lane.
//! - Each layer: up to 16 output neurons keep their i32 sums in registers (started at
//!   -128 sum_i q_ji in the first layer, 0 after) while the packed inputs stream past, each
//!   neuron's four codes broadcast from memory (`packed_by_group`: a group's words of
//!   consecutive neurons side by side, so the 16 broadcasts share one address register); then alpha_j sum + beta_j in one fused
//!   multiply-add (the sum converted to f32 exactly: |sum| <= 127^2 x 256 < 2^24). A hidden
//!   neuron's value is clamped to [0, 127], rounded and packed straight into the next layer's
//!   words (no f32 hidden row is stored); the last layer's is stored (ReLU if asked).
//!   (`QuantizedMlp::forward` then applies softplus and gives a lane with a non-finite input NaN
//!   outputs, as the reference does.)

use std::arch::x86_64::*;

use super::int8::{QMAX, QuantizedLayer, QuantizedMlp};
use super::{Activations, LANES, Lane};

use super::{load_lane as load, store_lane as store};

const _: () = assert!(LANES == 16, "one zmm register holds one Lane");

/// `v` clamped to [lo, hi] (a NaN becomes `lo`, as the reference's NaN codes become 0 only
/// in lanes whose outputs are NaN in the end, or in hidden codes, where `max` gives 0 as the
/// reference's `as i32` does), rounded to the nearest integer, ties to even.
#[target_feature(enable = "avx512f")]
#[inline]
fn round_clamped(v: __m512, lo: f32, hi: f32) -> __m512i {
    let c = _mm512_min_ps(_mm512_max_ps(v, _mm512_set1_ps(lo)), _mm512_set1_ps(hi));
    _mm512_cvt_roundps_epi32::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(c)
}

/// Code `c` (0..=255 in an i32 lane) of input `i` into its word.
#[target_feature(enable = "avx512f")]
#[inline]
fn put(words: &mut [__m512i], i: usize, c: __m512i) {
    let shifted = _mm512_sllv_epi32(c, _mm512_set1_epi32(8 * (i % 4) as i32));
    words[i / 4] = _mm512_or_si512(words[i / 4], shifted);
}

/// The first layer's input codes r + 128, packed into `words` (zeroed, one per four rows);
/// the lanes whose inputs are all finite.
#[target_feature(enable = "avx512f")]
fn pack_input(rows: &[Lane], inv: &[f32], words: &mut [__m512i]) -> u16 {
    let mut finite: __mmask16 = 0xffff;
    for (i, (row, &inv_i)) in rows.iter().zip(inv).enumerate() {
        let x = load(row);
        finite &= _mm512_cmp_ps_mask::<_CMP_LT_OQ>(_mm512_abs_ps(x), _mm512_set1_ps(f32::INFINITY));
        let r = round_clamped(_mm512_mul_ps(x, _mm512_set1_ps(inv_i)), -QMAX, QMAX);
        put(words, i, _mm512_add_epi32(r, _mm512_set1_epi32(128)));
    }
    finite
}

/// Output rows `j0..j0 + R` of one layer: the hidden codes into `next` (hidden layers) or the
/// values into `out` (the last layer).
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,fma")]
#[inline]
fn rows<const R: usize>(layer: &QuantizedLayer, j0: usize, x: &[__m512i], to: &mut To<'_>) {
    let n_out = layer.n_out();
    let w = layer.packed_by_group();
    let mut acc = [_mm512_setzero_si512(); R];
    for r in 0..R {
        acc[r] = _mm512_set1_epi32(-layer.offset()[j0 + r]);
    }
    for (g, &xg) in x.iter().enumerate() {
        let wg = &w[g * n_out + j0..g * n_out + j0 + R];
        for r in 0..R {
            acc[r] = _mm512_dpbusd_epi32(acc[r], xg, _mm512_set1_epi32(wg[r]));
        }
    }
    let value = |r: usize, acc: __m512i| {
        let j = j0 + r;
        _mm512_fmadd_ps(_mm512_cvtepi32_ps(acc), _mm512_set1_ps(layer.alpha()[j]), _mm512_set1_ps(layer.beta()[j]))
    };
    match to {
        // Four neurons' codes make one word: built in registers, stored once (blocks of 4 and
        // more start at multiples of 4).
        To::Codes(next) if R.is_multiple_of(4) => {
            for q in 0..R / 4 {
                let mut word = _mm512_setzero_si512();
                for b in 0..4 {
                    let c = round_clamped(value(4 * q + b, acc[4 * q + b]), 0.0, QMAX);
                    word = _mm512_or_si512(word, _mm512_sllv_epi32(c, _mm512_set1_epi32(8 * b as i32)));
                }
                next[(j0 + 4 * q) / 4] = word;
            }
        }
        To::Codes(next) => {
            for r in 0..R {
                put(next, j0 + r, round_clamped(value(r, acc[r]), 0.0, QMAX));
            }
        }
        To::Rows(out, relu) => {
            for r in 0..R {
                let v = value(r, acc[r]);
                store(&mut out[j0 + r], if *relu { _mm512_max_ps(v, _mm512_setzero_ps()) } else { v });
            }
        }
    }
}

/// Where a layer's outputs go.
enum To<'a> {
    /// The next layer's packed codes (a hidden layer).
    Codes(&'a mut [__m512i]),
    /// The output rows, with ReLU or not (the last layer).
    Rows(&'a mut [Lane], bool),
}

/// One layer over the block (inputs packed in `x`).
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,fma")]
fn layer_forward(layer: &QuantizedLayer, x: &[__m512i], to: &mut To<'_>) {
    let mut j = 0;
    while j < layer.n_out() {
        let left = layer.n_out() - j;
        j += if left >= 16 {
            rows::<16>(layer, j, x, to);
            16
        } else if left >= 8 {
            rows::<8>(layer, j, x, to);
            8
        } else if left >= 4 {
            rows::<4>(layer, j, x, to);
            4
        } else if left >= 2 {
            rows::<2>(layer, j, x, to);
            2
        } else {
            rows::<1>(layer, j, x, to);
            1
        };
    }
}

/// Forward pass over one block, before the output activation (see [`QuantizedMlp::forward`]);
/// returns the mask of lanes whose inputs are all finite.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,fma")]
pub(super) fn forward(mlp: &QuantizedMlp, a: &mut Activations) -> u16 {
    // The packed codes live on the stack, sized for the widest layer: a block allocates
    // nothing, and the paper's 32-wide network zeroes 2 KB rather than 8.
    let widest = mlp.layers().iter().map(|l| l.n_in().max(l.n_out())).max().unwrap_or(0);
    if widest <= 64 { forward_in::<16>(mlp, a) } else { forward_in::<{ super::MAX_WIDTH / 4 }>(mlp, a) }
}

/// [`forward`] with room for `WORDS` packed words per layer.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,fma")]
fn forward_in<const WORDS: usize>(mlp: &QuantizedMlp, a: &mut Activations) -> u16 {
    let layers = mlp.layers();
    let (mut x, mut next) = ([_mm512_setzero_si512(); WORDS], [_mm512_setzero_si512(); WORDS]);
    let n_in = layers[0].n_in();
    let finite = pack_input(&a.acts[0][..n_in], mlp.input_inv(), &mut x[..n_in.div_ceil(4)]);
    let mut groups = n_in.div_ceil(4);
    let out = a.acts.last_mut().expect("invariant: at least input and output");
    for (k, layer) in layers.iter().enumerate() {
        if k + 1 < layers.len() {
            let g = layer.n_out().div_ceil(4);
            next[..g].fill(_mm512_setzero_si512());
            layer_forward(layer, &x[..groups], &mut To::Codes(&mut next[..g]));
            std::mem::swap(&mut x, &mut next);
            groups = g;
        } else {
            layer_forward(layer, &x[..groups], &mut To::Rows(out, mlp.output() == super::Output::Relu));
        }
    }
    finite
}
