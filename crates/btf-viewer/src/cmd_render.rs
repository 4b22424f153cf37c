//! `btf render`: a mesh (built-in plane, sphere, cloth, or a glTF file) with a model's BTF,
//! f_U synthesized by a method, rendered on the GPU (`btf_gpu::Renderer`), or the same
//! scene on the CPU ray-cast reference (`btf_core::render::reference`) with `--cpu`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use btf_core::image::Tonemap;
use btf_core::model::file::{AnyModel, load_any};
use btf_core::render::{self, Camera, Light, Mesh, RenderSettings};
use btf_core::synth::{Filter, Placement, SynthMethod, SynthOptions, Synthesizer};
use clap::Args;
use glam::Vec3;

use crate::cmd_synth::parse_size;

/// Side of the built-in plane and cloth, radius of the sphere (scene units).
const PLANE_SIZE: f32 = 2.0;
const SPHERE_RADIUS: f32 = 1.0;

/// Which mesh.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Scene {
    Plane,
    Sphere,
    Cloth,
    File(PathBuf),
}

fn parse_scene(s: &str) -> Result<Scene, String> {
    match s {
        "plane" => Ok(Scene::Plane),
        "sphere" => Ok(Scene::Sphere),
        "cloth" => Ok(Scene::Cloth),
        _ => {
            let p = PathBuf::from(s);
            match p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
                Some("gltf" | "glb") => Ok(Scene::File(p)),
                _ => Err(format!("'{s}': expected plane, sphere, cloth or a .gltf / .glb file")),
            }
        }
    }
}

/// `--method`: none (the model's f_U tiled) or a synthesis method.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MethodArg(Option<SynthMethod>);

fn parse_method(s: &str) -> Result<MethodArg, String> {
    if s == "none" { Ok(MethodArg(None)) } else { crate::cmd_synth::parse_method(s).map(|m| MethodArg(Some(m))) }
}

fn parse_floats(s: &str, n: std::ops::RangeInclusive<usize>, what: &str) -> Result<Vec<f32>, String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>().map_err(|_| format!("'{p}' is not a number")))
        .collect::<Result<_, _>>()?;
    if !n.contains(&v.len()) || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("'{s}': expected {what}"));
    }
    Ok(v)
}

/// A light without its colour: `dir:AZ,EL` (degrees) or `point:X,Y,Z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum LightArg {
    Directional { azimuth: f32, elevation: f32 },
    Point(Vec3),
}

fn parse_light(s: &str) -> Result<LightArg, String> {
    if let Some(rest) = s.strip_prefix("dir:") {
        let v = parse_floats(rest, 2..=2, "dir:AZ,EL in degrees, e.g. dir:30,50")?;
        return Ok(LightArg::Directional { azimuth: v[0], elevation: v[1] });
    }
    if let Some(rest) = s.strip_prefix("point:") {
        let v = parse_floats(rest, 3..=3, "point:X,Y,Z in scene units, e.g. point:0.5,1.5,0.5")?;
        return Ok(LightArg::Point(Vec3::new(v[0], v[1], v[2])));
    }
    Err(format!("'{s}': expected dir:AZ,EL or point:X,Y,Z"))
}

fn parse_camera(s: &str) -> Result<(f32, f32, Option<f32>), String> {
    let v = parse_floats(s, 2..=3, "AZ,EL[,DIST], e.g. 30,35,3")?;
    if v.len() == 3 && v[2] <= 0.0 {
        return Err(format!("camera distance {} must be > 0", v[2]));
    }
    Ok((v[0], v[1], v.get(2).copied()))
}

/// Arguments of `btf render`.
#[derive(Args)]
#[command(after_help = "\
Scenes: plane (2 x 2 units, y up), sphere (radius 1), cloth (2 x 2 draped heightfield with \
folds), or a glTF 2.0 file (.gltf with external or base64 buffers, .glb; every triangle \
primitive of the default scene with its node transforms; NORMAL and TEXCOORD_0 required, \
missing tangents are generated with MikkTSpace).

The BTF position of a surface point is uv * --uv-scale example widths; view and light are \
taken in the tangent frame of the surface. Pixels whose view or light is below the shading \
normal's horizon are black (BTFs are measured on the upper hemisphere only), as are pixels \
that see no surface. Output: .exr is linear radiance (BTF x cos theta_light x irradiance), \
.png the sRGB tonemap (exposure, clamp, sRGB curve).

Methods: none (the model's positional plane tiled, no synthesis), tiling, linear, histogram, \
hex, quilt (see `btf synth --help`).")]
pub(crate) struct RenderArgs {
    /// Model file (Triple Plane or NeuMIP-like).
    model: PathBuf,
    /// plane, sphere, cloth, or FILE.gltf / FILE.glb.
    #[arg(long, default_value = "plane", value_parser = parse_scene)]
    scene: Scene,
    /// Synthesis method of the positional plane: none, tiling, linear, histogram, hex or quilt.
    #[arg(long, default_value = "histogram", value_parser = parse_method)]
    method: MethodArg,
    /// Example widths per unit of the mesh's uv (built-in meshes: uv spans [0, 1]).
    #[arg(long, default_value_t = 4.0)]
    uv_scale: f32,
    /// dir:AZ,EL (degrees: azimuth about +y from +z, elevation above the ground plane) or
    /// point:X,Y,Z (scene units).
    #[arg(long, default_value = "dir:30,50", value_parser = parse_light)]
    light: LightArg,
    /// The light's irradiance (directional) or intensity (point: irradiance at distance r is
    /// intensity / r^2), the same for R, G and B.
    #[arg(long, default_value_t = 1.0)]
    intensity: f32,
    /// Camera AZ,EL[,DIST] around the scene's centre (degrees, as --light; DIST in scene
    /// units, default 3 for the built-in scenes and 2.5 bounding radii for a file).
    #[arg(long, default_value = "30,35", value_parser = parse_camera, allow_hyphen_values = true)]
    camera: (f32, f32, Option<f32>),
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 40.0)]
    fov: f32,
    /// Image size WxH in pixels.
    #[arg(long, default_value = "512x512", value_parser = parse_size)]
    size: (u32, u32),
    /// Linear exposure applied before the sRGB tonemap of a PNG.
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    /// Seed of the synthesis method's random patch placements.
    #[arg(long, default_value_t = 1)]
    seed: u32,
    /// Patch placement of the blending methods: inside or wrap (see `btf synth --help`).
    #[arg(long, default_value = "inside", value_parser = ["inside", "wrap"])]
    placement: String,
    /// Plane sampling: linear (trilinear) or nearest.
    #[arg(long, default_value = "linear", value_parser = ["linear", "nearest"])]
    filter: String,
    /// Render on the CPU reference instead of the GPU: one ray per pixel (the plane scene as the
    /// exact plane, other scenes against their triangles), the GPU's G-buffer and shading rules.
    #[arg(long)]
    cpu: bool,
    /// Use the software GPU adapter (Mesa lavapipe) instead of the high-performance one.
    #[arg(long, conflicts_with = "cpu")]
    software: bool,
    /// Output image (.png or .exr).
    #[arg(short, long)]
    output: PathBuf,
}

fn mesh_of(scene: &Scene) -> Result<Mesh> {
    Ok(match scene {
        Scene::Plane => Mesh::plane(PLANE_SIZE),
        Scene::Sphere => Mesh::sphere(SPHERE_RADIUS, 96, 48),
        Scene::Cloth => Mesh::cloth(PLANE_SIZE, 128),
        Scene::File(p) => render::load_gltf(p).with_context(|| format!("loading the scene {}", p.display()))?,
    })
}

pub(crate) fn run(a: RenderArgs) -> Result<()> {
    match a.output.extension().and_then(|e| e.to_str()) {
        Some("png" | "exr") => {}
        _ => bail!("{}: the output must be a .png or .exr file", a.output.display()),
    }
    let (model, _) = load_any(&a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let model = match model {
        AnyModel::Neural(m) => m,
        _ => bail!("{}: rendering needs a neural model (Triple Plane or NeuMIP-like)", a.model.display()),
    };
    let mesh = mesh_of(&a.scene)?;
    let (lo, hi) = mesh.bounds();
    let (centre, radius) = match a.scene {
        Scene::File(_) => (0.5 * (lo + hi), (0.5 * (hi - lo).length()).max(1e-6)),
        _ => (Vec3::ZERO, 1.0),
    };
    let (azimuth, elevation, distance) = a.camera;
    let distance = distance.unwrap_or(match a.scene {
        Scene::File(_) => 2.5 * radius,
        _ => 3.0,
    });
    let color = Vec3::splat(a.intensity);
    let light = match a.light {
        LightArg::Directional { azimuth, elevation } => Light::from_angles_deg(azimuth, elevation, color),
        LightArg::Point(position) => Light::Point { position, intensity: color },
    };
    let settings = RenderSettings {
        width: a.size.0,
        height: a.size.1,
        camera: Camera::orbit(centre, distance, azimuth, elevation, a.fov),
        light,
        uv_scale: a.uv_scale,
        exposure: a.exposure,
    };
    settings.validate()?;
    let synth = match a.method.0 {
        Some(method) => {
            let mut o = SynthOptions::new(method);
            o.seed = a.seed;
            o.placement = if a.placement == "wrap" { Placement::Wrap } else { Placement::Inside };
            o.filter = if a.filter == "nearest" { Filter::Nearest } else { Filter::Linear };
            let t0 = Instant::now();
            let s = Synthesizer::new(model.plane_u.clone(), o)?;
            eprintln!("[cpu] {} (derived in {:.2} s)", s.describe(), t0.elapsed().as_secs_f64());
            Some(s)
        }
        None => None,
    };
    eprintln!(
        "scene {:?}: {} triangles, {} vertices; camera {:?}",
        a.scene,
        mesh.triangle_count(),
        mesh.positions.len(),
        settings.camera
    );
    if a.cpu {
        let t0 = Instant::now();
        let tiled = render::tiled(&model);
        let source: &dyn btf_core::model::PositionalFeatures = match &synth {
            Some(s) => s,
            None => &tiled,
        };
        let img = match a.scene {
            Scene::Plane => render::reference::render_plane(&model, source, &settings, PLANE_SIZE)?,
            _ => render::reference::render_mesh(&model, source, &mesh, &settings)?,
        };
        eprintln!("[cpu] reference renderer: {}x{} in {:.2} s", a.size.0, a.size.1, t0.elapsed().as_secs_f64());
        img.save(&a.output, Tonemap { exposure: a.exposure })
            .with_context(|| format!("writing {}", a.output.display()))?;
    } else {
        let choice =
            if a.software { btf_gpu::AdapterChoice::Software } else { btf_gpu::AdapterChoice::HighPerformance };
        let gpu = btf_gpu::Gpu::new(choice)?;
        eprintln!(
            "[gpu] adapter: {}{}",
            gpu.describe(),
            if gpu.is_software() { " (software: timings are CPU time, not GPU performance)" } else { "" }
        );
        let mut renderer = btf_gpu::Renderer::new(&gpu, &model)?;
        renderer.set_synthesis(synth.as_ref())?;
        renderer.set_mesh(&mesh)?;
        let t0 = Instant::now();
        let frame = renderer.render(&settings)?;
        eprintln!(
            "[gpu] {}x{} in {:.2} s wall{}",
            frame.width,
            frame.height,
            t0.elapsed().as_secs_f64(),
            frame.gpu_seconds.map_or(String::new(), |s| format!(", {:.2} ms by device timestamps", s * 1e3))
        );
        write_frame(&a.output, &frame)?;
    }
    println!("{}", a.output.display());
    Ok(())
}

/// PNG: the GPU's own tonemapped bytes; EXR: the linear radiance.
fn write_frame(path: &Path, frame: &btf_gpu::Frame) -> Result<()> {
    let r = if path.extension().and_then(|e| e.to_str()) == Some("exr") {
        frame.hdr.save_exr(path)
    } else {
        render::save_srgb8_png(path, frame.width, frame.height, &frame.srgb8)
    };
    r.with_context(|| format!("writing {}", path.display()))
}
