//! `btf eval`: accuracy of a model against measured data on held-out (view, light) pairs, with
//! the speed it was measured at. The measurement is `btf_core::evaluate::evaluate_model`
//! (shared with `btf chart` and the demo's report).

use std::path::PathBuf;

use anyhow::Result;
use btf_core::evaluate::{EvalOptions, evaluate_model};
use btf_core::image::Tonemap;
use btf_core::model::file::load_any;
use btf_core::source::DataSpec;
use clap::Args;

/// Arguments of `btf eval`.
#[derive(Args)]
#[command(after_help = "\
The held-out pairs are the ones the model file records (never trained on). Text output ends with \
the worst held-out pairs and their share of the squared error: one bright pair can hold most of a \
data set's error. --json prints `btf_core::evaluate::Accuracy`.")]
pub(crate) struct EvalArgs {
    /// Model file.
    model: PathBuf,
    /// The measured data it represents (samples file, .btf, .zip or procedural:...).
    data: String,
    /// Held-out pairs rendered as full slices for DSSIM and FLIP.
    #[arg(long, default_value_t = 6)]
    slices: usize,
    /// Most held-out samples used for L1 and PSNR (deterministic subsample), at least 1.
    #[arg(long, default_value_t = 1 << 20, value_parser = clap::value_parser!(u64).range(1..))]
    max_samples: u64,
    /// Linear exposure of the tonemap FLIP sees (LDR-FLIP compares sRGB images), > 0.
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(a: EvalArgs) -> Result<()> {
    let (model, info) = load_any(&a.model)?;
    let src = DataSpec::parse(&a.data)?.open()?;
    let opts = EvalOptions {
        slices: a.slices,
        max_samples: a.max_samples as usize,
        tonemap: Tonemap::new(a.exposure)?,
        timing_repeats: 1,
    };
    let r = evaluate_model(&model, &info, src.as_ref(), &a.model.display().to_string(), &a.data, &opts)?;
    if a.json {
        return crate::print_stdout(&format!("{}\n", serde_json::to_string_pretty(&r)?));
    }
    crate::print_stdout(&format!("{r}"))
}
