//! The viewer's window: panels that edit a [`ViewState`], the scene drawn by btf-gpu through
//! [`SceneGpu`], the CPU views (f_U principal components, model vs reference) from
//! `btf_core::visualize`, and the `--script` runner. The same [`ViewerApp::ui`] runs in the
//! eframe window and in the offscreen runner ([`super::offscreen`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result};
use btf_core::image::{Image, Tonemap, srgb_to_linear};
use btf_core::position::PlanePoint;
use btf_core::render::{Camera, Light, Mesh, RenderSettings};
use btf_core::synth::decorrelate::Decorrelation;
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer, Window};
use btf_core::visualize;
use egui::{Color32, Rect, Sense, Vec2};
use glam::Vec3;

use super::model::{DemoJob, DemoSpec, Loaded, Reference, TrainProgress};
use super::scene::SceneGpu;
use super::script::{Command, Script};
use super::state::{self, SceneKind, ViewMode, ViewState};

/// Width of the controls panel, points.
const PANEL_WIDTH: f32 = 300.0;
/// Height of the status panel, points.
const STATUS_HEIGHT: f32 = 72.0;
/// Side of the synthesized window of the features view, pixels.
const FEATURES_SIDE: u32 = 384;
/// Side of the hemisphere widget, points.
const HEMISPHERE_SIDE: f32 = 140.0;
/// Zoom per point of scrolling.
const ZOOM_PER_SCROLL_POINT: f32 = 0.002;
/// Largest side of the rendered frame, pixels (bounds GPU memory on huge windows).
const MAX_FRAME_SIDE: u32 = 4096;
/// Frames a script waits for the scene's first image before it goes on regardless (the error
/// that prevented it is then what the script sees).
const SCENE_WAIT_FRAMES: u32 = 600;
/// Repaint period while something runs in the background (training), seconds.
const BACKGROUND_REPAINT_S: f64 = 0.1;
/// Side of the built-in plane and cloth and diameter of the sphere, scene units.
const MESH_SIZE: f32 = 2.0;

/// How the window was asked to start.
pub(crate) struct ViewOptions {
    /// A model file, or None for the demo material.
    pub(crate) model: Option<PathBuf>,
    /// The demo material's parameters.
    pub(crate) demo: DemoSpec,
    /// The cache folder of the demo (None: the default).
    pub(crate) cache_dir: Option<PathBuf>,
    /// A script to run.
    pub(crate) script: Option<Script>,
    /// Where the screenshot buttons write.
    pub(crate) out_dir: PathBuf,
    /// Where a failing script reports (the process then exits with an error).
    pub(crate) outcome: Arc<Mutex<Option<String>>>,
}

enum ModelSlot {
    Training { job: DemoJob, path: PathBuf },
    Ready(Box<Loaded>),
    Failed(String),
}

/// What the GPU renderer currently has.
#[derive(Default)]
struct Applied {
    model: Option<u64>,
    method: Option<SynthMethod>,
    scene: Option<SceneKind>,
    /// The method the scene actually shows (None: none set yet).
    shown_method: Option<SynthMethod>,
}

/// A CPU image shown as an egui texture, with what it was computed from.
struct Shown<K> {
    key: K,
    result: Result<Vec<(String, egui::TextureHandle)>, String>,
    caption: String,
}

/// A screenshot on its way (the window fills it when the frame is read back).
type ShotSlot = Arc<Mutex<Option<Result<PathBuf, String>>>>;

struct ScriptRunner {
    script: Script,
    next: usize,
    wait_frames: u32,
    scene_wait: u32,
    shot: Option<(usize, ShotSlot)>,
    done: bool,
}

/// The viewer.
pub(crate) struct ViewerApp {
    state: ViewState,
    options: ViewOptions,
    model: ModelSlot,
    model_gen: u64,
    scene: SceneGpu,
    applied: Applied,
    synths: HashMap<SynthMethod, Result<Arc<Synthesizer>, String>>,
    basis: Option<(u64, Arc<Decorrelation>)>,
    /// Problems shown until they go away: model, method, scene, GPU model, rendering.
    problems: [Option<String>; 5],
    /// The last event (saved file, opened model).
    note: Option<String>,
    /// What the current CPU view says (metrics, or why it shows nothing).
    view_note: Option<String>,
    /// The settings the GPU time was last measured with, and the time.
    measured: Option<(RenderSettings, Option<f64>)>,
    features: Option<Shown<(u64, SynthMethod, u32)>>,
    compare: Option<Shown<(u64, [u32; 6])>>,
    pending_shots: Vec<ShotSlot>,
    script: Option<ScriptRunner>,
    open_path: String,
    gltf_path: String,
    saved: u32,
    last_settings: Option<RenderSettings>,
    last_texture: Option<egui::TextureId>,
}

const PROBLEM_MODEL: usize = 0;
const PROBLEM_METHOD: usize = 1;
const PROBLEM_SCENE: usize = 2;
const PROBLEM_GPU: usize = 3;
const PROBLEM_RENDER: usize = 4;

fn mesh_of(kind: &SceneKind) -> Result<Mesh> {
    Ok(match kind {
        SceneKind::Plane => Mesh::plane(MESH_SIZE),
        SceneKind::Sphere => Mesh::sphere(0.5 * MESH_SIZE, 96, 48),
        SceneKind::Cloth => Mesh::cloth(MESH_SIZE, 128),
        SceneKind::Gltf(p) => btf_core::render::load_gltf(p).with_context(|| format!("loading {}", p.display()))?,
    })
}

/// Linear RGB of a screenshot (8-bit sRGB) so it is saved through btf-core's PNG writer
/// (`linear_to_srgb(srgb_to_linear(x))` returns every 8-bit value exactly).
fn color_image_to_linear(img: &egui::ColorImage) -> Result<Image> {
    let px = img
        .pixels
        .iter()
        .map(|c| {
            let [r, g, b, _] = c.to_srgba_unmultiplied();
            Vec3::new(
                srgb_to_linear(r as f32 / 255.0),
                srgb_to_linear(g as f32 / 255.0),
                srgb_to_linear(b as f32 / 255.0),
            )
        })
        .collect();
    Ok(Image::from_pixels(img.size[0] as u32, img.size[1] as u32, px)?)
}

/// An error and its causes, each once (btf-core's messages already name their cause, so
/// anyhow's `{:#}` would repeat it).
fn chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if !out.contains(&c) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&c);
        }
    }
    out
}

/// The demo's model, named as such.
fn demo_named(mut l: Loaded) -> Loaded {
    l.name = format!("demo {} ({})", super::model::DEMO_MATERIAL, l.name);
    l
}

fn texture(ctx: &egui::Context, name: &str, img: &Image) -> egui::TextureHandle {
    let rgba = visualize::to_rgba8(img, Tonemap::default());
    let color = egui::ColorImage::from_rgba_unmultiplied([img.width() as usize, img.height() as usize], &rgba);
    ctx.load_texture(name, color, egui::TextureOptions::NEAREST)
}

fn exposed(img: &Image, exposure: f32) -> Image {
    let mut out = img.clone();
    out.pixels_mut().iter_mut().for_each(|p| *p *= exposure);
    out
}

impl ViewerApp {
    /// A viewer on egui's wgpu device.
    pub(crate) fn new(render_state: egui_wgpu::RenderState, options: ViewOptions) -> ViewerApp {
        let script = options.script.clone().map(|script| ScriptRunner {
            script,
            next: 0,
            wait_frames: 0,
            scene_wait: 0,
            shot: None,
            done: false,
        });
        let mut app = ViewerApp {
            state: ViewState::default(),
            model: ModelSlot::Failed("no model yet".into()),
            model_gen: 0,
            scene: SceneGpu::new(render_state),
            applied: Applied::default(),
            synths: HashMap::new(),
            basis: None,
            problems: Default::default(),
            note: None,
            view_note: None,
            measured: None,
            features: None,
            compare: None,
            pending_shots: Vec::new(),
            script,
            open_path: String::new(),
            gltf_path: String::new(),
            saved: 0,
            last_settings: None,
            last_texture: None,
            options,
        };
        match app.options.model.clone() {
            Some(p) => app.open_model(&p),
            None => app.open_demo(),
        }
        app
    }

    /// Opens a model file; on error the current model (if any) stays and the error is shown.
    fn open_model(&mut self, path: &Path) {
        self.open_path = path.display().to_string();
        match Loaded::open(path) {
            Ok(l) => self.set_model(Ok(l)),
            Err(e) if matches!(self.model, ModelSlot::Ready(_)) => {
                self.problems[PROBLEM_MODEL] = Some(format!("could not open the model: {}", chain(&e)));
            }
            Err(e) => self.set_model(Err(format!("could not open the model: {}", chain(&e)))),
        }
    }

    fn set_model(&mut self, loaded: Result<Loaded, String>) {
        self.model_gen += 1;
        self.synths.clear();
        self.features = None;
        self.compare = None;
        self.applied = Applied::default();
        match loaded {
            Ok(l) => {
                self.note = Some(format!("opened {}", l.name));
                self.problems[PROBLEM_MODEL] = None;
                self.model = ModelSlot::Ready(Box::new(l));
            }
            Err(e) => {
                self.problems[PROBLEM_MODEL] = Some(e.clone());
                self.model = ModelSlot::Failed(e);
            }
        }
    }

    /// Opens the cached demo model, or starts training it.
    fn open_demo(&mut self) {
        let path = match super::model::cache_dir(self.options.cache_dir.as_deref()) {
            Ok(d) => d.join(self.options.demo.file_name()),
            Err(e) => return self.set_model(Err(chain(&e))),
        };
        if path.exists() {
            match Loaded::open(&path) {
                Ok(l) => return self.set_model(Ok(demo_named(l))),
                Err(e) => eprintln!(
                    "btf view: the cached demo {} is unreadable ({}); training it again",
                    path.display(),
                    chain(&e)
                ),
            }
        }
        self.model_gen += 1;
        self.applied = Applied::default();
        self.model = ModelSlot::Training { job: DemoJob::start(self.options.demo.clone(), path.clone()), path };
    }

    fn poll_model(&mut self) {
        if let ModelSlot::Training { job, .. } = &mut self.model
            && let Some(result) = job.poll()
        {
            let loaded = result.and_then(|p| Loaded::open(&p)).map(demo_named);
            self.set_model(loaded.map_err(|e| format!("training the demo material: {}", chain(&e))));
        }
    }

    fn loaded(&mut self) -> Option<&mut Loaded> {
        match &mut self.model {
            ModelSlot::Ready(l) => Some(l),
            _ => None,
        }
    }

    /// The synthesizer of `method` on the current model's f_U (built on first use).
    fn synth(&mut self, method: SynthMethod) -> Result<Arc<Synthesizer>, String> {
        let plane = match &self.model {
            ModelSlot::Ready(l) => l.model.plane_u.clone(),
            _ => return Err("no model".into()),
        };
        self.synths
            .entry(method)
            .or_insert_with(|| {
                Synthesizer::new(plane, SynthOptions::new(method))
                    .map(Arc::new)
                    .map_err(|e| format!("preparing {method}: {e}"))
            })
            .clone()
    }

    /// Brings the GPU renderer in line with the state (model, method, mesh).
    fn sync_gpu(&mut self) {
        let gen_ = self.model_gen;
        let method = self.state.method;
        let scene_kind = self.state.scene.clone();
        let model = match &self.model {
            ModelSlot::Ready(l) => l.model.clone(),
            _ => return,
        };
        let scene = &mut self.scene;
        if self.applied.model != Some(gen_) {
            self.applied = Applied { model: Some(gen_), ..Applied::default() };
            self.problems[PROBLEM_GPU] = scene.set_model(&model).err().map(|e| chain(&e));
        }
        // Without the model on the GPU there is nothing to set a method or mesh on; the
        // window shows why.
        if self.problems[PROBLEM_GPU].is_some() {
            return;
        }
        if self.applied.method != Some(method) {
            self.applied.method = Some(method);
            let synth = self.synth(method);
            let scene = &mut self.scene;
            let result = synth.and_then(|s| scene.set_synthesis(Some(&s)).map_err(|e| chain(&e)));
            self.problems[PROBLEM_METHOD] = match result {
                Ok(()) => {
                    self.applied.shown_method = Some(method);
                    None
                }
                Err(e) => Some(format!(
                    "{method} cannot be shown on the GPU ({e}); the scene still shows {}. \
                     The f_U view computes every method on the CPU.",
                    self.applied.shown_method.map_or("nothing".to_string(), |m| m.to_string())
                )),
            };
        }
        if self.applied.scene.as_ref() != Some(&scene_kind) {
            self.applied.scene = Some(scene_kind.clone());
            let scene = &mut self.scene;
            match mesh_of(&scene_kind).and_then(|m| scene.set_mesh(&m).map(|()| m.triangle_count())) {
                Ok(triangles) => {
                    self.problems[PROBLEM_SCENE] = None;
                    if let SceneKind::Gltf(_) = scene_kind {
                        self.note = Some(format!("scene: {} ({triangles} triangles)", scene_kind.name()));
                    }
                }
                Err(e) => self.problems[PROBLEM_SCENE] = Some(format!("scene {}: {}", scene_kind.name(), chain(&e))),
            }
        }
    }

    /// Every message the window shows now, one a line (what `expect-message` reads).
    fn messages(&self) -> String {
        let mut lines: Vec<String> = self.problems.iter().flatten().cloned().collect();
        lines.extend(self.view_note.iter().cloned());
        lines.extend(self.note.iter().cloned());
        lines.join("\n")
    }

    fn settings(&self, width: u32, height: u32) -> RenderSettings {
        let c = &self.state.camera;
        let l = &self.state.light;
        RenderSettings {
            width,
            height,
            camera: Camera::orbit(Vec3::ZERO, c.distance, c.azimuth_deg, c.elevation_deg, c.fov_y_deg),
            light: Light::from_angles_deg(l.azimuth_deg, l.elevation_deg, Vec3::splat(l.irradiance)),
            uv_scale: self.state.uv_scale,
            exposure: self.state.exposure,
        }
    }

    fn next_output(&mut self, stem: &str, ext: &str) -> PathBuf {
        self.saved += 1;
        self.options.out_dir.join(format!("{stem}-{:03}.{ext}", self.saved))
    }

    /// Asks for a screenshot of this frame into `path`.
    fn request_screenshot(&mut self, ctx: &egui::Context, path: PathBuf) -> ShotSlot {
        let slot: ShotSlot = Arc::new(Mutex::new(None));
        let out = slot.clone();
        ctx.send_viewport_cmd(egui::ViewportCommand::Screenshot(egui::ScreenshotCallback::new(move |img| {
            let r = (|| -> Result<PathBuf> {
                if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
                }
                color_image_to_linear(&img)?.save_png(&path, Tonemap::default())?;
                Ok(path)
            })();
            if let Ok(mut o) = out.lock() {
                *o = Some(r.map_err(|e| chain(&e)));
            }
        })));
        ctx.request_repaint();
        slot
    }

    /// Renders the current settings now and saves the scene's frame (EXR: HDR; PNG: tonemapped).
    fn save_frame(&mut self, path: &Path) -> Result<PathBuf> {
        // The size of the frame on screen, everything else as the state is now.
        if let Some(e) = &self.problems[PROBLEM_GPU] {
            anyhow::bail!("{e}");
        }
        let shown = self.last_settings.context("no frame has been drawn yet")?;
        let settings = self.settings(shown.width, shown.height);
        let scene = &mut self.scene;
        let frame = scene.render_now(&settings)?;
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        let is_exr = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("exr"));
        if is_exr {
            frame.hdr.save_exr(path)?;
        } else {
            // The GPU's tonemap, as shown (RGBA bytes).
            let color =
                egui::ColorImage::from_rgba_unmultiplied([frame.width as usize, frame.height as usize], &frame.srgb8);
            color_image_to_linear(&color)?.save_png(path, Tonemap::default())?;
        }
        Ok(path.to_path_buf())
    }

    fn poll_screenshots(&mut self) {
        let mut keep = Vec::new();
        for slot in std::mem::take(&mut self.pending_shots) {
            let done = slot.lock().ok().and_then(|mut s| s.take());
            match done {
                Some(Ok(p)) => self.note = Some(format!("saved {}", p.display())),
                Some(Err(e)) => self.note = Some(format!("screenshot failed: {e}")),
                None => keep.push(slot),
            }
        }
        self.pending_shots = keep;
    }

    /// One step of the script: runs commands until one has to wait for frames.
    fn run_script(&mut self, ctx: &egui::Context, scene_shown: bool) {
        let Some(mut runner) = self.script.take() else { return };
        if !runner.done {
            ctx.request_repaint();
            if let Err(e) = self.script_step(ctx, &mut runner, scene_shown) {
                eprintln!("btf view: script failed: {e}");
                if let Ok(mut o) = self.options.outcome.lock() {
                    *o = Some(e);
                }
                runner.done = true;
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
        }
        self.script = Some(runner);
    }

    fn script_step(&mut self, ctx: &egui::Context, r: &mut ScriptRunner, scene_shown: bool) -> Result<(), String> {
        if matches!(self.model, ModelSlot::Training { .. }) {
            return Ok(());
        }
        if let Some((line, slot)) = &r.shot {
            match slot.lock().ok().and_then(|mut s| s.take()) {
                None => return Ok(()),
                Some(Ok(p)) => println!("{}", p.display()),
                Some(Err(e)) => return Err(format!("line {line}: screenshot: {e}")),
            }
            r.shot = None;
        }
        if r.wait_frames > 0 {
            r.wait_frames -= 1;
            return Ok(());
        }
        // The first command waits for the scene's first image (or for its error).
        let scene_failed = self.problems.iter().any(Option::is_some);
        if r.next == 0 && !scene_shown && !scene_failed && r.scene_wait < SCENE_WAIT_FRAMES {
            r.scene_wait += 1;
            return Ok(());
        }
        while let Some((line, cmd)) = r.script.commands.get(r.next).cloned() {
            r.next += 1;
            let at = |e: String| format!("line {line}: {e}");
            match cmd {
                Command::Method(m) => self.state.method = m,
                Command::UvScale(s) => self.state.set_uv_scale(s).map_err(at)?,
                Command::Light(az, el) => self.state.set_light(az, el).map_err(at)?,
                Command::Camera(az, el, d) => self.state.set_camera(az, el, d).map_err(at)?,
                Command::Scene(s) => self.state.scene = s,
                Command::Mode(m) => self.state.mode = m,
                Command::Exposure(e) => self.state.exposure = e,
                Command::Open(p) => self.open_model(&p),
                Command::Drop(p) => self.open_dropped(p),
                Command::WaitFrames(n) => {
                    r.wait_frames = n;
                    return Ok(());
                }
                Command::Screenshot(p) => {
                    // Apply what the commands before it changed, then capture this frame.
                    r.shot = Some((line, self.request_screenshot(ctx, p)));
                    return Ok(());
                }
                Command::SaveFrame(p) => {
                    self.sync_gpu();
                    let saved =
                        self.save_frame(&p).map_err(|e| at(format!("save-frame {}: {}", p.display(), chain(&e))))?;
                    println!("{}", saved.display());
                }
                Command::ExpectMessage(text) => {
                    let shown = self.messages();
                    if !shown.to_lowercase().contains(&text.to_lowercase()) {
                        return Err(at(format!("expected a message containing '{text}', the window shows:\n{shown}")));
                    }
                }
                Command::Quit => {
                    r.done = true;
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                    return Ok(());
                }
            }
        }
        r.done = true;
        Ok(())
    }

    fn handle_dropped_files(&mut self, ctx: &egui::Context) {
        let dropped: Vec<PathBuf> = ctx.input(|i| i.raw.dropped_files.iter().map(|f| f.path().to_path_buf()).collect());
        for p in dropped {
            self.open_dropped(p);
        }
    }

    /// A file dropped on the window: a mesh becomes the scene, anything else is opened as a model.
    fn open_dropped(&mut self, p: PathBuf) {
        if state::is_gltf(&p) {
            self.gltf_path = p.display().to_string();
            self.state.scene = SceneKind::Gltf(p);
        } else {
            self.open_model(&p);
        }
    }

    /// True once a script has run its last command (or failed); false without a script.
    pub(crate) fn script_finished(&self) -> bool {
        self.script.as_ref().is_some_and(|r| r.done && r.shot.is_none())
    }

    /// The whole window, one frame.
    pub(crate) fn ui(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        self.poll_model();
        self.poll_screenshots();
        self.handle_dropped_files(&ctx);
        let scene_shown = self.last_texture.is_some();
        self.run_script(&ctx, scene_shown);
        if matches!(self.model, ModelSlot::Training { .. }) {
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(BACKGROUND_REPAINT_S));
        }

        egui::Panel::left("controls").resizable(false).exact_size(PANEL_WIDTH).show(ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| self.controls(ui));
        });
        self.sync_gpu();
        // A fixed height, so that messages never resize the scene.
        egui::Panel::bottom("status").resizable(false).exact_size(STATUS_HEIGHT).show(ui, |ui| {
            egui::ScrollArea::vertical().stick_to_bottom(false).show(ui, |ui| self.status_bar(ui));
        });
        self.view_note = None;
        egui::CentralPanel::default().show(ui, |ui| match self.state.mode {
            ViewMode::Shaded => self.scene_view(ui),
            ViewMode::Features => self.features_view(ui),
            ViewMode::Compare => self.compare_view(ui),
        });
    }

    fn controls(&mut self, ui: &mut egui::Ui) {
        ui.heading("Model");
        match &self.model {
            ModelSlot::Ready(l) => {
                ui.label(&l.name);
                let m = &l.model;
                ui.label(format!(
                    "{}, f_U {}x{}x{}",
                    m.config.repr.name(),
                    m.plane_u.width(),
                    m.plane_u.height(),
                    m.plane_u.channels()
                ));
            }
            ModelSlot::Training { job, path } => {
                let p: TrainProgress = job.progress.lock().map(|p| p.clone()).unwrap_or_default();
                ui.label("Training the demo material (first use; cached afterwards)");
                let frac = if p.total > 0 { p.step as f32 / p.total as f32 } else { 0.0 };
                ui.add(egui::ProgressBar::new(frac).show_percentage());
                ui.label(format!("step {}/{}, L1 {:.4}", p.step, p.total, p.loss));
                ui.small(path.display().to_string());
            }
            ModelSlot::Failed(e) => {
                ui.colored_label(Color32::LIGHT_RED, e);
            }
        }
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut self.open_path).hint_text("model .safetensors").desired_width(170.0),
            );
            if ui.button("Open").clicked() {
                let p = PathBuf::from(self.open_path.trim());
                self.open_model(&p);
            }
        });
        if ui.button("Demo material").on_hover_text("the built-in procedural leather").clicked() {
            self.open_demo();
        }
        ui.small("or drop a model (.safetensors) or a mesh (.gltf, .glb) on the window");

        ui.separator();
        ui.heading("Synthesis");
        for m in SynthMethod::ALL {
            ui.radio_value(&mut self.state.method, m, m.name()).on_hover_text(m.description());
        }
        ui.add(
            egui::Slider::new(&mut self.state.uv_scale, state::UV_SCALE_MIN..=state::UV_SCALE_MAX)
                .logarithmic(true)
                .text("UV scale"),
        )
        .on_hover_text("example widths per unit of the mesh's uv");

        ui.separator();
        ui.heading("Light");
        ui.add(egui::Slider::new(&mut self.state.light.azimuth_deg, 0.0..=360.0).text("azimuth °"));
        ui.add(
            egui::Slider::new(
                &mut self.state.light.elevation_deg,
                state::LIGHT_ELEVATION_MIN..=state::LIGHT_ELEVATION_MAX,
            )
            .text("elevation °"),
        );
        self.hemisphere(ui);
        ui.add(egui::Slider::new(&mut self.state.light.irradiance, 0.05..=20.0).logarithmic(true).text("irradiance"));

        ui.separator();
        ui.heading("Camera");
        let (e0, e1) = state::CAMERA_ELEVATION_RANGE;
        let (d0, d1) = state::CAMERA_DISTANCE_RANGE;
        ui.add(egui::Slider::new(&mut self.state.camera.azimuth_deg, 0.0..=360.0).text("azimuth °"));
        ui.add(egui::Slider::new(&mut self.state.camera.elevation_deg, e0..=e1).text("elevation °"));
        ui.add(egui::Slider::new(&mut self.state.camera.distance, d0..=d1).logarithmic(true).text("distance"));
        ui.small("drag the scene to orbit, scroll to zoom");
        ui.add(egui::Slider::new(&mut self.state.exposure, 0.1..=100.0).logarithmic(true).text("exposure"));

        ui.separator();
        ui.heading("Scene");
        ui.horizontal(|ui| {
            for s in SceneKind::BUILT_IN {
                let name = s.name();
                ui.radio_value(&mut self.state.scene, s, name);
            }
        });
        ui.horizontal(|ui| {
            ui.add(egui::TextEdit::singleline(&mut self.gltf_path).hint_text("mesh .gltf / .glb").desired_width(170.0));
            if ui.button("Load").clicked() {
                self.state.scene = SceneKind::Gltf(PathBuf::from(self.gltf_path.trim()));
            }
        });

        ui.separator();
        ui.heading("View");
        for m in ViewMode::ALL {
            ui.radio_value(&mut self.state.mode, m, m.label());
        }

        ui.separator();
        ui.horizontal(|ui| {
            if ui.button("Screenshot (PNG)").on_hover_text("the whole window").clicked() {
                let p = self.next_output("screenshot", "png");
                let slot = self.request_screenshot(ui.ctx(), p);
                self.pending_shots.push(slot);
            }
            if ui.button("Frame (EXR)").on_hover_text("the scene's HDR frame").clicked() {
                let p = self.next_output("frame", "exr");
                self.note = Some(match self.save_frame(&p) {
                    Ok(p) => format!("saved {}", p.display()),
                    Err(e) => format!("saving the frame failed: {}", chain(&e)),
                });
            }
        });
        ui.small(format!("into {}", self.options.out_dir.display()));
    }

    /// The hemisphere seen from above: click or drag to place the light.
    fn hemisphere(&mut self, ui: &mut egui::Ui) {
        let (response, painter) = ui.allocate_painter(Vec2::splat(HEMISPHERE_SIDE), Sense::click_and_drag());
        let rect = response.rect;
        let centre = rect.center();
        let radius = 0.5 * HEMISPHERE_SIDE - 4.0;
        let visuals = ui.visuals();
        painter.circle_filled(centre, radius, visuals.extreme_bg_color);
        painter.circle_stroke(centre, radius, visuals.widgets.noninteractive.fg_stroke);
        painter.circle_stroke(centre, radius * 45f32.to_radians().cos(), visuals.widgets.noninteractive.bg_stroke);
        if let Some(pos) = response.interact_pointer_pos() {
            let p = (pos - centre) / radius;
            let (az, el) = state::hemisphere_angles(glam::Vec2::new(p.x, p.y));
            self.state.light.azimuth_deg = az;
            self.state.light.elevation_deg = el;
        }
        let p = state::hemisphere_point(self.state.light.azimuth_deg, self.state.light.elevation_deg);
        painter.circle_filled(centre + Vec2::new(p.x, p.y) * radius, 5.0, Color32::YELLOW);
        response.on_hover_text(
            "the light seen from above: centre = overhead, rim = horizon, bottom = towards the camera at azimuth 0",
        );
    }

    fn status_bar(&mut self, ui: &mut egui::Ui) {
        let pixels = self.measured.map_or(0, |(m, _)| m.width as u64 * m.height as u64);
        let time = match self.measured {
            Some((_, Some(t))) if t > 0.0 => format!(
                "GPU frame {:.2} ms, {:.2} M queries/s ({pixels} pixels, one query per covered pixel)",
                t * 1e3,
                pixels as f64 / t / 1e6
            ),
            Some((_, _)) => "GPU frame time not measured: this adapter has no timestamp queries".into(),
            None => "GPU frame time: measured once the scene is drawn".into(),
        };
        let soft = if self.scene.software { " (software adapter: not GPU figures)" } else { "" };
        let line = format!("[gpu] {} · {time}{soft}", self.scene.adapter);
        ui.small(line);
        for p in self.problems.iter().flatten() {
            ui.colored_label(Color32::LIGHT_RED, p);
        }
        if let Some(n) = &self.note {
            ui.small(n);
        }
    }

    fn scene_view(&mut self, ui: &mut egui::Ui) {
        let rect = ui.available_rect_before_wrap();
        let response = ui.allocate_rect(rect, Sense::click_and_drag());
        if response.dragged() {
            let d = response.drag_delta();
            self.state.orbit_by(glam::Vec2::new(d.x, d.y));
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.state.zoom_by((-scroll * ZOOM_PER_SCROLL_POINT).exp());
            }
        }
        if !matches!(self.model, ModelSlot::Ready(_)) || self.applied.model.is_none() {
            ui.put(rect, egui::Label::new("waiting for the model…"));
            return;
        }
        let ppp = ui.ctx().pixels_per_point();
        let w = ((rect.width() * ppp).round() as u32).clamp(1, MAX_FRAME_SIDE);
        let h = ((rect.height() * ppp).round() as u32).clamp(1, MAX_FRAME_SIDE);
        let settings = self.settings(w, h);
        let scene = &mut self.scene;
        // The previous frame's error (prepare runs after this ui pass).
        self.problems[PROBLEM_RENDER] = scene.status().0;
        if let Err(e) = settings.validate() {
            self.problems[PROBLEM_RENDER] = Some(format!("frame settings: {e}"));
            return;
        }
        let painter = ui.painter_at(rect);
        painter.add(scene.callback(rect, settings));
        let texture = scene.texture();
        if let Some(id) = texture {
            painter.image(id, rect, Rect::from_min_max(egui::pos2(0.0, 0.0), egui::pos2(1.0, 1.0)), Color32::WHITE);
        }
        // Draw again until the frame on screen is the one of these settings.
        if self.last_settings != Some(settings) || texture != self.last_texture {
            ui.ctx().request_repaint();
        }
        // Once a frame has settled on screen, time one render of it on the device.
        let settled = self.last_settings == Some(settings) && texture.is_some() && texture == self.last_texture;
        if settled && self.measured.is_none_or(|(m, _)| m != settings) {
            match scene.render_now(&settings) {
                Ok(frame) => self.measured = Some((settings, frame.gpu_seconds)),
                Err(e) => self.problems[PROBLEM_RENDER] = Some(format!("timing a frame: {}", chain(&e))),
            }
        }
        self.last_settings = Some(settings);
        self.last_texture = texture;
    }

    fn show_images(ui: &mut egui::Ui, images: &[(String, egui::TextureHandle)], caption: &str) {
        let avail = ui.available_size();
        let n = images.len().max(1) as f32;
        let side = ((avail.x - 8.0 * n) / n).min(avail.y - 80.0).max(16.0);
        ui.horizontal(|ui| {
            for (label, tex) in images {
                ui.vertical(|ui| {
                    ui.label(label);
                    ui.add(egui::Image::new((tex.id(), Vec2::splat(side))));
                });
            }
        });
        ui.label(caption);
    }

    fn features_view(&mut self, ui: &mut egui::Ui) {
        let key = (self.model_gen, self.state.method, self.state.uv_scale.to_bits());
        if self.features.as_ref().is_none_or(|f| f.key != key) {
            let ctx = ui.ctx().clone();
            let result = self.compute_features(&ctx);
            let caption = format!(
                "[cpu] f_U's first three principal components as RGB (each normalised by the example's range): \
                 left the learned example, right {} at UV scale {:.2} over a {FEATURES_SIDE}-pixel window.",
                self.state.method, self.state.uv_scale
            );
            self.features = Some(Shown { key, result, caption });
        }
        if let Some(f) = &self.features {
            match &f.result {
                Ok(images) => Self::show_images(ui, images, &f.caption),
                Err(e) => {
                    ui.colored_label(Color32::LIGHT_RED, e);
                    self.view_note = Some(e.clone());
                }
            }
        }
    }

    fn compute_features(&mut self, ctx: &egui::Context) -> Result<Vec<(String, egui::TextureHandle)>, String> {
        let gen_ = self.model_gen;
        let method = self.state.method;
        let synth = self.synth(method)?;
        let basis = match &self.basis {
            Some((g, b)) if *g == gen_ => b.clone(),
            _ => {
                let b = Arc::new(Decorrelation::new(synth.example()));
                self.basis = Some((gen_, b.clone()));
                b
            }
        };
        let window = Window::new(PlanePoint::ORIGIN, self.state.uv_scale, FEATURES_SIDE, FEATURES_SIDE)
            .map_err(|e| e.to_string())?;
        let plane = synth.render(&window).map_err(|e| e.to_string())?;
        let example = visualize::pca_rgb(&basis, synth.example()).map_err(|e| e.to_string())?;
        let synthesized = visualize::pca_rgb(&basis, &plane).map_err(|e| e.to_string())?;
        Ok(vec![
            ("example f_U".to_string(), texture(ctx, "features-example", &example)),
            (format!("{method}, UV scale {:.2}", self.state.uv_scale), texture(ctx, "features-synth", &synthesized)),
        ])
    }

    fn compare_view(&mut self, ui: &mut egui::Ui) {
        if !self.state.at_compare_scale() {
            let text = format!(
                "The comparison with the measured reference is made at UV scale {} (one example across); \
                 the UV scale is {:.2}.",
                state::COMPARE_UV_SCALE,
                self.state.uv_scale
            );
            ui.label(&text);
            self.view_note = Some(text);
            if ui.button("Set UV scale 1").clicked() {
                self.state.uv_scale = state::COMPARE_UV_SCALE;
            }
            return;
        }
        let (view, light) = match (self.state.view_local(), self.state.light_local()) {
            (Ok(v), Ok(l)) => (v, l),
            (Err(e), _) | (_, Err(e)) => {
                ui.colored_label(Color32::LIGHT_RED, &e);
                self.view_note = Some(e);
                return;
            }
        };
        let exposure = self.state.exposure;
        let key = (
            self.model_gen,
            [view.vec().x, view.vec().y, light.vec().x, light.vec().y, exposure, 0.0].map(f32::to_bits),
        );
        if self.compare.as_ref().is_none_or(|c| c.key != key) {
            let ctx = ui.ctx().clone();
            let (result, caption) = match self.compute_compare(&ctx, view, light, exposure) {
                Ok(x) => x,
                Err(e) => (Err(e), String::new()),
            };
            self.compare = Some(Shown { key, result, caption });
        }
        if let Some(c) = &self.compare {
            match &c.result {
                Ok(images) => {
                    Self::show_images(ui, images, &c.caption);
                    self.view_note = Some(c.caption.clone());
                }
                Err(e) => {
                    ui.colored_label(Color32::LIGHT_RED, e);
                    self.view_note = Some(e.clone());
                }
            }
        }
    }

    #[allow(clippy::type_complexity, reason = "a result and its caption, used once")]
    fn compute_compare(
        &mut self,
        ctx: &egui::Context,
        view: btf_core::Direction,
        light: btf_core::Direction,
        exposure: f32,
    ) -> Result<(Result<Vec<(String, egui::TextureHandle)>, String>, String), String> {
        let loaded = self.loaded().ok_or("no model")?;
        let model = loaded.model.clone();
        let src = match loaded.reference() {
            Reference::Available(src) => src,
            Reference::Missing(why) => return Err(format!("No measured reference to compare with: {why}.")),
        };
        let c = visualize::compare(model.as_ref(), src.as_ref(), view, light).map_err(|e| e.to_string())?;
        let caption = format!(
            "[cpu] view θ {:.1}° φ {:.1}°, light θ {:.1}° φ {:.1}° (the camera's and the light's directions in the \
             plane's frame). PSNR {:.2} dB (peak 1), DSSIM {}. Heat map: mean |error| of R, G, B, full scale {:.4} ({}% of the reference's mean).",
            view.theta().to_degrees(),
            view.phi().to_degrees(),
            light.theta().to_degrees(),
            light.phi().to_degrees(),
            c.psnr,
            c.dssim.map_or("— (example under 11 pixels)".to_string(), |d| format!("{d:.4}")),
            c.heat_scale,
            visualize::COMPARISON_HEAT_FRACTION * 100.0
        );
        let images = vec![
            ("measured reference".to_string(), texture(ctx, "cmp-ref", &exposed(&c.reference, exposure))),
            ("model".to_string(), texture(ctx, "cmp-model", &exposed(&c.model, exposure))),
            ("error".to_string(), texture(ctx, "cmp-heat", &c.heat)),
        ];
        Ok((Ok(images), caption))
    }
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        ViewerApp::ui(self, ui);
    }
}
