//! `btf`: the command line of dynamic by-example BTF synthesis.
//!
//! Each subcommand parses its arguments, calls btf-core / btf-gpu and prints; no algorithm or
//! protocol lives here (the sweep, the demo's steps, benchmarks and training jobs are library
//! functions). What this crate owns is presentation: progress bars, the charts' drawing, the
//! demo's HTML page, and the egui viewer.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod args;
mod chart_draw;
mod cmd_bench;
mod cmd_chart;
mod cmd_convert;
mod cmd_demo;
mod cmd_eval;
mod cmd_generate;
mod cmd_info;
mod cmd_query;
mod cmd_render;
mod cmd_slice;
mod cmd_synth;
mod cmd_texture;
mod cmd_train;
mod progress;
mod report;
mod view;

/// Dynamic by-example BTF synthesis: generate, inspect and synthesise measured materials.
#[derive(Parser)]
#[command(name = "btf", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Measure CPU inference and training throughput (GFLOP/s of the MLP), with the machine named.
    Bench(cmd_bench::BenchArgs),
    /// Chart speed against accuracy: a sweep of representations and synthesis methods (chart.json, SVG, PNG).
    Chart(cmd_chart::ChartArgs),
    /// Convert between DFMF .btf, UBO2003 .zip and samples .safetensors (--components, --crop).
    Convert(cmd_convert::ConvertArgs),
    /// Run the main job on the built-in procedural material and write images and a report.
    Demo(cmd_demo::DemoArgs),
    /// Generate a procedural measured-like BTF (virtual gonioreflectometer) into a samples file.
    Generate(cmd_generate::GenerateArgs),
    /// Accuracy of a model on held-out (view, light) pairs of measured data: L1, PSNR, DSSIM, FLIP, speed,
    /// and the worst held-out pairs (where the PSNR is lost).
    Eval(cmd_eval::EvalArgs),
    /// Describe a BTF file: format, sizes, directions, metadata, value range.
    Info(cmd_info::InfoArgs),
    /// Synthesize a model's BTF on the infinite plane (tiling, histogram, hex, quilt): a flat image.
    Synth(cmd_synth::SynthArgs),
    /// Synthesize a plain RGB texture with the same methods.
    Texture(cmd_texture::TextureArgs),
    /// Train a Triple Plane (or NeuMIP-like) model on measured data, with checkpoints and --resume.
    Train(cmd_train::TrainArgs),
    /// Evaluate a model on a batch of queries from a .npy file (u, v, view xyz, light xyz) into RGB.
    Query(cmd_query::QueryArgs),
    /// Render a mesh (plane, sphere, cloth, glTF) with a model's synthesized BTF on the GPU (or --cpu).
    Render(cmd_render::RenderArgs),
    /// Write one (view, light) slice of a BTF file as an EXR or PNG image.
    Slice(cmd_slice::SliceArgs),
    /// Open the interactive viewer on a model (default: the built-in demo material).
    View(view::ViewArgs),
}

/// Gives the process a private `XDG_RUNTIME_DIR` when it has none (or a missing one): Vulkan's
/// window-system layers of the software driver print "XDG_RUNTIME_DIR is invalid or not set"
/// as errors at every adapter request otherwise, which reads like a failure on a headless
/// machine. The folder is `$TMPDIR/btf-runtime-<uid>`, mode 0700; a session's own
/// `XDG_RUNTIME_DIR` (a desktop) is left alone. Unix only (the variable means nothing elsewhere).
#[cfg(unix)]
fn ensure_runtime_dir() {
    let valid = std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir());
    if valid {
        return;
    }
    // SAFETY of `getuid`: no preconditions, it cannot fail.
    let dir = std::env::temp_dir().join(format!("btf-runtime-{}", unsafe { libc_getuid() }));
    let made = std::fs::create_dir_all(&dir).and_then(|()| {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700))
    });
    if made.is_ok() {
        // SAFETY: called first thing in `main`, before any other thread exists, so nothing
        // reads the environment concurrently.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    }
}

#[cfg(not(unix))]
fn ensure_runtime_dir() {}

#[cfg(unix)]
unsafe extern "C" {
    #[link_name = "getuid"]
    fn libc_getuid() -> u32;
}

fn main() -> ExitCode {
    ensure_runtime_dir();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bench(a) => cmd_bench::run(a),
        Command::Chart(a) => cmd_chart::run(a),
        Command::Convert(a) => cmd_convert::run(a),
        Command::Demo(a) => cmd_demo::run(a),
        Command::Generate(a) => cmd_generate::run(a),
        Command::Eval(a) => cmd_eval::run(a),
        Command::Info(a) => cmd_info::run(a),
        Command::Query(a) => cmd_query::run(a),
        Command::Render(a) => cmd_render::run(a),
        Command::Slice(a) => cmd_slice::run(a),
        Command::Synth(a) => cmd_synth::run(a),
        Command::Texture(a) => cmd_texture::run(a),
        Command::Train(a) => cmd_train::run(a),
        Command::View(a) => view::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes, each said once: btf-core's messages already name their cause (an
/// I/O error's text is in its message and is its source), so anyhow's `{:#}` would repeat it.
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if !out.contains(&c) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&c);
        }
    }
    out
}

/// The default output folder of commands that write several files.
fn default_out_dir() -> PathBuf {
    PathBuf::from("out")
}

/// Prints to stdout; a closed pipe (`btf info F | head`) ends quietly instead of panicking.
fn print_stdout(s: &str) -> anyhow::Result<()> {
    use std::io::Write;
    match std::io::stdout().lock().write_all(s.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}
