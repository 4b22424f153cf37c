//! UBO2003 and ATRIUM archives: a ZIP of images, one per (view, light) pair, whose file names
//! carry the angles, e.g. `tv030_pv030/00008 tl000 pl000 tv030 pv030.jpg` (theta and phi of the
//! light, then of the view, in degrees). UBO2003 stores 8-bit JPEGs, ATRIUM Radiance HDR images.
//!
//! # Decisions
//!
//! - **Decoded at open**, in parallel, into one dense buffer (8-bit for JPEG, f16 for HDR):
//!   training fetches samples in random order, and decoding an image per fetch would cost
//!   orders of magnitude more. The buffer's size (images x width x height x 3) is checked
//!   against a bound ([`Ubo2003Options::max_bytes`]) from the first image's header before it is
//!   allocated, every image must have that size, and each entry is read with a size cap, so a
//!   ZIP bomb or a lying header is an error. A full UBO2003 material (81 x 81 images of
//!   256 x 256) takes 1.3 GB.
//! - **Angles from names.** The four tokens `tlNNN plNNN tvNNN pvNNN` of the file name (the last
//!   path component, any order, integer or decimal degrees) give the directions; other tokens
//!   (the running number) are ignored. Views and lights are the distinct (theta, phi) pairs,
//!   sorted by theta then phi. Every (view, light) pair must have exactly one image.
//! - **Values.** JPEG bytes are 8-bit sRGB-encoded; by default they are decoded to linear with
//!   the sRGB curve ([`JpegTransfer::Srgb`]), or taken as `byte / 255` ([`JpegTransfer::Linear`]).
//!   Measured images include the light's cosine, so samples are
//!   [`Quantity::ReflectanceCosine`] as they are.
//! - **Orientation.** Images are read top row first, as their codecs store them (btf-extractor
//!   returns them the same way). ATRIUM's HDR files declare the Radiance orientation
//!   `+X W -Y H`; like btf-extractor we read them as `-Y W +X H` rows and flip them vertically
//!   (the only reading validated against the published images; we have none to check).
//! - Entries that are not `.jpg`/`.jpeg`/`.hdr` files (read-me files, folders) are skipped and
//!   listed in [`Ubo2003Info::skipped`]; JPEG and HDR images may not be mixed.

use std::io::{Cursor, Read, Write};
use std::path::{Path, PathBuf};

use glam::Vec3;
use half::f16;
use rayon::prelude::*;
use serde::Serialize;

use super::dfmf::Backing;
use crate::direction::DirectionSet;
use crate::error::{Error, Result};
use crate::samples::{BtfMeta, MAX_DENSE_BYTES, MAX_SIDE, Quantity, SampleSource, try_zeroed};

/// The largest single archive entry read (bytes, uncompressed).
pub const MAX_ENTRY_BYTES: u64 = 256 << 20;

/// The most images an archive may hold.
pub const MAX_IMAGES: usize = 1 << 20;

/// What kind of images an archive holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageKind {
    /// 8-bit JPEG (UBO2003).
    Jpeg,
    /// Radiance RGBE (ATRIUM HDR).
    Hdr,
}

/// How 8-bit JPEG values become linear sample values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum JpegTransfer {
    /// The sRGB decoding curve (IEC 61966-2-1).
    Srgb,
    /// `byte / 255`, no curve.
    Linear,
}

impl JpegTransfer {
    /// Linear value of an 8-bit code.
    pub fn decode(self, b: u8) -> f32 {
        let v = b as f32 / 255.0;
        match self {
            JpegTransfer::Linear => v,
            JpegTransfer::Srgb if v <= 0.04045 => v / 12.92,
            JpegTransfer::Srgb => ((v + 0.055) / 1.055).powf(2.4),
        }
    }

    /// The nearest 8-bit code of a linear value (clamped to [0, 1]).
    pub fn encode(self, v: f32) -> u8 {
        let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
        let e = match self {
            JpegTransfer::Linear => v,
            JpegTransfer::Srgb if v <= 0.0031308 => v * 12.92,
            JpegTransfer::Srgb => 1.055 * v.powf(1.0 / 2.4) - 0.055,
        };
        (e * 255.0).round() as u8
    }
}

/// Options of [`Ubo2003Archive::open_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ubo2003Options {
    /// How JPEG bytes become values.
    pub jpeg_transfer: JpegTransfer,
    /// The most bytes the decoded images may take.
    pub max_bytes: u64,
}

impl Default for Ubo2003Options {
    fn default() -> Self {
        Self { jpeg_transfer: JpegTransfer::Srgb, max_bytes: MAX_DENSE_BYTES }
    }
}

/// What an archive holds (for `btf info`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Ubo2003Info {
    /// Archive length in bytes.
    pub file_bytes: u64,
    /// Image kind.
    pub kind: ImageKind,
    /// Number of images (views x lights).
    pub images: usize,
    /// Number of views.
    pub views: usize,
    /// Number of lights.
    pub lights: usize,
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// JPEG transfer used.
    pub jpeg_transfer: JpegTransfer,
    /// Entries that are not images, skipped.
    pub skipped: Vec<String>,
    /// Bytes of the decoded images in memory.
    pub decoded_bytes: u64,
}

impl Ubo2003Info {
    /// A human-readable summary, one item per line (for `btf info`).
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let kind = match self.kind {
            ImageKind::Jpeg => format!("UBO2003 ZIP of 8-bit JPEGs (decoded as {:?})", self.jpeg_transfer),
            ImageKind::Hdr => "ATRIUM ZIP of Radiance HDR images".to_string(),
        };
        for (k, v) in [
            ("format", kind),
            ("texels", format!("{} x {}", self.width, self.height)),
            ("views x lights", format!("{} x {} = {} images", self.views, self.lights, self.images)),
            ("skipped entries", format!("{}", self.skipped.len())),
            (
                "size",
                format!(
                    "{:.2} MiB on disk, {:.2} MiB decoded",
                    self.file_bytes as f64 / (1u64 << 20) as f64,
                    self.decoded_bytes as f64 / (1u64 << 20) as f64
                ),
            ),
        ] {
            s.push_str(&format!("  {k:<18} {v}\n"));
        }
        s
    }
}

/// (theta_light, phi_light, theta_view, phi_view) in degrees from an entry name such as
/// `tv030_pv030/00008 tl000 pl000 tv030 pv030.jpg`, or `None` when a token is missing.
pub fn parse_angles(name: &str) -> Option<[f32; 4]> {
    let file = name.rsplit(['/', '\\']).next()?;
    let stem = file.rsplit_once('.').map_or(file, |(s, _)| s);
    let mut out = [None; 4];
    for tok in stem.split(|c: char| c.is_whitespace() || c == '_') {
        let slot = match tok.get(..2) {
            Some("tl") => 0,
            Some("pl") => 1,
            Some("tv") => 2,
            Some("pv") => 3,
            _ => continue,
        };
        let v: f32 = tok[2..].parse().ok()?;
        if !v.is_finite() {
            return None;
        }
        out[slot] = Some(v);
    }
    Some([out[0]?, out[1]?, out[2]?, out[3]?])
}

fn kind_of(name: &str) -> Option<ImageKind> {
    let lower = name.to_ascii_lowercase();
    if lower.ends_with(".jpg") || lower.ends_with(".jpeg") {
        Some(ImageKind::Jpeg)
    } else if lower.ends_with(".hdr") {
        Some(ImageKind::Hdr)
    } else {
        None
    }
}

/// Decoded pixels, [view][light][y][x][rgb].
enum Pixels {
    U8(Vec<u8>),
    F16(Vec<f16>),
}

/// The result of parsing: the summary only, or the decoded archive.
enum Parsed {
    Info(Ubo2003Info),
    Archive(Box<Ubo2003Archive>),
}

impl Parsed {
    fn archive(self) -> Result<Ubo2003Archive> {
        match self {
            Parsed::Archive(a) => Ok(*a),
            Parsed::Info(_) => Err(Error::InvalidArgument("invariant: the archive was decoded".into())),
        }
    }
}

/// An open UBO2003 / ATRIUM archive: every image decoded, a [`SampleSource`].
pub struct Ubo2003Archive {
    info: Ubo2003Info,
    views: DirectionSet,
    lights: DirectionSet,
    meta: BtfMeta,
    pixels: Pixels,
    lut: [f32; 256],
}

impl std::fmt::Debug for Ubo2003Archive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ubo2003Archive").field("info", &self.info).finish_non_exhaustive()
    }
}

/// Limits for one image decode.
fn limits() -> image::Limits {
    let mut l = image::Limits::default();
    l.max_image_width = Some(MAX_SIDE);
    l.max_image_height = Some(MAX_SIDE);
    l.max_alloc = Some(1 << 30);
    l
}

/// ATRIUM's `+X W -Y H` resolution line rewritten to `-Y W +X H` (rows); `None` when the file
/// has the standard orientation.
fn atrium_fix(data: &[u8]) -> Option<Vec<u8>> {
    let head = &data[..data.len().min(1 << 16)];
    let start = head.windows(2).position(|w| w == b"\n\n")? + 2;
    let end = start + head[start..].iter().position(|&c| c == b'\n')?;
    let line = std::str::from_utf8(&head[start..end]).ok()?;
    let t: Vec<&str> = line.split_whitespace().collect();
    if t.len() == 4 && t[0] == "+X" && t[2] == "-Y" {
        let mut out = data[..start].to_vec();
        out.extend_from_slice(format!("-Y {} +X {}", t[1], t[3]).as_bytes());
        out.extend_from_slice(&data[end..]);
        Some(out)
    } else {
        None
    }
}

/// One decoded image: (width, height, RGB values top row first).
enum Decoded {
    U8(u32, u32, Vec<u8>),
    F32(u32, u32, Vec<f32>),
}

/// Decodes one image that must be `expect` (width, height): its declared size is read first, so
/// an image that declares another size costs nothing to refuse, and the decoder may allocate
/// only what the expected size needs.
fn decode(data: &[u8], kind: ImageKind, expect: (u32, u32)) -> std::result::Result<Decoded, String> {
    let (data, flip) = match kind {
        ImageKind::Hdr => match atrium_fix(data) {
            Some(fixed) => (std::borrow::Cow::Owned(fixed), true),
            None => (std::borrow::Cow::Borrowed(data), false),
        },
        ImageKind::Jpeg => (std::borrow::Cow::Borrowed(data), false),
    };
    let format = match kind {
        ImageKind::Jpeg => image::ImageFormat::Jpeg,
        ImageKind::Hdr => image::ImageFormat::Hdr,
    };
    let mut probe = image::ImageReader::with_format(Cursor::new(&*data), format);
    probe.limits(limits());
    let declared = probe.into_dimensions().map_err(|e| e.to_string())?;
    if declared != expect {
        return Err(format!("{} x {} texels, the first image {} x {}", declared.0, declared.1, expect.0, expect.1));
    }
    let mut reader = image::ImageReader::with_format(Cursor::new(&*data), format);
    let mut l = limits();
    // RGB f32 of the expected size, twice (decoder buffer and conversion), and slack.
    l.max_alloc = Some(expect.0 as u64 * expect.1 as u64 * 12 * 2 + (1 << 20));
    reader.limits(l);
    let img = reader.decode().map_err(|e| e.to_string())?;
    let (w, h) = (img.width(), img.height());
    Ok(match kind {
        ImageKind::Jpeg => Decoded::U8(w, h, img.into_rgb8().into_raw()),
        ImageKind::Hdr => {
            let mut v = img.into_rgb32f().into_raw();
            if flip {
                let row = w as usize * 3;
                let rows: Vec<Vec<f32>> = v.chunks_exact(row).rev().map(<[f32]>::to_vec).collect();
                v = rows.concat();
            }
            Decoded::F32(w, h, v)
        }
    })
}

/// Reads entry `i` with the size cap.
fn read_entry<R: Read + std::io::Seek>(
    zip: &mut zip::ZipArchive<R>,
    i: usize,
    path: &Path,
) -> Result<(String, Vec<u8>)> {
    let entry = zip.by_index(i).map_err(|e| Error::format(path, format!("ZIP entry {i}: {e}")))?;
    let name = entry.name().map(|n| n.into_owned()).unwrap_or_else(|_| format!("entry {i}"));
    if entry.size() > MAX_ENTRY_BYTES {
        return Err(Error::format(
            path,
            format!("'{name}' claims {} bytes, over the {MAX_ENTRY_BYTES}-byte cap", entry.size()),
        ));
    }
    let mut data = Vec::new();
    entry
        .take(MAX_ENTRY_BYTES + 1)
        .read_to_end(&mut data)
        .map_err(|e| Error::format(path, format!("'{name}': {e}")))?;
    if data.len() as u64 > MAX_ENTRY_BYTES {
        return Err(Error::format(path, format!("'{name}' inflates past the {MAX_ENTRY_BYTES}-byte cap")));
    }
    Ok((name, data))
}

/// Sorted distinct (theta, phi) pairs.
fn distinct(pairs: impl Iterator<Item = [f32; 2]>) -> Vec<[f32; 2]> {
    let mut v: Vec<[f32; 2]> = pairs.collect();
    v.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    v.dedup();
    v
}

fn index_of(list: &[[f32; 2]], x: [f32; 2]) -> usize {
    list.binary_search_by(|a| a[0].total_cmp(&x[0]).then(a[1].total_cmp(&x[1])))
        .expect("invariant: the pair came from this list")
}

impl Ubo2003Archive {
    /// Opens and decodes an archive with the default options.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, Ubo2003Options::default())
    }

    /// Opens and decodes an archive (memory-mapped while decoding).
    pub fn open_with(path: impl AsRef<Path>, opts: Ubo2003Options) -> Result<Self> {
        let path = path.as_ref();
        Self::parse(&Backing::map(path)?, path, opts, true)?.archive()
    }

    /// Decodes an archive already in memory; `name` stands for it in messages.
    pub fn from_bytes(bytes: &[u8], name: impl Into<PathBuf>, opts: Ubo2003Options) -> Result<Self> {
        Self::parse(bytes, &name.into(), opts, true)?.archive()
    }

    /// What an archive holds, from its names and its first image's header only (nothing is
    /// decoded; the checks of [`open`](Self::open) on names, gaps and the size bound apply).
    pub fn inspect(path: impl AsRef<Path>) -> Result<Ubo2003Info> {
        let path = path.as_ref();
        match Self::parse(&Backing::map(path)?, path, Ubo2003Options::default(), false)? {
            Parsed::Info(i) => Ok(i),
            Parsed::Archive(a) => Ok(a.info),
        }
    }

    fn parse(bytes: &[u8], path: &Path, opts: Ubo2003Options, decode_images: bool) -> Result<Parsed> {
        let mut zip = zip::ZipArchive::new(Cursor::new(bytes))
            .map_err(|e| Error::format(path, format!("not a readable ZIP archive: {e}")))?;
        // 1. Names -> angles.
        let mut images: Vec<(usize, [f32; 4])> = Vec::new();
        let mut skipped = Vec::new();
        let mut kind = None;
        for i in 0..zip.len() {
            let name = match zip.name_for_index(i) {
                Some(Ok(n)) => n.into_owned(),
                _ => return Err(Error::format(path, format!("ZIP entry {i} has an unreadable name"))),
            };
            let Some(k) = kind_of(&name).filter(|_| !name.ends_with('/')) else {
                skipped.push(name);
                continue;
            };
            if *kind.get_or_insert(k) != k {
                return Err(Error::format(path, format!("'{name}': the archive mixes JPEG and HDR images")));
            }
            let a = parse_angles(&name).ok_or_else(|| {
                Error::format(path, format!("cannot read the angles from '{name}' (expected tlNNN plNNN tvNNN pvNNN)"))
            })?;
            if images.len() >= MAX_IMAGES {
                return Err(Error::format(path, format!("more than {MAX_IMAGES} images")));
            }
            images.push((i, a));
        }
        let kind = kind.ok_or_else(|| Error::format(path, "the archive holds no .jpg or .hdr images"))?;
        let view_list = distinct(images.iter().map(|(_, a)| [a[2], a[3]]));
        let light_list = distinct(images.iter().map(|(_, a)| [a[0], a[1]]));
        let (nv, nl) = (view_list.len(), light_list.len());
        // 2. Slot of each image; duplicates and gaps are errors.
        let mut slot: Vec<Option<usize>> = vec![None; nv * nl];
        for &(i, a) in &images {
            let s = index_of(&view_list, [a[2], a[3]]) * nl + index_of(&light_list, [a[0], a[1]]);
            if let Some(j) = slot[s].replace(i) {
                return Err(Error::format(
                    path,
                    format!(
                        "two images for light ({}, {}) and view ({}, {}) degrees: entries {j} and {i}",
                        a[0], a[1], a[2], a[3]
                    ),
                ));
            }
        }
        if let Some(s) = slot.iter().position(Option::is_none) {
            let missing = slot.iter().filter(|s| s.is_none()).count();
            let (v, l) = (view_list[s / nl], light_list[s % nl]);
            return Err(Error::format(
                path,
                format!(
                    "{missing} of the {} (view, light) images are missing, e.g. light ({}, {}) view ({}, {}) degrees",
                    nv * nl,
                    l[0],
                    l[1],
                    v[0],
                    v[1]
                ),
            ));
        }
        let to_set = |name: &str, list: &[[f32; 2]]| {
            DirectionSet::from_angles(name, list.iter().map(|a| [a[0].to_radians(), a[1].to_radians()]).collect())
                .map_err(|e| Error::format(path, format!("{name} directions: {e}")))
        };
        let views = to_set("ubo2003-views", &view_list)?;
        let lights = to_set("ubo2003-lights", &light_list)?;

        // 3. Size from the first image, bounded before the buffer is allocated.
        let first = slot[0].expect("invariant: no gaps");
        let (_, data) = read_entry(&mut zip, first, path)?;
        let format = if kind == ImageKind::Jpeg { image::ImageFormat::Jpeg } else { image::ImageFormat::Hdr };
        let probe = atrium_fix(&data).unwrap_or(data);
        let mut reader = image::ImageReader::with_format(Cursor::new(&probe), format);
        reader.limits(limits());
        let (width, height) = reader.into_dimensions().map_err(|e| Error::format(path, format!("first image: {e}")))?;
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
            return Err(Error::format(path, format!("images of {width} x {height} texels")));
        }
        let per = width as u64 * height as u64 * 3;
        let scalar = if kind == ImageKind::Jpeg { 1 } else { 2 };
        let total = per * (nv * nl) as u64;
        if total * scalar > opts.max_bytes {
            return Err(Error::InvalidSize(format!(
                "{}: {} images of {width} x {height} need {:.2} GiB decoded, over the {:.2} GiB limit",
                path.display(),
                nv * nl,
                (total * scalar) as f64 / (1u64 << 30) as f64,
                opts.max_bytes as f64 / (1u64 << 30) as f64
            )));
        }
        let slice = per as usize;
        let check = |name: &str, w: u32, h: u32| {
            if (w, h) != (width, height) {
                return Err(Error::format(path, format!("'{name}' is {w} x {h}, the first image {width} x {height}")));
            }
            Ok(())
        };
        let decode_slot = |zip: &mut zip::ZipArchive<Cursor<&[u8]>>, s: usize| -> Result<(String, Decoded)> {
            let (name, data) = read_entry(zip, slot[s].expect("invariant: no gaps"), path)?;
            let d = decode(&data, kind, (width, height)).map_err(|e| Error::format(path, format!("'{name}': {e}")))?;
            Ok((name, d))
        };
        let info = Ubo2003Info {
            file_bytes: bytes.len() as u64,
            kind,
            images: nv * nl,
            views: nv,
            lights: nl,
            width,
            height,
            jpeg_transfer: opts.jpeg_transfer,
            skipped,
            decoded_bytes: total * scalar,
        };
        if !decode_images {
            return Ok(Parsed::Info(info));
        }
        // 4. Decode in parallel, each worker with its own handle on the archive.
        let pixels = match kind {
            ImageKind::Jpeg => {
                let mut buf = try_zeroed::<u8>(total as usize)?;
                buf.par_chunks_mut(slice).enumerate().try_for_each_init(
                    || zip.clone(),
                    |z, (s, out)| {
                        let (name, d) = decode_slot(z, s)?;
                        let Decoded::U8(w, h, v) = d else { unreachable!("JPEG decodes to bytes") };
                        check(&name, w, h)?;
                        out.copy_from_slice(&v);
                        Ok::<(), Error>(())
                    },
                )?;
                Pixels::U8(buf)
            }
            ImageKind::Hdr => {
                let mut buf = try_zeroed::<f16>(total as usize)?;
                buf.par_chunks_mut(slice).enumerate().try_for_each_init(
                    || zip.clone(),
                    |z, (s, out)| {
                        let (name, d) = decode_slot(z, s)?;
                        let Decoded::F32(w, h, v) = d else { unreachable!("HDR decodes to floats") };
                        check(&name, w, h)?;
                        for (o, x) in out.iter_mut().zip(&v) {
                            if !x.is_finite() {
                                return Err(Error::NonFinite {
                                    what: format!("{}: '{name}'", path.display()),
                                    value: *x,
                                });
                            }
                            *o = f16::from_f32(*x);
                        }
                        Ok(())
                    },
                )?;
                Pixels::F16(buf)
            }
        };
        let lut = std::array::from_fn(|b| opts.jpeg_transfer.decode(b as u8));
        let material = path
            .file_stem()
            .map(|s| s.to_string_lossy().trim_start_matches("UBO_").to_ascii_lowercase())
            .filter(|s| !s.is_empty());
        let meta = BtfMeta {
            quantity: Quantity::ReflectanceCosine,
            source: format!("ubo2003-zip:{}", path.display()),
            material,
            units: "relative".into(),
            texel_mm: None,
        };
        Ok(Parsed::Archive(Box::new(Self { info, views, lights, meta, pixels, lut })))
    }

    /// What the archive holds.
    pub fn info(&self) -> &Ubo2003Info {
        &self.info
    }

    /// The 8-bit code of a JPEG archive at (view, light, x, y), `None` for HDR archives.
    pub fn code(&self, view: usize, light: usize, x: u32, y: u32) -> Option<[u8; 3]> {
        match &self.pixels {
            Pixels::U8(v) => {
                let o = self.offset(view, light, x, y);
                Some([v[o], v[o + 1], v[o + 2]])
            }
            Pixels::F16(_) => None,
        }
    }

    #[inline]
    fn offset(&self, view: usize, light: usize, x: u32, y: u32) -> usize {
        let (w, h) = (self.info.width as usize, self.info.height as usize);
        (((view * self.info.lights + light) * h + y as usize) * w + x as usize) * 3
    }
}

impl SampleSource for Ubo2003Archive {
    fn views(&self) -> &DirectionSet {
        &self.views
    }
    fn lights(&self) -> &DirectionSet {
        &self.lights
    }
    fn width(&self) -> u32 {
        self.info.width
    }
    fn height(&self) -> u32 {
        self.info.height
    }
    fn meta(&self) -> &BtfMeta {
        &self.meta
    }
    #[inline]
    fn sample(&self, view: usize, light: usize, x: u32, y: u32) -> Vec3 {
        assert!(view < self.info.views && light < self.info.lights, "sample index out of range");
        let o = self.offset(view, light, x, y);
        match &self.pixels {
            Pixels::U8(v) => {
                Vec3::new(self.lut[v[o] as usize], self.lut[v[o + 1] as usize], self.lut[v[o + 2] as usize])
            }
            Pixels::F16(v) => Vec3::new(v[o].to_f32(), v[o + 1].to_f32(), v[o + 2].to_f32()),
        }
    }
}

// ---- fixture writer ----

/// The image format of [`write_ubo2003_zip`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FixtureImage {
    /// JPEG at a quality (1-100), values encoded with a transfer curve.
    Jpeg {
        /// Encoder quality.
        quality: u8,
        /// Linear value -> 8-bit code.
        transfer: JpegTransfer,
    },
    /// Radiance HDR; `atrium` writes ATRIUM's `+X W -Y H` orientation (rows stored bottom-up).
    Hdr {
        /// ATRIUM orientation.
        atrium: bool,
    },
}

/// Whole degrees of an angle in radians, or an error (archive names hold whole degrees).
fn whole_degrees(rad: f32, what: &str) -> Result<u32> {
    let d = rad.to_degrees().rem_euclid(360.0);
    let r = d.round();
    if (d - r).abs() > 1e-3 {
        return Err(Error::InvalidArgument(format!("{what} angle {d} degrees is not a whole number of degrees")));
    }
    Ok(r as u32 % 360)
}

/// Writes `src` as a UBO2003-style ZIP archive (our own writer: stored or deflated entries, no
/// ZIP64, so at most 65,535 images and 4 GiB). Entry names follow the UBO2003 pattern; every
/// angle must be a whole number of degrees. For tests and small fixtures.
pub fn write_ubo2003_zip<S: SampleSource + ?Sized>(
    src: &S,
    path: &Path,
    image: FixtureImage,
    deflate: bool,
) -> Result<()> {
    let (nv, nl, w, h) = (src.views().len(), src.lights().len(), src.width(), src.height());
    if nv * nl > 65_535 {
        return Err(Error::InvalidArgument("more than 65,535 images need ZIP64, which this writer lacks".into()));
    }
    let mut entries = Vec::with_capacity(nv * nl);
    for v in 0..nv {
        let [tv, pv] = src.views().angles()[v];
        let (tv, pv) = (whole_degrees(tv, "view theta")?, whole_degrees(pv, "view phi")?);
        for l in 0..nl {
            let [tl, pl] = src.lights().angles()[l];
            let (tl, pl) = (whole_degrees(tl, "light theta")?, whole_degrees(pl, "light phi")?);
            let ext = if matches!(image, FixtureImage::Jpeg { .. }) { "jpg" } else { "hdr" };
            let name = format!("tv{tv:03}_pv{pv:03}/{:05} tl{tl:03} pl{pl:03} tv{tv:03} pv{pv:03}.{ext}", v * nl + l);
            let mut rgb = Vec::with_capacity((w * h) as usize);
            for y in 0..h {
                for x in 0..w {
                    rgb.push(src.sample(v, l, x, y));
                }
            }
            let mut data = Vec::new();
            match image {
                FixtureImage::Jpeg { quality, transfer } => {
                    let bytes: Vec<u8> = rgb.iter().flat_map(|c| c.to_array().map(|x| transfer.encode(x))).collect();
                    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, quality)
                        .encode(&bytes, w, h, image::ExtendedColorType::Rgb8)
                        .map_err(|e| Error::Image { path: path.into(), why: e.to_string() })?;
                }
                FixtureImage::Hdr { atrium } => {
                    let mut px: Vec<image::Rgb<f32>> =
                        rgb.iter().map(|c| image::Rgb(c.max(Vec3::ZERO).to_array())).collect();
                    if atrium {
                        px = px.chunks_exact(w as usize).rev().flatten().copied().collect();
                    }
                    image::codecs::hdr::HdrEncoder::new(&mut data)
                        .encode(&px, w as usize, h as usize)
                        .map_err(|e| Error::Image { path: path.into(), why: e.to_string() })?;
                    if atrium {
                        let from = format!("-Y {h} +X {w}");
                        let at = data.windows(from.len()).position(|s| s == from.as_bytes()).ok_or_else(|| {
                            Error::Image { path: path.into(), why: "HDR encoder wrote no resolution line".into() }
                        })?;
                        data.splice(at..at + from.len(), format!("+X {h} -Y {w}").into_bytes());
                    }
                }
            }
            entries.push((name, data));
        }
    }
    let zip = zip_bytes(&entries, deflate)?;
    crate::fs::write_bytes_atomic(path, &zip)
}

/// A ZIP archive of `entries` (name, data): stored or deflated, DOS time 1980-01-01.
pub fn zip_bytes(entries: &[(String, Vec<u8>)], deflate: bool) -> Result<Vec<u8>> {
    let too_big = || Error::InvalidArgument("archive exceeds 4 GiB or 65,535 entries (no ZIP64)".into());
    if entries.len() > 65_535 {
        return Err(too_big());
    }
    let mut out = Vec::new();
    let mut central = Vec::new();
    let (date, time) = (0x21u16, 0u16);
    for (name, data) in entries {
        let mut crc = flate2::Crc::new();
        crc.update(data);
        let stored;
        let (method, body): (u16, &[u8]) = if deflate {
            let mut e = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::default());
            e.write_all(data).map_err(|e| Error::io("<zip>", e))?;
            stored = e.finish().map_err(|e| Error::io("<zip>", e))?;
            (8, &stored)
        } else {
            (0, data)
        };
        let offset = u32::try_from(out.len()).map_err(|_| too_big())?;
        let (csize, usize_) =
            (u32::try_from(body.len()).map_err(|_| too_big())?, u32::try_from(data.len()).map_err(|_| too_big())?);
        let n = u16::try_from(name.len()).map_err(|_| too_big())?;
        let common = |v: &mut Vec<u8>| {
            v.extend_from_slice(&20u16.to_le_bytes()); // version needed
            v.extend_from_slice(&0x0800u16.to_le_bytes()); // UTF-8 names
            v.extend_from_slice(&method.to_le_bytes());
            v.extend_from_slice(&time.to_le_bytes());
            v.extend_from_slice(&date.to_le_bytes());
            v.extend_from_slice(&crc.sum().to_le_bytes());
            v.extend_from_slice(&csize.to_le_bytes());
            v.extend_from_slice(&usize_.to_le_bytes());
            v.extend_from_slice(&n.to_le_bytes());
            v.extend_from_slice(&0u16.to_le_bytes()); // extra length
        };
        out.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        common(&mut out);
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(body);
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&20u16.to_le_bytes()); // version made by
        common(&mut central);
        central.extend_from_slice(&[0u8; 6]); // comment length, disk, internal attributes
        central.extend_from_slice(&0u32.to_le_bytes()); // external attributes
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(name.as_bytes());
    }
    let cd_offset = u32::try_from(out.len()).map_err(|_| too_big())?;
    let cd_size = u32::try_from(central.len()).map_err(|_| too_big())?;
    out.extend_from_slice(&central);
    out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    out.extend_from_slice(&[0u8; 4]); // disk numbers
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&cd_size.to_le_bytes());
    out.extend_from_slice(&cd_offset.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes()); // comment length
    u32::try_from(out.len()).map_err(|_| too_big())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_from_names() {
        assert_eq!(parse_angles("tv030_pv030/00008 tl000 pl000 tv030 pv030.jpg"), Some([0.0, 0.0, 30.0, 30.0]));
        assert_eq!(parse_angles("x/00001 tl075 pl345 tv015 pv060.hdr"), Some([75.0, 345.0, 15.0, 60.0]));
        assert_eq!(parse_angles("a tl007.5 pl010 tv000 pv000.jpg"), Some([7.5, 10.0, 0.0, 0.0]));
        assert_eq!(parse_angles("tv030_pv030/00008 tl000 pl000 tv030.jpg"), None);
        assert_eq!(parse_angles("00008 tlabc pl000 tv030 pv030.jpg"), None);
        assert_eq!(parse_angles("readme.txt"), None);
    }

    #[test]
    fn srgb_codes_round_trip() {
        for t in [JpegTransfer::Srgb, JpegTransfer::Linear] {
            for b in 0..=255u8 {
                assert_eq!(t.encode(t.decode(b)), b, "{t:?} {b}");
            }
        }
        assert!((JpegTransfer::Srgb.decode(255) - 1.0).abs() < 1e-6);
        assert!((JpegTransfer::Srgb.decode(128) - 0.2158605).abs() < 1e-5);
    }

    #[test]
    fn atrium_resolution_line_is_rewritten() {
        let data = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n+X 4 -Y 6\nDATA".to_vec();
        let fixed = atrium_fix(&data).unwrap();
        assert_eq!(&fixed[..], &b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 4 +X 6\nDATA"[..]);
        assert!(atrium_fix(b"#?RADIANCE\n\n-Y 4 +X 6\n").is_none());
    }
}
