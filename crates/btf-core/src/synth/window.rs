//! Flat, orthographic windows of the infinite plane: what `btf synth`, `btf texture`, the
//! demo's synthesis sheet and the chart's synthesis points render (one view and one light for
//! every pixel; meshes go through `render`).

use glam::{Vec2, Vec3};

use super::Synthesizer;
use crate::direction::Direction;
use crate::error::{Error, Result};
use crate::image::{Image, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE};
use crate::model::Query;
use crate::model::neural::NeuralModel;
use crate::model::plane::FeaturePlane;
use crate::position::PlanePoint;

/// A flat, axis-aligned window of the infinite plane, sampled at pixel centres: pixel (x, y)
/// (rows top to bottom) is at `at + ((x + 0.5), (y + 0.5)) * uv_scale / width` example widths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// The top-left corner, example widths.
    pub at: PlanePoint,
    /// How many example widths the window's width spans (pixels are square).
    pub uv_scale: f32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl Window {
    /// A validated window: finite uv_scale in (0, 1e9], sides 1..=[`MAX_IMAGE_SIDE`], at most
    /// [`MAX_IMAGE_PIXELS`] pixels.
    pub fn new(at: PlanePoint, uv_scale: f32, width: u32, height: u32) -> Result<Self> {
        if !(uv_scale.is_finite() && uv_scale > 0.0 && uv_scale <= 1e9) {
            return Err(Error::InvalidArgument(format!("uv scale {uv_scale} outside (0, 1e9]")));
        }
        if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
            return Err(Error::InvalidSize(format!("window {width}x{height}: each side must be 1..={MAX_IMAGE_SIDE}")));
        }
        if width as u64 * height as u64 > MAX_IMAGE_PIXELS {
            return Err(Error::InvalidSize(format!(
                "window {width}x{height} has {} pixels, more than the {MAX_IMAGE_PIXELS} an image may have",
                width as u64 * height as u64
            )));
        }
        Ok(Self { at, uv_scale, width, height })
    }

    /// The pixel size (the footprint of each query), example widths.
    pub fn pixel_size(&self) -> f32 {
        self.uv_scale / self.width as f32
    }

    /// The position of pixel (x, y)'s centre.
    #[inline]
    pub fn position(&self, x: u32, y: u32) -> PlanePoint {
        let px = self.pixel_size();
        self.at.offset(Vec2::new((x as f32 + 0.5) * px, (y as f32 + 0.5) * px))
    }

    /// The query of every pixel, rows top to bottom, under one view and light, with the pixel
    /// as footprint.
    pub fn queries(&self, view: Direction, light: Direction) -> Vec<Query> {
        self.queries_of_rows(0, self.height, view, light)
    }

    /// The queries of rows `y0..y1`.
    fn queries_of_rows(&self, y0: u32, y1: u32, view: Direction, light: Direction) -> Vec<Query> {
        let footprint = self.pixel_size();
        (y0..y1)
            .flat_map(|y| (0..self.width).map(move |x| (x, y)))
            .map(|(x, y)| Query { pos: self.position(x, y), view, light, footprint })
            .collect()
    }
}

/// Renders `window` of `model`'s BTF with f_U from `synth`, under one view and light
/// (orthographic), in chunks of about a million queries so memory does not grow with the
/// image.
pub fn render_window(
    model: &NeuralModel,
    synth: &Synthesizer,
    window: &Window,
    view: Direction,
    light: Direction,
) -> Result<Image> {
    let w = window.width as usize;
    let mut pixels = Vec::new();
    pixels.try_reserve_exact(w * window.height as usize).map_err(|_| {
        Error::InvalidSize(format!("a {}x{} image: the allocation failed", window.width, window.height))
    })?;
    pixels.resize(w * window.height as usize, Vec3::ZERO);
    let rows = ((1usize << 20) / w).max(1);
    for (chunk, out) in pixels.chunks_mut(rows * w).enumerate() {
        let y0 = (chunk * rows) as u32;
        let queries = window.queries_of_rows(y0, y0 + (out.len() / w) as u32, view, light);
        model.eval_batch_with(synth, &queries, out);
    }
    Image::from_pixels(window.width, window.height, pixels)
}

/// An RGB image as a 3-channel plane (linear values, rows top to bottom).
pub fn plane_from_image(image: &Image) -> Result<FeaturePlane> {
    let data = image.pixels().iter().flat_map(|p| p.to_array()).collect();
    FeaturePlane::from_data(image.width(), image.height(), 3, data)
}

/// A plane as an image: 3 channels as RGB, 1 channel as grey. Errors on other channel counts.
pub fn image_from_plane(plane: &FeaturePlane) -> Result<Image> {
    let px: Vec<Vec3> = match plane.channels() {
        3 => plane.data().chunks_exact(3).map(|t| Vec3::new(t[0], t[1], t[2])).collect(),
        1 => plane.data().iter().map(|&v| Vec3::splat(v)).collect(),
        c => return Err(Error::ShapeMismatch(format!("a {c}-channel plane is not an image (1 or 3 channels)"))),
    };
    Image::from_pixels(plane.width(), plane.height(), px)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::neural::NeuralConfig;
    use crate::synth::{SynthMethod, SynthOptions};

    #[test]
    fn render_window_matches_per_pixel_queries_across_chunks() {
        let m = NeuralModel::new(NeuralConfig::triple_plane(), 8, 8, Vec3::splat(0.3), 2).unwrap();
        let s = Synthesizer::new(m.plane_u().clone(), SynthOptions::new(SynthMethod::Tiling)).unwrap();
        // 1100 pixels wide: one chunk holds 953 rows, so 1,000 rows take two chunks.
        let win = Window::new(PlanePoint::ORIGIN, 3.0, 1100, 1000).unwrap();
        let (v, l) =
            (Direction::from_spherical_deg(10.0, 0.0).unwrap(), Direction::from_spherical_deg(40.0, 0.0).unwrap());
        let img = render_window(&m, &s, &win, v, l).unwrap();
        for (x, y) in [(0, 0), (1099, 952), (5, 953), (1099, 999)] {
            let mut one = [Vec3::ZERO];
            let q = Query { pos: win.position(x, y), view: v, light: l, footprint: win.pixel_size() };
            m.eval_batch_with(&s, &[q], &mut one);
            assert_eq!(img.get(x, y), one[0], "pixel ({x}, {y})");
        }
    }

    #[test]
    fn windows_say_which_limit_they_break() {
        assert!(Window::new(PlanePoint::ORIGIN, 0.0, 4, 4).is_err());
        let e = Window::new(PlanePoint::ORIGIN, 1.0, 16384, 16384).unwrap_err().to_string();
        assert!(e.contains("pixels"), "{e}");
        let e = Window::new(PlanePoint::ORIGIN, 1.0, 0, 4).unwrap_err().to_string();
        assert!(e.contains("each side"), "{e}");
    }
}
