//! Directions on the upper hemisphere of the local shading frame, and measured direction sets.
//!
//! Frame: z is the surface normal, x the tangent (direction of increasing u), y the bitangent.
//! Spherical angles: theta is polar from +z, phi = atan2(y, x); a direction is
//! (sin t cos p, sin t sin p, cos t). Angles are radians in the API; direction-set tables and
//! command-line options use degrees where they say so.
//!
//! A [`Direction`] is validated once (finite, non-zero, not below the horizon) so that the hot
//! per-query code can take it without checks (tiny-skia's `Rect::from_ltrb` pattern).

use glam::Vec3;

use crate::error::{Error, Result};

/// How far below the horizon (in z, after normalisation) a direction may point and still be
/// accepted; it is then projected onto the horizon. Bounds float noise in directions that were
/// computed to lie exactly on the horizon (e.g. theta = pi/2 evaluated in f32 gives z ~ -4e-8).
pub const HORIZON_TOLERANCE: f32 = 1e-5;

/// A unit vector on the closed upper hemisphere (z >= 0) of the local shading frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Direction(Vec3);

impl Direction {
    /// The surface normal, (0, 0, 1).
    pub const NORMAL: Direction = Direction(Vec3::Z);

    /// Validates and normalises `v`.
    ///
    /// Errors: non-finite components, zero length, or z below `-HORIZON_TOLERANCE` after
    /// normalisation. A direction within the tolerance below the horizon is projected onto it.
    pub fn try_new(v: Vec3) -> Result<Self> {
        Self::try_new_named(v, "direction")
    }

    /// [`Direction::try_new`] with a name for the error message ("view", "light", ...).
    pub fn try_new_named(v: Vec3, what: &'static str) -> Result<Self> {
        if !v.is_finite() {
            return Err(Error::NonFiniteDirection { what, value: v.to_array() });
        }
        let len = v.length();
        if len < 1e-20 || !len.is_finite() {
            // A huge but finite vector may overflow length(); rescale first.
            let m = v.abs().max_element();
            if m > 0.0 && m.is_finite() && !len.is_finite() {
                return Self::try_new_named(v / m, what);
            }
            return Err(Error::ZeroDirection { what });
        }
        let mut u = v / len;
        if u.z < -HORIZON_TOLERANCE {
            return Err(Error::BelowHorizon { what, z: u.z });
        }
        if u.z < 0.0 {
            u.z = 0.0;
            u = u.try_normalize().ok_or(Error::ZeroDirection { what })?;
        }
        Ok(Direction(u))
    }

    /// From spherical angles in radians: theta in [0, pi/2] (polar, from the normal), any finite phi.
    pub fn from_spherical(theta: f32, phi: f32) -> Result<Self> {
        if !theta.is_finite() || !phi.is_finite() {
            return Err(Error::InvalidAngles { theta, phi, why: "not finite" });
        }
        if !(-1e-6..=std::f32::consts::FRAC_PI_2 + 1e-6).contains(&theta) {
            return Err(Error::InvalidAngles { theta, phi, why: "theta must lie in [0, pi/2]" });
        }
        let (st, ct) = theta.clamp(0.0, std::f32::consts::FRAC_PI_2).sin_cos();
        let (sp, cp) = phi.sin_cos();
        Self::try_new(Vec3::new(st * cp, st * sp, ct.max(0.0)))
    }

    /// From spherical angles in degrees.
    pub fn from_spherical_deg(theta_deg: f32, phi_deg: f32) -> Result<Self> {
        Self::from_spherical(theta_deg.to_radians(), phi_deg.to_radians())
    }

    /// The unit vector.
    #[inline]
    pub fn vec(self) -> Vec3 {
        self.0
    }

    /// Polar angle from the normal, radians in [0, pi/2]. Uses atan2, which is accurate near the
    /// pole where acos(z) loses half its digits.
    #[inline]
    pub fn theta(self) -> f32 {
        self.0.truncate().length().atan2(self.0.z)
    }

    /// Azimuth atan2(y, x), radians in (-pi, pi]; 0 for the normal.
    #[inline]
    pub fn phi(self) -> f32 {
        self.0.y.atan2(self.0.x)
    }

    /// Angle between two directions in radians (numerically stable form).
    #[inline]
    pub fn angle_to(self, other: Direction) -> f32 {
        self.0.cross(other.0).length().atan2(self.0.dot(other.0))
    }
}

impl From<Direction> for Vec3 {
    fn from(d: Direction) -> Vec3 {
        d.0
    }
}

/// One ring of a direction dome: polar angle, count, azimuth offset (degrees).
#[derive(Clone, Copy, Debug)]
struct Ring {
    theta_deg: f32,
    count: u32,
    phi_offset_deg: f32,
}

/// The UBO2014 dome: 151 directions in 10 rings.
const UBO2014_RINGS: [Ring; 10] = [
    Ring { theta_deg: 0.0, count: 1, phi_offset_deg: 0.0 },
    Ring { theta_deg: 11.0, count: 6, phi_offset_deg: 15.0 },
    Ring { theta_deg: 23.5, count: 12, phi_offset_deg: 0.0 },
    Ring { theta_deg: 30.0, count: 12, phi_offset_deg: 15.0 },
    Ring { theta_deg: 37.5, count: 12, phi_offset_deg: 0.0 },
    Ring { theta_deg: 45.0, count: 18, phi_offset_deg: 0.0 },
    Ring { theta_deg: 52.5, count: 18, phi_offset_deg: 7.5 },
    Ring { theta_deg: 60.0, count: 24, phi_offset_deg: 0.0 },
    Ring { theta_deg: 67.5, count: 24, phi_offset_deg: 7.5 },
    Ring { theta_deg: 75.0, count: 24, phi_offset_deg: 0.0 },
];

/// The UBO2003 dome: 81 directions in 6 rings at 0, 15, 30, 45, 60, 75 degrees with
/// 1, 6, 12, 18, 20, 24 directions, azimuths evenly spaced from 0. (The archives' file names
/// carry the exact angles; the readers use those, this table is for generating data.)
const UBO2003_RINGS: [Ring; 6] = [
    Ring { theta_deg: 0.0, count: 1, phi_offset_deg: 0.0 },
    Ring { theta_deg: 15.0, count: 6, phi_offset_deg: 0.0 },
    Ring { theta_deg: 30.0, count: 12, phi_offset_deg: 0.0 },
    Ring { theta_deg: 45.0, count: 18, phi_offset_deg: 0.0 },
    Ring { theta_deg: 60.0, count: 20, phi_offset_deg: 0.0 },
    Ring { theta_deg: 75.0, count: 24, phi_offset_deg: 0.0 },
];

/// An ordered list of measured directions, with the spherical angles they were given in.
#[derive(Clone, Debug, PartialEq)]
pub struct DirectionSet {
    name: String,
    dirs: Vec<Direction>,
    /// (theta, phi) in radians, as given (phi not normalised).
    angles: Vec<[f32; 2]>,
}

/// Names accepted by [`DirectionSet::by_name`].
pub const DIRECTION_SET_NAMES: [&str; 2] = ["ubo151", "ubo81"];

/// A built-in dome of measured directions (views and lights alike).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Dome {
    /// UBO2014's 151 directions (up to 75 degrees from the normal).
    #[cfg_attr(feature = "clap", value(alias = "ubo2014"))]
    Ubo151,
    /// UBO2003's 81 directions (up to 75 degrees from the normal).
    #[cfg_attr(feature = "clap", value(alias = "ubo2003"))]
    Ubo81,
}

impl Dome {
    /// The name (`ubo151`, `ubo81`).
    pub fn name(self) -> &'static str {
        match self {
            Dome::Ubo151 => "ubo151",
            Dome::Ubo81 => "ubo81",
        }
    }

    /// The dome called `name` (`ubo151` / `ubo2014`, `ubo81` / `ubo2003`).
    pub fn by_name(name: &str) -> Result<Dome> {
        match name.trim() {
            "ubo151" | "ubo2014" => Ok(Dome::Ubo151),
            "ubo81" | "ubo2003" => Ok(Dome::Ubo81),
            _ => Err(Error::UnknownName {
                kind: "direction set",
                name: name.to_string(),
                known: DIRECTION_SET_NAMES.join(", "),
            }),
        }
    }
}

impl DirectionSet {
    fn from_rings(name: &str, rings: &[Ring]) -> Self {
        let mut angles = Vec::new();
        for r in rings {
            for i in 0..r.count {
                let phi = r.phi_offset_deg + 360.0 * i as f32 / r.count as f32;
                angles.push([r.theta_deg.to_radians(), phi.to_radians()]);
            }
        }
        Self::from_angles(name, angles).expect("invariant: built-in domes are valid")
    }

    /// The UBO2014 151-direction dome, used for both views and lights.
    pub fn ubo2014() -> Self {
        Self::from_rings("ubo151", &UBO2014_RINGS)
    }

    /// The UBO2003 81-direction dome.
    pub fn ubo2003() -> Self {
        Self::from_rings("ubo81", &UBO2003_RINGS)
    }

    /// A built-in set by name: `ubo151` or `ubo81`.
    pub fn by_name(name: &str) -> Result<Self> {
        Ok(Self::dome(Dome::by_name(name)?))
    }

    /// A built-in dome.
    pub fn dome(dome: Dome) -> Self {
        match dome {
            Dome::Ubo151 => Self::ubo2014(),
            Dome::Ubo81 => Self::ubo2003(),
        }
    }

    /// An explicit list of (theta, phi) pairs in radians. Errors on an empty list or an invalid pair.
    pub fn from_angles(name: &str, angles: Vec<[f32; 2]>) -> Result<Self> {
        if angles.is_empty() {
            return Err(Error::InvalidSize(format!("direction set '{name}' is empty")));
        }
        let dirs = angles.iter().map(|&[t, p]| Direction::from_spherical(t, p)).collect::<Result<Vec<_>>>()?;
        Ok(Self { name: name.to_string(), dirs, angles })
    }

    /// An explicit list of directions; angles are derived from the vectors.
    pub fn from_directions(name: &str, dirs: Vec<Direction>) -> Result<Self> {
        if dirs.is_empty() {
            return Err(Error::InvalidSize(format!("direction set '{name}' is empty")));
        }
        let angles = dirs.iter().map(|d| [d.theta(), d.phi()]).collect();
        Ok(Self { name: name.to_string(), dirs, angles })
    }

    /// The set's name (`ubo151`, `ubo81`, or what the file or caller gave).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of directions.
    pub fn len(&self) -> usize {
        self.dirs.len()
    }

    /// Never true for a constructed set; present for API symmetry.
    pub fn is_empty(&self) -> bool {
        self.dirs.is_empty()
    }

    /// The directions in order.
    pub fn directions(&self) -> &[Direction] {
        &self.dirs
    }

    /// Direction `i`.
    pub fn get(&self, i: usize) -> Option<Direction> {
        self.dirs.get(i).copied()
    }

    /// (theta, phi) in radians of every direction, as given.
    pub fn angles(&self) -> &[[f32; 2]] {
        &self.angles
    }

    /// Index of the measured direction nearest to `d` (by angle).
    pub fn nearest(&self, d: Direction) -> usize {
        let mut best = (0, f32::MAX);
        for (i, m) in self.dirs.iter().enumerate() {
            let c = -m.vec().dot(d.vec());
            if c < best.1 {
                best = (i, c);
            }
        }
        best.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dome_sizes() {
        assert_eq!(DirectionSet::ubo2014().len(), 151);
        assert_eq!(DirectionSet::ubo2003().len(), 81);
    }

    #[test]
    fn spherical_round_trip() {
        for &(t, p) in &[(0.3f32, 1.0f32), (1.2, -2.5), (0.0, 0.0), (std::f32::consts::FRAC_PI_2, 3.0)] {
            let d = Direction::from_spherical(t, p).unwrap();
            assert!((d.vec().length() - 1.0).abs() < 1e-6);
            assert!((d.theta() - t).abs() < 1e-6, "theta {} vs {t}", d.theta());
            if t > 0.0 {
                let dp = (d.phi() - p).rem_euclid(std::f32::consts::TAU);
                let wrapped = dp.min(std::f32::consts::TAU - dp);
                assert!(wrapped < 1e-5, "phi {} vs {p}", d.phi());
            }
        }
    }

    #[test]
    fn rejects_bad_directions() {
        assert!(matches!(Direction::try_new(Vec3::new(f32::NAN, 0.0, 1.0)), Err(Error::NonFiniteDirection { .. })));
        assert!(matches!(Direction::try_new(Vec3::ZERO), Err(Error::ZeroDirection { .. })));
        assert!(matches!(Direction::try_new(Vec3::new(0.0, 0.6, -0.8)), Err(Error::BelowHorizon { .. })));
        assert!(Direction::from_spherical(2.0, 0.0).is_err());
        assert!(Direction::from_spherical(f32::INFINITY, 0.0).is_err());
        // Huge but finite vectors are normalised, not rejected.
        assert!(Direction::try_new(Vec3::new(3e38, 3e38, 3e38)).is_ok());
        // Within tolerance below the horizon: projected onto it.
        let d = Direction::try_new(Vec3::new(1.0, 0.0, -1e-7)).unwrap();
        assert_eq!(d.vec().z, 0.0);
    }

    #[test]
    fn unknown_set_names_known_ones() {
        let e = DirectionSet::by_name("ubo999").unwrap_err().to_string();
        assert!(e.contains("ubo151") && e.contains("ubo81"), "{e}");
    }
}
