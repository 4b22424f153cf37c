//! CPU-vs-GPU parity on the software adapter (lavapipe), stage by stage and end to end.
//!
//! Each test body is written once against [`Backend`] and run on the CPU reference and on the
//! GPU ([`btf_tests::parity`]); each tolerance below names its unit and what bounds it. On
//! failure the values (CSV) or images (cpu/gpu/diff) are written under
//! `target/test-output/parity/STAGE/` and the path is printed.
//!
//! Sections: Rusinkiewicz, concentric map, plane points, triangle grid and hashes, plane fetch,
//! MLP, full query (Triple Plane, NeuMIP-like). The synthesis methods end to end are in
//! `parity_synth.rs`.

use std::f32::consts::{FRAC_PI_2, PI};

use btf_core::Direction;
use btf_core::model::Query;
use btf_core::model::mlp::Output;
use btf_core::model::neural::{DirectionCode, NeuralConfigBuilder, NeuralModel, TiledPlane};
use btf_core::model::plane::Addressing;
use btf_core::model::{BtfModel, Repr};
use btf_core::position::PlanePoint;
use btf_core::rng::Rng;
use btf_tests::parity::{Backend, Cpu, FetchProbe, Gpu, Tolerance, compare, compare_rgb};
use glam::{IVec2, Vec2, Vec3};

// Measured on Mesa lavapipe (see ARCHITECTURE.md): every stage without a transcendental
// function is bit-identical to the CPU (lavapipe fuses no multiply-adds); only the WGSL atan2 of
// the concentric map differs. Hardware GPUs may fuse multiply-adds and use coarser atan2
// (Vulkan allows 4096 ulp), so the tolerances below say what bounds each stage in general, not
// only what lavapipe gives.

/// Rusinkiewicz h and d, unit vectors (absolute, per component). Both sides add, normalise and
/// rotate with the same IEEE operations; a driver may differ only where its `length` (sqrt of a
/// dot product, possibly fused) or division round differently: a few ulps of 1 (~1.2e-7 each).
/// Near view = -light the sum is short and its rounding is amplified by 1 / |view + light|; the
/// fixtures go down to |view + light| ~ 1e-3, hence 1e-5 rather than 1e-6. Measured: 0.
const HALF_DIFF_TOLERANCE: Tolerance = Tolerance { abs: 1e-5, rel: 0.0 };

/// `disk_to_square`, square units ([-1, 1]). Bounded by the WGSL `atan2` against libm's: an
/// angle error e moves a square coordinate by e r / (pi / 4) <= 1.27 e. Measured on lavapipe
/// over 250,000 points: 4.3e-6 (e ~ 3.4e-6 rad); this allows twice that.
const DISK_TO_SQUARE_TOLERANCE: Tolerance = Tolerance { abs: 8e-6, rel: 0.0 };

/// `hemisphere_to_plane`, plane units ([0, 1]): half of [`DISK_TO_SQUARE_TOLERANCE`] (the map
/// scales the square by 0.5). Measured: 2.2e-6. Also the coordinate error the full-query test
/// propagates through the model.
const PLANE_COORD_TOLERANCE: Tolerance = Tolerance { abs: 4e-6, rel: 0.0 };

/// Plane-point fractions, example widths. `floor` and the subtraction are exact in IEEE f32 on
/// both sides: the results must be identical (cells are compared exactly).
const PLANE_POINT_TOLERANCE: Tolerance = Tolerance { abs: 0.0, rel: 0.0 };

/// Fetched features, feature units (the fixtures' features are N(0, 1)). Tap positions and
/// weights use the same f32 operations; a driver that fuses `uv * size - 0.5` and the weighted
/// sum into FMAs moves a weight by ~1 ulp of the texel coordinate (2e-6 texels at 7 texels x
/// uv 8, 6e-5 at uv 1000) times the difference of neighbouring features (~3). Measured: 0.
const PLANE_FETCH_TOLERANCE: Tolerance = Tolerance { abs: 2e-4, rel: 1e-6 };

/// Triangle-grid weights (barycentric, unitless) and `rel` (example widths). The integer parts
/// (vertex ids, hashes) are compared exactly; the fractions go through the same f32 operations
/// on O(1) values (the far part is u32 fixed point), so a driver can differ only by fusing
/// `lo_frac + GRID_SCALE * frac.x - 2 frac.y` into an FMA: ~1 ulp of a skewed coordinate below
/// 8 (4.8e-7), passed to the weights with factor 1 and to `rel` with factor below 0.5.
/// Measured on lavapipe at cells up to 2^30 and at i32::MIN/MAX: weights bit-identical; `rel`
/// up to 1.5e-8 (1 ulp), only in its y components, which multiply by two constants in a row
/// (`HALF_SQRT3 * ds.y * INV_GRID_SCALE`): the driver appears to fold the two constants into one.
const TRIANGLE_GRID_TOLERANCE: Tolerance = Tolerance { abs: 1e-6, rel: 0.0 };

/// MLP outputs (absolute + relative). Same weights, same summation order; a driver may fuse
/// each multiply-add (one rounding instead of two): ~6e-8 relative to the running sum per
/// step, over up to 256-term sums through 3 layers of inputs N(0, 1) and He weights (sums of
/// order 1-10). Measured: 0.
const MLP_TOLERANCE: Tolerance = Tolerance { abs: 2e-5, rel: 1e-5 };

/// Full-query RGB (absolute + relative), on top of, for Triple Plane, each query's own
/// sensitivity to [`PLANE_COORD_TOLERANCE`] on its four direction-plane coordinates
/// ([`coordinate_allowance`]). What remains is the fetch and MLP rounding above. Measured:
/// NeuMIP-like 0; Triple Plane see the test output.
const QUERY_TOLERANCE: Tolerance = Tolerance { abs: 2e-5, rel: 1e-5 };

/// A direction in the fixtures: uniform polar angle with a quarter of them grazing
/// (85-90 degrees, exactly 90 included), uniform azimuth.
fn random_direction(rng: &mut Rng) -> Direction {
    let theta = match rng.below(8) {
        0 => FRAC_PI_2,
        1 => FRAC_PI_2 - rng.f32() * 0.09,
        _ => rng.f32() * FRAC_PI_2,
    };
    Direction::from_spherical(theta, (rng.f32() * 2.0 - 1.0) * PI).expect("valid angles")
}

fn dir(v: Vec3) -> Direction {
    Direction::try_new(v).expect("fixture direction")
}

/// (view, light) pairs: random, and the special cases of the convention.
fn direction_pairs(n: usize) -> (Vec<(Direction, Direction)>, Vec<String>) {
    let mut rng = Rng::new(61);
    let mut pairs = Vec::new();
    let mut labels = Vec::new();
    let mut push = |v: Direction, l: Direction, what: &str| {
        labels.push(format!("{what} view {:?} light {:?}", v.vec(), l.vec()));
        pairs.push((v, l));
    };
    push(Direction::NORMAL, Direction::NORMAL, "normal incidence");
    for k in 0..8 {
        let p = k as f32 * PI / 4.0;
        let v = dir(Vec3::new(p.cos(), p.sin(), 0.0));
        // view = -light on the horizon: h = the normal by convention.
        push(v, dir(-v.vec()), "opposite on the horizon");
        // Nearly opposite: |view + light| ~ 1e-3.
        let l = Direction::from_spherical(FRAC_PI_2, p + PI + 1e-3).unwrap();
        push(v, l, "nearly opposite");
    }
    // Mirror pairs from f32 angles, as a measured dome has them: h.xy is rounding noise, and
    // both sides take the pole rule (phi_h = the light's azimuth).
    for &[theta, phi] in btf_core::DirectionSet::ubo2003().angles().iter().skip(1) {
        let v = Direction::from_spherical(theta, phi).unwrap();
        push(v, Direction::from_spherical(theta, phi + PI).unwrap(), "dome mirror");
    }
    for _ in 0..n {
        let v = random_direction(&mut rng);
        let l = random_direction(&mut rng);
        push(v, l, "random");
        // Mirror pair: h at the pole, where phi_h is the convention's singularity.
        push(v, dir(Vec3::new(-v.vec().x, -v.vec().y, v.vec().z)), "mirror");
        push(v, v, "same");
    }
    (pairs, labels)
}

fn cpu_and_gpu(model: &NeuralModel) -> Option<(Cpu<'_>, Gpu)> {
    let gpu = btf_tests::software_gpu()?;
    Some((Cpu(model), Gpu::new(&gpu, model)))
}

/// A model with N(0, 1) planes: positional plane `u` = (width, height, channels), direction
/// planes `dirs` = (side, channels) (ignored by NeuMIP-like), the given hidden widths.
fn model(repr: Repr, u: (u32, u32, usize), dirs: (u32, usize), hidden: Vec<usize>, output: Output) -> NeuralModel {
    let cfg = NeuralConfigBuilder {
        repr,
        u_channels: u.2,
        dir_channels: dirs.1,
        dir_resolution: dirs.0,
        hidden,
        output_relu: false,
        output_softplus: false,
        parallax: false,
        pole_blend: false,
    }
    .output(output)
    .build()
    .unwrap();
    let mut m = NeuralModel::new(cfg, u.0, u.1, Vec3::new(0.3, 0.2, 0.1), 17).unwrap();
    let mut rng = Rng::new(5);
    m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
    m
}

fn small_model() -> NeuralModel {
    model(Repr::TriplePlane, (7, 5, 3), (6, 2), vec![8], Output::Linear)
}

// ---- Rusinkiewicz ----

#[test]
fn rusinkiewicz_half_diff() {
    let m = small_model();
    let Some((cpu, gpu)) = cpu_and_gpu(&m) else { return };
    let (pairs, labels) = direction_pairs(2000);
    let body = |b: &dyn Backend| b.half_diff(&pairs);
    compare("rusinkiewicz", 6, &body(&cpu), &body(&gpu)).assert_within(HALF_DIFF_TOLERANCE, &labels);
}

// ---- concentric map ----

#[test]
fn concentric_plane_coordinates() {
    let m = small_model();
    let Some((cpu, gpu)) = cpu_and_gpu(&m) else { return };
    let mut rng = Rng::new(62);
    let mut inputs = vec![(Vec3::Z, Vec2::ZERO)];
    // Branch boundaries of the inverse map (azimuths at multiples of pi/4) and the rim.
    for k in -8..=8 {
        let p = k as f32 * PI / 4.0;
        inputs.push((dir(Vec3::new(p.cos(), p.sin(), 0.0)).vec(), Vec2::new(p.cos(), p.sin()) * 0.5));
    }
    for _ in 0..4000 {
        let q = Vec2::new(rng.f32() * 3.0 - 1.5, rng.f32() * 3.0 - 1.5); // outside the disk too
        inputs.push((random_direction(&mut rng).vec(), q));
    }
    let labels: Vec<String> = inputs.iter().map(|(v, q)| format!("v {v:?} q {q:?}")).collect();
    let body = |b: &dyn Backend| b.concentric(&inputs);
    let (c, g) = (body(&cpu), body(&gpu));
    // Values 0, 1: hemisphere_to_plane(v); values 2, 3: disk_to_square(q).
    let pick = |v: &[f32], lo: usize| v.chunks(4).flat_map(|c| [c[lo], c[lo + 1]]).collect::<Vec<f32>>();
    compare("hemisphere_to_plane", 2, &pick(&c, 0), &pick(&g, 0)).assert_within(PLANE_COORD_TOLERANCE, &labels);
    compare("disk_to_square", 2, &pick(&c, 2), &pick(&g, 2)).assert_within(DISK_TO_SQUARE_TOLERANCE, &labels);
}

// ---- plane points ----

#[test]
fn plane_points_far_from_the_origin() {
    let m = small_model();
    let Some((cpu, gpu)) = cpu_and_gpu(&m) else { return };
    let mut rng = Rng::new(63);
    let far = 1 << 30;
    let mut inputs = vec![
        (PlanePoint::new(IVec2::new(far, -far), Vec2::ZERO), Vec2::new(-1e-9, 0.0)),
        (PlanePoint::new(IVec2::new(-far, far), Vec2::new(0.5, 0.999_999_94)), Vec2::new(0.0, 5.96e-8)),
    ];
    for _ in 0..2000 {
        let cell = IVec2::new(rng.below(1 << 31) as i32 - far, rng.below(1 << 31) as i32 - far);
        let p = PlanePoint::new(cell, Vec2::new(rng.f32(), rng.f32()));
        inputs.push((p, Vec2::new(rng.f32() * 6.0 - 3.0, rng.f32() * 6.0 - 3.0)));
    }
    let labels: Vec<String> = inputs.iter().map(|(p, d)| format!("{p:?} + {d:?}")).collect();
    let body = |b: &dyn Backend| b.plane_point(&inputs);
    let (c, g) = (body(&cpu), body(&gpu));
    for (i, (c, g)) in c.iter().zip(&g).enumerate() {
        assert_eq!(c.cell, g.cell, "cell of {}", labels[i]);
    }
    let frac = |v: &[PlanePoint]| v.iter().flat_map(|p| p.frac.to_array()).collect::<Vec<f32>>();
    compare("plane_point", 2, &frac(&c), &frac(&g)).assert_within(PLANE_POINT_TOLERANCE, &labels);
}

// ---- triangle grid and hashes ----

#[test]
fn triangle_grid_and_hashes_far_from_the_origin() {
    use btf_tests::parity::TRIANGLE_GRID_VALUES as N;
    let m = small_model();
    let Some((cpu, gpu)) = cpu_and_gpu(&m) else { return };
    let mut rng = Rng::new(65);
    let far = 1 << 30;
    let extreme = [0, 1, -1, far, -far, far - 1, -far - 1, i32::MAX, i32::MIN];
    // Fractions on triangle edges and cell boundaries (z = 0, f = 0, f just below 1).
    let fracs = [0.0, 0.5, 0.25, 1.0 / 3.0, 0.288_675_13, 0.999_999_94, 0.577_350_26];
    let mut inputs = Vec::new();
    for (k, &x) in extreme.iter().enumerate() {
        for &y in &extreme {
            for (j, &fx) in fracs.iter().enumerate() {
                let fy = fracs[(j + k) % fracs.len()];
                inputs.push((PlanePoint::new(IVec2::new(x, y), Vec2::new(fx, fy)), (k * 31 + j) as u32));
            }
        }
    }
    for _ in 0..4000 {
        let cell = IVec2::new(rng.below(1 << 31) as i32 - far, rng.below(1 << 31) as i32 - far);
        let seed = rng.next_u64() as u32;
        inputs.push((PlanePoint::new(cell, Vec2::new(rng.f32(), rng.f32())), seed));
    }
    inputs.push((PlanePoint::new(IVec2::new(far, far), Vec2::new(0.3, 0.7)), u32::MAX));
    let labels: Vec<String> = inputs.iter().map(|(p, s)| format!("{p:?} seed {s}")).collect();
    let body = |b: &dyn Backend| b.triangle_grid(&inputs);
    let (c, g) = (body(&cpu), body(&gpu));
    assert_eq!(c.len(), inputs.len() * N);
    assert_eq!(g.len(), c.len(), "gpu values");
    // Vertex ids (0..6), hashes (15..18) and vertex_random (18..22, exact 24-bit fractions) are
    // bit-identical.
    let exact: Vec<usize> = (0..6).chain(15..22).collect();
    for (i, (c, g)) in c.chunks(N).zip(g.chunks(N)).enumerate() {
        for &k in &exact {
            assert_eq!(
                c[k].to_bits(),
                g[k].to_bits(),
                "value {k} (ids 0..6, hashes 15..18, random 18..22) of {}",
                labels[i]
            );
        }
    }
    let fractions = |v: &[f32]| v.chunks(N).flat_map(|q| q[6..15].to_vec()).collect::<Vec<f32>>();
    compare("triangle_grid", 9, &fractions(&c), &fractions(&g)).assert_within(TRIANGLE_GRID_TOLERANCE, &labels);
}

// ---- plane fetch ----

#[test]
fn plane_fetch_wrap_clamp_and_far_cells() {
    let m = model(Repr::TriplePlane, (7, 5, 8), (6, 8), vec![8], Output::Linear);
    let Some((cpu, gpu)) = cpu_and_gpu(&m) else { return };
    let mut rng = Rng::new(64);
    let far = 1 << 30;
    let cells = [IVec2::ZERO, IVec2::new(far, far), IVec2::new(-far, far), IVec2::new(-far, -far - 1)];
    let edges = [0.0, 1.0 / 7.0, 0.5 / 7.0, 0.5, 6.5 / 7.0, 0.999_999_94, 1.0 / 5.0];
    let mut probes = Vec::new();
    for (k, &cell) in cells.iter().enumerate() {
        for &e in &edges {
            probes.push(FetchProbe {
                pos: PlanePoint::new(cell, Vec2::new(e, edges[(k + 3) % edges.len()])),
                uv_h: Vec2::new(e, 1.0 - e),
                uv_d: Vec2::new(-0.25 + e, 1.0 + e),
                uv_wrap: Vec2::new(e - 3.0, e + 5.0),
            });
        }
    }
    for i in 0..4000 {
        let cell = cells[i % cells.len()];
        let u = |rng: &mut Rng, lo: f32, hi: f32| Vec2::new(lo + rng.f32() * (hi - lo), lo + rng.f32() * (hi - lo));
        probes.push(FetchProbe {
            pos: PlanePoint::new(cell, u(&mut rng, 0.0, 1.0)),
            uv_h: u(&mut rng, -0.5, 1.5),
            uv_d: u(&mut rng, -0.5, 1.5),
            uv_wrap: u(&mut rng, -1000.0, 1000.0),
        });
    }
    let labels: Vec<String> = probes.iter().map(|p| format!("{p:?}")).collect();
    let body = |b: &dyn Backend| b.plane_fetch(&probes);
    let (c, g) = (body(&cpu), body(&gpu));
    compare("plane_fetch", 2 * 8 + 2 * 8, &c, &g).assert_within(PLANE_FETCH_TOLERANCE, &labels);
    // The tiled fetch ignores the cell: the same fraction at 2^30 gives the origin's features.
    let stride = 32;
    for (i, p) in probes.iter().enumerate().filter(|(_, p)| p.pos.cell != IVec2::ZERO).take(64) {
        let origin = FetchProbe { pos: PlanePoint { cell: IVec2::ZERO, frac: p.pos.frac }, ..*p };
        let at_origin = gpu.plane_fetch(&[origin]);
        assert_eq!(&g[i * stride..i * stride + 8], &at_origin[..8], "f_U at {:?} vs the origin", p.pos);
    }
}

// ---- MLP ----

#[test]
fn mlp_every_width_shape() {
    // Default (24 -> 32 -> 32 -> 32 -> 3, output ReLU); odd widths that leave no multiple of 4
    // or 16; the widest layers the CPU accepts (256).
    let cases = [
        model(Repr::TriplePlane, (4, 4, 8), (6, 8), vec![32, 32, 32], Output::Relu),
        model(Repr::NeuMip, (4, 4, 9), (2, 1), vec![31, 17, 7], Output::Softplus),
        model(Repr::NeuMip, (4, 4, 60), (2, 1), vec![256, 1, 256], Output::Linear),
    ];
    let Some(device) = btf_tests::software_gpu() else { return };
    for (k, m) in cases.iter().enumerate() {
        let (cpu, gpu) = (Cpu(m), Gpu::new(&device, m));
        let mut rng = Rng::new(65 + k as u64);
        let n_in = m.mlp().n_in();
        let inputs: Vec<f32> = (0..1000 * n_in).map(|_| rng.normal()).collect();
        let labels: Vec<String> = (0..1000).map(|i| format!("widths {:?} input {i}", m.mlp().widths())).collect();
        let body = |b: &dyn Backend| b.mlp(&inputs);
        compare(&format!("mlp_{k}"), 3, &body(&cpu), &body(&gpu)).assert_within(MLP_TOLERANCE, &labels);
    }
}

// ---- full query ----

/// A `width` x `height` image of queries: positions sweep 2.5 example widths across the image
/// from a cell that changes every 8 rows (0, +-2^30, ...), directions are random per pixel
/// (a quarter grazing).
fn query_image(width: u32, height: u32, seed: u64) -> Vec<Query> {
    let mut rng = Rng::new(seed);
    let far = 1 << 30;
    let cells = [IVec2::ZERO, IVec2::new(far, -far), IVec2::new(-far, far), IVec2::new(12345, -678)];
    let mut q = Vec::new();
    for y in 0..height {
        for x in 0..width {
            let cell = cells[(y / 8) as usize % cells.len()];
            let uv = Vec2::new(x as f32 + 0.5, y as f32 + 0.5) / width as f32 * 2.5;
            let mut query =
                Query::new(PlanePoint::new(cell, uv), random_direction(&mut rng), random_direction(&mut rng));
            query.footprint = 1.0 / width as f32;
            q.push(query);
        }
    }
    q
}

/// `NeuralModel::eval_one` of a Triple Plane model at a given direction code, from btf-core's
/// public pieces (checked to equal `eval_one` at the query's own code).
fn eval_with_code(m: &NeuralModel, q: &Query, code: DirectionCode) -> Vec3 {
    let (cu, cd) = (m.config().u_channels(), m.config().dir_channels());
    let (ph, pd) = (m.plane_h().unwrap(), m.plane_d().unwrap());
    let mut input = vec![0.0; m.config().mlp_inputs()];
    m.positional_features(&TiledPlane(m.plane_u()), q, &mut input[..cu]);
    ph.fetch(&ph.taps(code.a, Addressing::Clamp), &mut input[cu..cu + cd]);
    pd.fetch(&pd.taps(code.b, Addressing::Clamp), &mut input[cu + cd..]);
    if let Some(r) = m.ring_d().filter(|_| code.ring.x > 0.0) {
        let t = r.taps(Vec2::new(code.ring.y, 0.5), Addressing::Clamp);
        btf_core::model::neural::pole::blend_ring(r, &t, code.ring.x, &mut input[cu + cd..]);
    }
    let o = m.mlp().eval_one(&input);
    Vec3::new(o[0], o[1], o[2])
}

/// Per RGB value of each query: how far the output can move when each of the four plane
/// coordinates of h and d is off by [`PLANE_COORD_TOLERANCE`] (the concentric map's bound):
/// sum over the coordinates of the larger one-sided change, so a ReLU kink within the step
/// counts too.
fn coordinate_allowance(m: &NeuralModel, queries: &[Query]) -> Vec<f32> {
    let step = PLANE_COORD_TOLERANCE.abs;
    let mut out = Vec::with_capacity(3 * queries.len());
    for q in queries {
        let code = m.direction_code(q.view, q.light);
        let base = eval_with_code(m, q, code);
        assert_eq!(base, m.eval_one(q), "eval_with_code reproduces eval_one");
        let mut allowance = Vec3::ZERO;
        for k in 0..4 {
            let mut worst = Vec3::ZERO;
            for sign in [-1.0, 1.0] {
                let mut c = code;
                let d = sign * step;
                match k {
                    0 => c.a.x += d,
                    1 => c.a.y += d,
                    2 => c.b.x += d,
                    _ => c.b.y += d,
                }
                worst = worst.max((eval_with_code(m, q, c) - base).abs());
            }
            allowance += worst;
        }
        out.extend(allowance.to_array());
    }
    out
}

fn check_query_parity(stage: &str, m: &NeuralModel) {
    let (w, h) = (64, 48);
    check_query_parity_on(stage, m, &query_image(w, h, 66), w, h);
}

fn check_query_parity_on(stage: &str, m: &NeuralModel, queries: &[Query], w: u32, h: u32) {
    let Some((cpu, gpu)) = cpu_and_gpu(m) else { return };
    let queries = queries.to_vec();
    let body = |b: &dyn Backend| b.eval(&queries);
    let (c, g) = (body(&cpu), body(&gpu));
    assert!(c.iter().any(|v| v.max_element() > 0.0), "{stage}: a fixture whose outputs are all zero tests nothing");
    let allowance = match m.config().repr() {
        Repr::TriplePlane => coordinate_allowance(m, &queries),
        _ => vec![0.0; 3 * queries.len()],
    };
    compare_rgb(stage, &c, &g).with_allowance(allowance.clone()).assert_within_image(QUERY_TOLERANCE, w, h);
    // The CPU's batched (SIMD) path agrees with its scalar twin within the same tolerance and
    // allowance: blocked FMA kernels (rounding only), and the block encoder's concentric map
    // (`model/neural/simd.rs`: a polynomial atan, within 7e-7 of a plane coordinate, inside
    // PLANE_COORD_TOLERANCE).
    let mut batch = vec![Vec3::ZERO; queries.len()];
    m.eval_batch(&queries, &mut batch);
    compare_rgb(&format!("{stage}_cpu_batch"), &c, &batch).with_allowance(allowance).assert_within_image(
        QUERY_TOLERANCE,
        w,
        h,
    );
}

#[test]
fn query_triple_plane() {
    // The default shape: 8 + 8 + 8 -> 32 -> 32 -> 32 -> 3, 32 x 32 direction planes.
    let m = model(Repr::TriplePlane, (48, 40, 8), (32, 8), vec![32, 32, 32], Output::Relu);
    check_query_parity("query_triple_plane", &m);
}

/// The parallax offset (second positional fetch at the height-moved position) on both sides:
/// heights of N(0, 4) texels moved up to 4x by grazing views, across far cells.
#[test]
fn query_triple_plane_with_parallax() {
    let m = model(Repr::TriplePlane, (48, 40, 8), (32, 8), vec![32, 32, 32], Output::Relu);
    let config = m.config().to_builder().parallax(true).build().unwrap();
    let (u, h, d) = (m.plane_u().clone(), m.plane_h().cloned(), m.plane_d().cloned());
    let mut m = NeuralModel::from_parts(config, u, h, d, m.mlp().clone()).unwrap();
    // Channel 0 is the height: N(0, 1) / 8 units are N(0, 4) texels.
    m.plane_u_values_mut().iter_mut().step_by(8).for_each(|v| *v /= 8.0);
    check_query_parity("query_triple_plane_with_parallax", &m);
}

/// The pole blend (f_D toward its ring mean as theta_h -> 0): every query's view within 6
/// degrees of its light's mirror direction (the blend ends at 3.6 degrees for 32-texel planes),
/// exact mirror pairs among them.
#[test]
fn query_triple_plane_pole_blend() {
    let m = model(Repr::TriplePlane, (48, 40, 8), (32, 8), vec![32, 32, 32], Output::Softplus);
    let config = m.config().to_builder().pole_blend(true).build().unwrap();
    let (u, h, d) = (m.plane_u().clone(), m.plane_h().cloned(), m.plane_d().cloned());
    let m = NeuralModel::from_parts(config, u, h, d, m.mlp().clone()).unwrap();
    let (w, h) = (64, 48);
    let mut rng = Rng::new(67);
    let mut queries = query_image(w, h, 66);
    for (i, q) in queries.iter_mut().enumerate() {
        let l = q.light;
        let (theta, phi) = if i % 7 == 0 {
            (l.theta(), l.phi() + std::f32::consts::PI)
        } else {
            (l.theta() + 0.1 * (rng.f32() - 0.5), l.phi() + std::f32::consts::PI + 0.2 * (rng.f32() - 0.5))
        };
        q.view = Direction::from_spherical(theta.clamp(0.0, 1.5), phi).unwrap();
    }
    let blended = queries.iter().filter(|q| m.direction_code(q.view, q.light).ring.x > 0.0).count();
    assert!(blended > queries.len() / 4, "only {blended} of {} queries inside the blend", queries.len());
    check_query_parity_on("query_triple_plane_pole_blend", &m, &queries, w, h);
}

#[test]
fn query_neumip() {
    let m = model(Repr::NeuMip, (48, 40, 8), (2, 1), vec![32, 32, 32], Output::Relu);
    check_query_parity("query_neumip", &m);
}

// ---- the harness itself ----

/// A mismatch beyond the tolerance fails, names the worst input and leaves the CSV behind.
#[test]
fn a_mismatch_fails_and_writes_its_values() {
    let cpu = [0.0, 1.0, 2.0, 3.0];
    let gpu = [0.0, 1.0, 2.5, 3.0];
    let tol = Tolerance { abs: 0.1, rel: 0.0 };
    compare("harness_ok", 2, &cpu, &cpu).assert_within(tol, &[]);
    let r = std::panic::catch_unwind(|| {
        compare("harness_selftest", 2, &cpu, &gpu).assert_within(tol, &["a".into(), "b".into()])
    });
    let msg = *r.expect_err("a 0.5 error against a 0.1 tolerance must fail").downcast::<String>().unwrap();
    assert!(msg.contains("input 1") && msg.contains("values.csv"), "{msg}");
    let csv = btf_tests::output_path("parity/harness_selftest").join("values.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.lines().any(|l| l.starts_with("1,0,2e0,2.5e0") && l.contains("false")), "{text}");
}
