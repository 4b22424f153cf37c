//! `btf view [MODEL]`: the interactive viewer (eframe on wgpu).
//!
//! - [`state`]: what the user controls, as plain data; [`script`]: `--script FILE` commands
//!   that change it like the widgets do.
//! - [`model`]: model files, the built-in demo material (trained on first use, cached) and the
//!   measured reference of a model.
//! - [`scene`]: btf-gpu's renderer on eframe's device, drawn through an egui_wgpu callback.
//! - [`app`]: the window (panels, views, the script runner); [`offscreen`]: the same window
//!   code without a window, for tests.
//!
//! Wiring only: shading is btf-gpu's, synthesis, principal components, slices, heat maps and
//! metrics are btf-core's (`btf_core::visualize`).

mod app;
mod model;
mod offscreen;
mod scene;
mod script;
mod state;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result, bail};
use clap::Args;

/// The smallest window (and offscreen) side, pixels.
const MIN_SIDE: u32 = 64;
/// egui's own need for texture sides (large surfaces, font atlas), pixels.
const EGUI_TEXTURE_SIDE: u32 = 8192;

/// Arguments of `btf view`.
#[derive(Args)]
pub(crate) struct ViewArgs {
    /// A model file (.safetensors, Triple Plane or NeuMIP-like). Without one: the built-in demo
    /// material, trained on first use (the training of `btf demo`) and cached.
    model: Option<PathBuf>,
    /// Run the commands of FILE (method, uv-scale, light, camera, scene, mode, open, drop,
    /// screenshot, save-frame, wait-frames, expect-message, quit; see `btf view --help-script`).
    #[arg(long)]
    script: Option<PathBuf>,
    /// Print the script language and exit.
    #[arg(long)]
    help_script: bool,
    /// Without a window: run the window's code offscreen (needs --script).
    #[arg(long)]
    offscreen: bool,
    /// Use the software adapter (Mesa lavapipe) even when a GPU exists.
    #[arg(long)]
    software: bool,
    /// Window size in pixels, WxH.
    #[arg(long, default_value = "1280x800", value_parser = parse_size)]
    size: (u32, u32),
    /// Side of the demo material, texels.
    #[arg(long, default_value_t = 64)]
    demo_size: u32,
    /// Training steps of the demo material.
    #[arg(long, default_value_t = 2000)]
    demo_steps: u64,
    /// Cache folder of the demo material (default $XDG_CACHE_HOME/btf or ~/.cache/btf).
    #[arg(long)]
    cache_dir: Option<PathBuf>,
    /// Folder of the screenshot buttons' files.
    #[arg(long, default_value_os_t = crate::default_out_dir().join("view"))]
    out_dir: PathBuf,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("'{s}': expected WxH, e.g. 1280x800"))?;
    let p = |v: &str| v.trim().parse::<u32>().map_err(|_| format!("'{v}' is not a size in pixels"));
    let (w, h) = (p(w)?, p(h)?);
    if w < MIN_SIDE || h < MIN_SIDE || w > EGUI_TEXTURE_SIDE || h > EGUI_TEXTURE_SIDE {
        return Err(format!("{w}x{h}: each side must be {MIN_SIDE}..={EGUI_TEXTURE_SIDE}"));
    }
    Ok((w, h))
}

/// The device eframe (and the offscreen runner) create: btf-gpu's features and limits, with
/// egui's texture side.
fn device_descriptor(adapter: &wgpu::Adapter) -> wgpu::DeviceDescriptor<'static> {
    let mut limits = btf_gpu::required_limits(adapter);
    limits.max_texture_dimension_2d =
        limits.max_texture_dimension_2d.max(EGUI_TEXTURE_SIDE.min(adapter.limits().max_texture_dimension_2d));
    wgpu::DeviceDescriptor {
        label: Some("btf.view.device"),
        required_features: btf_gpu::required_features(adapter),
        required_limits: limits,
        ..Default::default()
    }
}

/// Runs `btf view`.
pub(crate) fn run(a: ViewArgs) -> Result<()> {
    if a.help_script {
        return crate::print_stdout(script::HELP);
    }
    if a.demo_size < 8 || a.demo_size > 1024 {
        bail!("--demo-size must be 8..=1024 texels, got {}", a.demo_size);
    }
    if a.demo_steps == 0 {
        bail!("--demo-steps must be at least 1");
    }
    let script = a.script.as_deref().map(script::Script::load).transpose()?;
    if a.offscreen && script.is_none() {
        bail!("--offscreen needs --script FILE (there is nobody to click)");
    }
    let outcome = Arc::new(Mutex::new(None));
    let options = app::ViewOptions {
        model: a.model.clone(),
        demo: btf_core::demo::DemoConfig { size: a.demo_size, steps: a.demo_steps, ..Default::default() },
        cache_dir: a.cache_dir.clone(),
        script,
        out_dir: a.out_dir.clone(),
        outcome: outcome.clone(),
    };
    let (w, h) = a.size;
    if a.offscreen {
        let rs = offscreen::render_state(a.software)?;
        let info = rs.adapter.get_info();
        eprintln!("[gpu] btf view --offscreen on {} ({:?}, {:?})", info.name, info.backend, info.device_type);
        let app = app::ViewerApp::new(rs.clone(), options);
        offscreen::run(app, rs, w, h)?;
    } else {
        run_window(options, a.software, w, h)?;
    }
    if let Some(e) = outcome.lock().ok().and_then(|o| o.clone()) {
        bail!("the script failed: {e}");
    }
    Ok(())
}

fn run_window(options: app::ViewOptions, software: bool, w: u32, h: u32) -> Result<()> {
    let mut setup = egui_wgpu::WgpuSetupCreateNew::without_display_handle();
    setup.device_descriptor = Arc::new(device_descriptor);
    if software {
        setup.native_adapter_selector =
            Some(Arc::new(|adapters: &[wgpu::Adapter], _surface: Option<&wgpu::Surface<'_>>| {
                adapters
                    .iter()
                    .find(|a| a.get_info().device_type == wgpu::DeviceType::Cpu)
                    .cloned()
                    .ok_or_else(|| "no software (CPU) adapter: install `mesa-vulkan-drivers libvulkan1`".to_string())
            }));
    }
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("btf view")
            .with_inner_size([w as f32, h as f32])
            .with_drag_and_drop(true),
        renderer: eframe::Renderer::Wgpu,
        wgpu_options: egui_wgpu::WgpuConfiguration {
            wgpu_setup: egui_wgpu::WgpuSetup::CreateNew(setup),
            ..Default::default()
        },
        ..Default::default()
    };
    eframe::run_native(
        "btf view",
        native,
        Box::new(move |cc| {
            let rs = cc.wgpu_render_state.clone().ok_or("eframe started without a wgpu device")?;
            let info = rs.adapter.get_info();
            eprintln!("[gpu] btf view on {} ({:?}, {:?})", info.name, info.backend, info.device_type);
            Ok(Box::new(app::ViewerApp::new(rs, options)))
        }),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))
    .context(
        "opening the window (needs X11 and a GPU adapter; the software one is Mesa's lavapipe, \
         `mesa-vulkan-drivers libvulkan1`; without a display: `xvfb-run -a btf view`, or --offscreen)",
    )
}
