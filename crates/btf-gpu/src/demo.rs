//! The GPU steps of `btf demo` (its CPU steps are `btf_core::demo`): the evaluator checked
//! against the CPU on the demo's held-out queries, and the renders of a plane and a sphere.

use btf_core::demo::max_abs_diff;
use btf_core::image::Image;
use btf_core::model::neural::NeuralModel;
use btf_core::model::{BtfModel, Query};
use btf_core::render::{Camera, Light, Mesh, RenderSettings};
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer};
use glam::Vec3;

use crate::{Evaluator, Gpu, GpuError, Renderer};

/// `queries` through the GPU evaluator and through the CPU: the largest |GPU - CPU|.
pub fn evaluator_check(gpu: &Gpu, model: &NeuralModel, queries: &[Query]) -> Result<f32, GpuError> {
    let gpu_rgb = Evaluator::new(gpu, model)?.eval(queries)?;
    let mut cpu_rgb = vec![Vec3::ZERO; queries.len()];
    model.eval_batch(queries, &mut cpu_rgb);
    Ok(max_abs_diff(&gpu_rgb, &cpu_rgb))
}

/// Size of one demo render (small: the software adapter runs them on the CPU).
pub const RENDER_SIZE: (u32, u32) = (256, 192);

/// One scene of the render sheet.
pub struct DemoScene {
    /// Its name.
    pub name: &'static str,
    /// The mesh.
    pub mesh: Mesh,
    /// The camera.
    pub camera: Camera,
    /// Example widths per unit of uv.
    pub uv_scale: f32,
}

/// The sheet's rows: a plane (UV scale 4) and a cube sphere (UV scale 6).
pub fn demo_scenes() -> Vec<DemoScene> {
    vec![
        DemoScene {
            name: "plane",
            mesh: Mesh::plane(2.0),
            camera: Camera::orbit(Vec3::ZERO, 2.6, 20.0, 40.0, 40.0),
            uv_scale: 4.0,
        },
        DemoScene {
            name: "sphere",
            mesh: Mesh::cube_sphere(1.0, 24),
            camera: Camera::orbit(Vec3::ZERO, 3.4, 20.0, 15.0, 40.0),
            uv_scale: 6.0,
        },
    ]
}

/// The sheet's columns: a directional light and a point light, with their captions.
pub fn demo_lights() -> [(&'static str, Light); 2] {
    [
        ("directional light from azimuth -60, elevation 35 deg", Light::from_angles_deg(-60.0, 35.0, Vec3::splat(1.0))),
        (
            "point light at (1.2, 1.5, 1.2)",
            Light::Point { position: Vec3::new(1.2, 1.5, 1.2), intensity: Vec3::splat(4.0) },
        ),
    ]
}

/// The render sheet and what the device measured.
pub struct RenderSheet {
    /// Rows [`demo_scenes`], columns [`demo_lights`], HDR.
    pub hdr: Image,
    /// Seconds of the renders by device timestamps (0 without them).
    pub gpu_seconds: f64,
}

/// Renders every scene under every light with the model's f_U synthesized by
/// histogram-preserving blending (periodic where the scene's uv wraps: the sphere), at
/// `exposure`.
pub fn renders(gpu: &Gpu, model: &NeuralModel, exposure: f32) -> Result<RenderSheet, GpuError> {
    let mut renderer = Renderer::new(gpu, model)?;
    let (w, h) = RENDER_SIZE;
    let lights = demo_lights();
    let mut rows: Vec<Image> = Vec::new();
    let mut gpu_seconds = 0.0;
    for scene in demo_scenes() {
        // The demo's uv scales make every wrap a whole number of example widths.
        let (period, _) = scene.mesh.synthesis_period(scene.uv_scale);
        let options = SynthOptions { period, ..SynthOptions::new(SynthMethod::Histogram) };
        let synth = Synthesizer::new(model.plane_u().clone(), options)?;
        renderer.set_synthesis(Some(&synth))?;
        renderer.set_mesh(&scene.mesh)?;
        let mut row: Option<Image> = None;
        for (_, light) in &lights {
            let settings = RenderSettings {
                width: w,
                height: h,
                camera: scene.camera,
                light: *light,
                uv_scale: scene.uv_scale,
                exposure,
            };
            let frame = renderer.render(&settings)?;
            gpu_seconds += frame.gpu_seconds.unwrap_or(0.0);
            row = Some(match row {
                None => frame.hdr,
                Some(r) => r.hconcat(&frame.hdr)?,
            });
        }
        rows.extend(row);
    }
    let mut it = rows.into_iter();
    let first = it.next().ok_or_else(|| GpuError::Unsupported("no demo scene".into()))?;
    let hdr = it.try_fold(first, |s, r| s.vconcat(&r))?;
    Ok(RenderSheet { hdr, gpu_seconds })
}
