//! The header of a DFMF file: its fields read in order (signature, meta block, sampling, size,
//! rotations, factor layout), every count checked against the bytes left before anything is
//! allocated, and what it says ([`DfmfInfo`]).

use std::path::Path;

use serde::Serialize;

use super::colour::ColourModel;
use super::decode::{check_factors, decode_into};
use super::{Channel, MAX_COMPONENTS, META_FIXED_BYTES, Parsed, SIGNATURE};
use crate::direction::DirectionSet;
use crate::error::{Error, Result};
use crate::samples::{BtfMeta, MAX_SIDE, Precision, Quantity, try_zeroed};

/// Where one integer header field lies in a file (for tools and the mutation tests).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct HeaderField {
    /// What it is (`meta.version`, `channel[1].rows`, ...).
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

/// Parses and validates a whole file, field block by field block in the file's order.
pub(super) fn parse_parts(b: &[u8], path: &Path, rotations_present: bool) -> Result<Parsed> {
    let mut r = Reader { b, pos: 0, path, fields: Vec::new() };
    read_signature(&mut r, rotations_present)?;
    let meta = read_meta(&mut r)?;
    let (views, lights) = read_sampling(&mut r)?;
    let (width, height) = read_size(&mut r)?;
    let rotations = if rotations_present { read_rotations(&mut r)? } else { Vec::new() };
    let factors = read_factor_layout(&mut r, views.len() as u64 * lights.len() as u64, width, height)?;
    if r.pos != b.len() {
        return Err(r.format(format!(
            "{} unexpected bytes after the factorisation (the file must end there)",
            b.len() - r.pos
        )));
    }
    let channels = decode_channels(b, path, &factors.layout, width as usize * height as usize)?;
    let channels: [Channel; 3] = channels.try_into().map_err(|_| r.format("invariant: three channels"))?;

    let includes_cosine = meta.cosine_flag.unwrap_or(false);
    let to_canonical = lights.directions().iter().map(|d| if includes_cosine { 1.0 } else { d.vec().z }).collect();
    let material = path
        .file_stem()
        .map(|s| s.to_string_lossy().split('_').next().unwrap_or_default().to_string())
        .filter(|s| !s.is_empty());
    let btf_meta = BtfMeta {
        quantity: Quantity::ReflectanceCosine,
        source: format!("ubo2014-dfmf:{}", path.display()),
        material,
        units: "relative".into(),
        texel_mm: (meta.pixels_per_mm.is_finite() && meta.pixels_per_mm > 0.0).then(|| 1.0 / meta.pixels_per_mm),
    };
    let info = DfmfInfo {
        file_bytes: b.len() as u64,
        meta_version: meta.version,
        measurement_setup: meta.measurement_setup,
        image_sensor: meta.image_sensor,
        light_source: meta.light_source,
        pixels_per_mm: meta.pixels_per_mm,
        rgb_scale: meta.rgb_scale,
        cosine_flag: meta.cosine_flag,
        xml: meta.xml,
        channel_names: meta.channel_names,
        views: views.len(),
        lights: lights.len(),
        width,
        height,
        rotations_present,
        rotation_count: rotations.len(),
        max_components: factors.max_components,
        colour_model: factors.colour_model,
        colour_mean: factors.colour_mean,
        colour_transform: factors.colour_transform,
        channels: channels.iter().map(|c| ChannelInfo { scalar: c.scalar, components: c.k as u32 }).collect(),
    };
    let fields = std::mem::take(&mut r.fields);
    let colour_model = factors.colour_model;
    Ok(Parsed { info, fields, views, lights, meta: btf_meta, colour_model, channels, rotations, to_canonical })
}

/// The signature, and the `R` marker when the caller reads the file as having rotations.
fn read_signature(r: &mut Reader<'_>, rotations_present: bool) -> Result<()> {
    let b = r.b;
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
    Ok(())
}

/// What the meta block says.
struct MetaBlock {
    version: u32,
    measurement_setup: String,
    image_sensor: String,
    light_source: String,
    pixels_per_mm: f32,
    rgb_scale: [f32; 3],
    cosine_flag: Option<bool>,
    xml: Option<String>,
    channel_names: Vec<String>,
}

/// The meta block (versions 1 to 4), whose size field must match what its version's fields take.
fn read_meta(r: &mut Reader<'_>) -> Result<MetaBlock> {
    let meta_start = r.pos;
    let meta_size = r.u32("meta.size")?;
    let version = r.u32("meta.version")?;
    if !(1..=4).contains(&version) {
        return Err(Error::UnsupportedVersion {
            path: r.path.to_path_buf(),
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
    let cosine_flag = if version > 1 {
        match r.u32("meta.cosine_flag")? {
            0 => Some(false),
            1 => Some(true),
            f => return Err(r.format(format!("the cosine flag is {f}; it is 0 (values exclude cos theta) or 1"))),
        }
    } else {
        None
    };
    let xml = if version > 2 {
        let n = r.u32("meta.xml_length")?;
        Some(String::from_utf8_lossy(r.take(n as usize, &|| format!("XML text of {n} bytes"))?).into_owned())
    } else {
        None
    };
    let channel_names = if version > 3 {
        let n = r.u32("meta.channel_count")?;
        if n != 3 {
            return Err(r.format(format!("the meta block names {n} channels; this reader supports 3 (RGB or Y, U, V)")));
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
    Ok(MetaBlock {
        version,
        measurement_setup,
        image_sensor,
        light_source,
        pixels_per_mm,
        rgb_scale,
        cosine_flag,
        xml,
        channel_names,
    })
}

/// The sampling: views, each with its light list (identical for every view).
fn read_sampling(r: &mut Reader<'_>) -> Result<(DirectionSet, DirectionSet)> {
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
    Ok((views, lights))
}

/// The image size in texels.
fn read_size(r: &mut Reader<'_>) -> Result<(u32, u32)> {
    let width = r.u32("width")?;
    let height = r.u32("height")?;
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(r.format(format!(
            "image size {width} x {height} texels is empty or exceeds the maximum side of {MAX_SIDE}"
        )));
    }
    Ok((width, height))
}

/// The rotation block: a count and that many row-major 3 x 3 matrices.
fn read_rotations(r: &mut Reader<'_>) -> Result<Vec<[f32; 9]>> {
    let n = r.u32("rotations.count")?;
    let raw = r.take(n as usize * 36, &|| format!("{n} rotation matrices"))?;
    Ok(raw
        .chunks_exact(36)
        .map(|m| std::array::from_fn(|i| f32::from_le_bytes([m[4 * i], m[4 * i + 1], m[4 * i + 2], m[4 * i + 3]])))
        .collect())
}

/// Where one channel's factors lie in the file.
struct ChannelLayout {
    scalar: Precision,
    k: usize,
    /// Byte offsets of the singular values, U and SxV.
    singular: usize,
    u: usize,
    sxv: usize,
}

/// What the factorisation block's header says, and where each channel's factors lie.
struct FactorBlock {
    max_components: u32,
    colour_model: ColourModel,
    colour_mean: [f32; 3],
    colour_transform: [f32; 9],
    layout: Vec<ChannelLayout>,
}

/// The factorisation block: the colour model and, per channel, its header; skips over the
/// factors after checking that the file holds them (`rows` (view, light) pairs, `width` x
/// `height` texel columns).
fn read_factor_layout(r: &mut Reader<'_>, rows: u64, width: u32, height: u32) -> Result<FactorBlock> {
    let max_components = r.u32("max_components")?;
    let code = r.i32("colour_model")?;
    let colour_model = ColourModel::from_code(code).ok_or_else(|| {
        r.format(format!("unknown colour model {code} (this reader knows 0 = RGB and 11 = Ylog U/Y V/Y)"))
    })?;
    let colour_mean = r.f32s::<3>("colour mean")?;
    let colour_transform = r.f32s::<9>("colour transform")?;
    if let Some(v) = colour_mean.iter().chain(&colour_transform).find(|v| !v.is_finite()) {
        return Err(r.format(format!("the colour mean or transform holds {v}; every entry must be finite")));
    }
    let cols = width as u64 * height as u64;
    let mut layout = Vec::with_capacity(3);
    for c in 0..3 {
        let size = r.u8(format!("channel[{c}].scalar_size"))?;
        let scalar = match size {
            2 => Precision::F16,
            4 => Precision::F32,
            _ => {
                return Err(
                    r.format(format!("channel {c}: scalar size {size}; DFMF stores 2 (f16) or 4 (f32) bytes a value"))
                );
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
                "channel {c}: inconsistent row count: U has {n_rows} rows but the sampling has {rows} (view, light) pairs"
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
        layout.push(ChannelLayout { scalar, k: k as usize, singular, u, sxv });
    }
    Ok(FactorBlock { max_components, colour_model, colour_mean, colour_transform, layout })
}

/// Validates every factor of every channel (`cols` texel columns), then decodes U to f32.
fn decode_channels(b: &[u8], path: &Path, layout: &[ChannelLayout], cols: usize) -> Result<Vec<Channel>> {
    let mut channels = Vec::with_capacity(layout.len());
    for (c, l) in layout.iter().enumerate() {
        let u_bytes = &b[l.u..l.sxv];
        let sxv_len = cols * l.k * l.scalar.bytes() as usize;
        let singular_bytes = &b[l.singular..l.u];
        check_factors(path, c, "singular values", singular_bytes, l.scalar, l.k)?;
        check_factors(path, c, "U", u_bytes, l.scalar, l.k)?;
        check_factors(path, c, "SxV", &b[l.sxv..l.sxv + sxv_len], l.scalar, l.k)?;
        let mut u = try_zeroed::<f32>(u_bytes.len() / l.scalar.bytes() as usize)?;
        decode_into(u_bytes, l.scalar, &mut u);
        channels.push(Channel { scalar: l.scalar, k: l.k, u, sxv: l.sxv, singular: l.singular });
    }
    Ok(channels)
}
