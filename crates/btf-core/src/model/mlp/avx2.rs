//! The AVX2 + FMA kernels: two ymm registers per [`Lane`], the same blocking as the AVX-512 kernels
//! scaled to 16 registers (4 output neurons forward, 4 input rows for d loss / d input, the
//! weight gradient 16 inputs (two ymm chunks) and 4 rows at a time).

#![allow(
    clippy::needless_range_loop,
    reason = "explicit lane and row indices keep the kernels in the shape LLVM vectorises, and comparable to the WGSL twin"
)]

use std::arch::x86_64::*;

use super::{Activations, LANES, Lane, Layer, Mlp, MlpGrads};

const _: () = assert!(LANES == 16, "two ymm registers hold one Lane");
const _: () = assert!(super::WGRAD_CHUNK.is_multiple_of(16), "the weight gradient takes 16 inputs at a time");

/// One Lane in two ymm registers (lanes 0..8, 8..16); shared by every AVX2 kernel (the int8
/// MLP's, the block encoder's).
#[derive(Clone, Copy)]
pub(crate) struct V(pub(crate) __m256, pub(crate) __m256);

#[target_feature(enable = "avx2")]
#[inline]
fn zero() -> V {
    V(_mm256_setzero_ps(), _mm256_setzero_ps())
}

#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn splat(s: f32) -> V {
    V(_mm256_set1_ps(s), _mm256_set1_ps(s))
}

#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn load(l: &Lane) -> V {
    let (lo, hi) = l.split_at(8);
    // SAFETY: `lo` and `hi` are 8 readable f32 (32 bytes) each and `loadu` has no alignment
    // requirement.
    unsafe { V(_mm256_loadu_ps(lo.as_ptr()), _mm256_loadu_ps(hi.as_ptr())) }
}

#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn store(l: &mut Lane, v: V) {
    let (lo, hi) = l.split_at_mut(8);
    // SAFETY: `lo` and `hi` are 8 writable f32 (32 bytes) each and `storeu` has no alignment
    // requirement.
    unsafe {
        _mm256_storeu_ps(lo.as_mut_ptr(), v.0);
        _mm256_storeu_ps(hi.as_mut_ptr(), v.1);
    }
}

/// s * b + c, fused, for a scalar s broadcast once.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn fmadd_s(s: f32, b: V, c: V) -> V {
    let s = _mm256_set1_ps(s);
    V(_mm256_fmadd_ps(s, b.0, c.0), _mm256_fmadd_ps(s, b.1, c.1))
}

#[target_feature(enable = "avx2")]
#[inline]
fn add(a: V, b: V) -> V {
    V(_mm256_add_ps(a.0, b.0), _mm256_add_ps(a.1, b.1))
}

/// Output rows `j0..j0 + R` of one layer: act(bias[j] + sum_i weight[j][i] * input[i]).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn forward_rows<const R: usize>(layer: &Layer, j0: usize, input: &[Lane], output: &mut [Lane], relu: bool) {
    let n_in = layer.n_in;
    let input = &input[..n_in];
    let w = &layer.weight[j0 * n_in..(j0 + R) * n_in];
    // Weights are read unchecked below: indexing `w` leaves a bounds check per FMA (LLVM cannot
    // prove r * n_in + i < R * n_in), which measured ~1.6x slower.
    let mut acc = [zero(); R];
    for r in 0..R {
        acc[r] = splat(layer.bias[j0 + r]);
    }
    // Fewer than 4 neurons (8 registers) cannot hide the FMA latency: interleave a second
    // set over odd inputs (compile-time choice; it only changes the rounding order).
    let mut odd = [zero(); R];
    let split = R < 4;
    let mut i = 0;
    if split {
        for pair in input.chunks_exact(2) {
            let (x0, x1) = (load(&pair[0]), load(&pair[1]));
            for r in 0..R {
                // SAFETY: r < R and i + 1 < n_in (`pair` is inputs i and i + 1 of
                // `input[..n_in]`), so both indices are below R * n_in = w.len().
                let (w0, w1) = unsafe { (*w.get_unchecked(r * n_in + i), *w.get_unchecked(r * n_in + i + 1)) };
                acc[r] = fmadd_s(w0, x0, acc[r]);
                odd[r] = fmadd_s(w1, x1, odd[r]);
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
            acc[r] = fmadd_s(wi, x, acc[r]);
        }
        i += 1;
    }
    let z = _mm256_setzero_ps();
    let out = &mut output[j0..j0 + R];
    for r in 0..R {
        let mut v = if split { add(acc[r], odd[r]) } else { acc[r] };
        if relu {
            v = V(_mm256_max_ps(v.0, z), _mm256_max_ps(v.1, z));
        }
        store(&mut out[r], v);
    }
}

/// One layer over a block: output[j] = act(bias[j] + sum_i weight[j][i] * input[i]).
#[target_feature(enable = "avx2,fma")]
pub(super) fn layer_forward(layer: &Layer, input: &[Lane], output: &mut [Lane], relu: bool) {
    let n_out = layer.n_out;
    let mut j = 0;
    while n_out - j >= 4 {
        forward_rows::<4>(layer, j, input, output, relu);
        j += 4;
    }
    match n_out - j {
        0 => {}
        1 => forward_rows::<1>(layer, j, input, output, relu),
        2 => forward_rows::<2>(layer, j, input, output, relu),
        _ => forward_rows::<3>(layer, j, input, output, relu),
    }
}

/// Input rows `i0..i0 + C` of d loss / d input: delta_in[i] = sum_j weight[j][i] * delta_out[j].
#[target_feature(enable = "avx2,fma")]
#[inline]
fn delta_in_cols<const C: usize>(layer: &Layer, i0: usize, delta_out: &[Lane], delta_in: &mut [Lane]) {
    let mut di = [zero(); C];
    for (d, wrow) in delta_out[..layer.n_out].iter().zip(layer.weight.chunks_exact(layer.n_in)) {
        let d = load(d);
        let w = &wrow[i0..i0 + C];
        for c in 0..C {
            di[c] = fmadd_s(w[c], d, di[c]);
        }
    }
    let out = &mut delta_in[i0..i0 + C];
    for c in 0..C {
        store(&mut out[c], di[c]);
    }
}

/// Weight-gradient rows `j0..j0 + R` (R <= 4), inputs `i0..i0 + 16` (two ymm chunks): g[j][i]
/// += sum over lanes l of delta_out[j][l] * xt[l][i], summed in lane order onto the stored
/// value; two loads and R broadcasts per lane for 2 R multiply-adds.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn wgrad_rows<const R: usize>(j0: usize, i0: usize, stride: usize, delta_out: &[Lane], xt: &[f32], gw: &mut [f32]) {
    let chunk = |v: &[f32], at: usize| -> __m256 {
        let c: &[f32; 8] = v[at..at + 8].try_into().expect("invariant: a whole chunk");
        // SAFETY: `c` is 8 readable f32 and `loadu` has no alignment requirement.
        unsafe { _mm256_loadu_ps(c.as_ptr()) }
    };
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    for r in 0..R {
        let at = (j0 + r) * stride + i0;
        acc[r] = [chunk(gw, at), chunk(gw, at + 8)];
    }
    let d = &delta_out[j0..j0 + R];
    for (l, xl) in xt[..LANES * stride].chunks_exact(stride).enumerate() {
        let (x0, x1) = (chunk(xl, i0), chunk(xl, i0 + 8));
        for r in 0..R {
            let dv = _mm256_set1_ps(d[r][l]);
            acc[r] = [_mm256_fmadd_ps(dv, x0, acc[r][0]), _mm256_fmadd_ps(dv, x1, acc[r][1])];
        }
    }
    for r in 0..R {
        let at = (j0 + r) * stride + i0;
        for (h, v) in acc[r].into_iter().enumerate() {
            let c: &mut [f32; 8] = (&mut gw[at + 8 * h..at + 8 * h + 8]).try_into().expect("invariant: a whole chunk");
            // SAFETY: `c` is 8 writable f32 and `storeu` has no alignment requirement.
            unsafe { _mm256_storeu_ps(c.as_mut_ptr(), v) }
        }
    }
}

/// One layer's backward pass over a block: masks `delta_out` by the ReLU (post-activation
/// `y` > 0, in place), accumulates the bias gradient lanes and the weight gradient (`gw`,
/// [n_out][stride], from the transposed input `xt`, [LANES][stride]), writes `delta_in`.
#[allow(clippy::too_many_arguments, reason = "the hot kernel takes its buffers explicitly")]
#[target_feature(enable = "avx2,fma")]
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
    let z = _mm256_setzero_ps();
    for ((d, y), b) in delta_out[..n_out].iter_mut().zip(&y[..n_out]).zip(&mut gb[..n_out]) {
        let mut dv = load(d);
        if relu {
            // Not (y <= 0), as the Baseline's test: a NaN activation keeps its delta.
            let yv = load(y);
            let live = V(_mm256_cmp_ps::<_CMP_NLE_UQ>(yv.0, z), _mm256_cmp_ps::<_CMP_NLE_UQ>(yv.1, z));
            dv = V(_mm256_and_ps(live.0, dv.0), _mm256_and_ps(live.1, dv.1));
            store(d, dv);
        }
        store(b, add(load(b), dv));
    }
    let delta_out = &*delta_out;
    let mut i = 0;
    while n_in - i >= 4 {
        delta_in_cols::<4>(layer, i, delta_out, delta_in);
        i += 4;
    }
    match n_in - i {
        0 => {}
        1 => delta_in_cols::<1>(layer, i, delta_out, delta_in),
        2 => delta_in_cols::<2>(layer, i, delta_out, delta_in),
        _ => delta_in_cols::<3>(layer, i, delta_out, delta_in),
    }
    let stride = super::wgrad_stride(n_in);
    for i0 in (0..stride).step_by(16) {
        let mut j = 0;
        while n_out - j >= 4 {
            wgrad_rows::<4>(j, i0, stride, delta_out, xt, gw);
            j += 4;
        }
        match n_out - j {
            0 => {}
            1 => wgrad_rows::<1>(j, i0, stride, delta_out, xt, gw),
            2 => wgrad_rows::<2>(j, i0, stride, delta_out, xt, gw),
            _ => wgrad_rows::<3>(j, i0, stride, delta_out, xt, gw),
        }
    }
}

/// Forward pass over one block (see [`Mlp::forward`]).
#[target_feature(enable = "avx2,fma")]
pub(super) fn forward(mlp: &Mlp, a: &mut Activations) {
    for (k, layer) in mlp.layers.iter().enumerate() {
        let (lo, hi) = a.acts.split_at_mut(k + 1);
        layer_forward(layer, &lo[k], &mut hi[0], mlp.relu_after(k));
    }
}

/// The 8 x 8 transpose of eight ymm rows: element i of output m is element m of row i. Pairs
/// of rows interleaved, then quads, then the 128-bit halves exchanged (24 shuffles); shared by
/// the backward pass's input transpose and the encoder's 8-channel fetch.
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    let t = [
        _mm256_unpacklo_ps(r[0], r[1]),
        _mm256_unpackhi_ps(r[0], r[1]),
        _mm256_unpacklo_ps(r[2], r[3]),
        _mm256_unpackhi_ps(r[2], r[3]),
        _mm256_unpacklo_ps(r[4], r[5]),
        _mm256_unpackhi_ps(r[4], r[5]),
        _mm256_unpacklo_ps(r[6], r[7]),
        _mm256_unpackhi_ps(r[6], r[7]),
    ];
    // Columns (c, c + 4) of rows 0..4 (u[c]) and 4..8 (u[4 + c]), c = 0, 1, 2, 3.
    let u = [
        _mm256_shuffle_ps::<0x44>(t[0], t[2]),
        _mm256_shuffle_ps::<0xEE>(t[0], t[2]),
        _mm256_shuffle_ps::<0x44>(t[1], t[3]),
        _mm256_shuffle_ps::<0xEE>(t[1], t[3]),
        _mm256_shuffle_ps::<0x44>(t[4], t[6]),
        _mm256_shuffle_ps::<0xEE>(t[4], t[6]),
        _mm256_shuffle_ps::<0x44>(t[5], t[7]),
        _mm256_shuffle_ps::<0xEE>(t[5], t[7]),
    ];
    std::array::from_fn(|m| {
        let c = m % 4;
        if m < 4 {
            _mm256_permute2f128_ps::<0x20>(u[c], u[4 + c])
        } else {
            _mm256_permute2f128_ps::<0x31>(u[c], u[4 + c])
        }
    })
}

/// [`super::transpose_input`] in 8 x 8 blocks of ymm shuffles ([`transpose8`]; rows past the
/// last whole block and the zero padding one value at a time): the same values, since a
/// transpose only moves them.
#[target_feature(enable = "avx2")]
pub(super) fn transpose_input(x: &[Lane], n_in: usize, xt: &mut [f32]) {
    let stride = super::wgrad_stride(n_in);
    let whole = n_in / 8 * 8;
    for i0 in (0..whole).step_by(8) {
        for l0 in [0, 8] {
            let r: [__m256; 8] = std::array::from_fn(|k| {
                let c: &[f32; 8] = x[i0 + k][l0..l0 + 8].try_into().expect("invariant: 8 lanes");
                // SAFETY: `c` is 8 readable f32 and `loadu` has no alignment requirement.
                unsafe { _mm256_loadu_ps(c.as_ptr()) }
            });
            // out[m] holds lane l0 + m of rows i0..i0 + 8.
            for (m, v) in transpose8(r).into_iter().enumerate() {
                let at = (l0 + m) * stride + i0;
                let c: &mut [f32; 8] = (&mut xt[at..at + 8]).try_into().expect("invariant: a whole chunk");
                // SAFETY: `c` is 8 writable f32 and `storeu` has no alignment requirement.
                unsafe { _mm256_storeu_ps(c.as_mut_ptr(), v) }
            }
        }
    }
    for (l, out) in xt[..LANES * stride].chunks_exact_mut(stride).enumerate() {
        for (o, row) in out[whole..n_in].iter_mut().zip(&x[whole..n_in]) {
            *o = row[l];
        }
        out[n_in..].fill(0.0);
    }
}

/// Backward pass over one block (see [`Mlp::backward`]).
#[target_feature(enable = "avx2,fma")]
pub(super) fn backward(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
    for k in (0..mlp.layers.len()).rev() {
        let (lo, hi) = g.delta.split_at_mut(k + 1);
        transpose_input(&a.acts[k], mlp.layers[k].n_in, &mut g.xt);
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

/// [`super::softplus`] of every value of `rows`: the scalar function compiled for AVX2, which
/// LLVM vectorises 8 values at a time (Rust never contracts a multiply and an add into a fused
/// one, and FMA is not enabled here anyway: the same operations, so the same bits).
#[target_feature(enable = "avx2")]
pub(super) fn softplus_rows(rows: &mut [Lane]) {
    rows.iter_mut().flatten().for_each(|v| *v = super::softplus(*v));
}
