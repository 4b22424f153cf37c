// Histogram-preserving blending (Heitz and Neyret 2018) over the exact triangle grid.
// CPU twin: crates/btf-core/src/synth/histogram.rs (`HistogramData::{lut_row, lut_lookup,
// fetch, blend}`) and `Decorrelation::unproject` of crates/btf-core/src/synth/decorrelate.rs; same
// names, same step order. The Gaussianized, decorrelated example is a pyramid in `planes`; the
// LUT rows (T^-1 per channel, prefiltered per level), the PCA mean and basis are f32 arrays in
// `planes` too, located by `GpuSynth` (computed on the CPU at load time, never here).

// Mean of the Gaussianized channels (histogram::GAUSS_MEAN).
const GAUSS_MEAN: f32 = 0.5;

// HistogramData::lut_row: T^-1 of channel ch at Gaussian value g, LUT row `row`.
fn histogram_lut_row(synth: GpuSynth, row: u32, ch: u32, g: f32) -> f32 {
    let c = synth.channels;
    let lw = synth.lut_width;
    let entries = synth.lut_offset + (row * c + ch) * lw;
    let x = clamp(g * f32(lw) - 0.5, 0.0, f32(lw - 1u));
    let i0 = u32(x);
    let t = x - f32(i0);
    let i1 = min(i0 + 1u, lw - 1u);
    return planes[entries + i0] + t * (planes[entries + i1] - planes[entries + i0]);
}

// HistogramData::lut_lookup: T^-1 of channel ch at Gaussian value g and level of detail lod
// (rows interpolated).
fn histogram_lut_lookup(synth: GpuSynth, ch: u32, g: f32, lod: f32) -> f32 {
    let r0 = u32(lod);
    let t = lod - f32(r0);
    let v0 = histogram_lut_row(synth, r0, ch, g);
    if t > 0.0 && r0 + 1u < synth.lut_rows {
        return v0 + t * (histogram_lut_row(synth, r0 + 1u, ch, g) - v0);
    }
    return v0;
}

// Decorrelation::unproject: x_c = mean_c + sum_k basis[k][c] y_k into out[out_offset ..].
fn decorrelation_unproject(synth: GpuSynth, y: ptr<function, Activation>, out: ptr<function, Activation>, out_offset: u32) {
    let c = synth.channels;
    for (var ch = 0u; ch < c; ch++) {
        (*out)[out_offset + ch] = planes[synth.mean_offset + ch];
    }
    for (var k = 0u; k < c; k++) {
        let yk = (*y)[k];
        for (var ch = 0u; ch < c; ch++) {
            (*out)[out_offset + ch] += planes[synth.basis_offset + k * c + ch] * yk;
        }
    }
}

// HistogramData::fetch: the synthesized features at pos into out[out_offset .. + channels].
fn histogram_fetch(synth: GpuSynth, pos: PlanePoint, footprint: f32, out: ptr<function, Activation>, out_offset: u32) {
    let pyramid = synth.pyramid;
    let grid = periodic_grid(pos, synth.period);
    let lod = pyramid_lod(pyramid, footprint * pyramid.side);
    let addressing = placement_addressing(synth.placement);
    var g0: Activation;
    var g1: Activation;
    var g2: Activation;
    pyramid_fetch(pyramid, patch_uv(grid.vertex[0], grid.rel[0], pos.frac, synth.seed, 0.0, synth.placement), lod, addressing, &g0, 0u);
    pyramid_fetch(pyramid, patch_uv(grid.vertex[1], grid.rel[1], pos.frac, synth.seed, 0.0, synth.placement), lod, addressing, &g1, 0u);
    pyramid_fetch(pyramid, patch_uv(grid.vertex[2], grid.rel[2], pos.frac, synth.seed, 0.0, synth.placement), lod, addressing, &g2, 0u);
    let w1 = grid.w.x;
    let w2 = grid.w.y;
    let w3 = grid.w.z;
    let norm = 1.0 / sqrt(w1 * w1 + w2 * w2 + w3 * w3);
    histogram_blend(synth, &g0, &g1, &g2, grid.w, norm, lod, out, out_offset);
}

// HistogramData::blend: the variance-preserving blend of three Gaussianized fetches with
// weights w, scaled by norm, through T^-1 and back from PCA space into out[out_offset ..];
// shared with structure.wgsl.
fn histogram_blend(
    synth: GpuSynth,
    g0: ptr<function, Activation>,
    g1: ptr<function, Activation>,
    g2: ptr<function, Activation>,
    w: vec3<f32>,
    norm: f32,
    lod: f32,
    out: ptr<function, Activation>,
    out_offset: u32,
) {
    let w1 = w.x;
    let w2 = w.y;
    let w3 = w.z;
    var y: Activation;
    for (var ch = 0u; ch < synth.channels; ch++) {
        let blended = (w1 * ((*g0)[ch] - GAUSS_MEAN) + w2 * ((*g1)[ch] - GAUSS_MEAN) + w3 * ((*g2)[ch] - GAUSS_MEAN)) * norm + GAUSS_MEAN;
        y[ch] = histogram_lut_lookup(synth, ch, blended, lod);
    }
    decorrelation_unproject(synth, &y, out, out_offset);
}
