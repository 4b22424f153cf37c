//! `btf eval`: accuracy of a model against measured data on held-out (view, light) pairs, with
//! the speed it was measured at.
//!
//! The measurement itself is `btf_core::evaluate::evaluate` (shared with `btf chart` and the
//! demo's report).

use std::path::PathBuf;

use anyhow::{Result, bail};
use btf_core::evaluate::{EvalOptions, evaluate};
use btf_core::image::Tonemap;
use btf_core::model::file::load_any;
use btf_core::model::train::heldout_split;
use clap::Args;

/// Arguments of `btf eval`.
#[derive(Args)]
pub(crate) struct EvalArgs {
    /// Model file.
    model: PathBuf,
    /// The measured data it represents (samples file, .btf, .zip or procedural:...).
    data: String,
    /// Held-out pairs rendered as full slices for DSSIM and FLIP.
    #[arg(long, default_value_t = 6)]
    slices: usize,
    /// Most held-out samples used for L1 and PSNR (deterministic subsample).
    #[arg(long, default_value_t = 1 << 20)]
    max_samples: usize,
    /// Linear exposure of the tonemap FLIP sees (LDR-FLIP compares sRGB images).
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(a: EvalArgs) -> Result<()> {
    let (model, info) = load_any(&a.model)?;
    let src = crate::source::open(&a.data)?;
    let n_pairs = src.views().len() * src.lights().len();
    let trained = (
        &info.source["width"],
        &info.source["height"],
        &info.source["views"]["count"],
        &info.source["lights"]["count"],
    );
    if let (Some(w), Some(h), Some(v), Some(l)) =
        (trained.0.as_u64(), trained.1.as_u64(), trained.2.as_u64(), trained.3.as_u64())
        && (w, h, v, l)
            != (src.width() as u64, src.height() as u64, src.views().len() as u64, src.lights().len() as u64)
    {
        bail!(
            "{} was trained on {w}x{h} texels x {v} views x {l} lights, but {} has {}x{} x {} x {}: evaluate it on its own data",
            a.model.display(),
            a.data,
            src.width(),
            src.height(),
            src.views().len(),
            src.lights().len()
        );
    }
    let heldout: Vec<u32> = match info.training["heldout_pairs"].as_array() {
        Some(v) => v.iter().filter_map(|x| x.as_u64().map(|x| x as u32)).collect(),
        None => heldout_split(n_pairs, 0.05, 1).1,
    };
    if let Some(&bad) = heldout.iter().find(|&&p| p as usize >= n_pairs) {
        bail!(
            "the model's held-out pair {bad} does not exist in {} ({n_pairs} pairs): is it the data it was trained on?",
            a.data
        );
    }
    let opts = EvalOptions {
        slices: a.slices,
        max_samples: a.max_samples,
        tonemap: Tonemap { exposure: a.exposure },
        timing_repeats: 1,
    };
    let r = evaluate(model.as_model(), src.as_ref(), &heldout, &opts)?;
    if a.json {
        return crate::print_stdout(&format!("{}\n", serde_json::to_string_pretty(&r)?));
    }
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.4}"));
    let mut text = format!(
        "{} on {} held-out pairs ({} samples):\n  L1 {:.5}  PSNR {:.2} dB  DSSIM {}  FLIP {} ({} slices)\n  {:.1} KiB, {} MACs/query, {:.1} ns/query on {} CPU threads\n",
        r.repr,
        r.heldout_pairs,
        r.samples,
        r.l1,
        r.psnr_db,
        opt(r.dssim),
        opt(r.flip),
        r.slices,
        r.model_bytes as f64 / 1024.0,
        r.macs_per_query,
        r.cpu_ns_per_query,
        r.cpu_threads,
    );
    text += "  worst held-out pairs (view theta/phi -> light theta/phi, degrees):\n";
    for p in &r.worst_pairs {
        text += &format!(
            "    pair {:>5}: {:>4.0}/{:<4.0}-> {:>4.0}/{:<4.0} theta_h {:>5.1}  PSNR {:>6.2} dB  {:>5.1} % of the squared error\n",
            p.pair,
            p.view_deg[0],
            p.view_deg[1],
            p.light_deg[0],
            p.light_deg[1],
            p.theta_h_deg,
            p.psnr_db,
            100.0 * p.se_share,
        );
    }
    crate::print_stdout(&text)
}
