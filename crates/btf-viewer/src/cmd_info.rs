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
}

pub(crate) fn run(a: InfoArgs) -> Result<()> {
    let info = btf_core::formats::describe::describe(&a.file)?;
    if a.json {
        crate::print_stdout(&format!("{}\n", serde_json::to_string_pretty(&info)?))
    } else {
        crate::print_stdout(&info.summary())
    }
}
