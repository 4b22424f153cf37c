//! `btf info`: what a file is and what it holds (`btf_core::formats::describe`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

/// Arguments of `btf info`.
#[derive(Args)]
pub(crate) struct InfoArgs {
    /// The file to describe: a samples or model .safetensors, a UBO2014 .btf or a UBO2003 .zip.
    file: PathBuf,
    /// Print JSON (`btf_core::formats::describe::FileInfo`) instead of text.
    #[arg(long)]
    json: bool,
    /// Also measure whether the file's directions and texel grid agree on the frame (BTF files:
    /// the texture's shift between views tilted towards +x and +y; see
    /// `btf_core::frame_check`). A mirrored file would give wrong parallax and renders.
    #[arg(long)]
    frame_check: bool,
}

pub(crate) fn run(a: InfoArgs) -> Result<()> {
    let info = btf_core::formats::describe::describe(&a.file)?;
    let frame = if a.frame_check {
        if info.model.is_some() {
            anyhow::bail!("--frame-check measures BTF data; {} is a model file", a.file.display());
        }
        let src = btf_core::source::open_file(&a.file)?;
        Some(btf_core::frame_check::check_frame(src.as_ref())?)
    } else {
        None
    };
    if a.json {
        let out = match &frame {
            Some(f) => serde_json::to_string_pretty(&serde_json::json!({ "file": info, "frame_check": f }))?,
            None => serde_json::to_string_pretty(&info)?,
        };
        crate::print_stdout(&format!("{out}\n"))
    } else {
        let extra = frame.map_or(String::new(), |f| f.to_string());
        crate::print_stdout(&format!("{}{extra}", info.summary()))
    }
}
