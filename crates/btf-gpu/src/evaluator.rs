//! The compute evaluator: batches of queries -> RGB with a neural model, on any wgpu adapter.
//!
//! [`Evaluator::new`] packs the model (`btf_core::gpu_layout::GpuNeuralData`), uploads its
//! planes and MLP as storage buffers of f32 and builds the pipeline of the composed shader
//! ([`crate::shaders::eval_shader`], entry `eval_main`, one query per invocation).
//! [`Evaluator::with_synthesis`] does the same with f_U synthesized by a
//! `btf_core::synth::Synthesizer` (its derived data appended to the planes buffer).
//! [`Evaluator::eval`] cuts the batch into chunks of at most [`Evaluator::chunk_len`] queries,
//! and per chunk uploads the queries, dispatches, copies the output to a mappable buffer and
//! reads it back.
//!
//! Why storage buffers and not textures: the exact path weights the 4 texels of every fetch in
//! f32 in the shader (hardware bilinear weights are often 8-bit), so nothing is gained from a
//! sampler, and storage has no format, size or channel-count restrictions (a plane of 8 or 64
//! channels is one array). A hardware-filtered texture path is an optional fast path for later.
//!
//! Every wgpu call runs inside error scopes ([`crate::scoped`]): validation errors, out of
//! memory and a lost device are [`GpuError`]s, never panics. Chunks are processed one after
//! another (upload, dispatch, readback), behind a lock so that `eval` may be called from
//! several threads; rejected for now: double-buffered chunks overlapping upload and compute,
//! which would only matter on real GPUs where readback, not compute, is the bottleneck of this
//! path (a renderer reads nothing back).

use std::sync::{Arc, Mutex};

use btf_core::gpu_layout::{GpuEvalParams, GpuNeural, GpuNeuralData, GpuQuery, GpuSynth};
use btf_core::model::neural::NeuralModel;
use btf_core::model::{PositionalFeatures, Query};
use btf_core::synth::{SynthMethod, Synthesizer};
use glam::Vec3;

use crate::shaders::{self, Composed, EVAL_WORKGROUP_SIZE, PositionalSource, ShaderOptions, binding};
use crate::{Gpu, GpuError, scoped};

/// Queries per dispatch at most (12 MiB of queries, 4 MiB of output).
const MAX_CHUNK: usize = 1 << 18;

/// The result of [`Evaluator::eval_timed`].
#[derive(Clone, Debug, PartialEq)]
pub struct Timed {
    /// One RGB per query.
    pub rgb: Vec<Vec3>,
    /// Seconds the compute passes took on the device by its timestamps (summed over chunks);
    /// `None` when the adapter has no timestamp queries. On a software adapter this is CPU
    /// time of the driver, never a GPU performance figure.
    pub gpu_seconds: Option<f64>,
    /// Dispatches made.
    pub dispatches: usize,
}

pub(crate) struct Timestamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    period_ns: f32,
}

/// A neural model on the GPU, ready to answer batches of queries.
pub struct Evaluator {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) lost: Arc<Mutex<Option<String>>>,
    pub(crate) model: GpuNeural,
    /// The synthesis method's data (zero for [`PositionalSource::Tiled`]).
    synth: GpuSynth,
    pub(crate) options: ShaderOptions,
    pub(crate) params: wgpu::Buffer,
    pub(crate) queries: wgpu::Buffer,
    #[cfg_attr(
        not(feature = "stage-debug"),
        allow(dead_code, reason = "bound once here, rebound by the stage runner")
    )]
    pub(crate) planes: wgpu::Buffer,
    #[cfg_attr(
        not(feature = "stage-debug"),
        allow(dead_code, reason = "bound once here, rebound by the stage runner")
    )]
    pub(crate) mlp_layers: wgpu::Buffer,
    #[cfg_attr(
        not(feature = "stage-debug"),
        allow(dead_code, reason = "bound once here, rebound by the stage runner")
    )]
    pub(crate) mlp_params: wgpu::Buffer,
    pub(crate) out_rgb: wgpu::Buffer,
    readback: wgpu::Buffer,
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    timestamps: Option<Timestamps>,
    chunk: usize,
    /// One batch at a time: the buffers are shared by every call.
    pub(crate) busy: Mutex<()>,
}

/// The shader's f_U source for a synthesis method; `None` for methods without a GPU path yet.
fn positional_source(method: SynthMethod) -> Option<PositionalSource> {
    match method {
        SynthMethod::Tiling => Some(PositionalSource::Tiling),
        SynthMethod::Linear => Some(PositionalSource::Linear),
        SynthMethod::Histogram => Some(PositionalSource::Histogram),
        SynthMethod::Hex | SynthMethod::Quilt => None,
    }
}

/// A bind group layout entry of a compute-only buffer.
fn buffer_entry(binding: u32, ty: wgpu::BufferBindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None },
        count: None,
    }
}

/// The layout of group 0: the evaluator's bindings, plus the debug ones when `debug`.
pub(crate) fn layout_entries(debug: bool) -> Vec<wgpu::BindGroupLayoutEntry> {
    let ro = wgpu::BufferBindingType::Storage { read_only: true };
    let rw = wgpu::BufferBindingType::Storage { read_only: false };
    let mut e = vec![
        buffer_entry(binding::PARAMS, wgpu::BufferBindingType::Uniform),
        buffer_entry(binding::QUERIES, ro),
        buffer_entry(binding::PLANES, ro),
        buffer_entry(binding::MLP_LAYERS, wgpu::BufferBindingType::Uniform),
        buffer_entry(binding::MLP_PARAMS, ro),
        buffer_entry(binding::OUT_RGB, rw),
    ];
    if debug {
        e.push(buffer_entry(binding::DEBUG_IN, ro));
        e.push(buffer_entry(binding::DEBUG_OUT, rw));
    }
    e
}

/// A bind group entry of a whole buffer.
pub(crate) fn entry(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry { binding, resource: buffer.as_entire_binding() }
}

/// Creates the shader module of `composed` and reports its compilation errors with the file
/// and line of `shaders/` they come from.
pub(crate) fn create_module(
    device: &wgpu::Device,
    lost: &Mutex<Option<String>>,
    composed: &Composed,
) -> Result<wgpu::ShaderModule, GpuError> {
    let mut messages = Vec::new();
    let module = scoped(device, lost, composed.label, || {
        let m = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(composed.label),
            source: wgpu::ShaderSource::Wgsl(composed.source.as_str().into()),
        });
        messages = pollster::block_on(m.get_compilation_info()).messages;
        m
    });
    let errors: Vec<String> = messages
        .iter()
        .filter(|m| m.message_type == wgpu::CompilationMessageType::Error)
        .map(|m| match m.location.and_then(|l| composed.locate(l.line_number as usize)) {
            Some((file, line)) => format!("{file}:{line}: {}", m.message),
            None => m.message.clone(),
        })
        .collect();
    if errors.is_empty() {
        module
    } else {
        Err(GpuError::Operation { what: format!("compiling {}", composed.label), why: errors.join("\n") })
    }
}

/// Checks a buffer size against the device's limits.
pub(crate) fn check_size(device: &wgpu::Device, what: &str, bytes: u64, storage: bool) -> Result<(), GpuError> {
    let l = device.limits();
    let too_large = |limit: u64, limit_name| GpuError::TooLarge { what: what.to_string(), bytes, limit, limit_name };
    if bytes > l.max_buffer_size {
        return Err(too_large(l.max_buffer_size, "max_buffer_size"));
    }
    if storage && bytes > l.max_storage_buffer_binding_size {
        return Err(too_large(l.max_storage_buffer_binding_size, "max_storage_buffer_binding_size"));
    }
    Ok(())
}

impl Evaluator {
    /// Uploads `model` (Triple Plane or NeuMIP-like) and builds the pipeline.
    ///
    /// Errors: a model that fails its checks or is not neural, planes or weights larger than
    /// the device's buffer limits, and any wgpu error while creating the objects.
    pub fn new(gpu: &Gpu, model: &NeuralModel) -> Result<Self, GpuError> {
        Self::build(gpu, model, None)
    }

    /// Uploads `model` with f_U synthesized by `synth` instead of the plain tiled plane: the
    /// GPU twin of `model.eval_batch_with(synth, ..)`. The synthesizer's example replaces the
    /// model's f_U (as on the CPU).
    ///
    /// Supported methods: [`SynthMethod::Tiling`] (the example's pyramid, level of detail from
    /// each query's footprint, either filter), [`SynthMethod::Linear`] and
    /// [`SynthMethod::Histogram`] (triangle grid, patches, LUT and PCA basis in the planes
    /// buffer). Errors: hex-tiling and quilting ([`GpuError::Unsupported`], for now), an
    /// example whose channel count differs from the model's f_U, and the errors of
    /// [`Evaluator::new`].
    pub fn with_synthesis(gpu: &Gpu, model: &NeuralModel, synth: &Synthesizer) -> Result<Self, GpuError> {
        if synth.channels() != model.config.u_channels {
            return Err(GpuError::Unsupported(format!(
                "a {}-channel synthesis example for a model with {} positional channels",
                synth.channels(),
                model.config.u_channels
            )));
        }
        match positional_source(synth.method()) {
            Some(source) => Self::build(gpu, model, Some((synth, source))),
            None => Err(GpuError::Unsupported(format!(
                "synthesis method {} (GPU: tiling, linear and histogram so far)",
                synth.method()
            ))),
        }
    }

    fn build(
        gpu: &Gpu,
        model: &NeuralModel,
        synth: Option<(&Synthesizer, PositionalSource)>,
    ) -> Result<Self, GpuError> {
        let mut data = GpuNeuralData::from_model(model)?;
        let mut options = ShaderOptions::for_width(data.max_width)?;
        let mut synth_data = GpuSynth::default();
        if let Some((synth, source)) = synth {
            synth_data = GpuSynth::pack(synth, &mut data.planes)?;
            options.positional = source;
        }
        let device = gpu.device.clone();
        let lost = gpu.lost.clone();
        let f32_bytes = |v: &[f32]| std::mem::size_of_val(v) as u64;
        check_size(&device, "the feature planes", f32_bytes(&data.planes), true)?;
        check_size(&device, "the MLP parameters", f32_bytes(&data.mlp_params), true)?;
        let chunk = MAX_CHUNK
            .min(device.limits().max_storage_buffer_binding_size as usize / size_of::<GpuQuery>())
            .min(device.limits().max_compute_workgroups_per_dimension as usize * EVAL_WORKGROUP_SIZE as usize)
            .max(EVAL_WORKGROUP_SIZE as usize);
        let composed = shaders::eval_shader(options);
        let module = create_module(&device, &lost, &composed)?;
        let what = "btf.eval: creating buffers and pipeline";
        let built = scoped(&device, &lost, what, || {
            use wgpu::util::DeviceExt;
            use wgpu::{BufferUsages as U, util::BufferInitDescriptor};
            let init = |label, contents: &[u8], usage| {
                device.create_buffer_init(&BufferInitDescriptor { label: Some(label), contents, usage })
            };
            let empty = |label, size: u64, usage| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage,
                    mapped_at_creation: false,
                })
            };
            let params = empty("btf.eval.params", size_of::<GpuEvalParams>() as u64, U::UNIFORM | U::COPY_DST);
            let queries = empty("btf.eval.queries", (chunk * size_of::<GpuQuery>()) as u64, U::STORAGE | U::COPY_DST);
            let planes = init("btf.eval.planes", bytemuck::cast_slice(&data.planes), U::STORAGE);
            let mlp_layers = init("btf.eval.mlp_layers", bytemuck::bytes_of(&data.layers), U::UNIFORM);
            let mlp_params = init("btf.eval.mlp_params", bytemuck::cast_slice(&data.mlp_params), U::STORAGE);
            let out_bytes = (chunk * 16) as u64;
            let out_rgb = empty("btf.eval.out_rgb", out_bytes, U::STORAGE | U::COPY_SRC);
            let readback = empty("btf.eval.readback", out_bytes, U::MAP_READ | U::COPY_DST);
            let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("btf.eval"),
                entries: &layout_entries(false),
            });
            let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("btf.eval"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("btf.eval"),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some("eval_main"),
                compilation_options: Default::default(),
                cache: None,
            });
            let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("btf.eval"),
                layout: &layout,
                entries: &[
                    entry(binding::PARAMS, &params),
                    entry(binding::QUERIES, &queries),
                    entry(binding::PLANES, &planes),
                    entry(binding::MLP_LAYERS, &mlp_layers),
                    entry(binding::MLP_PARAMS, &mlp_params),
                    entry(binding::OUT_RGB, &out_rgb),
                ],
            });
            let timestamps = gpu.has_timestamps().then(|| Timestamps {
                set: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("btf.eval.timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: 2,
                }),
                resolve: empty("btf.eval.timestamps.resolve", 16, U::QUERY_RESOLVE | U::COPY_SRC),
                readback: empty("btf.eval.timestamps.readback", 16, U::MAP_READ | U::COPY_DST),
                period_ns: gpu.queue.get_timestamp_period(),
            });
            (params, queries, planes, mlp_layers, mlp_params, out_rgb, readback, pipeline, bind_group, timestamps)
        })?;
        let (params, queries, planes, mlp_layers, mlp_params, out_rgb, readback, pipeline, bind_group, timestamps) =
            built;
        Ok(Self {
            device,
            queue: gpu.queue.clone(),
            lost,
            model: data.model,
            synth: synth_data,
            options,
            params,
            queries,
            planes,
            mlp_layers,
            mlp_params,
            out_rgb,
            readback,
            pipeline,
            bind_group,
            timestamps,
            chunk,
            busy: Mutex::new(()),
        })
    }

    /// Queries per dispatch at most.
    pub fn chunk_len(&self) -> usize {
        self.chunk
    }

    /// The options the shader was composed with.
    pub fn shader_options(&self) -> ShaderOptions {
        self.options
    }

    /// Evaluates `queries` (any number; an empty batch gives an empty result).
    pub fn eval(&self, queries: &[Query]) -> Result<Vec<Vec3>, GpuError> {
        Ok(self.run(queries, false)?.rgb)
    }

    /// [`Evaluator::eval`] that also reads the device's timestamps around each compute pass
    /// (when the adapter has them): for `btf bench --gpu`.
    pub fn eval_timed(&self, queries: &[Query]) -> Result<Timed, GpuError> {
        self.run(queries, true)
    }

    fn run(&self, queries: &[Query], timed: bool) -> Result<Timed, GpuError> {
        let _busy = self.busy.lock().map_err(|_| GpuError::Operation {
            what: "btf.eval".into(),
            why: "an earlier call panicked while holding the evaluator".into(),
        })?;
        let mut rgb = Vec::with_capacity(queries.len());
        let timestamps = self.timestamps.as_ref().filter(|_| timed);
        let mut ticks = 0u64;
        let mut dispatches = 0;
        for chunk in queries.chunks(self.chunk) {
            let gq: Vec<GpuQuery> = chunk.iter().map(GpuQuery::from).collect();
            let (bytes, t) = self.dispatch(
                "btf.eval",
                &self.pipeline,
                &self.bind_group,
                &gq,
                &self.out_rgb,
                &self.readback,
                (gq.len() * 16) as u64,
                timestamps,
            )?;
            ticks += t.unwrap_or(0);
            dispatches += 1;
            let out: Vec<[f32; 4]> = bytemuck::pod_collect_to_vec(&bytes);
            rgb.extend(out.iter().map(|v| Vec3::new(v[0], v[1], v[2])));
        }
        let gpu_seconds = timestamps.map(|t| ticks as f64 * t.period_ns as f64 * 1e-9);
        Ok(Timed { rgb, gpu_seconds, dispatches })
    }

    /// One dispatch over `queries` (at most one chunk) with `pipeline` and `bind_group`, then
    /// `bytes` of `src` copied to `readback` and returned, and the pass's duration in timestamp
    /// ticks when `timestamps` is given. The caller holds `busy`.
    #[allow(clippy::too_many_arguments, reason = "one internal helper for the evaluator and the stage tests")]
    pub(crate) fn dispatch(
        &self,
        what: &str,
        pipeline: &wgpu::ComputePipeline,
        bind_group: &wgpu::BindGroup,
        queries: &[GpuQuery],
        src: &wgpu::Buffer,
        readback: &wgpu::Buffer,
        bytes: u64,
        timestamps: Option<&Timestamps>,
    ) -> Result<(Vec<u8>, Option<u64>), GpuError> {
        debug_assert!(queries.len() <= self.chunk, "invariant: callers cut batches into chunks");
        if queries.is_empty() || bytes == 0 {
            return Ok((Vec::new(), timestamps.map(|_| 0)));
        }
        let (device, queue) = (&self.device, &self.queue);
        let (tx, rx) = std::sync::mpsc::channel();
        let (ttx, trx) = std::sync::mpsc::channel();
        scoped(device, &self.lost, what, || {
            queue.write_buffer(&self.queries, 0, bytemuck::cast_slice(queries));
            let params = GpuEvalParams {
                n_queries: queries.len() as u32,
                model: self.model,
                synth: self.synth,
                ..Default::default()
            };
            queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
            let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(what) });
            {
                let timestamp_writes = timestamps.map(|t| wgpu::ComputePassTimestampWrites {
                    query_set: &t.set,
                    beginning_of_pass_write_index: Some(0),
                    end_of_pass_write_index: Some(1),
                });
                let mut pass =
                    enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(what), timestamp_writes });
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, bind_group, &[]);
                pass.dispatch_workgroups((queries.len() as u32).div_ceil(EVAL_WORKGROUP_SIZE), 1, 1);
            }
            enc.copy_buffer_to_buffer(src, 0, readback, 0, bytes);
            if let Some(t) = timestamps {
                enc.resolve_query_set(&t.set, 0..2, &t.resolve, 0);
                enc.copy_buffer_to_buffer(&t.resolve, 0, &t.readback, 0, 16);
            }
            queue.submit([enc.finish()]);
            readback.slice(..bytes).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
            if let Some(t) = timestamps {
                t.readback.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                    let _ = ttx.send(r);
                });
            }
        })?;
        let fail = |why: String| match crate::lost_reason(&self.lost) {
            Some(lost) => GpuError::DeviceLost { what: what.to_string(), why: lost },
            None => GpuError::Operation { what: what.to_string(), why },
        };
        device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| fail(e.to_string()))?;
        let read = |buffer: &wgpu::Buffer, rx: std::sync::mpsc::Receiver<Result<(), wgpu::BufferAsyncError>>, n| {
            rx.recv()
                .map_err(|_| fail("the map callback never ran".into()))?
                .map_err(|e| fail(format!("mapping the readback buffer: {e}")))?;
            let data = scoped(device, &self.lost, what, || {
                let slice = buffer.slice(..n);
                let data = slice.get_mapped_range().map(|v| v.to_vec());
                buffer.unmap();
                data
            })?;
            data.map_err(|e| fail(format!("reading the readback buffer: {e}")))
        };
        let out = read(readback, rx, bytes)?;
        let ticks = match timestamps {
            Some(t) => {
                let raw = read(&t.readback, trx, 16)?;
                let v: Vec<u64> = bytemuck::pod_collect_to_vec(&raw);
                Some(v[1].saturating_sub(v[0]))
            }
            None => None,
        };
        Ok((out, ticks))
    }
}
