//! Dense samples as safetensors (`docs/FORMATS.md`, "Samples file").
//!
//! Tensors: `samples` (F16 or F32, shape [views, lights, height, width, 3]), `view_angles` and
//! `light_angles` (F32, shape [n, 2]: theta, phi in radians). Metadata: `format` =
//! `btf-synth.samples`, `format_version` = `1`, `meta` = the JSON of [`BtfMeta`], `view_set` and
//! `light_set` = the direction sets' names.

use std::path::Path;

use crate::direction::DirectionSet;
use crate::error::{Error, Result};
use crate::formats::tensors::{TensorFile, TensorWriter};
use crate::samples::{BtfMeta, BtfSamples, SampleSource, SampleValues};

/// The `format` metadata value of a samples file.
pub const SAMPLES_FORMAT: &str = "btf-synth.samples";
/// The format version this build writes and reads.
pub const SAMPLES_FORMAT_VERSION: &str = "1";

/// Writes `btf` to `path` atomically.
pub fn save_samples(btf: &BtfSamples, path: &Path) -> Result<()> {
    let shape = [btf.views().len(), btf.lights().len(), btf.height() as usize, btf.width() as usize, 3];
    let flat = |s: &DirectionSet| s.angles().iter().flatten().copied().collect::<Vec<f32>>();
    let mut w = TensorWriter::new();
    w.meta("format", SAMPLES_FORMAT)
        .meta("format_version", SAMPLES_FORMAT_VERSION)
        .meta("meta", serde_json::to_string(btf.meta()).expect("invariant: BtfMeta serialises"))
        .meta("view_set", btf.views().name())
        .meta("light_set", btf.lights().name())
        .f32("view_angles", &[btf.views().len(), 2], &flat(btf.views()))
        .f32("light_angles", &[btf.lights().len(), 2], &flat(btf.lights()));
    match btf.values() {
        SampleValues::F16(v) => w.f16("samples", &shape, v),
        SampleValues::F32(v) => w.f32("samples", &shape, v),
    };
    w.write(path)
}

fn directions(file: &TensorFile, tensor: &str, set_key: &str) -> Result<DirectionSet> {
    let (shape, _) = file.shape(tensor)?;
    if shape.len() != 2 || shape[1] != 2 || shape[0] == 0 {
        return Err(Error::format(file.path(), format!("tensor '{tensor}' has shape {shape:?}, expected [n >= 1, 2]")));
    }
    let (_, a) = file.f32(tensor, None)?;
    let name = file.metadata().get(set_key).cloned().unwrap_or_else(|| "custom".into());
    let set = DirectionSet::from_angles(&name, a.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
        .map_err(|e| Error::format(file.path(), format!("tensor '{tensor}': {e}")))?;
    // A built-in dome's name promises its directions: a file that names one must hold it.
    if let Ok(dome) = crate::direction::Dome::by_name(&name) {
        let d = DirectionSet::dome(dome);
        let same =
            d.len() == set.len() && d.directions().iter().zip(set.directions()).all(|(a, b)| a.angle_to(*b) < 1e-4);
        if !same {
            return Err(Error::format(
                file.path(),
                format!(
                    "metadata '{set_key}' says {name} ({} directions), but tensor '{tensor}' holds {} other ones",
                    d.len(),
                    set.len()
                ),
            ));
        }
    }
    Ok(set)
}

/// Reads a samples file, checking format, version, shapes and values.
pub fn load_samples(path: &Path) -> Result<BtfSamples> {
    let file = TensorFile::open(path)?;
    let format = file.require_meta("format")?;
    if format != SAMPLES_FORMAT {
        return Err(Error::format(path, format!("format is '{format}', expected '{SAMPLES_FORMAT}'")));
    }
    let version = file.require_meta("format_version")?;
    if version != SAMPLES_FORMAT_VERSION {
        return Err(Error::UnsupportedVersion {
            path: path.into(),
            found: version.into(),
            supported: SAMPLES_FORMAT_VERSION.into(),
        });
    }
    let meta: BtfMeta = serde_json::from_str(file.require_meta("meta")?)
        .map_err(|e| Error::format(path, format!("metadata 'meta' is not valid: {e}")))?;
    let views = directions(&file, "view_angles", "view_set")?;
    let lights = directions(&file, "light_angles", "light_set")?;
    let (shape, dtype) = file.shape("samples")?;
    if shape.len() != 5 || shape[0] != views.len() || shape[1] != lights.len() || shape[4] != 3 {
        return Err(Error::format(
            path,
            format!(
                "tensor 'samples' has shape {shape:?}, expected [{}, {}, height, width, 3]",
                views.len(),
                lights.len()
            ),
        ));
    }
    let (h, w) = (
        u32::try_from(shape[2]).map_err(|_| Error::format(path, "height too large"))?,
        u32::try_from(shape[3]).map_err(|_| Error::format(path, "width too large"))?,
    );
    let values = match dtype {
        safetensors::Dtype::F16 => SampleValues::F16(file.f16("samples", None)?.1),
        _ => SampleValues::F32(file.f32("samples", None)?.1),
    };
    BtfSamples::from_values(views, lights, w, h, values, meta).map_err(|e| Error::format(path, e.to_string()))
}
