//! Seams: gradient energy across patch boundaries versus elsewhere, on a non-tileable example
//! (and a tileable control).
//!
//! Each neighbouring pixel pair of a synthesized window is classified from
//! `Synthesizer::patches`, the same computation as a fetch:
//! - *crossing*: a patch contributing to both pixels (weight > [`W_MIN`]) reads example texels
//!   more than [`JUMP_TEXELS`] apart, i.e. the patch wraps across the example's border (tiling,
//!   wrap placement) or, for quilting, the pair straddles a cut between two blocks;
//! - *switch*: the dominant patch differs between the two pixels (where one patch hands over to
//!   the next: the blending methods' patch boundaries);
//! - *interior*: neither.
//!
//! Per channel, the mean squared difference over crossing (or switch) pairs is divided by the
//! mean over interior pairs; the ratio reported is the mean over channels. It is 1 when the
//! boundary is invisible in the statistics and grows with a seam (per channel, so that smooth
//! channels, where a seam shows most, are not drowned by high-frequency ones), separately for
//! horizontal and vertical pairs (anisotropic data such as wood's stripes show a seam in one
//! direction only), and the larger of the two is reported.

use crate::synth_common::*;
use btf_core::generate::Material;
use btf_core::model::plane::FeaturePlane;
use btf_core::position::PlanePoint;
use btf_core::synth::{Placement, SynthMethod, SynthOptions, Synthesizer, Window};
use glam::DVec2;

/// A patch counts for a pixel when its blend weight exceeds this.
const W_MIN: f32 = 0.05;
/// Example-texel distance between neighbouring pixels' reads of one patch beyond which the pair
/// crosses a discontinuity (continuous reads move by 1 texel at the texel rate).
const JUMP_TEXELS: f32 = 2.5;
/// Tiling a non-tileable example: the border's energy ratio exceeds this (measured 4.1 on stone
/// and on wood).
const TILING_SEAM_MIN: f64 = 2.0;
/// Tiling a tileable example (the control): the border's ratio stays below this (measured 1.21,
/// the larger direction; the tileable generator's field matches across the border).
const TILEABLE_CONTROL_MAX: f64 = 1.5;
/// Histogram and linear blending with inside placement: energy where the dominant patch
/// switches, over the interior, stays below this (measured 0.76-1.0: transitions blend over the
/// whole triangle, they do not cut).
const SWITCH_MAX: f64 = 1.5;
/// Hex-tiling's transitions are narrow (w^7 weights): where two patches whose content does not
/// match meet, the switch is visible as a soft seam. Measured 1.36 on stone and 2.05 on wood's
/// stripes (a known trait of the method, documented rather than hidden); this bounds it from
/// getting worse.
const HEX_SWITCH_MAX: f64 = 3.0;
/// Wrap placement on a non-tileable example: the crossing pairs' ratio exceeds this (the border
/// shows through each patch that straddles it, weighted by its blend weight; measured: histogram
/// 1.96 on stone and 2.64 on wood, hex 3.2 and 5.6).
const WRAP_SEAM_MIN: f64 = 1.3;
/// Quilting: energy across its cuts over the interior stays below this (the minimum-error cut
/// puts cuts where blocks agree best, but on stripes they still show: measured 1.39 on stone,
/// 2.08 on wood, against tiling's border at 4.1).
const QUILT_CUT_MAX: f64 = 3.0;

/// Per-channel sums of squared differences and the pair count.
#[derive(Debug, Default)]
struct SeamStats {
    crossing: (Vec<f64>, u64),
    switch: (Vec<f64>, u64),
    interior: (Vec<f64>, u64),
}

impl SeamStats {
    fn ratio(e: &(Vec<f64>, u64), interior: &(Vec<f64>, u64)) -> f64 {
        if e.1 == 0 {
            return f64::NAN;
        }
        let c = e.0.len();
        (0..c).map(|ch| (e.0[ch] / e.1 as f64) / (interior.0[ch] / interior.1 as f64).max(1e-30)).sum::<f64>()
            / c as f64
    }
    fn crossing_ratio(&self) -> f64 {
        Self::ratio(&self.crossing, &self.interior)
    }
    fn switch_ratio(&self) -> f64 {
        Self::ratio(&self.switch, &self.interior)
    }
}

/// The statistics of horizontal (`vertical_pairs` false) or vertical neighbour pairs.
fn measure(
    s: &Synthesizer,
    example: &FeaturePlane,
    win: &Window,
    out: &FeaturePlane,
    vertical_pairs: bool,
) -> SeamStats {
    let w = example.width() as f32;
    let c = example.channels();
    let patches: Vec<_> = (0..win.height)
        .flat_map(|y| (0..win.width).map(move |x| (x, y)))
        .map(|(x, y)| s.patches(win.position(x, y), win.pixel_size()))
        .collect();
    let mut st = SeamStats { crossing: (vec![0.0; c], 0), switch: (vec![0.0; c], 0), interior: (vec![0.0; c], 0) };
    for y in 0..win.height {
        for x in 0..win.width {
            {
                let (qx, qy) = if vertical_pairs { (x, y + 1) } else { (x + 1, y) };
                if qx >= win.width || qy >= win.height {
                    continue;
                }
                let (a, b) = (&patches[(y * win.width + x) as usize], &patches[(qy * win.width + qx) as usize]);
                let mut crossing = false;
                for i in 0..a.count {
                    if a.weight[i] <= W_MIN {
                        continue;
                    }
                    let j = if a.count == 1 { Some(0) } else { (0..b.count).find(|&j| b.vertex[j] == a.vertex[i]) };
                    if let Some(j) = j
                        && ((b.uv[j] - a.uv[i]) * w).abs().max_element() > JUMP_TEXELS
                    {
                        crossing = true;
                    }
                }
                let dominant = |p: &btf_core::synth::Patches| {
                    let i = (0..p.count).max_by(|&i, &j| p.weight[i].total_cmp(&p.weight[j])).unwrap();
                    p.vertex[i]
                };
                let slot = if crossing {
                    &mut st.crossing
                } else if a.count > 1 && dominant(a) != dominant(b) {
                    &mut st.switch
                } else {
                    &mut st.interior
                };
                for (acc, (u, v)) in slot.0.iter_mut().zip(out.texel(x, y).iter().zip(out.texel(qx, qy))) {
                    *acc += ((u - v) as f64).powi(2);
                }
                slot.1 += 1;
            }
        }
    }
    st
}

#[test]
fn no_seams_with_inside_placement_on_a_non_tileable_example() {
    let dir = out_dir("seams");
    println!("energy ratios over interior pairs (3x3 examples of 7-channel features, one pixel per texel):");
    println!(
        "  example                 method      placement  crossing pairs  crossing ratio  switch pairs  switch ratio"
    );
    for (material, tileable) in [(Material::Stone, false), (Material::Wood, false), (Material::Stone, true)] {
        let src = procedural(material, 96, tileable, 4);
        let example = feature_stack(&src);
        let kind = format!("{}-{}", material.name(), if tileable { "tileable" } else { "non-tileable" });
        let win = Window::new(PlanePoint::from_f64(DVec2::new(5.37, -2.81)), 3.0, 288, 288).unwrap();
        for (m, placement) in [
            (SynthMethod::Tiling, Placement::Inside),
            (SynthMethod::Linear, Placement::Inside),
            (SynthMethod::Histogram, Placement::Inside),
            (SynthMethod::Hex, Placement::Inside),
            (SynthMethod::Histogram, Placement::Wrap),
            (SynthMethod::Hex, Placement::Wrap),
            (SynthMethod::Quilt, Placement::Inside),
        ] {
            let mut o = SynthOptions::new(m);
            o.seed = 9;
            o.placement = placement;
            let s = Synthesizer::new(example.clone(), o).unwrap();
            let out = s.render(&win).unwrap();
            let pname = if matches!(m, SynthMethod::Tiling | SynthMethod::Quilt) { "-" } else { placement.name() };
            save_preview(&out, &dir.join(format!("{kind}-{m}-{pname}.png")));
            // Anisotropic data (wood's stripes) show a seam in one direction only: the larger of
            // the two directions' figures is reported.
            let both = [false, true].map(|v| measure(&s, &example, &win, &out, v));
            let max =
                |f: &dyn Fn(&SeamStats) -> f64| both.iter().map(f).filter(|v| !v.is_nan()).fold(f64::NAN, f64::max);
            let (cr, sw) = (max(&|st| st.crossing_ratio()), max(&|st| st.switch_ratio()));
            let (ncross, nswitch) = (both[0].crossing.1 + both[1].crossing.1, both[0].switch.1 + both[1].switch.1);
            println!("  {kind:<22} {:<10}  {pname:<9}  {ncross:>14}  {cr:14.3}  {nswitch:>12}  {sw:12.3}", m.name());
            match (m, placement, tileable) {
                (SynthMethod::Tiling, _, false) => {
                    assert!(cr > TILING_SEAM_MIN, "tiling's border must show on a non-tileable example: {cr}")
                }
                (SynthMethod::Tiling, _, true) => assert!(cr < TILEABLE_CONTROL_MAX, "tileable control: {cr}"),
                (SynthMethod::Quilt, _, _) => assert!(cr < QUILT_CUT_MAX, "quilt cuts: {cr}"),
                (_, Placement::Inside, _) => {
                    assert_eq!(ncross, 0, "{m}: inside placement must never cross the border");
                    let bound = if m == SynthMethod::Hex { HEX_SWITCH_MAX } else { SWITCH_MAX };
                    assert!(sw < bound, "{m}: patch switches {sw} >= {bound}");
                }
                (SynthMethod::Histogram | SynthMethod::Hex, Placement::Wrap, false) => {
                    assert!(ncross > 0 && cr > WRAP_SEAM_MIN, "{m} wrap on a non-tileable example: {cr}")
                }
                _ => {}
            }
        }
    }
}

/// Periodic synthesis across the wrap (the seam a sphere shows at u = 0 = 1): the energy of the
/// pixel pairs that meet across the wrap, over the interior pairs, is within this relative
/// distance of the same figure on the continuous plane across 0 (the grid's phase there is the
/// wrap's; hex-tiling's narrow transitions make that phase's own figure 1.28 rather than 1).
const WRAP_VS_CONTINUOUS_MAX: f64 = 0.15;
/// Without the period the same surface shows a seam above this (content from x = P and x = 0 of
/// the aperiodic plane is unrelated: about twice the variance over the interior's neighbour
/// difference; measured 3.8-5.4).
const WRAP_APERIODIC_MIN: f64 = 2.0;

/// The surface a closed mesh shows where its uv wraps, one pixel per texel, `rows` example
/// widths tall from 0.25: `n` pixels ending at P, then `n` starting at 0 (along v when
/// `along_v`); with `period` 0 the continuous plane from -n to n pixels instead. Returns the
/// plane and the seam's column.
fn wrapped_surface(s: &Synthesizer, period: u32, n: u32, rows: u32, along_v: bool) -> (FeaturePlane, u32) {
    let texels = s.example().width();
    let c = s.example().channels();
    let dx = 1.0 / texels as f64;
    let (w, h) = (2 * n, rows * texels);
    let mut data = Vec::with_capacity((w * h) as usize * c);
    let mut out = vec![0.0f32; c];
    for j in 0..h {
        for i in 0..w {
            // Across the wrap: P - n dx .. P, then 0 .. n dx.
            let along = if i < n { period as f64 - (n - i) as f64 * dx } else { (i - n) as f64 * dx } + 0.5 * dx;
            // period 0: the continuous plane across 0 (the interior reference at the wrap's grid phase).
            let along = if period == 0 && i < n { along - period as f64 } else { along };
            let across = 0.25 + (j as f64 + 0.5) * dx;
            let p = if along_v { DVec2::new(across, along) } else { DVec2::new(along, across) };
            btf_core::model::PositionalFeatures::fetch(s, PlanePoint::from_f64(p), dx as f32, &mut out);
            data.extend_from_slice(&out);
        }
    }
    (FeaturePlane::from_data(w, h, c, data).unwrap(), n)
}

/// Per channel, the mean squared difference of horizontal neighbours at column pair (seam - 1,
/// seam) over that of every other horizontal pair; the mean over channels.
fn wrap_ratio(plane: &FeaturePlane, seam: u32) -> f64 {
    let c = plane.channels();
    let (mut at, mut rest) = (vec![0.0f64; c], vec![0.0f64; c]);
    let (mut n_at, mut n_rest) = (0u64, 0u64);
    for y in 0..plane.height() {
        for x in 0..plane.width() - 1 {
            let (a, b) = (plane.texel(x, y), plane.texel(x + 1, y));
            let slot = if x + 1 == seam { &mut at } else { &mut rest };
            for ch in 0..c {
                slot[ch] += ((a[ch] - b[ch]) as f64).powi(2);
            }
            if x + 1 == seam { n_at += 1 } else { n_rest += 1 }
        }
    }
    (0..c).map(|ch| (at[ch] / n_at as f64) / (rest[ch] / n_rest as f64).max(1e-30)).sum::<f64>() / c as f64
}

#[test]
fn periodic_synthesis_has_no_seam_at_the_wrap() {
    let dir = out_dir("periodic");
    let example = feature_stack(&procedural(Material::Stone, 64, false, 4));
    println!("energy across the wrap over the interior's (1 = no seam), 7-channel stone, one pixel per texel:");
    println!("  method      axis  period  with the period  without  continuous plane across 0");
    // The structure method on bricks (its reads wrap on a crop of whole layout periods, which
    // must also repeat with the synthesis period: 5 example widths of 96 texels are 6 crops of
    // 80 along v).
    let bricks = feature_stack(&procedural(Material::Bricks, 64, false, 1));
    for (m, example, periods) in [
        (SynthMethod::Linear, &example, [3u32, 2]),
        (SynthMethod::Histogram, &example, [3, 2]),
        (SynthMethod::Hex, &example, [3, 2]),
        (SynthMethod::Structure, &bricks, [3, 5]),
    ] {
        for (along_v, p) in [(false, periods[0]), (true, periods[1])] {
            let period = if along_v { btf_core::synth::Period::new(0, p) } else { btf_core::synth::Period::new(p, 0) };
            let o = SynthOptions { seed: 5, period: period.unwrap(), ..SynthOptions::new(m) };
            let periodic = Synthesizer::new(example.clone(), o).unwrap();
            if let Some(st) = periodic.structure() {
                println!("    {}", periodic.describe());
                let _ = st;
            }
            let plain =
                Synthesizer::new(example.clone(), SynthOptions { period: btf_core::synth::Period::NONE, ..o }).unwrap();
            // Exactly periodic: a query and its translate by the period agree to the bit.
            let mut a = vec![0.0f32; 7];
            let mut b = vec![0.0f32; 7];
            for k in 0..50 {
                let q = DVec2::new(0.137 * k as f64, 0.071 * k as f64 - 1.0);
                let shift = if along_v { DVec2::new(0.0, -(p as f64)) } else { DVec2::new(4.0 * p as f64, 0.0) };
                btf_core::model::PositionalFeatures::fetch(&periodic, PlanePoint::from_f64(q), 0.0, &mut a);
                btf_core::model::PositionalFeatures::fetch(&periodic, PlanePoint::from_f64(q + shift), 0.0, &mut b);
                if PlanePoint::from_f64(q).frac == PlanePoint::from_f64(q + shift).frac {
                    assert_eq!(a, b, "{m}: not periodic at {q}");
                }
            }
            let (with, seam) = wrapped_surface(&periodic, p, 96, 64, along_v);
            let (without, _) = wrapped_surface(&plain, p, 96, 64, along_v);
            let (across_zero, _) = wrapped_surface(&plain, 0, 96, 64, along_v);
            let (rw, ro, r0) = (wrap_ratio(&with, seam), wrap_ratio(&without, seam), wrap_ratio(&across_zero, seam));
            let axis = if along_v { "v" } else { "u" };
            println!("  {:<10}  {axis:<4}  {p:>6}  {rw:15.3}  {ro:7.3}  {r0:25.3}", m.name());
            save_preview(&with, &dir.join(format!("{m}-{axis}-periodic.png")));
            save_preview(&without, &dir.join(format!("{m}-{axis}-aperiodic.png")));
            assert!(
                (rw / r0 - 1.0).abs() < WRAP_VS_CONTINUOUS_MAX,
                "{m} along {axis}: the wrap ({rw}) differs from the continuous plane ({r0}) with the period"
            );
            assert!(ro > WRAP_APERIODIC_MIN, "{m} along {axis}: the control must show the seam: {ro}");
        }
    }
}
