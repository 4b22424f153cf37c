//! The portable kernels (SSE2 on x86-64, no FMA unless `F`): the fallback, and the reference the
//! SIMD kernels are tested against. Four output neurons share each input load.

#![allow(
    clippy::needless_range_loop,
    reason = "explicit lane and row indices keep the kernels in the shape LLVM vectorises, and comparable to the WGSL twin"
)]

use super::{Activations, LANES, Lane, Layer, Mlp, MlpGrads, wgrad_stride};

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

/// Forward pass over one block (see [`Mlp::forward`]); fused multiply-adds when `F`.
#[inline(always)]
pub(super) fn forward<const F: bool>(mlp: &Mlp, a: &mut Activations) {
    for (k, layer) in mlp.layers.iter().enumerate() {
        let (lo, hi) = a.acts.split_at_mut(k + 1);
        layer_forward::<F>(layer, &lo[k], &mut hi[0], mlp.relu_after(k));
    }
}

/// Backward pass over one block (see [`Mlp::backward`]); fused multiply-adds when `F`.
#[inline(always)]
pub(super) fn backward<const F: bool>(mlp: &Mlp, a: &Activations, g: &mut MlpGrads) {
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
