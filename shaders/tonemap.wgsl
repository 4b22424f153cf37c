// The tonemap pass: linear HDR -> 8-bit sRGB (exposure, clamp to [0, 1], the sRGB transfer
// function, rounding to 8 bits; non-finite values are 0), one pixel per invocation.
// CPU twin: `tonemap_srgb8` in crates/btf-core/src/render/mod.rs (and
// `btf_core::image::Image::to_srgb8`, `linear_to_srgb`); host side crates/btf-gpu/src/renderer.rs.

// Must match `GpuShadeParams` in crates/btf-core/src/render/mod.rs (32 bytes).
struct GpuShadeParams {
    width: u32,
    height: u32,
    exposure: f32,
    pad0: u32,
    color: vec4<f32>,
}

@group(0) @binding(0) var<uniform> tonemap_params: GpuShadeParams;
@group(0) @binding(1) var hdr_in: texture_2d<f32>;
// Rgba8Unorm holding sRGB-encoded values (not an -srgb format: no conversion on store).
@group(0) @binding(2) var ldr_out: texture_storage_2d<rgba8unorm, write>;

// Must match RENDER_WORKGROUP_SIDE in crates/btf-gpu/src/shaders.rs.
const TONEMAP_WORKGROUP_SIDE: u32 = 8u;

// linear_to_srgb (IEC 61966-2-1).
fn linear_to_srgb(x: f32) -> f32 {
    let c = clamp(x, 0.0, 1.0);
    if c <= 0.0031308 {
        return 12.92 * c;
    }
    return 1.055 * pow(c, 1.0 / 2.4) - 0.055;
}

// f32::is_finite through the bits (a driver may fold `x == x` away).
fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

// One channel to a multiple of 1/255, rounded as `(s * 255 + 0.5) as u8` on the CPU; the
// unorm store of k / 255 is exactly k.
fn tonemap_channel(c: f32, exposure: f32) -> f32 {
    var v = c;
    if !is_finite(v) {
        v = 0.0;
    }
    return floor(linear_to_srgb(v * exposure) * 255.0 + 0.5) / 255.0;
}

@compute @workgroup_size(TONEMAP_WORKGROUP_SIDE, TONEMAP_WORKGROUP_SIDE)
fn tonemap_main(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= tonemap_params.width || id.y >= tonemap_params.height {
        return;
    }
    let p = vec2<i32>(id.xy);
    let rgb = textureLoad(hdr_in, p, 0).xyz;
    let e = tonemap_params.exposure;
    textureStore(ldr_out, p, vec4<f32>(tonemap_channel(rgb.x, e), tonemap_channel(rgb.y, e), tonemap_channel(rgb.z, e), 1.0));
}
