//! `btf generate`: a procedural BTF (the virtual gonioreflectometer of `btf_core::generate`)
//! materialised into a samples file.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use btf_core::direction::{DirectionSet, Dome};
use btf_core::formats::samples_file::save_samples;
use btf_core::generate::{Material, ProceduralBtf, generate};
use btf_core::{Precision, SampleSource};
use clap::Args;

use crate::progress;

/// Arguments of `btf generate`.
#[derive(Args)]
#[command(after_help = "\
The samples file holds every (view, light, texel) value: views x lights x size^2 x 3 scalars \
(ubo81 at 64 texels in f16: 242 MiB). Training and evaluation read procedural:MATERIAL:SIZE \
on the fly instead, without a file.")]
pub(crate) struct GenerateArgs {
    /// Material to generate.
    #[arg(long, value_enum, default_value_t = Material::Leather)]
    material: Material,
    /// Side of the square example in texels.
    #[arg(long, default_value_t = 64)]
    size: u32,
    /// Direction set used for views and lights.
    #[arg(long, value_enum, default_value_t = Dome::Ubo81)]
    dirs: Dome,
    /// Seed of the micro-geometry and albedo fields.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Scalar storage.
    #[arg(long, value_enum, default_value_t = Precision::F16)]
    precision: Precision,
    /// Output samples file (.safetensors).
    #[arg(short, long)]
    output: PathBuf,
}

pub(crate) fn run(a: GenerateArgs) -> Result<()> {
    btf_core::fs::check_output(&a.output, &[], btf_core::fs::OutputKind::Safetensors)?;
    let dirs = DirectionSet::dome(a.dirs);
    // The size first: the material's fields cost time to build.
    let bytes = btf_core::samples::checked_byte_len(dirs.len(), dirs.len(), a.size, a.size, a.precision)?;
    let src = ProceduralBtf::new(a.material, a.size, dirs.clone(), dirs, a.seed)?;
    eprintln!(
        "generating {} {}x{} on {} x {} directions ({:.1} MiB, {:?})",
        a.material.name(),
        a.size,
        a.size,
        src.views().len(),
        src.lights().len(),
        bytes as f64 / (1 << 20) as f64,
        a.precision
    );
    let t0 = Instant::now();
    let pb = progress::bar(0, "generate");
    let btf = generate(&src, a.precision, &progress::callback(&pb))?;
    pb.finish_and_clear();
    save_samples(&btf, &a.output)?;
    eprintln!("wrote {} in {:.1} s", a.output.display(), t0.elapsed().as_secs_f64());
    Ok(())
}
