//! `btf slice`: one (view, light) image of a BTF file, at measured or interpolated directions
//! (`btf_core::visualize::reference_slice`).

use std::path::PathBuf;

use anyhow::Result;
use btf_core::Direction;
use btf_core::image::Tonemap;
use btf_core::source::open_file;
use btf_core::visualize::reference_slice;
use clap::Args;

use crate::args::parse_angles;

/// Arguments of `btf slice`.
#[derive(Args)]
pub(crate) struct SliceArgs {
    /// A BTF file: samples (.safetensors), UBO2014 .btf or UBO2003 .zip.
    file: PathBuf,
    /// View direction THETA,PHI in degrees (interpolated between measured directions).
    #[arg(long, value_parser = parse_angles, default_value = "0,0")]
    view: Direction,
    /// Light direction THETA,PHI in degrees.
    #[arg(long, value_parser = parse_angles, default_value = "45,0")]
    light: Direction,
    /// Linear exposure applied before the sRGB tonemap of a PNG, > 0.
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    /// Output image (.exr: linear float; .png: tonemapped sRGB).
    #[arg(short, long)]
    output: PathBuf,
}

pub(crate) fn run(a: SliceArgs) -> Result<()> {
    let tonemap = Tonemap::new(a.exposure)?;
    btf_core::fs::check_output(&a.output, &[&a.file], btf_core::fs::OutputKind::Image)?;
    let src = open_file(&a.file)?;
    let img = reference_slice(src.as_ref(), a.view, a.light)?;
    img.save(&a.output, tonemap)?;
    println!("{}", a.output.display());
    Ok(())
}
