//! The MLP in 8-bit integers: weights quantized per output neuron, each layer's input per query,
//! products summed exactly in i32 (what `dot4I8Packed` on the GPU and VNNI's `vpdpbusd` on the
//! CPU compute four at a time), one f32 rescale per output. The CPU reference of the int8
//! path (scalar; the fast kernels are to be checked against it) and the accuracy cost it
//! carries (`btf eval --mlp int8`).
//!
//! # Quantization
//!
//! - Weights, at load: row j of a layer is scaled by s_j = max_i |W_ji| / 127 and rounded to
//!   the nearest integer (ties to even), so |W - s q| <= s / 2 per weight. Biases stay f32.
//! - Activations, per query and layer: the input vector x is scaled by t = max_i |x_i| / 127 and
//!   rounded the same way (symmetric: the ReLU layers' inputs are non-negative, so half the
//!   codes go unused there; an unsigned code for them is the VNNI kernel's business).
//! - Output j = b_j + (s_j t) sum_i q_ji r_i, then ReLU / softplus as the f32 MLP.
//!
//! Rejected: per-tensor weight scales (one large weight in a layer costs every other row its
//! precision), an f32 input to the first layer (the features are the query's information: they
//! are quantized like every other layer's input, and the accuracy figures include it).

use super::{Mlp, Output, softplus};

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
                QuantizedLayer { n_in: l.n_in, n_out: l.n_out, weight, scale, bias: l.bias.clone() }
            })
            .collect();
        Self { layers, output: mlp.output() }
    }

    /// The layers.
    pub fn layers(&self) -> &[QuantizedLayer] {
        &self.layers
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
                let mut v = l.bias[j] + acc as f32 * (l.scale[j] * t);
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
}
