//! The BTF in a wgpu pipeline of one's own: a [`ForwardMaterial`] bound as group 0, and one's
//! own vertex and fragment shaders, the fragment shader calling `btf_radiance` (the whole
//! query: synthesis, plane fetches, MLP). Draws a full-screen triangle looking straight at the
//! plane, with the view and the light given in the surface's tangent frame by one's own
//! uniform (group 1, binding 1), into an Rgba32Float target, and saves it as a PNG.
//!
//! ```text
//! cargo run --release -p btf-gpu --example forward_material [-- OUT.png [SIDE]]
//! ```
//!
//! The model is freshly initialised (N(0, 1) positional features: the picture shows histogram
//! blending's patches, not a material). `tests/tests/cross/parity_render.rs` runs [`run`].

use std::path::Path;

use btf_core::image::{Image, Tonemap};
use btf_core::model::neural::{NeuralConfig, NeuralModel};
use btf_core::synth::{SynthMethod, SynthOptions, Synthesizer};
use btf_gpu::{AdapterChoice, EvalOptions, ForwardMaterial, Gpu};
use glam::Vec3;
use wgpu::util::DeviceExt;

/// One's own shaders: a full-screen triangle, and a fragment shader that asks the material.
const OWN_WGSL: &str = r"
struct OwnScene {
    // Towards the camera and towards the light, in the surface's tangent frame (z = normal).
    view: vec4<f32>,
    light: vec4<f32>,
    // Example widths across the image.
    uv_scale: vec4<f32>,
}
@group(1) @binding(1) var<uniform> own_scene: OwnScene;

struct OwnVertex {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
}

@vertex
fn own_vs(@builtin(vertex_index) i: u32) -> OwnVertex {
    let p = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    var o: OwnVertex;
    o.clip = vec4<f32>(p * 2.0 - 1.0, 0.0, 1.0);
    o.uv = p;
    return o;
}

@fragment
fn own_fs(v: OwnVertex) -> @location(0) vec4<f32> {
    let uvs = v.uv * own_scene.uv_scale.x;
    let footprint = max(length(dpdxFine(uvs)), length(dpdyFine(uvs)));
    let pos = plane_point_new(vec2<i32>(0, 0), uvs);
    let rgb = btf_radiance(pos, footprint, normalize(own_scene.view.xyz), normalize(own_scene.light.xyz));
    return vec4<f32>(rgb, 1.0);
}
";

/// What [`run`] produced.
pub(crate) struct Report {
    /// The adapter, as [`Gpu::describe`] gives it.
    pub(crate) adapter: String,
    /// The image's mean linear radiance.
    pub(crate) mean: Vec3,
    /// The image's standard deviation of luminance (the patches show).
    pub(crate) std: f32,
}

/// Renders a `side` x `side` image into `out` (PNG).
pub(crate) fn run(out: &Path, side: u32) -> Result<Report, Box<dyn std::error::Error>> {
    let gpu = Gpu::new(AdapterChoice::Software)?;
    let mut model = NeuralModel::new(NeuralConfig::triple_plane(), 32, 32, Vec3::new(0.4, 0.3, 0.25), 7)?;
    model.plane_u_values_mut().iter_mut().for_each(|v| *v *= 10.0);
    let synth = Synthesizer::new(model.plane_u().clone(), SynthOptions::new(SynthMethod::Histogram))?;
    let material = ForwardMaterial::new(&gpu, &model, Some(&synth), EvalOptions::default())?;
    let device = &gpu.device;

    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("own"),
        source: wgpu::ShaderSource::Wgsl(material.shader(OWN_WGSL).source.into()),
    });
    let scene: [[f32; 4]; 3] = [[0.3, 0.2, 0.93, 0.0], [-0.5, 0.3, 0.81, 0.0], [2.0, 0.0, 0.0, 0.0]];
    let scene_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("own.scene"),
        contents: bytemuck::cast_slice(&scene),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let scene_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("own.scene"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 1,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    });
    let scene_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("own.scene"),
        layout: &scene_layout,
        entries: &[wgpu::BindGroupEntry { binding: 1, resource: scene_buffer.as_entire_binding() }],
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("own"),
        bind_group_layouts: &[Some(material.layout()), Some(&scene_layout)],
        immediate_size: 0,
    });
    let format = wgpu::TextureFormat::Rgba32Float;
    let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("own"),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("own_vs"),
            compilation_options: Default::default(),
            buffers: &[],
        },
        primitive: Default::default(),
        depth_stencil: None,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("own_fs"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL })],
        }),
        multiview_mask: None,
        cache: None,
    });
    let target = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("own.target"),
        size: wgpu::Extent3d { width: side, height: side, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    let row_bytes = (side * 16).div_ceil(256) * 256;
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("own.readback"),
        size: (row_bytes * side) as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let view = target.create_view(&Default::default());
    let mut encoder = device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("own"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations { load: wgpu::LoadOp::Clear(wgpu::Color::BLACK), store: wgpu::StoreOp::Store },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, material.bind_group(), &[]);
        pass.set_bind_group(1, &scene_group, &[]);
        pass.draw(0..3, 0..1);
    }
    encoder.copy_texture_to_buffer(
        target.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &readback,
            layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row_bytes), rows_per_image: None },
        },
        wgpu::Extent3d { width: side, height: side, depth_or_array_layers: 1 },
    );
    gpu.queue.submit([encoder.finish()]);
    readback.slice(..).map_async(wgpu::MapMode::Read, |r| r.expect("mapping the readback"));
    device.poll(wgpu::PollType::wait_indefinitely())?;
    let bytes = readback.slice(..).get_mapped_range()?.to_vec();
    let mut pixels = Vec::with_capacity((side * side) as usize);
    for row in bytes.chunks(row_bytes as usize) {
        let texels: &[[f32; 4]] = bytemuck::cast_slice(&row[..(side * 16) as usize]);
        pixels.extend(texels.iter().map(|t| Vec3::new(t[0], t[1], t[2])));
    }
    let img = Image::from_pixels(side, side, pixels)?;
    img.save(out, Tonemap::auto(&img))?;
    let lum: Vec<f32> = img.pixels().iter().map(|p| p.dot(Vec3::new(0.2126, 0.7152, 0.0722))).collect();
    let m = lum.iter().sum::<f32>() / lum.len() as f32;
    let std = (lum.iter().map(|l| (l - m).powi(2)).sum::<f32>() / lum.len() as f32).sqrt();
    Ok(Report { adapter: gpu.describe(), mean: img.mean(), std })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = args.first().map_or("forward_material.png", |s| s.as_str());
    let side = args.get(1).map_or(Ok(256), |s| s.parse())?;
    let r = run(Path::new(out), side)?;
    println!("{}: {out}, mean radiance {:?}, luminance std {:.3}", r.adapter, r.mean, r.std);
    Ok(())
}
