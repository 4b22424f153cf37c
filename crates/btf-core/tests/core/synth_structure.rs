//! The structured material: running-bond bricks from the generator. Blending-based synthesis is
//! known to lose such structure (the paper's own figures show it); this test measures how
//! much each method loses and documents the failure instead of hiding it.
//!
//! Structure is measured as the normalised autocorrelation at the bricks' layout period (one
//! brick along x, two courses along y): near the example's own value when bricks stay bricks,
//! near 0 when mortar lines no longer line up. Retention = output / example.

use crate::synth_common::*;
use btf_core::generate::Material;
use btf_core::position::PlanePoint;
use btf_core::synth::{SynthMethod, stats};
use glam::{DVec2, IVec2};

/// Tiling keeps the layout (its only loss is the border's discontinuity: 96 texels are not a
/// multiple of the 20-texel course period). Measured 0.92.
const TILING_RETENTION_MIN: f64 = 0.75;
/// Quilting copies whole blocks and cuts where they agree: it keeps more structure than the
/// dynamic blending methods (measured 0.74, 2.6 x histogram blending's; the paper's Fig. 7 shows
/// the same ranking).
const QUILT_OVER_HISTOGRAM_MIN: f64 = 1.2;
/// The documented failure: histogram blending and hex-tiling keep at most this fraction of the
/// example's structure (measured: histogram 0.28, hex 0.18, linear 0.37). If a change makes them keep more, update the docs and
/// this bound: the failure would be fixed.
const BLENDING_RETENTION_MAX: f64 = 0.7;
/// Histogram blending still preserves the histogram of the structured material (W1 in example
/// std, bilinear fetches at the texel rate; measured 0.20, against linear blending's 0.32):
/// structure is lost, values much less so.
const HISTOGRAM_W1_MAX_STD: f64 = 0.25;

#[test]
fn bricks_lose_their_structure_under_blending() {
    let dir = out_dir("structure");
    let src = procedural(Material::Bricks, 96, false, 1);
    let period = src.layout_period().expect("bricks have a layout");
    let (px, py) = (period.x.round() as i32, period.y.round() as i32);
    let example = feature_stack(&src);
    save_preview(&example, &dir.join("example.png"));
    let ex_x = stats::autocorrelation(&example, IVec2::new(px, 0));
    let ex_y = stats::autocorrelation(&example, IVec2::new(0, py));
    println!("bricks {}x{}, layout period {px} x {py} texels", example.width(), example.height());
    println!("example's own autocorrelation at the period: x {ex_x:.3}, y {ex_y:.3}");
    println!("  method      rho_x    rho_y    retention (mean of x, y)   W1/std");
    let mut retention = std::collections::HashMap::new();
    for m in SynthMethod::ALL {
        let out = render_texel_rate(&synth(&example, m, 2), PlanePoint::from_f64(DVec2::new(2.0, 5.0)), 3);
        save_preview(&out, &dir.join(format!("{m}.png")));
        let (rx, ry) =
            (stats::autocorrelation(&out, IVec2::new(px, 0)), stats::autocorrelation(&out, IVec2::new(0, py)));
        let r = 0.5 * (rx / ex_x + ry / ex_y);
        let w1 = w1_in_std(&out, &example);
        println!("  {:<10} {rx:7.3}  {ry:7.3}  {r:7.3}                    {w1:7.4}", m.name());
        retention.insert(m, r);
        if m == SynthMethod::Histogram {
            assert!(w1 < HISTOGRAM_W1_MAX_STD, "histogram W1 on bricks {w1}");
        }
    }
    let r = |m| retention[&m];
    println!(
        "structure lost: histogram {:.0}%, hex {:.0}%, linear {:.0}%, quilt {:.0}%, tiling {:.0}%",
        100.0 * (1.0 - r(SynthMethod::Histogram)),
        100.0 * (1.0 - r(SynthMethod::Hex)),
        100.0 * (1.0 - r(SynthMethod::Linear)),
        100.0 * (1.0 - r(SynthMethod::Quilt)),
        100.0 * (1.0 - r(SynthMethod::Tiling))
    );
    assert!(r(SynthMethod::Tiling) > TILING_RETENTION_MIN, "tiling retention {}", r(SynthMethod::Tiling));
    for m in [SynthMethod::Histogram, SynthMethod::Hex] {
        assert!(r(m) < BLENDING_RETENTION_MAX, "{m} keeps {} of the structure: the documented failure changed", r(m));
    }
    assert!(
        r(SynthMethod::Quilt) > QUILT_OVER_HISTOGRAM_MIN * r(SynthMethod::Histogram),
        "quilt {} vs histogram {}",
        r(SynthMethod::Quilt),
        r(SynthMethod::Histogram)
    );
}
