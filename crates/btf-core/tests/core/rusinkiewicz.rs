//! Rusinkiewicz coordinates: round trip over 10^6 seeded random pairs, an independent formulation,
//! ranges, and the degenerate cases.

use btf_core::rusinkiewicz::{from_half_diff, half_diff};
use btf_core::{Direction, DirectionSet};
use glam::Vec3;

/// SplitMix64: a seeded generator, no wall-clock randomness.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    /// Uniform on the upper hemisphere, with 1 in 16 exactly on the horizon and 1 in 16 at the pole.
    fn direction(&mut self) -> Direction {
        let kind = self.next_u64() % 16;
        let z = match kind {
            0 => 0.0,
            1 => 1.0,
            _ => self.f32(),
        };
        let phi = self.f32() * std::f32::consts::TAU;
        let r = (1.0 - z * z).max(0.0).sqrt();
        Direction::try_new(Vec3::new(r * phi.cos(), r * phi.sin(), z)).unwrap()
    }
}

/// Maximum component error of (view, light) after (h, d) and back, unit vectors, away from
/// cancellation: a few f32 ulps per rotation (4 rotations, each ~2 ulp = 2.4e-7) and the
/// reflection.
const ROUND_TRIP_MAX_ERROR: f32 = 4e-6;

/// When view ~ -light (both near the horizon), normalising the short sum view + light amplifies
/// its rounding error by 1 / |view + light|: the bound grows as this constant (unit-vector error
/// times |view + light|) over |view + light|. Measured worst product here: about 1.1e-7.
const CANCELLATION_ERROR: f32 = 1e-6;

/// Agreement of the production transform with the explicit-frame formulation, per component.
/// Both are a handful of f32 operations on unit vectors: a few ulps.
const FORMULATION_MAX_ERROR: f32 = 2e-6;

#[test]
fn round_trip_million_pairs() {
    let mut rng = Rng(0x5EED);
    let mut worst = 0.0f32;
    let n = 1_000_000;
    for _ in 0..n {
        let v = rng.direction();
        let l = rng.direction();
        if (v.vec() + l.vec()).length() < 1e-3 {
            continue; // view ~ -light: h undefined, covered by its own test
        }
        let hd = half_diff(v, l);
        assert!(hd.half.is_finite() && hd.diff.is_finite());
        let (v2, l2) = from_half_diff(hd.half, hd.diff);
        let e = (v2 - v.vec()).abs().max_element().max((l2 - l.vec()).abs().max_element());
        worst = worst.max(e);
        let bound = ROUND_TRIP_MAX_ERROR.max(CANCELLATION_ERROR / (v.vec() + l.vec()).length());
        assert!(
            e <= bound,
            "round trip error {e} > {bound} for view {:?} light {:?}: got {v2:?} {l2:?}",
            v.vec(),
            l.vec()
        );
    }
    println!("worst round-trip error over {n} pairs: {worst:e}");
}

#[test]
fn ranges_and_invariants() {
    let mut rng = Rng(7);
    for _ in 0..100_000 {
        let (v, l) = (rng.direction(), rng.direction());
        let hd = half_diff(v, l);
        let a = hd.angles();
        assert!((0.0..=std::f32::consts::FRAC_PI_2 + 1e-6).contains(&a.theta_d), "theta_d {}", a.theta_d);
        assert!((0.0..=std::f32::consts::FRAC_PI_2 + 1e-6).contains(&a.theta_h), "theta_h {}", a.theta_h);
        assert!(hd.diff.z >= -1e-6);
        assert!((hd.half.length() - 1.0).abs() < 1e-5 && (hd.diff.length() - 1.0).abs() < 1e-5);
        // d.z = h . light = cos(theta_d).
        assert!((hd.diff.z - hd.half.dot(l.vec())).abs() < 2e-6);
    }
}

/// An independent formulation: d is light expressed in the frame (t, b, h) obtained by rotating
/// the standard frame by Rz(phi_h) Ry(theta_h), written with explicit angles (acos-free atan2).
#[test]
fn agrees_with_explicit_frame() {
    let mut rng = Rng(11);
    for _ in 0..100_000 {
        let (v, l) = (rng.direction(), rng.direction());
        let sum = v.vec() + l.vec();
        if sum.length() < 1e-3 {
            continue;
        }
        let h = sum.normalize();
        let theta_h = (h.x * h.x + h.y * h.y).sqrt().atan2(h.z);
        let phi_h = h.y.atan2(h.x);
        let (st, ct) = theta_h.sin_cos();
        let (sp, cp) = phi_h.sin_cos();
        let t = Vec3::new(ct * cp, ct * sp, -st);
        let b = Vec3::new(-sp, cp, 0.0);
        let n = Vec3::new(st * cp, st * sp, ct);
        let d_ref = Vec3::new(l.vec().dot(t), l.vec().dot(b), l.vec().dot(n));
        let hd = half_diff(v, l);
        let e = (hd.diff - d_ref).abs().max_element().max((hd.half - n).abs().max_element());
        assert!(e <= FORMULATION_MAX_ERROR, "error {e} > {FORMULATION_MAX_ERROR}: {:?} vs {d_ref:?}", hd.diff);
    }
}

/// d = (sin theta_l, 0, cos theta_l) for mirror pairs to within this, per component: the pole
/// rule's rotations leave the rounding of h (a few 1e-7) and of the light's azimuth.
const MIRROR_DIFF_MAX_ERROR: f32 = 1e-5;

/// Where the pole rule puts a mirror pair's d: the light turned to azimuth 0.
fn pole_diff(light: Vec3) -> Vec3 {
    Vec3::new(light.truncate().length(), 0.0, light.z)
}

/// The mirror configuration: h = the normal, where phi_h is the parametrisation's own singularity.
/// Within rounding of the pole phi_h is the light's azimuth, so d = (sin theta_l, 0, cos theta_l):
/// defined, not float noise (which put a measured dome's mirror pairs at random points of the
/// difference plane).
#[test]
fn mirror_configuration() {
    let v = Direction::from_spherical_deg(45.0, 30.0).unwrap();
    let l = Direction::from_spherical_deg(45.0, 210.0).unwrap();
    let hd = half_diff(v, l);
    assert!((hd.half - Vec3::Z).length() < 1e-6);
    assert!((hd.angles().theta_d - 45f32.to_radians()).abs() < 1e-5);
    assert!((hd.diff - pole_diff(l.vec())).abs().max_element() < MIRROR_DIFF_MAX_ERROR, "{:?}", hd.diff);
    // Exactly on the pole, the same.
    let v = Direction::try_new(Vec3::new(0.0, 0.6, 0.8)).unwrap();
    let l = Direction::try_new(Vec3::new(0.0, -0.6, 0.8)).unwrap();
    let hd = half_diff(v, l);
    assert_eq!(hd.half, Vec3::Z);
    assert!((hd.diff - Vec3::new(0.6, 0.0, 0.8)).length() < 1e-6, "{:?}", hd.diff);
    // view = light at the pole: d = the normal.
    let hd = half_diff(Direction::NORMAL, Direction::NORMAL);
    assert!(hd.angles().theta_d < 1e-6);
    // view = light elsewhere: d = the normal (theta_d = 0).
    let hd = half_diff(v, v);
    assert!(hd.angles().theta_d < 1e-3);
}

/// Every exact mirror pair of the measured domes (built from f32 angles, so h.xy is rounding
/// noise) lands on the pole rule's point, whatever its azimuth; from (h, d) it comes back turned
/// to azimuth 0.
#[test]
fn dome_mirror_pairs_meet_at_one_point_per_theta() {
    for set in [DirectionSet::ubo2003(), DirectionSet::ubo2014()] {
        let dirs: Vec<Direction> = (0..set.len()).map(|i| set.get(i).unwrap()).collect();
        let mut mirrors = 0;
        for &v in &dirs {
            for &l in &dirs {
                let (a, b) = (v.vec(), l.vec());
                if (a.z - b.z).abs() > 1e-6 || (a.truncate() + b.truncate()).length() > 1e-5 || a.z > 0.999 {
                    continue;
                }
                mirrors += 1;
                let hd = half_diff(v, l);
                let e = (hd.diff - pole_diff(b)).abs().max_element();
                assert!(e <= MIRROR_DIFF_MAX_ERROR, "{}: view {a:?} light {b:?}: d {:?}", set.name(), hd.diff);
                let (v2, l2) = from_half_diff(hd.half, hd.diff);
                let turned = (Vec3::new(-pole_diff(a).x, 0.0, a.z), pole_diff(b));
                assert!(
                    (v2 - turned.0).abs().max_element() <= ROUND_TRIP_MAX_ERROR
                        && (l2 - turned.1).abs().max_element() <= ROUND_TRIP_MAX_ERROR,
                    "{v2:?} {l2:?}"
                );
            }
        }
        // Every direction but the pole has its mirror in these domes.
        assert_eq!(mirrors, set.len() - 1, "{}", set.name());
    }
}

#[test]
fn grazing_and_degenerate_inputs_never_give_nan() {
    let horizon: Vec<Direction> = (0..64)
        .map(|i| {
            let phi = i as f32 / 64.0 * std::f32::consts::TAU;
            Direction::try_new(Vec3::new(phi.cos(), phi.sin(), 0.0)).unwrap()
        })
        .collect();
    for &v in &horizon {
        for &l in &horizon {
            let hd = half_diff(v, l);
            assert!(hd.half.is_finite() && hd.diff.is_finite(), "{v:?} {l:?}");
            assert!(hd.half.z >= 0.0 && hd.diff.z >= -1e-6);
        }
    }
    // NaN and below-horizon inputs are rejected before they reach the transform.
    assert!(Direction::try_new(Vec3::new(0.0, f32::NAN, 1.0)).is_err());
    assert!(Direction::try_new(Vec3::new(0.0, 0.3, -0.5)).is_err());
}
