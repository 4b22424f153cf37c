// The MLP in 8-bit integers, one query per invocation: weights quantized per output neuron,
// each layer's input per query, four byte products summed at a time by `dot4I8Packed`.
// CPU twin: crates/btf-core/src/model/mlp/int8.rs (`QuantizedMlp::eval_one`: the same codes,
// the same i32 sums, the rescale and bias as one fused multiply-add).
//
// Layout of a layer in `mlp_params` (btf_core::gpu_layout::neural): at `weight_offset` the
// codes, four inputs per little-endian word ([n_out][ceil(n_in / 4)], read by bitcast), at
// `bias_offset` the n_out biases, then the n_out weight scales.

// The largest code of a symmetric 8-bit quantization (int8.rs `QMAX`).
const INT8_QMAX: f32 = 127.0;

// One word of codes per four inputs of the widest layer.
alias Int8Codes = array<u32, MLP_MAX_WIDTH / 4u>;

// QuantizedMlp::eval_one: `x` holds the input on entry and the output (first n_out values) on
// exit.
fn int8_eval_one(x: ptr<function, Activation>, n_layers: u32, output: u32) {
    var y: Activation;
    var codes: Int8Codes;
    for (var k = 0u; k < n_layers; k++) {
        let l = mlp_layers.layers[k];
        // This query's scale t of the layer's input: max |x| / 127 (0 codes for a zero input).
        var m = 0.0;
        for (var i = 0u; i < l.n_in; i++) {
            m = max(m, abs((*x)[i]));
        }
        let t = m / INT8_QMAX;
        var inv = 0.0;
        if m > 0.0 {
            inv = INT8_QMAX / m;
        }
        let groups = (l.n_in + 3u) / 4u;
        for (var g = 0u; g < groups; g++) {
            var c = vec4<i32>(0);
            for (var b = 0u; b < 4u; b++) {
                let i = 4u * g + b;
                if i < l.n_in {
                    c[b] = i32(clamp(round((*x)[i] * inv), -INT8_QMAX, INT8_QMAX));
                }
            }
            codes[g] = pack4xI8(c);
        }
        for (var j = 0u; j < l.n_out; j++) {
            var acc = 0i;
            for (var g = 0u; g < groups; g++) {
                acc += dot4I8Packed(bitcast<u32>(mlp_params[l.weight_offset + j * groups + g]), codes[g]);
            }
            let scale = mlp_params[l.bias_offset + l.n_out + j];
            var yj = fma(f32(acc), scale * t, mlp_params[l.bias_offset + j]);
            if relu_after(k, n_layers, output) {
                yj = max(yj, 0.0);
            }
            if k + 1u == n_layers && output == OUTPUT_SOFTPLUS {
                yj = softplus(yj);
            }
            y[j] = yj;
        }
        for (var j = 0u; j < l.n_out; j++) {
            (*x)[j] = y[j];
        }
    }
}
