//! The mesh renderer: a mesh with a (synthesized) neural BTF, on any wgpu adapter.
//!
//! # Public API (stable; the egui viewer is written against it)
//!
//! ```text
//! btf_gpu::Gpu::from_wgpu(adapter_info, device, queue) -> Gpu
//! btf_gpu::required_features(&adapter) -> wgpu::Features
//! btf_gpu::required_limits(&adapter) -> wgpu::Limits
//! Renderer::new(&gpu, &model: &NeuralModel) -> Result<Renderer, GpuError>     // starts with Mesh::plane(2.0)
//! Renderer::set_synthesis(&mut self, Option<&Synthesizer>) -> Result<(), GpuError>  // None = tiled plane
//! Renderer::set_source(&mut self, Option<&Synthesizer>, EvalOptions) -> Result<(), GpuError>  // + f16 planes
//! Renderer::set_mesh(&mut self, &btf_core::render::Mesh) -> Result<(), GpuError>
//! Renderer::set_path(&mut self, RenderPath)                  // Deferred (default) | Forward
//! btf_gpu::ForwardMaterial::new(&gpu, &model, synth, EvalOptions) // the material in a pipeline of one's own
//! Renderer::encode(&mut self, &mut wgpu::CommandEncoder, &RenderSettings) -> Result<(), GpuError>
//! Renderer::ldr_view(&self) -> Option<&wgpu::TextureView>   // Rgba8Unorm, sRGB-encoded values
//! Renderer::hdr_view(&self) -> Option<&wgpu::TextureView>   // Rgba32Float, linear radiance
//! Renderer::render(&mut self, &RenderSettings) -> Result<Frame, GpuError>   // encode + submit + read back
//! Renderer::read_gbuffer(&mut self) -> Result<Vec<GBufferTexel>, GpuError>  // the last frame's queries (tests)
//! Renderer::last_gpu_seconds(&self) -> Option<f64>
//! Frame { width, height, hdr: btf_core::image::Image, srgb8: Vec<u8> /* RGBA */, gpu_seconds: Option<f64> }
//! ```
//!
//! # Design: deferred, three passes
//!
//! 1. **G-buffer** (render pass, `shaders/gbuffer.wgsl`): the mesh rasterised with a depth
//!    buffer; the fragment shader writes per pixel the BTF query (exact plane position as bits,
//!    footprint from `dpdxFine` / `dpdyFine` of uv * uv_scale, local view and light in the
//!    tangent frame, the light's 1 / r^2) to three RGBA32 targets, 48 bytes a pixel (hence
//!    [`GBUFFER_BYTES_PER_SAMPLE`] and `crate::required_limits`). The CPU twin is
//!    `btf_core::render::gbuffer_texel`.
//! 2. **Shading** (compute, `shaders/shade.wgsl` appended to the evaluator's sources by
//!    [`shaders::shade_shader`]): `neural_eval_one` per pixel into an Rgba32Float HDR texture.
//!    The evaluator's composition is reused as it is, so every positional source (tiled plane,
//!    each synthesis method) and representation the evaluator supports is rendered with no
//!    code here; the model and synthesis buffers are the [`Evaluator`]'s own. The CPU twin is
//!    `btf_core::render::shade_batch`.
//! 3. **Tonemap** (compute, `shaders/tonemap.wgsl`): HDR -> 8-bit sRGB in an Rgba8Unorm
//!    texture (`ldr_view`, what a viewer shows), the twin of `btf_core::image::Tonemap`.
//!
//! Why deferred by default: the MLP runs once per visible pixel, never for occluded fragments,
//! and the G-buffer can be read back and evaluated on the CPU, which is how the parity tests
//! check the shading without reproducing rasterisation. What it costs: 48 bytes a pixel of
//! G-buffer (100 MB at 1920 x 1080) written once and read once, plus the 16-byte HDR target.
//! Rejected: packing the query into 32 bytes (16-bit directions) to fit WebGPU's default
//! attachment budget: every desktop adapter allows 48, and exact bits keep the CPU/GPU
//! comparison exact at the query.
//!
//! # The forward path ([`RenderPath::Forward`])
//!
//! One render pass: the mesh drawn with `shaders/forward.wgsl`, whose fragment shader computes
//! the surface's query with the G-buffer's own code (`surface_query`) and calls `btf_radiance`
//! (the whole query: synthesis, fetches, MLP) directly, then the same tonemap pass. What the
//! seed's runtime does, and how the material goes into a pipeline of one's own: compose
//! [`shaders::forward_shader`] (or call `btf_radiance` from one's own fragment shader composed
//! after it), bind the material's buffers in group 0 ([`crate::ForwardMaterial`], the bindings
//! listed in `shaders/forward.wgsl`) and one's scene in group 1
//! (`crates/btf-gpu/examples/forward_material.rs`). It gives the deferred image to the bit (`tests/tests/cross/parity_render.rs`); it
//! runs the MLP for every fragment the depth test passes at the time (overdraw) and for the
//! helper invocations of partly covered 2 x 2 quads, and needs no G-buffer memory.
//!
//! Every wgpu call runs inside error scopes (`crate::scoped`); validation errors, out of
//! memory and a lost device are [`GpuError`]s. GPU timestamps (when the adapter has them)
//! bracket the three passes; [`Renderer::render`] reads its own frame's, and a frame loop of
//! `encode` calls reads them a frame or two late without blocking
//! ([`Renderer::last_gpu_seconds`]).

use std::sync::{Arc, Mutex};

use btf_core::gpu_layout::GpuEvalParams;
use btf_core::image::Image;
use btf_core::model::neural::NeuralModel;
use btf_core::render::{
    GBufferTexel, GpuGBufferParams, GpuGBufferTexel, GpuShadeParams, GpuVertex, Mesh, RenderSettings,
};
use btf_core::synth::Synthesizer;
use glam::Vec3;

use crate::evaluator::{EvalOptions, mlp_params_binding_type};
use crate::forward::{forward_bind_group, forward_layout};
use crate::resources::{
    Timestamps, buffer_entry, check_size, compute_pipeline, create_module, entry, map_read, storage_entry,
    storage_texture_entry, texture_entry, uniform_entry,
};
use crate::shaders::{self, MlpParams, RENDER_WORKGROUP_SIDE, binding, render_binding};
use crate::{Evaluator, Gpu, GpuError, scoped};

/// Bytes per pixel of the G-buffer's colour targets (three RGBA32).
pub const GBUFFER_BYTES_PER_SAMPLE: u32 = 48;

/// The G-buffer's targets, in `@location` order.
const GBUFFER_FORMATS: [wgpu::TextureFormat; 3] =
    [wgpu::TextureFormat::Rgba32Uint, wgpu::TextureFormat::Rgba32Float, wgpu::TextureFormat::Rgba32Float];
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
const HDR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
const LDR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// How [`Renderer`] renders a frame (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RenderPath {
    /// G-buffer, then the query per pixel in a compute pass (the default).
    #[default]
    Deferred,
    /// The query in the mesh's fragment shader (`shaders/forward.wgsl`), one pass.
    Forward,
}

impl RenderPath {
    /// `"deferred"` or `"forward"`.
    pub fn name(self) -> &'static str {
        match self {
            RenderPath::Deferred => "deferred",
            RenderPath::Forward => "forward",
        }
    }
}

/// One rendered frame, read back.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Linear radiance (black where uncovered or below the horizon).
    pub hdr: Image,
    /// Tonemapped 8-bit sRGB, RGBA (alpha 255), rows top to bottom.
    pub srgb8: Vec<u8>,
    /// Seconds the three passes took by the device's timestamps; `None` without timestamp
    /// queries. On a software adapter this is CPU time of the driver, never a GPU figure.
    pub gpu_seconds: Option<f64>,
}

struct Targets {
    width: u32,
    height: u32,
    gbuffer: [wgpu::Texture; 3],
    gbuffer_views: [wgpu::TextureView; 3],
    depth_view: wgpu::TextureView,
    hdr: wgpu::Texture,
    hdr_view: wgpu::TextureView,
    ldr: wgpu::Texture,
    ldr_view: wgpu::TextureView,
    shade_bind_group: wgpu::BindGroup,
    tonemap_bind_group: wgpu::BindGroup,
}

struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
}

/// Timestamps around the three passes. The readback buffer goes through: a copy recorded by
/// `encode` (`copied`), a map requested once that encoder was submitted (`map`, set by the
/// callback), the values read and the buffer unmapped (`read_timestamps`).
struct FrameTimestamps {
    ts: Timestamps,
    copied: bool,
    map: Option<Arc<Mutex<Option<bool>>>>,
}

/// A mesh, a neural model and optionally a synthesis method on the GPU, ready to render.
pub struct Renderer {
    gpu: Gpu,
    model: NeuralModel,
    evaluator: Evaluator,
    /// The evaluator's options (kept by [`Renderer::set_synthesis`]).
    options: EvalOptions,
    mesh: GpuMesh,
    gbuffer_params: wgpu::Buffer,
    eval_params: wgpu::Buffer,
    shade_params: wgpu::Buffer,
    gbuffer_bind_group: wgpu::BindGroup,
    gbuffer_pipeline: wgpu::RenderPipeline,
    gbuffer_layout: wgpu::BindGroupLayout,
    forward_layout: wgpu::BindGroupLayout,
    /// The forward path's pipeline and bind group for the current source, built on its first
    /// forward frame (a pipeline compile that deferred rendering never pays).
    forward: Option<(wgpu::RenderPipeline, wgpu::BindGroup)>,
    path: RenderPath,
    shade_layout: wgpu::BindGroupLayout,
    shade_pipeline: wgpu::ComputePipeline,
    tonemap_layout: wgpu::BindGroupLayout,
    tonemap_pipeline: wgpu::ComputePipeline,
    targets: Option<Targets>,
    timestamps: Option<FrameTimestamps>,
    last_gpu_seconds: Option<f64>,
}

impl Renderer {
    /// Uploads `model` (its f_U tiled) and the default mesh, [`Mesh::plane`] of side 2, and
    /// builds the three pipelines.
    ///
    /// Errors: the model's (those of [`Evaluator::new`]), a device whose
    /// `max_color_attachment_bytes_per_sample` is below [`GBUFFER_BYTES_PER_SAMPLE`]
    /// ([`GpuError::Unsupported`], saying to request `crate::required_limits`), and any wgpu
    /// error while creating the objects.
    pub fn new(gpu: &Gpu, model: &NeuralModel) -> Result<Renderer, GpuError> {
        let limit = gpu.device.limits().max_color_attachment_bytes_per_sample;
        if limit < GBUFFER_BYTES_PER_SAMPLE {
            return Err(GpuError::Unsupported(format!(
                "the renderer's G-buffer needs {GBUFFER_BYTES_PER_SAMPLE} bytes of colour attachments per pixel; this \
                 device allows {limit} (max_color_attachment_bytes_per_sample). Create the device with \
                 btf_gpu::required_limits(&adapter), or use an adapter that allows it"
            )));
        }
        let evaluator = Evaluator::new(gpu, model)?;
        let device = &gpu.device;
        let gbuffer_module = create_module(device, &gpu.lost, &shaders::gbuffer_shader())?;
        let tonemap_module = create_module(device, &gpu.lost, &shaders::tonemap_shader())?;
        let shade_module = create_module(device, &gpu.lost, &shaders::shade_shader(evaluator.shader_options()))?;
        let mesh = upload_mesh(gpu, &Mesh::plane(2.0))?;
        scoped(device, &gpu.lost, "btf.render: creating pipelines", move || {
            use wgpu::BufferUsages as U;
            let uniform = |label, size: usize| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: size as u64,
                    usage: U::UNIFORM | U::COPY_DST,
                    mapped_at_creation: false,
                })
            };
            let gbuffer_params = uniform("btf.gbuffer.params", size_of::<GpuGBufferParams>());
            let eval_params = uniform("btf.shade.eval_params", size_of::<GpuEvalParams>());
            let shade_params = uniform("btf.shade.params", size_of::<GpuShadeParams>());
            let gbuffer_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("btf.gbuffer"),
                entries: &[uniform_entry(0, wgpu::ShaderStages::VERTEX_FRAGMENT)],
            });
            let gbuffer_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("btf.gbuffer"),
                layout: &gbuffer_layout,
                entries: &[entry(0, &gbuffer_params)],
            });
            let gbuffer_pipeline = gbuffer_pipeline(device, &gbuffer_layout, &gbuffer_module);
            let memory = evaluator.shader_options().mlp_params;
            let forward_layout = forward_layout(device, memory);
            let shade_layout = shade_layout(device, memory);
            let shade_pipeline = compute_pipeline(device, "btf.shade", &shade_layout, &shade_module, "shade_main");
            let tonemap_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("btf.tonemap"),
                entries: &[
                    uniform_entry(0, wgpu::ShaderStages::COMPUTE),
                    texture_entry(1, wgpu::TextureSampleType::Float { filterable: false }),
                    storage_texture_entry(2, LDR_FORMAT),
                ],
            });
            let tonemap_pipeline =
                compute_pipeline(device, "btf.tonemap", &tonemap_layout, &tonemap_module, "tonemap_main");
            let timestamps =
                Timestamps::new(gpu, "btf.render").map(|ts| FrameTimestamps { ts, copied: false, map: None });
            Renderer {
                gpu: gpu.clone(),
                model: model.clone(),
                evaluator,
                options: EvalOptions::default(),
                mesh,
                gbuffer_params,
                eval_params,
                shade_params,
                gbuffer_bind_group,
                gbuffer_pipeline,
                gbuffer_layout,
                forward_layout,
                forward: None,
                path: RenderPath::Deferred,
                shade_layout,
                shade_pipeline,
                tonemap_layout,
                tonemap_pipeline,
                targets: None,
                timestamps,
                last_gpu_seconds: None,
            }
        })
    }

    /// Chooses how frames are rendered: [`RenderPath::Deferred`] (the default: G-buffer, then
    /// the query per pixel in a compute pass) or [`RenderPath::Forward`] (the query in the
    /// mesh's fragment shader, `shaders/forward.wgsl`). Both give the same image; the
    /// tonemap pass follows either.
    pub fn set_path(&mut self, path: RenderPath) {
        self.path = path;
    }

    /// The current [`RenderPath`].
    pub fn path(&self) -> RenderPath {
        self.path
    }

    /// Switches the positional source: `None` = the model's f_U tiled, `Some(synth)` = f_U
    /// synthesized by `synth` (its example replaces the model's f_U, as in
    /// `NeuralModel::eval_batch_with`). Rebuilds the shading pipeline. Errors: those of
    /// [`Evaluator::with_synthesis`] (a method without a GPU path is
    /// [`GpuError::Unsupported`], a channel count that differs from the model's f_U); the
    /// renderer keeps its previous source on error.
    pub fn set_synthesis(&mut self, synth: Option<&Synthesizer>) -> Result<(), GpuError> {
        self.set_source(synth, self.options)
    }

    /// [`Renderer::set_synthesis`] with the evaluator's options too: the f16 fast path
    /// (`EvalOptions::with_precision(PlanePrecision::F16)`) or back to the exact default. Later
    /// `set_synthesis` calls keep `options`. Errors: those of [`Evaluator::with_options`], and
    /// [`GpuError::Unsupported`] for `FetchPath::Hardware` (the evaluator's fast path only); the
    /// renderer keeps its previous source and options on error.
    pub fn set_source(&mut self, synth: Option<&Synthesizer>, options: EvalOptions) -> Result<(), GpuError> {
        options.require_exact_fetch("the renderer")?;
        let evaluator = Evaluator::with_options(&self.gpu, &self.model, synth, options)?;
        let module =
            create_module(&self.gpu.device, &self.gpu.lost, &shaders::shade_shader(evaluator.shader_options()))?;
        // The layouts follow where the new evaluator keeps its MLP parameters.
        let memory = evaluator.shader_options().mlp_params;
        let d = &self.gpu.device;
        let (shade, forward, pipeline) = scoped(d, &self.gpu.lost, "btf.shade: pipeline", || {
            let shade = shade_layout(d, memory);
            let pipeline = compute_pipeline(d, "btf.shade", &shade, &module, "shade_main");
            (shade, forward_layout(d, memory), pipeline)
        })?;
        let old = (
            std::mem::replace(&mut self.evaluator, evaluator),
            std::mem::replace(&mut self.shade_layout, shade),
            std::mem::replace(&mut self.forward_layout, forward),
        );
        // The shading bind group refers to the evaluator's buffers; the targets (and so the
        // views a viewer registered) stay.
        if let Some(t) = &self.targets {
            match scoped(&self.gpu.device, &self.gpu.lost, "btf.shade: bind group", || {
                self.shade_bind_group(&t.gbuffer_views, &t.hdr_view)
            }) {
                Ok(group) => self.targets.as_mut().expect("invariant: checked above").shade_bind_group = group,
                Err(e) => {
                    (self.evaluator, self.shade_layout, self.forward_layout) = old;
                    return Err(e);
                }
            }
        }
        self.shade_pipeline = pipeline;
        self.forward = None;
        self.options = options;
        Ok(())
    }

    /// Uploads `mesh` (validated; vertex and index buffers checked against the device's limits).
    pub fn set_mesh(&mut self, mesh: &Mesh) -> Result<(), GpuError> {
        self.mesh = upload_mesh(&self.gpu, mesh)?;
        Ok(())
    }

    /// The shader options of the shading pass (the evaluator's).
    pub fn shader_options(&self) -> shaders::ShaderOptions {
        self.evaluator.shader_options()
    }

    /// Records the three passes of one frame into `encoder` (and queues the frame's uniforms,
    /// written at the next `queue.submit`). (Re)creates the targets when the size changes.
    /// Submit (or drop) each encoder before the next call: the timestamp readback requests a
    /// map of what the previous call recorded.
    /// Errors: invalid settings, a size over the device's `max_texture_dimension_2d`, wgpu
    /// errors.
    pub fn encode(&mut self, encoder: &mut wgpu::CommandEncoder, settings: &RenderSettings) -> Result<(), GpuError> {
        settings.validate()?;
        self.read_timestamps(false)?;
        self.ensure_targets(settings.width, settings.height)?;
        if self.path == RenderPath::Forward {
            self.ensure_forward()?;
        }
        let g = &self.gpu;
        scoped(&g.device, &g.lost, "btf.render: encoding", || {
            self.write_uniforms(settings);
            let t = self.targets.as_ref().expect("invariant: ensure_targets made them");
            let groups =
                (settings.width.div_ceil(RENDER_WORKGROUP_SIDE), settings.height.div_ceil(RENDER_WORKGROUP_SIDE));
            match self.path {
                RenderPath::Deferred => {
                    self.encode_gbuffer(encoder, t);
                    self.encode_shade(encoder, t, groups);
                }
                RenderPath::Forward => self.encode_forward(encoder, t),
            }
            self.encode_tonemap(encoder, t, groups);
            if let Some(ft) = &self.timestamps {
                encoder.resolve_query_set(&ft.ts.set, 0..2, &ft.ts.resolve, 0);
            }
        })?;
        self.copy_timestamps(encoder)
    }

    /// Builds the forward path's pipeline and bind group for the current source, once.
    fn ensure_forward(&mut self) -> Result<(), GpuError> {
        if self.forward.is_some() {
            return Ok(());
        }
        let (d, lost) = (&self.gpu.device, &self.gpu.lost);
        let module = create_module(d, lost, &shaders::forward_shader(self.evaluator.shader_options()))?;
        let built = scoped(d, lost, "btf.forward: pipeline", || {
            (
                forward_pipeline(d, &self.forward_layout, &self.gbuffer_layout, &module),
                forward_bind_group(d, &self.forward_layout, &self.evaluator, &self.eval_params, &self.shade_params),
            )
        })?;
        self.forward = Some(built);
        Ok(())
    }

    /// (Re)creates the targets when the size changes; errors on a size over the device's
    /// `max_texture_dimension_2d`.
    fn ensure_targets(&mut self, width: u32, height: u32) -> Result<(), GpuError> {
        let max = self.gpu.device.limits().max_texture_dimension_2d;
        if width > max || height > max {
            return Err(GpuError::TooLarge {
                what: format!("a {width}x{height} render target"),
                bytes: width.max(height) as u64,
                limit: max as u64,
                limit_name: "max_texture_dimension_2d",
            });
        }
        if self.targets.as_ref().is_none_or(|t| (t.width, t.height) != (width, height)) {
            self.targets = Some(self.create_targets(width, height)?);
        }
        Ok(())
    }

    /// Queues the three passes' uniforms for `settings` (written at the next submit).
    fn write_uniforms(&self, settings: &RenderSettings) {
        let q = &self.gpu.queue;
        q.write_buffer(&self.gbuffer_params, 0, bytemuck::bytes_of(&GpuGBufferParams::new(settings)));
        let eval = GpuEvalParams {
            n_queries: settings.width * settings.height,
            model: self.evaluator.model,
            synth: self.evaluator.synth,
            ..Default::default()
        };
        q.write_buffer(&self.eval_params, 0, bytemuck::bytes_of(&eval));
        q.write_buffer(&self.shade_params, 0, bytemuck::bytes_of(&GpuShadeParams::new(settings)));
    }

    /// Pass 1: the mesh rasterised into the G-buffer (the first timestamp at its start).
    fn encode_gbuffer(&self, encoder: &mut wgpu::CommandEncoder, t: &Targets) {
        let clear = |v: f64| wgpu::Operations {
            load: wgpu::LoadOp::Clear(wgpu::Color { r: 0.0, g: 0.0, b: 0.0, a: v }),
            store: wgpu::StoreOp::Store,
        };
        let attachments: Vec<Option<wgpu::RenderPassColorAttachment<'_>>> = t
            .gbuffer_views
            .iter()
            .enumerate()
            .map(|(i, view)| {
                Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    // Target 1's alpha is the footprint: -1 marks uncovered pixels.
                    ops: clear(if i == 1 { -1.0 } else { 0.0 }),
                })
            })
            .collect();
        let groups = [&self.gbuffer_bind_group];
        self.draw_mesh(encoder, "btf.gbuffer", &attachments, t, &self.gbuffer_pipeline, &groups);
    }

    /// The forward path's one pass: the mesh rasterised with the whole query in its fragment
    /// shader, into the HDR target (the first timestamp at its start).
    fn encode_forward(&self, encoder: &mut wgpu::CommandEncoder, t: &Targets) {
        let target = [Some(wgpu::RenderPassColorAttachment {
            view: &t.hdr_view,
            depth_slice: None,
            resolve_target: None,
            // Uncovered pixels: black, alpha 1 (as the shading pass writes them).
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color { r: 0.0, g: 0.0, b: 0.0, a: 1.0 }),
                store: wgpu::StoreOp::Store,
            },
        })];
        let (pipeline, group) = self.forward.as_ref().expect("invariant: encode built the forward pipeline");
        self.draw_mesh(encoder, "btf.forward", &target, t, pipeline, &[group, &self.gbuffer_bind_group]);
    }

    /// A render pass drawing the mesh with `pipeline` and bind groups `groups` (0, 1, ...) into
    /// `attachments` and the depth target (cleared), the frame's first timestamp at its start.
    fn draw_mesh(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        label: &str,
        attachments: &[Option<wgpu::RenderPassColorAttachment<'_>>],
        t: &Targets,
        pipeline: &wgpu::RenderPipeline,
        groups: &[&wgpu::BindGroup],
    ) {
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some(label),
            color_attachments: attachments,
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &t.depth_view,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                stencil_ops: None,
            }),
            timestamp_writes: self.timestamps.as_ref().map(|ft| wgpu::RenderPassTimestampWrites {
                query_set: &ft.ts.set,
                beginning_of_pass_write_index: Some(0),
                end_of_pass_write_index: None,
            }),
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(pipeline);
        for (i, g) in groups.iter().enumerate() {
            pass.set_bind_group(i as u32, *g, &[]);
        }
        pass.set_vertex_buffer(0, self.mesh.vertices.slice(..));
        pass.set_index_buffer(self.mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
        pass.draw_indexed(0..self.mesh.index_count, 0, 0..1);
    }

    /// Pass 2: every pixel's query through the model into the HDR target.
    fn encode_shade(&self, encoder: &mut wgpu::CommandEncoder, t: &Targets, groups: (u32, u32)) {
        let mut pass = encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("btf.shade"), timestamp_writes: None });
        pass.set_pipeline(&self.shade_pipeline);
        pass.set_bind_group(0, &t.shade_bind_group, &[]);
        pass.dispatch_workgroups(groups.0, groups.1, 1);
    }

    /// Pass 3: HDR to 8-bit sRGB (the second timestamp at its end).
    fn encode_tonemap(&self, encoder: &mut wgpu::CommandEncoder, t: &Targets, groups: (u32, u32)) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("btf.tonemap"),
            timestamp_writes: self.timestamps.as_ref().map(|ft| wgpu::ComputePassTimestampWrites {
                query_set: &ft.ts.set,
                beginning_of_pass_write_index: None,
                end_of_pass_write_index: Some(1),
            }),
        });
        pass.set_pipeline(&self.tonemap_pipeline);
        pass.set_bind_group(0, &t.tonemap_bind_group, &[]);
        pass.dispatch_workgroups(groups.0, groups.1, 1);
    }

    /// Records the copy of this frame's resolved timestamps into the readback buffer, unless an
    /// earlier frame's are still being mapped (then this frame's time is not read).
    fn copy_timestamps(&mut self, encoder: &mut wgpu::CommandEncoder) -> Result<(), GpuError> {
        let g = &self.gpu;
        if let Some(ft) = self.timestamps.as_mut()
            && ft.map.is_none()
            && !ft.copied
        {
            scoped(&g.device, &g.lost, "btf.render: timestamps", || {
                encoder.copy_buffer_to_buffer(&ft.ts.resolve, 0, &ft.ts.readback, 0, 16)
            })?;
            ft.copied = true;
        }
        Ok(())
    }

    /// Advances the timestamp readback: reads a finished map into `last_gpu_seconds`, then
    /// requests a map of a copy recorded by an earlier encode (whose encoder the caller has
    /// submitted). With `wait`, blocks until both are done.
    fn read_timestamps(&mut self, wait: bool) -> Result<(), GpuError> {
        let g = self.gpu.clone();
        let Some(ft) = self.timestamps.as_mut() else { return Ok(()) };
        for _ in 0..2 {
            if let Some(flag) = ft.map.clone() {
                if wait {
                    g.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::Operation {
                        what: "btf.render: timestamps".into(),
                        why: e.to_string(),
                    })?;
                }
                let done = flag.lock().ok().and_then(|mut f| f.take());
                match done {
                    None => return Ok(()),
                    Some(ok) => {
                        ft.map = None;
                        if ok {
                            let raw = scoped(&g.device, &g.lost, "btf.render: timestamps", || {
                                let v = ft.ts.readback.slice(..).get_mapped_range().map(|v| v.to_vec());
                                ft.ts.readback.unmap();
                                v
                            })?;
                            if let Ok(raw) = raw {
                                self.last_gpu_seconds = Some(ft.ts.seconds(Timestamps::ticks(&raw)));
                            }
                        }
                    }
                }
            }
            if !ft.copied {
                return Ok(());
            }
            let flag = Arc::new(Mutex::new(None));
            let record = flag.clone();
            scoped(&g.device, &g.lost, "btf.render: timestamps", || {
                ft.ts.readback.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                    if let Ok(mut f) = record.lock() {
                        *f = Some(r.is_ok());
                    }
                })
            })?;
            ft.copied = false;
            ft.map = Some(flag);
            if !wait {
                return Ok(());
            }
        }
        Ok(())
    }

    /// The tonemapped image of the last [`Renderer::encode`]: Rgba8Unorm (TEXTURE_BINDING,
    /// COPY_SRC) holding sRGB-encoded values, so show it through a non-sRGB view as it is.
    /// `None` before the first encode. The view is replaced only when an encode changes the
    /// size (re-register it with egui then); set_synthesis and set_mesh keep it.
    pub fn ldr_view(&self) -> Option<&wgpu::TextureView> {
        self.targets.as_ref().map(|t| &t.ldr_view)
    }

    /// The linear HDR radiance of the last encode: Rgba32Float (alpha 1). `None` before it.
    pub fn hdr_view(&self) -> Option<&wgpu::TextureView> {
        self.targets.as_ref().map(|t| &t.hdr_view)
    }

    /// Seconds the three passes of the latest frame read back took on the device (its
    /// timestamps); `None` without timestamp queries or before a frame was read. After
    /// [`Renderer::render`] it is that frame's. A viewer that only calls [`Renderer::encode`]
    /// (and submits each encoder before the next encode, as a frame loop does) gets the time of
    /// a frame one or two frames back: each encode collects a finished readback and requests
    /// the next, never blocking.
    pub fn last_gpu_seconds(&self) -> Option<f64> {
        self.last_gpu_seconds
    }

    /// Encodes, submits and reads back one frame (HDR and tonemapped), with its GPU time.
    pub fn render(&mut self, settings: &RenderSettings) -> Result<Frame, GpuError> {
        let device = self.gpu.device.clone();
        // Finish an earlier frame's timestamp readback, so this frame's times are copied.
        self.read_timestamps(true)?;
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("btf.render") });
        self.encode(&mut encoder, settings)?;
        let (w, h) = (settings.width, settings.height);
        let t = self.targets.as_ref().expect("invariant: encode created the targets");
        let hdr_copy = TextureCopy::new(&device, &self.gpu.lost, &t.hdr, w, h, 16, &mut encoder)?;
        let ldr_copy = TextureCopy::new(&device, &self.gpu.lost, &t.ldr, w, h, 4, &mut encoder)?;
        scoped(&device, &self.gpu.lost, "btf.render: submit", || self.gpu.queue.submit([encoder.finish()]))?;
        let hdr_bytes = hdr_copy.read(&self.gpu)?;
        let srgb8 = ldr_copy.read(&self.gpu)?;
        let texels: &[[f32; 4]] = bytemuck::cast_slice(&hdr_bytes);
        let hdr = Image::from_pixels(w, h, texels.iter().map(|p| Vec3::new(p[0], p[1], p[2])).collect())?;
        self.read_timestamps(true)?;
        Ok(Frame { width: w, height: h, hdr, srgb8, gpu_seconds: self.last_gpu_seconds })
    }

    /// Reads back the G-buffer of the last encoded frame (after it was submitted, e.g. by
    /// [`Renderer::render`]): one query per pixel, rows top to bottom. For parity tests and
    /// debugging. Errors before the first encode.
    pub fn read_gbuffer(&mut self) -> Result<Vec<GBufferTexel>, GpuError> {
        let t = self.targets.as_ref().ok_or_else(|| GpuError::Unsupported("no frame encoded yet".into()))?;
        let device = self.gpu.device.clone();
        let mut encoder =
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("btf.gbuffer.readback") });
        let copies = [0, 1, 2]
            .map(|i| TextureCopy::new(&device, &self.gpu.lost, &t.gbuffer[i], t.width, t.height, 16, &mut encoder));
        let [a, b, c] = copies;
        let (a, b, c) = (a?, b?, c?);
        scoped(&device, &self.gpu.lost, "btf.gbuffer.readback: submit", || self.gpu.queue.submit([encoder.finish()]))?;
        let (pos, view, light) = (a.read(&self.gpu)?, b.read(&self.gpu)?, c.read(&self.gpu)?);
        let pos: &[[u32; 4]] = bytemuck::cast_slice(&pos);
        let view: &[[f32; 4]] = bytemuck::cast_slice(&view);
        let light: &[[f32; 4]] = bytemuck::cast_slice(&light);
        Ok((0..pos.len()).map(|i| GpuGBufferTexel { pos: pos[i], view: view[i], light: light[i] }.decode()).collect())
    }

    /// The shading pass's bind group: the evaluator's model buffers, the G-buffer, the HDR
    /// output.
    fn shade_bind_group(
        &self,
        gbuffer_views: &[wgpu::TextureView; 3],
        hdr_view: &wgpu::TextureView,
    ) -> wgpu::BindGroup {
        let tex = |binding, view| wgpu::BindGroupEntry { binding, resource: wgpu::BindingResource::TextureView(view) };
        let e = &self.evaluator;
        self.gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("btf.shade"),
            layout: &self.shade_layout,
            entries: &[
                entry(binding::PARAMS, &self.eval_params),
                entry(binding::PLANES, &e.planes),
                entry(binding::MLP_LAYERS, &e.mlp_layers),
                entry(binding::MLP_PARAMS, &e.mlp_params),
                entry(binding::PLANES_F16, &e.planes_f16),
                entry(render_binding::SHADE_PARAMS, &self.shade_params),
                tex(render_binding::GBUFFER_POS, &gbuffer_views[0]),
                tex(render_binding::GBUFFER_VIEW, &gbuffer_views[1]),
                tex(render_binding::GBUFFER_LIGHT, &gbuffer_views[2]),
                tex(render_binding::HDR_OUT, hdr_view),
            ],
        })
    }

    fn create_targets(&self, width: u32, height: u32) -> Result<Targets, GpuError> {
        let g = &self.gpu;
        let device = &g.device;
        scoped(device, &g.lost, "btf.render: creating targets", || {
            use wgpu::TextureUsages as U;
            let texture = |label, format, usage| {
                device.create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
            };
            let gbuffer_usage = U::RENDER_ATTACHMENT | U::TEXTURE_BINDING | U::COPY_SRC;
            let gbuffer = [
                texture("btf.gbuffer.pos", GBUFFER_FORMATS[0], gbuffer_usage),
                texture("btf.gbuffer.view", GBUFFER_FORMATS[1], gbuffer_usage),
                texture("btf.gbuffer.light", GBUFFER_FORMATS[2], gbuffer_usage),
            ];
            let gbuffer_views = [0, 1, 2].map(|i| gbuffer[i].create_view(&Default::default()));
            let depth = texture("btf.gbuffer.depth", DEPTH_FORMAT, U::RENDER_ATTACHMENT);
            let out_usage = U::STORAGE_BINDING | U::TEXTURE_BINDING | U::COPY_SRC;
            // The forward path draws into the HDR target.
            let hdr = texture("btf.hdr", HDR_FORMAT, out_usage | U::RENDER_ATTACHMENT);
            let ldr = texture("btf.ldr", LDR_FORMAT, out_usage);
            let hdr_view = hdr.create_view(&Default::default());
            let ldr_view = ldr.create_view(&Default::default());
            let tex =
                |binding, view| wgpu::BindGroupEntry { binding, resource: wgpu::BindingResource::TextureView(view) };
            let shade_bind_group = self.shade_bind_group(&gbuffer_views, &hdr_view);
            let tonemap_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("btf.tonemap"),
                layout: &self.tonemap_layout,
                entries: &[entry(0, &self.shade_params), tex(1, &hdr_view), tex(2, &ldr_view)],
            });
            Targets {
                width,
                height,
                gbuffer,
                gbuffer_views,
                depth_view: depth.create_view(&Default::default()),
                hdr,
                hdr_view,
                ldr,
                ldr_view,
                shade_bind_group,
                tonemap_bind_group,
            }
        })
    }
}

/// The shading pass's layout, `mlp_params` in `memory`.
fn shade_layout(device: &wgpu::Device, memory: MlpParams) -> wgpu::BindGroupLayout {
    let float = wgpu::TextureSampleType::Float { filterable: false };
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("btf.shade"),
        entries: &[
            uniform_entry(binding::PARAMS, wgpu::ShaderStages::COMPUTE),
            storage_entry(binding::PLANES),
            uniform_entry(binding::MLP_LAYERS, wgpu::ShaderStages::COMPUTE),
            buffer_entry(binding::MLP_PARAMS, mlp_params_binding_type(memory)),
            storage_entry(binding::PLANES_F16),
            uniform_entry(render_binding::SHADE_PARAMS, wgpu::ShaderStages::COMPUTE),
            texture_entry(render_binding::GBUFFER_POS, wgpu::TextureSampleType::Uint),
            texture_entry(render_binding::GBUFFER_VIEW, float),
            texture_entry(render_binding::GBUFFER_LIGHT, float),
            storage_texture_entry(render_binding::HDR_OUT, HDR_FORMAT),
        ],
    })
}

/// The forward path's pipeline: the G-buffer's vertex stage, `forward_fs` into the HDR target.
fn forward_pipeline(
    device: &wgpu::Device,
    material: &wgpu::BindGroupLayout,
    scene: &wgpu::BindGroupLayout,
    module: &wgpu::ShaderModule,
) -> wgpu::RenderPipeline {
    mesh_pipeline(device, "btf.forward", &[material, scene], module, "forward_fs", &[HDR_FORMAT])
}

fn gbuffer_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    module: &wgpu::ShaderModule,
) -> wgpu::RenderPipeline {
    mesh_pipeline(device, "btf.gbuffer", &[layout], module, "gbuffer_fs", &GBUFFER_FORMATS)
}

/// A pipeline that draws the mesh (`GpuVertex`, `gbuffer_vs`, depth test, no culling) with
/// bind groups of `groups` (0, 1, ...) and fragment entry `fragment` into targets of `formats`
/// (no blending).
fn mesh_pipeline(
    device: &wgpu::Device,
    label: &str,
    groups: &[&wgpu::BindGroupLayout],
    module: &wgpu::ShaderModule,
    fragment: &str,
    formats: &[wgpu::TextureFormat],
) -> wgpu::RenderPipeline {
    let bind_group_layouts: Vec<Option<&wgpu::BindGroupLayout>> = groups.iter().map(|g| Some(*g)).collect();
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &bind_group_layouts,
        immediate_size: 0,
    });
    let targets: Vec<Option<wgpu::ColorTargetState>> = formats
        .iter()
        .map(|&format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL }))
        .collect();
    let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4, 3 => Float32x2];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module,
            entry_point: Some("gbuffer_vs"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<GpuVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            front_face: wgpu::FrontFace::Ccw,
            // Back faces are kept: they shade black (below the horizon), as on the CPU.
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module,
            entry_point: Some(fragment),
            compilation_options: Default::default(),
            targets: &targets,
        }),
        multiview_mask: None,
        cache: None,
    })
}

fn upload_mesh(gpu: &Gpu, mesh: &Mesh) -> Result<GpuMesh, GpuError> {
    mesh.validate()?;
    let vertices = GpuVertex::from_mesh(mesh);
    let vbytes = std::mem::size_of_val(vertices.as_slice()) as u64;
    let ibytes = std::mem::size_of_val(mesh.indices.as_slice()) as u64;
    check_size(&gpu.device, "the mesh's vertices", vbytes, false)?;
    check_size(&gpu.device, "the mesh's indices", ibytes, false)?;
    scoped(&gpu.device, &gpu.lost, "btf.render: uploading the mesh", || {
        use wgpu::util::DeviceExt;
        let init = |label, contents: &[u8], usage| {
            gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage })
        };
        GpuMesh {
            vertices: init("btf.mesh.vertices", bytemuck::cast_slice(&vertices), wgpu::BufferUsages::VERTEX),
            indices: init("btf.mesh.indices", bytemuck::cast_slice(&mesh.indices), wgpu::BufferUsages::INDEX),
            index_count: mesh.indices.len() as u32,
        }
    })
}

/// A texture copied into a mappable buffer with rows padded to `COPY_BYTES_PER_ROW_ALIGNMENT`.
struct TextureCopy {
    buffer: wgpu::Buffer,
    row: u32,
    padded_row: u32,
    height: u32,
}

impl TextureCopy {
    fn new(
        device: &wgpu::Device,
        lost: &Arc<Mutex<Option<String>>>,
        texture: &wgpu::Texture,
        width: u32,
        height: u32,
        texel_bytes: u32,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<Self, GpuError> {
        let row = width * texel_bytes;
        let padded_row = row.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let size = padded_row as u64 * height as u64;
        check_size(device, "a readback buffer", size, false)?;
        let buffer = scoped(device, lost, "btf.render: readback", || {
            let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("btf.render.readback"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            encoder.copy_texture_to_buffer(
                texture.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: &buffer,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(padded_row),
                        rows_per_image: Some(height),
                    },
                },
                wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            );
            buffer
        })?;
        Ok(Self { buffer, row, padded_row, height })
    }

    /// The texels, rows unpadded.
    fn read(&self, gpu: &Gpu) -> Result<Vec<u8>, GpuError> {
        let raw = map_read(gpu, &self.buffer, self.buffer.size(), "btf.render: readback")?;
        let mut out = Vec::with_capacity((self.row * self.height) as usize);
        for y in 0..self.height as usize {
            let start = y * self.padded_row as usize;
            out.extend_from_slice(&raw[start..start + self.row as usize]);
        }
        Ok(out)
    }
}
