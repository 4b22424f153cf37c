//! Repetition: the normalised autocorrelation of a large synthesized window at the example's
//! period. Plain tiling repeats exactly (near 1); the dynamic methods must not.

use crate::synth_common::*;
use btf_core::generate::Material;
use btf_core::position::PlanePoint;
use btf_core::synth::{SynthMethod, stats};
use glam::{DVec2, IVec2};

/// Tiling's autocorrelation at the example period: exactly periodic at the texel rate, so 1 up to
/// f64 rounding of the sums.
const TILING_MIN: f64 = 0.999;
/// Histogram blending and hex-tiling at the example period (max over x and y): random patches
/// at independent offsets; what remains is the example's own correlation at distances of a
/// patch or less reached by chance. Measured below 0.01 in magnitude (leather, seed 3).
const DYNAMIC_MAX: f64 = 0.25;

#[test]
fn tiling_repeats_and_the_dynamic_methods_do_not() {
    let dir = out_dir("repetition");
    let src = procedural(Material::Leather, 96, false, 2);
    let example = feature_stack(&src);
    let w = example.width() as i32;
    println!("normalised autocorrelation at the example period (3x3 examples, one pixel per texel):");
    println!("  method      (w, 0)    (0, w)    (w/2, 0) for scale");
    for m in SynthMethod::ALL {
        let out = render_texel_rate(&synth(&example, m, 3), PlanePoint::from_f64(DVec2::new(-7.0, 21.0)), 3);
        save_preview(&out, &dir.join(format!("{m}.png")));
        let (ax, ay) = (stats::autocorrelation(&out, IVec2::new(w, 0)), stats::autocorrelation(&out, IVec2::new(0, w)));
        let half = stats::autocorrelation(&out, IVec2::new(w / 2, 0));
        println!("  {:<10} {ax:8.4}  {ay:8.4}  {half:8.4}", m.name());
        match m {
            SynthMethod::Tiling => assert!(ax.min(ay) > TILING_MIN, "tiling autocorrelation {ax}, {ay}"),
            SynthMethod::Histogram | SynthMethod::Hex => {
                assert!(ax.max(ay) < DYNAMIC_MAX, "{m}: autocorrelation at the period {ax}, {ay} >= {DYNAMIC_MAX}")
            }
            _ => {}
        }
    }
}
