//! `btf eval`: accuracy of a model against measured data on held-out (view, light) pairs, with
//! the speed it was measured at.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Result, bail};
use btf_core::image::{Image, Tonemap};
use btf_core::model::file::load_any;
use btf_core::model::train::heldout_split;
use btf_core::model::{BtfModel, Query};
use btf_core::position::PlanePoint;
use btf_core::{SampleIndex, SampleSource, metrics};
use clap::Args;
use glam::{Vec2, Vec3};
use serde_json::json;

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

/// Accuracy figures of one model on one dataset.
pub(crate) fn evaluate(
    model: &dyn BtfModel,
    src: &dyn SampleSource,
    heldout: &[u32],
    slices: usize,
    max_samples: usize,
    tm: Tonemap,
) -> Result<serde_json::Value> {
    let (w, h) = (src.width(), src.height());
    let nl = src.lights().len() as u32;
    if heldout.is_empty() {
        bail!("no held-out pairs to evaluate on");
    }
    // L1 / PSNR over held-out pairs x texels (subsampled when larger than max_samples).
    let total = heldout.len() as u64 * w as u64 * h as u64;
    let stride = total.div_ceil(max_samples.max(1) as u64).max(1);
    let mut idx = Vec::new();
    let mut i = 0u64;
    while i < total {
        let p = heldout[(i / (w as u64 * h as u64)) as usize];
        let t = (i % (w as u64 * h as u64)) as u32;
        idx.push(SampleIndex { view: p / nl, light: p % nl, x: t % w, y: t / w });
        i += stride;
    }
    let mut reference = vec![Vec3::ZERO; idx.len()];
    src.sample_batch(&idx, &mut reference);
    let queries: Vec<Query> = idx
        .iter()
        .map(|s| {
            let uv = Vec2::new((s.x as f32 + 0.5) / w as f32, (s.y as f32 + 0.5) / h as f32);
            Query::new(
                PlanePoint::from_uv(uv),
                src.views().directions()[s.view as usize],
                src.lights().directions()[s.light as usize],
            )
        })
        .collect();
    let mut out = vec![Vec3::ZERO; queries.len()];
    let t0 = Instant::now();
    model.eval_batch(&queries, &mut out);
    let secs = t0.elapsed().as_secs_f64();
    let (mut l1, mut se) = (0.0f64, 0.0f64);
    for (o, r) in out.iter().zip(&reference) {
        let e = *o - *r;
        l1 += e.abs().element_sum() as f64;
        se += e.dot(e) as f64;
    }
    let n = 3.0 * out.len() as f64;
    // DSSIM and FLIP on whole slices of the first held-out pairs.
    let mut slice_metrics = Vec::new();
    if w as usize >= metrics::SSIM_WINDOW && h as usize >= metrics::SSIM_WINDOW {
        for &p in heldout.iter().take(slices) {
            let (v, l) = ((p / nl) as usize, (p % nl) as usize);
            let mut qs = Vec::with_capacity((w * h) as usize);
            let mut refimg = Image::new(w, h)?;
            for y in 0..h {
                for x in 0..w {
                    refimg.set(x, y, src.sample(v, l, x, y));
                    let uv = Vec2::new((x as f32 + 0.5) / w as f32, (y as f32 + 0.5) / h as f32);
                    qs.push(Query::new(
                        PlanePoint::from_uv(uv),
                        src.views().directions()[v],
                        src.lights().directions()[l],
                    ));
                }
            }
            let mut o = vec![Vec3::ZERO; qs.len()];
            model.eval_batch(&qs, &mut o);
            let img = Image::from_pixels(w, h, o)?;
            slice_metrics.push(metrics::all(&refimg, &img, 1.0, tm)?);
        }
    }
    let mean = |f: fn(&metrics::Metrics) -> f64| {
        if slice_metrics.is_empty() {
            None
        } else {
            Some(slice_metrics.iter().map(f).sum::<f64>() / slice_metrics.len() as f64)
        }
    };
    Ok(json!({
        "repr": model.repr().name(),
        "heldout_pairs": heldout.len(),
        "samples": out.len(),
        "l1": l1 / n,
        "psnr_db": metrics::psnr_from_mse(se / n, 1.0),
        "slices": slice_metrics.len(),
        "dssim": mean(|m| m.dssim),
        "flip": mean(|m| m.flip),
        "model_bytes": model.stored_bytes(),
        "macs_per_query": model.macs_per_query(),
        "cpu_ns_per_query": secs * 1e9 / out.len() as f64,
        "cpu_threads": rayon_threads(),
    }))
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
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
    let r =
        evaluate(model.as_model(), src.as_ref(), &heldout, a.slices, a.max_samples, Tonemap { exposure: a.exposure })?;
    if a.json {
        crate::print_stdout(&format!("{}\n", serde_json::to_string_pretty(&r)?))
    } else {
        let opt = |v: &serde_json::Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.4}"));
        crate::print_stdout(&format!(
            "{} on {} held-out pairs ({} samples):\n  L1 {:.5}  PSNR {:.2} dB  DSSIM {}  FLIP {} ({} slices)\n  {:.1} KiB, {} MACs/query, {:.1} ns/query on {} CPU threads\n",
            r["repr"].as_str().unwrap_or("?"),
            r["heldout_pairs"],
            r["samples"],
            r["l1"].as_f64().unwrap_or(f64::NAN),
            r["psnr_db"].as_f64().unwrap_or(f64::NAN),
            opt(&r["dssim"]),
            opt(&r["flip"]),
            r["slices"],
            r["model_bytes"].as_f64().unwrap_or(0.0) / 1024.0,
            r["macs_per_query"],
            r["cpu_ns_per_query"].as_f64().unwrap_or(f64::NAN),
            r["cpu_threads"],
        ))
    }
}
