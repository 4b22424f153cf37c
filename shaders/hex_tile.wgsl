// Hex-tiling (Mikkelsen 2022, JCGT 11(3)) over the exact triangle grid.
// CPU twin: crates/btf-core/src/synth/hex_tile.rs (`gain` = `hex_gain`, `hex_weights`,
// `fetch` = `hex_tile_fetch`) and
// `Decorrelation::importance` of crates/btf-core/src/synth/decorrelate.rs; same names, same
// step order. The example's pyramid, the PCA mean and basis (row 0 = PC1, the importance axis)
// are in `planes`, located by `GpuSynth` with the options and PC1's range (computed on the CPU
// at load time, never here).

// f32::powf for x >= 0 (prefixed hex_, as WGSL has one namespace). WGSL's pow(x, y) is
// exp2(y log2(x)) and leaves x = 0 undefined; libm gives 0 for y > 0 and 1 for y = 0 (a vertex
// of zero weight, a gain of exponent 0).
fn hex_powf(x: f32, y: f32) -> f32 {
    if x == 0.0 {
        return select(0.0, 1.0, y == 0.0);
    }
    return pow(x, y);
}

// Decorrelation::importance: the first principal component of x mapped to [0, 1] by the
// example's range on that axis; 0.5 for a constant example.
fn decorrelation_importance(synth: GpuSynth, x: ptr<function, Activation>) -> f32 {
    let c = synth.channels;
    var pc1 = 0.0;
    for (var ch = 0u; ch < c; ch++) {
        pc1 += planes[synth.basis_offset + ch] * ((*x)[ch] - planes[synth.mean_offset + ch]);
    }
    let range = synth.importance_max - synth.importance_min;
    if range > 0.0 {
        return clamp((pc1 - synth.importance_min) / range, 0.0, 1.0);
    }
    return 0.5;
}

// gain (prefixed hex_): Mikkelsen's contrast gain of one weight, k = log(1 - r) / log(0.5).
fn hex_gain(x: f32, r: f32) -> f32 {
    let k = log(1.0 - r) / log(0.5);
    if x < 0.5 {
        return 0.5 * hex_powf(2.0 * x, k);
    }
    return 1.0 - 0.5 * hex_powf(2.0 - 2.0 * x, k);
}

// hex_weights: the blend weights from barycentric weights w and importances d (in [0, 1]).
fn hex_weights(w: vec3<f32>, d: vec3<f32>, synth: GpuSynth) -> vec3<f32> {
    var big_w = vec3<f32>(0.0);
    for (var i = 0u; i < 3u; i++) {
        let di = 1.0 + synth.hex_falloff * (d[i] - 1.0);
        big_w[i] = di * hex_powf(max(w[i], 0.0), synth.hex_exponent);
    }
    let s = big_w[0] + big_w[1] + big_w[2];
    for (var i = 0u; i < 3u; i++) {
        big_w[i] /= s;
    }
    if synth.hex_contrast != 0.5 {
        for (var i = 0u; i < 3u; i++) {
            big_w[i] = hex_gain(big_w[i], synth.hex_contrast);
        }
        let s2 = big_w[0] + big_w[1] + big_w[2];
        for (var i = 0u; i < 3u; i++) {
            big_w[i] /= s2;
        }
    }
    return big_w;
}

// hex_tile::fetch: hex-tiling at pos (footprint in example widths) into
// out[out_offset .. out_offset + channels]. Three samples instead of the CPU's array of three:
// WGSL passes pointers to whole variables only.
fn hex_tile_fetch(synth: GpuSynth, pos: PlanePoint, footprint: f32, out: ptr<function, Activation>, out_offset: u32) {
    let pyramid = synth.pyramid;
    let c = synth.channels;
    let grid = periodic_grid(pos, synth.period);
    let lod = pyramid_lod(pyramid, footprint * pyramid.side);
    let addressing = placement_addressing(synth.placement);
    var col0: Activation;
    var col1: Activation;
    var col2: Activation;
    var d = vec3<f32>(0.0);
    let uv0 = patch_uv(grid.vertex[0], grid.rel[0], pos.frac, synth.seed, synth.hex_rotation, synth.placement);
    pyramid_fetch(pyramid, uv0, lod, addressing, &col0, 0u);
    d[0] = decorrelation_importance(synth, &col0);
    let uv1 = patch_uv(grid.vertex[1], grid.rel[1], pos.frac, synth.seed, synth.hex_rotation, synth.placement);
    pyramid_fetch(pyramid, uv1, lod, addressing, &col1, 0u);
    d[1] = decorrelation_importance(synth, &col1);
    let uv2 = patch_uv(grid.vertex[2], grid.rel[2], pos.frac, synth.seed, synth.hex_rotation, synth.placement);
    pyramid_fetch(pyramid, uv2, lod, addressing, &col2, 0u);
    d[2] = decorrelation_importance(synth, &col2);
    let big_w = hex_weights(grid.w, d, synth);
    for (var ch = 0u; ch < c; ch++) {
        (*out)[out_offset + ch] = big_w[0] * col0[ch] + big_w[1] * col1[ch] + big_w[2] * col2[ch];
    }
}
