//! `btf bench`: measured speed of the CPU paths (`btf_core::bench`) and, with `--gpu`, of the
//! GPU evaluator and renderer (`btf_gpu::bench`); what is timed is documented there, the JSON
//! schema is `btf_core::bench::BenchReport`.

use anyhow::Result;
use btf_core::bench::{BenchReport, CpuBenchConfig, GpuBench, Machine, bench_model, cpu_bench};
use clap::Args;

use crate::args::parse_size;

/// Arguments of `btf bench`.
#[derive(Args)]
#[command(after_help = "\
The CPU figures are the fastest of --repeat runs on this machine's thread pool (set \
RAYON_NUM_THREADS to pin it); the machine is named in the output. GPU figures come from device \
timestamps; on a software adapter (lavapipe) they are CPU time of a driver and labelled so, \
never GPU performance. The model is the paper's Triple Plane shape, randomly initialised: the \
cost depends on the shape, not on the weights.")]
pub(crate) struct BenchArgs {
    /// Queries per inference batch (default: one 1920x1080 frame).
    #[arg(long, default_value_t = 1920 * 1080, value_parser = clap::value_parser!(u64).range(1..=1 << 26))]
    queries: u64,
    /// Samples per training step.
    #[arg(long, default_value_t = 1 << 16, value_parser = clap::value_parser!(u64).range(16..=1 << 24))]
    batch: u64,
    /// Repetitions of each measurement (CPU: the best is reported; --gpu: after one warm-up,
    /// median and min).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=1000))]
    repeat: u64,
    /// Also time the GPU evaluator (every synthesis method: f32 and f16 planes, the int8 MLP;
    /// PCA) and the renderer (plane scene, the same variants) on the high-performance adapter.
    #[arg(long)]
    gpu: bool,
    /// With --gpu: queries per evaluator batch and renderer frame size, WxH (at most 16384 a
    /// side).
    #[arg(long, default_value = "1920x1080", value_parser = parse_size)]
    size: (u32, u32),
    /// With --gpu: use the software adapter (lavapipe) instead; its timings are labelled as such
    /// and are never GPU performance.
    #[arg(long)]
    software: bool,
    /// Bench the model with the parallax offset (`btf train --parallax`): a second positional
    /// fetch per query, and its gradient in training.
    #[arg(long)]
    parallax: bool,
    /// Side of the model's positional plane f_U, texels (64 by default; UBO2014's materials
    /// are 400: 5.1 MB of f32 features, what the f16 planes' rows halve). Training stays on the
    /// 64 x 64 leather.
    #[arg(long, default_value_t = btf_core::bench::BENCH_PLANE_SIZE, value_parser = clap::value_parser!(u32).range(1..=4096))]
    plane_size: u32,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// The largest GPU batch side.
const MAX_GPU_SIDE: u32 = 16384;

pub(crate) fn run(a: BenchArgs) -> Result<()> {
    if a.size.0 > MAX_GPU_SIDE || a.size.1 > MAX_GPU_SIDE {
        anyhow::bail!("--size {}x{}: each side must be 1..={MAX_GPU_SIDE}", a.size.0, a.size.1);
    }
    let cfg = CpuBenchConfig {
        queries: a.queries as usize,
        batch: a.batch as usize,
        repeat: a.repeat as usize,
        parallax: a.parallax,
        plane_size: a.plane_size,
    };
    let cpu = cpu_bench(&cfg)?;
    let gpu = if a.gpu {
        let choice =
            if a.software { btf_gpu::AdapterChoice::Software } else { btf_gpu::AdapterChoice::HighPerformance };
        Some(btf_gpu::bench::run(&bench_model(a.parallax, a.plane_size)?, a.size, cfg.repeat, choice)?)
    } else {
        None
    };
    let r = BenchReport {
        gpu,
        machine: Machine::detect(),
        inference: cpu.inference,
        inference_int8: cpu.inference_int8,
        inference_f16_planes: cpu.inference_f16_planes,
        training: cpu.training,
    };
    if a.json {
        return crate::print_stdout(&format!("{}\n", serde_json::to_string_pretty(&r)?));
    }
    if let Some(g) = &r.gpu {
        print_gpu(g);
    }
    let mut text = format!(
        "[cpu] {} ({} threads, MLP kernel {}, encoder {}; {}x{} f_U)\n",
        r.machine.cpu, r.machine.threads, r.machine.kernel, r.machine.encoder, a.plane_size, a.plane_size
    );
    for i in std::iter::once(&r.inference).chain([&r.inference_int8]).chain(&r.inference_f16_planes) {
        let ops = if i.mlp.starts_with("int8") { "GOP/s" } else { "GFLOP/s" };
        let vs =
            i.relative_rms_vs_f32.map_or(String::new(), |d| format!("; outputs {:.3} % RMS from f32's", 100.0 * d));
        text += &format!(
            "  inference: {:.2} M queries/s ({} queries in {:.3} s; {} planes, MLP {} {:.1} {ops}{vs})\n",
            i.queries_per_s / 1e6,
            i.queries,
            i.seconds,
            i.planes,
            i.mlp,
            i.mlp_gflops
        );
    }
    let int8_vs_f32 = r.inference_int8.queries_per_s / r.inference.queries_per_s;
    if int8_vs_f32 < 0.97 {
        // Where int8 buys no speed, say so: which MLP to pick on this CPU is what a user reads
        // this report for (docs/BENCHMARKS.md, Machine C: without VNNI both MLPs can share one
        // multiply bound).
        text += &format!(
            "  note: on this CPU the MLP in {} runs at {int8_vs_f32:.2}x the f32 one: use f32 here unless int8's \
             own outputs are wanted\n",
            r.inference_int8.mlp
        );
    }
    text += &format!(
        "  training:  {:.2} M samples/s (batch {} in {:.3} s; MLP fwd+bwd {:.1} GFLOP/s)\n",
        r.training.samples_per_s / 1e6,
        r.training.batch,
        r.training.seconds_per_step,
        r.training.mlp_gflops_fwd_bwd
    );
    crate::print_stdout(&text)
}

/// The human-readable report of the GPU bench (stderr, before the CPU's lines on stdout).
fn print_gpu(g: &GpuBench) {
    let label = if g.software { "[software adapter: NOT GPU performance]" } else { "[gpu]" };
    eprintln!(
        "{label} {} ({:?} timing), {}x{} = {} queries, {} repeats",
        g.adapter, g.timing, g.width, g.height, g.queries, g.repeats
    );
    eprintln!("  {}", g.note);
    eprintln!("  max |GPU - CPU| (tiled, f32): {:.2e}", g.max_abs_diff_vs_cpu.unwrap_or(f32::NAN));
    let line = |kind: &str,
                method: &str,
                precision: &str,
                fetch: String,
                t: &btf_core::bench::RowTimes,
                extra: String| {
        eprintln!(
            "  {kind:6} {method:10} {precision}{fetch}: {:9.3} ms median, {:9.3} min; per 1920x1080 {:9.3} ms median (wall {:.3} ms){extra}",
            t.ms_median, t.ms_min, t.ms_per_1920x1080_median, t.wall_ms_median,
        )
    };
    for r in &g.eval {
        let extra = r.max_abs_diff_vs_f32.map_or(String::new(), |d| format!(", vs f32 {d:.1e}"));
        let fetch = r.texture_format.as_ref().map_or(String::new(), |f| format!(" hw {f}"));
        let mut precision = if r.mlp == "f32" { r.precision.clone() } else { format!("{} mlp {}", r.precision, r.mlp) };
        if r.mlp_memory == "storage" {
            precision.push_str(" weights in storage");
        }
        line("eval", &r.method, &precision, fetch, &r.times, extra);
    }
    for r in &g.render {
        let precision = if r.mlp == "f32" { r.precision.clone() } else { format!("{} mlp {}", r.precision, r.mlp) };
        line("render", &r.method, &precision, format!(" {}", r.path), &r.times, String::new());
    }
    if let Some(e) = &g.render_error {
        eprintln!("  renderer: {e}");
    }
    match (g.target.met, g.target.ms_per_1920x1080) {
        (Some(met), Some(ms)) => {
            eprintln!("  target ({}): {ms:.3} ms, {}", g.target.what, if met { "met" } else { "NOT met" })
        }
        _ => eprintln!("  target: not judged (software adapter or no timestamps)"),
    }
}
