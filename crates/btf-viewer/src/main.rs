//! `btf`: the command line of dynamic by-example BTF synthesis.
//!
//! Each subcommand is a thin wrapper over btf-core / btf-gpu; no algorithm lives here.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd_bench;
mod cmd_chart;
mod cmd_convert;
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
mod source;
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
    Demo(cmd_generate::DemoArgs),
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
        Command::Demo(a) => cmd_generate::demo(a),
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
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Parses "THETA,PHI" in degrees.
fn parse_angles(s: &str) -> Result<btf_core::Direction, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!("'{s}': expected THETA,PHI in degrees, e.g. 30,90"));
    }
    let t: f32 = parts[0].parse().map_err(|_| format!("'{}' is not a number", parts[0]))?;
    let p: f32 = parts[1].parse().map_err(|_| format!("'{}' is not a number", parts[1]))?;
    btf_core::Direction::from_spherical_deg(t, p).map_err(|e| e.to_string())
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
