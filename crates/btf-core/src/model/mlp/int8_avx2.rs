//! The int8 MLP's AVX2 kernel, for CPUs without AVX-512 VNNI (AMD before Zen 4, Intel before
//! Ice Lake): 16 queries in two ymm registers, each 32-bit lane holding four input codes of one
//! query, bit for bit the scalar reference [`QuantizedMlp::eval_one`] (see `int8.rs`).
//!
//! AVX2 has no `vpdpbusd`: four byte products are summed by `vpmaddubsw` (unsigned x signed
//! bytes, adjacent pairs added into saturating i16) and `vpmaddwd` against ones (the two i16
//! into i32), then added to the neuron's sum. The pair sums are exact because no code exceeds
//! 127 in magnitude: 2 x 127 x 127 = 32,258 < 2^15. That is why the first layer does not use
//! the VNNI kernel's unsigned r + 128 (2 x 255 x 127 would saturate): its signed codes r go in
//! as |r| (`vpabsb`, once per group and block) against each weight with r's sign
//! (`vpsignb`, which also zeroes the weight where r = 0); the hidden codes are 0..=127 already.
//! Then alpha_j sum + beta_j in one fused multiply-add, as in `vnni.rs`, and the next layer's
//! codes four rows at a time: clamped above in f32, rounded by one conversion, then packed
//! with saturation to bytes (which clamps below) and shuffled into each query's word.

use std::arch::x86_64::*;

use super::avx2::{V, load, store};
use super::int8::{QMAX, QuantizedLayer, QuantizedMlp};
use super::{Activations, LANES, Lane};

const _: () = assert!(LANES == 16, "two ymm registers hold one Lane");

/// Sixteen lanes' i32 words (sums or four packed codes) in two ymm registers.
#[derive(Clone, Copy)]
struct W(__m256i, __m256i);

#[target_feature(enable = "avx2")]
#[inline]
fn zero() -> W {
    W(_mm256_setzero_si256(), _mm256_setzero_si256())
}

/// `v` clamped to [lo, hi] (a NaN becomes `lo`, as in `vnni.rs`), rounded to the nearest
/// integer, ties to even.
#[target_feature(enable = "avx2")]
#[inline]
fn round_clamped(v: __m256, lo: f32, hi: f32) -> __m256i {
    let c = _mm256_min_ps(_mm256_max_ps(v, _mm256_set1_ps(lo)), _mm256_set1_ps(hi));
    _mm256_cvttps_epi32(_mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(c))
}

/// Code `c` (one byte's worth in an i32 lane: 0..=127, or -127..=127 masked to its byte) of
/// input `i` into its word.
#[target_feature(enable = "avx2")]
#[inline]
fn put(words: &mut [W], i: usize, c: W) {
    let byte = _mm256_set1_epi32(0xff);
    let shift = _mm_cvtsi32_si128(8 * (i % 4) as i32);
    let w = &mut words[i / 4];
    w.0 = _mm256_or_si256(w.0, _mm256_sll_epi32(_mm256_and_si256(c.0, byte), shift));
    w.1 = _mm256_or_si256(w.1, _mm256_sll_epi32(_mm256_and_si256(c.1, byte), shift));
}

/// Four rows' codes of eight queries (i32 lanes, in range or, for the hidden codes,
/// anywhere below it) as one word per query, row `r` in byte `r`: saturating packs to i16
/// and to bytes (`SIGNED`: i8, else u8, which sends the negatives and `vcvtps2dq`'s
/// 0x8000_0000 to 0), then one byte shuffle, as the packs interleave rows by 128-bit lane.
#[target_feature(enable = "avx2")]
#[inline]
fn word4<const SIGNED: bool>(c0: __m256i, c1: __m256i, c2: __m256i, c3: __m256i) -> __m256i {
    let (a, b) = (_mm256_packs_epi32(c0, c1), _mm256_packs_epi32(c2, c3));
    let bytes = if SIGNED { _mm256_packs_epi16(a, b) } else { _mm256_packus_epi16(a, b) };
    // Each 128-bit lane holds rows 0, 1, 2, 3 of its four queries in turn: gather each
    // query's four bytes into its word.
    let order = _mm256_setr_epi8(
        0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15, 0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15,
    );
    _mm256_shuffle_epi8(bytes, order)
}

/// A hidden code from alpha sum + beta: clamped above in f32 (`vminps` keeps a NaN, its
/// second operand), rounded by `vcvtps2dq` (the default rounding, to nearest, ties to even,
/// as Rust leaves MXCSR), clamped below by [`word4`]'s unsigned pack (NaN's 0x8000_0000 to
/// 0, as [`hidden_code`](super::int8::hidden_code)).
#[target_feature(enable = "avx2")]
#[inline]
fn hidden4(v: __m256) -> __m256i {
    _mm256_cvtps_epi32(_mm256_min_ps(_mm256_set1_ps(QMAX), v))
}

/// The first layer's signed input codes r, packed into `words` (zeroed, one per four rows);
/// the lanes whose inputs are all finite.
#[target_feature(enable = "avx2")]
fn pack_input(rows: &[Lane], inv: &[f32], words: &mut [W]) -> u16 {
    let mut finite = u16::MAX;
    let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(i32::MAX));
    let inf = _mm256_set1_ps(f32::INFINITY);
    let mut code = |i: usize| {
        let V(x0, x1) = load(&rows[i]);
        let is_finite = |x: __m256| _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_and_ps(x, abs_mask), inf));
        finite &= (is_finite(x0) | is_finite(x1) << 8) as u16;
        let s = _mm256_set1_ps(inv[i]);
        // Clamped in f32 (a NaN becomes -127, `vmaxps`'s second operand; its lane is not
        // finite anyway), then rounded as `hidden4`.
        let c = |x: __m256| {
            let v = _mm256_max_ps(_mm256_mul_ps(x, s), _mm256_set1_ps(-QMAX));
            _mm256_cvtps_epi32(_mm256_min_ps(v, _mm256_set1_ps(QMAX)))
        };
        W(c(x0), c(x1))
    };
    let whole = rows.len() / 4;
    for (g, word) in words[..whole].iter_mut().enumerate() {
        let [a, b, c, d] = [code(4 * g), code(4 * g + 1), code(4 * g + 2), code(4 * g + 3)];
        *word = W(word4::<true>(a.0, b.0, c.0, d.0), word4::<true>(a.1, b.1, c.1, d.1));
    }
    for i in 4 * whole..rows.len() {
        let r = code(i);
        put(words, i, r);
    }
    finite
}

/// Where a layer's outputs go.
enum To<'a> {
    /// The next layer's packed codes (a hidden layer).
    Codes(&'a mut [W]),
    /// The output rows, with ReLU or not (the last layer).
    Rows(&'a mut [Lane], bool),
}

/// Output rows `j0..j0 + R` of one layer (R <= 4: 2 R accumulators, the inputs, a broadcast
/// weight and the products fit in 16 ymm registers). `SIGNED`: the first layer, whose codes
/// `x` are signed and come with their magnitudes `m` (see the module doc); otherwise `x` holds
/// the unsigned hidden codes and `m` is not read.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn rows<const R: usize, const SIGNED: bool>(layer: &QuantizedLayer, j0: usize, x: &[W], m: &[W], to: &mut To<'_>) {
    let n_out = layer.n_out();
    let w = layer.packed_by_group();
    let ones = _mm256_set1_epi16(1);
    let mut acc = [zero(); R];
    // Four byte products of each 32-bit lane, summed exactly into its i32.
    let dot = |u: __m256i, s: __m256i| _mm256_madd_epi16(_mm256_maddubs_epi16(u, s), ones);
    for (g, xg) in x.iter().enumerate() {
        let wg = &w[g * n_out + j0..g * n_out + j0 + R];
        for r in 0..R {
            let q = _mm256_set1_epi32(wg[r]);
            let (p0, p1) = if SIGNED {
                (dot(m[g].0, _mm256_sign_epi8(q, xg.0)), dot(m[g].1, _mm256_sign_epi8(q, xg.1)))
            } else {
                (dot(xg.0, q), dot(xg.1, q))
            };
            acc[r] = W(_mm256_add_epi32(acc[r].0, p0), _mm256_add_epi32(acc[r].1, p1));
        }
    }
    let value = |r: usize| {
        let j = j0 + r;
        let (a, b) = (_mm256_set1_ps(layer.alpha()[j]), _mm256_set1_ps(layer.beta()[j]));
        (_mm256_fmadd_ps(_mm256_cvtepi32_ps(acc[r].0), a, b), _mm256_fmadd_ps(_mm256_cvtepi32_ps(acc[r].1), a, b))
    };
    match to {
        To::Codes(next) if R == 4 && j0.is_multiple_of(4) => {
            // Four rows fill one word: packed and shuffled in registers, stored once.
            let (a, b, c, d) = (value(0), value(1), value(2), value(3));
            let half = |a: __m256, b: __m256, c: __m256, d: __m256| {
                word4::<false>(hidden4(a), hidden4(b), hidden4(c), hidden4(d))
            };
            next[j0 / 4] = W(half(a.0, b.0, c.0, d.0), half(a.1, b.1, c.1, d.1));
        }
        To::Codes(next) => {
            for r in 0..R {
                let (v0, v1) = value(r);
                put(next, j0 + r, W(round_clamped(v0, 0.0, QMAX), round_clamped(v1, 0.0, QMAX)));
            }
        }
        To::Rows(out, relu) => {
            for r in 0..R {
                let (mut v0, mut v1) = value(r);
                if *relu {
                    (v0, v1) = (_mm256_max_ps(v0, _mm256_setzero_ps()), _mm256_max_ps(v1, _mm256_setzero_ps()));
                }
                store(&mut out[j0 + r], V(v0, v1));
            }
        }
    }
}

/// One layer over the block.
#[target_feature(enable = "avx2,fma")]
fn layer_forward<const SIGNED: bool>(layer: &QuantizedLayer, x: &[W], m: &[W], to: &mut To<'_>) {
    let mut j = 0;
    while j < layer.n_out() {
        let left = layer.n_out() - j;
        j += if left >= 4 {
            rows::<4, SIGNED>(layer, j, x, m, to);
            4
        } else if left >= 2 {
            rows::<2, SIGNED>(layer, j, x, m, to);
            2
        } else {
            rows::<1, SIGNED>(layer, j, x, m, to);
            1
        };
    }
}

/// Forward pass over one block, before the output activation (see [`QuantizedMlp::forward`]);
/// returns the mask of lanes whose inputs are all finite.
#[target_feature(enable = "avx2,fma")]
pub(super) fn forward(mlp: &QuantizedMlp, a: &mut Activations) -> u16 {
    let widest = mlp.layers().iter().map(|l| l.n_in().max(l.n_out())).max().unwrap_or(0);
    if widest <= 64 { forward_in::<16>(mlp, a) } else { forward_in::<{ super::MAX_WIDTH / 4 }>(mlp, a) }
}

/// [`forward`] with room for `WORDS` packed words per layer (on the stack: a block allocates
/// nothing).
#[target_feature(enable = "avx2,fma")]
fn forward_in<const WORDS: usize>(mlp: &QuantizedMlp, a: &mut Activations) -> u16 {
    let layers = mlp.layers();
    let (mut x, mut next) = ([zero(); WORDS], [zero(); WORDS]);
    let n_in = layers[0].n_in();
    let mut groups = n_in.div_ceil(4);
    let finite = pack_input(&a.acts[0][..n_in], mlp.input_inv(), &mut x[..groups]);
    let mut magnitudes = [zero(); WORDS];
    for (m, c) in magnitudes.iter_mut().zip(&x[..groups]) {
        *m = W(_mm256_abs_epi8(c.0), _mm256_abs_epi8(c.1));
    }
    let out = a.acts.last_mut().expect("invariant: at least input and output");
    for (k, layer) in layers.iter().enumerate() {
        let (xs, ms) = (&x[..groups], &magnitudes[..groups]);
        let last = k + 1 == layers.len();
        let g = layer.n_out().div_ceil(4);
        let mut to = if last {
            To::Rows(&mut *out, mlp.output() == super::Output::Relu)
        } else {
            next[..g].fill(zero());
            To::Codes(&mut next[..g])
        };
        if k == 0 {
            layer_forward::<true>(layer, xs, ms, &mut to)
        } else {
            layer_forward::<false>(layer, xs, ms, &mut to)
        }
        if !last {
            std::mem::swap(&mut x, &mut next);
            groups = g;
        }
    }
    finite
}
