//! The MLP that recombines features into RGB, evaluated on blocks of [`LANES`] queries at once.
//!
//! Activations are stored feature-major ("structure of arrays"): one `[f32; LANES]` row per
//! neuron, so each weight is broadcast against a whole row and the inner loop is one fused
//! multiply-add per lane. Four output neurons are computed together so that one load of an
//! input row feeds four FMAs. The same generic kernel is compiled three times, for AVX-512,
//! AVX2 + FMA and plain SSE2, and picked at run time ([`Kernel::detect`]); the results differ
//! only by FMA rounding (a few ulps).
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
            if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma") {
                return Kernel::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Kernel::Avx2Fma;
            }
        }
        Kernel::Baseline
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
    forward_generic::<true>(mlp, a)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn forward_avx2(mlp: &Mlp, a: &mut Activations) {
    forward_generic::<true>(mlp, a)
}

/// Gradient accumulators of an MLP, kept per lane during a minibatch (no horizontal sums in the
/// inner loop) and summed over lanes by [`MlpGrads::reduce`].
#[derive(Clone, Debug)]
pub struct MlpGrads {
    /// Per layer, [n_out * n_in] lanes of d loss / d weight.
    pub weight: Vec<Vec<Lane>>,
    /// Per layer, [n_out] lanes of d loss / d bias.
    pub bias: Vec<Vec<Lane>>,
    /// Scratch: d loss / d activation rows per layer.
    delta: Vec<Vec<Lane>>,
}

impl MlpGrads {
    /// Zero accumulators for `mlp`.
    pub fn new(mlp: &Mlp) -> Self {
        Self {
            weight: mlp.layers.iter().map(|l| vec![[0.0; LANES]; l.n_in * l.n_out]).collect(),
            bias: mlp.layers.iter().map(|l| vec![[0.0; LANES]; l.n_out]).collect(),
            delta: mlp.widths().iter().map(|&w| vec![[0.0; LANES]; w]).collect(),
        }
    }

    /// Zeroes the accumulators.
    pub fn clear(&mut self) {
        self.weight.iter_mut().flatten().for_each(|v| *v = [0.0; LANES]);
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
        for (w, b) in self.weight.iter().zip(&self.bias) {
            for lane in w {
                out[o] += lane.iter().sum::<f32>();
                o += 1;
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
        for j in 0..layer.n_out {
            let dj = delta_out[j];
            let bj = &mut g.bias[k][j];
            for l in 0..LANES {
                bj[l] += dj[l];
            }
            let wrow = &layer.weight[j * layer.n_in..(j + 1) * layer.n_in];
            let grow = &mut g.weight[k][j * layer.n_in..(j + 1) * layer.n_in];
            for i in 0..layer.n_in {
                let xi = &x[i];
                let gi = &mut grow[i];
                let di = &mut delta_in[i];
                let w = wrow[i];
                for l in 0..LANES {
                    gi[l] = fma::<F>(dj[l], xi[l], gi[l]);
                    di[l] = fma::<F>(w, dj[l], di[l]);
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn backward_avx512(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
    backward_generic::<true>(mlp, a, g)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn backward_avx2(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
    backward_generic::<true>(mlp, a, g)
}

impl Mlp {
    /// Forward pass over one block: reads `a.acts[0]`, fills every later row.
    #[inline]
    pub fn forward(&self, kernel: Kernel, a: &mut Activations) {
        match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Kernel::detect` returned this variant only after checking the features.
            Kernel::Avx512 => unsafe { forward_avx512(self, a) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Kernel::Avx2Fma => unsafe { forward_avx2(self, a) },
            _ => forward_generic::<false>(self, a),
        }
    }

    /// Backward pass over one block after [`Mlp::forward`]: reads d loss / d output from
    /// `g.output_grad_mut()` (as written by the caller), accumulates parameter gradients and
    /// leaves d loss / d input in `g.input_grad()`.
    #[inline]
    pub fn backward(&self, kernel: Kernel, a: &Activations, g: &mut MlpGrads) {
        match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Kernel::detect` returned this variant only after checking the features.
            Kernel::Avx512 => unsafe { backward_avx512(self, a, g) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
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

    #[test]
    fn blocked_matches_scalar_on_every_kernel() {
        let mlp = Mlp::new(&[24, 32, 32, 32, 3], true, &[0.3, 0.2, 0.1], 5).unwrap();
        let mut rng = Rng::new(1);
        let inputs: Vec<Vec<f32>> = (0..LANES).map(|_| (0..24).map(|_| rng.normal()).collect()).collect();
        let mut kernels = vec![Kernel::Baseline];
        if Kernel::detect() != Kernel::Baseline {
            kernels.push(Kernel::detect());
        }
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            kernels.push(Kernel::Avx2Fma);
        }
        for k in kernels {
            let mut a = Activations::new(&mlp);
            for (i, row) in a.input_mut().iter_mut().enumerate() {
                for l in 0..LANES {
                    row[l] = inputs[l][i];
                }
            }
            mlp.forward(k, &mut a);
            for l in 0..LANES {
                let want = mlp.eval_one(&inputs[l]);
                for c in 0..3 {
                    let got = a.output()[c][l];
                    assert!((got - want[c]).abs() < KERNEL_TOLERANCE, "{k:?} lane {l} ch {c}: {got} vs {}", want[c]);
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
