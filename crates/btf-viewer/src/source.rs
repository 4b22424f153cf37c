//! Opening any training or reference data by name: a samples file, or a procedural material
//! evaluated on the fly (`procedural:MATERIAL[:SIZE[:DIRS[:SEED]]]`, nothing materialised).

use std::path::Path;

use anyhow::{Context, Result, bail};
use btf_core::formats::{FileKind, samples_file, sniff};
use btf_core::generate::{Material, ProceduralBtf};
use btf_core::{DirectionSet, SampleSource};

/// Help text for data arguments.
pub(crate) const DATA_HELP: &str = "a samples file (.safetensors), a UBO2014 .btf (DFMF), a UBO2003 .zip, or procedural:MATERIAL[:SIZE[:DIRS[:SEED]]] \
     (e.g. procedural:leather:64:ubo81:1), evaluated on the fly";

/// Opens `spec` as a sample source.
pub(crate) fn open(spec: &str) -> Result<Box<dyn SampleSource>> {
    if let Some(rest) = spec.strip_prefix("procedural:") {
        let parts: Vec<&str> = rest.split(':').collect();
        let material = Material::by_name(parts[0])?;
        let size: u32 = match parts.get(1) {
            Some(s) => s.parse().with_context(|| format!("'{s}' is not a size in texels"))?,
            None => 64,
        };
        let dirs = DirectionSet::by_name(parts.get(2).copied().unwrap_or("ubo81"))?;
        let seed: u64 = match parts.get(3) {
            Some(s) => s.parse().with_context(|| format!("'{s}' is not a seed"))?,
            None => 1,
        };
        if parts.len() > 4 {
            bail!("'{spec}': expected procedural:MATERIAL[:SIZE[:DIRS[:SEED]]]");
        }
        return Ok(Box::new(ProceduralBtf::new(material, size, dirs.clone(), dirs, seed)?));
    }
    let path = Path::new(spec);
    match sniff(path)? {
        FileKind::Safetensors => Ok(Box::new(samples_file::load_samples(path)?)),
        FileKind::Dfmf => Ok(Box::new(btf_core::formats::dfmf::DfmfFile::open(path)?)),
        FileKind::Zip => Ok(Box::new(btf_core::formats::ubo2003::Ubo2003Archive::open(path)?)),
        FileKind::Unknown => bail!("{spec}: not a BTF file this build knows ({DATA_HELP})"),
    }
}

/// A JSON description of a source, stored in model files.
pub(crate) fn describe(spec: &str, src: &dyn SampleSource) -> serde_json::Value {
    serde_json::json!({
        "spec": spec,
        "meta": src.meta(),
        "width": src.width(),
        "height": src.height(),
        "views": { "set": src.views().name(), "count": src.views().len() },
        "lights": { "set": src.lights().name(), "count": src.lights().len() },
    })
}
