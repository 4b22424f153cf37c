//! UBO2014 `.btf` files: the Bonn "DFMF" layout (decorrelated full matrix factorisation).
//!
//! A DFMF file stores, per colour channel c, a truncated factorisation of the matrix whose rows
//! are the (view, light) pairs and whose columns are the texels:
//!
//! ```text
//! channel_c(view v, light l, texel col) = sum_k U_c[v * nL + l][k] * SxV_c[col][k]
//! ```
//!
//! followed by a colour transform (`ColourModel`). The layout, field by field, is in
//! `docs/FORMATS.md` ("UBO2014 DFMF"). A full UBO2014 material is 400 x 400 texels x 151 views x
//! 151 lights x 3 channels, far too much to expand, so [`DfmfFile`] keeps the factors (memory
//! mapped) and reconstructs every sample on the fly: one dot product of length K per channel.
//!
//! # Decisions
//!
//! - **Hostile input.** Every count in the header is checked against the bytes that are left in
//!   the file before anything is allocated or read; a header that claims 10^12 texels in a 1 KB
//!   file is an error. Every factor is checked once at open (finite, and |x| <= 1e15 so that no
//!   sum of K <= 2^16 products can overflow), so the per-sample code has no error path and
//!   always returns finite values.
//! - **Orientation.** The file's texel columns run `col = y_file * width + x`, and `y_file = 0` is
//!   the *bottom* row of the image as Bonn (OpenGL) displays it. Our images run top to bottom,
//!   so our row `y` is the file's row `height - 1 - y`. btf-extractor makes the same flip; with
//!   it, the bitangent (+y of the local frame) points up on screen.
//! - **Colour model 11** ("Ylog U/Y V/Y") follows the Bonn btflib formula
//!   `Y = exp(c0) - eps, U = c1 (Y + eps), V = c2 (Y + eps)`, eps = 1e-5. btf-extractor computes
//!   `U = c1 Y + eps` instead and clamps RGB to [0, 1]; we do neither (the difference is below
//!   2e-5 (1 + |c1| + |c2|) and the clamp would destroy HDR values). Non-physical channel values
//!   (c0 > 80, |c1|, |c2| > 1000, never seen in measured data) are clamped so that every sample
//!   stays finite.
//! - **Colour mean and transform** of the factorisation block are read, reported by
//!   [`DfmfFile::info`] and otherwise ignored, as btf-extractor does (both readers disagree with
//!   nothing in the published files, where they are zero and the identity).
//! - **Cosine.** Our canonical quantity is BTF x cos(theta_light). When the file's cosine flag
//!   says its values already include the cosine they are returned as they are; when it says they
//!   do not (flag 0, or a version 1 header, which has no flag) they are multiplied by
//!   cos(theta_light) on the fly. [`DfmfFile::raw_sample`] returns the file's own quantity.
//! - **The `R` marker** after the signature is ambiguous: a file without rotations whose meta
//!   block is 0x52 modulo 256 bytes long starts its size with `R` too. A file that does not parse
//!   with rotations is read again without them (btflib-style readers fail on such files); our
//!   writer pads the XML so that it never writes one.
//! - **One light list.** DFMF stores a light list per view; every UBO2014 file repeats the same
//!   one. This reader requires them identical (a clear error otherwise) so that the file is a
//!   plain views x lights grid like every other [`SampleSource`].
//! - **Memory map.** [`DfmfFile::open`] maps the file read-only: opening a multi-GB material
//!   costs one pass over its factors (the finiteness check) and no copy of the large right
//!   factor SxV. The small left factor U (rows x K) is decoded to f32 at open. Rejected: decoding
//!   SxV to f32 at open too (2x the file in memory for f16 files, for a ~2x faster fetch), and
//!   streaming reads (a random batch touches every part of the file). A mapped file must not be
//!   truncated by another process while it is open; [`DfmfFile::read`] reads it into memory
//!   instead.
//!
//! Writing: [`write`] (truncated SVD of any [`SampleSource`], the way Bonn compresses).

pub mod svd;
pub mod write;

use std::path::{Path, PathBuf};

use glam::Vec3;
use half::f16;
use rayon::prelude::*;
use serde::Serialize;

use crate::direction::DirectionSet;
use crate::error::{Error, Result};
use crate::samples::{BtfMeta, MAX_SIDE, Precision, Quantity, SampleIndex, SampleSource, try_zeroed};

pub use write::{DfmfFactors, DfmfHeader, FactorChannel, FactorReport, FactorizeOptions, factorize, write_dfmf};

/// The file signature. An `R` right after it says that rotation matrices are present.
pub const SIGNATURE: &[u8; 9] = b"!DFMF08FC";

/// Bytes of the fixed part of the meta block (size, version, three char[80], pixels per mm,
/// RGB scale).
pub const META_FIXED_BYTES: u32 = 4 + 4 + 3 * 80 + 4 + 12;

/// The epsilon of colour model 11: `Y = exp(c0) - COLOUR_EPS`.
pub const COLOUR_EPS: f32 = 1e-5;

/// The most components per channel accepted (2^16). With factors bounded by
/// [`MAX_FACTOR_MAGNITUDE`], no sum of products can overflow f32.
pub const MAX_COMPONENTS: u32 = 1 << 16;

/// The largest factor magnitude accepted (f32 files). Measured data is many orders below it.
pub const MAX_FACTOR_MAGNITUDE: f32 = 1e15;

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
pub enum ColourModel {
    /// Code 0: the channels are R, G, B.
    Rgb,
    /// Code 11: the channels are log(Y + eps), U/(Y + eps), V/(Y + eps).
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
        match self {
            ColourModel::Rgb => rgb.to_array(),
            ColourModel::YlogUvOverY => {
                let inv = rgb_to_yuv_matrix();
                let r = rgb.as_dvec3();
                let yuv: [f64; 3] = std::array::from_fn(|i| inv[i][0] * r.x + inv[i][1] * r.y + inv[i][2] * r.z);
                let e = yuv[0].max(0.0) + COLOUR_EPS as f64;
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

/// Where one integer header field lies in a file (for tools and the mutation tests).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct HeaderField {
    /// What it is ("meta.version", "channel[1].rows", ...).
    pub name: String,
    /// Byte offset from the start of the file.
    pub offset: u64,
    /// Bytes (1 or 4).
    pub len: u8,
}

/// One factorised channel, as described by the header.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct ChannelInfo {
    /// Scalar storage of U, SxV and the singular values.
    pub scalar: Precision,
    /// Components K.
    pub components: u32,
}

/// Everything the header of a DFMF file says (what `btf info` shows).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DfmfInfo {
    /// File length in bytes.
    pub file_bytes: u64,
    /// Meta block version (1 to 4).
    pub meta_version: u32,
    /// Measurement setup string.
    pub measurement_setup: String,
    /// Image sensor string.
    pub image_sensor: String,
    /// Light source string.
    pub light_source: String,
    /// Pixels per millimetre (0 when unknown).
    pub pixels_per_mm: f32,
    /// RGB scale of the meta block (reported, not applied).
    pub rgb_scale: [f32; 3],
    /// The cosine flag: `Some(true)` when the values include cos(theta_light); `None` for
    /// version 1 (no flag; read as `false`).
    pub cosine_flag: Option<bool>,
    /// XML text of versions 3 and 4.
    pub xml: Option<String>,
    /// Channel names (version 4; "R", "G", "B" otherwise).
    pub channel_names: Vec<String>,
    /// Number of views.
    pub views: usize,
    /// Number of lights (the same list for every view).
    pub lights: usize,
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Whether the file has the rotation block (`R` after the signature).
    pub rotations_present: bool,
    /// Number of rotation matrices.
    pub rotation_count: usize,
    /// The "max components" field of the factorisation block.
    pub max_components: u32,
    /// How channels become RGB.
    pub colour_model: ColourModel,
    /// The colour mean of the factorisation block (reported, not applied).
    pub colour_mean: [f32; 3],
    /// The colour transform, row-major (reported, not applied).
    pub colour_transform: [f32; 9],
    /// The three channels.
    pub channels: Vec<ChannelInfo>,
}

impl DfmfInfo {
    /// Whether the colour mean is zero and the transform the identity (as in every published
    /// file). When not, this reader (like btf-extractor) still ignores them.
    pub fn colour_transform_is_identity(&self) -> bool {
        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        self.colour_mean == [0.0; 3] && self.colour_transform == id
    }

    /// Bytes the factors would take expanded to dense f32 RGB (what the factorisation saves).
    pub fn dense_f32_bytes(&self) -> u64 {
        self.views as u64 * self.lights as u64 * self.width as u64 * self.height as u64 * 12
    }

    /// A human-readable summary, one item per line (for `btf info`).
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let mut line = |k: &str, v: String| {
            s.push_str(&format!("  {k:<18} {v}\n"));
        };
        line("format", format!("UBO2014 DFMF (!DFMF08FC), meta version {}", self.meta_version));
        line("texels", format!("{} x {}", self.width, self.height));
        line("views x lights", format!("{} x {}", self.views, self.lights));
        let ch: Vec<String> = self
            .channels
            .iter()
            .zip(&self.channel_names)
            .map(|(c, n)| format!("{n}: K={} {:?}", c.components, c.scalar))
            .collect();
        line("factorisation", format!("{} (max components {})", ch.join(", "), self.max_components));
        line("colour model", format!("{} ({:?})", self.colour_model.code(), self.colour_model));
        if !self.colour_transform_is_identity() {
            line(
                "colour transform",
                format!("mean {:?}, matrix {:?} (ignored)", self.colour_mean, self.colour_transform),
            );
        }
        line(
            "cosine",
            match self.cosine_flag {
                Some(true) => "values include cos(theta_light)".to_string(),
                Some(false) => "values exclude cos(theta_light) (multiplied in on read)".to_string(),
                None => "no flag (version 1): read as excluding cos(theta_light)".to_string(),
            },
        );
        line(
            "rotations",
            if self.rotations_present { format!("{} matrices", self.rotation_count) } else { "none".into() },
        );
        line("measurement setup", self.measurement_setup.clone());
        line("image sensor", self.image_sensor.clone());
        line("light source", self.light_source.clone());
        line("pixels per mm", format!("{}", self.pixels_per_mm));
        line("rgb scale", format!("{:?}", self.rgb_scale));
        if let Some(x) = &self.xml {
            line("xml", format!("{} bytes", x.len()));
        }
        let bytes = |n: u64| {
            if n >= 1 << 30 {
                format!("{:.2} GiB", n as f64 / (1u64 << 30) as f64)
            } else {
                format!("{:.2} MiB", n as f64 / (1u64 << 20) as f64)
            }
        };
        line("size", format!("{} on disk, {} expanded to f32", bytes(self.file_bytes), bytes(self.dense_f32_bytes())));
        s
    }
}

/// The bytes of a file: mapped or owned.
pub(crate) enum Backing {
    /// A read-only memory map.
    Mapped(memmap2::Mmap),
    /// Bytes in memory.
    Owned(Vec<u8>),
}

impl std::ops::Deref for Backing {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Backing::Mapped(m) => m,
            Backing::Owned(v) => v,
        }
    }
}

impl Backing {
    /// Maps `path` read-only (an empty file is read, as it cannot be mapped).
    pub(crate) fn map(path: &Path) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        if len == 0 {
            return Ok(Backing::Owned(Vec::new()));
        }
        // SAFETY: the map is read-only and private to this process. The one hazard is another
        // process truncating or rewriting the file while it is mapped (reads past the new end
        // fault); the module docs say so and offer `read` for files that may change.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
        Ok(Backing::Mapped(map))
    }

    /// Reads `path` into memory.
    pub(crate) fn read(path: &Path) -> Result<Self> {
        std::fs::read(path).map(Backing::Owned).map_err(|e| Error::io(path, e))
    }
}

/// A bounds-checked reader over the file's bytes that records where integer fields lie.
struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
    path: &'a Path,
    fields: Vec<HeaderField>,
}

impl<'a> Reader<'a> {
    fn remaining(&self) -> u64 {
        (self.b.len() - self.pos) as u64
    }

    /// Fails (before anything is allocated) when fewer than `n` bytes are left.
    fn need(&self, n: u64, what: &dyn Fn() -> String) -> Result<()> {
        if n > self.remaining() {
            return Err(Error::Truncated {
                path: self.path.into(),
                why: format!(
                    "{} needs {n} bytes at offset {}, but the file has {} left",
                    what(),
                    self.pos,
                    self.remaining()
                ),
            });
        }
        Ok(())
    }

    fn take(&mut self, n: usize, what: &dyn Fn() -> String) -> Result<&'a [u8]> {
        self.need(n as u64, what)?;
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn arr<const N: usize>(&mut self, what: &dyn Fn() -> String) -> Result<[u8; N]> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    fn u32(&mut self, name: impl Into<String>) -> Result<u32> {
        let name = name.into();
        let offset = self.pos as u64;
        let v = u32::from_le_bytes(self.arr::<4>(&|| name.clone())?);
        self.fields.push(HeaderField { name, offset, len: 4 });
        Ok(v)
    }

    fn i32(&mut self, name: impl Into<String>) -> Result<i32> {
        self.u32(name).map(|v| v as i32)
    }

    fn u8(&mut self, name: impl Into<String>) -> Result<u8> {
        let name = name.into();
        let offset = self.pos as u64;
        let v = self.arr::<1>(&|| name.clone())?[0];
        self.fields.push(HeaderField { name, offset, len: 1 });
        Ok(v)
    }

    fn f32(&mut self, what: &str) -> Result<f32> {
        Ok(f32::from_le_bytes(self.arr::<4>(&|| what.to_string())?))
    }

    fn f32s<const N: usize>(&mut self, what: &str) -> Result<[f32; N]> {
        let mut out = [0f32; N];
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.f32(&format!("{what}[{i}]"))?;
        }
        Ok(out)
    }

    fn format(&self, why: impl Into<String>) -> Error {
        Error::format(self.path, why)
    }
}

/// Text of a fixed char[80] field: up to the first NUL, invalid UTF-8 replaced.
fn c_string(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

/// One channel of the factorisation: U decoded to f32, SxV left in the file.
struct Channel {
    scalar: Precision,
    k: usize,
    /// rows x k, row-major.
    u: Vec<f32>,
    /// Byte offset of SxV (cols x k, row-major) in the file.
    sxv: usize,
    /// Byte offset of the K singular values.
    singular: usize,
}

/// An open UBO2014 DFMF file: a [`SampleSource`] that reconstructs samples from the factors.
pub struct DfmfFile {
    path: PathBuf,
    bytes: Backing,
    /// What the header and the factor blocks' headers say.
    p: Parsed,
}

/// Everything [`DfmfFile`] holds but its bytes and path.
struct Parsed {
    info: DfmfInfo,
    fields: Vec<HeaderField>,
    views: DirectionSet,
    lights: DirectionSet,
    meta: BtfMeta,
    colour_model: ColourModel,
    channels: [Channel; 3],
    rotations: Vec<[f32; 9]>,
    /// Per light: the factor that turns the file's values into the canonical quantity.
    to_canonical: Vec<f32>,
}

impl std::fmt::Debug for DfmfFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DfmfFile").field("path", &self.path).field("info", &self.p.info).finish_non_exhaustive()
    }
}

/// A built-in dome's name when `angles` are that dome (within 1e-4 rad), else `fallback`.
fn dome_name(angles: &[[f32; 2]], fallback: &str) -> String {
    for dome in [DirectionSet::ubo2014(), DirectionSet::ubo2003()] {
        if dome.len() == angles.len()
            && dome.directions().iter().zip(angles).all(|(d, &[t, p])| {
                crate::direction::Direction::from_spherical(t, p).map(|e| e.angle_to(*d) < 1e-4).unwrap_or(false)
            })
        {
            return dome.name().to_string();
        }
    }
    fallback.to_string()
}

impl DfmfFile {
    /// Opens `path` memory-mapped (see the module docs), validating all of it.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        Self::parse(Backing::map(path)?, path.to_path_buf())
    }

    /// Reads `path` into memory, then validates it like [`open`](Self::open).
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        Self::parse(Backing::read(path)?, path.to_path_buf())
    }

    /// Parses bytes already in memory; `name` stands for the file in messages.
    pub fn from_bytes(bytes: Vec<u8>, name: impl Into<PathBuf>) -> Result<Self> {
        Self::parse(Backing::Owned(bytes), name.into())
    }

    /// Parses and validates everything. A byte `R` after the signature is the rotation marker,
    /// unless the file only parses as the first byte of the meta size (a file without rotations
    /// whose meta block is 0x52 modulo 256 bytes long, which btflib-style readers misread).
    fn parse(bytes: Backing, path: PathBuf) -> Result<Self> {
        let marker = bytes.starts_with(SIGNATURE) && bytes.get(SIGNATURE.len()) == Some(&b'R');
        let parts = match Self::parse_parts(&bytes, &path, marker) {
            Err(e) if marker => Self::parse_parts(&bytes, &path, false).map_err(|_| e)?,
            other => other?,
        };
        Ok(Self { path, bytes, p: parts })
    }

    fn parse_parts(b: &[u8], path: &Path, rotations_present: bool) -> Result<Parsed> {
        let mut r = Reader { b, pos: 0, path, fields: Vec::new() };

        // 1. Signature.
        let head = &b[..b.len().min(SIGNATURE.len())];
        if head != &SIGNATURE[..head.len()] || head.is_empty() {
            return Err(r.format(format!(
                "wrong signature {:?}: not a DFMF file (expected \"!DFMF08FC\"; the FMF, PVF and BDIF \
                 variants of Bonn's format are not supported)",
                String::from_utf8_lossy(&b[..b.len().min(10)])
            )));
        }
        r.take(SIGNATURE.len(), &|| "the signature".into())?;
        if rotations_present {
            r.pos += 1;
        }

        // 2. Meta block.
        let meta_start = r.pos;
        let meta_size = r.u32("meta.size")?;
        let version = r.u32("meta.version")?;
        if !(1..=4).contains(&version) {
            return Err(Error::UnsupportedVersion {
                path: path.to_path_buf(),
                found: format!("meta block {version}"),
                supported: "meta block 1 to 4".into(),
            });
        }
        if meta_size < META_FIXED_BYTES {
            return Err(r.format(format!(
                "meta block size field is {meta_size}, below the {META_FIXED_BYTES} bytes of its fixed fields"
            )));
        }
        r.need(meta_size as u64 - 4, &|| format!("the meta block ({meta_size} bytes)"))?;
        let measurement_setup = c_string(r.take(80, &|| "measurement setup".into())?);
        let image_sensor = c_string(r.take(80, &|| "image sensor".into())?);
        let light_source = c_string(r.take(80, &|| "light source".into())?);
        let pixels_per_mm = r.f32("pixels per mm")?;
        let rgb_scale = r.f32s::<3>("rgb scale")?;
        let cosine_flag = if version > 1 { Some(r.u32("meta.cosine_flag")? != 0) } else { None };
        let xml = if version > 2 {
            let n = r.u32("meta.xml_length")?;
            Some(String::from_utf8_lossy(r.take(n as usize, &|| format!("XML text of {n} bytes"))?).into_owned())
        } else {
            None
        };
        let channel_names = if version > 3 {
            let n = r.u32("meta.channel_count")?;
            if n != 3 {
                return Err(
                    r.format(format!("the meta block names {n} channels; this reader supports 3 (RGB or Y, U, V)"))
                );
            }
            let mut names = Vec::with_capacity(3);
            for i in 0..3 {
                let len = r.u32(format!("meta.channel[{i}].name_length"))?;
                names.push(c_string(r.take(len as usize, &|| format!("channel name {i} ({len} bytes)"))?));
            }
            names
        } else {
            vec!["R".into(), "G".into(), "B".into()]
        };
        let consumed = r.pos - meta_start;
        if consumed as u64 != meta_size as u64 {
            return Err(r.format(format!(
                "meta block size field says {meta_size} bytes, but its version {version} fields take {consumed}"
            )));
        }

        // 3. Sampling: views, each with its light list (identical for every view).
        let n_views = r.u32("views.count")?;
        if n_views == 0 {
            return Err(r.format("the sampling has no views"));
        }
        // Each view takes at least 12 bytes: check before reserving.
        r.need(n_views as u64 * 12, &|| format!("{n_views} views"))?;
        let mut view_angles = Vec::with_capacity(n_views as usize);
        let mut light_bytes: &[u8] = &[];
        let mut n_lights = 0u32;
        for v in 0..n_views {
            let theta = r.f32("view theta")?;
            let phi = r.f32("view phi")?;
            view_angles.push([theta, phi]);
            let nl = r.u32(format!("view[{v}].light_count"))?;
            if v == 0 {
                if nl == 0 {
                    return Err(r.format("view 0 has no lights"));
                }
                n_lights = nl;
            } else if nl != n_lights {
                return Err(r.format(format!(
                    "view {v} has {nl} lights but view 0 has {n_lights}; this reader needs one light list for all views"
                )));
            }
            let list = r.take(nl as usize * 8, &|| format!("the light list of view {v} ({nl} lights)"))?;
            if v == 0 {
                light_bytes = list;
            } else if list != light_bytes {
                let j = list.chunks(8).zip(light_bytes.chunks(8)).position(|(a, b)| a != b).unwrap_or(0);
                return Err(r.format(format!(
                    "the light list of view {v} differs from view 0's (first at light {j}); this reader needs \
                     one light list for all views"
                )));
            }
        }
        let light_angles: Vec<[f32; 2]> = light_bytes
            .chunks_exact(8)
            .map(|c| [f32::from_le_bytes([c[0], c[1], c[2], c[3]]), f32::from_le_bytes([c[4], c[5], c[6], c[7]])])
            .collect();
        let views = DirectionSet::from_angles(&dome_name(&view_angles, "dfmf-views"), view_angles)
            .map_err(|e| r.format(format!("view directions: {e}")))?;
        let lights = DirectionSet::from_angles(&dome_name(&light_angles, "dfmf-lights"), light_angles)
            .map_err(|e| r.format(format!("light directions: {e}")))?;

        // 4. Size.
        let width = r.u32("width")?;
        let height = r.u32("height")?;
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
            return Err(r.format(format!(
                "image size {width} x {height} texels is empty or exceeds the maximum side of {MAX_SIDE}"
            )));
        }

        // 5. Rotations.
        let mut rotations = Vec::new();
        if rotations_present {
            let n = r.u32("rotations.count")?;
            let raw = r.take(n as usize * 36, &|| format!("{n} rotation matrices"))?;
            rotations = raw
                .chunks_exact(36)
                .map(|m| {
                    std::array::from_fn(|i| f32::from_le_bytes([m[4 * i], m[4 * i + 1], m[4 * i + 2], m[4 * i + 3]]))
                })
                .collect();
        }

        // 6. Factorisation.
        let max_components = r.u32("max_components")?;
        let code = r.i32("colour_model")?;
        let colour_model = ColourModel::from_code(code).ok_or_else(|| {
            r.format(format!("unknown colour model {code} (this reader knows 0 = RGB and 11 = Ylog U/Y V/Y)"))
        })?;
        let colour_mean = r.f32s::<3>("colour mean")?;
        let colour_transform = r.f32s::<9>("colour transform")?;
        let rows = n_views as u64 * n_lights as u64;
        let cols = width as u64 * height as u64;
        let mut layout = Vec::with_capacity(3);
        for c in 0..3 {
            let size = r.u8(format!("channel[{c}].scalar_size"))?;
            let scalar = match size {
                2 => Precision::F16,
                4 => Precision::F32,
                _ => {
                    return Err(r.format(format!(
                        "channel {c}: scalar size {size}; DFMF stores 2 (f16) or 4 (f32) bytes a value"
                    )));
                }
            };
            let k = r.u32(format!("channel[{c}].components"))?;
            if k == 0 || k > MAX_COMPONENTS {
                return Err(r.format(format!("channel {c}: {k} components (must be 1 to {MAX_COMPONENTS})")));
            }
            let n_rows = r.u32(format!("channel[{c}].rows"))?;
            let n_cols = r.u32(format!("channel[{c}].cols"))?;
            if n_rows as u64 != rows {
                return Err(r.format(format!(
                    "channel {c}: inconsistent row count: U has {n_rows} rows but the sampling has \
                     {n_views} views x {n_lights} lights = {rows}"
                )));
            }
            if n_cols as u64 != cols {
                return Err(r.format(format!(
                    "channel {c}: inconsistent column count: SxV has {n_cols} columns but the image has \
                     {width} x {height} = {cols} texels"
                )));
            }
            let s = scalar.bytes();
            let k64 = k as u64;
            let need = (1 + rows + cols)
                .checked_mul(k64)
                .and_then(|n| n.checked_mul(s))
                .ok_or_else(|| r.format(format!("channel {c}: factor size overflows")))?;
            r.need(need, &|| format!("channel {c}'s factors (K = {k}, {rows} rows, {cols} columns)"))?;
            let singular = r.pos;
            let u = singular + (k64 * s) as usize;
            let sxv = u + (rows * k64 * s) as usize;
            r.pos = sxv + (cols * k64 * s) as usize;
            layout.push((scalar, k as usize, singular, u, sxv));
        }
        if r.pos != b.len() {
            return Err(r.format(format!(
                "{} unexpected bytes after the factorisation (the file must end there)",
                b.len() - r.pos
            )));
        }

        // 7. Validate every factor, then decode U.
        let mut channels = Vec::with_capacity(3);
        for (c, &(scalar, k, singular, u_off, sxv)) in layout.iter().enumerate() {
            let u_bytes = &b[u_off..sxv];
            let sxv_len = cols as usize * k * scalar.bytes() as usize;
            check_factors(path, c, "U", u_bytes, scalar, k)?;
            check_factors(path, c, "SxV", &b[sxv..sxv + sxv_len], scalar, k)?;
            let mut u = try_zeroed::<f32>(rows as usize * k)?;
            decode_into(u_bytes, scalar, &mut u);
            channels.push(Channel { scalar, k, u, sxv, singular });
        }
        let channels: [Channel; 3] = channels.try_into().map_err(|_| r.format("invariant: three channels"))?;

        let includes_cosine = cosine_flag.unwrap_or(false);
        let to_canonical = lights.directions().iter().map(|d| if includes_cosine { 1.0 } else { d.vec().z }).collect();
        let material = path
            .file_stem()
            .map(|s| s.to_string_lossy().split('_').next().unwrap_or_default().to_string())
            .filter(|s| !s.is_empty());
        let meta = BtfMeta {
            quantity: Quantity::ReflectanceCosine,
            source: format!("ubo2014-dfmf:{}", path.display()),
            material,
            units: "relative".into(),
            texel_mm: (pixels_per_mm.is_finite() && pixels_per_mm > 0.0).then(|| 1.0 / pixels_per_mm),
        };
        let info = DfmfInfo {
            file_bytes: b.len() as u64,
            meta_version: version,
            measurement_setup,
            image_sensor,
            light_source,
            pixels_per_mm,
            rgb_scale,
            cosine_flag,
            xml,
            channel_names,
            views: views.len(),
            lights: lights.len(),
            width,
            height,
            rotations_present,
            rotation_count: rotations.len(),
            max_components,
            colour_model,
            colour_mean,
            colour_transform,
            channels: channels.iter().map(|c| ChannelInfo { scalar: c.scalar, components: c.k as u32 }).collect(),
        };
        let fields = std::mem::take(&mut r.fields);
        Ok(Parsed { info, fields, views, lights, meta, colour_model, channels, rotations, to_canonical })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What the header says.
    pub fn info(&self) -> &DfmfInfo {
        &self.p.info
    }

    /// Where every integer field of the header lies (names as in [`HeaderField`]).
    pub fn header_fields(&self) -> &[HeaderField] {
        &self.p.fields
    }

    /// The rotation matrices (row-major), empty when the file has none.
    pub fn rotations(&self) -> &[[f32; 9]] {
        &self.p.rotations
    }

    /// The singular values of channel `c` (0..3) as stored (they are folded into SxV already).
    pub fn singular_values(&self, c: usize) -> Vec<f32> {
        let ch = &self.p.channels[c];
        let mut out = vec![0f32; ch.k];
        decode_into(&self.bytes[ch.singular..ch.singular + ch.k * ch.scalar.bytes() as usize], ch.scalar, &mut out);
        out
    }

    /// Whether the file's values include cos(theta_light) (its cosine flag).
    pub fn includes_cosine(&self) -> bool {
        self.p.info.cosine_flag.unwrap_or(false)
    }

    /// The file's column index of our texel (x, y): rows are flipped (module docs).
    #[inline]
    fn column(&self, x: u32, y: u32) -> usize {
        (self.p.info.height - 1 - y) as usize * self.p.info.width as usize + x as usize
    }

    /// The three factorised channels at (view, light, x, y), before the colour transform.
    /// Indices must be in range (may panic otherwise).
    #[inline]
    pub fn channels(&self, view: usize, light: usize, x: u32, y: u32) -> [f32; 3] {
        assert!(view < self.p.info.views && light < self.p.info.lights, "sample index out of range");
        let row = view * self.p.info.lights + light;
        let col = self.column(x, y);
        let b: &[u8] = &self.bytes;
        std::array::from_fn(|c| {
            let ch = &self.p.channels[c];
            let u = &ch.u[row * ch.k..(row + 1) * ch.k];
            let s = ch.scalar.bytes() as usize;
            let start = ch.sxv + col * ch.k * s;
            dot(u, &b[start..start + ch.k * s], ch.scalar)
        })
    }

    /// Sample (view, light, x, y) in the file's own quantity (its cosine flag says which),
    /// after the colour transform.
    #[inline]
    pub fn raw_sample(&self, view: usize, light: usize, x: u32, y: u32) -> Vec3 {
        self.p.colour_model.to_rgb(self.channels(view, light, x, y))
    }

    /// Fills `out` for `idx` serially, prefetching the factor rows of the sample
    /// [`PREFETCH_AHEAD`] places ahead (random batches are bound by memory latency).
    fn batch_serial(&self, idx: &[SampleIndex], out: &mut [Vec3]) {
        for (n, (o, i)) in out.iter_mut().zip(idx).enumerate() {
            if let Some(next) = idx.get(n + PREFETCH_AHEAD) {
                self.prefetch(next);
            }
            *o = self.sample(i.view as usize, i.light as usize, i.x, i.y);
        }
    }

    /// Hints the cache to load the factor rows of sample `i` (never faults, any index).
    #[inline]
    fn prefetch(&self, i: &SampleIndex) {
        let row = i.view as usize * self.p.info.lights + i.light as usize;
        let col = (self.p.info.height.wrapping_sub(1).wrapping_sub(i.y) as usize)
            .wrapping_mul(self.p.info.width as usize)
            .wrapping_add(i.x as usize);
        let base = self.bytes.as_ptr();
        for ch in &self.p.channels {
            let u = ch.u.as_ptr().wrapping_add(row.wrapping_mul(ch.k)) as *const u8;
            let len_u = ch.k * 4;
            let v = base.wrapping_add(ch.sxv.wrapping_add(col.wrapping_mul(ch.k * ch.scalar.bytes() as usize)));
            let len_v = ch.k * ch.scalar.bytes() as usize;
            for (p, len) in [(u, len_u), (v, len_v)] {
                let mut off = 0;
                while off < len.min(256) {
                    prefetch_line(p.wrapping_add(off));
                    off += 64;
                }
                prefetch_line(p.wrapping_add(len.min(256) - 1));
            }
        }
    }
}

/// How many samples ahead a batch prefetches.
const PREFETCH_AHEAD: usize = 8;

/// A cache prefetch hint for the line holding `p` (x86-64; a no-op elsewhere). Prefetches do
/// not fault and do not read memory architecturally, so any address is fine.
#[inline(always)]
fn prefetch_line(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: a prefetch is a hint: it never dereferences `p` architecturally and cannot fault.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(p as *const i8) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

impl SampleSource for DfmfFile {
    fn views(&self) -> &DirectionSet {
        &self.p.views
    }
    fn lights(&self) -> &DirectionSet {
        &self.p.lights
    }
    fn width(&self) -> u32 {
        self.p.info.width
    }
    fn height(&self) -> u32 {
        self.p.info.height
    }
    fn meta(&self) -> &BtfMeta {
        &self.p.meta
    }
    #[inline]
    fn sample(&self, view: usize, light: usize, x: u32, y: u32) -> Vec3 {
        self.raw_sample(view, light, x, y) * self.p.to_canonical[light]
    }
    /// Parallel over chunks of 1024 samples (each sample is independent; the factors are
    /// shared read-only). Sorting a chunk by row or column to share decoded factor rows was
    /// measured no faster on random batches: U rows are already f32, and SxV rows rarely repeat.
    fn sample_batch(&self, idx: &[SampleIndex], out: &mut [Vec3]) {
        const CHUNK: usize = 1024;
        if idx.len() <= 2 * CHUNK {
            self.batch_serial(idx, out);
        } else {
            out.par_chunks_mut(CHUNK).zip(idx.par_chunks(CHUNK)).for_each(|(o, i)| self.batch_serial(i, o));
        }
    }
}

/// Checks every scalar of a factor (finite; |x| <= MAX_FACTOR_MAGNITUDE), in parallel.
fn check_factors(path: &Path, c: usize, name: &str, bytes: &[u8], scalar: Precision, k: usize) -> Result<()> {
    let s = scalar.bytes() as usize;
    const CHUNK: usize = 1 << 16;
    let bad = bytes.par_chunks(CHUNK * s).enumerate().find_map_first(|(ci, chunk)| {
        chunk.chunks_exact(s).enumerate().find_map(|(i, v)| {
            let x = match scalar {
                Precision::F16 => f16::from_bits(u16::from_le_bytes([v[0], v[1]])).to_f32(),
                Precision::F32 => f32::from_le_bytes([v[0], v[1], v[2], v[3]]),
            };
            (!x.is_finite() || x.abs() > MAX_FACTOR_MAGNITUDE).then_some((ci * CHUNK + i, x))
        })
    });
    if let Some((i, x)) = bad {
        let what = format!("{}: channel {c} {name}[{}][{}]", path.display(), i / k, i % k);
        if !x.is_finite() {
            return Err(Error::NonFinite { what: format!("{what}: factor"), value: x });
        }
        return Err(Error::format(
            path,
            format!(
                "channel {c} {name}[{}][{}] = {x:e} exceeds the factor limit {MAX_FACTOR_MAGNITUDE:e}",
                i / k,
                i % k
            ),
        ));
    }
    Ok(())
}

/// Decodes little-endian scalars into `out` (`out.len()` values).
fn decode_into(bytes: &[u8], scalar: Precision, out: &mut [f32]) {
    match scalar {
        Precision::F16 => {
            for (o, v) in out.iter_mut().zip(bytes.chunks_exact(2)) {
                *o = f16::from_bits(u16::from_le_bytes([v[0], v[1]])).to_f32();
            }
        }
        Precision::F32 => {
            for (o, v) in out.iter_mut().zip(bytes.chunks_exact(4)) {
                *o = f32::from_le_bytes([v[0], v[1], v[2], v[3]]);
            }
        }
    }
}

/// 2^112 as f32: rescales the exponent of an f16 moved into f32 bit positions.
const F16_EXP_SCALE: f32 = f32::from_bits(0x7780_0000);

/// f16 bits -> f32 for finite values (normals and subnormals alike; every factor was checked
/// finite at open): the magnitude bits shifted into place, rescaled by 2^112, then the sign.
/// Branch-free, so the dot product below vectorises.
#[inline(always)]
fn f16_bits_to_f32(h: u16) -> f32 {
    let mag = f32::from_bits(((h & 0x7fff) as u32) << 13) * F16_EXP_SCALE;
    f32::from_bits(mag.to_bits() | (((h & 0x8000) as u32) << 16))
}

/// sum_k u[k] * v[k] with v stored as little-endian scalars. Eight lanes, reduced as
/// ((l0 + l4) + (l1 + l5)) + ((l2 + l6) + (l3 + l7)): the summation order of btf-extractor's
/// f16 path (AVX lanes), so both agree to the last bit there.
#[inline]
fn dot(u: &[f32], v: &[u8], scalar: Precision) -> f32 {
    let mut acc = [0f32; 8];
    match scalar {
        Precision::F16 => {
            let mut uc = u.chunks_exact(8);
            let mut vc = v.chunks_exact(16);
            for (a, b) in (&mut uc).zip(&mut vc) {
                for j in 0..8 {
                    acc[j] += a[j] * f16_bits_to_f32(u16::from_le_bytes([b[2 * j], b[2 * j + 1]]));
                }
            }
            for (j, (a, b)) in uc.remainder().iter().zip(vc.remainder().chunks_exact(2)).enumerate() {
                acc[j] += a * f16_bits_to_f32(u16::from_le_bytes([b[0], b[1]]));
            }
        }
        Precision::F32 => {
            let mut uc = u.chunks_exact(8);
            let mut vc = v.chunks_exact(32);
            for (a, b) in (&mut uc).zip(&mut vc) {
                for j in 0..8 {
                    acc[j] += a[j] * f32::from_le_bytes([b[4 * j], b[4 * j + 1], b[4 * j + 2], b[4 * j + 3]]);
                }
            }
            for (j, (a, b)) in uc.remainder().iter().zip(vc.remainder().chunks_exact(4)).enumerate() {
                acc[j] += a * f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
        }
    }
    let s: [f32; 4] = std::array::from_fn(|j| acc[j] + acc[j + 4]);
    (s[0] + s[1]) + (s[2] + s[3])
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

    #[test]
    fn f16_bit_conversion_is_exact_for_every_finite_value() {
        for h in 0..=u16::MAX {
            let x = f16::from_bits(h);
            if x.is_finite() {
                assert_eq!(f16_bits_to_f32(h).to_bits(), x.to_f32().to_bits(), "bits {h:#06x}");
            }
        }
    }

    #[test]
    fn dot_matches_plain_sum() {
        for k in [1usize, 7, 8, 9, 64, 65, 130] {
            let u: Vec<f32> = (0..k).map(|i| (i as f32 * 0.37).sin()).collect();
            let v: Vec<f32> = (0..k).map(|i| (i as f32 * 0.11).cos()).collect();
            let want: f64 = u.iter().zip(&v).map(|(a, b)| *a as f64 * f16::from_f32(*b).to_f64()).sum();
            let b16: Vec<u8> = v.iter().flat_map(|x| f16::from_f32(*x).to_le_bytes()).collect();
            assert!((dot(&u, &b16, Precision::F16) as f64 - want).abs() < 1e-5, "k={k}");
            let want: f64 = u.iter().zip(&v).map(|(a, b)| *a as f64 * *b as f64).sum();
            let b32: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            assert!((dot(&u, &b32, Precision::F32) as f64 - want).abs() < 1e-5, "k={k}");
        }
    }
}
