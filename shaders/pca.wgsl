// The PCA-K baseline on the GPU: per-texel ABRDF PCA, one query per invocation.
// CPU twin: crates/btf-core/src/model/pca.rs (`PcaModel::pair_value`, `PcaModel::blend`,
// `PcaModel::eval_one`; names prefixed pca_); same step order, the held-out fallback included.
// The coefficient plane is fetched like f_U (4 taps weighted in f32, wrapping,
// plane.wgsl); the direction weights are lookup.wgsl's. Host side:
// `Evaluator::with_pca` in crates/btf-gpu/src/evaluator.rs; layout `GpuPcaData` in
// crates/btf-core/src/gpu_layout.rs. Composed without eval.wgsl (its own entry, uniform and
// query struct), after a prelude that sets the length of `Activation` to hold 3 K
// coefficients.

// Must match `GpuQuery` in crates/btf-core/src/gpu_layout.rs (48 bytes), as in eval.wgsl.
struct GpuQuery {
    pos: PlanePoint,
    // view (x, y, z) and the footprint in example widths in w (unused by PCA).
    view: vec4<f32>,
    // light (x, y, z), 0 in w.
    light: vec4<f32>,
}

// Must match `GpuPca` in crates/btf-core/src/gpu_layout.rs (64 bytes).
struct GpuPca {
    k: u32,
    n_views: u32,
    n_lights: u32,
    pad0: u32,
    coeffs: GpuPlane,
    // [pairs][3]
    mean_offset: u32,
    // [pairs][3][K]
    basis_offset: u32,
    // [pairs]: 1.0 fitted, 0.0 held out
    fitted_offset: u32,
    // x, y, z per direction
    views_offset: u32,
    lights_offset: u32,
    pad1: u32,
    pad2: u32,
    pad3: u32,
}

// Must match `GpuPcaParams` in crates/btf-core/src/gpu_layout.rs (80 bytes).
struct GpuPcaParams {
    n_queries: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
    pca: GpuPca,
}

@group(0) @binding(0) var<uniform> params: GpuPcaParams;
@group(0) @binding(1) var<storage, read> queries: array<GpuQuery>;
// RGB and 0 per query.
@group(0) @binding(5) var<storage, read_write> out_rgb: array<vec4<f32>>;

// Invocations per workgroup: must match EVAL_WORKGROUP_SIZE in crates/btf-gpu/src/shaders.rs.
const EVAL_WORKGROUP_SIZE: u32 = 64u;

// PcaModel::pair_value: the ABRDF value of fitted pair `pair` for coefficients `coef`.
fn pca_pair_value(pca: GpuPca, pair: u32, coef: ptr<function, Activation>) -> vec3<f32> {
    let k = pca.k;
    var out = vec3<f32>(0.0);
    for (var c = 0u; c < 3u; c++) {
        let b = pca.basis_offset + (pair * 3u + c) * k;
        var dot_bc = 0.0;
        for (var kk = 0u; kk < k; kk++) {
            dot_bc += planes[b + kk] * (*coef)[c * k + kk];
        }
        out[c] = planes[pca.mean_offset + pair * 3u + c] + dot_bc;
    }
    return out;
}

// `Option<Vec3>` of PcaModel::blend.
struct Blended {
    value: vec3<f32>,
    some: bool,
}

// PcaModel::blend: fitted pairs over view weights x light weights, renormalised over the
// fitted pairs; `some` is false when no pair of the product is fitted.
fn pca_blend(pca: GpuPca, vw: DirectionWeights, lw: DirectionWeights, coef: ptr<function, Activation>) -> Blended {
    let nl = pca.n_lights;
    var acc = vec3<f32>(0.0);
    var total = 0.0;
    for (var a = 0u; a < vw.n; a++) {
        let vi = vw.index[a];
        let wv = vw.weight[a];
        for (var b = 0u; b < lw.n; b++) {
            let li = lw.index[b];
            let wl = lw.weight[b];
            let pair = vi * nl + li;
            if planes[pca.fitted_offset + pair] != 0.0 {
                acc += wv * wl * pca_pair_value(pca, pair, coef);
                total += wv * wl;
            }
        }
    }
    if total > 0.0 {
        return Blended(acc / total, true);
    }
    return Blended(vec3<f32>(0.0), false);
}

// PcaModel::eval_one: one query -> RGB.
fn pca_eval_one(pca: GpuPca, pos: PlanePoint, view: vec3<f32>, light: vec3<f32>) -> vec3<f32> {
    var coef: Activation;
    fetch(pca.coeffs, taps(pca.coeffs, pos.frac, ADDRESSING_WRAP), &coef, 0u);
    let vw = direction_weights_excluding(pca.views_offset, pca.n_views, view, NO_DIRECTION);
    let lw = direction_weights_excluding(pca.lights_offset, pca.n_lights, light, NO_DIRECTION);
    let v = pca_blend(pca, vw, lw, &coef);
    if v.some {
        return v.value;
    }
    // A held-out measured pair: average the interpolation along the view (other views, the
    // same light) and along the light (the same view, other lights).
    let vx = direction_weights_excluding(pca.views_offset, pca.n_views, view, vw.index[0]);
    let lx = direction_weights_excluding(pca.lights_offset, pca.n_lights, light, lw.index[0]);
    let a = pca_blend(pca, vx, lw, &coef);
    let b = pca_blend(pca, vw, lx, &coef);
    if a.some && b.some {
        return 0.5 * (a.value + b.value);
    }
    if a.some {
        return a.value;
    }
    if b.some {
        return b.value;
    }
    return pca_blend(pca, vx, lx, &coef).value;
}

@compute @workgroup_size(EVAL_WORKGROUP_SIZE)
fn pca_main(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if i >= params.n_queries {
        return;
    }
    let q = queries[i];
    out_rgb[i] = vec4<f32>(pca_eval_one(params.pca, q.pos, q.view.xyz, q.light.xyz), 0.0);
}
