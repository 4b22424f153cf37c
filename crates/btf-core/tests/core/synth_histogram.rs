//! Histogram preservation: per-channel Wasserstein-1 distance between a large synthesized window
//! and the example, for every method, on a 7-channel feature stack and on an RGB texture (both
//! non-tileable); and the mean and contrast of minified output (the prefiltered LUT rows).
//!
//! Two fetch filters are measured. With nearest fetches every patch reads exact example texels,
//! so the distance measures the method alone. With bilinear fetches at arbitrary sub-texel
//! positions, *any* method, plain tiling included, narrows the histogram of noisy data (a
//! bilinear mix of independent texels has as little as 1/4 of their variance); that row is
//! reported next to tiling resampled the same way, which is the fair reference there.
//!
//! Per-channel distances miss errors of the joint distribution: histogram blending transforms
//! each PCA channel on its own, and PCA makes channels uncorrelated, not independent, so the
//! blend can produce combinations the example never has (on the stone: a few reddish dark
//! speckles from grey and black ones, visible in `rgb-histogram-*.png`). The "sliced" column (W1
//! over random directions of standardised channel space) measures the joint distribution; it
//! is reported, not bounded (measured 0.036 and 0.058, small: the odd colours are rare).

use crate::synth_common::*;
use btf_core::generate::Material;
use btf_core::model::plane::FeaturePlane;
use btf_core::position::PlanePoint;
use btf_core::synth::{Filter, SynthMethod, SynthOptions, Synthesizer, Window, stats};
use glam::DVec2;

/// Histogram blending's W1 to the example with nearest fetches, in example standard deviations
/// (mean over channels). Bounded by the LUT's resolution (512 entries: ~0.005), the dependence
/// left between PCA channels (the feature stack's normal x/y are uncorrelated but dependent), and
/// the sampling noise of 9 examples' worth of random patches (0.02-0.03 between windows).
/// Measured 0.032 (features) and 0.069 (RGB).
const HISTOGRAM_W1_MAX_STD: f64 = 0.1;
/// Linear blending must be this many times further from the example than histogram blending
/// (nearest fetches; its variance drops to sum w_i^2, 1/3 in triangle centres). Measured 7.7
/// (features) and 4.1 (RGB).
const LINEAR_OVER_HISTOGRAM_MIN: f64 = 3.0;
/// With bilinear fetches, histogram blending may be at most this much further from the example
/// than plain tiling resampled the same way (measured 0.88 on both: it does not add to the
/// resampling loss).
const BILINEAR_HISTOGRAM_OVER_TILING_MAX: f64 = 1.3;
/// ... while linear blending is at least this much further than histogram blending (measured
/// 2.7 and 2.2).
const BILINEAR_LINEAR_OVER_HISTOGRAM_MIN: f64 = 1.5;
/// Histogram blending's standard deviation ratio (output / example, nearest) stays within this
/// of 1 (measured within 0.01).
const HISTOGRAM_STD_RATIO_TOL: f64 = 0.1;
/// Linear blending keeps at most this fraction of the example's standard deviation (measured
/// 0.74 on both).
const LINEAR_STD_RATIO_MAX: f64 = 0.85;

fn render(s: &Synthesizer, px: u32) -> FeaturePlane {
    s.render(&Window::new(PlanePoint::from_f64(DVec2::new(12.0, -40.0)), 3.0, px, px).unwrap()).unwrap()
}

#[test]
fn histogram_blending_preserves_the_histogram_and_linear_blending_does_not() {
    let dir = out_dir("histogram");
    let src = procedural(Material::Stone, 96, false, 3);
    for (name, example) in [("features", feature_stack(&src)), ("rgb", albedo_plane(&src))] {
        save_preview(&example, &dir.join(format!("{name}-example.png")));
        println!(
            "{name} ({} channels), 3x3 examples; W1 to the example in example std (mean over channels):",
            example.channels()
        );
        println!(
            "  method      nearest, texel rate   std ratio   sliced (joint)   bilinear, 283 px   W1 to resampled tiling"
        );
        let aligned = 3 * example.width();
        let resampled = aligned - 5;
        let tiled_bilinear = render(&synth(&example, SynthMethod::Tiling, 7), resampled);
        let mut near = std::collections::HashMap::new();
        let mut bil = std::collections::HashMap::new();
        let mut sr = std::collections::HashMap::new();
        for m in SynthMethod::ALL {
            let bilinear = synth(&example, m, 7);
            let outb = render(&bilinear, resampled);
            let out = render(&bilinear.with_filter(Filter::Nearest), aligned);
            save_preview(&out, &dir.join(format!("{name}-{m}-nearest.png")));
            save_preview(&outb, &dir.join(format!("{name}-{m}-bilinear.png")));
            let (d, r, db) = (w1_in_std(&out, &example), std_ratio(&out, &example), w1_in_std(&outb, &example));
            let joint = stats::sliced_wasserstein1(&out, &example, 16, 1);
            println!(
                "  {:<10}  {d:8.4}              {r:7.3}     {joint:8.4}         {db:8.4}           {:8.4}",
                m.name(),
                w1_in_std(&outb, &tiled_bilinear)
            );
            near.insert(m, d);
            bil.insert(m, db);
            sr.insert(m, r);
        }
        let (h, l) = (near[&SynthMethod::Histogram], near[&SynthMethod::Linear]);
        let (hb, lb, tb) = (bil[&SynthMethod::Histogram], bil[&SynthMethod::Linear], bil[&SynthMethod::Tiling]);
        println!(
            "  nearest: linear / histogram W1 = {:.2}; bilinear: histogram / tiling = {:.2}, linear / histogram = {:.2}",
            l / h,
            hb / tb,
            lb / hb
        );
        assert!(h < HISTOGRAM_W1_MAX_STD, "{name}: histogram W1 {h} >= {HISTOGRAM_W1_MAX_STD} std");
        assert!(l / h > LINEAR_OVER_HISTOGRAM_MIN, "{name}: linear W1 {l} only {} x histogram's {h}", l / h);
        assert!(hb / tb < BILINEAR_HISTOGRAM_OVER_TILING_MAX, "{name}: bilinear histogram W1 {hb} vs tiling {tb}");
        assert!(lb / hb > BILINEAR_LINEAR_OVER_HISTOGRAM_MIN, "{name}: bilinear linear W1 {lb} vs histogram {hb}");
        let hs = sr[&SynthMethod::Histogram];
        assert!((hs - 1.0).abs() < HISTOGRAM_STD_RATIO_TOL, "{name}: histogram std ratio {hs}");
        let ls = sr[&SynthMethod::Linear];
        assert!(ls < LINEAR_STD_RATIO_MAX, "{name}: linear std ratio {ls}");
    }
}

/// Under minification the mean of histogram blending's output stays the example's mean
/// (prefiltered LUT rows), to this fraction of the example's standard deviation (measured at
/// most 0.011 std, at every level including the 1 x 1 one). Without the prefiltered rows it
/// would go to T^-1(mu), the median; the unit test in `histogram.rs` checks that on skewed data
/// (this example's median is only ~0.03 std from its mean).
const MINIFIED_MEAN_TOL_STD: f64 = 0.1;
/// ... and, with nearest fetches (no bilinear loss at the coarse level), its standard deviation
/// is that of the example filtered at the footprint (the std of the pyramid level's texels:
/// window means) within this factor. Bounded by the few windows a 96-texel example has at
/// coarse levels (144 at level 3, 36 at level 4) and by the smoothing of the LUT rows. Measured
/// 1.22 and 1.18 (1.73 at level 5, 9 windows: not bounded).
const MINIFIED_STD_FACTOR: f64 = 1.5;

#[test]
fn minified_histogram_blending_keeps_the_mean() {
    let dir = out_dir("histogram-minified");
    let src = procedural(Material::Stone, 96, false, 3);
    let example = feature_stack(&src);
    let ms = stats::channel_mean_std(&example);
    let pyramid = btf_core::synth::pyramid::Pyramid::new(example.clone()).unwrap();
    println!("uv scale  level  method      filter    |mean - example mean|/std   std / filtered example std");
    for uv_scale in [8.0f32, 16.0, 32.0, 128.0] {
        let win = Window::new(PlanePoint::from_f64(DVec2::new(3.5, 7.25)), uv_scale, 96, 96).unwrap();
        let lod = pyramid.lod(win.pixel_size() * 96.0);
        let level = &pyramid.levels()[lod.round() as usize];
        let filtered = stats::channel_mean_std(level);
        for m in [SynthMethod::Histogram, SynthMethod::Hex, SynthMethod::Linear, SynthMethod::Tiling] {
            for filter in [Filter::Linear, Filter::Nearest] {
                let mut o = SynthOptions::new(m);
                o.seed = 5;
                o.filter = filter;
                let out = Synthesizer::new(example.clone(), o).unwrap().render(&win).unwrap();
                save_preview(&out, &dir.join(format!("{m}-{}-x{uv_scale}.png", filter.name())));
                let oms = stats::channel_mean_std(&out);
                let c = oms.len() as f64;
                let mean_err = oms.iter().zip(&ms).map(|((a, _), (b, s))| (a - b).abs() / s).sum::<f64>() / c;
                let std_rel = oms.iter().zip(&filtered).map(|((_, a), (_, b))| a / b.max(1e-9)).sum::<f64>() / c;
                let std_txt = if level.width() > 1 { format!("{std_rel:8.3}") } else { "n/a (1x1 level)".into() };
                println!(
                    "{uv_scale:8}  {lod:5.2}  {:<10}  {:<8}  {mean_err:10.4}                  {std_txt}",
                    m.name(),
                    filter.name()
                );
                if m == SynthMethod::Histogram {
                    assert!(mean_err < MINIFIED_MEAN_TOL_STD, "x{uv_scale} {filter:?}: mean off by {mean_err} std");
                    if uv_scale <= 16.0 && filter == Filter::Nearest {
                        assert!(
                            std_rel < MINIFIED_STD_FACTOR && std_rel > 1.0 / MINIFIED_STD_FACTOR,
                            "x{uv_scale}: std {std_rel} x the filtered example's"
                        );
                    }
                }
            }
        }
    }
    // The median differs from the mean on this data (what the prefiltered rows correct).
    let mut skew = 0.0;
    for (ch, (mean, sd)) in ms.iter().enumerate() {
        let mut v = stats::channel(&example, ch);
        v.sort_by(f32::total_cmp);
        skew += (v[v.len() / 2] as f64 - mean).abs() / sd;
    }
    println!("mean |median - mean| over channels: {:.3} std", skew / example.channels() as f64);
}
