// The MLP that recombines features into RGB, one query per invocation.
// CPU twin: crates/btf-core/src/model/mlp.rs (`Mlp::eval_one`: same weight layout, same
// summation order: bias first, then inputs in order).
//
// Generic over widths: a layer table (`mlp_layers`, a uniform: every invocation reads the same
// entries) says where each layer's weights ([n_out][n_in] row-major)
// and biases lie in `mlp_params`. Activations live in a function-scope
// array of MLP_MAX_WIDTH values; the constant is written by the shader composer
// (crates/btf-gpu/src/shaders.rs) from the model's widest layer, at most 256 (`MAX_WIDTH`).

// Must match `GpuLayer` in crates/btf-core/src/gpu_layout.rs (16 bytes).
struct GpuLayer {
    n_in: u32,
    n_out: u32,
    weight_offset: u32,
    bias_offset: u32,
}

// Layers an MLP may have: must match MLP_MAX_LAYERS in crates/btf-core/src/gpu_layout.rs.
const MLP_MAX_LAYERS: u32 = 17u;

// Must match `GpuMlpLayers` in crates/btf-core/src/gpu_layout.rs (272 bytes).
struct GpuMlpLayers {
    layers: array<GpuLayer, MLP_MAX_LAYERS>,
}

@group(0) @binding(3) var<uniform> mlp_layers: GpuMlpLayers;
@group(0) @binding(4) var<storage, read> mlp_params: array<f32>;

// One neuron value per row of the widest layer.
alias Activation = array<f32, MLP_MAX_WIDTH>;

// `Output` codes: must match OUTPUT_LINEAR, OUTPUT_RELU and OUTPUT_SOFTPLUS in
// crates/btf-core/src/gpu_layout/neural.rs.
const OUTPUT_LINEAR: u32 = 0u;
const OUTPUT_RELU: u32 = 1u;
const OUTPUT_SOFTPLUS: u32 = 2u;

// softplus (mlp/mod.rs): ln(1 + e^x), stable for every finite x.
fn softplus(x: f32) -> f32 {
    return max(x, 0.0) + log(1.0 + exp(-abs(x)));
}

// Mlp::relu_after: ReLU after every hidden layer, and after the output layer when its output
// is OUTPUT_RELU.
fn relu_after(k: u32, n_layers: u32, output: u32) -> bool {
    return k + 1u < n_layers || output == OUTPUT_RELU;
}

// Mlp::eval_one: `x` holds the input on entry and the output (first n_out values) on exit.
fn mlp_eval_one(x: ptr<function, Activation>, n_layers: u32, output: u32) {
    var y: Activation;
    for (var k = 0u; k < n_layers; k++) {
        let l = mlp_layers.layers[k];
        for (var j = 0u; j < l.n_out; j++) {
            var yj = mlp_params[l.bias_offset + j];
            for (var i = 0u; i < l.n_in; i++) {
                yj += mlp_params[l.weight_offset + j * l.n_in + i] * (*x)[i];
            }
            if relu_after(k, n_layers, output) {
                yj = max(yj, 0.0);
            }
            if k + 1u == n_layers && output == OUTPUT_SOFTPLUS {
                yj = softplus(yj);
            }
            y[j] = yj;
        }
        // x = y (only the n_out values the next layer reads).
        for (var j = 0u; j < l.n_out; j++) {
            (*x)[j] = y[j];
        }
    }
}
