//! The AVX2 + FMA kernels: two ymm registers per [`Lane`], the same blocking as the AVX-512 kernels
//! scaled to 16 registers (4 output neurons forward, 4 input rows for d loss / d input, the
//! weight gradient 16 inputs (two ymm chunks) and 4 rows at a time, a last chunk of at most 8
//! inputs 8 wide). In the backward pass each delta takes its ReLU mask and joins its bias
//! gradient as the layer above stores it, and the input transpose exchanges 128-bit halves by
//! its loads: every value as the plain order computes it (the same bits).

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

/// The 8 f32 of `v` from `at` (a weight-gradient or transposed-input chunk).
#[target_feature(enable = "avx2")]
#[inline]
fn load8(v: &[f32], at: usize) -> __m256 {
    let c: &[f32; 8] = v[at..at + 8].try_into().expect("invariant: a whole chunk");
    // SAFETY: `c` is 8 readable f32 and `loadu` has no alignment requirement.
    unsafe { _mm256_loadu_ps(c.as_ptr()) }
}

/// [`load8`]'s store: `x` into the 8 f32 of `v` from `at`.
#[target_feature(enable = "avx2")]
#[inline]
fn store8(v: &mut [f32], at: usize, x: __m256) {
    let c: &mut [f32; 8] = (&mut v[at..at + 8]).try_into().expect("invariant: a whole chunk");
    // SAFETY: `c` is 8 writable f32 and `storeu` has no alignment requirement.
    unsafe { _mm256_storeu_ps(c.as_mut_ptr(), x) }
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

/// Where a layer's d loss / d input goes on to: the layer below's output, whose ReLU mask
/// (its post-activation `y` > 0, where `relu`) the delta takes and whose per-lane bias
/// gradient `gb` it is added to, as the delta is stored (one pass over the rows fewer).
struct Below<'a> {
    relu: bool,
    y: &'a [Lane],
    gb: &'a mut [Lane],
}

/// Masks a row's delta `dv` by its ReLU where `relu` (post-activation `y` > 0; not (y <= 0),
/// as the Baseline's test: a NaN activation keeps its delta) and adds it to the row's bias
/// gradient lanes `gb`.
#[target_feature(enable = "avx2")]
#[inline]
fn mask_and_bias(relu: bool, y: &Lane, gb: &mut Lane, mut dv: V) -> V {
    if relu {
        let (yv, z) = (load(y), _mm256_setzero_ps());
        let live = V(_mm256_cmp_ps::<_CMP_NLE_UQ>(yv.0, z), _mm256_cmp_ps::<_CMP_NLE_UQ>(yv.1, z));
        dv = V(_mm256_and_ps(live.0, dv.0), _mm256_and_ps(live.1, dv.1));
    }
    store(gb, add(load(gb), dv));
    dv
}

/// Input rows `i0..i0 + C` of d loss / d input: delta_in[i] = sum_j weight[j][i] * delta_out[j],
/// masked and summed into the bias gradient of the layer `below` where there is one.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn delta_in_cols<const C: usize>(
    layer: &Layer,
    i0: usize,
    delta_out: &[Lane],
    delta_in: &mut [Lane],
    below: &mut Option<Below>,
) {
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
        let v = match below {
            Some(b) => mask_and_bias(b.relu, &b.y[i0 + c], &mut b.gb[i0 + c], di[c]),
            None => di[c],
        };
        store(&mut out[c], v);
    }
}

/// Weight-gradient rows `j0..j0 + R` (R <= 4), inputs `i0..i0 + 16` (two ymm chunks): g[j][i]
/// += sum over lanes l of delta_out[j][l] * xt[l][i], summed in lane order onto the stored
/// value; two loads and R broadcasts per lane for 2 R multiply-adds.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn wgrad_rows<const R: usize>(j0: usize, i0: usize, stride: usize, delta_out: &[Lane], xt: &[f32], gw: &mut [f32]) {
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    for r in 0..R {
        let at = (j0 + r) * stride + i0;
        acc[r] = [load8(gw, at), load8(gw, at + 8)];
    }
    let d = &delta_out[j0..j0 + R];
    for (l, xl) in xt[..LANES * stride].chunks_exact(stride).enumerate() {
        let (x0, x1) = (load8(xl, i0), load8(xl, i0 + 8));
        for r in 0..R {
            let dv = _mm256_set1_ps(d[r][l]);
            acc[r] = [_mm256_fmadd_ps(dv, x0, acc[r][0]), _mm256_fmadd_ps(dv, x1, acc[r][1])];
        }
    }
    for r in 0..R {
        let at = (j0 + r) * stride + i0;
        store8(gw, at, acc[r][0]);
        store8(gw, at + 8, acc[r][1]);
    }
}

/// Weight-gradient rows `j0..j0 + R` (R <= 8), inputs `i0..i0 + 8` (one ymm chunk): a layer's
/// last chunk where it holds 1 to 8 real inputs (the first layer's 24: inputs 16..24), which
/// [`wgrad_rows`] would take 16 wide with 8 or more zero columns; each gradient summed as
/// there.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn wgrad_rows8<const R: usize>(j0: usize, i0: usize, stride: usize, delta_out: &[Lane], xt: &[f32], gw: &mut [f32]) {
    let mut acc = [_mm256_setzero_ps(); R];
    for r in 0..R {
        acc[r] = load8(gw, (j0 + r) * stride + i0);
    }
    let d = &delta_out[j0..j0 + R];
    for (l, xl) in xt[..LANES * stride].chunks_exact(stride).enumerate() {
        let x = load8(xl, i0);
        for r in 0..R {
            acc[r] = _mm256_fmadd_ps(_mm256_set1_ps(d[r][l]), x, acc[r]);
        }
    }
    for r in 0..R {
        store8(gw, (j0 + r) * stride + i0, acc[r]);
    }
}

/// One layer's backward pass over a block, from its delta `delta_out` (already masked by its
/// ReLU and summed into its bias gradient): accumulates the weight gradient (`gw`,
/// [n_out][stride], from the transposed input `xt`, [LANES][stride]) and writes `delta_in`
/// (masked and summed into the bias gradient of the layer `below`, where there is one).
#[target_feature(enable = "avx2,fma")]
fn layer_backward(
    layer: &Layer,
    xt: &[f32],
    delta_out: &[Lane],
    delta_in: &mut [Lane],
    gw: &mut [f32],
    mut below: Option<Below>,
) {
    let (n_in, n_out) = (layer.n_in, layer.n_out);
    let mut i = 0;
    while n_in - i >= 4 {
        delta_in_cols::<4>(layer, i, delta_out, delta_in, &mut below);
        i += 4;
    }
    match n_in - i {
        0 => {}
        1 => delta_in_cols::<1>(layer, i, delta_out, delta_in, &mut below),
        2 => delta_in_cols::<2>(layer, i, delta_out, delta_in, &mut below),
        _ => delta_in_cols::<3>(layer, i, delta_out, delta_in, &mut below),
    }
    let (stride, read) = (super::wgrad_stride(n_in), read_width(n_in));
    // Whole 16-input chunks up to `wide`; past it a last chunk of at most 8 inputs (zero
    // columns past n_in) 8 wide, where `read` ends 8 short of a whole chunk.
    let wide = read / 16 * 16;
    for i0 in (0..wide).step_by(16) {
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
    if wide < read {
        let mut j = 0;
        while n_out - j >= 8 {
            wgrad_rows8::<8>(j, wide, stride, delta_out, xt, gw);
            j += 8;
        }
        match n_out - j {
            0 => {}
            1 => wgrad_rows8::<1>(j, wide, stride, delta_out, xt, gw),
            2 => wgrad_rows8::<2>(j, wide, stride, delta_out, xt, gw),
            3 => wgrad_rows8::<3>(j, wide, stride, delta_out, xt, gw),
            4 => wgrad_rows8::<4>(j, wide, stride, delta_out, xt, gw),
            5 => wgrad_rows8::<5>(j, wide, stride, delta_out, xt, gw),
            6 => wgrad_rows8::<6>(j, wide, stride, delta_out, xt, gw),
            _ => wgrad_rows8::<7>(j, wide, stride, delta_out, xt, gw),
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
/// of rows interleaved, then quads, then the 128-bit halves exchanged (24 shuffles): the
/// encoder's 8-channel fetch and the training scatter's gradient rows ([`transpose8_rows`], for
/// the backward pass's input, exchanges the halves by its loads instead).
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

/// The 8 x 8 transpose of rows `rows[0..8]`' lanes `l0..l0 + 8`, returned as eight ymm (output m
/// holds lane l0 + m of the eight rows). The 128-bit halves are exchanged by the loads: each
/// register is built from two 4-lane loads (rows i and i + 4, `vinsertf128` from memory), so
/// only in-lane shuffles follow (16, where [`transpose8`] takes 24, 8 of them the cross-lane
/// `vperm2f128` that Zen 1 runs at a third of the rate): the same values, since a transpose
/// only moves them.
#[target_feature(enable = "avx2")]
#[inline]
fn transpose8_rows(rows: &[Lane], l0: usize) -> [__m256; 8] {
    let half = |row: &Lane, at: usize| -> __m128 {
        let c: &[f32; 4] = row[at..at + 4].try_into().expect("invariant: 4 lanes");
        // SAFETY: `c` is 4 readable f32 and `loadu` has no alignment requirement.
        unsafe { _mm_loadu_ps(c.as_ptr()) }
    };
    // r[k]: lanes l0..l0 + 4 of rows k (low half) and k + 4 (high half) for k < 4, lanes
    // l0 + 4..l0 + 8 of rows k - 4 and k for k >= 4.
    let r: [__m256; 8] = std::array::from_fn(|k| {
        let (i, at) = if k < 4 { (k, l0) } else { (k - 4, l0 + 4) };
        _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(half(&rows[i], at)), half(&rows[i + 4], at))
    });
    // In-lane 4 x 4 transposes of r[0..4] and r[4..8]: output m < 4 holds lane l0 + m of rows
    // 0..4 (low) and 4..8 (high); m >= 4 lane l0 + m.
    let quad = |q: [__m256; 4]| -> [__m256; 4] {
        let t0 = _mm256_unpacklo_ps(q[0], q[1]);
        let t1 = _mm256_unpackhi_ps(q[0], q[1]);
        let t2 = _mm256_unpacklo_ps(q[2], q[3]);
        let t3 = _mm256_unpackhi_ps(q[2], q[3]);
        [
            _mm256_shuffle_ps::<0x44>(t0, t2),
            _mm256_shuffle_ps::<0xEE>(t0, t2),
            _mm256_shuffle_ps::<0x44>(t1, t3),
            _mm256_shuffle_ps::<0xEE>(t1, t3),
        ]
    };
    let (a, b) = (quad([r[0], r[1], r[2], r[3]]), quad([r[4], r[5], r[6], r[7]]));
    [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]]
}

/// [`super::transpose_input`] in 8 x 8 blocks ([`transpose8_rows`]; rows past the last whole
/// block and the zero padding one value at a time), up to [`read_width`] columns (the first
/// layer's 24 inputs: no padding to write): the same values, since a transpose only moves them.
#[target_feature(enable = "avx2")]
pub(super) fn transpose_input(x: &[Lane], n_in: usize, xt: &mut [f32]) {
    let stride = super::wgrad_stride(n_in);
    let whole = n_in / 8 * 8;
    for i0 in (0..whole).step_by(8) {
        for l0 in [0, 8] {
            // out[m] holds lane l0 + m of rows i0..i0 + 8.
            for (m, v) in transpose8_rows(&x[i0..i0 + 8], l0).into_iter().enumerate() {
                store8(xt, (l0 + m) * stride + i0, v);
            }
        }
    }
    let read = read_width(n_in);
    if whole == read {
        return;
    }
    for (l, out) in xt[..LANES * stride].chunks_exact_mut(stride).enumerate() {
        for (o, row) in out[whole..n_in].iter_mut().zip(&x[whole..n_in]) {
            *o = row[l];
        }
        for o in &mut out[n_in..read] {
            *o = 0.0;
        }
    }
}

/// The columns of the transposed input (and of the weight gradient) that [`layer_backward`]
/// reads for a layer of `n_in` inputs: whole 16-input chunks, the last one 8 wide where 8 or
/// more of its columns would be padding. [`transpose_input`] writes these (the padding among
/// them zero) and leaves the rest of the row as it was.
pub(super) fn read_width(n_in: usize) -> usize {
    let stride = super::wgrad_stride(n_in);
    if stride - n_in >= 8 { stride - 8 } else { stride }
}

/// Backward pass over one block (see [`Mlp::backward`]). The output layer's delta is masked
/// (an [`super::Output::Relu`]) and summed into its bias gradient first; every lower layer's
/// as the layer above writes it.
#[target_feature(enable = "avx2,fma")]
pub(super) fn backward(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
    let n = mlp.layers.len();
    let relu = mlp.relu_after(n - 1);
    for ((d, y), b) in g.delta[n].iter_mut().zip(&a.acts[n]).zip(&mut g.bias[n - 1]) {
        let dv = mask_and_bias(relu, y, b, load(d));
        store(d, dv);
    }
    for k in (0..n).rev() {
        let (lo, hi) = g.delta.split_at_mut(k + 1);
        let layer = &mlp.layers[k];
        transpose_input(&a.acts[k], layer.n_in, &mut g.xt);
        let below = match k {
            0 => None,
            _ => Some(Below { relu: mlp.relu_after(k - 1), y: &a.acts[k], gb: &mut g.bias[k - 1] }),
        };
        layer_backward(layer, &g.xt, &hi[0], &mut lo[k], &mut g.weight[k], below);
    }
}

/// [`super::softplus`] of every value of `rows`: the scalar function compiled for AVX2, which
/// LLVM vectorises 8 values at a time (Rust never contracts a multiply and an add into a fused
/// one, and FMA is not enabled here anyway: the same operations, so the same bits).
#[target_feature(enable = "avx2")]
pub(super) fn softplus_rows(rows: &mut [Lane]) {
    rows.iter_mut().flatten().for_each(|v| *v = super::softplus(*v));
}
