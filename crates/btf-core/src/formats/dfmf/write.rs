//! Writing DFMF files: the in-memory content ([`DfmfFactors`]), its serialisation, and the
//! truncated SVD that compresses any [`SampleSource`] the way Bonn does ([`factorize`]).
//!
//! Per channel c the matrix `A_c[row][col]` (row = view * nL + light, col = y_file * w + x,
//! y_file = h - 1 - y: the reader's flip, undone) holds the channel values of the colour
//! model (RGB, or log(Y + eps), U/(Y + eps), V/(Y + eps)) of the file's quantity (with or without
//! cos(theta_light), as the cosine flag says). Its best rank-K approximation `U SxV^T` is found
//! by a randomized range finder with power iterations (see [`super::svd`]): U has orthonormal
//! columns and SxV = A^T U carries the singular values. The products with A are streamed from
//! the source (or from a cached copy when it fits `cache_bytes`), so a full UBO2014-sized source
//! never has to fit in memory.
//!
//! Colour model 11 stores luminance from a floor up ([`FactorizeOptions::luminance_floor`]) and
//! factorises the matrix scaled by linear-space weights (`linear_weights`), unscaled on the
//! factors (U is then not orthonormal), so that the truncation error is small where it counts
//! in RGB. Every file is checked before it is written: [`FactorReport::reconstruction`].

use std::io::Write;
use std::ops::Range;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use half::f16;
use rayon::prelude::*;

use super::svd::{Gaussian, gram, range_finder, symmetric_eigen};
use super::{ColourModel, MAX_COMPONENTS, META_FIXED_BYTES, SIGNATURE};
use crate::Progress;
use crate::error::{Error, Result};
use crate::samples::{MAX_SIDE, Precision, Quantity, SampleIndex, SampleSource, try_zeroed};

/// The meta block of a file to write.
#[derive(Clone, Debug, PartialEq)]
pub struct DfmfHeader {
    /// Meta block version, 1 to 4 (1: no cosine flag; 3: + XML; 4: + channel names).
    pub version: u32,
    /// Measurement setup (at most 79 bytes are kept).
    pub measurement_setup: String,
    /// Image sensor (at most 79 bytes).
    pub image_sensor: String,
    /// Light source (at most 79 bytes).
    pub light_source: String,
    /// Pixels per millimetre (0 when unknown).
    pub pixels_per_mm: f32,
    /// RGB scale (informative).
    pub rgb_scale: [f32; 3],
    /// XML text (versions 3 and 4).
    pub xml: String,
    /// Channel names (version 4).
    pub channel_names: [String; 3],
}

impl Default for DfmfHeader {
    fn default() -> Self {
        Self {
            version: 4,
            measurement_setup: "btf-synth".into(),
            image_sensor: String::new(),
            light_source: String::new(),
            pixels_per_mm: 0.0,
            rgb_scale: [1.0; 3],
            xml: String::new(),
            channel_names: ["R".into(), "G".into(), "B".into()],
        }
    }
}

/// One factorised channel: `values(row, col) = sum_k u[row * K + k] * sxv[col * K + k]`, K the
/// number of singular values. Columns are in the file's order (`y_file * width + x`, `y_file = h - 1 - y`).
#[derive(Clone, Debug, PartialEq)]
pub struct FactorChannel {
    /// Storage of this channel's scalars in the file.
    pub scalar: Precision,
    /// The K singular values (informative; already folded into `sxv`).
    pub singular_values: Vec<f32>,
    /// rows x K, row-major.
    pub u: Vec<f32>,
    /// cols x K, row-major.
    pub sxv: Vec<f32>,
}

/// The whole content of a DFMF file, ready to serialise.
#[derive(Clone, Debug, PartialEq)]
pub struct DfmfFactors {
    /// The meta block.
    pub header: DfmfHeader,
    /// Whether the values include cos(theta_light) (must be false for meta version 1).
    pub cosine_flag: bool,
    /// (theta, phi) of every view, radians.
    pub view_angles: Vec<[f32; 2]>,
    /// (theta, phi) of every light, radians (written once per view).
    pub light_angles: Vec<[f32; 2]>,
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Rotation matrices (row-major), written with the `R` signature when present.
    pub rotations: Option<Vec<[f32; 9]>>,
    /// The "max components" field (the largest K is a good value).
    pub max_components: u32,
    /// How channels become RGB.
    pub colour_model: ColourModel,
    /// Colour mean (readers ignore it; zero).
    pub colour_mean: [f32; 3],
    /// Colour transform, row-major (readers ignore it; the identity).
    pub colour_transform: [f32; 9],
    /// The three channels.
    pub channels: [FactorChannel; 3],
}

/// The identity, row-major.
pub const IDENTITY: [f32; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

fn invalid(why: impl Into<String>) -> Error {
    Error::InvalidArgument(why.into())
}

impl DfmfFactors {
    /// Rows of U (views x lights).
    pub fn rows(&self) -> usize {
        self.view_angles.len() * self.light_angles.len()
    }

    /// Rows of SxV (texels).
    pub fn cols(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Checks that the content can be written and read back.
    pub fn validate(&self) -> Result<()> {
        let h = &self.header;
        if !(1..=4).contains(&h.version) {
            return Err(invalid(format!("meta version {} (DFMF has 1 to 4)", h.version)));
        }
        if h.version == 1 && self.cosine_flag {
            return Err(invalid("a version 1 meta block has no cosine flag: it reads as 'no cosine'"));
        }
        if self.view_angles.is_empty() || self.light_angles.is_empty() {
            return Err(invalid("no views or no lights"));
        }
        if self.width == 0 || self.height == 0 || self.width > MAX_SIDE || self.height > MAX_SIDE {
            return Err(invalid(format!("{} x {} texels", self.width, self.height)));
        }
        let (rows, cols) = (self.rows(), self.cols());
        if u32::try_from(rows).is_err() || u32::try_from(cols).is_err() {
            return Err(invalid("row or column count exceeds 32 bits"));
        }
        for (c, ch) in self.channels.iter().enumerate() {
            let k = ch.singular_values.len();
            if k == 0 || k > MAX_COMPONENTS as usize {
                return Err(invalid(format!("channel {c}: {k} components")));
            }
            if ch.u.len() != rows * k || ch.sxv.len() != cols * k {
                return Err(invalid(format!(
                    "channel {c}: U has {} values, SxV {}; expected {rows} x {k} and {cols} x {k}",
                    ch.u.len(),
                    ch.sxv.len()
                )));
            }
            let all = ch.singular_values.iter().chain(&ch.u).chain(&ch.sxv);
            if let Some(x) = all.clone().find(|x| !x.is_finite()) {
                return Err(Error::NonFinite { what: format!("channel {c} factor"), value: *x });
            }
            let limit = match ch.scalar {
                Precision::F16 => f16::MAX.to_f32(),
                Precision::F32 => super::MAX_FACTOR_MAGNITUDE,
            };
            if let Some(x) = all.clone().find(|x| x.abs() > limit) {
                return Err(invalid(format!(
                    "channel {c}: factor {x:e} exceeds the {:?} limit {limit:e}{}",
                    ch.scalar,
                    if ch.scalar == Precision::F16 { "; write f32 scalars" } else { "" }
                )));
            }
        }
        Ok(())
    }

    /// The XML text as written: padded by one space when the meta block's size would otherwise
    /// start with the byte `R` of a file without rotations (which readers would take for the
    /// rotation marker).
    fn xml_written(&self) -> String {
        let mut xml = self.header.xml.clone();
        if self.header.version >= 3 && self.rotations.is_none() && self.meta_size(&xml) & 0xFF == b'R' as u32 {
            xml.push(' ');
        }
        xml
    }

    fn meta_size(&self, xml: &str) -> u32 {
        let h = &self.header;
        let mut n = META_FIXED_BYTES;
        if h.version > 1 {
            n += 4;
        }
        if h.version > 2 {
            n += 4 + xml.len() as u32;
        }
        if h.version > 3 {
            n += 4 + h.channel_names.iter().map(|s| 4 + s.len() as u32).sum::<u32>();
        }
        n
    }

    /// Serialises to `w` (validate first).
    pub fn write_to(&self, w: &mut impl Write) -> std::io::Result<()> {
        let h = &self.header;
        let u32le = |w: &mut dyn Write, v: u32| w.write_all(&v.to_le_bytes());
        let f32le = |w: &mut dyn Write, v: f32| w.write_all(&v.to_le_bytes());
        w.write_all(SIGNATURE)?;
        if self.rotations.is_some() {
            w.write_all(b"R")?;
        }
        let xml = self.xml_written();
        u32le(w, self.meta_size(&xml))?;
        u32le(w, h.version)?;
        for s in [&h.measurement_setup, &h.image_sensor, &h.light_source] {
            let mut field = [0u8; 80];
            let b = s.as_bytes();
            let n = b.len().min(79);
            field[..n].copy_from_slice(&b[..n]);
            w.write_all(&field)?;
        }
        f32le(w, h.pixels_per_mm)?;
        for v in h.rgb_scale {
            f32le(w, v)?;
        }
        if h.version > 1 {
            u32le(w, self.cosine_flag as u32)?;
        }
        if h.version > 2 {
            u32le(w, xml.len() as u32)?;
            w.write_all(xml.as_bytes())?;
        }
        if h.version > 3 {
            u32le(w, 3)?;
            for n in &h.channel_names {
                u32le(w, n.len() as u32)?;
                w.write_all(n.as_bytes())?;
            }
        }
        u32le(w, self.view_angles.len() as u32)?;
        for v in &self.view_angles {
            f32le(w, v[0])?;
            f32le(w, v[1])?;
            u32le(w, self.light_angles.len() as u32)?;
            for l in &self.light_angles {
                f32le(w, l[0])?;
                f32le(w, l[1])?;
            }
        }
        u32le(w, self.width)?;
        u32le(w, self.height)?;
        if let Some(rot) = &self.rotations {
            u32le(w, rot.len() as u32)?;
            for m in rot {
                for v in m {
                    f32le(w, *v)?;
                }
            }
        }
        u32le(w, self.max_components)?;
        w.write_all(&self.colour_model.code().to_le_bytes())?;
        for v in self.colour_mean.iter().chain(&self.colour_transform) {
            f32le(w, *v)?;
        }
        let mut buf = Vec::new();
        for ch in &self.channels {
            w.write_all(&[ch.scalar.bytes() as u8])?;
            u32le(w, ch.singular_values.len() as u32)?;
            u32le(w, self.rows() as u32)?;
            u32le(w, self.cols() as u32)?;
            for part in [&ch.singular_values, &ch.u, &ch.sxv] {
                for block in part.chunks(1 << 16) {
                    buf.clear();
                    match ch.scalar {
                        Precision::F16 => {
                            block.iter().for_each(|v| buf.extend_from_slice(&f16::from_f32(*v).to_le_bytes()))
                        }
                        Precision::F32 => block.iter().for_each(|v| buf.extend_from_slice(&v.to_le_bytes())),
                    }
                    w.write_all(&buf)?;
                }
            }
        }
        Ok(())
    }

    /// The file's bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        self.validate()?;
        let mut out = Vec::new();
        self.write_to(&mut out).map_err(|e| Error::io("<memory>", e))?;
        Ok(out)
    }

    /// Writes the file atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate()?;
        crate::fs::write_atomic(path, |w| self.write_to(w))
    }
}

/// How to factorise a source into a DFMF file.
#[derive(Clone, Debug, PartialEq)]
pub struct FactorizeOptions {
    /// Components K per channel (clamped to min(rows, cols)).
    pub components: usize,
    /// Colour model of the file.
    pub colour_model: ColourModel,
    /// Scalar storage. With f16, choose K a multiple of 8 for btf-extractor (its f16 path).
    pub scalar: Precision,
    /// Store values including cos(theta_light) (true: the canonical quantity as it is) or
    /// divided by it (false).
    pub cosine_flag: bool,
    /// The meta block.
    pub header: DfmfHeader,
    /// Rotation matrices to store, if any.
    pub rotations: Option<Vec<[f32; 9]>>,
    /// Power iterations of the range finder (2 is plenty for BTF spectra).
    pub power_iterations: u32,
    /// Extra range-finder columns beyond K.
    pub oversampling: usize,
    /// Seed of the Gaussian test matrix.
    pub seed: u64,
    /// Keep a copy of the matrix (12 bytes a sample) when it fits this many bytes, instead of
    /// evaluating the source on every pass.
    pub cache_bytes: u64,
    /// Colour model 11: the least luminance stored (darker samples are stored at it, see
    /// [`ColourModel::from_rgb_floored`]). `None`: [`LUMINANCE_FLOOR_FRACTION`] of the
    /// data's mean luminance.
    pub luminance_floor: Option<f32>,
}

/// The automatic luminance floor of colour model 11, as a fraction of the data's mean
/// luminance (chosen by measurement: docs/BENCHMARKS.md, "DFMF writer").
pub const LUMINANCE_FLOOR_FRACTION: f32 = 0.1;

/// Samples the writer's reconstruction check compares (seeded, uniform over pairs and texels).
pub const CHECK_SAMPLES: usize = 1 << 16;

impl Default for FactorizeOptions {
    fn default() -> Self {
        Self {
            components: 32,
            colour_model: ColourModel::YlogUvOverY,
            scalar: Precision::F16,
            cosine_flag: true,
            header: DfmfHeader::default(),
            rotations: None,
            power_iterations: 2,
            oversampling: 10,
            seed: 0x5EED_DF3F,
            cache_bytes: 1 << 30,
            luminance_floor: None,
        }
    }
}

/// What a factorisation achieved.
#[derive(Clone, Debug, PartialEq)]
pub struct FactorReport {
    /// Components kept per channel.
    pub components: usize,
    /// The leading singular values per channel (K of them).
    pub singular_values: [Vec<f64>; 3],
    /// Relative Frobenius residual ||A - U SxV^T|| / ||A|| per channel, in the colour model's
    /// channel space, before the scalars are rounded to the file's precision.
    pub relative_residual: [f64; 3],
    /// Colour model 11's luminance floor (0 for RGB).
    pub luminance_floor: f32,
    /// What a reader decodes from the factors (rounded to the file's precision) against the
    /// source, in the source's quantity.
    pub reconstruction: Reconstruction,
}

/// The writer's check of its file: decoded values against the source at [`CHECK_SAMPLES`]
/// seeded samples.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Reconstruction {
    /// Samples compared.
    pub samples: usize,
    /// PSNR of the decoded values, dB, peak 1 (linear values).
    pub psnr_db: f64,
    /// The largest absolute error of a channel.
    pub max_abs_error: f32,
    /// The largest source value among the samples.
    pub source_max: f32,
    /// The largest decoded value among the samples.
    pub decoded_max: f32,
}

impl DfmfFactors {
    /// What a reader decodes at view `view`, light `light`, texel (x, y) (our rows, top first):
    /// the file's quantity, from the factors rounded to their storage.
    pub fn decode(&self, view: usize, light: usize, x: u32, y: u32) -> glam::Vec3 {
        let row = view * self.light_angles.len() + light;
        let col = (self.height - 1 - y) as usize * self.width as usize + x as usize;
        let c: [f32; 3] = std::array::from_fn(|ch| {
            let f = &self.channels[ch];
            let k = f.singular_values.len();
            let round = |v: f32| if f.scalar == Precision::F16 { f16::from_f32(v).to_f32() } else { v };
            let (u, s) = (&f.u[row * k..(row + 1) * k], &f.sxv[col * k..(col + 1) * k]);
            u.iter().zip(s).map(|(a, b)| round(*a) * round(*b)).sum()
        });
        self.colour_model.to_rgb(c)
    }
}

/// Compares what `factors` decode with `src` (`conv[l]`: source value -> file value).
fn check_reconstruction<S: SampleSource + ?Sized>(src: &S, factors: &DfmfFactors, conv: &[f32]) -> Reconstruction {
    let mut rng = crate::rng::Rng::new(0xC4EC);
    let (nv, nl) = (src.views().len() as u32, src.lights().len() as u32);
    let idx: Vec<SampleIndex> = (0..CHECK_SAMPLES)
        .map(|_| SampleIndex {
            view: rng.below(nv),
            light: rng.below(nl),
            x: rng.below(src.width()),
            y: rng.below(src.height()),
        })
        .collect();
    let mut want = vec![glam::Vec3::ZERO; idx.len()];
    src.sample_batch(&idx, &mut want);
    let (mut se, mut max_err, mut src_max, mut dec_max) = (0.0f64, 0.0f32, 0.0f32, 0.0f32);
    for (i, w) in idx.iter().zip(&want) {
        let got = factors.decode(i.view as usize, i.light as usize, i.x, i.y) / conv[i.light as usize];
        let e = got - *w;
        se += e.length_squared() as f64;
        max_err = max_err.max(e.abs().max_element());
        src_max = src_max.max(w.max_element());
        dec_max = dec_max.max(got.max_element());
    }
    let mse = se / (3 * idx.len()) as f64;
    Reconstruction {
        samples: idx.len(),
        psnr_db: crate::metrics::psnr_from_mse(mse, 1.0),
        max_abs_error: max_err,
        source_max: src_max,
        decoded_max: dec_max,
    }
}

/// Where the matrix elements come from.
struct Matrix<'a, S: ?Sized> {
    src: &'a S,
    model: ColourModel,
    /// Colour model 11's luminance floor.
    floor: f32,
    /// Per light: source value -> file value.
    conv: Vec<f32>,
    /// Per row and per column: the weights of the factorised matrix (all 1 for RGB; see
    /// [`linear_weights`]).
    row_w: Vec<f32>,
    col_w: Vec<f32>,
    nl: usize,
    w: usize,
    h: usize,
    rows: usize,
    cols: usize,
    /// rows x cols x 3 when cached.
    cache: Option<Vec<[f32; 3]>>,
}

impl<S: SampleSource + ?Sized> Matrix<'_, S> {
    /// A[row][cols] for the three channels into `out`.
    fn fetch(
        &self,
        row: usize,
        cols: Range<usize>,
        idx: &mut Vec<SampleIndex>,
        rgb: &mut Vec<glam::Vec3>,
        out: &mut [[f32; 3]],
    ) -> Result<()> {
        if let Some(c) = &self.cache {
            out.copy_from_slice(&c[row * self.cols + cols.start..row * self.cols + cols.end]);
            return Ok(());
        }
        let (v, l) = (row / self.nl, row % self.nl);
        idx.clear();
        idx.extend(cols.clone().map(|col| SampleIndex {
            view: v as u32,
            light: l as u32,
            x: (col % self.w) as u32,
            y: (self.h - 1 - col / self.w) as u32,
        }));
        rgb.clear();
        rgb.resize(idx.len(), glam::Vec3::ZERO);
        self.src.sample_batch(idx, rgb);
        for ((o, s), i) in out.iter_mut().zip(rgb.iter()).zip(idx.iter()) {
            if !s.is_finite() {
                return Err(Error::NonFinite {
                    what: format!("source sample (view {}, light {}, x {}, y {})", i.view, i.light, i.x, i.y),
                    value: if s.x.is_finite() { if s.y.is_finite() { s.z } else { s.y } } else { s.x },
                });
            }
            let col = (self.h - 1 - i.y as usize) * self.w + i.x as usize;
            let wt = self.row_w[row] * self.col_w[col];
            *o = self.model.from_rgb_floored(*s * self.conv[l], self.floor).map(|c| c * wt);
        }
        Ok(())
    }
}

/// Texels and pairs [`linear_weights`] averages over (evenly strided).
const WEIGHT_SUBSAMPLE: usize = 256;

/// Colour model 11: per-row and per-column weights that make the factorisation's error count
/// as it will in linear RGB. An error d in log(Y + eps) (or in a chroma ratio) becomes about
/// (Y + eps) d in RGB, so the least-squares error to minimise is weighted by (Y + eps)^2;
/// approximating Y + eps by the rank-one ybar_row ybar_col / ybar (a BTF is close to albedo x
/// lobe) makes that weighted problem an ordinary SVD of the scaled matrix, undone on the
/// factors. Means over [`WEIGHT_SUBSAMPLE`] texels (per row) and pairs (per column).
fn linear_weights<S: SampleSource + ?Sized>(m: &Matrix<S>) -> Result<(Vec<f32>, Vec<f32>)> {
    let lum = |s: glam::Vec3, l: usize| -> f64 {
        let c = m.model.from_rgb_floored(s * m.conv[l], m.floor);
        (c[0] as f64).exp()
    };
    let texels: Vec<usize> = (0..m.cols).step_by(m.cols.div_ceil(WEIGHT_SUBSAMPLE).max(1)).collect();
    let pairs: Vec<usize> = (0..m.rows).step_by(m.rows.div_ceil(WEIGHT_SUBSAMPLE).max(1)).collect();
    let at = |row: usize, col: usize| SampleIndex {
        view: (row / m.nl) as u32,
        light: (row % m.nl) as u32,
        x: (col % m.w) as u32,
        y: (m.h - 1 - col / m.w) as u32,
    };
    let mean_over = |idx: &[SampleIndex]| -> Result<f64> {
        let mut rgb = vec![glam::Vec3::ZERO; idx.len()];
        m.src.sample_batch(idx, &mut rgb);
        if let Some(s) = rgb.iter().position(|s| !s.is_finite()) {
            let i = idx[s];
            return Err(Error::NonFinite {
                what: format!("source sample (view {}, light {}, x {}, y {})", i.view, i.light, i.x, i.y),
                value: f32::NAN,
            });
        }
        Ok(rgb.iter().zip(idx).map(|(s, i)| lum(*s, i.light as usize)).sum::<f64>() / idx.len() as f64)
    };
    let row_mean: Vec<f64> = (0..m.rows)
        .into_par_iter()
        .map(|r| mean_over(&texels.iter().map(|&c| at(r, c)).collect::<Vec<_>>()))
        .collect::<Result<_>>()?;
    let col_mean: Vec<f64> = (0..m.cols)
        .into_par_iter()
        .map(|c| mean_over(&pairs.iter().map(|&r| at(r, c)).collect::<Vec<_>>()))
        .collect::<Result<_>>()?;
    let all = row_mean.iter().sum::<f64>() / row_mean.len() as f64;
    let norm = all.sqrt().max(f64::MIN_POSITIVE);
    let finish = |v: Vec<f64>| v.into_iter().map(|x| (x / norm).max(f32::MIN_POSITIVE as f64) as f32).collect();
    Ok((finish(row_mean), finish(col_mean)))
}

/// Counts work for the progress callback.
struct Tally<'a> {
    done: AtomicU64,
    total: u64,
    progress: Progress<'a>,
}

impl Tally<'_> {
    fn add(&self, n: u64) {
        let d = self.done.fetch_add(n, Ordering::Relaxed) + n;
        (self.progress)(d.min(self.total), self.total);
    }
}

/// Y_c = A_c X_c for the three channels (X_c: cols x p), parallel over rows; also returns the
/// squared Frobenius norms of A_c.
fn row_pass<S: SampleSource + ?Sized>(
    m: &Matrix<S>,
    x: &[Vec<f64>],
    p: usize,
    tally: &Tally,
) -> Result<(Vec<Vec<f64>>, [f64; 3])> {
    let results: Vec<([Vec<f64>; 3], [f64; 3])> = (0..m.rows)
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new(), vec![[0f32; 3]; m.cols]),
            |(idx, rgb, row), r| -> Result<([Vec<f64>; 3], [f64; 3])> {
                m.fetch(r, 0..m.cols, idx, rgb, row)?;
                let mut y: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; p]);
                let mut norm = [0.0; 3];
                for c in 0..3 {
                    let xc = &x[c];
                    for (col, a) in row.iter().enumerate() {
                        let a = a[c] as f64;
                        norm[c] += a * a;
                        for (yk, xk) in y[c].iter_mut().zip(&xc[col * p..(col + 1) * p]) {
                            *yk += a * xk;
                        }
                    }
                }
                tally.add(m.cols as u64);
                Ok((y, norm))
            },
        )
        .collect::<Result<_>>()?;
    let mut y: Vec<Vec<f64>> = (0..3).map(|_| Vec::with_capacity(m.rows * p)).collect();
    let mut norm = [0.0; 3];
    for (yr, nr) in results {
        for c in 0..3 {
            y[c].extend_from_slice(&yr[c]);
            norm[c] += nr[c];
        }
    }
    Ok((y, norm))
}

/// Z_c = A_c^T Q_c (Q_c: rows x p), parallel over blocks of columns.
fn col_pass<S: SampleSource + ?Sized>(m: &Matrix<S>, q: &[Vec<f64>], p: usize, tally: &Tally) -> Result<Vec<Vec<f64>>> {
    const BLOCK: usize = 256;
    let blocks: Vec<Range<usize>> = (0..m.cols).step_by(BLOCK).map(|s| s..(s + BLOCK).min(m.cols)).collect();
    let parts: Vec<[Vec<f64>; 3]> = blocks
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new(), vec![[0f32; 3]; BLOCK]),
            |(idx, rgb, buf), cols| -> Result<[Vec<f64>; 3]> {
                let n = cols.len();
                let mut z: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; n * p]);
                for r in 0..m.rows {
                    m.fetch(r, cols.clone(), idx, rgb, &mut buf[..n])?;
                    for c in 0..3 {
                        let qr = &q[c][r * p..(r + 1) * p];
                        for (j, a) in buf[..n].iter().enumerate() {
                            let a = a[c] as f64;
                            if a != 0.0 {
                                for (zk, qk) in z[c][j * p..(j + 1) * p].iter_mut().zip(qr) {
                                    *zk += a * qk;
                                }
                            }
                        }
                    }
                    tally.add(n as u64);
                }
                Ok(z)
            },
        )
        .collect::<Result<_>>()?;
    let mut z: Vec<Vec<f64>> = (0..3).map(|_| Vec::with_capacity(m.cols * p)).collect();
    for part in parts {
        for c in 0..3 {
            z[c].extend_from_slice(&part[c]);
        }
    }
    Ok(z)
}

/// The most power iterations of the randomized SVD.
pub const MAX_POWER_ITERATIONS: u32 = 32;

/// Factorises `src` (truncated SVD per channel, module docs). Deterministic for a given seed.
pub fn factorize<S: SampleSource + ?Sized>(
    src: &S,
    opts: &FactorizeOptions,
    progress: Progress,
) -> Result<(DfmfFactors, FactorReport)> {
    let (nv, nl) = (src.views().len(), src.lights().len());
    let (w, h) = (src.width() as usize, src.height() as usize);
    let (rows, cols) = (nv * nl, w * h);
    if opts.components == 0 {
        return Err(invalid("at least one component is needed"));
    }
    if opts.components > MAX_COMPONENTS as usize {
        return Err(invalid(format!("{} components exceeds the DFMF limit {MAX_COMPONENTS}", opts.components)));
    }
    if opts.power_iterations > MAX_POWER_ITERATIONS {
        return Err(invalid(format!(
            "{} power iterations (at most {MAX_POWER_ITERATIONS}: each is two passes over the data, and more than a \
             few do not change the truncation)",
            opts.power_iterations
        )));
    }
    let k = opts.components.min(rows).min(cols);
    let p = (k + opts.oversampling).min(rows).min(cols);
    // Source value -> file value, per light.
    let quantity = src.meta().quantity;
    let conv = src
        .lights()
        .directions()
        .iter()
        .map(|d| {
            let cos = d.vec().z;
            match (quantity, opts.cosine_flag) {
                (Quantity::Reflectance, true) => Ok(cos),
                (Quantity::ReflectanceCosine, false) if cos < 1e-4 => Err(invalid(format!(
                    "a light at theta = {:.3} rad has no cosine to divide by; write with the cosine flag set",
                    d.theta()
                ))),
                (Quantity::ReflectanceCosine, false) => Ok(1.0 / cos),
                _ => Ok(1.0),
            }
        })
        .collect::<Result<Vec<f32>>>()?;
    let samples = rows as u64 * cols as u64;
    let passes = 2 + 2 * opts.power_iterations as u64;
    let cache_it = samples.saturating_mul(12) <= opts.cache_bytes;
    let tally = Tally { done: AtomicU64::new(0), total: samples * (passes + cache_it as u64), progress };
    let floor = match (opts.colour_model, opts.luminance_floor) {
        (ColourModel::Rgb, _) => 0.0,
        (_, Some(f)) if f.is_finite() && f >= 0.0 => f,
        (_, Some(f)) => return Err(invalid(format!("luminance floor {f}: it must be finite and >= 0"))),
        (_, None) => {
            // The mean luminance of the file's quantity, from seeded samples of the source.
            let mean = crate::samples::mean_rgb(src);
            let mean_conv = conv.iter().sum::<f32>() / conv.len() as f32;
            let y = super::colour::rgb_to_yuv_matrix()[0];
            let lum = (y[0] * mean.x as f64 + y[1] * mean.y as f64 + y[2] * mean.z as f64) as f32 * mean_conv;
            LUMINANCE_FLOOR_FRACTION * lum.max(0.0)
        }
    };
    let mut m = Matrix {
        src,
        model: opts.colour_model,
        floor,
        conv,
        row_w: vec![1.0; rows],
        col_w: vec![1.0; cols],
        nl,
        w,
        h,
        rows,
        cols,
        cache: None,
    };
    if opts.colour_model == ColourModel::YlogUvOverY {
        (m.row_w, m.col_w) = linear_weights(&m)?;
    }
    if cache_it {
        let mut cache = try_zeroed::<[f32; 3]>(rows * cols)?;
        cache.par_chunks_mut(cols).enumerate().try_for_each_init(
            || (Vec::new(), Vec::new()),
            |(idx, rgb), (r, out)| {
                m.fetch(r, 0..cols, idx, rgb, out)?;
                tally.add(cols as u64);
                Ok::<(), Error>(())
            },
        )?;
        m.cache = Some(cache);
    }

    // Range finder over the three channels at once (each pass reads the source once): Q and
    // B^T = A^T Q (cols x p); the SVD of B through the eigenvectors of B B^T = Z^T Z. Every row
    // pass also sums the channels' squared norms (the same each time; the first is kept).
    let mut rng = Gaussian::new(opts.seed);
    let x: Vec<Vec<f64>> = (0..3).map(|_| (0..cols * p).map(|_| rng.sample()).collect()).collect();
    let mut norms = None;
    let (q, z) = range_finder(
        &x,
        (rows, cols, p),
        opts.power_iterations,
        |x| {
            let (y, n) = row_pass(&m, x, p, &tally)?;
            norms.get_or_insert(n);
            Ok(y)
        },
        |q| col_pass(&m, q, p, &tally),
    )?;
    let norms = norms.expect("invariant: the range finder makes at least one row pass");
    let mut channels = Vec::with_capacity(3);
    let mut singular: [Vec<f64>; 3] = Default::default();
    let mut residual = [0.0; 3];
    for c in 0..3 {
        let (vals, vecs) = symmetric_eigen(&gram(&z[c], p), p);
        let sv: Vec<f64> = vals[..k].iter().map(|v| v.max(0.0).sqrt()).collect();
        let kept: f64 = sv.iter().map(|s| s * s).sum();
        residual[c] = if norms[c] > 0.0 { ((norms[c] - kept).max(0.0) / norms[c]).sqrt() } else { 0.0 };
        // U = Q W_k, SxV = Z W_k, each row divided by its weight (the weighted matrix was
        // factorised).
        let project = |a: &[f64], n: usize, weight: &[f32]| -> Vec<f32> {
            let mut out = vec![0f32; n * k];
            for ((o, ar), w) in out.chunks_exact_mut(k).zip(a.chunks_exact(p)).zip(weight) {
                for (j, oj) in o.iter_mut().enumerate() {
                    *oj = ((0..p).map(|i| ar[i] * vecs[i * p + j]).sum::<f64>() / *w as f64) as f32;
                }
            }
            out
        };
        channels.push(FactorChannel {
            scalar: opts.scalar,
            singular_values: sv.iter().map(|&s| s as f32).collect(),
            u: project(&q[c], rows, &m.row_w),
            sxv: project(&z[c], cols, &m.col_w),
        });
        singular[c] = sv;
    }
    let channels: [FactorChannel; 3] = channels.try_into().map_err(|_| invalid("invariant: three channels"))?;
    let mut header = opts.header.clone();
    if let Some(mm) = src.meta().texel_mm.filter(|mm| *mm > 0.0 && header.pixels_per_mm == 0.0) {
        header.pixels_per_mm = 1.0 / mm;
    }
    let factors = DfmfFactors {
        header,
        cosine_flag: opts.cosine_flag,
        view_angles: src.views().angles().to_vec(),
        light_angles: src.lights().angles().to_vec(),
        width: w as u32,
        height: h as u32,
        rotations: opts.rotations.clone(),
        max_components: k as u32,
        colour_model: opts.colour_model,
        colour_mean: [0.0; 3],
        colour_transform: IDENTITY,
        channels,
    };
    factors.validate()?;
    let reconstruction = check_reconstruction(src, &factors, &m.conv);
    let report = FactorReport {
        components: k,
        singular_values: singular,
        relative_residual: residual,
        luminance_floor: floor,
        reconstruction,
    };
    Ok((factors, report))
}

/// Factorises `src` and writes the DFMF file `path` atomically.
pub fn write_dfmf<S: SampleSource + ?Sized>(
    src: &S,
    path: &Path,
    opts: &FactorizeOptions,
    progress: Progress,
) -> Result<FactorReport> {
    let (factors, report) = factorize(src, opts, progress)?;
    factors.save(path)?;
    Ok(report)
}
