//! CPU-vs-GPU parity of the PCA-K baseline on the software adapter (lavapipe), end to end:
//! `Evaluator::with_pca(.., &pca).eval(..)` against `PcaModel::eval_batch(..)`.
//!
//! The queries form an image (failures write cpu/gpu/diff images under
//! `target/test-output/parity/STAGE/`): columns move along 2.5 example widths, bands of rows
//! change the cell (0, +-2^30, ...) and what the directions are: both arbitrary (3 x 3 measured
//! neighbours interpolated), a measured view with an arbitrary light, a measured pair (exact),
//! and a held-out pair (the fallback that interpolates from the other views and lights).
//!
//! Direction sets are seeded random directions, not a dome: a dome's rings put measured
//! directions at equal angles from each other, so which of two equally near neighbours is
//! "third" is decided by the last bit of two atan2 implementations (libm against the driver's).
//! Such ties are a property of the lookup (the 3-nearest weighting is discontinuous where the
//! third and fourth neighbours swap), not of the port; queries within [`TIE_MARGIN`] of one are
//! counted and excused (see there), and the dome case is run with arbitrary directions only.

use btf_core::Direction;
use btf_core::direction::DirectionSet;
use btf_core::lookup::EXACT_ANGLE;
use btf_core::model::pca::PcaModel;
use btf_core::model::{BtfModel, Query};
use btf_core::position::PlanePoint;
use btf_core::rng::Rng;
use btf_core::samples::{BtfMeta, BtfSamples, Precision};
use btf_gpu::Evaluator;
use btf_tests::parity::{Tolerance, compare_rgb};
use glam::{IVec2, Vec2, Vec3};

/// PCA queries, RGB (absolute + relative; values are O(1)). What differs: (a) WGSL `atan2` in
/// `Direction::angle_to` (measured on lavapipe up to 3.4e-6 rad off libm, `parity.rs`), which
/// moves each inverse-squared-angle weight by about 2 x 3.4e-6 / angle relative (1e-4 at an
/// angle of 0.07 rad), times the spread of the blended ABRDF values (O(1)); (b) the division
/// of the weights by their total and the final division by the fitted weight (2.5 ulp in
/// Vulkan); (c) the K-term dot products (same order, no fused multiply-add on lavapipe).
/// Exact queries (a measured pair) take weight 1 on both sides and differ by (c) only. The
/// bound is (a) at the 3.4e-6 rad atan2 figure; lavapipe does much better on these small
/// angles. Measured on lavapipe: 4.2e-6 (random sets, K = 1), 3.3e-6 (K = 5), 2.6e-6 (the
/// UBO2003 dome).
const PCA_QUERY_TOLERANCE: Tolerance = Tolerance { abs: 2e-4, rel: 1e-5 };

/// Radians: a query direction whose sorted angles to the measured set have two consecutive
/// values within this of each other (among the first five, the ones that decide the three
/// neighbours with and without the nearest), or whose nearest angle is within this of
/// `EXACT_ANGLE`, may pick other neighbours on the GPU. 2e-5 is six times the measured atan2
/// difference (3.4e-6 rad). Such queries are excused from the comparison and counted; at most
/// [`MAX_TIES`] of them may occur.
const TIE_MARGIN: f32 = 2e-5;

/// The most queries of one image that may be excused as ties (of 1200).
const MAX_TIES: usize = 12;

/// Image of queries: width x height.
const WIDTH: u32 = 40;
const HEIGHT: u32 = 30;

fn random_direction(rng: &mut Rng) -> Direction {
    // Up to 80 degrees from the normal, like the measured domes.
    Direction::from_spherical(rng.f32() * 80f32.to_radians(), rng.f32() * std::f32::consts::TAU).unwrap()
}

fn random_set(name: &str, n: usize, rng: &mut Rng) -> DirectionSet {
    DirectionSet::from_directions(name, (0..n).map(|_| random_direction(rng)).collect()).unwrap()
}

/// A BTF whose texels are smooth in direction (a sum of a few lobes with random texel-dependent
/// weights) plus noise, so that PCA-K leaves a residual and every basis vector is used.
fn btf(views: DirectionSet, lights: DirectionSet, w: u32, h: u32, seed: u64) -> BtfSamples {
    let mut rng = Rng::new(seed);
    let mut b =
        BtfSamples::zeros(views.clone(), lights.clone(), w, h, Precision::F32, BtfMeta::new("pca parity")).unwrap();
    let texel: Vec<[f32; 4]> = (0..w * h).map(|_| [rng.f32(), rng.f32(), rng.f32(), rng.f32()]).collect();
    for (vi, v) in views.directions().iter().enumerate() {
        for (li, l) in lights.directions().iter().enumerate() {
            let (v, l) = (v.vec(), l.vec());
            let lobes = [l.z, (v + l).normalize().z.powi(8), v.z * l.z, (v.x * l.x + v.y * l.y).abs()];
            for y in 0..h {
                for x in 0..w {
                    let t = texel[(y * w + x) as usize];
                    let s: f32 = lobes.iter().zip(t).map(|(a, b)| a * b).sum();
                    let noise = 0.05 * rng.normal();
                    b.set(vi, li, x, y, Vec3::new(s + noise, 0.5 * s * t[0], 0.2 + 0.3 * s * t[1] - noise));
                }
            }
        }
    }
    b
}

/// What the directions of a band of rows are.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Band {
    /// Both arbitrary.
    Arbitrary,
    /// A measured view, an arbitrary light.
    MeasuredView,
    /// A fitted measured pair.
    Fitted,
    /// A held-out measured pair.
    HeldOut,
}

const BANDS: [Band; 4] = [Band::Arbitrary, Band::MeasuredView, Band::Fitted, Band::HeldOut];

/// The image of queries over `pca`'s direction sets; `bands` are cycled every 3 rows.
fn queries(pca: &PcaModel, bands: &[Band], heldout: &[u32], seed: u64) -> Vec<Query> {
    let mut rng = Rng::new(seed);
    let far = 1 << 30;
    let cells = [IVec2::ZERO, IVec2::new(far, -far), IVec2::new(-far, far), IVec2::new(12345, -678)];
    let (views, lights) = (pca.views().directions(), pca.lights().directions());
    let nl = lights.len() as u32;
    let fitted: Vec<u32> = (0..views.len() as u32 * nl).filter(|p| !heldout.contains(p)).collect();
    let mut q = Vec::new();
    for y in 0..HEIGHT {
        for x in 0..WIDTH {
            let cell = cells[(y / 2) as usize % cells.len()];
            let uv = Vec2::new(x as f32 + 0.5, y as f32 + 0.5) / WIDTH as f32 * 2.5;
            let (view, light) = match bands[(y / 3) as usize % bands.len()] {
                Band::Arbitrary => (random_direction(&mut rng), random_direction(&mut rng)),
                Band::MeasuredView => (views[rng.below(views.len() as u32) as usize], random_direction(&mut rng)),
                Band::Fitted => {
                    let p = fitted[rng.below(fitted.len() as u32) as usize];
                    (views[(p / nl) as usize], lights[(p % nl) as usize])
                }
                Band::HeldOut => {
                    let p = heldout[rng.below(heldout.len() as u32) as usize];
                    (views[(p / nl) as usize], lights[(p % nl) as usize])
                }
            };
            q.push(Query::new(PlanePoint::new(cell, uv), view, light));
        }
    }
    q
}

/// True when `d`'s neighbours in `set` are within [`TIE_MARGIN`] of changing (see there).
fn near_tie(set: &DirectionSet, d: Direction) -> bool {
    let mut a: Vec<f32> = set.directions().iter().map(|m| m.angle_to(d)).collect();
    a.sort_by(f32::total_cmp);
    let gaps = a.windows(2).take(4).any(|w| w[1] - w[0] < TIE_MARGIN && w[1] > EXACT_ANGLE);
    gaps || (a[0] - EXACT_ANGLE).abs() < TIE_MARGIN
}

/// Fits PCA-`k` to `src` without `heldout`, evaluates the image of `bands` on the CPU and the
/// GPU and compares under [`PCA_QUERY_TOLERANCE`]. Returns how many queries were excused as
/// ties.
fn check(gpu: &btf_gpu::Gpu, stage: &str, src: &BtfSamples, k: usize, heldout: &[u32], bands: &[Band]) -> usize {
    let pca = PcaModel::fit_excluding(src, k, 5, heldout).unwrap();
    let q = queries(&pca, bands, heldout, 77);
    let mut cpu = vec![Vec3::ZERO; q.len()];
    pca.eval_batch(&q, &mut cpu);
    let eval = Evaluator::with_pca(gpu, &pca).unwrap_or_else(|e| panic!("{stage}: uploading: {e}"));
    let g = eval.eval(&q).unwrap_or_else(|e| panic!("{stage}: eval: {e}"));
    // The fixture exercises what it claims: values vary over the image, and held-out pairs
    // (when present) answer from their neighbours, not from a zero basis row.
    let spread = cpu.iter().map(|v| v.x).fold(f32::NEG_INFINITY, f32::max)
        - cpu.iter().map(|v| v.x).fold(f32::INFINITY, f32::min);
    assert!(spread > 0.1, "{stage}: the fixture's values barely vary ({spread})");
    let ties: Vec<bool> = q.iter().map(|q| near_tie(pca.views(), q.view) || near_tie(pca.lights(), q.light)).collect();
    let excused = ties.iter().filter(|&&t| t).count();
    println!("{stage}: {excused} of {} queries within {TIE_MARGIN} rad of a neighbour tie (excused)", q.len());
    assert!(excused <= MAX_TIES, "{stage}: {excused} queries near ties; the fixture should avoid them");
    let allowance = ties.iter().flat_map(|&t| [if t { f32::INFINITY } else { 0.0 }; 3]).collect();
    compare_rgb(stage, &cpu, &g).with_allowance(allowance).assert_within_image(PCA_QUERY_TOLERANCE, WIDTH, HEIGHT);
    excused
}

#[test]
fn pca_on_random_direction_sets_with_held_out_pairs() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let mut rng = Rng::new(3);
    let views = random_set("views", 23, &mut rng);
    let lights = random_set("lights", 17, &mut rng);
    let src = btf(views, lights, 7, 5, 4);
    // Every 7th pair held out (56 of 391).
    let heldout: Vec<u32> = (0..23 * 17).filter(|p| p % 7 == 3).collect();
    for k in [1, 5] {
        check(&gpu, &format!("pca_random_k{k}"), &src, k, &heldout, &BANDS);
    }
}

#[test]
fn pca_on_the_ubo2003_dome_between_measured_directions() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let d = DirectionSet::ubo2003();
    let src = btf(d.clone(), d, 4, 3, 6);
    check(&gpu, "pca_ubo2003_k5", &src, 5, &[], &[Band::Arbitrary]);
}

#[test]
fn bad_pca_models_are_errors() {
    let Some(gpu) = btf_tests::software_gpu() else { return };
    let mut rng = Rng::new(8);
    let views = random_set("views", 5, &mut rng);
    let src = btf(views.clone(), views, 3, 3, 9);
    let pca = PcaModel::fit(&src, 2, 1).unwrap();
    let mut basis = pca.basis().to_vec();
    basis.pop();
    let e = PcaModel::from_parts(
        pca.k(),
        pca.coeffs().clone(),
        pca.mean().to_vec(),
        basis,
        pca.fitted().to_vec(),
        pca.views().clone(),
        pca.lights().clone(),
    )
    .expect_err("a basis one value short");
    assert!(e.to_string().contains("basis"), "{e}");
    assert!(Evaluator::with_pca(&gpu, &pca).is_ok());
}
