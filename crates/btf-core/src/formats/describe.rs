//! What a file is and what it holds (`btf info`): a samples file with its value range, a
//! UBO2014 DFMF file or UBO2003 archive with its header, or one of our model files.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::dfmf::{DfmfFile, DfmfInfo};
use super::tensors::TensorFile;
use super::ubo2003::{Ubo2003Archive, Ubo2003Info};
use super::{FileKind, samples_file, sniff};
use crate::error::{Error, Result};
use crate::model::file::{AnyModel, MODEL_FORMAT, ModelInfo, load_any};
use crate::samples::{BtfMeta, Precision, SampleSource};
use crate::source::SetInfo;

/// The smallest, mean and largest sample value over every channel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ValueRange {
    /// Smallest value.
    pub min: f32,
    /// Mean value.
    pub mean: f64,
    /// Largest value.
    pub max: f32,
}

/// A model file's shape and records.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelSummary {
    /// `triple-plane`, `neumip` or `pca`.
    pub repr: &'static str,
    /// Bytes of parameters.
    pub stored_bytes: u64,
    /// Multiply-adds per query in dense layers.
    pub macs_per_query: usize,
    /// The network configuration (neural models).
    pub config: Option<crate::model::neural::NeuralConfig>,
    /// What the file records of its data and training.
    pub info: ModelInfo,
}

/// `btf info --json`: what a file is; the fields of its format are set, the others absent.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FileInfo {
    /// The file.
    pub path: PathBuf,
    /// `btf-synth.samples`, `btf-synth.model`, `ubo2014-dfmf` or `ubo2003-zip`.
    pub format: String,
    /// Our files' format version.
    pub format_version: Option<String>,
    /// Length on disk.
    pub file_bytes: u64,
    /// Example width, texels (BTF files).
    pub width: Option<u32>,
    /// Example height, texels (BTF files).
    pub height: Option<u32>,
    /// The views (BTF files).
    pub views: Option<SetInfo>,
    /// The lights (BTF files).
    pub lights: Option<SetInfo>,
    /// Scalar storage (samples files).
    pub precision: Option<Precision>,
    /// Bytes of sample data (samples files).
    pub sample_bytes: Option<u64>,
    /// The data's metadata (BTF files).
    pub meta: Option<BtfMeta>,
    /// The value range (samples files).
    pub values: Option<ValueRange>,
    /// The DFMF header.
    pub dfmf: Option<DfmfInfo>,
    /// The UBO2003 archive's layout.
    pub archive: Option<Ubo2003Info>,
    /// A model file's shape and records.
    pub model: Option<ModelSummary>,
}

fn set(s: &crate::DirectionSet) -> SetInfo {
    SetInfo { set: s.name().to_string(), count: s.len() }
}

impl FileInfo {
    fn empty(path: &Path, format: &str, file_bytes: u64) -> Self {
        Self {
            path: path.to_path_buf(),
            format: format.into(),
            format_version: None,
            file_bytes,
            width: None,
            height: None,
            views: None,
            lights: None,
            precision: None,
            sample_bytes: None,
            meta: None,
            values: None,
            dfmf: None,
            archive: None,
            model: None,
        }
    }

    fn with_source(mut self, src: &dyn SampleSource) -> Self {
        self.width = Some(src.width());
        self.height = Some(src.height());
        self.views = Some(set(src.views()));
        self.lights = Some(set(src.lights()));
        self.meta = Some(src.meta().clone());
        self
    }

    /// A human-readable description, one item per line.
    pub fn summary(&self) -> String {
        let mut s = format!("{}\n", self.path.display());
        let mut line = |k: &str, v: String| s.push_str(&format!("  {k:<10} {v}\n"));
        match (&self.dfmf, &self.archive) {
            (Some(d), _) => return s + &d.summary(),
            (_, Some(a)) => return s + &a.summary(),
            _ => {}
        }
        line("format", format!("{} v{}", self.format, self.format_version.as_deref().unwrap_or("?")));
        if let Some(m) = &self.model {
            line("repr", m.repr.to_string());
            if let Some(c) = &m.config {
                line(
                    "network",
                    format!("{:?} -> 3{}", c.widths(), if c.parallax() { ", parallax offset" } else { "" }),
                );
            }
            line("parameters", format!("{:.1} KiB, {} MACs/query", m.stored_bytes as f64 / 1024.0, m.macs_per_query));
            if let Some(src) = &m.info.source {
                line(
                    "trained on",
                    format!("{} ({}x{} texels)", src.spec.as_deref().unwrap_or("?"), src.width, src.height),
                );
            }
            if let Some(st) = &m.info.training.status {
                line("training", format!("{} steps in {:.1} s, final L1 {:.4}", st.step, st.elapsed_s, st.loss));
            }
            line("held out", format!("{} (view, light) pairs", m.info.training.heldout_pairs.len()));
        } else {
            let opt = |v: Option<u32>| v.map_or("?".to_string(), |v| v.to_string());
            line("texels", format!("{} x {}", opt(self.width), opt(self.height)));
            for (k, v) in [("views", &self.views), ("lights", &self.lights)] {
                if let Some(v) = v {
                    line(k, format!("{} ({})", v.count, v.set));
                }
            }
            if let Some(p) = self.precision {
                line("precision", format!("{p:?}").to_lowercase());
            }
            if let Some(m) = &self.meta {
                line("quantity", format!("{:?}", m.quantity));
                line("source", m.source.clone());
            }
            if let Some(v) = &self.values {
                line("values", format!("min {:.4}  mean {:.4}  max {:.4}", v.min, v.mean, v.max));
            }
        }
        line("size", format!("{:.2} MiB on disk", self.file_bytes as f64 / (1 << 20) as f64));
        s
    }
}

/// Describes the file at `path` by its content.
pub fn describe(path: &Path) -> Result<FileInfo> {
    let bytes = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    match sniff(path)? {
        FileKind::Safetensors => {
            let is_model = TensorFile::open(path)?.metadata().get("format").is_some_and(|f| f == MODEL_FORMAT);
            if is_model {
                let (m, info) = load_any(path)?;
                let model = m.as_model();
                let mut out = FileInfo::empty(path, MODEL_FORMAT, bytes);
                out.format_version = Some(crate::model::file::MODEL_FORMAT_VERSION.into());
                out.model = Some(ModelSummary {
                    repr: model.repr().name(),
                    stored_bytes: model.stored_bytes(),
                    macs_per_query: model.macs_per_query(),
                    config: match &m {
                        AnyModel::Neural(n) => Some(n.config().clone()),
                        AnyModel::Pca(_) | AnyModel::Sh(_) => None,
                    },
                    info,
                });
                return Ok(out);
            }
            let btf = samples_file::load_samples(path)?;
            let (mut lo, mut hi, mut sum, mut n) = (f32::MAX, f32::MIN, 0f64, 0u64);
            for v in 0..btf.views().len() {
                for l in 0..btf.lights().len() {
                    for y in 0..btf.height() {
                        for x in 0..btf.width() {
                            let s = btf.sample(v, l, x, y);
                            lo = lo.min(s.min_element());
                            hi = hi.max(s.max_element());
                            sum += s.element_sum() as f64;
                            n += 3;
                        }
                    }
                }
            }
            let mut out = FileInfo::empty(path, samples_file::SAMPLES_FORMAT, bytes).with_source(&btf);
            out.format_version = Some(samples_file::SAMPLES_FORMAT_VERSION.into());
            out.precision = Some(btf.precision());
            out.sample_bytes = Some(btf.byte_len());
            out.values = Some(ValueRange { min: lo, mean: sum / n.max(1) as f64, max: hi });
            Ok(out)
        }
        FileKind::Dfmf => {
            let f = DfmfFile::open(path)?;
            let mut out = FileInfo::empty(path, "ubo2014-dfmf", bytes).with_source(&f);
            out.dfmf = Some(f.info().clone());
            Ok(out)
        }
        FileKind::Zip => {
            let i = Ubo2003Archive::inspect(path)?;
            let mut out = FileInfo::empty(path, "ubo2003-zip", bytes);
            out.width = Some(i.width);
            out.height = Some(i.height);
            out.archive = Some(i);
            Ok(out)
        }
        FileKind::Unknown => Err(Error::format(
            path,
            "not a file this build knows (expected a samples or model .safetensors, a UBO2014 .btf or a UBO2003 .zip)",
        )),
    }
}
