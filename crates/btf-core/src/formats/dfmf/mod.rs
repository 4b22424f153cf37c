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
//! - **Orientation.** The file's texel columns run `col = y_file * width + x`; our row `y` is the
//!   file's row `height - 1 - y`, as in btf-extractor and the renderer whose reader it ships,
//!   whose right-handed frame has its binormal along decreasing `y_file`: with the flip that is
//!   our +y (increasing rows), so the file's directions and its grid agree in our frame (the
//!   parallax offset moves along v as the measurement does). Bonn's btflib displays `y_file = 0`
//!   at the top, so our top-row-first slices show a file upside down against it. The azimuth's
//!   sense is stated nowhere in words: [`crate::frame_check`] measures it from a file.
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
//! Writing: [`write`](mod@write) (truncated SVD of any [`SampleSource`], the way Bonn compresses).

pub mod svd;
pub mod write;

mod colour;
mod decode;
mod header;

use std::path::{Path, PathBuf};

use glam::Vec3;
use rayon::prelude::*;

use crate::direction::DirectionSet;
use crate::error::{Error, Result};
use crate::samples::{BtfMeta, Precision, SampleIndex, SampleSource, prefetch_line, read_prefetched};
use decode::{decode_into, dot};

pub use colour::{COLOUR_EPS, ColourModel, MAX_CHROMA_RATIO, MAX_LOG_LUMINANCE, YUV_TO_RGB, rgb_to_yuv_matrix};
pub use header::{ChannelInfo, DfmfInfo, HeaderField};
pub use write::{DfmfFactors, DfmfHeader, FactorChannel, FactorReport, FactorizeOptions, factorize, write_dfmf};

/// The file signature. An `R` right after it says that rotation matrices are present.
pub const SIGNATURE: &[u8; 9] = b"!DFMF08FC";

/// Bytes of the fixed part of the meta block (size, version, three `char[80]`, pixels per mm,
/// RGB scale).
pub const META_FIXED_BYTES: u32 = 4 + 4 + 3 * 80 + 4 + 12;

/// The most components per channel accepted (2^16). With factors bounded by
/// [`MAX_FACTOR_MAGNITUDE`], no sum of products can overflow f32.
pub const MAX_COMPONENTS: u32 = 1 << 16;

/// The largest factor magnitude accepted (f32 files). Measured data is many orders below it.
pub const MAX_FACTOR_MAGNITUDE: f32 = 1e15;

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
        let parts = match header::parse_parts(&bytes, &path, marker) {
            Err(e) if marker => header::parse_parts(&bytes, &path, false).map_err(|_| e)?,
            other => other?,
        };
        Ok(Self { path, bytes, p: parts })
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
        read_prefetched(
            idx,
            out,
            PREFETCH_AHEAD,
            |i| self.prefetch(i),
            |i| self.sample(i.view as usize, i.light as usize, i.x, i.y),
        );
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
