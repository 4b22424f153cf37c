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
//!   product over the block's lanes, `delta_out[n_out][LANES] x input^T[LANES][n_in]`, into a flat
//!   `[n_out][n_in]` buffer (4 KB for a 32 x 32 layer: it stays in L1), 8 output neurons'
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

/// A dense layer: `weight` is `[n_out][n_in]` row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Layer {
    /// Inputs.
    pub(crate) n_in: usize,
    /// Outputs.
    pub(crate) n_out: usize,
    /// Weights, [n_out][n_in].
    pub(crate) weight: Vec<f32>,
    /// Biases, [n_out].
    pub(crate) bias: Vec<f32>,
}

impl Layer {
    /// A layer of `n_in` -> `n_out` (1..=[`MAX_WIDTH`] each) with `weight` `[n_out][n_in]` and
    /// `bias` `[n_out]`, all finite.
    pub fn new(n_in: usize, n_out: usize, weight: Vec<f32>, bias: Vec<f32>) -> Result<Self> {
        let l = Self { n_in, n_out, weight, bias };
        l.validate(0)?;
        Ok(l)
    }

    fn validate(&self, k: usize) -> Result<()> {
        let l = self;
        if l.n_in == 0 || l.n_out == 0 || l.n_in > MAX_WIDTH || l.n_out > MAX_WIDTH {
            return Err(Error::InvalidArgument(format!(
                "MLP layer {k}: {} -> {} outside 1..={MAX_WIDTH}",
                l.n_in, l.n_out
            )));
        }
        if l.weight.len() != l.n_in * l.n_out || l.bias.len() != l.n_out {
            return Err(Error::ShapeMismatch(format!("MLP layer {k}: inconsistent weight or bias sizes")));
        }
        if let Some((i, v)) = crate::num::first_non_finite(l.weight.iter().chain(&l.bias).copied()) {
            return Err(Error::NonFinite { what: format!("MLP layer {k}: parameter {i}"), value: v });
        }
        Ok(())
    }

    /// Inputs.
    pub fn n_in(&self) -> usize {
        self.n_in
    }
    /// Outputs.
    pub fn n_out(&self) -> usize {
        self.n_out
    }
    /// Weights, `[n_out][n_in]` row-major.
    pub fn weight(&self) -> &[f32] {
        &self.weight
    }
    /// Biases, `[n_out]`.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }
}

/// What the output layer applies to its sums.
///
/// The paper's runtime applies ReLU after every layer, output included, which keeps outputs
/// non-negative but lets a channel die: where its sum is negative the output is exactly 0 and
/// no gradient reaches it (black pixels and coloured specks in a briefly trained model's
/// renders). Softplus, `ln(1 + e^x)`, is positive and has a positive derivative everywhere, so
/// every channel stays alive at every stage of training.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Output {
    /// The sums as they are (tests, and models fitted to signed targets).
    Linear,
    /// `max(0, x)`, the paper's.
    #[default]
    Relu,
    /// `ln(1 + e^x)` ([`softplus`]).
    Softplus,
}

/// `ln(1 + e^x)`, stable for every finite x (the twin of `softplus` in `shaders/mlp.wgsl`,
/// which computes `max(x, 0) + log(1 + exp(-|x|))` with the GPU's own functions): written
/// without library calls so that a loop over a block's lanes vectorises (`exp_nonpositive`,
/// `ln_1p_unit`); within [`SOFTPLUS_RELATIVE_ERROR`] of the exact value.
#[inline(always)]
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + ln_1p_unit(exp_nonpositive(-x.abs()))
}

/// [`softplus`] of every value of `rows` (AVX-512 or AVX2 where the CPU has it: the same bits).
pub(crate) fn softplus_rows(rows: &mut [Lane]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F (checked on the line above).
        return unsafe { avx512::softplus_rows(rows) };
    } else if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked on the line above).
        return unsafe { avx2::softplus_rows(rows) };
    }
    rows.iter_mut().flatten().for_each(|v| *v = softplus(*v));
}

/// How far [`softplus`] may be from `ln(1 + e^x)`, relative (a few f32 roundings of the
/// polynomials below).
pub const SOFTPLUS_RELATIVE_ERROR: f32 = 2e-6;

/// `e^x` for x <= 0 (0 below -87): `2^k e^r` with k = round(x / ln 2) (by the 1.5 x 2^23
/// addition, no rounding call), |r| <= ln(2) / 2, e^r by its Taylor polynomial to r^7.
#[inline(always)]
fn exp_nonpositive(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 x 2^23: adding it rounds to an integer
    let x = x.max(-87.0);
    let t = x * std::f32::consts::LOG2_E + MAGIC;
    let k = t - MAGIC;
    let r = x - k * 0.693_145_75 - k * 1.428_606_8e-6; // ln 2 split in two for exactness
    let p = 1.0
        + r * (1.0
            + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r / 5040.0))))));
    let ki = t.to_bits() as i32 - MAGIC.to_bits() as i32;
    p * f32::from_bits(((ki + 127) as u32) << 23)
}

/// `ln(1 + u)` for u in [0, 1]: `2 atanh(s)`, s = u / (2 + u) in [0, 1/3], by its series to
/// s^17 (relative error below 1e-8 before rounding).
#[inline(always)]
fn ln_1p_unit(u: f32) -> f32 {
    let s = u / (2.0 + u);
    let s2 = s * s;
    let q = 1.0
        + s2 * (1.0 / 3.0
            + s2 * (1.0 / 5.0
                + s2 * (1.0 / 7.0
                    + s2 * (1.0 / 9.0 + s2 * (1.0 / 11.0 + s2 * (1.0 / 13.0 + s2 * (1.0 / 15.0 + s2 / 17.0)))))));
    2.0 * s * q
}

/// The derivative of [`softplus`] from its value `y >= 0`: `sigmoid(x) = 1 - e^-y`, by its
/// series below y = 1/16 (no cancellation), vectorisable like [`softplus`].
#[inline(always)]
pub fn softplus_slope_from_value(y: f32) -> f32 {
    let small = y * (1.0 - y * (0.5 - y * (1.0 / 6.0 - y * (1.0 / 24.0 - y / 120.0))));
    if y < 0.0625 { small } else { 1.0 - exp_nonpositive(-y) }
}

/// A ReLU MLP: ReLU after every hidden layer, and [`Output`] after the output layer.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// The layers, input first.
    pub(crate) layers: Vec<Layer>,
    /// What the output layer applies.
    pub(crate) output: Output,
}

/// The MLP's arithmetic at evaluation: f32 as trained, 8-bit integers ([`int8`]: weights per
/// output neuron, activations with static scales calibrated at load, sums in i32), or binary16
/// ([`mod@f16`]). `btf eval --mlp`,
/// `btf render --mlp`, the GPU evaluator's `EvalOptions::mlp`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum MlpArith {
    /// f32, as trained.
    #[default]
    F32,
    /// 8-bit weights and inputs, i32 sums ([`int8`]).
    Int8,
    /// binary16 weights, inputs, products and sums ([`mod@f16`]; on the GPU `SHADER_F16`, on the
    /// CPU an emulation).
    F16,
}

impl MlpArith {
    /// `"f32"`, `"int8"` or `"f16"`.
    pub fn name(self) -> &'static str {
        match self {
            MlpArith::F32 => "f32",
            MlpArith::Int8 => "int8",
            MlpArith::F16 => "f16",
        }
    }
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
    pub fn new(widths: &[usize], output: Output, output_bias: &[f32], seed: u64) -> Result<Self> {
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
        Ok(Self { layers, output })
    }

    /// An MLP from its layers (input first), checked: a chain of valid layers.
    pub fn from_layers(layers: Vec<Layer>, output: Output) -> Result<Self> {
        let m = Self { layers, output };
        m.validate()?;
        Ok(m)
    }

    /// Checks the layer chain.
    pub fn validate(&self) -> Result<()> {
        if self.layers.is_empty() {
            return Err(Error::InvalidArgument("an MLP needs at least one layer".into()));
        }
        for (k, l) in self.layers.iter().enumerate() {
            l.validate(k)?;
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

    /// The layers, input first.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// ReLU on the output layer.
    pub fn output_relu(&self) -> bool {
        self.output == Output::Relu
    }

    /// What the output layer applies.
    pub fn output(&self) -> Output {
        self.output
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
        k + 1 < self.layers.len() || self.output == Output::Relu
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
    /// the Baseline and AVX-512 kernels add the transposed input's zero padding there, the
    /// AVX2 kernel never writes them).
    weight: Vec<Vec<f32>>,
    /// Per layer, its n_in.
    n_in: Vec<usize>,
    /// Per layer, [n_out] lanes of d loss / d bias.
    bias: Vec<Vec<Lane>>,
    /// Scratch: d loss / d activation rows per layer.
    delta: Vec<Vec<Lane>>,
    /// Scratch: one layer's input transposed, [LANES][wgrad_stride(n_in)] (the padding zeroed
    /// where the kernel reads it: all of it for the Baseline and AVX-512 kernels, up to
    /// `avx2::read_width` for the AVX2 one; past that a wider layer's values may stay).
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
pub(crate) mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
/// A [`Lane`] to and from an AVX-512 register.
#[cfg(target_arch = "x86_64")]
pub(crate) use avx512::{load as load_lane, store as store_lane};
mod baseline;
pub mod f16;
pub mod int8;
#[cfg(target_arch = "x86_64")]
mod int8_avx2;
#[cfg(target_arch = "x86_64")]
mod vnni;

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
            Kernel::Avx512 => unsafe { avx512::forward(self, a) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX2 and FMA.
            Kernel::Avx2Fma => unsafe { avx2::forward(self, a) },
            _ => baseline::forward::<false>(self, a),
        }
        if self.output == Output::Softplus {
            softplus_rows(a.acts.last_mut().expect("invariant: at least input and output"));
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
        if self.output == Output::Softplus {
            // Through the softplus: d out / d sum = sigmoid(sum), from the output itself.
            for (gc, oc) in g.output_grad_mut().iter_mut().zip(a.output()) {
                for (gl, ol) in gc.iter_mut().zip(oc) {
                    *gl *= softplus_slope_from_value(*ol);
                }
            }
        }
        match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX-512F and FMA.
            Kernel::Avx512 => unsafe { avx512::backward(self, a, g) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX2 and FMA.
            Kernel::Avx2Fma => unsafe { avx2::backward(self, a, g) },
            _ => baseline::backward::<false>(self, a, g),
        }
    }

    /// Flat parameters (per layer: weights then biases), the order of [`MlpGrads::reduce_into`].
    pub fn params(&self) -> Vec<f32> {
        self.layers.iter().flat_map(|l| l.weight.iter().chain(&l.bias).copied()).collect()
    }

    /// Sets the parameters from the flat order of [`Mlp::params`]. Errors when `p` is not
    /// [`Mlp::param_count`] long.
    pub fn set_params(&mut self, p: &[f32]) -> Result<()> {
        if p.len() != self.param_count() {
            return Err(Error::ShapeMismatch(format!(
                "{} MLP parameters given, the MLP has {}",
                p.len(),
                self.param_count()
            )));
        }
        let mut o = 0;
        for l in &mut self.layers {
            let nw = l.weight.len();
            l.weight.copy_from_slice(&p[o..o + nw]);
            o += nw;
            let nb = l.bias.len();
            l.bias.copy_from_slice(&p[o..o + nb]);
            o += nb;
        }
        Ok(())
    }

    /// One query through the MLP, scalar (the reference for tests and the GPU twin).
    pub fn eval_one(&self, input: &[f32]) -> Vec<f32> {
        self.eval_one_rounded(input, |v| v)
    }

    /// [`Mlp::eval_one`] with `round` applied to each input, product and partial sum (the
    /// identity gives f32's own bits; [`f16::HalfMlp`] rounds to binary16).
    pub(crate) fn eval_one_rounded(&self, input: &[f32], round: impl Fn(f32) -> f32) -> Vec<f32> {
        let mut x: Vec<f32> = input.iter().map(|&v| round(v)).collect();
        for (k, l) in self.layers.iter().enumerate() {
            let mut y = l.bias.clone();
            for (j, yj) in y.iter_mut().enumerate() {
                for (i, xi) in x.iter().enumerate() {
                    *yj = round(*yj + round(l.weight[j * l.n_in + i] * xi));
                }
                if self.relu_after(k) {
                    *yj = yj.max(0.0);
                }
            }
            x = y;
        }
        if self.output == Output::Softplus {
            x.iter_mut().for_each(|v| *v = softplus(*v));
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
    fn softplus_rows_give_softplus_bits() {
        let mut r = Rng::new(3);
        let mut rows: Vec<Lane> =
            (0..64).map(|k| std::array::from_fn(|_| r.normal() * (k as f32).exp2().min(1e9))).collect();
        rows[0][..6].copy_from_slice(&[0.0, -0.0, -87.5, 88.0, f32::NAN, -1e30]);
        let want: Vec<u32> = rows.iter().flatten().map(|&v| softplus(v).to_bits()).collect();
        softplus_rows(&mut rows);
        let got: Vec<u32> = rows.iter().flatten().map(|v| v.to_bits()).collect();
        assert_eq!(want, got);
    }

    #[test]
    fn softplus_and_its_slope_are_within_their_bounds_everywhere() {
        let mut worst = (0.0f32, 0.0f32);
        for i in -200_000..=200_000 {
            let x = i as f32 * 4e-4; // [-80, 80]
            let exact = (x as f64).max(0.0) + (-(x as f64).abs()).exp().ln_1p();
            let rel = ((softplus(x) as f64 - exact) / exact).abs() as f32;
            if rel > worst.0 {
                worst = (rel, x);
            }
            let slope = 1.0 / (1.0 + (-(x as f64)).exp());
            let got = softplus_slope_from_value(exact as f32) as f64;
            assert!(((got - slope) / slope).abs() < 1e-5, "slope at {x}: {got} vs {slope}");
        }
        assert!(worst.0 < SOFTPLUS_RELATIVE_ERROR, "softplus: relative error {} at x = {}", worst.0, worst.1);
        assert!(softplus(-1e9) >= 0.0 && softplus(-1e9) < 1e-37);
        assert_eq!(softplus(1e9), 1e9);
    }

    #[test]
    fn blocked_matches_scalar_on_every_kernel() {
        for (case, widths) in WIDTH_CASES.iter().enumerate() {
            for output in [Output::Relu, Output::Linear, Output::Softplus] {
                let n_out = widths[widths.len() - 1];
                let mlp = Mlp::new(widths, output, &[0.3, 0.2, 0.1], 5 + case as u64).unwrap();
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
                                "{k:?} widths {widths:?} output {output:?} lane {l} ch {c}: {got} vs {} (tolerance {KERNEL_TOLERANCE})",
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
            for output in [Output::Relu, Output::Linear, Output::Softplus] {
                let mlp = Mlp::new(widths, output, &[0.3, 0.2, 0.1], 11 + case as u64).unwrap();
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
                                "{k:?} widths {widths:?} output {output:?} {what}[{n}]: {g} vs Baseline {w} (tolerance {tol})"
                            );
                        }
                    }
                }
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_transpose_gives_the_scalar_transpose() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        for n_in in [1, 3, 8, 13, 16, 17, 22, 24, 27, 32, 40] {
            let mut r = Rng::new(n_in as u64);
            let x: Vec<Lane> = (0..n_in).map(|_| std::array::from_fn(|_| r.normal())).collect();
            let len = LANES * wgrad_stride(n_in);
            let (mut want, mut got) = (vec![f32::NAN; len], vec![f32::NAN; len]);
            transpose_input(&x, n_in, &mut want);
            // SAFETY: AVX2 detected above.
            unsafe { avx2::transpose_input(&x, n_in, &mut got) };
            // The columns the AVX2 backward pass reads (its zero padding included); the rest
            // of each row is left as it was (NaN here).
            let read = avx2::read_width(n_in);
            let bits = |v: &[f32], cols: std::ops::Range<usize>| {
                v.chunks_exact(wgrad_stride(n_in))
                    .flat_map(|r| &r[cols.clone()])
                    .map(|f| f.to_bits())
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&want, 0..read), bits(&got, 0..read), "n_in {n_in}");
            assert!(bits(&got, read..wgrad_stride(n_in)).iter().all(|&b| f32::from_bits(b).is_nan()), "n_in {n_in}");
        }
    }

    #[test]
    fn rejects_bad_widths() {
        assert!(Mlp::new(&[3], Output::Relu, &[], 0).is_err());
        assert!(Mlp::new(&[3, 0, 3], Output::Relu, &[], 0).is_err());
        let mut m = Mlp::new(&[3, 4, 3], Output::Relu, &[], 0).unwrap();
        m.layers[1].n_in = 5;
        assert!(m.validate().is_err());
    }
}
