//! Whether a data set's directions and its texel grid agree on the local frame, measured from
//! the data itself.
//!
//! The library's frame has x along increasing columns and y along increasing rows (see
//! `docs/FORMATS.md`, "Conventions, in words"). A file format fixes the rows' order and the
//! azimuth's origin and sense by convention, and a wrong guess about either makes the data a
//! mirror image in one of the two: the positions seen from a tilted view then move the other way
//! along one axis than the directions say. Nothing else notices (a model learns the mirror image
//! as happily as the original), but the parallax offset and every render under a light do.
//!
//! Relief shows it: a feature above the reference plane is seen shifted when the view tilts,
//! along the view's azimuth on both axes in a consistent frame. [`check_frame`] compares the
//! slice seen from a view tilted towards +x, -x, +y and -y (the dome's directions nearest to
//! [`TILT_DEG`] from the normal at azimuths 0, 180, 90 and 270 degrees) with the slice seen from
//! the normal, all under the light nearest the normal, by normalized cross-correlation of their
//! luminance over integer shifts (refined to a fraction of a texel by a parabola). The shifts of
//! opposite views are differenced, so whatever both share (a rectification offset) cancels. In
//! a consistent frame the x-tilt moves the texture along columns and the y-tilt along rows, by
//! the same sign; opposite signs mean a mirrored axis. A flat material shows no shift and the
//! check says so rather than guess.

use glam::Vec2;
use serde::Serialize;

use crate::direction::Direction;
use crate::error::{Error, Result};
use crate::samples::SampleSource;

/// The polar angle of the tilted views, degrees (the nearest measured ones are used).
pub const TILT_DEG: f32 = 60.0;
/// Below this shift (texels, along the tilt) the texture does not move measurably.
pub const MIN_SHIFT_TEXELS: f32 = 0.3;
/// The largest shift searched, texels (the search also stays within a quarter of the side).
pub const MAX_SEARCH_TEXELS: i32 = 12;

/// What the check concluded.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "verdict", content = "why")]
pub enum FrameVerdict {
    /// Tilting the view towards +x and towards +y moves the texture the same way along columns
    /// and rows: directions and grid agree.
    Agrees,
    /// One axis moves against the other: the grid is a mirror image of the directions' frame (a
    /// row order or an azimuth sense that differs from what the reader assumed).
    Mirrored,
    /// No conclusion, and why (a flat material, a shift across the tilt, too small an example).
    Inconclusive(String),
}

/// The measured shifts and the verdict.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameCheck {
    /// The tilted views' polar angle, degrees (measured directions nearest [`TILT_DEG`]).
    pub tilt_deg: f32,
    /// The texture's shift (columns, rows) in texels per unit of tan(tilt), for a view tilted
    /// towards +x (half the difference between the +x and -x views).
    pub shift_x: [f32; 2],
    /// The same for a view tilted towards +y.
    pub shift_y: [f32; 2],
    /// The conclusion.
    pub verdict: FrameVerdict,
}

impl std::fmt::Display for FrameCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "frame check (views tilted {:.0} degrees, light nearest the normal):", self.tilt_deg)?;
        writeln!(
            f,
            "  view towards +x moves the texture by ({:+.2}, {:+.2}) texels (columns, rows) per unit tan(tilt)",
            self.shift_x[0], self.shift_x[1]
        )?;
        writeln!(
            f,
            "  view towards +y moves the texture by ({:+.2}, {:+.2}) texels (columns, rows) per unit tan(tilt)",
            self.shift_y[0], self.shift_y[1]
        )?;
        match &self.verdict {
            FrameVerdict::Agrees => writeln!(f, "  agrees: the directions' frame and the texel grid are consistent"),
            FrameVerdict::Mirrored => writeln!(
                f,
                "  MIRRORED: one axis of the texel grid runs against the directions' frame; the parallax offset and \
                 renders under a light would be wrong for this file (please report it with the file's name)"
            ),
            FrameVerdict::Inconclusive(why) => writeln!(f, "  inconclusive: {why}"),
        }
    }
}

/// The luminance of slice (view, light), row-major.
fn luminance(src: &dyn SampleSource, view: usize, light: usize) -> Vec<f32> {
    let (w, h) = (src.width(), src.height());
    let mut out = Vec::with_capacity(w as usize * h as usize);
    for y in 0..h {
        for x in 0..w {
            let c = src.sample(view, light, x, y);
            out.push((c.x + c.y + c.z) / 3.0);
        }
    }
    out
}

/// Normalized cross-correlation of `a(x, y)` with `b(x + dx, y + dy)` over the window that
/// stays `margin` texels inside both.
fn ncc(a: &[f32], b: &[f32], w: usize, h: usize, margin: usize, dx: i32, dy: i32) -> f64 {
    let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut n) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for y in margin..h - margin {
        for x in margin..w - margin {
            let va = a[y * w + x] as f64;
            let vb = b[(y as i32 + dy) as usize * w + (x as i32 + dx) as usize] as f64;
            sa += va;
            sb += vb;
            saa += va * va;
            sbb += vb * vb;
            sab += va * vb;
            n += 1.0;
        }
    }
    let cov = sab / n - sa / n * sb / n;
    let var = (saa / n - (sa / n).powi(2)) * (sbb / n - (sb / n).powi(2));
    if var > 0.0 { cov / var.sqrt() } else { 0.0 }
}

/// The shift (dx, dy) maximising the correlation of `a(p)` with `b(p + shift)`, refined by a
/// parabola per axis.
fn best_shift(a: &[f32], b: &[f32], w: usize, h: usize, r: i32) -> Vec2 {
    let margin = r as usize + 1;
    let mut best = (f64::MIN, 0i32, 0i32);
    for dy in -r..=r {
        for dx in -r..=r {
            let c = ncc(a, b, w, h, margin, dx, dy);
            if c > best.0 {
                best = (c, dx, dy);
            }
        }
    }
    let (c0, bx, by) = best;
    let refine = |m: f64, p: f64| {
        let d = m - 2.0 * c0 + p;
        if d < 0.0 { (0.5 * (m - p) / d).clamp(-0.5, 0.5) as f32 } else { 0.0 }
    };
    let fx = if bx.abs() < r {
        refine(ncc(a, b, w, h, margin, bx - 1, by), ncc(a, b, w, h, margin, bx + 1, by))
    } else {
        0.0
    };
    let fy = if by.abs() < r {
        refine(ncc(a, b, w, h, margin, bx, by - 1), ncc(a, b, w, h, margin, bx, by + 1))
    } else {
        0.0
    };
    Vec2::new(bx as f32 + fx, by as f32 + fy)
}

/// Measures whether `src`'s directions and texel grid agree (module docs).
pub fn check_frame(src: &dyn SampleSource) -> Result<FrameCheck> {
    let (w, h) = (src.width() as usize, src.height() as usize);
    let r = MAX_SEARCH_TEXELS.min((w.min(h) / 4) as i32 - 1);
    if r < 2 {
        return Err(Error::InvalidSize(format!(
            "the frame check needs an example of at least 12 x 12 texels, this one is {w} x {h}"
        )));
    }
    let views = src.views();
    let top = views.nearest(Direction::from_spherical_deg(0.0, 0.0)?);
    let light = src.lights().nearest(Direction::from_spherical_deg(0.0, 0.0)?);
    let tilted = |phi: f32| -> Result<usize> { Ok(views.nearest(Direction::from_spherical_deg(TILT_DEG, phi)?)) };
    let (xp, xm, yp, ym) = (tilted(0.0)?, tilted(180.0)?, tilted(90.0)?, tilted(270.0)?);
    let tilt = views.directions()[xp].theta();
    if tilt < 10f32.to_radians() || [xp, xm, yp, ym].contains(&top) {
        return Err(Error::InvalidArgument("the frame check needs views tilted from the normal on four sides".into()));
    }
    let reference = luminance(src, top, light);
    let shift = |v: usize| -> Vec2 {
        let d = views.directions()[v];
        // Per unit of tan(theta), so that views of slightly different tilt compare.
        best_shift(&luminance(src, v, light), &reference, w, h, r) / d.theta().tan().max(1e-3)
    };
    let sx = 0.5 * (shift(xp) - shift(xm));
    let sy = 0.5 * (shift(yp) - shift(ym));
    let (along_x, along_y) = (sx.x, sy.y);
    let verdict = if along_x.abs() * tilt.tan() < MIN_SHIFT_TEXELS || along_y.abs() * tilt.tan() < MIN_SHIFT_TEXELS {
        FrameVerdict::Inconclusive(format!(
            "the texture moves by less than {MIN_SHIFT_TEXELS} texels when the view tilts (a flat material, or a \
             reference plane at the relief's mean height)"
        ))
    } else if sx.y.abs() > along_x.abs() || sy.x.abs() > along_y.abs() {
        FrameVerdict::Inconclusive(
            "the texture moves across the tilt rather than along it: azimuth 0 does not run along the columns".into(),
        )
    } else if along_x.signum() == along_y.signum() {
        FrameVerdict::Agrees
    } else {
        FrameVerdict::Mirrored
    };
    Ok(FrameCheck { tilt_deg: tilt.to_degrees(), shift_x: sx.to_array(), shift_y: sy.to_array(), verdict })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::direction::DirectionSet;
    use crate::generate::{Material, ProceduralBtf};
    use crate::samples::BtfMeta;

    /// `inner` with its rows reversed and its directions unchanged: a mirror image in y.
    struct RowsReversed<'a>(&'a dyn SampleSource);

    impl SampleSource for RowsReversed<'_> {
        fn views(&self) -> &DirectionSet {
            self.0.views()
        }
        fn lights(&self) -> &DirectionSet {
            self.0.lights()
        }
        fn width(&self) -> u32 {
            self.0.width()
        }
        fn height(&self) -> u32 {
            self.0.height()
        }
        fn meta(&self) -> &BtfMeta {
            self.0.meta()
        }
        fn sample(&self, view: usize, light: usize, x: u32, y: u32) -> glam::Vec3 {
            self.0.sample(view, light, x, self.0.height() - 1 - y)
        }
    }

    #[test]
    fn the_generator_agrees_and_its_mirror_image_is_caught() {
        let d = DirectionSet::ubo2003();
        let carpet = ProceduralBtf::new(Material::Carpet, 48, d.clone(), d, 1).unwrap();
        let c = check_frame(&carpet).unwrap();
        assert_eq!(c.verdict, FrameVerdict::Agrees, "{c}");
        // A relief above the reference plane: the texture seen from a tilted view comes from
        // further along the view, so it correlates with the top view's at +shift.
        assert!(c.shift_x[0] > 0.0 && c.shift_y[1] > 0.0, "{c}");
        let m = check_frame(&RowsReversed(&carpet)).unwrap();
        assert_eq!(m.verdict, FrameVerdict::Mirrored, "{m}");
    }

    #[test]
    fn flat_and_tiny_examples_say_so() {
        let d = DirectionSet::ubo2003();
        let b = crate::samples::BtfSamples::zeros(
            d.clone(),
            d.clone(),
            32,
            32,
            crate::samples::Precision::F32,
            BtfMeta::new("flat"),
        )
        .unwrap();
        let c = check_frame(&b).unwrap();
        assert!(matches!(c.verdict, FrameVerdict::Inconclusive(_)), "{c}");
        let tiny = ProceduralBtf::new(Material::Carpet, 8, d.clone(), d, 1).unwrap();
        assert!(check_frame(&tiny).is_err());
    }
}
