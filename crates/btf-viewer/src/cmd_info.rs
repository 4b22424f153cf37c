//! `btf info`: what a file is and what it holds.

use std::path::PathBuf;

use anyhow::{Result, bail};
use btf_core::SampleSource;
use btf_core::formats::{FileKind, samples_file, sniff};
use clap::Args;
use serde_json::json;

/// Arguments of `btf info`.
#[derive(Args)]
pub(crate) struct InfoArgs {
    /// The file to describe.
    file: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(a: InfoArgs) -> Result<()> {
    let kind = sniff(&a.file)?;
    let bytes = std::fs::metadata(&a.file)?.len();
    let info = match kind {
        FileKind::Safetensors => {
            let btf = samples_file::load_samples(&a.file)?;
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
            json!({
                "path": a.file,
                "format": samples_file::SAMPLES_FORMAT,
                "format_version": samples_file::SAMPLES_FORMAT_VERSION,
                "file_bytes": bytes,
                "width": btf.width(),
                "height": btf.height(),
                "views": { "set": btf.views().name(), "count": btf.views().len() },
                "lights": { "set": btf.lights().name(), "count": btf.lights().len() },
                "precision": btf.precision(),
                "sample_bytes": btf.byte_len(),
                "meta": btf.meta(),
                "values": { "min": lo, "max": hi, "mean": sum / n as f64 },
            })
        }
        FileKind::Dfmf => {
            let f = btf_core::formats::dfmf::DfmfFile::open(&a.file)?;
            let info = json!({
                "path": a.file, "format": "ubo2014-dfmf", "file_bytes": bytes,
                "width": f.width(), "height": f.height(),
                "views": { "set": f.views().name(), "count": f.views().len() },
                "lights": { "set": f.lights().name(), "count": f.lights().len() },
                "meta": f.meta(), "dfmf": f.info(),
            });
            return print_summary(&a, &info, &f.info().summary());
        }
        FileKind::Zip => {
            let i = btf_core::formats::ubo2003::Ubo2003Archive::inspect(&a.file)?;
            let info = json!({ "path": a.file, "format": "ubo2003-zip", "file_bytes": bytes,
                "width": i.width, "height": i.height, "archive": i });
            return print_summary(&a, &info, &i.summary());
        }
        FileKind::Unknown => {
            bail!(
                "{}: not a BTF file this build knows (expected a safetensors samples file, a UBO2014 .btf or a UBO2003 .zip)",
                a.file.display()
            )
        }
    };
    let mut out = String::new();
    use std::fmt::Write as _;
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&info)?)?;
    } else {
        writeln!(out, "{}", a.file.display())?;
        writeln!(
            out,
            "  format     {} v{}",
            info["format"].as_str().unwrap_or("?"),
            info["format_version"].as_str().unwrap_or("?")
        )?;
        writeln!(out, "  texels     {} x {}", info["width"], info["height"])?;
        writeln!(out, "  views      {} ({})", info["views"]["count"], info["views"]["set"].as_str().unwrap_or("?"))?;
        writeln!(out, "  lights     {} ({})", info["lights"]["count"], info["lights"]["set"].as_str().unwrap_or("?"))?;
        writeln!(out, "  precision  {}", info["precision"].as_str().unwrap_or("?"))?;
        writeln!(out, "  quantity   {}", info["meta"]["quantity"].as_str().unwrap_or("?"))?;
        writeln!(out, "  source     {}", info["meta"]["source"].as_str().unwrap_or("?"))?;
        writeln!(
            out,
            "  values     min {:.4}  mean {:.4}  max {:.4}",
            info["values"]["min"].as_f64().unwrap_or(f64::NAN),
            info["values"]["mean"].as_f64().unwrap_or(f64::NAN),
            info["values"]["max"].as_f64().unwrap_or(f64::NAN)
        )?;
        writeln!(out, "  size       {:.2} MiB on disk", bytes as f64 / (1 << 20) as f64)?;
    }
    crate::print_stdout(&out)
}

/// Prints a format's own summary (text) or its JSON description.
fn print_summary(a: &InfoArgs, info: &serde_json::Value, text: &str) -> Result<()> {
    if a.json {
        crate::print_stdout(&format!("{}\n", serde_json::to_string_pretty(info)?))
    } else {
        crate::print_stdout(&format!("{}\n{text}", a.file.display()))
    }
}
