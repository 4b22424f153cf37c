//! Parsers of the command line's values (each in one place): directions, sizes, plane points,
//! durations, and `--method` with `none`. Every range a value must lie in is checked by the
//! library type it becomes; these only turn text into numbers and say what was expected.

use btf_core::Direction;
use btf_core::image::MAX_IMAGE_SIDE;
use btf_core::position::PlanePoint;
use btf_core::synth::SynthMethod;
use clap::ValueEnum;
use clap::builder::PossibleValue;
use glam::DVec2;

/// Parses "THETA,PHI" in degrees into a validated direction.
pub(crate) fn parse_angles(s: &str) -> Result<Direction, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!("'{s}': expected THETA,PHI in degrees, e.g. 30,90"));
    }
    let t: f32 = parts[0].parse().map_err(|_| format!("'{}' is not a number", parts[0]))?;
    let p: f32 = parts[1].parse().map_err(|_| format!("'{}' is not a number", parts[1]))?;
    Direction::from_spherical_deg(t, p).map_err(|e| e.to_string())
}

/// Parses a linear exposure: finite and above 0 (`Tonemap::new`'s rule, so a bad value is
/// refused before any work).
pub(crate) fn parse_exposure(s: &str) -> Result<f32, String> {
    let e: f32 = s.trim().parse().map_err(|_| format!("'{s}' is not a number"))?;
    btf_core::image::Tonemap::new(e).map(|t| t.exposure).map_err(|e| e.to_string())
}

/// Parses "WxH" in pixels (each side 1..=MAX_IMAGE_SIDE; what a command can afford in pixels
/// is checked where the size is used).
pub(crate) fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("'{s}': expected WxH, e.g. 512x512"))?;
    let p = |v: &str| -> Result<u32, String> {
        let n: u32 = v.trim().parse().map_err(|_| format!("'{v}' is not a pixel count"))?;
        if n == 0 || n > MAX_IMAGE_SIDE {
            return Err(format!("{n} pixels: each side must be 1..={MAX_IMAGE_SIDE}"));
        }
        Ok(n)
    };
    Ok((p(w)?, p(h)?))
}

/// Parses "U,V", a synthesis period in whole example widths (0 = not periodic along that axis).
pub(crate) fn parse_period(s: &str) -> Result<btf_core::synth::Period, String> {
    let (u, v) = s.split_once(',').ok_or_else(|| format!("'{s}': expected U,V in whole example widths, e.g. 15,0"))?;
    let p = |x: &str| -> Result<u32, String> {
        x.trim().parse().map_err(|_| format!("'{x}' is not a whole number of example widths (0 = not periodic)"))
    };
    btf_core::synth::Period::new(p(u)?, p(v)?).map_err(|e| e.to_string())
}

/// Parses "X,Y" in example widths into an exact plane point (|X|, |Y| < 2^30).
pub(crate) fn parse_at(s: &str) -> Result<PlanePoint, String> {
    let (x, y) = s.split_once(',').ok_or_else(|| format!("'{s}': expected X,Y in example widths, e.g. 0,0"))?;
    let p = |v: &str| -> Result<f64, String> {
        let n: f64 = v.trim().parse().map_err(|_| format!("'{v}' is not a number"))?;
        if !n.is_finite() || n.abs() >= (1u64 << 30) as f64 {
            return Err(format!("{v}: positions must be finite and within +-2^30 example widths"));
        }
        Ok(n)
    };
    Ok(PlanePoint::from_f64(DVec2::new(p(x)?, p(y)?)))
}

/// The longest wall-clock budget accepted: a year, in seconds.
pub(crate) const MAX_DURATION_S: f64 = 365.0 * 24.0 * 3600.0;

/// Parses "90", "90s", "5m", "1h" into seconds (positive, at most a year).
pub(crate) fn parse_duration(s: &str) -> Result<f64, String> {
    let (num, mult) = match s.chars().last() {
        Some('s') => (&s[..s.len() - 1], 1.0),
        Some('m') => (&s[..s.len() - 1], 60.0),
        Some('h') => (&s[..s.len() - 1], 3600.0),
        _ => (s, 1.0),
    };
    let v: f64 = num.trim().parse().map_err(|_| format!("'{s}' is not a duration (e.g. 90s, 5m, 1h)"))?;
    let secs = v * mult;
    if !(secs > 0.0 && secs.is_finite()) {
        return Err(format!("'{s}': the duration must be positive"));
    }
    if secs > MAX_DURATION_S {
        return Err(format!("'{s}': at most a year (365 days)"));
    }
    Ok(secs)
}

/// Layer widths, one value on the command line ("32,32,32").
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Widths(pub(crate) Vec<usize>);

/// Parses a comma-separated list of layer widths.
pub(crate) fn parse_widths(s: &str) -> Result<Widths, String> {
    s.split(',')
        .map(|w| w.trim().parse::<usize>().map_err(|_| format!("'{w}' is not a width")))
        .collect::<Result<_, _>>()
        .map(Widths)
}

/// `--method` of the renderer and viewer: `none` (the model's f_U tiled) or a synthesis method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct MethodOrNone(pub(crate) Option<SynthMethod>);

impl ValueEnum for MethodOrNone {
    fn value_variants<'a>() -> &'a [Self] {
        const ALL: [MethodOrNone; 6] = [
            MethodOrNone(None),
            MethodOrNone(Some(SynthMethod::Tiling)),
            MethodOrNone(Some(SynthMethod::Linear)),
            MethodOrNone(Some(SynthMethod::Histogram)),
            MethodOrNone(Some(SynthMethod::Hex)),
            MethodOrNone(Some(SynthMethod::Quilt)),
        ];
        &ALL
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(match self.0 {
            None => PossibleValue::new("none").help("the model's positional plane tiled, no synthesis"),
            Some(m) => PossibleValue::new(m.name()).help(m.description()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_are_bounded() {
        assert_eq!(parse_duration("90s").unwrap(), 90.0);
        assert_eq!(parse_duration("2m").unwrap(), 120.0);
        for bad in ["0", "-1s", "nan", "1e20s", "inf", "x"] {
            assert!(parse_duration(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn sizes_and_points_parse() {
        assert_eq!(parse_size("640x480").unwrap(), (640, 480));
        assert!(parse_size("0x4").is_err() && parse_size("4").is_err() && parse_size("99999x4").is_err());
        assert!(parse_at("1e7,-3").is_ok() && parse_at("1e10,0").is_err());
        assert_eq!(parse_widths("32, 64").unwrap(), Widths(vec![32, 64]));
        assert_eq!(MethodOrNone::from_str("none", false).unwrap(), MethodOrNone(None));
        assert_eq!(MethodOrNone::from_str("hex", false).unwrap(), MethodOrNone(Some(SynthMethod::Hex)));
    }
}
