// Plain tiling through the example's pyramid: the synthesis baseline, with minification.
// CPU twin: crates/btf-core/src/synth/tiling.rs (`fetch`). The query's fraction is the example
// uv, exactly at any distance (the cell is dropped); fetches wrap at every level.

// tiling::fetch: the tiled example at pos (footprint in example widths) into
// out[out_offset .. out_offset + channels].
fn tiling_fetch(synth: GpuSynth, pos: PlanePoint, footprint: f32, out: ptr<function, Activation>, out_offset: u32) {
    let pyramid = synth.pyramid;
    let lod = pyramid_lod(pyramid, footprint * pyramid.side);
    pyramid_fetch(pyramid, pos.frac, lod, ADDRESSING_WRAP, out, out_offset);
}
