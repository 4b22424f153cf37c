//! The forward path's host side (`shaders/forward.wgsl`): the material's bind group layout
//! (group 0, the fragment stage), its bind group over an [`Evaluator`]'s buffers, and
//! [`ForwardMaterial`], what a wgpu pipeline of one's own needs to shade with the BTF.
//!
//! ```text
//! let material = ForwardMaterial::new(&gpu, &model, synth, EvalOptions::default())?;
//! let module = device.create_shader_module(.. material.shader(MY_WGSL).source ..);
//! // pipeline layout: [material.layout(), my group 1]; fragment entry: mine, calling
//! // btf_radiance(pos, footprint, view, light) -> vec3<f32>
//! pass.set_bind_group(0, material.bind_group(), &[]);
//! ```
//!
//! The renderer's own forward path ([`crate::RenderPath::Forward`]) uses the same layout and
//! bind group (its scene uniforms are `gbuffer_params` in group 1).

use btf_core::gpu_layout::GpuEvalParams;
use btf_core::model::neural::NeuralModel;
use btf_core::render::GpuShadeParams;
use btf_core::synth::Synthesizer;
use glam::Vec3;

use crate::evaluator::mlp_params_binding_type;
use crate::resources::{buffer_entry, entry, storage_entry, uniform_entry};
use crate::shaders::{self, Composed, MlpParams, binding, render_binding};
use crate::{EvalOptions, Evaluator, Gpu, GpuError, scoped};

/// The material's bindings (group 0, the fragment stage): the evaluator's model buffers and the
/// light's colour, binding by binding as listed in `shaders/forward.wgsl`, with `mlp_params`
/// in `memory` (a material's own: [`ForwardMaterial::mlp_params`]).
pub fn forward_layout(device: &wgpu::Device, memory: MlpParams) -> wgpu::BindGroupLayout {
    let fragment = wgpu::ShaderStages::FRAGMENT;
    let storage = |binding| wgpu::BindGroupLayoutEntry { visibility: fragment, ..storage_entry(binding) };
    let params = wgpu::BindGroupLayoutEntry {
        visibility: fragment,
        ..buffer_entry(binding::MLP_PARAMS, mlp_params_binding_type(memory))
    };
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("btf.forward"),
        entries: &[
            uniform_entry(binding::PARAMS, fragment),
            storage(binding::PLANES),
            uniform_entry(binding::MLP_LAYERS, fragment),
            params,
            storage(binding::PLANES_F16),
            uniform_entry(render_binding::SHADE_PARAMS, fragment),
        ],
    })
}

/// Group 0 of [`forward_layout`] over `evaluator`'s buffers, with `eval_params` (a
/// `GpuEvalParams` uniform) and `shade_params` (a `GpuShadeParams` uniform: the light's colour).
pub(crate) fn forward_bind_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    evaluator: &Evaluator,
    eval_params: &wgpu::Buffer,
    shade_params: &wgpu::Buffer,
) -> wgpu::BindGroup {
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("btf.forward"),
        layout,
        entries: &[
            entry(binding::PARAMS, eval_params),
            entry(binding::PLANES, &evaluator.planes),
            entry(binding::MLP_LAYERS, &evaluator.mlp_layers),
            entry(binding::MLP_PARAMS, &evaluator.mlp_params),
            entry(binding::PLANES_F16, &evaluator.planes_f16),
            entry(render_binding::SHADE_PARAMS, shade_params),
        ],
    })
}

/// A neural BTF (and optionally its synthesis method) ready to be shaded from the fragment
/// shader of a pipeline of one's own: its buffers, its bind group (group 0) and the WGSL that
/// defines `btf_radiance`.
pub struct ForwardMaterial {
    evaluator: Evaluator,
    shade_params: wgpu::Buffer,
    layout: wgpu::BindGroupLayout,
    bind_group: wgpu::BindGroup,
    queue: wgpu::Queue,
}

impl ForwardMaterial {
    /// Uploads `model` with `synth` (None: its f_U tiled) and `options` (plane precision, MLP
    /// arithmetic; `FetchPath::Exact` only, as the renderer). Errors: those of
    /// [`Evaluator::with_options`], and wgpu errors.
    pub fn new(
        gpu: &Gpu,
        model: &NeuralModel,
        synth: Option<&Synthesizer>,
        options: EvalOptions,
    ) -> Result<Self, GpuError> {
        options.require_exact_fetch("a forward material")?;
        let evaluator = Evaluator::with_options(gpu, model, synth, options)?;
        let device = &gpu.device;
        scoped(device, &gpu.lost, "btf.forward: material", || {
            use wgpu::util::DeviceExt;
            let uniform = |label, bytes: &[u8]| {
                device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents: bytes,
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                })
            };
            let eval = GpuEvalParams { model: evaluator.model, synth: evaluator.synth, ..Default::default() };
            let eval_params = uniform("btf.forward.eval_params", bytemuck::bytes_of(&eval));
            let shade = GpuShadeParams { width: 0, height: 0, exposure: 1.0, pad0: 0, color: [1.0, 1.0, 1.0, 0.0] };
            let shade_params = uniform("btf.forward.shade_params", bytemuck::bytes_of(&shade));
            let layout = forward_layout(device, evaluator.shader_options().mlp_params);
            let bind_group = forward_bind_group(device, &layout, &evaluator, &eval_params, &shade_params);
            ForwardMaterial { evaluator, shade_params, layout, bind_group, queue: gpu.queue.clone() }
        })
    }

    /// The WGSL of the forward path for this material (`btf_radiance`, the renderer's
    /// `gbuffer_vs` / `forward_fs` with `gbuffer_params` at group 1 binding 0) followed by
    /// `own`, one's own entry points (which may call `btf_radiance` and `plane_point_new`, and
    /// bind anything in group 1 but binding 0, or in later groups).
    pub fn shader(&self, own: &str) -> Composed {
        let mut c = shaders::forward_shader(self.evaluator.shader_options());
        c.push("(caller)", own);
        c
    }

    /// Where this material's MLP parameters live (uniform memory where they fit, see
    /// [`EvalOptions::mlp_memory`]): what [`forward_layout`] needs to rebuild its layout.
    pub fn mlp_params(&self) -> MlpParams {
        self.evaluator.shader_options().mlp_params
    }

    /// Group 0's layout ([`forward_layout`]).
    pub fn layout(&self) -> &wgpu::BindGroupLayout {
        &self.layout
    }

    /// Group 0.
    pub fn bind_group(&self) -> &wgpu::BindGroup {
        &self.bind_group
    }

    /// The light's RGB colour `forward_fs` multiplies by (`shade_params.color`; 1 at first),
    /// written at the next submit.
    pub fn set_light_color(&self, rgb: Vec3) {
        let shade = GpuShadeParams { width: 0, height: 0, exposure: 1.0, pad0: 0, color: [rgb.x, rgb.y, rgb.z, 0.0] };
        self.queue.write_buffer(&self.shade_params, 0, bytemuck::bytes_of(&shade));
    }
}
