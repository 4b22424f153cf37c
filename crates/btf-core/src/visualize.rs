//! What the viewer shows besides the shaded BTF: the positional feature plane as its first three
//! principal components in RGB (the paper's Fig. 2), flat slices of a model and of its measured
//! reference, and an error heat map between them with PSNR and DSSIM.
//!
//! Everything here is CPU code on plain [`Image`]s and [`FeaturePlane`]s so that the viewer
//! (`btf view`) only wires it to widgets, and so that it is tested without a GPU.
//!
//! Display convention: the images of [`pca_rgb`] and [`heat_map`] hold *linear* values chosen so
//! that the documented sRGB tonemap at exposure 1 ([`crate::image::Tonemap`]) displays the
//! intended encoded value: a normalised principal component of 0.5 is shown as 8-bit 128, and
//! the heat map's stops are given in sRGB. They are pictures, not radiometric data.
//!
//! Rejected: normalising each principal component by the visible window's own range (the view
//! would re-colour itself whenever the window moves or the method changes); the example's range
//! is fixed, so colours mean the same feature values in every view, and synthesized features
//! outside that range clip, which is itself worth seeing.

use glam::Vec3;

use crate::direction::Direction;
use crate::error::{Error, Result};
use crate::image::{Image, Tonemap, srgb_to_linear};
use crate::model::plane::FeaturePlane;
use crate::model::{BtfModel, Query};
use crate::position::PlanePoint;
use crate::samples::SampleSource;
use crate::synth::decorrelate::Decorrelation;

/// The heat map's colour stops, sRGB-encoded, from no error (black) to the full scale (pale
/// yellow), through blue, purple, red and orange: luminance rises monotonically, so the map
/// reads in grey too.
pub const HEAT_STOPS: [[f32; 3]; 6] = [
    [0.0, 0.0, 0.0],
    [0.10, 0.05, 0.45],
    [0.55, 0.10, 0.55],
    [0.90, 0.20, 0.20],
    [1.00, 0.60, 0.05],
    [1.00, 1.00, 0.70],
];

/// The heat map colour of `t` in [0, 1] (clamped; NaN is treated as the full scale, so a
/// non-finite error never hides as black), sRGB-encoded.
pub fn heat_color(t: f32) -> Vec3 {
    let t = if t.is_nan() { 1.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (HEAT_STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(HEAT_STOPS.len() - 2);
    let f = x - i as f32;
    Vec3::from(HEAT_STOPS[i]).lerp(Vec3::from(HEAT_STOPS[i + 1]), f)
}

/// The per-pixel error of `test` against `reference` (mean absolute difference over R, G, B)
/// as a heat map whose top colour is reached at `full_scale` (same units as the images).
/// Errors when the sizes differ or `full_scale` is not a positive finite number.
pub fn heat_map(reference: &Image, test: &Image, full_scale: f32) -> Result<Image> {
    if (reference.width(), reference.height()) != (test.width(), test.height()) {
        return Err(Error::ShapeMismatch(format!(
            "heat map of a {}x{} image against a {}x{} one",
            test.width(),
            test.height(),
            reference.width(),
            reference.height()
        )));
    }
    if !(full_scale.is_finite() && full_scale > 0.0) {
        return Err(Error::InvalidArgument(format!("heat map full scale {full_scale} must be positive")));
    }
    let pixels = reference
        .pixels()
        .iter()
        .zip(test.pixels())
        .map(|(r, t)| {
            let e = (*r - *t).abs().element_sum() / 3.0;
            heat_color(e / full_scale).to_array().map(srgb_to_linear).into()
        })
        .collect();
    Image::from_pixels(reference.width(), reference.height(), pixels)
}

/// The first three principal components of `plane`'s texels, in `basis`'s PCA (of the example
/// the plane was synthesized from, or of the plane itself), each mapped to [0, 1] by the range
/// of the basis' example on that axis (clamped) and shown as R, G, B. Axes the example does not
/// vary along show 0.5; a plane with fewer than three channels leaves the missing colours at 0.
/// Errors when the channel counts differ.
pub fn pca_rgb(basis: &Decorrelation, plane: &FeaturePlane) -> Result<Image> {
    let c = basis.channels();
    if plane.channels() != c {
        return Err(Error::ShapeMismatch(format!(
            "a {}-channel plane in the PCA basis of a {c}-channel example",
            plane.channels()
        )));
    }
    let shown = c.min(3);
    let mut y = vec![0.0f32; c];
    let pixels = plane
        .data()
        .chunks_exact(c)
        .map(|texel| {
            basis.project(texel, &mut y);
            let mut rgb = [0.0f32; 3];
            for k in 0..shown {
                let (lo, hi) = (basis.axis_min()[k], basis.axis_max()[k]);
                let t = if hi > lo { ((y[k] - lo) / (hi - lo)).clamp(0.0, 1.0) } else { 0.5 };
                rgb[k] = srgb_to_linear(t);
            }
            Vec3::from(rgb)
        })
        .collect();
    Image::from_pixels(plane.width(), plane.height(), pixels)
}

/// [`pca_rgb`] of a plane in its own basis (the paper's Fig. 2 of a learned f_U).
pub fn plane_pca_image(plane: &FeaturePlane) -> Result<Image> {
    pca_rgb(&Decorrelation::new(plane), plane)
}

use crate::model::plane::texel_centre;

/// One (view, light) slice of measured data at every texel centre, directions interpolated
/// between the measured ones ([`crate::lookup::reference`]; exact at measured directions).
pub fn reference_slice<S: SampleSource + ?Sized>(src: &S, view: Direction, light: Direction) -> Result<Image> {
    let (w, h) = (src.width(), src.height());
    let mut img = Image::new(w, h)?;
    for y in 0..h {
        for x in 0..w {
            img.set(x, y, crate::lookup::reference(src, texel_centre(x, y, w, h), view, light));
        }
    }
    Ok(img)
}

/// The model's answer at the same texel centres of a `width` x `height` example (point
/// queries, the positional plane tiled): what [`reference_slice`] is compared with.
pub fn model_slice(model: &dyn BtfModel, width: u32, height: u32, view: Direction, light: Direction) -> Result<Image> {
    let mut queries = Vec::new();
    for y in 0..height {
        for x in 0..width {
            queries.push(Query::new(PlanePoint::from_uv(texel_centre(x, y, width, height)), view, light));
        }
    }
    let mut out = vec![Vec3::ZERO; queries.len()];
    model.eval_batch(&queries, &mut out);
    Image::from_pixels(width, height, out)
}

/// The full scale of [`Comparison::heat`] as a fraction of the reference's mean value: a mean
/// absolute RGB error of 20% of what the slice averages shows the top colour. Relative, because
/// measured materials range from near black to white (an absolute scale would leave a dark
/// leather's map black).
pub const COMPARISON_HEAT_FRACTION: f32 = 0.2;

/// The smallest full scale of [`Comparison::heat`] (a black reference would otherwise give 0).
pub const COMPARISON_HEAT_MIN: f32 = 1e-4;

/// Model against reference on one (view, light) slice.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// The measured reference.
    pub reference: Image,
    /// The model's slice.
    pub model: Image,
    /// The error heat map.
    pub heat: Image,
    /// Its full scale: [`COMPARISON_HEAT_FRACTION`] of the reference's mean (at least
    /// [`COMPARISON_HEAT_MIN`]).
    pub heat_scale: f32,
    /// PSNR in dB, peak 1 (+inf when identical).
    pub psnr: f64,
    /// DSSIM (0 identical); None when the example is smaller than SSIM's 11-pixel window.
    pub dssim: Option<f64>,
}

/// Compares `model` with its measured reference `src` on the slice (view, light).
pub fn compare<S: SampleSource + ?Sized>(
    model: &dyn BtfModel,
    src: &S,
    view: Direction,
    light: Direction,
) -> Result<Comparison> {
    let reference = reference_slice(src, view, light)?;
    let predicted = model_slice(model, src.width(), src.height(), view, light)?;
    let psnr = crate::metrics::psnr(&reference, &predicted, 1.0)?;
    let dssim = crate::metrics::dssim(&reference, &predicted, 1.0).ok();
    let heat_scale = (COMPARISON_HEAT_FRACTION * reference.mean().element_sum() / 3.0).max(COMPARISON_HEAT_MIN);
    let heat = heat_map(&reference, &predicted, heat_scale)?;
    Ok(Comparison { reference, model: predicted, heat, heat_scale, psnr, dssim })
}

/// 8-bit sRGBA bytes (alpha 255) of an image through `tonemap`, for textures of a UI.
pub fn to_rgba8(image: &Image, tonemap: Tonemap) -> Vec<u8> {
    image.to_srgb8(tonemap).chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::{linear_to_srgb, luminance};
    use crate::samples::{BtfMeta, BtfSamples, Precision};
    use crate::{DirectionSet, rng::Rng};

    /// What a normalised component may differ from its exact value after the sRGB round trip
    /// (f32 powf both ways on values in [0, 1]).
    const SRGB_ROUND_TRIP: f32 = 1e-5;

    /// Batch vs single-query evaluation of the same model: f32 sums in another order.
    const BATCH_VS_ONE: f32 = 1e-5;

    #[test]
    fn heat_colors_rise_in_luminance_and_hit_both_ends() {
        assert_eq!(heat_color(0.0), Vec3::ZERO);
        assert_eq!(heat_color(-3.0), Vec3::ZERO);
        assert_eq!(heat_color(1.0), Vec3::from(HEAT_STOPS[5]));
        assert_eq!(heat_color(7.0), Vec3::from(HEAT_STOPS[5]));
        assert_eq!(heat_color(f32::NAN), Vec3::from(HEAT_STOPS[5]), "NaN must not look like no error");
        let mut last = -1.0;
        for i in 0..=100 {
            let l = luminance(heat_color(i as f32 / 100.0));
            assert!(l > last, "luminance must rise: {l} after {last} at {i}%");
            last = l;
        }
    }

    #[test]
    fn heat_map_is_black_where_equal_and_saturates_beyond_the_scale() {
        let a = Image::from_pixels(3, 1, vec![Vec3::splat(0.5), Vec3::splat(0.5), Vec3::splat(0.5)]).unwrap();
        let b = Image::from_pixels(3, 1, vec![Vec3::splat(0.5), Vec3::new(0.5, 0.5, 0.65), Vec3::splat(2.0)]).unwrap();
        let h = heat_map(&a, &b, 0.1).unwrap();
        assert_eq!(h.get(0, 0), Vec3::ZERO);
        // Mean absolute error 0.05 = half the scale.
        let mid = h.get(1, 0).to_array().map(linear_to_srgb);
        let want = heat_color(0.5);
        for (m, w) in mid.iter().zip(want.to_array()) {
            assert!((m - w).abs() < SRGB_ROUND_TRIP, "half-scale colour {mid:?}, expected {want}");
        }
        let top = h.get(2, 0).to_array().map(linear_to_srgb);
        assert!((top[2] - HEAT_STOPS[5][2]).abs() < SRGB_ROUND_TRIP, "{top:?}");
        assert!(heat_map(&a, &Image::new(2, 1).unwrap(), 0.1).is_err());
        assert!(heat_map(&a, &b, 0.0).is_err() && heat_map(&a, &b, f32::NAN).is_err());
    }

    #[test]
    fn pca_colours_follow_the_principal_axes_and_span_the_range() {
        // 3 channels that vary along one direction (rank 1) plus a smaller second one.
        let mut r = Rng::new(5);
        let (w, h) = (20u32, 10u32);
        let mut data = Vec::new();
        let mut along = Vec::new();
        for _ in 0..w * h {
            let (a, b) = (r.normal(), r.normal());
            along.push(a);
            data.extend([1.0 + 2.0 * a + 0.1 * b, -1.0 + 2.0 * a - 0.1 * b, 3.0 + 2.0 * a]);
        }
        let plane = FeaturePlane::from_data(w, h, 3, data).unwrap();
        let img = plane_pca_image(&plane).unwrap();
        let red: Vec<f32> = img.pixels().iter().map(|p| linear_to_srgb(p.x)).collect();
        // Red is PC1 (sign: components sum to >= 0, so it rises with `a`), min -> 0, max -> 1.
        let (imin, imax) = (
            (0..along.len()).min_by(|&i, &j| along[i].total_cmp(&along[j])).unwrap(),
            (0..along.len()).max_by(|&i, &j| along[i].total_cmp(&along[j])).unwrap(),
        );
        assert!(red[imin] < SRGB_ROUND_TRIP, "darkest red {}", red[imin]);
        assert!(red[imax] > 1.0 - SRGB_ROUND_TRIP, "brightest red {}", red[imax]);
        assert!(red.iter().all(|&v| (0.0..=1.0).contains(&v)));
        // PC3 is (numerically) constant: the data has rank 2, so blue is flat near its middle
        // or spans noise only; PC2 (green) varies.
        let green: Vec<f32> = img.pixels().iter().map(|p| linear_to_srgb(p.y)).collect();
        let spread =
            |v: &[f32]| v.iter().cloned().fold(f32::MIN, f32::max) - v.iter().cloned().fold(f32::MAX, f32::min);
        assert!(spread(&green) > 0.9, "PC2 should span its range, spread {}", spread(&green));
    }

    #[test]
    fn pca_of_few_channels_and_constant_planes() {
        let one = FeaturePlane::from_data(4, 1, 1, vec![0.0, 1.0, 2.0, 3.0]).unwrap();
        let img = plane_pca_image(&one).unwrap();
        assert!(img.pixels().iter().all(|p| p.y == 0.0 && p.z == 0.0), "missing components stay black");
        assert!(linear_to_srgb(img.get(3, 0).x) > 1.0 - SRGB_ROUND_TRIP);
        let flat = FeaturePlane::from_data(2, 2, 3, vec![0.25; 12]).unwrap();
        let img = plane_pca_image(&flat).unwrap();
        for p in img.pixels() {
            for c in p.to_array() {
                assert!((linear_to_srgb(c) - 0.5).abs() < SRGB_ROUND_TRIP, "constant axes show 0.5, got {p}");
            }
        }
        let basis = Decorrelation::new(&flat);
        assert!(pca_rgb(&basis, &one).is_err(), "channel counts must match");
    }

    fn small_btf() -> BtfSamples {
        let d = DirectionSet::ubo2003();
        let mut b = BtfSamples::zeros(d.clone(), d.clone(), 12, 12, Precision::F32, BtfMeta::new("t")).unwrap();
        for v in 0..d.len() {
            for l in 0..d.len() {
                for y in 0..12 {
                    for x in 0..12 {
                        b.set(v, l, x, y, Vec3::new(x as f32 / 12.0, y as f32 / 12.0, (v + l) as f32 / 200.0));
                    }
                }
            }
        }
        b
    }

    #[test]
    fn reference_slice_is_exact_at_measured_directions() {
        let b = small_btf();
        let dirs = DirectionSet::ubo2003();
        let (vi, li) = (3usize, 40usize);
        let img = reference_slice(&b, dirs.directions()[vi], dirs.directions()[li]).unwrap();
        assert_eq!((img.width(), img.height()), (12, 12));
        for (x, y) in [(0u32, 0u32), (5, 7), (11, 11)] {
            assert_eq!(img.get(x, y), b.sample(vi, li, x, y), "texel ({x}, {y})");
        }
    }

    #[test]
    fn comparison_of_a_model_with_its_reference() {
        use crate::model::neural::{NeuralConfig, NeuralModel};
        let b = small_btf();
        let dirs = DirectionSet::ubo2003();
        let (view, light) = (dirs.directions()[0], dirs.directions()[10]);
        let model = NeuralModel::new(NeuralConfig::triple_plane(), 12, 12, Vec3::splat(0.3), 2).unwrap();
        let c = compare(&model, &b, view, light).unwrap();
        // The model slice is the model at the texel centres (the batch's blocked kernels sum in
        // another order than eval_one).
        let q = Query::new(PlanePoint::from_uv(glam::Vec2::new(5.5 / 12.0, 2.5 / 12.0)), view, light);
        let (got, want) = (c.model.get(5, 2), model.eval_one(&q));
        assert!((got - want).abs().max_element() < BATCH_VS_ONE, "texel (5, 2): {got} vs eval_one {want}");
        assert!(c.psnr.is_finite(), "an untrained model differs from the ramp");
        assert!(c.dssim.is_some_and(|d| d > 0.0));
        assert!(c.heat.pixels().iter().any(|p| p.length() > 0.0));
        // The reference against itself: infinite PSNR, zero DSSIM, a black map.
        let want_scale = COMPARISON_HEAT_FRACTION * c.reference.mean().element_sum() / 3.0;
        assert!((c.heat_scale - want_scale).abs() <= 1e-6 * want_scale, "{} vs {want_scale}", c.heat_scale);
        let same = heat_map(&c.reference, &c.reference, c.heat_scale).unwrap();
        assert!(same.pixels().iter().all(|p| *p == Vec3::ZERO));
        assert_eq!(crate::metrics::psnr(&c.reference, &c.reference, 1.0).unwrap(), f64::INFINITY);
    }

    #[test]
    fn rgba_bytes_carry_opaque_alpha() {
        let img = Image::from_pixels(2, 1, vec![Vec3::ZERO, Vec3::ONE]).unwrap();
        assert_eq!(to_rgba8(&img, Tonemap::default()), vec![0, 0, 0, 255, 255, 255, 255, 255]);
    }
}
