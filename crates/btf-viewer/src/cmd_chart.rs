//! `btf chart`: the speed-accuracy sweep (`btf_core::sweep`) on one built-in material, written
//! as chart.json with SVG and PNG charts (`crate::chart_draw`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use btf_core::generate::Material;
use btf_core::sweep::{ChartReport, GpuProbe, SweepConfig};
use clap::Args;

use crate::chart_draw::write_outputs;
use crate::progress;

/// Arguments of `btf chart`.
#[derive(Args)]
#[command(after_help = "\
What is measured: every representation (Triple Plane variants, NeuMIP-like, PCA-K) trained or \
fitted on the same dense copy of the material and judged on the same held-out pairs as `btf eval` \
judges them, and every synthesis method on the baseline Triple Plane's f_U (W1 to the example, \
autocorrelation at its period, CPU ns per full query). GPU milliseconds only on a hardware \
adapter with timestamps. chart.json's schema is `btf_core::sweep::ChartReport`.")]
pub(crate) struct ChartArgs {
    /// Output folder (chart.json, SVG and PNG charts); created when missing.
    #[arg(short, long, default_value_os_t = crate::default_out_dir().join("chart"))]
    output: PathBuf,
    /// A tiny sweep (12x12 texels, 30 training steps): seconds, for tests and a first look.
    #[arg(long)]
    quick: bool,
    /// Built-in procedural material.
    #[arg(long, value_enum, default_value_t = Material::Leather)]
    material: Material,
    /// Side of the material in texels, 11..=256 (default 32; 12 with --quick).
    #[arg(long)]
    size: Option<u32>,
    /// Training steps of each neural representation (default 1500; 30 with --quick).
    #[arg(long)]
    steps: Option<u64>,
    /// Do not look for a GPU adapter (GPU figures are then absent with that reason).
    #[arg(long)]
    no_gpu: bool,
    /// Redraw the charts of an existing chart.json into the output folder (no sweep).
    #[arg(long, value_name = "CHART_JSON")]
    redraw: Option<PathBuf>,
}

pub(crate) fn run(a: ChartArgs) -> Result<()> {
    if let Some(path) = &a.redraw {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let report = ChartReport::from_json(&text, &path.display().to_string())?;
        let written = write_outputs(report, &a.output)?;
        for p in &written.files {
            println!("{}", p.display());
        }
        if let Some(e) = written.report.png_error {
            bail!("the charts could not be drawn: {e}");
        }
        return Ok(());
    }
    let mut cfg = if a.quick { SweepConfig::quick(a.material) } else { SweepConfig::full(a.material) };
    if let Some(s) = a.size {
        cfg.size = s;
    }
    if let Some(s) = a.steps {
        cfg.steps = s;
    }
    cfg.validate()?;
    let t0 = Instant::now();
    eprintln!(
        "[cpu] chart sweep ({:?}): {} {}x{} on the UBO2003 dome, {} steps x {} samples per neural model, {} threads",
        cfg.mode,
        a.material.name(),
        cfg.size,
        cfg.size,
        cfg.steps,
        cfg.batch,
        rayon::current_num_threads()
    );
    let (gpu, status) = btf_gpu::timing::hardware_timer(!a.no_gpu);
    let probe = GpuProbe { timer: gpu.as_ref().map(|g| g as &dyn btf_core::sweep::GpuTimer), status };
    let pb = progress::bar(0, "chart");
    let r = btf_core::sweep::run(&cfg, &probe, &mut progress::steps(&pb));
    pb.finish_and_clear();
    let written = write_outputs(r?, &a.output)?;
    for p in &written.files {
        println!("{}", p.display());
    }
    eprintln!("chart sweep done in {:.1} s", t0.elapsed().as_secs_f64());
    if let Some(e) = written.report.png_error {
        bail!("chart.json is written, the SVG and PNG charts are not: {e}");
    }
    Ok(())
}
