//! Training and reference data by name: a file (samples `.safetensors`, UBO2014 `.btf`,
//! UBO2003 `.zip`, sniffed by content) or a procedural material evaluated on the fly
//! (`procedural:MATERIAL[:SIZE[:DOME[:SEED]]]`: nothing is materialised, a job computes only
//! the samples it reads).
//!
//! [`DataSpec`] is the parsed name; [`SourceInfo`] is what a model file records of the data it
//! was trained on (so `btf eval` can check it is judged on the same data, and the viewer can
//! reopen it as the reference).
//!
//! ```
//! use btf_core::source::DataSpec;
//! use btf_core::SampleSource;
//!
//! let spec: DataSpec = "procedural:stone:16:ubo81:3".parse()?;
//! assert_eq!(spec.to_string(), "procedural:stone:16:ubo81:3");
//! let src = spec.open()?;
//! assert_eq!((src.width(), src.views().len()), (16, 81));
//! # Ok::<(), btf_core::Error>(())
//! ```

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::direction::{DirectionSet, Dome};
use crate::error::{Error, Result};
use crate::formats::{FileKind, samples_file, sniff};
use crate::generate::{Material, ProceduralBtf};
use crate::samples::{BtfMeta, SampleSource};

/// What a data argument accepts, for command-line help.
pub const DATA_HELP: &str = "a samples file (.safetensors), a UBO2014 .btf (DFMF), a UBO2003 .zip, or \
     procedural:MATERIAL[:SIZE[:DOME[:SEED]]] (e.g. procedural:leather:64:ubo81:1), evaluated on the fly";

/// The prefix of a procedural spec.
pub const PROCEDURAL_PREFIX: &str = "procedural:";

/// Side of a procedural material when the spec gives none, texels.
pub const DEFAULT_PROCEDURAL_SIZE: u32 = 64;

/// Training or reference data, by name.
#[derive(Clone, Debug, PartialEq)]
pub enum DataSpec {
    /// A built-in procedural material on a built-in dome (views = lights), evaluated on the fly.
    Procedural {
        /// The material.
        material: Material,
        /// Side of the square example, texels.
        size: u32,
        /// The dome of views and lights.
        dome: Dome,
        /// Seed of the micro-geometry and albedo fields.
        seed: u64,
    },
    /// A file, whose format is sniffed from its first bytes.
    File(PathBuf),
}

impl DataSpec {
    /// Parses `procedural:MATERIAL[:SIZE[:DOME[:SEED]]]` (defaults 64 texels, `ubo81`, seed 1)
    /// or a path. Errors name the part that is wrong.
    pub fn parse(spec: &str) -> Result<Self> {
        let Some(rest) = spec.strip_prefix(PROCEDURAL_PREFIX) else {
            if spec.is_empty() {
                return Err(Error::InvalidArgument(format!("empty data name: expected {DATA_HELP}")));
            }
            return Ok(DataSpec::File(PathBuf::from(spec)));
        };
        let parts: Vec<&str> = rest.split(':').collect();
        if parts.len() > 4 {
            return Err(Error::InvalidArgument(format!("'{spec}': expected procedural:MATERIAL[:SIZE[:DOME[:SEED]]]")));
        }
        let material = Material::by_name(parts[0])?;
        let size = match parts.get(1) {
            Some(s) => s
                .trim()
                .parse()
                .map_err(|_| Error::InvalidArgument(format!("'{s}' in '{spec}' is not a size in texels")))?,
            None => DEFAULT_PROCEDURAL_SIZE,
        };
        let dome = match parts.get(2) {
            Some(d) => Dome::by_name(d)?,
            None => Dome::Ubo81,
        };
        let seed = match parts.get(3) {
            Some(s) => {
                s.trim().parse().map_err(|_| Error::InvalidArgument(format!("'{s}' in '{spec}' is not a seed")))?
            }
            None => 1,
        };
        Ok(DataSpec::Procedural { material, size, dome, seed })
    }

    /// Opens the data as a sample source (a procedural material is validated, not generated).
    pub fn open(&self) -> Result<Box<dyn SampleSource>> {
        match (self.generator()?, self) {
            (Some(g), _) => Ok(Box::new(g)),
            (None, DataSpec::File(path)) => open_file(path),
            (None, DataSpec::Procedural { .. }) => unreachable!("a procedural spec has a generator"),
        }
    }

    /// The generator of a procedural material, the continuous ground truth at any position and
    /// pair of directions; `None` for a file.
    pub fn generator(&self) -> Result<Option<ProceduralBtf>> {
        match self {
            DataSpec::Procedural { material, size, dome, seed } => {
                let dirs = DirectionSet::dome(*dome);
                Ok(Some(ProceduralBtf::new(*material, *size, dirs.clone(), dirs, *seed)?))
            }
            DataSpec::File(_) => Ok(None),
        }
    }

    /// Whether the data is a procedural material (always available; files may have moved).
    pub fn is_procedural(&self) -> bool {
        matches!(self, DataSpec::Procedural { .. })
    }
}

impl FromStr for DataSpec {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}

/// The canonical name: every part of a procedural spec spelled out, or the path.
impl fmt::Display for DataSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DataSpec::Procedural { material, size, dome, seed } => {
                write!(f, "{PROCEDURAL_PREFIX}{}:{size}:{}:{seed}", material.name(), dome.name())
            }
            DataSpec::File(p) => write!(f, "{}", p.display()),
        }
    }
}

/// Opens a BTF file by its content: samples, DFMF or UBO2003 archive.
pub fn open_file(path: &Path) -> Result<Box<dyn SampleSource>> {
    match sniff(path)? {
        FileKind::Safetensors => Ok(Box::new(samples_file::load_samples(path)?)),
        FileKind::Dfmf => Ok(Box::new(crate::formats::dfmf::DfmfFile::open(path)?)),
        FileKind::Zip => Ok(Box::new(crate::formats::ubo2003::Ubo2003Archive::open(path)?)),
        FileKind::Unknown => {
            Err(Error::format(path, format!("not a BTF file this build knows (expected {DATA_HELP})")))
        }
    }
}

/// A direction set as a model file records it.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SetInfo {
    /// The set's name (`ubo151`, `ubo81`, or what the file called it).
    pub set: String,
    /// Directions.
    pub count: usize,
}

/// What a model file records of the data it was trained on (metadata `source`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SourceInfo {
    /// The data's name as given to `btf train` ([`DataSpec`]'s canonical form).
    #[serde(default)]
    pub spec: Option<String>,
    /// The data's own metadata.
    #[serde(default)]
    pub meta: Option<BtfMeta>,
    /// Example width, texels.
    pub width: u32,
    /// Example height, texels.
    pub height: u32,
    /// The views.
    pub views: SetInfo,
    /// The lights.
    pub lights: SetInfo,
}

impl SourceInfo {
    /// The record of `src`, opened from `spec`.
    pub fn describe(spec: &DataSpec, src: &dyn SampleSource) -> Self {
        let set = |s: &DirectionSet| SetInfo { set: s.name().to_string(), count: s.len() };
        Self {
            spec: Some(spec.to_string()),
            meta: Some(src.meta().clone()),
            width: src.width(),
            height: src.height(),
            views: set(src.views()),
            lights: set(src.lights()),
        }
    }

    /// Errors unless `src` has this record's shape (texels, views, lights): a model is judged on
    /// the data it was trained on. `what` names the model, `data` the source, in the message.
    pub fn check_matches(&self, src: &dyn SampleSource, what: &str, data: &str) -> Result<()> {
        let mine = (self.width, self.height, self.views.count, self.lights.count);
        let theirs = (src.width(), src.height(), src.views().len(), src.lights().len());
        if mine != theirs {
            return Err(Error::ShapeMismatch(format!(
                "{what} was trained on {}x{} texels x {} views x {} lights, but {data} has {}x{} x {} x {}: \
                 evaluate it on its own data",
                mine.0, mine.1, mine.2, mine.3, theirs.0, theirs.1, theirs.2, theirs.3
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_specs_parse_with_defaults_and_print_in_full() {
        let s = DataSpec::parse("procedural:leather").unwrap();
        assert_eq!(s.to_string(), "procedural:leather:64:ubo81:1");
        let s = DataSpec::parse("procedural:Bricks:24:ubo151:9").unwrap();
        assert_eq!(s, DataSpec::Procedural { material: Material::Bricks, size: 24, dome: Dome::Ubo151, seed: 9 });
        assert_eq!(DataSpec::parse(&s.to_string()).unwrap(), s);
        assert_eq!(DataSpec::parse("some/file.btf").unwrap(), DataSpec::File("some/file.btf".into()));
    }

    #[test]
    fn bad_procedural_specs_name_the_part() {
        for (spec, part) in [
            ("procedural:velvet", "velvet"),
            ("procedural:leather:big", "'big'"),
            ("procedural:leather:8:ubo999", "ubo999"),
            ("procedural:leather:8:ubo81:x", "'x'"),
            ("procedural:leather:8:ubo81:1:2", "expected procedural"),
            ("", "empty"),
        ] {
            let e = DataSpec::parse(spec).unwrap_err().to_string();
            assert!(e.contains(part), "{spec}: {e}");
        }
    }

    #[test]
    fn source_info_checks_the_shape() {
        let spec = DataSpec::parse("procedural:stone:12").unwrap();
        let src = spec.open().unwrap();
        let info = SourceInfo::describe(&spec, src.as_ref());
        info.check_matches(src.as_ref(), "m", "d").unwrap();
        let other = DataSpec::parse("procedural:stone:13").unwrap().open().unwrap();
        let e = info.check_matches(other.as_ref(), "m", "d").unwrap_err().to_string();
        assert!(e.contains("12x12") && e.contains("13x13"), "{e}");
        let back: SourceInfo = serde_json::from_str(&serde_json::to_string(&info).unwrap()).unwrap();
        assert_eq!(back, info);
    }
}
