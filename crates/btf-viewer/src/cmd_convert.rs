//! `btf convert IN OUT`: between UBO2014 DFMF `.btf` files and our samples container, and from
//! UBO2003 / ATRIUM archives (or any data the other commands read) to either.
//!
//! The output format follows OUT's extension: `.btf` writes a DFMF file (truncated SVD with
//! `--components` per channel, the way Bonn compresses), `.safetensors` a dense samples file.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use btf_core::formats::convert::{Crop, to_dense};
use btf_core::formats::dfmf::{ColourModel, DfmfFile, DfmfHeader, FactorizeOptions, write_dfmf};
use btf_core::formats::ubo2003::{JpegTransfer, Ubo2003Archive, Ubo2003Options};
use btf_core::formats::{FileKind, samples_file, sniff};
use btf_core::{Precision, SampleSource};
use clap::{Args, ValueEnum};

use crate::progress;

/// Colour model of a written DFMF file.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum ColourArg {
    /// Model 11: log(Y), U/Y, V/Y (what Bonn's files use; compresses best).
    Ylog,
    /// Model 0: plain RGB.
    Rgb,
}

/// Scalar storage of the output.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum ScalarArg {
    /// IEEE half (2 bytes).
    F16,
    /// IEEE single (4 bytes).
    F32,
}

/// How 8-bit JPEG values of UBO2003 archives become linear values.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum TransferArg {
    /// The sRGB decoding curve.
    Srgb,
    /// byte / 255.
    Linear,
}

/// Arguments of `btf convert`.
#[derive(Args)]
pub(crate) struct ConvertArgs {
    /// Input: a DFMF `.btf`, a UBO2003/ATRIUM `.zip`, a samples `.safetensors`, or
    /// procedural:MATERIAL[:SIZE[:DIRS[:SEED]]].
    input: String,
    /// Output: `.btf` (DFMF) or `.safetensors` (dense samples).
    output: PathBuf,
    /// Components per channel of a DFMF output (clamped to views x lights and to texels).
    #[arg(long, short = 'k', default_value_t = 32)]
    components: usize,
    /// Crop to X,Y,W,H texels (y = 0 is the top row).
    #[arg(long, value_parser = parse_crop)]
    crop: Option<[u32; 4]>,
    /// Scalar storage of the output.
    #[arg(long, value_enum, default_value_t = ScalarArg::F16)]
    scalar: ScalarArg,
    /// Colour model of a DFMF output.
    #[arg(long, value_enum, default_value_t = ColourArg::Ylog)]
    colour_model: ColourArg,
    /// Store DFMF values divided by cos(theta_light) (cosine flag 0) instead of including it.
    #[arg(long)]
    exclude_cosine: bool,
    /// Power iterations of the randomized SVD (more: closer to the optimal truncation).
    #[arg(long, default_value_t = 2)]
    power_iterations: u32,
    /// JPEG transfer of UBO2003 inputs.
    #[arg(long, value_enum, default_value_t = TransferArg::Srgb)]
    jpeg_transfer: TransferArg,
}

/// Parses "X,Y,W,H".
fn parse_crop(s: &str) -> Result<[u32; 4], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        return Err(format!("'{s}': expected X,Y,W,H in texels, e.g. 100,100,64,64"));
    }
    let mut out = [0u32; 4];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p.parse().map_err(|_| format!("'{p}' is not a whole number of texels"))?;
    }
    Ok(out)
}

/// Opens any input `btf convert` accepts.
fn open(spec: &str, transfer: TransferArg) -> Result<Box<dyn SampleSource>> {
    let path = Path::new(spec);
    if !spec.starts_with("procedural:") {
        match sniff(path)? {
            FileKind::Dfmf => return Ok(Box::new(DfmfFile::open(path)?)),
            FileKind::Zip => {
                let jpeg_transfer = match transfer {
                    TransferArg::Srgb => JpegTransfer::Srgb,
                    TransferArg::Linear => JpegTransfer::Linear,
                };
                let opts = Ubo2003Options { jpeg_transfer, ..Default::default() };
                return Ok(Box::new(Ubo2003Archive::open_with(path, opts)?));
            }
            FileKind::Safetensors => return Ok(Box::new(samples_file::load_samples(path)?)),
            FileKind::Unknown => {}
        }
    }
    crate::source::open(spec)
}

/// Runs `btf convert`.
pub(crate) fn run(a: ConvertArgs) -> Result<()> {
    let start = Instant::now();
    let src = open(&a.input, a.jpeg_transfer).with_context(|| format!("opening {}", a.input))?;
    let cropped;
    let src: &dyn SampleSource = match a.crop {
        Some([x, y, w, h]) => {
            cropped = Crop::new(&*src, x, y, w, h)?;
            &cropped
        }
        None => &*src,
    };
    let precision = match a.scalar {
        ScalarArg::F16 => Precision::F16,
        ScalarArg::F32 => Precision::F32,
    };
    let ext = a.output.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    eprintln!(
        "{}: {} x {} texels, {} views x {} lights",
        a.input,
        src.width(),
        src.height(),
        src.views().len(),
        src.lights().len()
    );
    match ext.as_deref() {
        Some("btf") => {
            let opts = FactorizeOptions {
                components: a.components,
                colour_model: match a.colour_model {
                    ColourArg::Ylog => ColourModel::YlogUvOverY,
                    ColourArg::Rgb => ColourModel::Rgb,
                },
                scalar: precision,
                cosine_flag: !a.exclude_cosine,
                header: DfmfHeader {
                    xml: format!("<btf-synth source=\"{}\"/>", src.meta().source.replace('"', "'")),
                    ..Default::default()
                },
                power_iterations: a.power_iterations,
                ..Default::default()
            };
            let pb = progress::bar(1, "factorising");
            let report = write_dfmf(src, &a.output, &opts, &progress::callback(&pb))?;
            pb.finish_and_clear();
            let res: Vec<String> = report.relative_residual.iter().map(|r| format!("{r:.2e}")).collect();
            println!(
                "wrote {} (DFMF, K = {}, {:?}, relative residual per channel {})",
                a.output.display(),
                report.components,
                precision,
                res.join(" ")
            );
        }
        Some("safetensors") => {
            let pb = progress::bar(1, "expanding");
            let dense = to_dense(src, precision, &progress::callback(&pb))?;
            pb.finish_and_clear();
            samples_file::save_samples(&dense, &a.output)?;
            println!(
                "wrote {} (samples, {:?}, {:.1} MiB)",
                a.output.display(),
                precision,
                dense.byte_len() as f64 / (1u64 << 20) as f64
            );
        }
        _ => bail!("{}: the output must end in .btf (DFMF) or .safetensors (samples)", a.output.display()),
    }
    eprintln!("took {:.1} s", start.elapsed().as_secs_f64());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_argument() {
        assert_eq!(parse_crop("1, 2,3,4"), Ok([1, 2, 3, 4]));
        assert!(parse_crop("1,2,3").is_err());
        assert!(parse_crop("1,2,3,-4").is_err());
    }
}
