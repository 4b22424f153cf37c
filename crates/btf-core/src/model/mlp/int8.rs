//! The MLP in 8-bit integers: weights quantized per output neuron, each layer's input per query,
//! products summed exactly in i32 (what `dot4I8Packed` on the GPU and VNNI's `vpdpbusd` on the
//! CPU compute four at a time), one f32 rescale per output. The scalar reference of the int8
//! path ([`QuantizedMlp::eval_one`]), its blocked form over [`LANES`] queries
//! ([`QuantizedMlp::forward`], the VNNI kernel in `vnni.rs` where the CPU has it) and the
//! accuracy cost it carries (`btf eval --mlp int8`).
//!
//! # Kernels
//!
//! [`Int8Kernel::detect`] picks `Vnni` (AVX-512F/BW + AVX512_VNNI) or `Scalar` (every lane
//! through [`QuantizedMlp::eval_one`]). Both give the same bits: the sums are exact integers and
//! every floating-point step (the lane's max, its scale, the rounding to codes, the rescale and
//! bias as one fused multiply-add, ReLU, softplus) is the same IEEE operation in the same order. The VNNI kernel holds 16 queries per register; `vpdpbusd` multiplies unsigned
//! by signed bytes, so each symmetric input code r is stored as r + 128 (in 1..=255) and
//! 128 sum_i q_ji is subtracted from each row's sum once (`offset`), which keeps the codes
//! those of the reference and of the GPU's signed `dot4I8Packed`.
//!
//! # Quantization
//!
//! - Weights, at load: row j of a layer is scaled by s_j = max_i |W_ji| / 127 and rounded to
//!   the nearest integer (ties to even), so |W - s q| <= s / 2 per weight. Biases stay f32.
//! - Activations, per query and layer: the input vector x is scaled by t = max_i |x_i| / 127 and
//!   rounded the same way (symmetric: the ReLU layers' inputs are non-negative, so half the
//!   codes go unused there; an unsigned code for them is the VNNI kernel's business).
//! - Output j = b_j + (s_j t) sum_i q_ji r_i (one fused multiply-add), then ReLU / softplus as
//!   the f32 MLP.
//!
//! Rejected: per-tensor weight scales (one large weight in a layer costs every other row its
//! precision), an f32 input to the first layer (the features are the query's information: they
//! are quantized like every other layer's input, and the accuracy figures include it).

use super::{Activations, LANES, Mlp, Output, softplus};

/// The largest code of a symmetric 8-bit quantization.
pub const QMAX: f32 = 127.0;

/// One layer in 8 bits.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedLayer {
    n_in: usize,
    n_out: usize,
    /// Codes, `[n_out][n_in]`.
    weight: Vec<i8>,
    /// Per output neuron: the weights' scale s_j.
    scale: Vec<f32>,
    bias: Vec<f32>,
    /// Codes four inputs to a little-endian i32, `[n_out][groups]` (`groups` = n_in / 4
    /// rounded up, the tail padded with zero codes): the word `vpdpbusd` broadcasts.
    packed: Vec<i32>,
    /// Per output neuron: 128 sum_i q_ji, what the kernels' unsigned input codes r + 128 add
    /// to each sum.
    offset: Vec<i32>,
}

/// An [`Mlp`] with 8-bit weights.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedMlp {
    layers: Vec<QuantizedLayer>,
    output: Output,
}

/// `x` / scale rounded to the nearest code, ties to even, clamped to +-[`QMAX`].
#[inline]
pub fn quantize(x: f32, inv_scale: f32) -> i8 {
    (x * inv_scale).round_ties_even().clamp(-QMAX, QMAX) as i8
}

impl QuantizedMlp {
    /// Quantizes `mlp`'s weights (per output neuron).
    pub fn from_mlp(mlp: &Mlp) -> Self {
        let layers = mlp
            .layers()
            .iter()
            .map(|l| {
                let mut weight = Vec::with_capacity(l.weight.len());
                let mut scale = Vec::with_capacity(l.n_out);
                for row in l.weight.chunks_exact(l.n_in) {
                    let max = row.iter().fold(0.0f32, |m, w| m.max(w.abs()));
                    let s = max / QMAX;
                    let inv = if max > 0.0 { QMAX / max } else { 0.0 };
                    weight.extend(row.iter().map(|&w| quantize(w, inv)));
                    scale.push(s);
                }
                let groups = l.n_in.div_ceil(4);
                let mut packed = Vec::with_capacity(l.n_out * groups);
                let mut offset = Vec::with_capacity(l.n_out);
                for row in weight.chunks_exact(l.n_in) {
                    for g in 0..groups {
                        let b = |i: usize| row.get(4 * g + i).map_or(0, |&q| q as u8 as u32);
                        packed.push((b(0) | b(1) << 8 | b(2) << 16 | b(3) << 24) as i32);
                    }
                    offset.push(128 * row.iter().map(|&q| q as i32).sum::<i32>());
                }
                QuantizedLayer { n_in: l.n_in, n_out: l.n_out, weight, scale, bias: l.bias.clone(), packed, offset }
            })
            .collect();
        Self { layers, output: mlp.output() }
    }

    /// The layers.
    pub fn layers(&self) -> &[QuantizedLayer] {
        &self.layers
    }

    /// What the output layer applies.
    pub fn output(&self) -> Output {
        self.output
    }

    /// Whether ReLU follows layer `k`.
    pub(super) fn relu_after(&self, k: usize) -> bool {
        k + 1 < self.layers.len() || self.output == Output::Relu
    }

    /// One block of [`LANES`] queries: reads `a.acts[0]` (buffers of the f32 [`Mlp`] this was
    /// quantized from, [`Activations::new`]), fills the output rows, bit for bit what
    /// [`QuantizedMlp::eval_one`] gives each lane.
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

    /// Bytes of the quantized parameters (codes, scales, biases).
    pub fn bytes(&self) -> usize {
        self.layers.iter().map(|l| l.weight.len() + 4 * (l.scale.len() + l.bias.len())).sum()
    }

    /// One input vector through the quantized layers (the f32 [`Mlp::eval_one`]'s semantics).
    /// A non-finite input gives NaN outputs (as the f32 MLP's would be), never finite codes.
    pub fn eval_one(&self, input: &[f32]) -> Vec<f32> {
        if input.iter().any(|v| !v.is_finite()) {
            return vec![f32::NAN; self.layers.last().map_or(0, |l| l.n_out)];
        }
        let mut x = input.to_vec();
        let n = self.layers.len();
        let mut codes = Vec::new();
        for (k, l) in self.layers.iter().enumerate() {
            let max = x.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let t = max / QMAX;
            let inv = if max > 0.0 { QMAX / max } else { 0.0 };
            codes.clear();
            codes.extend(x.iter().map(|&v| quantize(v, inv) as i32));
            let mut y = Vec::with_capacity(l.n_out);
            for j in 0..l.n_out {
                let row = &l.weight[j * l.n_in..(j + 1) * l.n_in];
                let acc: i32 = row.iter().zip(&codes).map(|(&w, &c)| w as i32 * c).sum();
                let mut v = (acc as f32).mul_add(l.scale[j] * t, l.bias[j]);
                if k + 1 < n || self.output == Output::Relu {
                    v = v.max(0.0);
                }
                y.push(v);
            }
            x = y;
        }
        if self.output == Output::Softplus {
            x.iter_mut().for_each(|v| *v = softplus(*v));
        }
        x
    }
}

/// Which variant of the int8 forward runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Int8Kernel {
    /// AVX-512F/BW with AVX512_VNNI and FMA (`vpdpbusd`: 64 byte products per instruction).
    Vnni,
    /// Every lane through the scalar reference.
    Scalar,
}

impl Int8Kernel {
    /// The best variant this CPU supports.
    pub fn detect() -> Int8Kernel {
        if Int8Kernel::Vnni.is_supported() { Int8Kernel::Vnni } else { Int8Kernel::Scalar }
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
            #[cfg(not(target_arch = "x86_64"))]
            Int8Kernel::Vnni => false,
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
    /// Biases (f32).
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }
    /// Four codes per little-endian i32, `[n_out][n_in / 4 rounded up]`, zero-padded.
    pub fn packed(&self) -> &[i32] {
        &self.packed
    }
    /// Per output neuron: 128 times the sum of its codes.
    pub fn offset(&self) -> &[i32] {
        &self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn codes_reconstruct_the_weights_within_half_a_step() {
        let mlp = Mlp::new(&[24, 32, 32, 32, 3], Output::Softplus, &[0.1, 0.1, 0.1], 3).unwrap();
        let q = QuantizedMlp::from_mlp(&mlp);
        for (l, ql) in mlp.layers().iter().zip(q.layers()) {
            for j in 0..l.n_out {
                for i in 0..l.n_in {
                    let w = l.weight[j * l.n_in + i];
                    let back = ql.weight()[j * l.n_in + i] as f32 * ql.scale()[j];
                    assert!((w - back).abs() <= 0.5 * ql.scale()[j] * (1.0 + 1e-6), "{w} vs {back}");
                }
            }
        }
        assert!(q.bytes() < mlp.param_count() * 4 / 3, "{} bytes", q.bytes());
        assert_eq!(quantize(0.5, 1.0), 0, "ties to even");
        assert_eq!(quantize(1.5, 1.0), 2);
        assert_eq!(quantize(-1000.0, 1.0), -127);
    }

    #[test]
    fn the_int8_mlp_follows_the_f32_one_within_its_quantization_error() {
        let mlp = Mlp::new(&[24, 32, 32, 32, 3], Output::Linear, &[0.1, 0.1, 0.1], 5).unwrap();
        let q = QuantizedMlp::from_mlp(&mlp);
        let mut r = Rng::new(9);
        let (mut err, mut mag) = (0.0f64, 0.0f64);
        for _ in 0..500 {
            let x: Vec<f32> = (0..24).map(|_| r.normal()).collect();
            let (a, b) = (mlp.eval_one(&x), q.eval_one(&x));
            for (u, v) in a.iter().zip(&b) {
                err += ((u - v) as f64).powi(2);
                mag += (*u as f64).powi(2);
            }
        }
        // About 1 % relative RMS through four layers of 8-bit codes (each layer adds ~0.3 %).
        let rel = (err / mag).sqrt();
        assert!(rel < 0.03, "relative RMS error {rel}");
        // Zero input: the codes are zero and only the biases pass; a NaN input is not hidden.
        let z = q.eval_one(&[0.0; 24]);
        assert!(z.iter().all(|v| v.is_finite()));
        let mut nan = [0.0f32; 24];
        nan[3] = f32::NAN;
        assert!(q.eval_one(&nan).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn every_kernel_gives_the_reference_bits() {
        let kernels: Vec<Int8Kernel> =
            [Int8Kernel::Scalar, Int8Kernel::Vnni].into_iter().filter(|k| k.is_supported()).collect();
        eprintln!("int8 kernels on this CPU: {kernels:?}");
        let cases: [(&[usize], Output); 4] = [
            (&[24, 32, 32, 32, 3], Output::Softplus),
            (&[13, 31, 17, 7, 5], Output::Relu),
            (&[9, 1, 22, 3], Output::Linear),
            (&[40, 64, 3], Output::Softplus),
        ];
        for (widths, output) in cases {
            let mlp = Mlp::new(widths, output, &vec![0.05; *widths.last().unwrap()], 11).unwrap();
            let q = QuantizedMlp::from_mlp(&mlp);
            let mut r = Rng::new(widths.len() as u64);
            let mut a = Activations::new(&mlp);
            let mut lanes: Vec<Vec<f32>> =
                (0..LANES).map(|l| (0..widths[0]).map(|_| r.normal() * (1.0 + l as f32)).collect()).collect();
            lanes[1].fill(0.0); // every code 0: only the biases pass
            lanes[2][0] = f32::NAN;
            lanes[3][widths[0] - 1] = f32::INFINITY;
            lanes[4][1] = 1e30; // one huge input: every other code rounds to 0
            lanes[5].iter_mut().for_each(|v| *v = v.abs() * 1e-30); // tiny but positive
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
