//! Linear RGB images, EXR and PNG files, and the tonemap to sRGB.
//!
//! Images hold linear RGB in f32, rows top to bottom. EXR stores them as they are (32-bit float
//! RGB). PNG stores 8-bit sRGB through the documented tonemap [`Tonemap`]: multiply by the
//! exposure, clamp to [0, 1], apply the sRGB transfer function (IEC 61966-2-1), round to 8 bits.
//! No curve compresses highlights: what clips in the PNG is visible in the EXR.

use std::path::Path;

use glam::Vec3;

use crate::error::{Error, Result};
use crate::fs::write_atomic;

/// The largest image side accepted (2^15 pixels).
pub const MAX_IMAGE_SIDE: u32 = 1 << 15;

/// The most pixels an image may have (2^27, 1.5 GiB of f32 RGB): bounds what a file header can
/// make us allocate.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 27;

/// A linear RGB image, f32, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    width: u32,
    height: u32,
    data: Vec<Vec3>,
}

/// How linear values become 8-bit sRGB in a PNG.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tonemap {
    /// Linear scale applied before clamping.
    pub exposure: f32,
}

impl Default for Tonemap {
    fn default() -> Self {
        Self { exposure: 1.0 }
    }
}

impl Tonemap {
    /// A tonemap of `exposure`: finite and above 0 (a NaN or zero exposure would write a black
    /// image without a word).
    pub fn new(exposure: f32) -> Result<Self> {
        if !(exposure.is_finite() && exposure > 0.0) {
            return Err(Error::InvalidArgument(format!("exposure {exposure}: must be finite and above 0")));
        }
        Ok(Self { exposure })
    }
}

/// The Rec. 709 luminance of linear RGB (what [`Tonemap::auto`] and the ring measures weigh).
#[inline]
pub fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

/// The luminance percentile [`Tonemap::auto`] exposes by: 1 % of the lit pixels may clip.
pub const AUTO_EXPOSURE_PERCENTILE: f32 = 0.99;
/// The linear value [`Tonemap::auto`] puts that percentile at (sRGB 0.955, 8-bit 244).
pub const AUTO_EXPOSURE_WHITE: f32 = 0.9;
/// The range [`Tonemap::auto`] keeps the exposure in, so a nearly black frame is not
/// amplified into noise: `[1 / AUTO_EXPOSURE_LIMIT, AUTO_EXPOSURE_LIMIT]`.
pub const AUTO_EXPOSURE_LIMIT: f32 = 1024.0;

impl Tonemap {
    /// The exposure a frame's luminance asks for, by a fixed percentile rule: the
    /// [`AUTO_EXPOSURE_PERCENTILE`] of the Rec. 709 luminance over the pixels that are lit
    /// (luminance above 0: the background and the shadowed surface are not counted) is put at
    /// [`AUTO_EXPOSURE_WHITE`], within [`AUTO_EXPOSURE_LIMIT`]. A frame with no lit pixel gets
    /// exposure 1. Non-finite pixels are ignored.
    pub fn auto(img: &Image) -> Tonemap {
        let mut lit: Vec<f32> =
            img.pixels().iter().map(|&c| luminance(c)).filter(|l| l.is_finite() && *l > 0.0).collect();
        if lit.is_empty() {
            return Tonemap { exposure: 1.0 };
        }
        let k = ((lit.len() - 1) as f32 * AUTO_EXPOSURE_PERCENTILE).round() as usize;
        let (_, p, _) = lit.select_nth_unstable_by(k, f32::total_cmp);
        let exposure = (AUTO_EXPOSURE_WHITE / *p).clamp(1.0 / AUTO_EXPOSURE_LIMIT, AUTO_EXPOSURE_LIMIT);
        Tonemap { exposure }
    }

    /// `Some(exposure)` as [`Tonemap::new`], `None` as [`Tonemap::auto`] of `img`: what an
    /// `--exposure` option that defaults to automatic means.
    pub fn given_or_auto(exposure: Option<f32>, img: &Image) -> Result<Tonemap> {
        match exposure {
            Some(e) => Tonemap::new(e),
            None => Ok(Tonemap::auto(img)),
        }
    }
}

/// The sRGB transfer function (linear [0, 1] -> encoded [0, 1]).
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 }
}

/// The inverse sRGB transfer function (encoded [0, 1] -> linear [0, 1]).
#[inline]
pub fn srgb_to_linear(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.040_45 { x / 12.92 } else { ((x + 0.055) / 1.055).powf(2.4) }
}

impl Image {
    /// A black image. Errors on a zero or oversized side.
    pub fn new(width: u32, height: u32) -> Result<Self> {
        Self::check_size(width, height)?;
        let data = crate::samples::try_zeroed(width as usize * height as usize)?;
        Ok(Self { width, height, data })
    }

    /// An image from pixels, row-major. Errors when the count does not match.
    pub fn from_pixels(width: u32, height: u32, data: Vec<Vec3>) -> Result<Self> {
        Self::check_size(width, height)?;
        if data.len() != width as usize * height as usize {
            return Err(Error::ShapeMismatch(format!("{} pixels for a {width}x{height} image", data.len())));
        }
        Ok(Self { width, height, data })
    }

    fn check_size(width: u32, height: u32) -> Result<()> {
        if width == 0
            || height == 0
            || width > MAX_IMAGE_SIDE
            || height > MAX_IMAGE_SIDE
            || width as u64 * height as u64 > MAX_IMAGE_PIXELS
        {
            return Err(Error::InvalidSize(format!(
                "image size {width}x{height} (each side must be 1..={MAX_IMAGE_SIDE}, at most \
                 {MAX_IMAGE_PIXELS} pixels)"
            )));
        }
        Ok(())
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The pixels, row-major.
    pub fn pixels(&self) -> &[Vec3] {
        &self.data
    }

    /// The pixels, mutable.
    pub fn pixels_mut(&mut self) -> &mut [Vec3] {
        &mut self.data
    }

    /// Pixel (x, y). Panics when out of range.
    #[inline]
    pub fn get(&self, x: u32, y: u32) -> Vec3 {
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Sets pixel (x, y). Panics when out of range.
    #[inline]
    pub fn set(&mut self, x: u32, y: u32, v: Vec3) {
        self.data[y as usize * self.width as usize + x as usize] = v;
    }

    /// Mean of all pixels.
    pub fn mean(&self) -> Vec3 {
        self.data.iter().copied().sum::<Vec3>() / self.data.len() as f32
    }

    /// Places `other` to the right of `self` (heights must match).
    pub fn hconcat(&self, other: &Image) -> Result<Image> {
        if self.height != other.height {
            return Err(Error::ShapeMismatch(format!(
                "cannot place a {}-row image beside a {}-row one",
                other.height, self.height
            )));
        }
        let mut out = Image::new(self.width + other.width, self.height)?;
        for y in 0..self.height {
            for x in 0..self.width {
                out.set(x, y, self.get(x, y));
            }
            for x in 0..other.width {
                out.set(self.width + x, y, other.get(x, y));
            }
        }
        Ok(out)
    }

    /// Places `other` below `self` (widths must match).
    pub fn vconcat(&self, other: &Image) -> Result<Image> {
        if self.width != other.width {
            return Err(Error::ShapeMismatch(format!(
                "cannot place a {}-column image below a {}-column one",
                other.width, self.width
            )));
        }
        let mut data = Vec::with_capacity(self.data.len() + other.data.len());
        data.extend_from_slice(&self.data);
        data.extend_from_slice(&other.data);
        Image::from_pixels(self.width, self.height + other.height, data)
    }

    /// 8-bit sRGB bytes (RGB, row-major) through `tonemap`.
    pub fn to_srgb8(&self, tonemap: Tonemap) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.data.len() * 3);
        for p in &self.data {
            for c in p.to_array() {
                let c = if c.is_finite() { c } else { 0.0 };
                out.push((linear_to_srgb(c * tonemap.exposure) * 255.0 + 0.5) as u8);
            }
        }
        out
    }

    /// Writes an 8-bit sRGB PNG (atomically).
    pub fn save_png(&self, path: &Path, tonemap: Tonemap) -> Result<()> {
        let bytes = self.to_srgb8(tonemap);
        write_atomic(path, |w| {
            let enc = image::codecs::png::PngEncoder::new(w);
            image::ImageEncoder::write_image(enc, &bytes, self.width, self.height, image::ExtendedColorType::Rgb8)
                .map_err(|e| std::io::Error::other(e.to_string()))
        })
    }

    /// Writes a 32-bit float RGB EXR (atomically).
    pub fn save_exr(&self, path: &Path) -> Result<()> {
        use exr::prelude::*;
        let (w, h) = (self.width as usize, self.height as usize);
        let img = exr::image::Image::from_channels(
            (w, h),
            SpecificChannels::rgb(|pos: Vec2<usize>| {
                let p = self.data[pos.y() * w + pos.x()];
                (p.x, p.y, p.z)
            }),
        );
        write_atomic(path, |file| {
            let mut buf = std::io::Cursor::new(Vec::new());
            img.write().to_buffered(&mut buf).map_err(|e| std::io::Error::other(e.to_string()))?;
            std::io::Write::write_all(file, buf.get_ref())
        })
    }

    /// Writes PNG or EXR by the file extension (`.png`, `.exr`).
    pub fn save(&self, path: &Path, tonemap: Tonemap) -> Result<()> {
        match extension(path).as_deref() {
            Some("png") => self.save_png(path, tonemap),
            Some("exr") => self.save_exr(path),
            _ => Err(Error::InvalidArgument(format!("{}: unknown image extension (use .png or .exr)", path.display()))),
        }
    }

    /// Reads a PNG (any bit depth; sRGB decoded to linear) or an EXR (RGB channels, linear).
    pub fn load(path: &Path) -> Result<Image> {
        Self::load_limited(path, MAX_LOAD_PIXELS, "image files")
    }

    /// [`Image::load`] of at most `max_pixels` (and [`MAX_LOAD_PIXELS`]): a file that declares
    /// more is an error before any pixel is decoded. `what` names the limit in the message
    /// ("synthesis examples").
    pub fn load_limited(path: &Path, max_pixels: u64, what: &str) -> Result<Image> {
        let max = max_pixels.min(MAX_LOAD_PIXELS);
        match extension(path).as_deref() {
            Some("exr") => Self::load_exr(path, max, what),
            _ => Self::load_png(path, max, what),
        }
    }

    fn load_png(path: &Path, max: u64, what: &str) -> Result<Image> {
        let open = || -> Result<_> {
            let mut r = image::ImageReader::open(path)
                .map_err(|e| Error::io(path, e))?
                .with_guessed_format()
                .map_err(|e| Error::io(path, e))?;
            r.limits(decode_limits());
            Ok(r)
        };
        // The declared size first: a small file can declare a huge image.
        let (w, h) = open()?.into_dimensions().map_err(|e| Error::Image { path: path.into(), why: e.to_string() })?;
        check_load_size(path, w, h, max, what)?;
        let img = open()?.decode().map_err(|e| Error::Image { path: path.into(), why: e.to_string() })?.to_rgb32f();
        let data =
            img.pixels().map(|p| Vec3::new(srgb_to_linear(p[0]), srgb_to_linear(p[1]), srgb_to_linear(p[2]))).collect();
        Image::from_pixels(w, h, data)
    }

    fn load_exr(path: &Path, max: u64, what: &str) -> Result<Image> {
        use exr::prelude::*;
        let img = read_first_rgba_layer_from_file(
            path,
            move |res, _| {
                let (w, h) = (res.width(), res.height());
                // Allocate only what the size check will accept; anything else fails below.
                let n = w.saturating_mul(h);
                let n = if n as u64 <= max { n } else { 0 };
                (w, h, vec![Vec3::ZERO; n])
            },
            |(w, _h, data), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
                if let Some(p) = data.get_mut(pos.y() * *w + pos.x()) {
                    *p = Vec3::new(r, g, b);
                }
            },
        )
        .map_err(|e| crate::error::Error::Exr { path: path.into(), why: e.to_string() })?;
        let (w, h, data) = img.layer_data.channel_data.pixels;
        check_load_size(path, w as u32, h as u32, max, what)?;
        Self::from_pixels(w as u32, h as u32, data).map_err(|e| crate::error::Error::format(path, e.to_string()))
    }
}

/// The most pixels an image file may declare to be read: 2^25 (e.g. 8192 x 4096). Decoding
/// holds the file's own pixels and their linear f32 copy (up to about 1 GiB at this size); a file
/// that declares more is an error before any pixel is decoded.
pub const MAX_LOAD_PIXELS: u64 = 1 << 25;

fn check_load_size(path: &Path, w: u32, h: u32, max: u64, what: &str) -> Result<()> {
    let n = w as u64 * h as u64;
    if w == 0 || h == 0 || n > max {
        return Err(Error::format(path, format!("declares {w}x{h} pixels; {what} are read up to {max} pixels")));
    }
    Ok(())
}

/// The image crate's decoder limits for [`MAX_LOAD_PIXELS`]: sides and allocation bounded, so a
/// decoder never allocates what a header claims beyond them.
fn decode_limits() -> image::Limits {
    let mut l = image::Limits::default();
    l.max_image_width = Some(MAX_IMAGE_SIDE);
    l.max_image_height = Some(MAX_IMAGE_SIDE);
    l.max_alloc = Some(MAX_LOAD_PIXELS * 16);
    l
}

fn extension(path: &Path) -> Option<String> {
    path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_exposure_puts_the_lit_percentile_at_the_white_point() {
        // 1,000 lit pixels of luminance 0.001..=1.0 (grey), 500 black ones (background).
        let mut px: Vec<Vec3> = (1..=1000).map(|i| Vec3::splat(i as f32 * 0.001)).collect();
        px.extend(std::iter::repeat_n(Vec3::ZERO, 500));
        let img = Image::from_pixels(1500, 1, px).unwrap();
        let t = Tonemap::auto(&img);
        // The 99th percentile of the lit pixels is the 990th smallest: 0.990.
        assert!((t.exposure - AUTO_EXPOSURE_WHITE / 0.990).abs() < 1e-4, "{}", t.exposure);
        // Scaling the frame scales the exposure inversely: the PNG does not change.
        let dim = Image::from_pixels(1500, 1, img.pixels().iter().map(|p| *p * 0.01).collect()).unwrap();
        assert!((Tonemap::auto(&dim).exposure * 0.01 / t.exposure - 1.0).abs() < 1e-4);
        // A black frame: exposure 1; a nearly black one is not amplified past the limit.
        assert_eq!(Tonemap::auto(&Image::new(4, 4).unwrap()).exposure, 1.0);
        let faint = Image::from_pixels(1, 1, vec![Vec3::splat(1e-9)]).unwrap();
        assert_eq!(Tonemap::auto(&faint).exposure, AUTO_EXPOSURE_LIMIT);
        assert_eq!(Tonemap::given_or_auto(Some(2.0), &faint).unwrap().exposure, 2.0);
        assert!(Tonemap::given_or_auto(Some(0.0), &faint).is_err());
    }

    #[test]
    fn srgb_round_trip() {
        for i in 0..=255 {
            let e = i as f32 / 255.0;
            assert!((linear_to_srgb(srgb_to_linear(e)) - e).abs() < 1e-5);
        }
        assert!((linear_to_srgb(2.0) - 1.0).abs() < 1e-6);
        assert_eq!(linear_to_srgb(-1.0), 0.0);
    }

    #[test]
    fn concatenation() {
        let a = Image::from_pixels(2, 1, vec![Vec3::X, Vec3::Y]).unwrap();
        let b = Image::from_pixels(2, 1, vec![Vec3::Z, Vec3::ONE]).unwrap();
        let v = a.vconcat(&b).unwrap();
        assert_eq!((v.width(), v.height()), (2, 2));
        assert_eq!(v.get(0, 1), Vec3::Z);
        let h = a.hconcat(&b).unwrap();
        assert_eq!((h.width(), h.height()), (4, 1));
        assert_eq!(h.get(3, 0), Vec3::ONE);
        assert!(v.hconcat(&a).is_err() && h.vconcat(&a).is_err());
    }

    #[test]
    fn rejects_bad_sizes() {
        assert!(Image::new(0, 5).is_err());
        assert!(Image::new(MAX_IMAGE_SIDE + 1, 5).is_err());
        assert!(Image::from_pixels(2, 2, vec![Vec3::ZERO; 3]).is_err());
    }
}
