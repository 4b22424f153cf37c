// Naive linear blending of random patches: the baseline of histogram-preserving blending.
// CPU twin: crates/btf-core/src/synth/linear_blend.rs (`fetch`): same grid, same patches, the
// three fetched values blended with the barycentric weights.

// linear_blend::fetch: the linear blend at pos into out[out_offset .. out_offset + channels].
fn linear_blend_fetch(synth: GpuSynth, pos: PlanePoint, footprint: f32, out: ptr<function, Activation>, out_offset: u32) {
    let pyramid = synth.pyramid;
    let c = synth.channels;
    let grid = periodic_grid(pos, synth.period);
    let lod = pyramid_lod(pyramid, footprint * pyramid.side);
    var x: Activation;
    for (var ch = 0u; ch < c; ch++) {
        (*out)[out_offset + ch] = 0.0;
    }
    for (var i = 0u; i < 3u; i++) {
        let uv = patch_uv(grid.vertex[i], grid.rel[i], pos.frac, synth.seed, 0.0, synth.placement);
        pyramid_fetch(pyramid, uv, lod, placement_addressing(synth.placement), &x, 0u);
        for (var ch = 0u; ch < c; ch++) {
            (*out)[out_offset + ch] += grid.w[i] * x[ch];
        }
    }
}
