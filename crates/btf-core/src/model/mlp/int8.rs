//! The MLP in 8-bit integers: weights quantized per output neuron, activations with static
//! per-channel / per-neuron scales calibrated at load, products summed exactly in i32 (what `dot4I8Packed` on the GPU and VNNI's `vpdpbusd` on the
//! CPU compute four at a time), one f32 rescale per output. The scalar reference of the int8
//! path ([`QuantizedMlp::eval_one`]), its blocked form over [`LANES`] queries
//! ([`QuantizedMlp::forward`]: the VNNI kernel in `vnni.rs` or the AVX2 one in `int8_avx2.rs`
//! where the CPU has them) and the
//! accuracy cost it carries (`btf eval --mlp int8`).
//!
//! # Kernels
//!
//! [`Int8Kernel::detect`] picks `Vnni` (AVX-512F/BW + AVX512_VNNI + FMA), else `Avx2` (AVX2 +
//! FMA: `vpmaddubsw` and `vpmaddwd`, 16 queries in two ymm registers, signed first-layer codes by
//! `vpsignb`: see `int8_avx2.rs`), else `Scalar` (every lane through
//! [`QuantizedMlp::eval_one`]). All give the same bits: the sums are exact
//! integers and every floating-point step (the input's scaling and rounding, each layer's
//! fused multiply-add, ReLU, softplus) is the same IEEE operation in the same order. The VNNI
//! kernel holds 16 queries per register; `vpdpbusd` multiplies unsigned by signed bytes: the
//! hidden layers' codes are 0..=127 already, the first layer's signed codes r are stored as
//! r + 128 and 128 sum_i q_ji is subtracted from each first-layer sum (`offset`), which keeps
//! the codes those of the reference and of the GPU's signed `dot4I8Packed`.
//!
//! # Quantization (static activation scales, calibrated at load)
//!
//! - Activation scales, per input channel of the first layer (t_i = max |x_i| / 127) and per
//!   hidden neuron (t_j = max ReLU(y_j) / 127), the maxima over calibration inputs
//!   ([`QuantizedMlp::calibrated`]; for a neural model, its own inputs at a seeded set of
//!   queries with half of them near the mirror direction, `NeuralModel::int8_mlp`) times
//!   [`CALIBRATION_MARGIN`]. Values beyond saturate.
//! - Weights, at load: the scales of a layer's inputs folded into its weights (W'_ji = W_ji t_i,
//!   so the layer works on codes), then row j scaled by s_j = max_i |W'_ji| / 127 and rounded to
//!   the nearest integer (ties to even): |W' - s q| <= s / 2 per weight. Biases stay f32.
//! - The first layer's input: r_i = round(x_i / t_i) clamped to +-127. A hidden layer's output
//!   goes to the next layer's code directly, c_j = round(clamp(alpha_j sum_i q_ji c_i + beta_j,
//!   0, 127)) with alpha_j = s_j / t_j, beta_j = b_j / t_j (one fused multiply-add; the clamp
//!   at 0 is the ReLU). The last layer's output is b_j + s_j sum_i q_ji c_i, then the output
//!   activation.
//!
//! Per query there is no max, no division and no f32 hidden value: an integer sum and one
//! multiply-add per neuron and layer, which is what makes the kernel faster than the f32 one.
//! Rejected: per-query activation scales (the first version: the max and the rounding of every
//! input per query cost as much as the byte products saved at width 32), per-tensor weight
//! scales (one large weight in a layer costs every other row its precision), unsigned 0..=255
//! hidden codes (the GPU's `dot4I8Packed` multiplies signed bytes; 0..=127 keeps one code for
//! both), an f32 input to the first layer (the features are the query's information: they are
//! quantized like every other layer's input, and the accuracy figures include it).

use super::{Activations, LANES, Mlp, Output, softplus};

/// The largest code of a symmetric 8-bit quantization.
pub const QMAX: f32 = 127.0;

/// The calibration maxima are taken this much larger (room for inputs beyond the calibration
/// set's, at 0.3 bits of resolution).
pub const CALIBRATION_MARGIN: f32 = 1.25;

/// One layer in 8 bits.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedLayer {
    n_in: usize,
    n_out: usize,
    /// Codes of the weights with the input scales folded in, `[n_out][n_in]`.
    weight: Vec<i8>,
    /// Per output neuron: the weights' scale s_j.
    scale: Vec<f32>,
    bias: Vec<f32>,
    /// Per output neuron, hidden layers: alpha_j = s_j / t_j and beta_j = b_j / t_j (t_j the
    /// neuron's activation scale; both 0 for a neuron that never fired in calibration). The
    /// last layer: s_j and b_j.
    alpha: Vec<f32>,
    beta: Vec<f32>,
    /// Codes four inputs to a little-endian i32, `[n_out][groups]` (`groups` = n_in / 4
    /// rounded up, the tail padded with zero codes): the word `vpdpbusd` broadcasts.
    packed: Vec<i32>,
    /// `packed` transposed, `[groups][n_out]`: the VNNI kernel's order (one group's words of
    /// consecutive neurons at consecutive addresses).
    packed_by_group: Vec<i32>,
    /// First layer, per output neuron: 128 sum_i q_ji, what the kernel's unsigned input codes
    /// r + 128 add to each sum (0 in the hidden layers, whose codes are unsigned already).
    offset: Vec<i32>,
}

/// An [`Mlp`] in 8 bits: the layers and the first layer's input scales.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedMlp {
    layers: Vec<QuantizedLayer>,
    /// 1 / t_i of the first layer's inputs (0 for a channel that was 0 in calibration).
    input_inv: Vec<f32>,
    output: Output,
}

/// `x` / scale rounded to the nearest code, ties to even, clamped to +-[`QMAX`].
#[inline]
pub fn quantize(x: f32, inv_scale: f32) -> i8 {
    (x * inv_scale).round_ties_even().clamp(-QMAX, QMAX) as i8
}

/// A hidden neuron's code from its sum: round(clamp(alpha acc + beta, 0, 127)), NaN to 0.
#[inline]
pub fn hidden_code(acc: i32, alpha: f32, beta: f32) -> i32 {
    (acc as f32).mul_add(alpha, beta).clamp(0.0, QMAX).round_ties_even() as i32
}

/// `max / 127` with the margin, and its inverse (0 for 0, and for a scale so small that its
/// inverse overflows: otherwise 0 x inf would make NaN codes from finite inputs, which the
/// kernels and the reference need not round alike).
fn scale_of(max: f32) -> (f32, f32) {
    let t = max * CALIBRATION_MARGIN / QMAX;
    let inv = 1.0 / t;
    (t, if t > 0.0 && inv.is_finite() { inv } else { 0.0 })
}

impl QuantizedMlp {
    /// Quantizes `mlp` with activation scales from `inputs` (each one input vector of
    /// `mlp.n_in()` values; non-finite ones are skipped). With no usable input, every
    /// activation scale is 0 and the MLP answers its biases' path.
    pub fn calibrated(mlp: &Mlp, inputs: &[Vec<f32>]) -> Self {
        let layers = mlp.layers();
        // The maxima: |x_i| of the first layer's inputs, ReLU(y_j) of each hidden layer.
        let mut max: Vec<Vec<f32>> = layers.iter().map(|l| vec![0.0f32; l.n_in]).collect();
        for x in inputs.iter().filter(|x| x.len() == mlp.n_in() && x.iter().all(|v| v.is_finite())) {
            for (m, v) in max[0].iter_mut().zip(x) {
                *m = m.max(v.abs());
            }
            let mut a = x.clone();
            for (k, l) in layers.iter().enumerate().take(layers.len() - 1) {
                let y: Vec<f32> = (0..l.n_out)
                    .map(|j| {
                        let row = &l.weight[j * l.n_in..(j + 1) * l.n_in];
                        (l.bias[j] + row.iter().zip(&a).map(|(w, v)| w * v).sum::<f32>()).max(0.0)
                    })
                    .collect();
                for (m, v) in max[k + 1].iter_mut().zip(&y) {
                    *m = m.max(*v);
                }
                a = y;
            }
        }
        let scales: Vec<Vec<(f32, f32)>> = max.iter().map(|m| m.iter().map(|&v| scale_of(v)).collect()).collect();
        let n = layers.len();
        let layers = layers
            .iter()
            .enumerate()
            .map(|(k, l)| {
                let t_in: Vec<f32> = scales[k].iter().map(|s| s.0).collect();
                let mut weight = Vec::with_capacity(l.weight.len());
                let mut scale = Vec::with_capacity(l.n_out);
                for row in l.weight.chunks_exact(l.n_in) {
                    let folded: Vec<f32> = row.iter().zip(&t_in).map(|(w, t)| w * t).collect();
                    let max = folded.iter().fold(0.0f32, |m, w| m.max(w.abs()));
                    let inv = if max > 0.0 { QMAX / max } else { 0.0 };
                    weight.extend(folded.iter().map(|&w| quantize(w, inv)));
                    scale.push(max / QMAX);
                }
                let (alpha, beta): (Vec<f32>, Vec<f32>) = if k + 1 < n {
                    (0..l.n_out)
                        .map(|j| {
                            let inv_t = scales[k + 1][j].1;
                            (scale[j] * inv_t, l.bias[j] * inv_t)
                        })
                        .unzip()
                } else {
                    (scale.clone(), l.bias.clone())
                };
                let groups = l.n_in.div_ceil(4);
                let mut packed = Vec::with_capacity(l.n_out * groups);
                let mut offset = Vec::with_capacity(l.n_out);
                for row in weight.chunks_exact(l.n_in) {
                    for g in 0..groups {
                        let b = |i: usize| row.get(4 * g + i).map_or(0, |&q| q as u8 as u32);
                        packed.push((b(0) | b(1) << 8 | b(2) << 16 | b(3) << 24) as i32);
                    }
                    offset.push(if k == 0 { 128 * row.iter().map(|&q| q as i32).sum::<i32>() } else { 0 });
                }
                let packed_by_group =
                    (0..groups * l.n_out).map(|k| packed[(k % l.n_out) * groups + k / l.n_out]).collect();
                QuantizedLayer {
                    n_in: l.n_in,
                    n_out: l.n_out,
                    weight,
                    scale,
                    bias: l.bias.clone(),
                    alpha,
                    beta,
                    packed,
                    packed_by_group,
                    offset,
                }
            })
            .collect();
        let input_inv = scales[0].iter().map(|s| s.1).collect();
        Self { layers, input_inv, output: mlp.output() }
    }

    /// The layers.
    pub fn layers(&self) -> &[QuantizedLayer] {
        &self.layers
    }

    /// 1 / t_i of the first layer's inputs.
    pub fn input_inv(&self) -> &[f32] {
        &self.input_inv
    }

    /// What the output layer applies.
    pub fn output(&self) -> Output {
        self.output
    }

    /// Bytes of the quantized parameters (codes, scales, biases, input scales).
    pub fn bytes(&self) -> usize {
        self.layers.iter().map(|l| l.weight.len() + 4 * (l.alpha.len() + l.beta.len())).sum::<usize>()
            + 4 * self.input_inv.len()
    }

    /// One block of [`LANES`] queries: reads `a.acts[0]` (buffers of the f32 [`Mlp`] this was
    /// quantized from, [`Activations::new`]), fills the output rows (not the hidden ones: the
    /// hidden layers pass codes), bit for bit what [`QuantizedMlp::eval_one`] gives each lane.
    ///
    /// # Panics
    /// If `kernel` is a variant this CPU lacks (take it from [`Int8Kernel::detect`]), or `a`
    /// has other widths.
    pub fn forward(&self, kernel: Int8Kernel, a: &mut Activations) {
        assert!(kernel.is_supported(), "int8 kernel {kernel:?} needs instructions this CPU lacks");
        assert_eq!(a.acts.len(), self.layers.len() + 1, "activations of another MLP");
        match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX-512F/BW, VNNI and FMA.
            Int8Kernel::Vnni => {
                let finite = unsafe { super::vnni::forward(self, a) };
                self.finish(a, finite);
            }
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked that this CPU has AVX2 and FMA.
            Int8Kernel::Avx2 => {
                let finite = unsafe { super::int8_avx2::forward(self, a) };
                self.finish(a, finite);
            }
            _ => {
                let n_in = self.layers[0].n_in;
                let mut x = vec![0.0f32; n_in];
                for l in 0..LANES {
                    for (xi, row) in x.iter_mut().zip(&a.acts[0]) {
                        *xi = row[l];
                    }
                    let y = self.eval_one(&x);
                    let out = a.acts.last_mut().expect("invariant: at least input and output");
                    for (row, v) in out.iter_mut().zip(y) {
                        row[l] = v;
                    }
                }
            }
        }
    }

    /// A kernel's last steps: the output activation, then NaN outputs in every lane that is
    /// not in `finite` (a lane with a non-finite input, as the reference).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    fn finish(&self, a: &mut Activations, finite: u16) {
        let out = a.acts.last_mut().expect("invariant: at least input and output");
        if self.output == Output::Softplus {
            super::softplus_rows(out);
        }
        if finite != u16::MAX {
            for l in (0..LANES).filter(|l| finite & (1 << l) == 0) {
                out.iter_mut().for_each(|row| row[l] = f32::NAN);
            }
        }
    }

    /// One input vector through the quantized layers (the f32 [`Mlp::eval_one`]'s semantics).
    /// A non-finite input gives NaN outputs (as the f32 MLP's would be), never finite codes.
    pub fn eval_one(&self, input: &[f32]) -> Vec<f32> {
        let n = self.layers.len();
        if input.iter().any(|v| !v.is_finite()) {
            return vec![f32::NAN; self.layers.last().map_or(0, |l| l.n_out)];
        }
        let mut codes: Vec<i32> = input.iter().zip(&self.input_inv).map(|(&x, &inv)| quantize(x, inv) as i32).collect();
        let mut out = Vec::new();
        for (k, l) in self.layers.iter().enumerate() {
            let sums: Vec<i32> = (0..l.n_out)
                .map(|j| l.weight[j * l.n_in..(j + 1) * l.n_in].iter().zip(&codes).map(|(&w, &c)| w as i32 * c).sum())
                .collect();
            if k + 1 < n {
                codes = sums.iter().enumerate().map(|(j, &acc)| hidden_code(acc, l.alpha[j], l.beta[j])).collect();
            } else {
                out = sums.iter().enumerate().map(|(j, &acc)| (acc as f32).mul_add(l.alpha[j], l.beta[j])).collect();
                if self.output == Output::Relu {
                    out.iter_mut().for_each(|v| *v = v.max(0.0));
                }
            }
        }
        if self.output == Output::Softplus {
            out.iter_mut().for_each(|v| *v = softplus(*v));
        }
        out
    }
}

/// Which variant of the int8 forward runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Int8Kernel {
    /// AVX-512F/BW with AVX512_VNNI and FMA (`vpdpbusd`: 64 byte products per instruction).
    Vnni,
    /// AVX2 with FMA (`vpmaddubsw` + `vpmaddwd`: 32 byte products per pair of instructions), for
    /// CPUs without VNNI.
    Avx2,
    /// Every lane through the scalar reference.
    Scalar,
}

impl Int8Kernel {
    /// The best variant this CPU supports.
    pub fn detect() -> Int8Kernel {
        [Int8Kernel::Vnni, Int8Kernel::Avx2].into_iter().find(|k| k.is_supported()).unwrap_or(Int8Kernel::Scalar)
    }

    /// Whether this CPU has the variant's instructions.
    pub fn is_supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Int8Kernel::Vnni => {
                std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512bw")
                    && std::is_x86_feature_detected!("avx512vnni")
                    && std::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Int8Kernel::Avx2 => std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"),
            #[cfg(not(target_arch = "x86_64"))]
            Int8Kernel::Vnni | Int8Kernel::Avx2 => false,
            Int8Kernel::Scalar => true,
        }
    }
}

impl QuantizedLayer {
    /// Inputs.
    pub fn n_in(&self) -> usize {
        self.n_in
    }
    /// Outputs.
    pub fn n_out(&self) -> usize {
        self.n_out
    }
    /// Codes, `[n_out][n_in]`.
    pub fn weight(&self) -> &[i8] {
        &self.weight
    }
    /// Per output neuron: the weights' scale.
    pub fn scale(&self) -> &[f32] {
        &self.scale
    }
    /// Per output neuron: the multiplier of its integer sum (alpha_j in a hidden layer, s_j in
    /// the last).
    pub fn alpha(&self) -> &[f32] {
        &self.alpha
    }
    /// Per output neuron: the added term (beta_j in a hidden layer, b_j in the last).
    pub fn beta(&self) -> &[f32] {
        &self.beta
    }
    /// Biases (f32).
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }
    /// Four codes per little-endian i32, `[n_out][n_in / 4 rounded up]`, zero-padded.
    pub fn packed(&self) -> &[i32] {
        &self.packed
    }
    /// [`QuantizedLayer::packed`] transposed: `[groups][n_out]`.
    pub fn packed_by_group(&self) -> &[i32] {
        &self.packed_by_group
    }
    /// First layer, per output neuron: 128 times the sum of its codes (0 elsewhere).
    pub fn offset(&self) -> &[i32] {
        &self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Seeded N(0, 1) input vectors of `n` values.
    fn normal_inputs(n: usize, count: usize, seed: u64) -> Vec<Vec<f32>> {
        let mut r = Rng::new(seed);
        (0..count).map(|_| (0..n).map(|_| r.normal()).collect()).collect()
    }

    #[test]
    fn codes_reconstruct_the_folded_weights_within_half_a_step() {
        let mlp = Mlp::new(&[24, 32, 32, 32, 3], Output::Softplus, &[0.1, 0.1, 0.1], 3).unwrap();
        let q = QuantizedMlp::calibrated(&mlp, &normal_inputs(24, 256, 1));
        // The first layer's weights carry its inputs' scales t_i = 1 / input_inv.
        let (l, ql) = (&mlp.layers()[0], &q.layers()[0]);
        for j in 0..l.n_out {
            for i in 0..l.n_in {
                let t = 1.0 / q.input_inv()[i];
                let w = l.weight[j * l.n_in + i] * t;
                let back = ql.weight()[j * l.n_in + i] as f32 * ql.scale()[j];
                assert!((w - back).abs() <= 0.5 * ql.scale()[j] * (1.0 + 1e-5), "{w} vs {back}");
            }
        }
        assert!(q.bytes() < mlp.param_count() * 4 / 3, "{} bytes", q.bytes());
        assert_eq!(quantize(0.5, 1.0), 0, "ties to even");
        assert_eq!(quantize(1.5, 1.0), 2);
        assert_eq!(quantize(-1000.0, 1.0), -127);
        assert_eq!(hidden_code(-5, 1.0, 0.0), 0, "the clamp at 0 is the ReLU");
        assert_eq!(hidden_code(1000, 1.0, 0.0), 127);
        assert_eq!(hidden_code(3, 0.5, 0.0), 2, "1.5 rounds to even");
    }

    #[test]
    fn the_int8_mlp_follows_the_f32_one_within_its_quantization_error() {
        let mlp = Mlp::new(&[24, 32, 32, 32, 3], Output::Linear, &[0.1, 0.1, 0.1], 5).unwrap();
        let q = QuantizedMlp::calibrated(&mlp, &normal_inputs(24, 2048, 8));
        let (mut err, mut mag) = (0.0f64, 0.0f64);
        for x in normal_inputs(24, 500, 9) {
            let (a, b) = (mlp.eval_one(&x), q.eval_one(&x));
            for (u, v) in a.iter().zip(&b) {
                err += ((u - v) as f64).powi(2);
                mag += (*u as f64).powi(2);
            }
        }
        // A few percent relative RMS through four layers of 7-bit activation codes on this
        // random network (trained models: see docs/BENCHMARKS.md).
        let rel = (err / mag).sqrt();
        assert!(rel < 0.05, "relative RMS error {rel}");
        // Zero input: the codes are zero and only the biases pass; a NaN input is not hidden;
        // no calibration input at all: still finite.
        let z = q.eval_one(&[0.0; 24]);
        assert!(z.iter().all(|v| v.is_finite()));
        let mut nan = [0.0f32; 24];
        nan[3] = f32::NAN;
        assert!(q.eval_one(&nan).iter().all(|v| v.is_nan()));
        let blind = QuantizedMlp::calibrated(&mlp, &[]);
        assert!(blind.eval_one(&[1.0; 24]).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn every_kernel_gives_the_reference_bits() {
        let kernels: Vec<Int8Kernel> =
            [Int8Kernel::Scalar, Int8Kernel::Avx2, Int8Kernel::Vnni].into_iter().filter(|k| k.is_supported()).collect();
        eprintln!("int8 kernels on this CPU: {kernels:?}");
        let cases: [(&[usize], Output); 4] = [
            (&[24, 32, 32, 32, 3], Output::Softplus),
            (&[13, 31, 17, 7, 5], Output::Relu),
            (&[9, 1, 22, 3], Output::Linear),
            (&[40, 64, 3], Output::Softplus),
        ];
        for (widths, output) in cases {
            let mlp = Mlp::new(widths, output, &vec![0.05; *widths.last().unwrap()], 11).unwrap();
            // Channel 0 is tiny in calibration: its scale is subnormal and its inverse
            // overflows (treated as a dead channel, not 0 x inf = NaN codes).
            let mut calibration = normal_inputs(widths[0], 512, 2);
            calibration.iter_mut().for_each(|x| x[0] *= 1e-38);
            let q = QuantizedMlp::calibrated(&mlp, &calibration);
            assert_eq!(q.input_inv()[0], 0.0);
            let mut r = Rng::new(widths.len() as u64);
            let mut a = Activations::new(&mlp);
            let mut lanes: Vec<Vec<f32>> =
                (0..LANES).map(|l| (0..widths[0]).map(|_| r.normal() * (0.5 + l as f32 / 4.0)).collect()).collect();
            lanes[1].fill(0.0); // every code 0: only the biases pass
            lanes[2][0] = f32::NAN;
            lanes[3][widths[0] - 1] = f32::INFINITY;
            lanes[4][1] = 1e30; // far beyond calibration: saturates
            lanes[5].iter_mut().for_each(|v| *v = v.abs() * 1e-30); // tiny but positive
            // Every input saturated at +-127: the largest byte products (the AVX2 kernel's
            // pair sums must not saturate their i16).
            lanes[6].iter_mut().enumerate().for_each(|(i, v)| *v = if i % 3 == 0 { -1e30 } else { 1e30 });
            for (l, x) in lanes.iter().enumerate() {
                for (row, v) in a.acts[0].iter_mut().zip(x) {
                    row[l] = *v;
                }
            }
            for &k in &kernels {
                q.forward(k, &mut a);
                for (l, x) in lanes.iter().enumerate() {
                    let want = q.eval_one(x);
                    let got: Vec<f32> = a.output().iter().map(|row| row[l]).collect();
                    assert_eq!(
                        want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        "{k:?} {widths:?} lane {l}: {want:?} vs {got:?}"
                    );
                }
            }
        }
    }
}
