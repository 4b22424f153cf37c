// The hardware-filtered fast path of the bilinear plane fetch (`FetchPath::Hardware`): a
// feature plane of C channels is a 2D array texture of ceil(C / 4) RGBA layers (channel
// 4 l + k in component k of layer l, padding zero; crates/btf-core/src/gpu_layout.rs,
// `plane_texture_layers`), sampled with a linear sampler at level 0. Twin of
// crates/btf-core/src/model/plane.rs (`FeaturePlane::fetch` at `FeaturePlane::taps`), with one
// caveat: the texture unit, not this code, weights the 4 texels, with its own sub-texel
// precision (Vulkan guarantees 4 bits, 8 is typical), so the result differs from the exact
// path (`shaders/plane.wgsl`) by up to that quantization of the neighbouring texels'
// differences. Texel centres and addressing are the same as the exact path's: centre of
// texel (x, y) at ((x + 0.5) / width, (y + 0.5) / height); a Repeat sampler is `Addressing::Wrap`
// (f_U, at the `PlanePoint`'s fraction: the integer cell never reaches the sampler), a
// ClampToEdge sampler is `Addressing::Clamp` (f_H, f_D).

// FeaturePlane::fetch through the sampler `s`: writes the `channels` filtered values of `tex`
// at uv into out[out_offset .. out_offset + channels].
fn plane_texture_fetch(tex: texture_2d_array<f32>, s: sampler, channels: u32, uv: vec2<f32>, out: ptr<function, Activation>, out_offset: u32) {
    let layers = (channels + 3u) / 4u;
    for (var l = 0u; l < layers; l++) {
        let v = textureSampleLevel(tex, s, uv, l, 0.0);
        for (var k = 0u; k < 4u; k++) {
            let ch = 4u * l + k;
            if ch < channels {
                (*out)[out_offset + ch] = v[k];
            }
        }
    }
}
