// The MLP in binary16 (`wgpu::Features::SHADER_F16`): weights, biases, inputs, products and sums
// in f16, the output activation (softplus) in f32; one query per invocation.
// CPU twin: crates/btf-core/src/model/mlp/f16.rs (`HalfMlp::eval_one`, an emulation: every product
// and partial sum rounded to f16, the same summation order: bias first, then inputs in order).
// Whether the driver fuses `acc + w * x` and whether it flushes f16 subnormals is not WGSL's to
// say, so the two are not bit-identical; both are held to `HalfMlp::error_bound` (see the CPU
// twin's module docs for its derivation). Composed only when the evaluator asks for the f16 MLP
// (the generated prelude then starts with `enable f16;`).
//
// `mlp_params` holds the f32 layout (`shaders/mlp.wgsl`) with every value rounded to f16 on the
// CPU (`btf_core::gpu_layout::neural`), so `f16(...)` of it is exact.

// One neuron value per row of the widest layer, in f16.
alias HalfActivation = array<f16, MLP_MAX_WIDTH>;

// HalfMlp::eval_one: `x` holds the input on entry (f32) and the output (first n_out values, f32)
// on exit.
fn f16_eval_one(x: ptr<function, Activation>, n_layers: u32, output: u32) {
    var a: HalfActivation;
    var y: HalfActivation;
    let n_in0 = mlp_layers.layers[0].n_in;
    for (var i = 0u; i < n_in0; i++) {
        a[i] = f16((*x)[i]);
    }
    for (var k = 0u; k < n_layers; k++) {
        let l = mlp_layers.layers[k];
        for (var j = 0u; j < l.n_out; j++) {
            var yj = f16(mlp_param(l.bias_offset + j));
            for (var i = 0u; i < l.n_in; i++) {
                yj += f16(mlp_param(l.weight_offset + j * l.n_in + i)) * a[i];
            }
            if relu_after(k, n_layers, output) {
                yj = max(yj, 0.0h);
            }
            y[j] = yj;
        }
        // a = y (only the n_out values the next layer reads).
        for (var j = 0u; j < l.n_out; j++) {
            a[j] = y[j];
        }
    }
    let n_out = mlp_layers.layers[n_layers - 1u].n_out;
    for (var j = 0u; j < n_out; j++) {
        var v = f32(a[j]);
        if output == OUTPUT_SOFTPLUS {
            v = softplus(v);
        }
        (*x)[j] = v;
    }
}
