//! The shaded scene: btf-gpu's renderer on egui's wgpu device, drawn through an egui_wgpu
//! paint callback.
//!
//! The renderer lives in egui_wgpu's callback resources ([`SceneResources`]). Each frame the
//! window adds a [`SceneCallback`] carrying that frame's [`RenderSettings`]; its `prepare`
//! encodes the renderer's passes into egui's own command encoder, so the scene is rendered in
//! the same submission as the UI that shows it. The renderer's LDR target (Rgba8Unorm holding
//! sRGB-encoded values, exactly egui's texture convention) is registered with egui as a native
//! texture and drawn as an image: egui's textured quad is the blit, so the viewer owns no
//! shader. When the target is re-created (the window was resized), the new one is registered on
//! the next frame; that frame shows the previous target stretched.
//!
//! Rejected: a viewer-side blit pipeline in `paint` (a WGSL file in the viewer, against the
//! rule that shaders live in btf-gpu, for no visible difference), and rendering in `ui()` with a
//! separate submission (a second encoder per frame and no ordering with egui's own passes).

use anyhow::{Context, Result};
use btf_core::model::neural::NeuralModel;
use btf_core::render::{Mesh, RenderSettings};
use btf_core::synth::Synthesizer;
use btf_gpu::Gpu;
use btf_gpu::renderer::{Frame, Renderer};

/// What the callback resources hold.
struct SceneResources {
    gpu: Gpu,
    renderer: Option<Renderer>,
    /// The error of the last `prepare`, if it failed (shown by the window).
    error: Option<String>,
    /// Frames encoded.
    frames: u64,
}

/// The paint callback of one frame.
struct SceneCallback {
    settings: RenderSettings,
}

impl egui_wgpu::CallbackTrait for SceneCallback {
    fn prepare(
        &self,
        _device: &wgpu::Device,
        _queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(r) = resources.get_mut::<SceneResources>()
            && let Some(renderer) = r.renderer.as_mut()
        {
            match renderer.encode(encoder, &self.settings) {
                Ok(()) => {
                    r.error = None;
                    r.frames += 1;
                }
                Err(e) => r.error = Some(format!("rendering the scene: {e}")),
            }
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        _pass: &mut wgpu::RenderPass<'static>,
        _resources: &egui_wgpu::CallbackResources,
    ) {
        // The frame is drawn by egui as a native texture (see the module docs).
    }
}

/// The scene's GPU side, owned by the window.
pub(crate) struct SceneGpu {
    render_state: egui_wgpu::RenderState,
    /// "adapter (backend, type)".
    pub(crate) adapter: String,
    /// True for a CPU adapter (timings are then not GPU figures).
    pub(crate) software: bool,
    texture: Option<(egui::TextureId, wgpu::TextureView)>,
}

impl SceneGpu {
    /// Wraps egui's device in a btf-gpu context and puts it in the callback resources.
    pub(crate) fn new(render_state: egui_wgpu::RenderState) -> SceneGpu {
        let gpu =
            Gpu::from_wgpu(render_state.adapter.get_info(), render_state.device.clone(), render_state.queue.clone());
        let adapter = gpu.describe();
        let software = gpu.is_software();
        render_state.renderer.write().callback_resources.insert(SceneResources {
            gpu,
            renderer: None,
            error: None,
            frames: 0,
        });
        SceneGpu { render_state, adapter, software, texture: None }
    }

    fn with<T>(&self, f: impl FnOnce(&mut SceneResources) -> T) -> T {
        let mut egui_renderer = self.render_state.renderer.write();
        let r = egui_renderer
            .callback_resources
            .get_mut::<SceneResources>()
            .expect("invariant: SceneGpu::new inserted the resources");
        f(r)
    }

    /// Builds the renderer of `model` (replacing any previous one).
    pub(crate) fn set_model(&mut self, model: &NeuralModel) -> Result<()> {
        self.with(|r| {
            r.renderer = None;
            r.renderer = Some(Renderer::new(&r.gpu, model)?);
            anyhow::Ok(())
        })
        .context("preparing the model on the GPU")
    }

    fn renderer<T>(&self, f: impl FnOnce(&mut Renderer) -> Result<T>) -> Result<T> {
        self.with(|r| match r.renderer.as_mut() {
            Some(renderer) => f(renderer),
            None => anyhow::bail!("no model on the GPU"),
        })
    }

    /// The synthesis method of the positional plane (None: the tiled plane) and the
    /// evaluator's options (plane precision, MLP arithmetic).
    pub(crate) fn set_source(&mut self, synth: Option<&Synthesizer>, options: btf_gpu::EvalOptions) -> Result<()> {
        self.renderer(|r| Ok(r.set_source(synth, options)?))
    }

    /// The renderer's path.
    pub(crate) fn set_path(&mut self, path: btf_gpu::RenderPath) -> Result<()> {
        self.renderer(|r| {
            r.set_path(path);
            Ok(())
        })
    }

    /// The mesh.
    pub(crate) fn set_mesh(&mut self, mesh: &Mesh) -> Result<()> {
        self.renderer(|r| Ok(r.set_mesh(mesh)?))
    }

    /// Renders `settings` now and reads the frame back (HDR and tonemapped), for saving.
    pub(crate) fn render_now(&mut self, settings: &RenderSettings) -> Result<Frame> {
        self.renderer(|r| Ok(r.render(settings)?))
    }

    /// The last `prepare`'s error, the frames encoded so far and the last GPU frame time.
    pub(crate) fn status(&self) -> (Option<String>, u64, Option<f64>) {
        self.with(|r| (r.error.clone(), r.frames, r.renderer.as_ref().and_then(Renderer::last_gpu_seconds)))
    }

    /// The egui texture showing the renderer's current target, registering it when it changed
    /// (None before the first frame was encoded).
    pub(crate) fn texture(&mut self) -> Option<egui::TextureId> {
        let view = self.with(|r| r.renderer.as_ref().and_then(|x| x.ldr_view().cloned()))?;
        let device = &self.render_state.device;
        let mut egui_renderer = self.render_state.renderer.write();
        match &mut self.texture {
            Some((id, shown)) if *shown == view => Some(*id),
            Some((id, shown)) => {
                egui_renderer.update_egui_texture_from_wgpu_texture(device, &view, wgpu::FilterMode::Linear, *id);
                *shown = view;
                Some(*id)
            }
            None => {
                let id = egui_renderer.register_native_texture(device, &view, wgpu::FilterMode::Linear);
                self.texture = Some((id, view));
                Some(id)
            }
        }
    }

    /// The paint callback that renders `settings` into the renderer's target this frame.
    pub(crate) fn callback(&self, rect: egui::Rect, settings: RenderSettings) -> egui::epaint::PaintCallback {
        egui_wgpu::Callback::new_paint_callback(rect, SceneCallback { settings })
    }
}
