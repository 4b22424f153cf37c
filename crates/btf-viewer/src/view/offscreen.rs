//! `btf view --offscreen`: the window's code without a window. The same [`ViewerApp::ui`] runs
//! in an `egui::Context` each frame; the output is tessellated and drawn by `egui_wgpu::Renderer`
//! into a texture on a device made like eframe's (with btf-gpu's features and limits), so the
//! scene still goes through the paint callback, egui's encoder and the native texture. Screenshot
//! and close commands are served like eframe serves them: a screenshot is this frame's texture,
//! read back. For tests and for machines without a display; a script is required.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use super::app::ViewerApp;

/// The target format (egui's preferred one; the native scene texture has it too).
const FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// The most frames an offscreen run may take (a script that never ends is an error, not a hang).
const MAX_FRAMES: u64 = 20_000;
/// The longest pause between frames when nothing asked for a repaint sooner.
const MAX_IDLE: Duration = Duration::from_millis(100);
/// wgpu's row alignment of texture-to-buffer copies, bytes.
const ROW_ALIGN: u32 = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;

/// A wgpu device like the one eframe creates for the window: the software adapter or the
/// high-performance one, btf-gpu's features and limits (with egui's texture size).
pub(crate) fn render_state(software: bool) -> Result<egui_wgpu::RenderState> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: software,
        compatible_surface: None,
        apply_limit_buckets: false,
    }))
    .map_err(|e| {
        anyhow::anyhow!(
            "no {} GPU adapter ({e}). For the software adapter on Debian, install `mesa-vulkan-drivers libvulkan1`",
            if software { "software" } else { "" }
        )
    })?;
    let info = adapter.get_info();
    if software && info.device_type != wgpu::DeviceType::Cpu {
        bail!("asked for the software adapter, got '{}' ({:?})", info.name, info.device_type);
    }
    let (device, queue) = pollster::block_on(adapter.request_device(&super::device_descriptor(&adapter)))
        .with_context(|| format!("creating a device on '{}'", info.name))?;
    let renderer = egui_wgpu::Renderer::new(&device, FORMAT, egui_wgpu::RendererOptions::default());
    Ok(egui_wgpu::RenderState {
        available_adapters: vec![adapter.clone()],
        adapter,
        instance,
        device,
        queue,
        target_format: FORMAT,
        renderer: Arc::new(egui::mutex::RwLock::new(renderer)),
    })
}

/// Runs `app` for `width` x `height` pixels (1 pixel per point) until its script quits.
pub(crate) fn run(mut app: ViewerApp, rs: egui_wgpu::RenderState, width: u32, height: u32) -> Result<()> {
    let ctx = egui::Context::default();
    let device = &rs.device;
    let target = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("btf.view.offscreen"),
        size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: FORMAT,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    let view = target.create_view(&wgpu::TextureViewDescriptor::default());
    let start = Instant::now();
    for frame in 0..MAX_FRAMES {
        let mut raw = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(width as f32, height as f32))),
            time: Some(start.elapsed().as_secs_f64()),
            max_texture_side: Some(device.limits().max_texture_dimension_2d as usize),
            focused: true,
            ..Default::default()
        };
        raw.viewports.entry(egui::ViewportId::ROOT).or_default().native_pixels_per_point = Some(1.0);
        let mut out = ctx.run_ui(raw, |ui| app.ui(ui));
        let mut textures = std::mem::take(&mut out.textures_delta);
        let jobs = ctx.tessellate(std::mem::take(&mut out.shapes), out.pixels_per_point);
        let screen =
            egui_wgpu::ScreenDescriptor { size_in_pixels: [width, height], pixels_per_point: out.pixels_per_point };
        let mut encoder =
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("btf.view.egui") });
        let extra = {
            let mut r = rs.renderer.write();
            for (id, deltas) in textures.set.drain() {
                for delta in &deltas {
                    r.update_texture(device, &rs.queue, id, delta);
                }
            }
            let extra = r.update_buffers(device, &rs.queue, &mut encoder, &jobs, &screen);
            let mut pass = encoder
                .begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("btf.view.egui"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view: &view,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                            store: wgpu::StoreOp::Store,
                        },
                        depth_slice: None,
                    })],
                    ..Default::default()
                })
                .forget_lifetime();
            r.render(&mut pass, &jobs, &screen);
            drop(pass);
            for id in textures.free.drain() {
                r.free_texture(&id);
            }
            extra
        };
        let commands = out.viewport_output.get(&egui::ViewportId::ROOT).map(|v| v.commands.clone()).unwrap_or_default();
        let shots: Vec<egui::ScreenshotCallback> = commands
            .iter()
            .filter_map(|c| if let egui::ViewportCommand::Screenshot(cb) = c { Some(cb.clone()) } else { None })
            .collect();
        let readback = (!shots.is_empty()).then(|| copy_out(device, &mut encoder, &target, width, height));
        rs.queue.submit(extra.into_iter().chain([encoder.finish()]));
        if let Some(buffer) = readback {
            let image = Arc::new(read_image(device, &buffer, width, height)?);
            for cb in shots {
                cb.complete(image.clone());
            }
        }
        if commands.iter().any(|c| matches!(c, egui::ViewportCommand::Close)) || app.script_finished() {
            eprintln!("btf view --offscreen: {} frames in {:.1} s", frame + 1, start.elapsed().as_secs_f64());
            return Ok(());
        }
        let delay = out.viewport_output.get(&egui::ViewportId::ROOT).map_or(MAX_IDLE, |v| v.repaint_delay);
        std::thread::sleep(delay.min(MAX_IDLE));
    }
    bail!("the script did not finish within {MAX_FRAMES} frames")
}

fn copy_out(
    device: &wgpu::Device,
    encoder: &mut wgpu::CommandEncoder,
    target: &wgpu::Texture,
    w: u32,
    h: u32,
) -> wgpu::Buffer {
    let row = (4 * w).div_ceil(ROW_ALIGN) * ROW_ALIGN;
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("btf.view.screenshot"),
        size: row as u64 * h as u64,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    encoder.copy_texture_to_buffer(
        target.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &buffer,
            layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: Some(h) },
        },
        wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
    );
    buffer
}

fn read_image(device: &wgpu::Device, buffer: &wgpu::Buffer, w: u32, h: u32) -> Result<egui::ColorImage> {
    let slice = buffer.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device.poll(wgpu::PollType::wait_indefinitely()).context("waiting for the screenshot")?;
    rx.recv().context("the screenshot's mapping was dropped")?.context("mapping the screenshot")?;
    let row = ((4 * w).div_ceil(ROW_ALIGN) * ROW_ALIGN) as usize;
    let data = slice.get_mapped_range().map_err(|e| anyhow::anyhow!("reading the screenshot: {e}"))?;
    let mut rgba = Vec::with_capacity(4 * (w * h) as usize);
    for y in 0..h as usize {
        rgba.extend_from_slice(&data[y * row..y * row + 4 * w as usize]);
    }
    drop(data);
    buffer.unmap();
    Ok(egui::ColorImage::from_rgba_unmultiplied([w as usize, h as usize], &rgba))
}
