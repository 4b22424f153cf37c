//! `btf synth`: a flat, orthographic image of a model's BTF synthesized on the infinite plane
//! (the CPU reference: `NeuralModel::eval_batch_with` over a `Synthesizer` of f_U).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use btf_core::Direction;
use btf_core::image::{Image, Tonemap};
use btf_core::model::Query;
use btf_core::model::file::{AnyModel, load_any};
use btf_core::model::neural::NeuralModel;
use btf_core::model::plane::FeaturePlane;
use btf_core::position::PlanePoint;
use btf_core::synth::{Filter, Placement, SynthMethod, SynthOptions, Synthesizer, Window};
use clap::Args;
use glam::{DVec2, Vec3};

fn method_help() -> String {
    SynthMethod::ALL.iter().map(|m| format!("{} ({})", m.name(), m.description())).collect::<Vec<_>>().join("; ")
}

/// Options shared by `btf synth` and `btf texture`: the method and its parameters, the window.
#[derive(Args)]
pub(crate) struct SynthesisArgs {
    /// Synthesis method: tiling, linear, histogram, hex or quilt (see below).
    #[arg(long, default_value = "histogram", value_parser = parse_method)]
    method: SynthMethod,
    /// Example widths spanned by the image's width (pixels are square).
    #[arg(long, default_value_t = 4.0)]
    uv_scale: f32,
    /// Top-left corner of the image on the infinite plane, X,Y in example widths (any magnitude
    /// up to 2^30, e.g. 1e7,1e7).
    #[arg(long, default_value = "0,0", value_parser = parse_at, allow_hyphen_values = true)]
    at: PlanePoint,
    /// Image size WxH in pixels.
    #[arg(long, default_value = "512x512", value_parser = parse_size)]
    size: (u32, u32),
    /// Seed of the random patch placements (and of quilting).
    #[arg(long, default_value_t = 1)]
    seed: u32,
    /// Patch placement of the blending methods: inside (patches stay inside the example: no
    /// seams on non-tileable examples) or wrap (offsets over the whole example, for tileable
    /// examples).
    #[arg(long, default_value = "inside", value_parser = ["inside", "wrap"])]
    placement: String,
    /// Plane sampling: linear (trilinear) or nearest.
    #[arg(long, default_value = "linear", value_parser = ["linear", "nearest"])]
    filter: String,
    /// Histogram blending: LUT entries per channel.
    #[arg(long, default_value_t = btf_core::synth::histogram::DEFAULT_LUT_WIDTH)]
    lut_width: u32,
    /// Hex-tiling: contrast of the weight gain in [0, 1) (0.5 = off).
    #[arg(long, default_value_t = 0.7)]
    contrast: f32,
    /// Hex-tiling: per-tile rotation strength in [0, 1] (rotates features, not their response to
    /// light; off by default).
    #[arg(long, default_value_t = 0.0)]
    rotation: f32,
    /// Quilting: side of the quilt in example widths (it is materialised: memory grows with
    /// the square).
    #[arg(long, default_value_t = 3.0)]
    quilt_size: f32,
}

impl SynthesisArgs {
    /// The synthesizer options these arguments select.
    pub(crate) fn options(&self) -> SynthOptions {
        let mut o = SynthOptions::new(self.method);
        o.seed = self.seed;
        o.placement = if self.placement == "wrap" { Placement::Wrap } else { Placement::Inside };
        o.filter = if self.filter == "nearest" { Filter::Nearest } else { Filter::Linear };
        o.lut_width = self.lut_width;
        o.hex.contrast = self.contrast;
        o.hex.rotation = self.rotation;
        o.quilt.size = self.quilt_size;
        o
    }

    /// The window these arguments select.
    pub(crate) fn window(&self) -> Result<Window> {
        Ok(Window::new(self.at, self.uv_scale, self.size.0, self.size.1)?)
    }

    /// Binds the method to `example`, printing what was precomputed and how long it took.
    pub(crate) fn synthesizer(&self, example: FeaturePlane) -> Result<Synthesizer> {
        let t0 = Instant::now();
        let s = Synthesizer::new(example, self.options())?;
        eprintln!("[cpu] {} (derived in {:.2} s)", s.describe(), t0.elapsed().as_secs_f64());
        if let Some(q) = s.quilt() {
            let e = s.example();
            let six_k = btf_core::synth::quilt::Quilt::memory_for(15 * e.width(), 15 * e.height(), e.channels());
            eprintln!(
                "[cpu] quilt memory {:.1} MiB for {}x{} texels; a 15x quilt (the seed's 6K at 400 texels) would need {:.2} GiB",
                q.bytes() as f64 / (1 << 20) as f64,
                q.plane().width(),
                q.plane().height(),
                six_k as f64 / (1u64 << 30) as f64
            );
        }
        Ok(s)
    }
}

/// Parses a method name.
pub(crate) fn parse_method(s: &str) -> Result<SynthMethod, String> {
    SynthMethod::by_name(s).map_err(|e| e.to_string())
}

/// Parses "WxH" (pixels, 1..=32768 each).
pub(crate) fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("'{s}': expected WxH, e.g. 512x512"))?;
    let p = |v: &str| -> Result<u32, String> {
        let n: u32 = v.trim().parse().map_err(|_| format!("'{v}' is not a pixel count"))?;
        if n == 0 || n > btf_core::image::MAX_IMAGE_SIDE {
            return Err(format!("{n} pixels: each side must be 1..={}", btf_core::image::MAX_IMAGE_SIDE));
        }
        Ok(n)
    };
    Ok((p(w)?, p(h)?))
}

/// Parses "X,Y" in example widths into an exact plane point (|X|, |Y| < 2^30).
pub(crate) fn parse_at(s: &str) -> Result<PlanePoint, String> {
    let (x, y) = s.split_once(',').ok_or_else(|| format!("'{s}': expected X,Y in example widths, e.g. 0,0"))?;
    let p = |v: &str| -> Result<f64, String> {
        let n: f64 = v.trim().parse().map_err(|_| format!("'{v}' is not a number"))?;
        if !n.is_finite() || n.abs() >= (1u64 << 30) as f64 {
            return Err(format!("{v}: positions must be finite and within +-2^30 example widths"));
        }
        Ok(n)
    };
    Ok(PlanePoint::from_f64(DVec2::new(p(x)?, p(y)?)))
}

/// Arguments of `btf synth`.
#[derive(Args)]
#[command(after_help = format!("Methods: {}", method_help()))]
pub(crate) struct SynthArgs {
    /// Model file (Triple Plane or NeuMIP-like: synthesis runs on its positional plane).
    model: PathBuf,
    #[command(flatten)]
    synthesis: SynthesisArgs,
    /// View direction THETA,PHI in degrees (the image is orthographic: one view for all pixels).
    #[arg(long, value_parser = crate::parse_angles, default_value = "0,0")]
    view: Direction,
    /// Light direction THETA,PHI in degrees (directional light).
    #[arg(long, value_parser = crate::parse_angles, default_value = "45,0")]
    light: Direction,
    /// Linear exposure applied before the sRGB tonemap of a PNG.
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    /// Output image (.exr: linear float, BTF x cos theta_light; .png: tonemapped sRGB).
    #[arg(short, long)]
    output: PathBuf,
}

/// Renders `window` of the synthesized BTF under one view and light (orthographic).
pub(crate) fn render(
    model: &NeuralModel,
    synth: &Synthesizer,
    window: &Window,
    view: Direction,
    light: Direction,
) -> Result<Image> {
    let (w, h) = (window.width as usize, window.height as usize);
    let mut pixels = vec![Vec3::ZERO; w * h];
    // Rows in chunks of about a million queries, so memory does not grow with the image.
    let rows = (1usize << 20).div_ceil(w).max(1);
    let fp = window.pixel_size();
    for (chunk, out) in pixels.chunks_mut(rows * w).enumerate() {
        let y0 = (chunk * rows) as u32;
        let queries: Vec<Query> = (0..out.len())
            .map(|i| {
                let (x, y) = ((i % w) as u32, y0 + (i / w) as u32);
                Query { pos: window.position(x, y), view, light, footprint: fp }
            })
            .collect();
        model.eval_batch_with(synth, &queries, out);
    }
    Ok(Image::from_pixels(window.width, window.height, pixels)?)
}

pub(crate) fn run(a: SynthArgs) -> Result<()> {
    let (model, _) = load_any(&a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let model = match model {
        AnyModel::Neural(m) => m,
        _ => bail!("{}: synthesis needs a neural model with a positional plane (PCA-K has none)", a.model.display()),
    };
    let window = a.synthesis.window()?;
    let synth = a.synthesis.synthesizer(model.plane_u.clone())?;
    let t0 = Instant::now();
    let img = render(&model, &synth, &window, a.view, a.light)?;
    let dt = t0.elapsed().as_secs_f64();
    let n = window.width as f64 * window.height as f64;
    eprintln!("[cpu] {n} queries in {dt:.2} s ({:.2} M queries/s)", n / dt.max(1e-9) / 1e6);
    img.save(&a.output, Tonemap { exposure: a.exposure }).with_context(|| format!("writing {}", a.output.display()))?;
    println!("{}", a.output.display());
    Ok(())
}
