// Image quilting's per-query fetch: the quilt (built offline on the CPU, at load time) repeated
// with its own period, through its pyramid.
// CPU twin: crates/btf-core/src/synth/quilt.rs (`Quilt::texel_coord`, `Quilt::fetch`); same
// names, same step order. The quilt's levels are a `GpuPyramid` in `planes` (`GpuSynth::pyramid`,
// level 0 = the quilt); a cell of the plane is one example width (`quilt_example_width` texels).

// Quilt::texel_coord: the quilt texel coordinates of pos; the integer part
// (cell mod Q) * w mod Q in u32 (Q the quilt side in texels, at most 2^14), exact at any distance.
fn quilt_texel_coord(synth: GpuSynth, pos: PlanePoint) -> vec2<f32> {
    let p = synth.pyramid.levels[0];
    let qw = p.width;
    let qh = p.height;
    let w = synth.quilt_example_width;
    let h = synth.quilt_example_height;
    let ix = (u32(rem_euclid(pos.cell.x, i32(qw))) * w) % qw;
    let iy = (u32(rem_euclid(pos.cell.y, i32(qh))) * h) % qh;
    return vec2<f32>(f32(ix) + pos.frac.x * f32(w), f32(iy) + pos.frac.y * f32(h));
}

// Quilt::fetch: the quilt at pos (footprint in example widths) into
// out[out_offset .. out_offset + channels].
fn quilt_fetch(synth: GpuSynth, pos: PlanePoint, footprint: f32, out: ptr<function, Activation>, out_offset: u32) {
    let pyramid = synth.pyramid;
    let p = pyramid.levels[0];
    let t = quilt_texel_coord(synth, pos);
    let uv = vec2<f32>(t.x / f32(p.width), t.y / f32(p.height));
    let lod = pyramid_lod(pyramid, footprint * f32(max(synth.quilt_example_width, synth.quilt_example_height)));
    pyramid_fetch(pyramid, uv, lod, ADDRESSING_WRAP, out, out_offset);
}
