//! Stage-by-stage debug dispatches for the parity tests (feature `stage-debug`).
//!
//! Each [`Stage`] is one compute entry of `shaders/debug_stages.wgsl`, composed after the
//! evaluator's own files ([`crate::shaders::stage_debug_shader`]) and bound to the same buffers
//! as an [`Evaluator`] of the same model, plus a `debug_in` and a `debug_out` array of f32. A
//! stage writes its raw result (no MLP, no packing into RGB), so a parity test can compare each
//! WGSL function with its CPU twin on its own. Not part of the evaluator's shader, and not a
//! stable API.

use btf_core::gpu_layout::GpuQuery;
use btf_core::model::neural::NeuralModel;

use crate::evaluator::layout_entries;
use crate::resources::{create_module, entry};
use crate::shaders::{self, binding};
use crate::{Evaluator, Gpu, GpuError, scoped};

/// Values per query of [`Stage::TriangleGrid`].
pub const TRIANGLE_GRID_VALUES: usize = 22;

/// One debug entry of `shaders/debug_stages.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// `half_diff(view.xyz, light.xyz)`: half (x, y, z, 0), diff (x, y, z, 0) per query.
    HalfDiff,
    /// `hemisphere_to_plane(view.xyz)`, `disk_to_square(light.xy)`: 4 values per query.
    Concentric,
    /// `plane_point_offset(pos, view.xy)`: cell (bits of the i32s, as f32), frac: 4 values.
    PlanePoint,
    /// `triangle_grid(pos)` and the hashes of its vertices under the seed in the bits of
    /// `light.w`: vertex ids (bits of the i32s, 6), weights (3), rel (6), `hash_vertex` of each
    /// vertex (bits, 3), `vertex_random` of the first vertex (4): 22 values per query.
    TriangleGrid,
    /// The model's plane fetches: f_U at pos (tiled), f_H at view.xy and f_D at view.zw
    /// (clamp), f_U at light.xy (wrap): 2 u channels + 2 direction channels per query.
    PlaneFetch,
    /// `mlp_eval_one` on `debug_in` (n_in values per query): n_out values per query.
    Mlp,
}

impl Stage {
    /// Every stage.
    pub const ALL: [Stage; 6] =
        [Stage::HalfDiff, Stage::Concentric, Stage::PlanePoint, Stage::TriangleGrid, Stage::PlaneFetch, Stage::Mlp];

    /// The WGSL entry point.
    pub fn entry(self) -> &'static str {
        match self {
            Stage::HalfDiff => "debug_half_diff",
            Stage::Concentric => "debug_concentric",
            Stage::PlanePoint => "debug_plane_point",
            Stage::TriangleGrid => "debug_triangle_grid",
            Stage::PlaneFetch => "debug_plane_fetch",
            Stage::Mlp => "debug_mlp",
        }
    }
}

/// An [`Evaluator`] with the debug entries of every [`Stage`].
pub struct StageRunner {
    eval: Evaluator,
    layout: wgpu::BindGroupLayout,
    pipelines: Vec<(Stage, wgpu::ComputePipeline)>,
    n_in: usize,
    n_out: usize,
    u_channels: usize,
    dir_channels: usize,
}

impl StageRunner {
    /// Uploads `model` and builds one pipeline per stage.
    pub fn new(gpu: &Gpu, model: &NeuralModel) -> Result<Self, GpuError> {
        let eval = Evaluator::new(gpu, model)?;
        let composed = shaders::stage_debug_shader(eval.options);
        let device = &eval.device;
        let module = create_module(device, &eval.lost, &composed)?;
        let (layout, pipelines) = scoped(device, &eval.lost, "btf.stage_debug: pipelines", || {
            let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("btf.stage_debug"),
                entries: &layout_entries(true, eval.options.mlp_params),
            });
            let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("btf.stage_debug"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let pipelines = Stage::ALL
                .iter()
                .map(|&s| {
                    let p = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                        label: Some(s.entry()),
                        layout: Some(&pipeline_layout),
                        module: &module,
                        entry_point: Some(s.entry()),
                        compilation_options: Default::default(),
                        cache: None,
                    });
                    (s, p)
                })
                .collect();
            (layout, pipelines)
        })?;
        Ok(Self {
            eval,
            layout,
            pipelines,
            n_in: model.mlp().n_in(),
            n_out: model.mlp().n_out(),
            u_channels: model.plane_u().channels(),
            dir_channels: model.plane_h().map_or(0, |p| p.channels()),
        })
    }

    /// The evaluator of the same model (same buffers).
    pub fn evaluator(&self) -> &Evaluator {
        &self.eval
    }

    /// MLP inputs per query of [`Stage::Mlp`].
    pub fn n_in(&self) -> usize {
        self.n_in
    }

    /// Values `stage` writes per query.
    pub fn values_per_query(&self, stage: Stage) -> usize {
        match stage {
            Stage::HalfDiff => 8,
            Stage::Concentric | Stage::PlanePoint => 4,
            Stage::TriangleGrid => TRIANGLE_GRID_VALUES,
            Stage::PlaneFetch => 2 * self.u_channels + 2 * self.dir_channels,
            Stage::Mlp => self.n_out,
        }
    }

    /// Runs `stage` over `queries` (at most [`Evaluator::chunk_len`]); `debug_in` holds the
    /// MLP inputs of [`Stage::Mlp`] (n_in per query) and is ignored by the other stages.
    pub fn run(&self, stage: Stage, queries: &[GpuQuery], debug_in: &[f32]) -> Result<Vec<f32>, GpuError> {
        if queries.len() > self.eval.chunk_len() {
            return Err(GpuError::Unsupported(format!("{} queries in one stage dispatch", queries.len())));
        }
        if stage == Stage::Mlp && debug_in.len() != queries.len() * self.n_in {
            return Err(GpuError::Unsupported(format!(
                "{} MLP inputs for {} queries of {} inputs",
                debug_in.len(),
                queries.len(),
                self.n_in
            )));
        }
        let _busy = self.eval.busy.lock().map_err(|_| GpuError::Operation {
            what: "btf.stage_debug".into(),
            why: "an earlier call panicked while holding the evaluator".into(),
        })?;
        let bytes = (queries.len() * self.values_per_query(stage) * 4) as u64;
        let device = &self.eval.device;
        let pipeline = &self.pipelines.iter().find(|(s, _)| *s == stage).expect("invariant: one pipeline per stage").1;
        let (bind_group, out, readback) = scoped(device, &self.eval.lost, stage.entry(), || {
            use wgpu::util::DeviceExt;
            use wgpu::{BufferUsages as U, util::BufferInitDescriptor};
            // Bindings may not be empty: at least one value each.
            let input: Vec<f32> = if debug_in.is_empty() { vec![0.0] } else { debug_in.to_vec() };
            let debug_in = device.create_buffer_init(&BufferInitDescriptor {
                label: Some("btf.stage_debug.in"),
                contents: bytemuck::cast_slice(&input),
                usage: U::STORAGE,
            });
            let size = bytes.max(4);
            let empty = |label, usage| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage,
                    mapped_at_creation: false,
                })
            };
            let out = empty("btf.stage_debug.out", U::STORAGE | U::COPY_SRC);
            let readback = empty("btf.stage_debug.readback", U::MAP_READ | U::COPY_DST);
            let e = &self.eval;
            let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("btf.stage_debug"),
                layout: &self.layout,
                entries: &[
                    entry(binding::PARAMS, &e.params),
                    entry(binding::QUERIES, &e.queries),
                    entry(binding::PLANES, &e.planes),
                    entry(binding::MLP_LAYERS, &e.mlp_layers),
                    entry(binding::MLP_PARAMS, &e.mlp_params),
                    entry(binding::OUT_RGB, &e.out_rgb),
                    entry(binding::DEBUG_IN, &debug_in),
                    entry(binding::DEBUG_OUT, &out),
                ],
            });
            (bind_group, out, readback)
        })?;
        let (raw, _) =
            self.eval.dispatch(stage.entry(), pipeline, &bind_group, queries, &out, &readback, bytes, None)?;
        Ok(bytemuck::pod_collect_to_vec(&raw))
    }
}
