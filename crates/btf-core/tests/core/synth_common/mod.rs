//! Shared fixtures of the synthesis stability tests: seeded examples from the procedural
//! generator, rendering, statistics, and the output folder a person can look at.

#![allow(dead_code, reason = "each test binary uses a different subset")]

use std::path::PathBuf;

use btf_core::generate::{GeneratorOptions, Material, ProceduralBtf};
use btf_core::image::{Image, Tonemap};
use btf_core::model::plane::FeaturePlane;
use btf_core::position::PlanePoint;
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer, Window, image_from_plane, stats};
use btf_core::{Direction, DirectionSet, SampleSource};
use glam::Vec3;

/// The folder for this test's images (printed, emptied first).
pub(crate) fn out_dir(test: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/test-output/synth").join(test);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("creating the test output folder");
    println!("test output: {}", d.display());
    d
}

/// A procedural patch (non-tileable unless asked), seeded.
pub(crate) fn procedural(material: Material, size: u32, tileable: bool, seed: u64) -> ProceduralBtf {
    let dirs = DirectionSet::ubo2003();
    let options = GeneratorOptions { tileable, ..Default::default() };
    ProceduralBtf::with_options(material, size, dirs.clone(), dirs, seed, options).expect("procedural example")
}

/// A 7-channel stand-in for a learned positional plane: albedo RGB, height over relief, normal
/// x and y, and the BTF value (luminance) at view 0, light (60 deg, 0): correlated channels
/// with different, skewed distributions. Channels 0..3 preview as RGB.
pub(crate) fn feature_stack(src: &ProceduralBtf) -> FeaturePlane {
    let n = src.size();
    let albedo = src.albedo_map().unwrap();
    let height = src.height_map().unwrap();
    let normal = src.normal_map().unwrap();
    let dirs = src.lights().clone();
    let l = dirs.nearest(Direction::from_spherical_deg(60.0, 0.0).unwrap());
    let relief = src.relief().max(1e-6);
    let mut data = Vec::with_capacity((n * n * 7) as usize);
    for y in 0..n {
        for x in 0..n {
            let a = albedo.get(x, y);
            let v = src.sample(0, l, x, y);
            let nn = normal.get(x, y);
            data.extend([a.x, a.y, a.z, height.get(x, y).x / relief, nn.x, nn.y, v.dot(Vec3::splat(1.0 / 3.0))]);
        }
    }
    FeaturePlane::from_data(n, n, 7, data).unwrap()
}

/// An RGB albedo map as a 3-channel plane (the "plain texture" case).
pub(crate) fn albedo_plane(src: &ProceduralBtf) -> FeaturePlane {
    btf_core::synth::plane_from_image(&src.albedo_map().unwrap()).unwrap()
}

/// A synthesizer with default options but the given seed.
pub(crate) fn synth(example: &FeaturePlane, method: SynthMethod, seed: u32) -> Synthesizer {
    let mut o = SynthOptions::new(method);
    o.seed = seed;
    Synthesizer::new(example.clone(), o).expect("synthesizer")
}

/// `examples` x `examples` example widths from `at`, one pixel per example texel.
pub(crate) fn render_texel_rate(s: &Synthesizer, at: PlanePoint, examples: u32) -> FeaturePlane {
    let side = s.example().width() * examples;
    s.render(&Window::new(at, examples as f32, side, side).unwrap()).unwrap()
}

/// Channels 0..3 of a plane (1 channel: grey) as a PNG.
pub(crate) fn save_preview(plane: &FeaturePlane, path: &std::path::Path) {
    let img = if plane.channels() >= 3 && plane.channels() != 3 {
        let px = plane.data().chunks(plane.channels()).map(|t| Vec3::new(t[0], t[1], t[2])).collect();
        Image::from_pixels(plane.width(), plane.height(), px).unwrap()
    } else {
        image_from_plane(plane).unwrap()
    };
    img.save_png(path, Tonemap::default()).unwrap();
}

/// Mean over channels of the Wasserstein-1 distance to the example, in units of each channel's
/// standard deviation in the example.
pub(crate) fn w1_in_std(out: &FeaturePlane, example: &FeaturePlane) -> f64 {
    let w1 = stats::channel_wasserstein1(out, example);
    let ms = stats::channel_mean_std(example);
    w1.iter().zip(&ms).map(|(w, (_, s))| w / s.max(1e-12)).sum::<f64>() / w1.len() as f64
}

/// Mean over channels of output std / example std.
pub(crate) fn std_ratio(out: &FeaturePlane, example: &FeaturePlane) -> f64 {
    let a = stats::channel_mean_std(out);
    let b = stats::channel_mean_std(example);
    a.iter().zip(&b).map(|((_, sa), (_, sb))| sa / sb.max(1e-12)).sum::<f64>() / a.len() as f64
}
