// The MLP in 8-bit integers, one query per invocation: weights quantized per output neuron
// with the activation scales folded in, static activation codes, four byte products summed at
// a time by `dot4I8Packed`. CPU twin: crates/btf-core/src/model/mlp/int8.rs
// (`QuantizedMlp::eval_one`: the same codes, the same i32 sums and the same multiply-adds, which
// WGSL's `fma` need not fuse; the scales are calibrated on the CPU, `NeuralModel::int8_mlp`, and
// uploaded).
//
// Layout of a layer in `mlp_params` (btf_core::gpu_layout::neural): at `weight_offset` the
// codes, four inputs per little-endian word ([n_out][ceil(n_in / 4)], read by bitcast: the
// words' bits pass through the f32 buffer untouched on lavapipe; a driver that flushed subnormal
// or canonicalised NaN f32 loads would need a u32 view of the buffer instead), at
// `bias_offset` the n_out values beta, then the n_out values alpha, and after the first
// layer's, its n_in input scales' inverses.

// The largest code of a symmetric 8-bit quantization (int8.rs `QMAX`).
const INT8_QMAX: f32 = 127.0;

// One word of codes per four inputs of the widest layer.
alias Int8Codes = array<u32, MLP_MAX_WIDTH / 4u>;

// QuantizedMlp::eval_one: `x` holds the input on entry and the output (first n_out values) on
// exit.
fn int8_eval_one(x: ptr<function, Activation>, n_layers: u32, output: u32) {
    var codes: Int8Codes;
    // The first layer's input: r_i = round(clamp(x_i / t_i, -127, 127)).
    let first = mlp_layers.layers[0];
    let inv_at = first.bias_offset + 2u * first.n_out;
    for (var g = 0u; g < (first.n_in + 3u) / 4u; g++) {
        var c = vec4<i32>(0);
        for (var b = 0u; b < 4u; b++) {
            let i = 4u * g + b;
            if i < first.n_in {
                c[b] = i32(round(clamp((*x)[i] * mlp_param(inv_at + i), -INT8_QMAX, INT8_QMAX)));
            }
        }
        codes[g] = pack4xI8(c);
    }
    for (var k = 0u; k < n_layers; k++) {
        let l = mlp_layers.layers[k];
        let groups = (l.n_in + 3u) / 4u;
        let last = k + 1u == n_layers;
        var next: Int8Codes;
        for (var j = 0u; j < l.n_out; j++) {
            var acc = 0i;
            for (var g = 0u; g < groups; g++) {
                acc += dot4I8Packed(bitcast<u32>(mlp_param(l.weight_offset + j * groups + g)), codes[g]);
            }
            let v = fma(f32(acc), mlp_param(l.bias_offset + l.n_out + j), mlp_param(l.bias_offset + j));
            if !last {
                // hidden_code: the clamp at 0 is the ReLU; codes 0..=127 are the same as signed bytes.
                let c = u32(round(clamp(v, 0.0, INT8_QMAX)));
                next[j / 4u] |= c << (8u * (j % 4u));
            } else {
                var yj = v;
                if output == OUTPUT_RELU {
                    yj = max(yj, 0.0);
                }
                if output == OUTPUT_SOFTPLUS {
                    yj = softplus(yj);
                }
                (*x)[j] = yj;
            }
        }
        codes = next;
    }
}
