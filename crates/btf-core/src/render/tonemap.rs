//! The tonemap pass's rule (twin of `shaders/tonemap.wgsl`, and of [`crate::image::Tonemap`]):
//! linear RGB x exposure to 8-bit sRGB.

use glam::Vec3;

use crate::error::{Error, Result};

/// The tonemap of one pixel (twin of `shaders/tonemap.wgsl`, and of
/// [`crate::image::Image::to_srgb8`]): RGBA, alpha 255.
pub fn tonemap_srgb8(rgb: Vec3, exposure: f32) -> [u8; 4] {
    let q = |c: f32| {
        let c = if c.is_finite() { c } else { 0.0 };
        (crate::image::linear_to_srgb(c * exposure) * 255.0 + 0.5) as u8
    };
    [q(rgb.x), q(rgb.y), q(rgb.z), 255]
}

/// Writes 8-bit sRGB RGBA pixels (rows top to bottom, e.g. a GPU frame's tonemapped bytes)
/// as a PNG, atomically. Errors when the byte count is not `width * height * 4`.
pub fn save_srgb8_png(path: &std::path::Path, width: u32, height: u32, rgba: &[u8]) -> Result<()> {
    if rgba.len() as u64 != width as u64 * height as u64 * 4 {
        return Err(Error::ShapeMismatch(format!("{} bytes for a {width}x{height} RGBA image", rgba.len())));
    }
    crate::fs::write_atomic(path, |w| {
        let enc = ::image::codecs::png::PngEncoder::new(w);
        ::image::ImageEncoder::write_image(enc, rgba, width, height, ::image::ExtendedColorType::Rgba8)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tonemap_matches_the_image_tonemap() {
        let px = [Vec3::new(0.0, 0.5, 1.0), Vec3::new(-1.0, 2.0, f32::NAN), Vec3::splat(0.0031)];
        let img = crate::image::Image::from_pixels(3, 1, px.to_vec()).unwrap();
        let rgb = img.to_srgb8(crate::image::Tonemap { exposure: 1.5 });
        for (i, p) in px.iter().enumerate() {
            assert_eq!(tonemap_srgb8(*p, 1.5)[..3], rgb[3 * i..3 * i + 3]);
        }
    }
}
