//! Tests of the procedural generator: determinism, validity, and the BTF effects (parallax,
//! masking, cast shadows) that set it apart from an SVBRDF.

use super::*;
use crate::image::luminance;

/// Visibility below which a texel counts as shadowed (unitless): the centre of the light's disc
/// is blocked (the soft-shadow ramp is centred on 0.5).
const SHADOWED: f32 = 0.5;

fn dir(theta_deg: f32, phi_deg: f32) -> Direction {
    Direction::from_spherical_deg(theta_deg, phi_deg).expect("valid test direction")
}

fn set(angles_deg: &[[f32; 2]]) -> DirectionSet {
    let a = angles_deg.iter().map(|[t, p]| [t.to_radians(), p.to_radians()]).collect();
    DirectionSet::from_angles("test", a).expect("valid test directions")
}

fn normal_only() -> DirectionSet {
    set(&[[0.0, 0.0]])
}

fn patch(m: Material, size: u32, seed: u64) -> ProceduralBtf {
    ProceduralBtf::new(m, size, normal_only(), normal_only(), seed).expect("valid patch")
}

fn centre(x: u32, y: u32) -> Vec2 {
    Vec2::new(x as f32 + 0.5, y as f32 + 0.5)
}

/// Evaluates every texel of the patch for one (view, light) pair.
fn slice(b: &ProceduralBtf, view: Direction, light: Direction) -> Vec<Hit> {
    let n = b.size();
    (0..n * n).map(|i| b.evaluate_detailed(centre(i % n, i / n), view, light)).collect()
}

/// Normalised cross-correlation of a (w x h) and b shifted by (dx, dy): corr(a(p), b(p + d))
/// over the overlap.
fn correlation(a: &[f32], b: &[f32], w: i32, h: i32, dx: i32, dy: i32) -> f32 {
    let mut pairs = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (x + dx, y + dy);
            if (0..w).contains(&u) && (0..h).contains(&v) {
                pairs.push((a[(y * w + x) as usize], b[(v * w + u) as usize]));
            }
        }
    }
    let n = pairs.len() as f32;
    let (ma, mb) = pairs.iter().fold((0.0, 0.0), |(sa, sb), (x, y)| (sa + x / n, sb + y / n));
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in &pairs {
        cov += (x - ma) * (y - mb);
        va += (x - ma) * (x - ma);
        vb += (y - mb) * (y - mb);
    }
    cov / (va * vb).sqrt().max(1e-20)
}

#[test]
fn names_round_trip_and_unknown_names_list_the_known_ones() {
    for m in Material::ALL {
        assert_eq!(Material::by_name(m.name()).expect("known"), m);
        assert_eq!(m.name().to_lowercase(), m.name());
        assert!(!m.description().is_empty());
        assert_eq!(m.is_structured(), m.nominal_period().is_some(), "{m}");
    }
    assert_eq!("Bricks".parse::<Material>().expect("case-insensitive"), Material::Bricks);
    assert!(Material::Bricks.is_structured() && !Material::Stone.is_structured());
    let e = Material::by_name("velvet").expect_err("unknown");
    let msg = e.to_string();
    assert!(matches!(e, Error::UnknownName { .. }), "{e:?}");
    for m in Material::ALL {
        assert!(msg.contains(m.name()), "'{msg}' does not list {m}");
    }
}

#[test]
fn sizes_and_options_are_validated() {
    for size in [0, MAX_SIZE + 1] {
        let e = ProceduralBtf::new(Material::Wood, size, normal_only(), normal_only(), 1);
        assert!(matches!(e, Err(Error::InvalidSize(_))), "size {size}: {e:?}");
    }
    for relief_scale in [-0.5, f32::NAN, MAX_RELIEF_SCALE * 1.01] {
        let o = GeneratorOptions { relief_scale, ..Default::default() };
        let e = ProceduralBtf::with_options(Material::Wood, 8, normal_only(), normal_only(), 1, o);
        assert!(matches!(e, Err(Error::InvalidArgument(_))), "relief scale {relief_scale}: {e:?}");
    }
    let b = patch(Material::Stone, 1, 3);
    assert!(b.sample(0, 0, 0, 0).is_finite());
}

#[test]
fn meta_describes_the_source() {
    let b = patch(Material::Leather, 64, 7);
    assert_eq!(b.meta().source, "procedural:leather seed=7 size=64");
    assert_eq!(b.meta().material.as_deref(), Some("leather"));
    assert_eq!(b.meta().quantity, Quantity::ReflectanceCosine);
    assert_eq!(b.meta().units, "relative");
    assert_eq!((b.width(), b.height()), (64, 64));
}

#[test]
fn same_seed_is_bit_identical_and_other_seeds_differ() {
    let dirs = set(&[[0.0, 0.0], [45.0, 30.0], [75.0, 200.0]]);
    for m in Material::ALL {
        let make = |seed| ProceduralBtf::new(m, 12, dirs.clone(), dirs.clone(), seed).expect("valid");
        let (a, b, c) = (make(7), make(7), make(8));
        let (mut total, mut differ) = (0, 0);
        for v in 0..3 {
            for l in 0..3 {
                for i in 0..144 {
                    let (x, y) = (i % 12, i / 12);
                    let (sa, sb, sc) = (a.sample(v, l, x, y), b.sample(v, l, x, y), c.sample(v, l, x, y));
                    assert_eq!(sa.to_array().map(f32::to_bits), sb.to_array().map(f32::to_bits), "{m}");
                    total += 1;
                    differ += (sa != sc) as u32;
                }
            }
        }
        // Seeds 7 and 8 must give different materials, not a few differing texels.
        assert!(differ * 2 > total, "{m}: seeds 7 and 8 differ at only {differ} of {total} samples");
    }
}

#[test]
fn values_are_finite_and_non_negative_everywhere() {
    // On the grid: every pair of these, view == light included, at every texel.
    let mut dirs = vec![dir(0.0, 0.0)];
    for t in [30.0, 60.0, 75.0] {
        for p in [0.0, 135.0, 250.0] {
            dirs.push(dir(t, p));
        }
    }
    // Beyond the grid's 80 degrees and off the patch: the on-demand path, at a few points.
    let horizon = [dir(85.0, 10.0), dir(90.0, 0.0), dir(90.0, 180.0), dir(89.9, 300.0)];
    let far = [Vec2::new(-1000.25, 5.0e4), Vec2::new(16.5, -3.75), Vec2::new(1.0e6, 0.5)];
    for m in Material::ALL {
        let b = patch(m, 16, 11);
        let check = |v: Vec3, what: &dyn Fn() -> String| {
            assert!(v.is_finite() && v.min_element() >= 0.0, "{m}: {v} at {}", what());
        };
        for (vi, &view) in dirs.iter().enumerate() {
            for (li, &light) in dirs.iter().enumerate() {
                for i in 0..256 {
                    let p = centre(i % 16, i / 16);
                    check(b.evaluate(p, view, light), &|| format!("view {vi} light {li} {p}"));
                }
            }
        }
        for &view in horizon.iter().chain(&dirs[..2]) {
            for &light in horizon.iter().chain(&dirs[..2]) {
                for p in [centre(0, 0), centre(15, 7)].iter().chain(&far) {
                    check(b.evaluate(*p, view, light), &|| format!("{view:?} {light:?} {p}"));
                }
            }
        }
        assert_eq!(b.evaluate(Vec2::new(f32::NAN, 1.0), dirs[0], dirs[0]), Vec3::ZERO);
    }
}

/// Texels whose shadow state differs between two lights, as a fraction of the texels shadowed
/// under either (1 - Jaccard index).
fn shadow_change(a: &[Hit], b: &[Hit]) -> f32 {
    let (mut either, mut one) = (0, 0);
    for (x, y) in a.iter().zip(b) {
        let (sx, sy) = (x.visibility < SHADOWED, y.visibility < SHADOWED);
        either += (sx || sy) as u32;
        one += (sx != sy) as u32;
    }
    one as f32 / either.max(1) as f32
}

fn shadowed_fraction(hits: &[Hit]) -> f32 {
    hits.iter().filter(|h| h.visibility < SHADOWED).count() as f32 / hits.len() as f32
}

#[test]
fn self_shadowing_grows_at_grazing_light_and_moves_with_its_azimuth() {
    /// Least fraction of stone texels in cast shadow under a 75-degree light (unitless); the
    /// seeded patch has about 0.12, a flat or nearly flat field would have 0.
    const MIN_GRAZING_SHADOW: f32 = 0.05;
    /// Least fraction of the shadowed texels that change state when the light turns by 180
    /// degrees (unitless): shadows fall on opposite sides of each bump, so few texels can be
    /// shadowed both ways (those in deep pits); the seeded patch has about 0.9.
    const MIN_SHADOW_CHANGE: f32 = 0.6;
    let b = patch(Material::Stone, 48, 5);
    let view = dir(0.0, 0.0);
    let overhead = shadowed_fraction(&slice(&b, view, dir(0.0, 0.0)));
    let east = slice(&b, view, dir(75.0, 0.0));
    let west = slice(&b, view, dir(75.0, 180.0));
    // A light along the normal cannot be blocked by a heightfield.
    assert_eq!(overhead, 0.0);
    let grazing = shadowed_fraction(&east);
    assert!(grazing > MIN_GRAZING_SHADOW, "shadowed fraction at 75 deg: {grazing} (min {MIN_GRAZING_SHADOW})");
    let change = shadow_change(&east, &west);
    assert!(change > MIN_SHADOW_CHANGE, "shadow change from azimuth 0 to 180: {change} (min {MIN_SHADOW_CHANGE})");
}

/// The integer shift s in [-max, max] along x maximising corr(a(p), b(p + (s, 0))).
fn best_shift(a: &[f32], b: &[f32], n: i32, max: i32) -> (i32, f32) {
    (-max..=max)
        .map(|s| (s, correlation(a, b, n, n, s, 0)))
        .fold((0, f32::MIN), |best, c| if c.1 > best.1 { c } else { best })
}

#[test]
fn parallax_shifts_grazing_views_along_their_azimuth() {
    /// Allowed gap between the measured shift and the one predicted from the mean visible
    /// height (texels): one texel of integer rounding plus the spread of visible heights, which
    /// the correlation peak averages differently from a plain mean.
    const SHIFT_TOLERANCE: f32 = 1.5;
    let n = 64;
    let b = patch(Material::Carpet, n, 3);
    let light = dir(0.0, 0.0);
    let lum = |hits: &[Hit]| hits.iter().map(|h| luminance(h.value)).collect::<Vec<_>>();
    let top = lum(&slice(&b, dir(0.0, 0.0), light));
    for (phi, sign) in [(0.0, 1.0), (180.0, -1.0)] {
        let hits = slice(&b, dir(60.0, phi), light);
        let (shift, corr) = best_shift(&lum(&hits), &top, n as i32, 12);
        // The view ray through p meets the surface at height z where p + z tan(theta) (cos phi,
        // sin phi) lies: the grazing image at p shows the overhead image at that point.
        let mean_z = hits.iter().map(|h| h.position.z).sum::<f32>() / hits.len() as f32;
        let predicted = sign * mean_z * 60f32.to_radians().tan();
        assert!(
            shift as f32 * sign >= 1.0 && (shift as f32 - predicted).abs() <= SHIFT_TOLERANCE,
            "view azimuth {phi}: best shift {shift} (correlation {corr}), predicted {predicted} +- {SHIFT_TOLERANCE}"
        );
    }
}

#[test]
fn masking_hides_the_valleys_at_grazing_views() {
    /// Points in the lowest quarter of the relief count as valley floor.
    const VALLEY: f32 = 0.25;
    /// Least fraction of valley floor seen from above (unitless): the seeded carpet shows about
    /// 0.09 of its backing between the tufts; the check is void if there were none.
    const MIN_VISIBLE_FLOOR: f32 = 0.04;
    /// Largest ratio of the valley floor seen at 75 degrees to that seen from above (unitless):
    /// the tufts hide almost all of it (the seeded carpet gives about 0.01).
    const MAX_GRAZING_RATIO: f32 = 0.5;
    let b = patch(Material::Carpet, 48, 4);
    let floor = |view| {
        let hits = slice(&b, view, dir(0.0, 0.0));
        hits.iter().filter(|h| h.position.z < VALLEY * b.relief()).count() as f32 / hits.len() as f32
    };
    let (top, grazing) = (floor(dir(0.0, 0.0)), floor(dir(75.0, 40.0)));
    assert!(top > MIN_VISIBLE_FLOOR, "valley floor seen from above: {top} (min {MIN_VISIBLE_FLOOR})");
    assert!(
        grazing < MAX_GRAZING_RATIO * top,
        "valley floor seen at 75 deg: {grazing}, from above {top} (max ratio {MAX_GRAZING_RATIO})"
    );
}

#[test]
fn cast_shadows_make_it_more_than_an_svbrdf() {
    // An SVBRDF gives each texel a value from its own albedo, normal and BRDF alone: at least
    // the Lambert term albedo / pi * n.l. Texels facing the light but darker than that by far
    // are shaded by their neighbours (cast shadows), which no SVBRDF can do.
    /// Least n.l for a texel to count as facing the light (unitless).
    const FACING: f32 = 0.5;
    /// Ratio value / (albedo / pi * n.l) below which a facing texel is in a cast shadow
    /// (unitless; an SVBRDF has ratio >= 1, the soft shadow ramp reaches 0.05 at 3/4 of its width).
    const DARK: f32 = 0.05;
    /// Least number of facing texels for the fraction to mean something.
    const MIN_FACING: u32 = 100;
    /// Least fraction of facing texels that are dark at a 75-degree light (unitless); the seeded
    /// carpet has about 0.2.
    const MIN_DARK: f32 = 0.03;
    let light = dir(75.0, 0.0);
    let dark_fraction = |b: &ProceduralBtf| {
        let (mut facing, mut dark) = (0, 0);
        for h in slice(b, dir(0.0, 0.0), light) {
            let nl = h.normal.dot(light.vec());
            let lambert = luminance(h.albedo) * std::f32::consts::FRAC_1_PI * nl;
            if nl > FACING {
                facing += 1;
                dark += (luminance(h.value) < DARK * lambert) as u32;
            }
        }
        (dark as f32 / facing.max(1) as f32, facing)
    };
    let relief = patch(Material::Carpet, 48, 3);
    let (fraction, facing) = dark_fraction(&relief);
    assert!(facing > MIN_FACING, "only {facing} texels face the light (min {MIN_FACING})");
    assert!(fraction > MIN_DARK, "dark facing fraction {fraction} (min {MIN_DARK})");
    // Control: the same material with its relief flattened is an SVBRDF and has none.
    let o = GeneratorOptions { relief_scale: 0.0, ..Default::default() };
    let flat = ProceduralBtf::with_options(Material::Carpet, 48, normal_only(), normal_only(), 3, o).expect("valid");
    let (flat_fraction, _) = dark_fraction(&flat);
    assert_eq!(flat_fraction, 0.0);
}

#[test]
fn bricks_autocorrelation_peaks_at_the_brick_period_and_stone_has_none() {
    /// Least normalised autocorrelation of the brick albedo at its period (unitless); the seeded
    /// patch reaches about 0.99, as the light mortar grid dominates the variance and per-brick
    /// tints add little.
    const MIN_PEAK: f32 = 0.5;
    /// Least margin of that peak over the correlation at half the period (unitless); the seeded
    /// patch has about 0.65 at half the period (half of the joints line up there).
    const MIN_CONTRAST: f32 = 0.2;
    /// Largest autocorrelation of the stone albedo at the same shifts (unitless): its speckles
    /// and tones decorrelate within a few texels.
    const MAX_UNSTRUCTURED: f32 = 0.25;
    let n = 96;
    let lum =
        |b: &ProceduralBtf| b.albedo_map().expect("map").pixels().iter().map(|&p| luminance(p)).collect::<Vec<_>>();
    let bricks = patch(Material::Bricks, n, 2);
    let period = bricks.layout_period().expect("bricks have a period");
    assert_eq!(period, Material::Bricks.nominal_period().expect("period"));
    let (px, py) = (period.x as i32, period.y as i32);
    let a = lum(&bricks);
    let ac = |a: &[f32], dx, dy| correlation(a, a, n as i32, n as i32, dx, dy);
    for (dx, dy) in [(px, 0), (0, py)] {
        let peak = ac(&a, dx, dy);
        let half = ac(&a, dx / 2, dy / 2);
        assert!(
            peak > MIN_PEAK && peak > half + MIN_CONTRAST,
            "bricks at ({dx}, {dy}): {peak}, at half the shift {half}"
        );
    }
    let s = lum(&patch(Material::Stone, n, 2));
    for (dx, dy) in [(px, 0), (0, py)] {
        let c = ac(&s, dx, dy);
        assert!(c.abs() < MAX_UNSTRUCTURED, "stone at ({dx}, {dy}): {c} (max {MAX_UNSTRUCTURED})");
    }
}

/// Mean |difference| of the heights of column 0 and column N-1, over the mean |difference| of
/// horizontally neighbouring texels.
fn wrap_ratio(b: &ProceduralBtf) -> f32 {
    let h = b.height_map().expect("map");
    let n = b.size();
    let (mut wrap, mut inner) = (0.0, 0.0);
    for y in 0..n {
        wrap += (h.get(0, y).x - h.get(n - 1, y).x).abs();
        for x in 0..n - 1 {
            inner += (h.get(x, y).x - h.get(x + 1, y).x).abs() / (n - 1) as f32;
        }
    }
    wrap / inner
}

#[test]
fn patches_do_not_wrap_unless_tileable() {
    /// Least wrap ratio of a non-tileable patch (unitless): columns 0 and N-1 are unrelated
    /// points, about 2.3 times further apart in height than neighbours for the seeded stone.
    const MIN_SEAM: f32 = 1.6;
    /// Largest wrap ratio of a tileable patch (unitless): column N-1 neighbours column 0, so the
    /// ratio is about 1; the bound allows the variation of 48 rows.
    const MAX_TILED: f32 = 1.4;
    /// Largest relative difference between evaluations one period apart (unitless): node values
    /// repeat bit for bit; only the rounding of the fractional position differs (a few ulps of
    /// a coordinate near 50, about 1e-5 texel), which moves the hits by as little.
    const PERIODIC_TOLERANCE: f32 = 1e-4;
    let n = 48;
    let open = patch(Material::Stone, n, 4);
    let seam = wrap_ratio(&open);
    assert!(seam > MIN_SEAM, "non-tileable wrap ratio {seam} (min {MIN_SEAM})");
    let o = GeneratorOptions { tileable: true, ..Default::default() };
    let tiled = ProceduralBtf::with_options(Material::Stone, n, normal_only(), normal_only(), 4, o).expect("valid");
    let ratio = wrap_ratio(&tiled);
    assert!(ratio < MAX_TILED, "tileable wrap ratio {ratio} (max {MAX_TILED})");
    let (view, light) = (dir(60.0, 20.0), dir(70.0, 200.0));
    for p in [centre(0, 0), centre(3, 40), Vec2::new(20.25, 7.75)] {
        let a = tiled.evaluate(p, view, light);
        for shift in [Vec2::new(n as f32, 0.0), Vec2::new(0.0, -(n as f32))] {
            let b = tiled.evaluate(p + shift, view, light);
            let err = (a - b).abs().max_element() / a.max_element().max(1e-3);
            assert!(err <= PERIODIC_TOLERANCE, "{p} vs {}: {a} vs {b}", p + shift);
        }
    }
}

#[test]
fn tileable_layouts_divide_the_patch() {
    for (m, n) in [(Material::Bricks, 100), (Material::Fabric, 30), (Material::Wallpaper, 40)] {
        let o = GeneratorOptions { tileable: true, ..Default::default() };
        let b = ProceduralBtf::with_options(m, n, normal_only(), normal_only(), 1, o).expect("valid");
        let p = b.layout_period().expect("structured");
        for c in p.to_array() {
            let k = n as f32 / c;
            assert!((k - k.round()).abs() < 1e-4 && k >= 1.0, "{m}: period {p} does not divide {n}");
        }
    }
}

#[test]
fn on_demand_field_matches_the_grid() {
    /// Largest difference between the two node sources (relative to the value, unitless): they
    /// run the same float operations on the same node values, so they agree bit for bit; the
    /// bound only leaves room for a compiler's fused multiply-adds.
    const PATH_TOLERANCE: f32 = 1e-6;
    for m in Material::ALL {
        let b = patch(m, 20, 9);
        let nodes = OnDemand { field: &b.field, relief: b.relief };
        for (view, light) in [(dir(0.0, 0.0), dir(45.0, 0.0)), (dir(70.0, 100.0), dir(60.0, 300.0))] {
            let s = Setup::new(view, light, b.relief);
            for p in [centre(0, 0), centre(19, 19), Vec2::new(7.3, 11.9)] {
                let g = shading::trace(&b.grid, &s, p, false);
                let d = shading::trace(&nodes, &s, p, false);
                let err = (g.value - d.value).abs().max_element() / g.value.max_element().max(1e-3);
                assert!(err <= PATH_TOLERANCE, "{m} at {p}: grid {:?} vs field {:?}", g, d);
            }
        }
    }
}

#[test]
fn generate_fills_every_slice_and_matches_sample() {
    let dirs = set(&[[0.0, 0.0], [30.0, 0.0], [45.0, 120.0], [60.0, 240.0], [75.0, 60.0]]);
    let src = ProceduralBtf::new(Material::Bricks, 8, dirs.clone(), dirs, 6).expect("valid");
    let total = 25u64;
    for precision in [Precision::F32, Precision::F16] {
        let calls = Mutex::new(Vec::new());
        let record = |done, t| calls.lock().expect("not poisoned").push((done, t));
        let out = generate(&src, precision, &record).expect("generated");
        let calls = calls.into_inner().expect("not poisoned");
        assert_eq!(calls.len() as u64, total);
        assert_eq!(calls.last(), Some(&(total, total)));
        assert!(calls.windows(2).all(|w| w[1].0 == w[0].0 + 1), "{calls:?}");
        assert_eq!(out.meta(), src.meta());
        for v in 0..5 {
            for l in 0..5 {
                let max = (0..64).map(|i| out.sample(v, l, i % 8, i / 8).max_element()).fold(0.0, f32::max);
                assert!(max > 0.0, "slice ({v}, {l}) is empty");
            }
        }
        for k in 0..40u32 {
            let h = noise::hash2(k as i32, 17, 3);
            let (v, l, x, y) = ((h % 5) as usize, ((h >> 4) % 5) as usize, (h >> 8) % 8, (h >> 12) % 8);
            let want = src.sample(v, l, x, y);
            let want = match precision {
                Precision::F32 => want,
                Precision::F16 => want.to_array().map(|c| f16::from_f32(c).to_f32()).into(),
            };
            assert_eq!(out.sample(v, l, x, y), want, "sample ({v}, {l}, {x}, {y})");
        }
    }
}

/// `sample_batch` shares the view ray's hit within runs of one texel and view (what the
/// trainer's grouped draws give it) and returns what `sample` returns one at a time, to the bit:
/// runs of several lights, single indices, runs broken by another view or texel, the patch's
/// corners (where the view ray's lookups leave the precomputed grid for the field), every
/// material.
#[test]
fn grouped_sample_batch_gives_the_single_samples_bits() {
    let dirs = set(&[[0.0, 0.0], [30.0, 0.0], [45.0, 120.0], [60.0, 240.0], [75.0, 60.0], [85.0, 300.0]]);
    for m in Material::ALL {
        let src = ProceduralBtf::new(m, 12, dirs.clone(), dirs.clone(), 2).expect("valid");
        assert_eq!(src.lights_per_view_hint(), LIGHTS_PER_VIEW_HIT);
        let mut idx = Vec::new();
        for k in 0..60u32 {
            let h = noise::hash2(k as i32, 5, 9);
            let (view, x, y) = ((h % 6), (h >> 4) % 12, (h >> 8) % 12);
            let (x, y) = match k % 10 {
                0 => (0, 0),
                1 => (11, 11),
                _ => (x, y),
            };
            for j in 0..=(k % 4) {
                idx.push(SampleIndex { view, light: (h >> 12).wrapping_add(j) % 6, x, y });
            }
        }
        let mut out = vec![Vec3::ZERO; idx.len()];
        src.sample_batch(&idx, &mut out);
        for (i, o) in idx.iter().zip(&out) {
            let want = src.sample(i.view as usize, i.light as usize, i.x, i.y);
            assert_eq!(o.to_array().map(f32::to_bits), want.to_array().map(f32::to_bits), "{m} {i:?}");
        }
    }
}

/// Release-build timing, not a test of a target (speed targets live in benchmarks):
/// `cargo test --release -p btf-core generate::tests::ns_per_sample -- --ignored --nocapture`.
#[test]
#[ignore = "timing; run in a release build with --nocapture"]
fn ns_per_sample() {
    let dome = DirectionSet::ubo2014();
    for m in Material::ALL {
        let t0 = std::time::Instant::now();
        let b = ProceduralBtf::new(m, 128, dome.clone(), dome.clone(), 1).expect("valid");
        let build = t0.elapsed();
        let count = 300_000u32;
        let t0 = std::time::Instant::now();
        let mut sum = Vec3::ZERO;
        for k in 0..count {
            let h = noise::hash2(k as i32, 5, 9);
            let (v, l) = ((h % 151) as usize, ((h >> 8) % 151) as usize);
            sum += b.sample(v, l, (h >> 16) % 128, (noise::mix32(h) >> 8) % 128);
        }
        let ns = t0.elapsed().as_nanos() as f64 / count as f64;
        let sub =
            ProceduralBtf::new(m, 64, set(&[[0.0, 0.0], [45.0, 0.0], [75.0, 90.0]]), dome.clone(), 1).expect("valid");
        let t0 = std::time::Instant::now();
        let out = generate(&sub, Precision::F16, &crate::no_progress).expect("generated");
        let gen_ns = t0.elapsed().as_nanos() as f64 / (3 * 151 * 64 * 64) as f64;
        let far = 200u32;
        let t0 = std::time::Instant::now();
        for k in 0..far {
            sum += b.evaluate(Vec2::new(1.0e4 + k as f32 * 0.37, -5.0e3), dir(45.0, 0.0), dir(45.0, 120.0));
        }
        let far_ns = t0.elapsed().as_nanos() as f64 / far as f64;
        println!(
            "{m:>9}: {ns:6.0} ns/sample (one thread, random UBO2014 pairs), generate {gen_ns:5.0} ns/sample \
             (all threads), off-patch {:.1} us/sample, grid build {:.1} ms (128^2), checksum {:.3} {}",
            far_ns * 1e-3,
            build.as_secs_f64() * 1e3,
            sum.x,
            out.byte_len()
        );
    }
}
