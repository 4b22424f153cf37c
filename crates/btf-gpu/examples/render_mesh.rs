//! Renders the built-in cloth with a Triple Plane model, its positional plane synthesized by
//! histogram-preserving blending, on the software adapter (Mesa lavapipe), to a PNG.
//!
//! ```text
//! cargo run --release -p btf-gpu --example render_mesh [-- OUT.png [WxH]]
//! ```
//!
//! The model is freshly initialised (no training needed), so the picture shows the shading
//! frame and the synthesis, not a material. `tests/tests/parity_render.rs` runs [`run`] on a
//! small image.

use std::path::Path;

use btf_core::model::neural::{NeuralConfig, NeuralModel};
use btf_core::render::{self, Camera, Light, Mesh, RenderSettings};
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer};
use btf_gpu::{AdapterChoice, Gpu, Renderer};
use glam::Vec3;

/// What [`run`] produced.
pub(crate) struct Report {
    /// The adapter, as [`Gpu::describe`] gives it.
    pub(crate) adapter: String,
    /// Pixels that see the lit cloth.
    pub(crate) lit_pixels: usize,
    /// The frame's device time, when the adapter has timestamps (CPU time on a software
    /// adapter, never a GPU figure).
    pub(crate) gpu_seconds: Option<f64>,
}

/// Renders a `width` x `height` image of the cloth into `out` (PNG).
pub(crate) fn run(out: &Path, width: u32, height: u32) -> Result<Report, Box<dyn std::error::Error>> {
    let gpu = Gpu::new(AdapterChoice::Software)?;
    let mut model = NeuralModel::new(NeuralConfig::triple_plane(), 32, 32, Vec3::new(0.4, 0.3, 0.25), 7)?;
    // N(0, 1) positional features, so that the synthesis is visible.
    model.plane_u_values_mut().iter_mut().for_each(|v| *v *= 10.0);
    let synth = Synthesizer::new(model.plane_u().clone(), SynthOptions::new(SynthMethod::Histogram))?;
    let mut renderer = Renderer::new(&gpu, &model)?;
    renderer.set_synthesis(Some(&synth))?;
    renderer.set_mesh(&Mesh::cloth(2.0, 64))?;
    let settings = RenderSettings {
        width,
        height,
        camera: Camera::orbit(Vec3::ZERO, 2.6, 25.0, 40.0, 45.0),
        light: Light::from_angles_deg(-40.0, 55.0, Vec3::ONE),
        uv_scale: 6.0,
        exposure: 1.0,
    };
    let frame = renderer.render(&settings)?;
    render::save_srgb8_png(out, frame.width, frame.height, &frame.srgb8)?;
    let lit_pixels = frame.hdr.pixels().iter().filter(|p| p.max_element() > 0.0).count();
    Ok(Report { adapter: gpu.describe(), lit_pixels, gpu_seconds: frame.gpu_seconds })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = args.first().map_or("render_mesh.png", |s| s.as_str());
    let (w, h) = match args.get(1).and_then(|s| s.split_once('x')) {
        Some((w, h)) => (w.parse()?, h.parse()?),
        None => (320, 240),
    };
    let r = run(Path::new(out), w, h)?;
    println!("{out}: {w}x{h} on {}, {} lit pixels", r.adapter, r.lit_pixels);
    if let Some(s) = r.gpu_seconds {
        println!("device time {:.1} ms (a software adapter's: CPU time, not GPU performance)", s * 1e3);
    }
    Ok(())
}
