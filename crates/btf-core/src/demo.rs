//! The steps of `btf demo` (the README's main job) that run on the CPU, one function each, so
//! that a test or a library user can run any of them alone: the procedural material's maps
//! and reference slices, the demo's training preset, the held-out comparison of model and
//! reference, and the synthesis sheet. The GPU steps are in btf-gpu's `demo` module; the
//! command line writes the files and the report.

use glam::Vec3;

use crate::direction::{Direction, DirectionSet, Dome};
use crate::error::Result;
use crate::evaluate::slice_pair;
use crate::generate::{Material, ProceduralBtf};
use crate::image::{Image, Tonemap};
use crate::metrics::{self, Metrics};
use crate::model::Query;
use crate::model::neural::{NeuralConfig, NeuralModel};
use crate::model::plane::texel_centre;
use crate::model::train::TrainConfig;
use crate::position::PlanePoint;
use crate::samples::SampleSource;
use crate::source::DataSpec;
use crate::synth::{SynthMethod, SynthOptions, Synthesizer, Window, render_window};

/// What the demo trains and shows.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoConfig {
    /// The built-in material.
    pub material: Material,
    /// Side of the example, texels.
    pub size: u32,
    /// Training steps of the Triple Plane.
    pub steps: u64,
    /// Seed of the material, the initialisation, the sampling and the held-out split.
    pub seed: u64,
}

/// Samples per training step of the demo's model (`btf demo` and the viewer's demo material).
pub const DEMO_BATCH: usize = 1 << 14;

/// The dome of the demo's material (the smaller one: training data is drawn on demand).
pub const DEMO_DOME: Dome = Dome::Ubo81;

/// The largest demo material side, texels.
pub const DEMO_MAX_SIZE: u32 = 1024;

impl Default for DemoConfig {
    /// The procedural leather, 64 texels, 2,000 steps, seed 1.
    fn default() -> Self {
        Self { material: Material::Leather, size: 64, steps: 2000, seed: 1 }
    }
}

impl DemoConfig {
    /// Checks the sizes the demo accepts.
    pub fn validate(&self) -> Result<()> {
        if self.size == 0 || self.size > DEMO_MAX_SIZE {
            return Err(crate::Error::InvalidArgument(format!(
                "--size must be 1..={DEMO_MAX_SIZE} texels for the demo, got {}",
                self.size
            )));
        }
        if self.steps == 0 {
            return Err(crate::Error::InvalidArgument("--steps must be at least 1".into()));
        }
        Ok(())
    }

    /// The training data: the procedural material on [`DEMO_DOME`], evaluated on the fly.
    pub fn data(&self) -> DataSpec {
        DataSpec::Procedural { material: self.material, size: self.size, dome: DEMO_DOME, seed: self.seed }
    }

    /// The network: what a fresh `btf train` job trains (the paper's Triple Plane with
    /// [`crate::model::job::FRESH_OUTPUT`] on the output layer).
    pub fn network(&self) -> crate::Result<NeuralConfig> {
        crate::model::job::NeuralOverrides::default().fresh()
    }

    /// The training preset: the library's defaults at [`DEMO_BATCH`] samples per step.
    pub fn training(&self) -> TrainConfig {
        TrainConfig { steps: self.steps, batch: DEMO_BATCH, seed: self.seed, ..TrainConfig::default() }
    }

    /// A file name that carries every parameter (the viewer's cache).
    pub fn cache_file_name(&self) -> String {
        format!(
            "demo-{}-{}px-{}steps-seed{}-{}-v{}.safetensors",
            self.material.name(),
            self.size,
            self.steps,
            self.seed,
            // The network's defaults change what a cached file holds.
            format!(
                "{:?}{}-sm{}",
                crate::model::job::FRESH_OUTPUT,
                if crate::model::job::FRESH_POLE_BLEND { "-pole" } else { "" },
                crate::model::train::DIR_SMOOTHNESS
            )
            .to_lowercase(),
            crate::model::file::MODEL_FORMAT_VERSION
        )
    }
}

/// The material's maps and reference slices.
pub struct MaterialSheets {
    /// Height of the micro-geometry over the relief: 0 = base, 1 = peak.
    pub height: Image,
    /// Albedo.
    pub albedo: Image,
    /// Reference slices: rows [`SHEET_VIEWS`], columns [`SHEET_LIGHTS`] (nearest dome
    /// directions).
    pub slices: Image,
}

/// The views of [`MaterialSheets::slices`], (theta, phi) in degrees.
pub const SHEET_VIEWS: [(f32, f32); 3] = [(0.0, 0.0), (45.0, 0.0), (75.0, 0.0)];
/// The lights of [`MaterialSheets::slices`]: 60 degrees from four azimuths, and the normal.
pub const SHEET_LIGHTS: [(f32, f32); 5] = [(60.0, 0.0), (60.0, 90.0), (60.0, 180.0), (60.0, 270.0), (0.0, 0.0)];

/// The maps and slices of a procedural material (`progress` is called once per slice).
pub fn material_sheets(src: &ProceduralBtf, progress: &mut dyn FnMut()) -> Result<MaterialSheets> {
    let relief = src.relief().max(1e-6);
    let mut height = src.height_map()?;
    height.pixels_mut().iter_mut().for_each(|p| *p /= relief);
    let (w, h) = (src.width(), src.height());
    let mut sheet = Image::new(w * SHEET_LIGHTS.len() as u32, h * SHEET_VIEWS.len() as u32)?;
    for (r, &(tv, pv)) in SHEET_VIEWS.iter().enumerate() {
        let v = src.views().nearest(Direction::from_spherical_deg(tv, pv)?);
        for (c, &(tl, pl)) in SHEET_LIGHTS.iter().enumerate() {
            let l = src.lights().nearest(Direction::from_spherical_deg(tl, pl)?);
            for y in 0..h {
                for x in 0..w {
                    sheet.set(c as u32 * w + x, r as u32 * h + y, src.sample(v, l, x, y));
                }
            }
            progress();
        }
    }
    Ok(MaterialSheets { height, albedo: src.albedo_map()?, slices: sheet })
}

/// One held-out slice of the comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct SliceAccuracy {
    /// View (theta, phi), degrees.
    pub view_deg: [f32; 2],
    /// Light (theta, phi), degrees.
    pub light_deg: [f32; 2],
    /// The metrics of the model's slice against the reference (FLIP at exposure 1).
    pub metrics: Metrics,
}

/// Held-out slices side by side: reference and model.
pub struct HeldoutComparison {
    /// Rows: one held-out pair each; columns: reference, model.
    pub sheet: Image,
    /// The metrics of each row.
    pub slices: Vec<SliceAccuracy>,
    /// Every texel query of the rows (what the GPU evaluator is checked on).
    pub queries: Vec<Query>,
}

/// The first `n` pairs of `heldout` (pair = view * lights + light) as reference / model slices.
pub fn heldout_comparison(
    model: &NeuralModel,
    src: &dyn SampleSource,
    heldout: &[u32],
    n: usize,
) -> Result<HeldoutComparison> {
    let nl = src.lights().len() as u32;
    let (w, h) = (src.width(), src.height());
    let mut rows: Vec<Image> = Vec::new();
    let mut slices = Vec::new();
    let mut queries = Vec::new();
    for &p in heldout.iter().take(n) {
        let (v, l) = ((p / nl) as usize, (p % nl) as usize);
        let (vd, ld) = (src.views().directions()[v], src.lights().directions()[l]);
        let (reference, predicted) = slice_pair(model, src, v, l)?;
        for y in 0..h {
            for x in 0..w {
                queries.push(Query::new(PlanePoint::from_uv(texel_centre(x, y, w, h)), vd, ld));
            }
        }
        let metrics = metrics::all(&reference, &predicted, 1.0, Tonemap { exposure: 1.0 })?;
        let deg = |d: Direction| [d.theta().to_degrees(), d.phi().to_degrees()];
        slices.push(SliceAccuracy { view_deg: deg(vd), light_deg: deg(ld), metrics });
        rows.push(reference.hconcat(&predicted)?);
    }
    let sheet = match rows.split_first() {
        Some((first, rest)) => rest.iter().try_fold(first.clone(), |s, r| s.vconcat(r))?,
        None => Image::new(1, 1)?,
    };
    Ok(HeldoutComparison { sheet, slices, queries })
}

/// The synthesis sheet's methods (columns).
pub const SHEET_METHODS: [SynthMethod; 4] =
    [SynthMethod::Tiling, SynthMethod::Hex, SynthMethod::Histogram, SynthMethod::Structure];
/// Example widths across each method's window, at one texel per pixel: enough copies of the
/// example for repetition, or its absence, to show.
pub const SHEET_EXAMPLES: u32 = 8;
/// Example widths across the zoomed crop under each window (the window's top-left corner,
/// outlined in it), at [`SHEET_EXAMPLES`] / this many pixels per texel.
pub const SHEET_ZOOM_EXAMPLES: u32 = 2;
/// The widest window of the sheet, pixels (a larger example is shown at less than a texel per
/// pixel).
pub const SHEET_MAX_SIDE: u32 = 1024;
/// Pixels between the sheet's columns (black).
pub const SHEET_GAP: u32 = 6;

/// The model's f_U synthesized by each of [`SHEET_METHODS`] (columns) under one view and
/// light: on top a window of [`SHEET_EXAMPLES`] x [`SHEET_EXAMPLES`] example widths from the
/// origin at one texel per pixel, below it the window's top-left [`SHEET_ZOOM_EXAMPLES`]
/// example widths magnified (outlined in red above); `progress` once per window.
pub fn synthesis_sheet(
    model: &NeuralModel,
    view: Direction,
    light: Direction,
    progress: &mut dyn FnMut(),
) -> Result<Image> {
    let side = (SHEET_EXAMPLES * model.plane_u().width()).min(SHEET_MAX_SIDE);
    let zoom_side = side * SHEET_ZOOM_EXAMPLES / SHEET_EXAMPLES;
    let mut columns = Vec::new();
    for &method in &SHEET_METHODS {
        let synth = Synthesizer::new(model.plane_u().clone(), SynthOptions::new(method))?;
        let whole = Window::new(PlanePoint::ORIGIN, SHEET_EXAMPLES as f32, side, side)?;
        let mut top = render_window(model, &synth, &whole, view, light)?;
        progress();
        let zoom = Window::new(PlanePoint::ORIGIN, SHEET_ZOOM_EXAMPLES as f32, side, side)?;
        let bottom = render_window(model, &synth, &zoom, view, light)?;
        progress();
        // The zoomed region's outline, far brighter than the image (it clips to red).
        let red = Vec3::new(1.0, 0.0, 0.0) * 10.0 * top.pixels().iter().map(|p| p.max_element()).fold(1e-3, f32::max);
        for i in 0..zoom_side {
            for (x, y) in [(i, 0), (i, zoom_side - 1), (0, i), (zoom_side - 1, i)] {
                top.set(x, y, red);
            }
        }
        columns.push(top.vconcat(&bottom)?);
    }
    let gap = Image::new(SHEET_GAP, 2 * side)?;
    let mut it = columns.into_iter();
    let first = it.next().ok_or_else(|| crate::Error::InvalidArgument("no synthesis method".into()))?;
    it.try_fold(first, |sheet, column| sheet.hconcat(&gap)?.hconcat(&column))
}

/// Size of each of the large renders, pixels.
pub const LARGE_RENDER_SIZE: (u32, u32) = (960, 540);
/// Side of the large plane (scene units) and the example widths across it: the plane recedes
/// to the horizon with [`LARGE_PLANE_UV_SCALE`] / 40 example widths per unit.
pub const LARGE_PLANE_SIZE: f32 = 40.0;
/// Example widths across the large plane.
pub const LARGE_PLANE_UV_SCALE: f32 = 240.0;

/// The large renders on the CPU ray-cast reference (histogram-preserving blending of f_U):
/// a plane of [`LARGE_PLANE_SIZE`] units receding to the horizon at 6 example widths per unit
/// under a low light (repetition or its absence over hundreds of example widths, the
/// prefiltered synthesis far away), then the draped cloth under a grazing light (parallax and
/// shadows), each [`LARGE_RENDER_SIZE`], stacked. Returns the HDR image.
pub fn large_renders(model: &NeuralModel) -> Result<Image> {
    use crate::render::{Camera, Light, Mesh, RenderSettings, reference};
    let synth = Synthesizer::new(model.plane_u().clone(), SynthOptions::new(SynthMethod::Histogram))?;
    let (width, height) = LARGE_RENDER_SIZE;
    let plane = RenderSettings {
        width,
        height,
        camera: Camera::orbit(Vec3::new(0.0, 0.0, 0.0), 2.2, 25.0, 14.0, 55.0),
        light: Light::from_angles_deg(-70.0, 25.0, Vec3::ONE),
        uv_scale: LARGE_PLANE_UV_SCALE,
        exposure: 1.0,
    };
    let top = reference::render_plane(model, &synth, &plane, LARGE_PLANE_SIZE)?;
    let cloth = RenderSettings {
        camera: Camera::orbit(Vec3::new(0.0, 0.0, 0.0), 2.4, 30.0, 38.0, 45.0),
        light: Light::from_angles_deg(-60.0, 32.0, Vec3::ONE),
        uv_scale: 6.0,
        ..plane
    };
    let bottom = reference::render_mesh(model, &synth, &Mesh::cloth(2.0, 160), &cloth)?;
    top.vconcat(&bottom)
}

/// The dome directions nearest to (theta, phi) in degrees, for a step's view and light./// The dome directions nearest to (theta, phi) in degrees, for a step's view and light.
pub fn nearest(set: &DirectionSet, theta_deg: f32, phi_deg: f32) -> Result<Direction> {
    Ok(set.directions()[set.nearest(Direction::from_spherical_deg(theta_deg, phi_deg)?)])
}

/// Largest |a - b| over channels of two equally long RGB lists (the GPU check's figure).
pub fn max_abs_diff(a: &[Vec3], b: &[Vec3]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (*x - *y).abs().max_element()).fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_names_carry_every_parameter() {
        let a = DemoConfig::default();
        let b = DemoConfig { size: 16, ..a.clone() };
        let c = DemoConfig { steps: 50, ..a.clone() };
        let d = DemoConfig { material: Material::Stone, ..a.clone() };
        let names = [&a, &b, &c, &d].map(|x| x.cache_file_name());
        for i in 0..4 {
            for j in i + 1..4 {
                assert_ne!(names[i], names[j]);
            }
        }
        assert_eq!(a.data().to_string(), "procedural:leather:64:ubo81:1");
        assert!(DemoConfig { size: 0, ..a }.validate().is_err());
    }

    #[test]
    fn sheets_have_their_documented_layout() {
        let d = DirectionSet::ubo2003();
        let src = ProceduralBtf::new(Material::Stone, 8, d.clone(), d, 2).unwrap();
        let mut n = 0;
        let s = material_sheets(&src, &mut || n += 1).unwrap();
        assert_eq!((s.slices.width(), s.slices.height()), (8 * 5, 8 * 3));
        assert_eq!(n, 15);
        // Heights over the relief: within [0, 1] (the generator's relief bounds its heightfield).
        let (lo, hi) = s
            .height
            .pixels()
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), p| (a.min(p.min_element()), b.max(p.max_element())));
        assert!(lo >= 0.0 && hi <= 1.0 + 1e-6 && hi > lo, "heights span {lo}..{hi}");
    }
}
