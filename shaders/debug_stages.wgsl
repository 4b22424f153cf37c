// Debug compute entries for the stage-by-stage parity tests (tests/tests/parity_*.rs): each
// runs one stage of the evaluator on the fields of `queries` (or on `debug_in`) and writes its
// raw result to `debug_out`. Composed only with the `stage-debug` feature of btf-gpu
// (crates/btf-gpu/src/stages.rs), never into the evaluator's own shader.

@group(0) @binding(6) var<storage, read> debug_in: array<f32>;
@group(0) @binding(7) var<storage, read_write> debug_out: array<f32>;

// half_diff(view.xyz, light.xyz) -> half (x, y, z, 0), diff (x, y, z, 0): 8 values per query.
@compute @workgroup_size(EVAL_WORKGROUP_SIZE)
fn debug_half_diff(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if i >= params.n_queries {
        return;
    }
    let q = queries[i];
    let hd = half_diff(q.view.xyz, q.light.xyz);
    let o = i * 8u;
    debug_out[o + 0u] = hd.half.x;
    debug_out[o + 1u] = hd.half.y;
    debug_out[o + 2u] = hd.half.z;
    debug_out[o + 3u] = 0.0;
    debug_out[o + 4u] = hd.diff.x;
    debug_out[o + 5u] = hd.diff.y;
    debug_out[o + 6u] = hd.diff.z;
    debug_out[o + 7u] = 0.0;
}

// hemisphere_to_plane(view.xyz), disk_to_square(light.xy): 4 values per query.
@compute @workgroup_size(EVAL_WORKGROUP_SIZE)
fn debug_concentric(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if i >= params.n_queries {
        return;
    }
    let q = queries[i];
    let uv = hemisphere_to_plane(q.view.xyz);
    let s = disk_to_square(q.light.xy);
    let o = i * 4u;
    debug_out[o + 0u] = uv.x;
    debug_out[o + 1u] = uv.y;
    debug_out[o + 2u] = s.x;
    debug_out[o + 3u] = s.y;
}

// plane_point_offset(pos, view.xy) -> bitcast cell (x, y), frac (x, y): 4 values per query.
@compute @workgroup_size(EVAL_WORKGROUP_SIZE)
fn debug_plane_point(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if i >= params.n_queries {
        return;
    }
    let q = queries[i];
    let p = plane_point_offset(q.pos, q.view.xy);
    let o = i * 4u;
    debug_out[o + 0u] = bitcast<f32>(p.cell.x);
    debug_out[o + 1u] = bitcast<f32>(p.cell.y);
    debug_out[o + 2u] = p.frac.x;
    debug_out[o + 3u] = p.frac.y;
}

// triangle_grid(pos) and the hashes of its vertices under seed = bits of light.w: vertex ids
// (bitcast, 6), weights (3), rel (6), hash_vertex of each vertex (bitcast, 3), vertex_random of
// vertex 1 (4): 22 values per query.
@compute @workgroup_size(EVAL_WORKGROUP_SIZE)
fn debug_triangle_grid(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if i >= params.n_queries {
        return;
    }
    let q = queries[i];
    let seed = bitcast<u32>(q.light.w);
    let g = triangle_grid(q.pos);
    let o = i * 22u;
    for (var k = 0u; k < 3u; k++) {
        debug_out[o + 2u * k] = bitcast<f32>(g.vertex[k].x);
        debug_out[o + 2u * k + 1u] = bitcast<f32>(g.vertex[k].y);
        debug_out[o + 6u + k] = g.w[k];
        debug_out[o + 9u + 2u * k] = g.rel[k].x;
        debug_out[o + 9u + 2u * k + 1u] = g.rel[k].y;
        debug_out[o + 15u + k] = bitcast<f32>(hash_vertex(g.vertex[k], seed));
    }
    let r = vertex_random(g.vertex[0], seed);
    debug_out[o + 18u] = r.x;
    debug_out[o + 19u] = r.y;
    debug_out[o + 20u] = r.z;
    debug_out[o + 21u] = r.w;
}

// The plane fetches of the model, per query, one after the other:
// f_U at pos (tiled), f_H at view.xy (clamp), f_D at view.zw (clamp), f_U at light.xy (wrap);
// 2 * u channels + 2 * direction channels values per query (direction planes of a NeuMIP-like
// model have 0 channels).
@compute @workgroup_size(EVAL_WORKGROUP_SIZE)
fn debug_plane_fetch(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if i >= params.n_queries {
        return;
    }
    let q = queries[i];
    let m = params.model;
    let cu = m.plane_u.channels;
    let cd = m.plane_h.channels;
    var f: Activation;
    tiled_plane_fetch(m.plane_u, q.pos, &f, 0u);
    if cd > 0u {
        fetch(m.plane_h, taps(m.plane_h, q.view.xy, ADDRESSING_CLAMP), &f, cu);
        fetch(m.plane_d, taps(m.plane_d, q.view.zw, ADDRESSING_CLAMP), &f, cu + cd);
    }
    fetch(m.plane_u, taps(m.plane_u, q.light.xy, ADDRESSING_WRAP), &f, cu + 2u * cd);
    let n = 2u * cu + 2u * cd;
    for (var k = 0u; k < n; k++) {
        debug_out[i * n + k] = f[k];
    }
}

// mlp_eval_one on debug_in[i * n_in ..] -> n_out values per query.
@compute @workgroup_size(EVAL_WORKGROUP_SIZE)
fn debug_mlp(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if i >= params.n_queries {
        return;
    }
    let m = params.model;
    let n_in = mlp_layers.layers[0].n_in;
    let n_out = mlp_layers.layers[m.n_layers - 1u].n_out;
    var x: Activation;
    for (var k = 0u; k < n_in; k++) {
        x[k] = debug_in[i * n_in + k];
    }
    mlp_eval_one(&x, m.n_layers, m.output);
    for (var k = 0u; k < n_out; k++) {
        debug_out[i * n_out + k] = x[k];
    }
}
