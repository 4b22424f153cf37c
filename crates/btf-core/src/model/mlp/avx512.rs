//! The AVX-512F + FMA kernels: one zmm register per [`Lane`].
//!
//! Forward: blocks of up to 16 output neurons, each with its accumulator in a register, so one
//! load of an input row feeds up to 16 FMAs whose weights are broadcast from memory (LLVM folds
//! `set1` of a load into the FMA's `{1to16}` operand). Backward: blocks of 8 input rows, whose
//! values and d loss / d input accumulators stay in registers while the output neurons stream
//! past; the per-lane weight gradients are read, fused-multiply-added and written once each.
//! Sums run in the Baseline's order except in forward blocks of fewer than 8 neurons (even and
//! odd inputs summed apart), so results differ from it only by rounding.

#![allow(
    clippy::needless_range_loop,
    reason = "explicit lane and row indices keep the kernels in the shape LLVM vectorises, and comparable to the WGSL twin"
)]

use std::arch::x86_64::*;

use super::{Activations, LANES, Lane, Layer, Mlp, MlpGrads};

const _: () = assert!(LANES == 16, "one zmm register holds one Lane");

/// One [`Lane`] into a register (shared by the int8 kernel and the block encoder).
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) fn load(l: &Lane) -> __m512 {
    // SAFETY: `l` is 16 readable f32 (64 bytes) and `loadu` has no alignment requirement.
    unsafe { _mm512_loadu_ps(l.as_ptr()) }
}

/// A register into one [`Lane`].
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) fn store(l: &mut Lane, v: __m512) {
    // SAFETY: `l` is 16 writable f32 (64 bytes) and `storeu` has no alignment requirement.
    unsafe { _mm512_storeu_ps(l.as_mut_ptr(), v) }
}

/// Output rows `j0..j0 + R` of one layer: act(bias[j] + sum_i weight[j][i] * input[i]).
#[target_feature(enable = "avx512f,fma")]
#[inline]
fn forward_rows<const R: usize>(layer: &Layer, j0: usize, input: &[Lane], output: &mut [Lane], relu: bool) {
    let n_in = layer.n_in;
    let input = &input[..n_in];
    let w = &layer.weight[j0 * n_in..(j0 + R) * n_in];
    // Weights are read unchecked below: indexing `w` leaves a bounds check per FMA (LLVM cannot
    // prove r * n_in + i < R * n_in), which measured ~1.6x slower.
    let zero = _mm512_setzero_ps();
    let mut acc = [zero; R];
    for r in 0..R {
        acc[r] = _mm512_set1_ps(layer.bias[j0 + r]);
    }
    // Fewer than 8 accumulators cannot hide the FMA latency: interleave a second set over
    // odd inputs (compile-time choice; it only changes the rounding order).
    let mut odd = [zero; R];
    let split = R < 8;
    let mut i = 0;
    if split {
        for pair in input.chunks_exact(2) {
            let (x0, x1) = (load(&pair[0]), load(&pair[1]));
            for r in 0..R {
                // SAFETY: r < R and i + 1 < n_in (`pair` is inputs i and i + 1 of
                // `input[..n_in]`), so both indices are below R * n_in = w.len().
                let (w0, w1) = unsafe { (*w.get_unchecked(r * n_in + i), *w.get_unchecked(r * n_in + i + 1)) };
                acc[r] = _mm512_fmadd_ps(_mm512_set1_ps(w0), x0, acc[r]);
                odd[r] = _mm512_fmadd_ps(_mm512_set1_ps(w1), x1, odd[r]);
            }
            i += 2;
        }
    }
    for x in &input[i..] {
        let x = load(x);
        for r in 0..R {
            // SAFETY: r < R and i < n_in (`x` is input i of `input[..n_in]`), so the index is
            // below R * n_in = w.len().
            let wi = unsafe { *w.get_unchecked(r * n_in + i) };
            acc[r] = _mm512_fmadd_ps(_mm512_set1_ps(wi), x, acc[r]);
        }
        i += 1;
    }
    let out = &mut output[j0..j0 + R];
    for r in 0..R {
        let mut v = if split { _mm512_add_ps(acc[r], odd[r]) } else { acc[r] };
        if relu {
            v = _mm512_max_ps(v, zero);
        }
        store(&mut out[r], v);
    }
}

/// One layer over a block: output[j] = act(bias[j] + sum_i weight[j][i] * input[i]).
#[target_feature(enable = "avx512f,fma")]
pub(super) fn layer_forward(layer: &Layer, input: &[Lane], output: &mut [Lane], relu: bool) {
    let n_out = layer.n_out;
    let mut j = 0;
    while n_out - j >= 16 {
        forward_rows::<16>(layer, j, input, output, relu);
        j += 16;
    }
    if n_out - j >= 8 {
        forward_rows::<8>(layer, j, input, output, relu);
        j += 8;
    }
    match n_out - j {
        0 => {}
        1 => forward_rows::<1>(layer, j, input, output, relu),
        2 => forward_rows::<2>(layer, j, input, output, relu),
        3 => forward_rows::<3>(layer, j, input, output, relu),
        4 => forward_rows::<4>(layer, j, input, output, relu),
        5 => forward_rows::<5>(layer, j, input, output, relu),
        6 => forward_rows::<6>(layer, j, input, output, relu),
        _ => forward_rows::<7>(layer, j, input, output, relu),
    }
}

/// Input rows `i0..i0 + C` of d loss / d input: delta_in[i] = sum_j weight[j][i] * delta_out[j].
#[target_feature(enable = "avx512f,fma")]
#[inline]
fn delta_in_cols<const C: usize>(layer: &Layer, i0: usize, delta_out: &[Lane], delta_in: &mut [Lane]) {
    let mut di = [_mm512_setzero_ps(); C];
    for (d, wrow) in delta_out[..layer.n_out].iter().zip(layer.weight.chunks_exact(layer.n_in)) {
        let d = load(d);
        let w = &wrow[i0..i0 + C];
        for c in 0..C {
            di[c] = _mm512_fmadd_ps(_mm512_set1_ps(w[c]), d, di[c]);
        }
    }
    let out = &mut delta_in[i0..i0 + C];
    for c in 0..C {
        store(&mut out[c], di[c]);
    }
}

/// Weight-gradient rows `j0..j0 + R`, inputs `i0..i0 + 16`: g[j][i] += sum over lanes l of
/// delta_out[j][l] * xt[l][i], summed in lane order.
#[target_feature(enable = "avx512f,fma")]
#[inline]
fn wgrad_rows<const R: usize>(j0: usize, i0: usize, stride: usize, delta_out: &[Lane], xt: &[f32], gw: &mut [f32]) {
    let chunk = |v: &[f32], at: usize| -> __m512 {
        let c: &[f32; 16] = v[at..at + 16].try_into().expect("invariant: a whole chunk");
        // SAFETY: `c` is 16 readable f32 and `loadu` has no alignment requirement.
        unsafe { _mm512_loadu_ps(c.as_ptr()) }
    };
    let mut acc = [_mm512_setzero_ps(); R];
    for r in 0..R {
        acc[r] = chunk(gw, (j0 + r) * stride + i0);
    }
    let d = &delta_out[j0..j0 + R];
    for l in 0..LANES {
        let xv = chunk(xt, l * stride + i0);
        for r in 0..R {
            acc[r] = _mm512_fmadd_ps(_mm512_set1_ps(d[r][l]), xv, acc[r]);
        }
    }
    for r in 0..R {
        let at = (j0 + r) * stride + i0;
        let c: &mut [f32; 16] = (&mut gw[at..at + 16]).try_into().expect("invariant: a whole chunk");
        // SAFETY: `c` is 16 writable f32 and `storeu` has no alignment requirement.
        unsafe { _mm512_storeu_ps(c.as_mut_ptr(), acc[r]) }
    }
}

/// One layer's backward pass over a block: masks `delta_out` by the ReLU (post-activation
/// `y` > 0, in place), accumulates the bias gradient lanes and the weight gradient (`gw`,
/// [n_out][stride], from the transposed input `xt`, [LANES][stride]), writes `delta_in`.
#[allow(clippy::too_many_arguments, reason = "the hot kernel takes its buffers explicitly")]
#[target_feature(enable = "avx512f,fma")]
pub(super) fn layer_backward(
    layer: &Layer,
    relu: bool,
    xt: &[f32],
    y: &[Lane],
    delta_out: &mut [Lane],
    delta_in: &mut [Lane],
    gw: &mut [f32],
    gb: &mut [Lane],
) {
    let (n_in, n_out) = (layer.n_in, layer.n_out);
    let zero = _mm512_setzero_ps();
    for ((d, y), b) in delta_out[..n_out].iter_mut().zip(&y[..n_out]).zip(&mut gb[..n_out]) {
        let mut dv = load(d);
        if relu {
            // Not (y <= 0), as the Baseline's test: a NaN activation keeps its delta.
            let live = _mm512_cmp_ps_mask::<_CMP_NLE_UQ>(load(y), zero);
            dv = _mm512_maskz_mov_ps(live, dv);
            store(d, dv);
        }
        store(b, _mm512_add_ps(load(b), dv));
    }
    let delta_out = &*delta_out;
    let mut i = 0;
    while n_in - i >= 8 {
        delta_in_cols::<8>(layer, i, delta_out, delta_in);
        i += 8;
    }
    match n_in - i {
        0 => {}
        1 => delta_in_cols::<1>(layer, i, delta_out, delta_in),
        2 => delta_in_cols::<2>(layer, i, delta_out, delta_in),
        3 => delta_in_cols::<3>(layer, i, delta_out, delta_in),
        4 => delta_in_cols::<4>(layer, i, delta_out, delta_in),
        5 => delta_in_cols::<5>(layer, i, delta_out, delta_in),
        6 => delta_in_cols::<6>(layer, i, delta_out, delta_in),
        _ => delta_in_cols::<7>(layer, i, delta_out, delta_in),
    }
    let stride = super::wgrad_stride(n_in);
    for i0 in (0..stride).step_by(16) {
        let mut j = 0;
        while n_out - j >= 8 {
            wgrad_rows::<8>(j, i0, stride, delta_out, xt, gw);
            j += 8;
        }
        match n_out - j {
            0 => {}
            1 => wgrad_rows::<1>(j, i0, stride, delta_out, xt, gw),
            2 => wgrad_rows::<2>(j, i0, stride, delta_out, xt, gw),
            3 => wgrad_rows::<3>(j, i0, stride, delta_out, xt, gw),
            4 => wgrad_rows::<4>(j, i0, stride, delta_out, xt, gw),
            5 => wgrad_rows::<5>(j, i0, stride, delta_out, xt, gw),
            6 => wgrad_rows::<6>(j, i0, stride, delta_out, xt, gw),
            _ => wgrad_rows::<7>(j, i0, stride, delta_out, xt, gw),
        }
    }
}

/// Forward pass over one block (see [`Mlp::forward`]).
#[target_feature(enable = "avx512f,fma")]
pub(super) fn forward(mlp: &Mlp, a: &mut Activations) {
    for (k, layer) in mlp.layers.iter().enumerate() {
        let (lo, hi) = a.acts.split_at_mut(k + 1);
        layer_forward(layer, &lo[k], &mut hi[0], mlp.relu_after(k));
    }
}

/// Backward pass over one block (see [`Mlp::backward`]).
#[target_feature(enable = "avx512f,fma")]
pub(super) fn backward(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
    for k in (0..mlp.layers.len()).rev() {
        let (lo, hi) = g.delta.split_at_mut(k + 1);
        super::transpose_input(&a.acts[k], mlp.layers[k].n_in, &mut g.xt);
        layer_backward(
            &mlp.layers[k],
            mlp.relu_after(k),
            &g.xt,
            &a.acts[k + 1],
            &mut hi[0],
            &mut lo[k],
            &mut g.weight[k],
            &mut g.bias[k],
        );
    }
}

/// [`super::softplus`] of every value of `rows`, 16 at a time: the same operations in the same
/// order (no fused multiply-adds; the divisions by 5040 and 17 stay divisions), so the same bits.
#[target_feature(enable = "avx512f")]
pub(super) fn softplus_rows(rows: &mut [Lane]) {
    let c = _mm512_set1_ps;
    const MAGIC: f32 = 12_582_912.0;
    for row in rows {
        let x = load(row);
        let ax = _mm512_abs_ps(x);
        // exp_nonpositive(-|x|)
        let e = {
            let x = _mm512_max_ps(_mm512_sub_ps(_mm512_setzero_ps(), ax), c(-87.0));
            let t = _mm512_add_ps(_mm512_mul_ps(x, c(std::f32::consts::LOG2_E)), c(MAGIC));
            let k = _mm512_sub_ps(t, c(MAGIC));
            let r =
                _mm512_sub_ps(_mm512_sub_ps(x, _mm512_mul_ps(k, c(0.693_145_75))), _mm512_mul_ps(k, c(1.428_606_8e-6)));
            let mut p = _mm512_add_ps(c(1.0 / 720.0), _mm512_div_ps(r, c(5040.0)));
            for k in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
                p = _mm512_add_ps(c(k), _mm512_mul_ps(r, p));
            }
            let ki = _mm512_sub_epi32(_mm512_castps_si512(t), _mm512_set1_epi32(MAGIC.to_bits() as i32));
            let scale = _mm512_slli_epi32::<23>(_mm512_add_epi32(ki, _mm512_set1_epi32(127)));
            _mm512_mul_ps(p, _mm512_castsi512_ps(scale))
        };
        // ln_1p_unit(e)
        let s = _mm512_div_ps(e, _mm512_add_ps(c(2.0), e));
        let s2 = _mm512_mul_ps(s, s);
        let mut q = _mm512_add_ps(c(1.0 / 15.0), _mm512_div_ps(s2, c(17.0)));
        for k in [1.0 / 13.0, 1.0 / 11.0, 1.0 / 9.0, 1.0 / 7.0, 1.0 / 5.0, 1.0 / 3.0, 1.0] {
            q = _mm512_add_ps(c(k), _mm512_mul_ps(s2, q));
        }
        let ln = _mm512_mul_ps(_mm512_mul_ps(c(2.0), s), q);
        store(row, _mm512_add_ps(_mm512_max_ps(x, _mm512_setzero_ps()), ln));
    }
}
