//! The MLP that recombines features into RGB, evaluated on blocks of [`LANES`] queries at once.
//!
//! Activations are stored feature-major ("structure of arrays"): one `[f32; LANES]` row per
//! neuron, so each weight is broadcast against a whole row and the inner loop is one fused
//! multiply-add per lane. Three variants are picked at run time ([`Kernel::detect`]):
//!
//! - `Avx512` and `Avx2Fma` are written with `std::arch` intrinsics (modules `avx512`, `avx2`):
//!   LLVM did not vectorise the generic code across lanes well (scalar FMAs, spilled
//!   accumulators, ~6 GFLOP/s). Forward keeps up to 16 output neurons' accumulators in
//!   registers so one load of an input row feeds 16 FMAs, weights broadcast from memory.
//!   Backward computes d loss / d input with 8 (AVX-512) or 4 (AVX2) input rows' sums in
//!   registers while the output neurons stream past, then the weight gradient as a small matrix
//!   product over the block's lanes, delta_out [n_out][LANES] x input^T [LANES][n_in], into a flat
//!   [n_out][n_in] buffer (4 KB for a 32 x 32 layer: it stays in L1), 8 output neurons'
//!   accumulators in registers and one input chunk loaded per 8 multiply-adds.
//! - `Baseline` is the portable generic code (SSE2 on x86-64, no FMA): the fallback, and the
//!   reference the SIMD kernels are tested against. Four output neurons share each input load.
//!
//! All variants sum in the same order (except the SIMD forward's blocks of fewer than 8 (AVX-512)
//! or 4 (AVX2) neurons, which split each sum over even and odd inputs to hide FMA latency), so
//! results differ only by rounding (a few ulps).
//!
//! Measured on the 2-core AVX-512 development machine (`benches/mlp.rs`, one thread, default
//! widths): forward ~0.75 us per block (~125 GFLOP/s, ~85% of a plain FMA loop's ~147).
//! Rejected for backward: per-lane weight-gradient accumulators (no sums over lanes, but
//! 2,912 lanes x 64 B = 186 KB read and written once per block, beyond L1: ~4.4 us per block;
//! 1 MB for a 128-wide network), output-major order (delta_in read-modify-written per neuron:
//! ~25% slower) and software prefetch of the gradient rows (no gain).
//!
//! GPU twin: `shaders/mlp.wgsl` (one query per invocation; same weight layout, same order).
#![allow(
    clippy::needless_range_loop,
    reason = "explicit lane and row indices keep the kernels in the shape LLVM vectorises, and comparable to the WGSL twin"
)]

use crate::error::{Error, Result};
use crate::rng::Rng;

/// Queries per block.
pub const LANES: usize = 16;
/// One neuron's values over a block.
pub type Lane = [f32; LANES];

/// The widest layer accepted.
pub const MAX_WIDTH: usize = 256;

/// A dense layer: `weight` is [n_out][n_in] row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Layer {
    /// Inputs.
    pub n_in: usize,
    /// Outputs.
    pub n_out: usize,
    /// Weights, [n_out][n_in].
    pub weight: Vec<f32>,
    /// Biases, [n_out].
    pub bias: Vec<f32>,
}

/// A ReLU MLP: ReLU after every hidden layer, and after the output layer when `output_relu`
/// (the seed's runtime applies it after every layer, which keeps outputs non-negative).
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Layer>,
    /// ReLU on the output layer.
    pub output_relu: bool,
}

/// Which compiled variant of the kernels runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// AVX-512F with FMA.
    Avx512,
    /// AVX2 with FMA.
    Avx2Fma,
    /// Baseline (SSE2 on x86-64), no FMA.
    Baseline,
}

impl Kernel {
    /// The best variant this CPU supports.
    pub fn detect() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        {
            if let Some(k) = [Kernel::Avx512, Kernel::Avx2Fma].into_iter().find(|k| k.is_supported()) {
                return k;
            }
        }
        Kernel::Baseline
    }

    /// Whether this CPU has the variant's instructions (`std` caches the CPUID query, so this
    /// is a load and a test).
    #[cfg(target_arch = "x86_64")]
    fn is_supported(self) -> bool {
        let fma = std::is_x86_feature_detected!("fma");
        match self {
            Kernel::Avx512 => fma && std::is_x86_feature_detected!("avx512f"),
            Kernel::Avx2Fma => fma && std::is_x86_feature_detected!("avx2"),
            Kernel::Baseline => true,
        }
    }

    /// Off x86-64 every variant runs the Baseline code, so all are supported ([`Kernel::detect`]
    /// still names `Baseline`).
    #[cfg(not(target_arch = "x86_64"))]
    fn is_supported(self) -> bool {
        true
    }
}

impl Mlp {
    /// An MLP with the given widths (input first, output last; at least 2 entries), He-uniform
    /// weights, zero biases, and the last layer's biases set to `output_bias`.
    pub fn new(widths: &[usize], output_relu: bool, output_bias: &[f32], seed: u64) -> Result<Self> {
        if widths.len() < 2 {
            return Err(Error::InvalidArgument(format!("an MLP needs at least 2 widths, got {widths:?}")));
        }
        if let Some(w) = widths.iter().find(|&&w| w == 0 || w > MAX_WIDTH) {
            return Err(Error::InvalidArgument(format!("layer width {w} outside 1..={MAX_WIDTH}")));
        }
        let mut rng = Rng::new(seed);
        let mut layers = Vec::new();
        for pair in widths.windows(2) {
            let (n_in, n_out) = (pair[0], pair[1]);
            let bound = (6.0 / n_in as f32).sqrt();
            let weight = (0..n_in * n_out).map(|_| (rng.f32() * 2.0 - 1.0) * bound).collect();
            layers.push(Layer { n_in, n_out, weight, bias: vec![0.0; n_out] });
        }
        let last = layers.last_mut().expect("invariant: at least one layer");
        for (b, &o) in last.bias.iter_mut().zip(output_bias) {
            *b = o;
        }
        Ok(Self { layers, output_relu })
    }

    /// Checks the layer chain (used after loading).
    pub fn validate(&self) -> Result<()> {
        if self.layers.is_empty() {
            return Err(Error::InvalidArgument("an MLP needs at least one layer".into()));
        }
        for (k, l) in self.layers.iter().enumerate() {
            if l.weight.len() != l.n_in * l.n_out || l.bias.len() != l.n_out || l.n_in == 0 || l.n_out == 0 {
                return Err(Error::ShapeMismatch(format!("MLP layer {k}: inconsistent weight or bias sizes")));
            }
            if l.n_in > MAX_WIDTH || l.n_out > MAX_WIDTH {
                return Err(Error::InvalidArgument(format!("MLP layer {k} wider than {MAX_WIDTH}")));
            }
            if k > 0 && self.layers[k - 1].n_out != l.n_in {
                return Err(Error::ShapeMismatch(format!(
                    "MLP layer {k} takes {} inputs, previous gives {}",
                    l.n_in,
                    self.layers[k - 1].n_out
                )));
            }
        }
        Ok(())
    }

    /// Inputs.
    pub fn n_in(&self) -> usize {
        self.layers[0].n_in
    }
    /// Outputs.
    pub fn n_out(&self) -> usize {
        self.layers.last().map_or(0, |l| l.n_out)
    }
    /// Multiply-adds per query.
    pub fn macs(&self) -> usize {
        self.layers.iter().map(|l| l.n_in * l.n_out).sum()
    }
    /// Parameters.
    pub fn param_count(&self) -> usize {
        self.layers.iter().map(|l| l.weight.len() + l.bias.len()).sum()
    }
    /// Widths, input first.
    pub fn widths(&self) -> Vec<usize> {
        let mut w = vec![self.n_in()];
        w.extend(self.layers.iter().map(|l| l.n_out));
        w
    }
    fn relu_after(&self, k: usize) -> bool {
        k + 1 < self.layers.len() || self.output_relu
    }
}

#[inline(always)]
fn fma<const F: bool>(a: f32, b: f32, c: f32) -> f32 {
    if F { a.mul_add(b, c) } else { a * b + c }
}

/// One layer over a block: output[j] = act(bias[j] + sum_i weight[j][i] * input[i]).
#[inline(always)]
fn layer_forward<const F: bool>(layer: &Layer, input: &[Lane], output: &mut [Lane], relu: bool) {
    let n_in = layer.n_in;
    let mut j = 0;
    while j + 4 <= layer.n_out {
        let mut acc = [[0.0f32; LANES]; 4];
        for r in 0..4 {
            acc[r] = [layer.bias[j + r]; LANES];
        }
        let rows = [
            &layer.weight[j * n_in..(j + 1) * n_in],
            &layer.weight[(j + 1) * n_in..(j + 2) * n_in],
            &layer.weight[(j + 2) * n_in..(j + 3) * n_in],
            &layer.weight[(j + 3) * n_in..(j + 4) * n_in],
        ];
        for (i, x) in input[..n_in].iter().enumerate() {
            for r in 0..4 {
                let w = rows[r][i];
                for l in 0..LANES {
                    acc[r][l] = fma::<F>(w, x[l], acc[r][l]);
                }
            }
        }
        for r in 0..4 {
            if relu {
                for v in acc[r].iter_mut() {
                    *v = v.max(0.0);
                }
            }
            output[j + r] = acc[r];
        }
        j += 4;
    }
    while j < layer.n_out {
        let row = &layer.weight[j * n_in..(j + 1) * n_in];
        let mut acc = [layer.bias[j]; LANES];
        for (i, x) in input[..n_in].iter().enumerate() {
            for l in 0..LANES {
                acc[l] = fma::<F>(row[i], x[l], acc[l]);
            }
        }
        if relu {
            for v in acc.iter_mut() {
                *v = v.max(0.0);
            }
        }
        output[j] = acc;
        j += 1;
    }
}

/// Per-thread buffers of a forward pass: every layer's post-activation values over a block
/// (`acts[0]` is the input, `acts[k + 1]` the output of layer k).
#[derive(Clone, Debug)]
pub struct Activations {
    /// Rows per layer.
    pub acts: Vec<Vec<Lane>>,
}

impl Activations {
    /// Buffers for `mlp`.
    pub fn new(mlp: &Mlp) -> Self {
        Self { acts: mlp.widths().iter().map(|&w| vec![[0.0; LANES]; w]).collect() }
    }
    /// The input rows, to be filled by the encoder.
    pub fn input_mut(&mut self) -> &mut [Lane] {
        &mut self.acts[0]
    }
    /// The output rows after [`Mlp::forward`].
    pub fn output(&self) -> &[Lane] {
        self.acts.last().expect("invariant: at least input and output")
    }
}

#[inline(always)]
fn forward_generic<const F: bool>(mlp: &Mlp, a: &mut Activations) {
    for (k, layer) in mlp.layers.iter().enumerate() {
        let (lo, hi) = a.acts.split_at_mut(k + 1);
        layer_forward::<F>(layer, &lo[k], &mut hi[0], mlp.relu_after(k));
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn forward_avx512(mlp: &Mlp, a: &mut Activations) {
    for (k, layer) in mlp.layers.iter().enumerate() {
        let (lo, hi) = a.acts.split_at_mut(k + 1);
        avx512::layer_forward(layer, &lo[k], &mut hi[0], mlp.relu_after(k));
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn forward_avx2(mlp: &Mlp, a: &mut Activations) {
    for (k, layer) in mlp.layers.iter().enumerate() {
        let (lo, hi) = a.acts.split_at_mut(k + 1);
        avx2::layer_forward(layer, &lo[k], &mut hi[0], mlp.relu_after(k));
    }
}

/// Inputs per chunk of the weight-gradient product: one zmm (or two ymm) of f32. The rows of
/// [`MlpGrads`]' weight gradients and of the transposed input are padded to a multiple of it.
const WGRAD_CHUNK: usize = 16;

/// `n_in` rounded up to whole [`WGRAD_CHUNK`]s: the row stride of a layer's weight gradient.
fn wgrad_stride(n_in: usize) -> usize {
    n_in.div_ceil(WGRAD_CHUNK) * WGRAD_CHUNK
}

/// Gradient accumulators of an MLP over a minibatch: weight gradients summed over each block's
/// lanes by [`Mlp::backward`]; bias gradients kept per lane and summed by
/// [`MlpGrads::reduce_into`].
#[derive(Clone, Debug)]
pub struct MlpGrads {
    /// Per layer, d loss / d weight, [n_out][wgrad_stride(n_in)] (the padding columns stay 0:
    /// the transposed input's padding is zero).
    weight: Vec<Vec<f32>>,
    /// Per layer, its n_in.
    n_in: Vec<usize>,
    /// Per layer, [n_out] lanes of d loss / d bias.
    bias: Vec<Vec<Lane>>,
    /// Scratch: d loss / d activation rows per layer.
    delta: Vec<Vec<Lane>>,
    /// Scratch: one layer's input transposed, [LANES][wgrad_stride(n_in)] (padding zeroed).
    xt: Vec<f32>,
}

impl MlpGrads {
    /// Zero accumulators for `mlp`.
    pub fn new(mlp: &Mlp) -> Self {
        let widest = mlp.layers.iter().map(|l| wgrad_stride(l.n_in)).max().unwrap_or(0);
        Self {
            weight: mlp.layers.iter().map(|l| vec![0.0; l.n_out * wgrad_stride(l.n_in)]).collect(),
            n_in: mlp.layers.iter().map(|l| l.n_in).collect(),
            bias: mlp.layers.iter().map(|l| vec![[0.0; LANES]; l.n_out]).collect(),
            delta: mlp.widths().iter().map(|&w| vec![[0.0; LANES]; w]).collect(),
            xt: vec![0.0; LANES * widest],
        }
    }

    /// Zeroes the accumulators.
    pub fn clear(&mut self) {
        self.weight.iter_mut().flatten().for_each(|v| *v = 0.0);
        self.bias.iter_mut().flatten().for_each(|v| *v = [0.0; LANES]);
    }

    /// d loss / d output rows: the caller writes them before [`Mlp::backward`].
    pub fn output_grad_mut(&mut self) -> &mut [Lane] {
        self.delta.last_mut().expect("invariant: at least one layer")
    }

    /// d loss / d input rows after [`Mlp::backward`] (for the feature planes).
    pub fn input_grad(&self) -> &[Lane] {
        &self.delta[0]
    }

    /// Sums the per-lane accumulators into flat (weight, bias) gradients per layer, added to
    /// `out` (shaped like the MLP's parameters, layer by layer: weights then biases).
    pub fn reduce_into(&self, out: &mut [f32]) {
        let mut o = 0;
        for ((w, b), &n_in) in self.weight.iter().zip(&self.bias).zip(&self.n_in) {
            for row in w.chunks_exact(wgrad_stride(n_in)) {
                for v in &row[..n_in] {
                    out[o] += v;
                    o += 1;
                }
            }
            for lane in b {
                out[o] += lane.iter().sum::<f32>();
                o += 1;
            }
        }
    }
}

#[inline(always)]
fn backward_generic<const F: bool>(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
    for k in (0..mlp.layers.len()).rev() {
        let layer = &mlp.layers[k];
        let relu = mlp.relu_after(k);
        let (lo, hi) = g.delta.split_at_mut(k + 1);
        let delta_out = &mut hi[0];
        // d loss / d pre-activation: mask by the ReLU (post-activation > 0).
        if relu {
            for (d, y) in delta_out.iter_mut().zip(&a.acts[k + 1]) {
                for l in 0..LANES {
                    if y[l] <= 0.0 {
                        d[l] = 0.0;
                    }
                }
            }
        }
        let x = &a.acts[k];
        let delta_in = &mut lo[k];
        for row in delta_in.iter_mut().take(layer.n_in) {
            *row = [0.0; LANES];
        }
        let stride = wgrad_stride(layer.n_in);
        for j in 0..layer.n_out {
            let dj = delta_out[j];
            let bj = &mut g.bias[k][j];
            for l in 0..LANES {
                bj[l] += dj[l];
            }
            let wrow = &layer.weight[j * layer.n_in..(j + 1) * layer.n_in];
            let grow = &mut g.weight[k][j * stride..j * stride + layer.n_in];
            for i in 0..layer.n_in {
                let xi = &x[i];
                let di = &mut delta_in[i];
                let w = wrow[i];
                // The weight gradient summed over the lanes in lane order, as the SIMD kernels.
                let mut gi = grow[i];
                for l in 0..LANES {
                    gi = fma::<F>(dj[l], xi[l], gi);
                    di[l] = fma::<F>(w, dj[l], di[l]);
                }
                grow[i] = gi;
            }
        }
    }
}

/// Writes `x`'s first `n_in` rows transposed into `xt`, [LANES][wgrad_stride(n_in)], and zeroes
/// the padding columns (the scratch is shared by layers of different widths).
fn transpose_input(x: &[Lane], n_in: usize, xt: &mut [f32]) {
    let stride = wgrad_stride(n_in);
    for (l, out) in xt[..LANES * stride].chunks_exact_mut(stride).enumerate() {
        for (o, row) in out.iter_mut().zip(&x[..n_in]) {
            *o = row[l];
        }
        out[n_in..].fill(0.0);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn backward_avx512(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
    for k in (0..mlp.layers.len()).rev() {
        let (lo, hi) = g.delta.split_at_mut(k + 1);
        transpose_input(&a.acts[k], mlp.layers[k].n_in, &mut g.xt);
        avx512::layer_backward(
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

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn backward_avx2(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
    for k in (0..mlp.layers.len()).rev() {
        let (lo, hi) = g.delta.split_at_mut(k + 1);
        transpose_input(&a.acts[k], mlp.layers[k].n_in, &mut g.xt);
        avx2::layer_backward(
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

/// The AVX-512F + FMA kernels: one zmm register per [`Lane`].
///
/// Forward: blocks of up to 16 output neurons, each with its accumulator in a register, so one
/// load of an input row feeds up to 16 FMAs whose weights are broadcast from memory (LLVM folds
/// `set1` of a load into the FMA's `{1to16}` operand). Backward: blocks of 8 input rows, whose
/// values and d loss / d input accumulators stay in registers while the output neurons stream
/// past; the per-lane weight gradients are read, fused-multiply-added and written once each.
/// Sums run in the Baseline's order except in forward blocks of fewer than 8 neurons (even and
/// odd inputs summed apart), so results differ from it only by rounding.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{LANES, Lane, Layer};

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
}

/// The AVX2 + FMA kernels: two ymm registers per [`Lane`], the same blocking as [`avx512`]
/// scaled to 16 registers (4 output neurons forward, 4 input rows for d loss / d input, the
/// weight gradient in chunks of 8 inputs).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{LANES, Lane, Layer};

    const _: () = assert!(LANES == 16, "two ymm registers hold one Lane");

    /// One Lane in two ymm registers (lanes 0..8, 8..16).
    #[derive(Clone, Copy)]
    struct V(__m256, __m256);

    #[target_feature(enable = "avx2")]
    #[inline]
    fn zero() -> V {
        V(_mm256_setzero_ps(), _mm256_setzero_ps())
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    fn splat(s: f32) -> V {
        V(_mm256_set1_ps(s), _mm256_set1_ps(s))
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    fn load(l: &Lane) -> V {
        let (lo, hi) = l.split_at(8);
        // SAFETY: `lo` and `hi` are 8 readable f32 (32 bytes) each and `loadu` has no alignment
        // requirement.
        unsafe { V(_mm256_loadu_ps(lo.as_ptr()), _mm256_loadu_ps(hi.as_ptr())) }
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    fn store(l: &mut Lane, v: V) {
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

    /// Weight-gradient rows `j0..j0 + R`, inputs `i0..i0 + 8`: g[j][i] += sum over lanes l of
    /// delta_out[j][l] * xt[l][i], summed in lane order.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn wgrad_rows<const R: usize>(j0: usize, i0: usize, stride: usize, delta_out: &[Lane], xt: &[f32], gw: &mut [f32]) {
        let chunk = |v: &[f32], at: usize| -> __m256 {
            let c: &[f32; 8] = v[at..at + 8].try_into().expect("invariant: a whole chunk");
            // SAFETY: `c` is 8 readable f32 and `loadu` has no alignment requirement.
            unsafe { _mm256_loadu_ps(c.as_ptr()) }
        };
        let mut acc = [_mm256_setzero_ps(); R];
        for r in 0..R {
            acc[r] = chunk(gw, (j0 + r) * stride + i0);
        }
        let d = &delta_out[j0..j0 + R];
        for l in 0..LANES {
            let xv = chunk(xt, l * stride + i0);
            for r in 0..R {
                acc[r] = _mm256_fmadd_ps(_mm256_set1_ps(d[r][l]), xv, acc[r]);
            }
        }
        for r in 0..R {
            let at = (j0 + r) * stride + i0;
            let c: &mut [f32; 8] = (&mut gw[at..at + 8]).try_into().expect("invariant: a whole chunk");
            // SAFETY: `c` is 8 writable f32 and `storeu` has no alignment requirement.
            unsafe { _mm256_storeu_ps(c.as_mut_ptr(), acc[r]) }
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
        for i0 in (0..stride).step_by(8) {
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
}

impl Mlp {
    /// Forward pass over one block: reads `a.acts[0]`, fills every later row.
    ///
    /// # Panics
    /// If `kernel` is a variant this CPU lacks (take it from [`Kernel::detect`]).
    #[inline]
    pub fn forward(&self, kernel: Kernel, a: &mut Activations) {
        assert!(kernel.is_supported(), "MLP kernel {kernel:?} needs instructions this CPU lacks");
        match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX-512F and FMA.
            Kernel::Avx512 => unsafe { forward_avx512(self, a) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX2 and FMA.
            Kernel::Avx2Fma => unsafe { forward_avx2(self, a) },
            _ => forward_generic::<false>(self, a),
        }
    }

    /// Backward pass over one block after [`Mlp::forward`]: reads d loss / d output from
    /// `g.output_grad_mut()` (as written by the caller), accumulates parameter gradients and
    /// leaves d loss / d input in `g.input_grad()`.
    ///
    /// # Panics
    /// If `kernel` is a variant this CPU lacks (take it from [`Kernel::detect`]).
    #[inline]
    pub fn backward(&self, kernel: Kernel, a: &Activations, g: &mut MlpGrads) {
        assert!(kernel.is_supported(), "MLP kernel {kernel:?} needs instructions this CPU lacks");
        match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX-512F and FMA.
            Kernel::Avx512 => unsafe { backward_avx512(self, a, g) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX2 and FMA.
            Kernel::Avx2Fma => unsafe { backward_avx2(self, a, g) },
            _ => backward_generic::<false>(self, a, g),
        }
    }

    /// Flat parameters (per layer: weights then biases), the order of [`MlpGrads::reduce_into`].
    pub fn params(&self) -> Vec<f32> {
        self.layers.iter().flat_map(|l| l.weight.iter().chain(&l.bias).copied()).collect()
    }

    /// Sets the parameters from the flat order of [`Mlp::params`].
    pub fn set_params(&mut self, p: &[f32]) {
        let mut o = 0;
        for l in &mut self.layers {
            let nw = l.weight.len();
            l.weight.copy_from_slice(&p[o..o + nw]);
            o += nw;
            let nb = l.bias.len();
            l.bias.copy_from_slice(&p[o..o + nb]);
            o += nb;
        }
    }

    /// One query through the MLP, scalar (the reference for tests and the GPU twin).
    pub fn eval_one(&self, input: &[f32]) -> Vec<f32> {
        let mut x = input.to_vec();
        for (k, l) in self.layers.iter().enumerate() {
            let mut y = l.bias.clone();
            for (j, yj) in y.iter_mut().enumerate() {
                for (i, xi) in x.iter().enumerate() {
                    *yj += l.weight[j * l.n_in + i] * xi;
                }
                if self.relu_after(k) {
                    *yj = yj.max(0.0);
                }
            }
            x = y;
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Agreement of the blocked kernels with the scalar reference, absolute, for outputs of
    /// order 1 through 4 layers of width 32: FMA versus separate rounding, ~1e-6 relative per
    /// layer.
    const KERNEL_TOLERANCE: f32 = 1e-4;

    /// Agreement of each kernel's gradients with the Baseline's, relative to
    /// max(1, |Baseline value|): both sum the same products in the same order, FMA versus
    /// separate rounding, ~1e-6 relative per layer over 4 layers and 3 accumulated blocks.
    const GRAD_TOLERANCE: f32 = 1e-4;

    /// Widths that exercise every blocking: the default model, then widths that leave tails
    /// after the 16-, 8-, 4- and 2-neuron blocks, and a single-neuron layer.
    const WIDTH_CASES: [&[usize]; 3] = [&[24, 32, 32, 32, 3], &[13, 31, 17, 7, 5], &[9, 1, 22, 3]];

    /// Every kernel variant this CPU runs, Baseline first.
    fn kernels() -> Vec<Kernel> {
        let all = [Kernel::Baseline, Kernel::Avx512, Kernel::Avx2Fma];
        all.into_iter().filter(|k| k.is_supported()).collect()
    }

    /// Seeded inputs, one Vec per lane.
    fn lane_inputs(n_in: usize, seed: u64) -> Vec<Vec<f32>> {
        let mut rng = Rng::new(seed);
        (0..LANES).map(|_| (0..n_in).map(|_| rng.normal()).collect()).collect()
    }

    fn fill_input(a: &mut Activations, inputs: &[Vec<f32>]) {
        for (i, row) in a.input_mut().iter_mut().enumerate() {
            for l in 0..LANES {
                row[l] = inputs[l][i];
            }
        }
    }

    #[test]
    fn blocked_matches_scalar_on_every_kernel() {
        for (case, widths) in WIDTH_CASES.iter().enumerate() {
            for output_relu in [true, false] {
                let n_out = widths[widths.len() - 1];
                let mlp = Mlp::new(widths, output_relu, &[0.3, 0.2, 0.1], 5 + case as u64).unwrap();
                let inputs = lane_inputs(widths[0], 1 + case as u64);
                for k in kernels() {
                    let mut a = Activations::new(&mlp);
                    fill_input(&mut a, &inputs);
                    mlp.forward(k, &mut a);
                    for l in 0..LANES {
                        let want = mlp.eval_one(&inputs[l]);
                        for c in 0..n_out {
                            let got = a.output()[c][l];
                            assert!(
                                (got - want[c]).abs() < KERNEL_TOLERANCE,
                                "{k:?} widths {widths:?} relu {output_relu} lane {l} ch {c}: {got} vs {} (tolerance {KERNEL_TOLERANCE})",
                                want[c]
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn backward_matches_baseline_on_every_kernel() {
        /// Blocks accumulated into the same gradients, so accumulation is checked too.
        const BLOCKS: u64 = 3;
        for (case, widths) in WIDTH_CASES.iter().enumerate() {
            for output_relu in [true, false] {
                let mlp = Mlp::new(widths, output_relu, &[0.3, 0.2, 0.1], 11 + case as u64).unwrap();
                let run = |k: Kernel| {
                    let mut a = Activations::new(&mlp);
                    let mut g = MlpGrads::new(&mlp);
                    let mut input_grads = Vec::new();
                    for b in 0..BLOCKS {
                        fill_input(&mut a, &lane_inputs(widths[0], 100 * case as u64 + b));
                        mlp.forward(k, &mut a);
                        let mut rng = Rng::new(1000 + b);
                        g.output_grad_mut().iter_mut().flatten().for_each(|v| *v = rng.normal());
                        mlp.backward(k, &a, &mut g);
                        input_grads.push(g.input_grad().to_vec());
                    }
                    // ReLU masks must have zeroed some activations, or the test would not cover them.
                    let masked = a.acts[1..a.acts.len() - 1].iter().flatten().flatten().any(|&v| v == 0.0);
                    let mut flat = vec![0.0; mlp.param_count()];
                    g.reduce_into(&mut flat);
                    (g.weight, g.bias, input_grads, flat, masked)
                };
                let (want_w, want_b, want_in, want_flat, masked) = run(Kernel::Baseline);
                assert!(masked || widths.len() == 2, "no masked activation in {widths:?}");
                for k in kernels().into_iter().skip(1) {
                    let (got_w, got_b, got_in, got_flat, _) = run(k);
                    let groups = [
                        ("weight gradients", got_w.concat(), want_w.concat()),
                        ("bias lanes", got_b.concat().concat(), want_b.concat().concat()),
                        ("input grad lanes", got_in.concat().concat(), want_in.concat().concat()),
                        ("reduced", got_flat, want_flat.clone()),
                    ];
                    for (what, got, want) in groups {
                        assert_eq!(got.len(), want.len(), "{k:?} {what}");
                        for (n, (g, w)) in got.iter().zip(&want).enumerate() {
                            let tol = GRAD_TOLERANCE * w.abs().max(1.0);
                            assert!(
                                (g - w).abs() <= tol,
                                "{k:?} widths {widths:?} relu {output_relu} {what}[{n}]: {g} vs Baseline {w} (tolerance {tol})"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn rejects_bad_widths() {
        assert!(Mlp::new(&[3], true, &[], 0).is_err());
        assert!(Mlp::new(&[3, 0, 3], true, &[], 0).is_err());
        let mut m = Mlp::new(&[3, 4, 3], true, &[], 0).unwrap();
        m.layers[1].n_in = 5;
        assert!(m.validate().is_err());
    }
}
