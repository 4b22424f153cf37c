//! `btf convert IN OUT`: between UBO2014 DFMF `.btf` files and our samples container, and from
//! UBO2003 / ATRIUM archives (or any data the other commands read) to either.
//!
//! The output format follows OUT's extension: `.btf` writes a DFMF file (truncated SVD with
//! `--components` per channel, the way Bonn compresses), `.safetensors` a dense samples file.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};
use btf_core::formats::convert::{Crop, to_dense};
use btf_core::formats::dfmf::{ColourModel, DfmfHeader, FactorizeOptions, write_dfmf};
use btf_core::formats::ubo2003::{JpegTransfer, Ubo2003Archive, Ubo2003Options};
use btf_core::formats::{FileKind, samples_file, sniff};
use btf_core::source::DataSpec;
use btf_core::{Precision, SampleSource};
use clap::Args;

use crate::progress;

/// Arguments of `btf convert`.
#[derive(Args)]
pub(crate) struct ConvertArgs {
    /// Input: a DFMF `.btf`, a UBO2003/ATRIUM `.zip`, a samples `.safetensors`, or
    /// `procedural:MATERIAL[:SIZE[:DOME[:SEED]]]`.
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
    #[arg(long, value_enum, default_value_t = Precision::F16)]
    scalar: Precision,
    /// Colour model of a DFMF output.
    #[arg(long, value_enum, default_value_t = ColourModel::YlogUvOverY)]
    colour_model: ColourModel,
    /// Store DFMF values divided by cos(theta_light) (cosine flag 0) instead of including it.
    #[arg(long)]
    exclude_cosine: bool,
    /// Colour model ylog: the least luminance stored (darker samples are stored at it; the log
    /// of near-zero values would take the factorisation's error). Default: 10 % of the data's
    /// mean luminance.
    #[arg(long)]
    luminance_floor: Option<f32>,
    /// Power iterations of the randomized SVD (more: closer to the optimal truncation), 0..=32.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(0..=32))]
    power_iterations: u32,
    /// JPEG transfer of UBO2003 inputs.
    #[arg(long, value_enum, default_value_t = JpegTransfer::Srgb)]
    jpeg_transfer: JpegTransfer,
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
fn open(spec: &DataSpec, jpeg_transfer: JpegTransfer) -> Result<Box<dyn SampleSource>> {
    if let DataSpec::File(path) = spec
        && sniff(path)? == FileKind::Zip
    {
        let opts = Ubo2003Options { jpeg_transfer, ..Default::default() };
        return Ok(Box::new(Ubo2003Archive::open_with(path, opts)?));
    }
    Ok(spec.open()?)
}

/// Runs `btf convert`.
pub(crate) fn run(a: ConvertArgs) -> Result<()> {
    let start = Instant::now();
    let spec = DataSpec::parse(&a.input)?;
    let inputs: Vec<&Path> = match &spec {
        DataSpec::File(p) => vec![p.as_path()],
        DataSpec::Procedural { .. } => vec![],
    };
    btf_core::fs::check_output(&a.output, &inputs, btf_core::fs::OutputKind::BtfOrSamples)?;
    let src = open(&spec, a.jpeg_transfer)?;
    let cropped;
    let src: &dyn SampleSource = match a.crop {
        Some([x, y, w, h]) => {
            cropped = Crop::new(&*src, x, y, w, h)?;
            &cropped
        }
        None => &*src,
    };
    let precision = a.scalar;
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
                colour_model: a.colour_model,
                scalar: precision,
                cosine_flag: !a.exclude_cosine,
                header: DfmfHeader {
                    xml: format!("<btf-synth source=\"{}\"/>", src.meta().source.replace('"', "'")),
                    ..Default::default()
                },
                power_iterations: a.power_iterations,
                luminance_floor: a.luminance_floor,
                ..Default::default()
            };
            let pb = progress::bar(1, "factorising");
            let report = write_dfmf(src, &a.output, &opts, &progress::callback(&pb))?;
            pb.finish_and_clear();
            let res: Vec<String> = report.relative_residual.iter().map(|r| format!("{r:.2e}")).collect();
            let r = &report.reconstruction;
            println!(
                "wrote {} (DFMF, K = {}, {:?}, {:?}, relative residual per channel {})\n  \
                 reconstruction against the input ({} samples): PSNR {:.2} dB, max error {:.4} (input max {:.4}, \
                 decoded max {:.4}){}",
                a.output.display(),
                report.components,
                precision,
                a.colour_model,
                res.join(" "),
                r.samples,
                r.psnr_db,
                r.max_abs_error,
                r.source_max,
                r.decoded_max,
                if report.luminance_floor > 0.0 {
                    format!("; luminance floor {:.3e}", report.luminance_floor)
                } else {
                    String::new()
                }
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
