//! `btf texture`: the synthesis methods on a plain RGB texture (dynamic texture synthesis for
//! images), through the same code as feature planes (an image is a 3-channel plane).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use btf_core::image::{Image, Tonemap};
use btf_core::synth::{image_from_plane, plane_from_image};
use clap::Args;

use crate::cmd_synth::{SynthesisArgs, method_help};

/// Arguments of `btf texture`.
#[derive(Args)]
#[command(after_help = format!(
    "Values are synthesized in linear RGB (PNG input is decoded from sRGB, PNG output encoded back). Methods: {}",
    method_help()
))]
pub(crate) struct TextureArgs {
    /// The example texture (.png, or .exr for linear float data).
    input: PathBuf,
    #[command(flatten)]
    synthesis: SynthesisArgs,
    /// Linear exposure applied before the sRGB tonemap of a PNG, > 0.
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    /// Output image (.png or .exr).
    #[arg(short, long)]
    output: PathBuf,
}

pub(crate) fn run(a: TextureArgs) -> Result<()> {
    let tonemap = Tonemap::new(a.exposure)?;
    btf_core::fs::check_output(&a.output, &[&a.input], btf_core::fs::OutputKind::Image)?;
    let window = a.synthesis.window()?;
    let example = Image::load_limited(&a.input, btf_core::synth::MAX_EXAMPLE_TEXELS, "synthesis examples")?;
    let synth = a.synthesis.synthesizer(plane_from_image(&example)?)?;
    let t0 = Instant::now();
    let out = synth.render(&window)?;
    eprintln!("[cpu] {}x{} pixels in {:.2} s", window.width, window.height, t0.elapsed().as_secs_f64());
    image_from_plane(&out)?.save(&a.output, tonemap)?;
    println!("{}", a.output.display());
    Ok(())
}
