//! `btf slice`: one (view, light) image of a BTF file, at measured or interpolated directions.

use std::path::PathBuf;

use anyhow::{Context, Result};
use btf_core::formats::samples_file::load_samples;
use btf_core::image::{Image, Tonemap};
use btf_core::{Direction, SampleSource, lookup};
use clap::Args;

/// Arguments of `btf slice`.
#[derive(Args)]
pub(crate) struct SliceArgs {
    /// A samples file (.safetensors).
    file: PathBuf,
    /// View direction THETA,PHI in degrees (interpolated between measured directions).
    #[arg(long, value_parser = crate::parse_angles, default_value = "0,0")]
    view: Direction,
    /// Light direction THETA,PHI in degrees.
    #[arg(long, value_parser = crate::parse_angles, default_value = "45,0")]
    light: Direction,
    /// Linear exposure applied before the sRGB tonemap of a PNG.
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    /// Output image (.exr: linear float; .png: tonemapped sRGB).
    #[arg(short, long)]
    output: PathBuf,
}

pub(crate) fn run(a: SliceArgs) -> Result<()> {
    let btf = load_samples(&a.file)?;
    let (w, h) = (btf.width(), btf.height());
    let mut img = Image::new(w, h)?;
    for y in 0..h {
        for x in 0..w {
            let uv = btf_core::model::plane::texel_centre(x, y, w, h);
            img.set(x, y, lookup::reference(&btf, uv, a.view, a.light));
        }
    }
    img.save(&a.output, Tonemap { exposure: a.exposure }).with_context(|| format!("writing {}", a.output.display()))?;
    println!("{}", a.output.display());
    Ok(())
}
