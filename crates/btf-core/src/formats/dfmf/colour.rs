//! The colour models of DFMF files: how the three factorised channels become RGB.

use glam::Vec3;
use serde::Serialize;

/// The epsilon of colour model 11: `Y = exp(c0) - COLOUR_EPS`.
pub const COLOUR_EPS: f32 = 1e-5;

/// Colour model 11: log-luminance above this is clamped before `exp` (keeps samples finite).
pub const MAX_LOG_LUMINANCE: f32 = 80.0;

/// Colour model 11: chroma ratios U/Y and V/Y beyond +-this are clamped (physical values are
/// below 3 for non-negative RGB).
pub const MAX_CHROMA_RATIO: f32 = 1000.0;

/// YUV -> RGB of colour model 11, rows R, G, B; columns Y, U, V.
pub const YUV_TO_RGB: [[f32; 3]; 3] = [[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]];

/// How the three factorised channels become RGB.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ColourModel {
    /// Code 0: the channels are R, G, B.
    Rgb,
    /// Code 11: the channels are log(Y + eps), U/(Y + eps), V/(Y + eps) (what Bonn's files use;
    /// compresses best).
    #[cfg_attr(feature = "clap", value(name = "ylog"))]
    YlogUvOverY,
}

impl ColourModel {
    /// The code stored in the file.
    pub fn code(self) -> i32 {
        match self {
            ColourModel::Rgb => 0,
            ColourModel::YlogUvOverY => 11,
        }
    }

    /// The model of a code, if this reader knows it.
    pub fn from_code(code: i32) -> Option<Self> {
        match code {
            0 => Some(ColourModel::Rgb),
            11 => Some(ColourModel::YlogUvOverY),
            _ => None,
        }
    }

    /// Channels -> RGB (the file's quantity). Total for finite input; the result is finite.
    #[inline]
    pub fn to_rgb(self, c: [f32; 3]) -> Vec3 {
        match self {
            ColourModel::Rgb => Vec3::from_array(c),
            ColourModel::YlogUvOverY => {
                let e = c[0].min(MAX_LOG_LUMINANCE).exp(); // Y + eps
                let yuv = Vec3::new(
                    e - COLOUR_EPS,
                    c[1].clamp(-MAX_CHROMA_RATIO, MAX_CHROMA_RATIO) * e,
                    c[2].clamp(-MAX_CHROMA_RATIO, MAX_CHROMA_RATIO) * e,
                );
                let m = YUV_TO_RGB;
                Vec3::new(
                    m[0][0] * yuv.x + m[0][1] * yuv.y + m[0][2] * yuv.z,
                    m[1][0] * yuv.x + m[1][1] * yuv.y + m[1][2] * yuv.z,
                    m[2][0] * yuv.x + m[2][1] * yuv.y + m[2][2] * yuv.z,
                )
            }
        }
    }

    /// RGB -> channels, the inverse of [`to_rgb`](Self::to_rgb) for Y >= 0 (negative luminance
    /// cannot be represented by model 11 and is clamped to 0).
    pub fn from_rgb(self, rgb: Vec3) -> [f32; 3] {
        self.from_rgb_floored(rgb, 0.0)
    }

    /// [`from_rgb`](Self::from_rgb) with model 11's luminance raised to at least `floor`
    /// before the log (the chroma ratios follow it): what the writer stores. Near Y = 0 the
    /// log spans -11.5 (eps) to the material's brightest values, and a truncated factorisation
    /// spreads its error over that range, which `exp` turns into large values where the data
    /// are dark; a floor far below the material's mean keeps the range to what matters, at an
    /// absolute error of at most `floor` on the darkest samples. RGB ignores it.
    pub fn from_rgb_floored(self, rgb: Vec3, floor: f32) -> [f32; 3] {
        match self {
            ColourModel::Rgb => rgb.to_array(),
            ColourModel::YlogUvOverY => {
                let inv = rgb_to_yuv_matrix();
                let r = rgb.as_dvec3();
                let yuv: [f64; 3] = std::array::from_fn(|i| inv[i][0] * r.x + inv[i][1] * r.y + inv[i][2] * r.z);
                let e = yuv[0].max(floor.max(0.0) as f64) + COLOUR_EPS as f64;
                [e.ln() as f32, (yuv[1] / e) as f32, (yuv[2] / e) as f32]
            }
        }
    }
}

/// The inverse of [`YUV_TO_RGB`] in f64 (computed, so that the round trip is exact to rounding).
pub fn rgb_to_yuv_matrix() -> [[f64; 3]; 3] {
    let m: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| YUV_TO_RGB[i][j] as f64));
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let c = |a: usize, b: usize, cc: usize, d: usize| m[a][b] * m[cc][d] - m[a][d] * m[cc][b];
    [
        [c(1, 1, 2, 2) / det, -c(0, 1, 2, 2) / det, c(0, 1, 1, 2) / det],
        [-c(1, 0, 2, 2) / det, c(0, 0, 2, 2) / det, -c(0, 0, 1, 2) / det],
        [c(1, 0, 2, 1) / det, -c(0, 0, 2, 1) / det, c(0, 0, 1, 1) / det],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_model_11_round_trips() {
        for rgb in [Vec3::new(0.2, 0.5, 0.9), Vec3::new(1.0, 0.0, 0.0), Vec3::ZERO, Vec3::new(3.0, 2.0, 1.0)] {
            let c = ColourModel::YlogUvOverY.from_rgb(rgb);
            let back = ColourModel::YlogUvOverY.to_rgb(c);
            assert!((back - rgb).abs().max_element() < 1e-5 * (1.0 + rgb.max_element()), "{rgb} -> {c:?} -> {back}");
        }
    }

    #[test]
    fn colour_model_11_is_btflib_formula() {
        // U = c1 (Y + eps) with Y + eps = exp(c0): for c = (ln 0.5, 0.2, -0.1).
        let c = [0.5f32.ln(), 0.2, -0.1];
        let (y, u, v) = (0.5 - COLOUR_EPS, 0.2 * 0.5, -0.1 * 0.5);
        let want = Vec3::new(y + 1.13983 * v, y - 0.39465 * u - 0.5806 * v, y + 2.03211 * u);
        let got = ColourModel::YlogUvOverY.to_rgb(c);
        assert!((got - want).abs().max_element() < 1e-6, "{got} vs {want}");
    }

    #[test]
    fn absurd_channels_stay_finite() {
        for c in [[1e30f32, 1e30, -1e30], [-1e30, 1e30, 1e30], [88.0, 999.0, -999.0]] {
            assert!(ColourModel::YlogUvOverY.to_rgb(c).is_finite(), "{c:?}");
        }
    }

    #[test]
    fn rgb_to_yuv_is_the_inverse() {
        let inv = rgb_to_yuv_matrix();
        for (i, row) in YUV_TO_RGB.iter().enumerate() {
            for j in 0..3 {
                let s: f64 = row.iter().zip(&inv).map(|(r, inv_row)| *r as f64 * inv_row[j]).sum();
                assert!((s - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
        // The familiar BT.601 luma weights.
        assert!((inv[0][0] - 0.299).abs() < 1e-4 && (inv[0][1] - 0.587).abs() < 1e-4);
    }
}
