//! `btf generate` and `btf demo` (the README's main job; its page is written by `crate::report`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use btf_core::formats::samples_file::save_samples;
use btf_core::generate::{Material, ProceduralBtf, generate};
use btf_core::image::Tonemap;
use btf_core::{DirectionSet, Precision, SampleSource};
use clap::Args;

use crate::progress;
use crate::report::{AccuracyRow, Figure, Report, Step};

fn material_help() -> String {
    Material::ALL.iter().map(|m| format!("{} ({})", m.name(), m.description())).collect::<Vec<_>>().join("; ")
}

/// Arguments of `btf generate`.
#[derive(Args)]
#[command(after_help = format!("Materials: {}", material_help()))]
pub(crate) struct GenerateArgs {
    /// Material to generate (see the list below).
    #[arg(long, default_value = "leather")]
    material: String,
    /// Side of the square example in texels.
    #[arg(long, default_value_t = 64)]
    size: u32,
    /// Direction set used for views and lights: ubo151 (UBO2014 dome) or ubo81 (UBO2003 dome).
    #[arg(long, default_value = "ubo81")]
    dirs: String,
    /// Seed of the micro-geometry and albedo fields.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Scalar storage: f16 (half the size) or f32.
    #[arg(long, default_value = "f16", value_parser = ["f16", "f32"])]
    precision: String,
    /// Output samples file (.safetensors).
    #[arg(short, long)]
    output: PathBuf,
}

pub(crate) fn run(a: GenerateArgs) -> Result<()> {
    let material = Material::by_name(&a.material)?;
    let dirs = DirectionSet::by_name(&a.dirs)?;
    let precision = if a.precision == "f32" { Precision::F32 } else { Precision::F16 };
    let src = ProceduralBtf::new(material, a.size, dirs.clone(), dirs, a.seed)?;
    let bytes = btf_core::samples::checked_scalar_count(
        src.views().len(),
        src.lights().len(),
        src.width(),
        src.height(),
        precision,
    )? as u64
        * precision.bytes();
    eprintln!(
        "generating {} {}x{} on {} x {} directions ({:.1} MiB, {:?})",
        material.name(),
        a.size,
        a.size,
        src.views().len(),
        src.lights().len(),
        bytes as f64 / (1 << 20) as f64,
        precision
    );
    let t0 = Instant::now();
    let pb = progress::bar(0, "generate");
    let btf = generate(&src, precision, &progress::callback(&pb))?;
    pb.finish_and_clear();
    save_samples(&btf, &a.output).with_context(|| format!("writing {}", a.output.display()))?;
    eprintln!("wrote {} in {:.1} s", a.output.display(), t0.elapsed().as_secs_f64());
    Ok(())
}

/// Arguments of `btf demo`.
#[derive(Args)]
pub(crate) struct DemoArgs {
    /// Output folder.
    #[arg(short, long, default_value_os_t = crate::default_out_dir().join("demo"))]
    output: PathBuf,
    /// Material of the demo.
    #[arg(long, default_value = "leather")]
    material: String,
    /// Side of the example in texels.
    #[arg(long, default_value_t = 64)]
    size: u32,
    /// Training steps of the Triple Plane model.
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    /// Training steps of each neural model in the speed-accuracy sweep (0 = no sweep).
    #[arg(long, default_value_t = 300)]
    chart_steps: u64,
    /// Linear exposure of the PNG images.
    #[arg(long, default_value_t = 4.0)]
    exposure: f32,
}

/// Side of the sweep's material in the demo (small: the sweep trains eight neural models).
const DEMO_SWEEP_SIZE: u32 = 24;

/// The name of a file under the demo's folder, for the report.
fn rel(p: &std::path::Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// The README's main job: the procedural material, its maps and slices, a Triple Plane trained
/// on it and judged on held-out pairs (on the CPU, and checked on the software GPU adapter),
/// dynamic synthesis of its positional plane, a speed-accuracy sweep, and report.html.
pub(crate) fn demo(a: DemoArgs) -> Result<()> {
    if a.size == 0 || a.size > 1024 {
        bail!("--size must be 1..=1024 texels for the demo, got {}", a.size);
    }
    let t0 = Instant::now();
    let material = Material::by_name(&a.material)?;
    let dirs = DirectionSet::ubo2003();
    let src = ProceduralBtf::new(material, a.size, dirs.clone(), dirs.clone(), 1)?;
    std::fs::create_dir_all(&a.output).with_context(|| format!("creating {}", a.output.display()))?;
    let threads = rayon::current_num_threads();
    let cpu = format!("CPU ({threads} threads)");
    let mut steps: Vec<Step> = Vec::new();
    eprintln!("[cpu] procedural {} {}x{} on the UBO2003 dome", material.name(), a.size, a.size);

    let t_step = Instant::now();
    let tm = Tonemap { exposure: a.exposure };
    let save = |img: &btf_core::image::Image, name: &str| -> Result<PathBuf> {
        let p = a.output.join(name);
        img.save(&p, tm)?;
        Ok(p)
    };
    // Heights are in texels; scale by the relief so the PNG spans black (base) to white (peak).
    let relief = src.relief().max(1e-6);
    let mut height = src.height_map()?;
    height.pixels_mut().iter_mut().for_each(|p| *p /= relief);
    let mut written = vec![save(&height, "height.png")?, save(&src.albedo_map()?, "albedo.png")?];

    // A contact sheet: rows = view polar angle (0, 45, 75 deg), columns = light azimuth at 60 deg.
    let views = [(0.0, 0.0), (45.0, 0.0), (75.0, 0.0)];
    let lights = [(60.0, 0.0), (60.0, 90.0), (60.0, 180.0), (60.0, 270.0), (0.0, 0.0)];
    let pb = progress::bar((views.len() * lights.len()) as u64, "slices");
    let mut rows = Vec::new();
    for &(tv, pv) in &views {
        let mut row: Option<btf_core::image::Image> = None;
        for &(tl, pl) in &lights {
            let v = dirs.nearest(btf_core::Direction::from_spherical_deg(tv, pv)?);
            let l = dirs.nearest(btf_core::Direction::from_spherical_deg(tl, pl)?);
            let mut img = btf_core::image::Image::new(a.size, a.size)?;
            for y in 0..a.size {
                for x in 0..a.size {
                    img.set(x, y, src.sample(v, l, x, y));
                }
            }
            row = Some(match row {
                None => img,
                Some(r) => r.hconcat(&img)?,
            });
            pb.inc(1);
        }
        rows.push(row.expect("invariant: at least one light"));
    }
    pb.finish_and_clear();
    let sheet = rows.iter().skip(1).try_fold(rows[0].clone(), |sheet, row| sheet.vconcat(row))?;
    written.push(save(&sheet, "slices.png")?);
    written.push(save(&sheet, "slices.exr")?);
    for p in &written {
        println!("{}", p.display());
    }
    eprintln!(
        "slices.png: rows view 0/45/75 deg, columns light azimuth 0/90/180/270 at 60 deg and light at the normal."
    );
    steps.push(Step {
        name: "procedural material: maps and slices (evaluated on the fly)".into(),
        device: cpu.clone(),
        seconds: t_step.elapsed().as_secs_f64(),
        files: written.iter().map(|p| rel(p)).collect(),
    });
    let mut figures = vec![
        Figure { file: "height.png".into(), caption: "Height of the micro-geometry (black: base, white: peak).".into() },
        Figure { file: "albedo.png".into(), caption: "Albedo.".into() },
        Figure {
            file: "slices.png".into(),
            caption: "Reference slices: rows view 0 / 45 / 75 deg; columns light at 60 deg from azimuth 0 / 90 / 180 / 270, and at the normal. Shadows move with the light; the grazing view shows parallax.".into(),
        },
    ];

    // Train a Triple Plane on the procedural source (samples drawn on demand, nothing
    // materialised) and compare it with the reference on held-out (view, light) pairs.
    let t_step = Instant::now();
    let model_path = a.output.join("model.safetensors");
    let spec = format!("procedural:{}:{}:ubo81:1", material.name(), a.size);
    crate::cmd_train::train_quiet(&spec, &model_path, a.steps)?;
    let (model, info) = btf_core::model::file::load_model(&model_path)?;
    steps.push(Step {
        name: format!("train the Triple Plane ({} steps)", a.steps),
        device: cpu.clone(),
        seconds: t_step.elapsed().as_secs_f64(),
        files: vec![rel(&model_path)],
    });
    let heldout: Vec<u32> = info.training["heldout_pairs"]
        .as_array()
        .map(|v| v.iter().filter_map(|x| x.as_u64().map(|x| x as u32)).collect())
        .unwrap_or_default();
    let t_step = Instant::now();
    let nl = dirs.len() as u32;
    let mut cmp: Option<btf_core::image::Image> = None;
    let mut accuracy = Vec::new();
    let mut rows_txt = Vec::new();
    let mut slice_queries = Vec::new();
    for &p in heldout.iter().take(3) {
        let (v, l) = ((p / nl) as usize, (p % nl) as usize);
        let (vd, ld) = (dirs.directions()[v], dirs.directions()[l]);
        let (reference, predicted) = btf_core::evaluate::slice_pair(&model, &src, v, l)?;
        for y in 0..a.size {
            for x in 0..a.size {
                let uv = btf_core::model::plane::texel_centre(x, y, a.size, a.size);
                slice_queries.push(btf_core::model::Query::new(btf_core::position::PlanePoint::from_uv(uv), vd, ld));
            }
        }
        // Exposure 1 for FLIP, as `btf eval` and the all-pairs row use (the PNGs use --exposure).
        let m = btf_core::metrics::all(&reference, &predicted, 1.0, Tonemap { exposure: 1.0 })?;
        let what = format!(
            "held-out slice: view {:.1}, {:.1} deg; light {:.1}, {:.1} deg",
            vd.theta().to_degrees(),
            vd.phi().to_degrees(),
            ld.theta().to_degrees(),
            ld.phi().to_degrees()
        );
        rows_txt
            .push(format!("  {what}: PSNR {:.2} dB, DSSIM {:.4}, FLIP {:.4}, L1 {:.4}", m.psnr, m.dssim, m.flip, m.l1));
        accuracy.push(AccuracyRow { what, psnr_db: m.psnr, l1: m.l1, dssim: Some(m.dssim), flip: Some(m.flip) });
        let pair = reference.hconcat(&predicted)?;
        cmp = Some(match cmp {
            None => pair,
            Some(c) => c.vconcat(&pair)?,
        });
    }
    // Every held-out pair, as `btf eval` judges it (the same function).
    let opts = btf_core::evaluate::EvalOptions {
        slices: 3,
        max_samples: 1 << 16,
        tonemap: Tonemap { exposure: 1.0 },
        timing_repeats: 1,
    };
    let all = btf_core::evaluate::evaluate(&model, &src, &heldout, &opts)?;
    // Where the PSNR is lost: one bright pair can hold most of the squared error.
    let worst = all.worst_pairs.first().map_or(String::new(), |w| {
        format!(
            "; the worst pair (view {:.0}/{:.0}, light {:.0}/{:.0} deg) holds {:.0} % of the squared error",
            w.view_deg[0],
            w.view_deg[1],
            w.light_deg[0],
            w.light_deg[1],
            100.0 * w.se_share
        )
    });
    accuracy.insert(
        0,
        AccuracyRow {
            what: format!(
                "all {} held-out pairs ({} samples; DSSIM, FLIP on {} slices at exposure 1{worst})",
                all.heldout_pairs, all.samples, all.slices
            ),
            psnr_db: all.psnr_db,
            l1: all.l1,
            dssim: all.dssim,
            flip: all.flip,
        },
    );
    let mut files = Vec::new();
    if let Some(c) = cmp {
        let p = a.output.join("model-vs-reference.png");
        c.save(&p, tm)?;
        println!("{}", p.display());
        files.push(rel(&p));
        figures.push(Figure {
            file: rel(&p),
            caption: "Held-out (view, light) pairs never trained on: reference (left) and Triple Plane (right).".into(),
        });
    }
    println!("{}", model_path.display());
    steps.push(Step {
        name: "held-out accuracy of the Triple Plane (PSNR, L1, DSSIM, FLIP)".into(),
        device: cpu.clone(),
        seconds: t_step.elapsed().as_secs_f64(),
        files,
    });

    // The same held-out slices on the software GPU adapter: the GPU evaluator against the CPU.
    let t_step = Instant::now();
    let software = btf_gpu::Gpu::new(btf_gpu::AdapterChoice::Software);
    let adapter = match &software {
        Ok(g) => format!("{} (software adapter: its timings are CPU time, never GPU figures)", g.describe()),
        Err(e) => format!("none: {e}"),
    };
    match &software {
        Ok(g) => {
            let name = match btf_gpu::Evaluator::new(g, &model).and_then(|e| e.eval(&slice_queries)) {
                Ok(gpu_rgb) => {
                    let mut cpu_rgb = vec![glam::Vec3::ZERO; slice_queries.len()];
                    btf_core::model::BtfModel::eval_batch(&model, &slice_queries, &mut cpu_rgb);
                    let diff =
                        gpu_rgb.iter().zip(&cpu_rgb).map(|(g, c)| (*g - *c).abs().max_element()).fold(0.0f32, f32::max);
                    eprintln!(
                        "[gpu: {}] {} held-out queries on the GPU evaluator, max |GPU - CPU| {diff:.2e}",
                        g.describe(),
                        slice_queries.len()
                    );
                    format!(
                        "GPU evaluator: the {} held-out slice queries, max |GPU - CPU| = {diff:.2e}",
                        slice_queries.len()
                    )
                }
                Err(e) => {
                    eprintln!("warning: the GPU evaluator failed, the demo goes on without it: {e}");
                    format!("GPU evaluator: failed ({e})")
                }
            };
            steps.push(Step {
                name,
                device: format!("{} (software adapter)", g.describe()),
                seconds: t_step.elapsed().as_secs_f64(),
                files: vec![],
            });
        }
        Err(e) => {
            eprintln!("[gpu] no software adapter, the GPU steps are skipped: {e}");
            steps.push(Step {
                name: format!("GPU evaluator: not run, no software adapter ({e})"),
                device: "none".into(),
                seconds: 0.0,
                files: vec![],
            });
        }
    }

    // Dynamic synthesis of the trained positional plane: rows tiling / hex / histogram, columns
    // UV scale 1, 15 and 45 (example widths across the image), as in the seed's figures.
    let methods = [
        btf_core::synth::SynthMethod::Tiling,
        btf_core::synth::SynthMethod::Hex,
        btf_core::synth::SynthMethod::Histogram,
    ];
    let scales = [1.0f32, 15.0, 45.0];
    let side = 192u32;
    let view = btf_core::Direction::from_spherical_deg(0.0, 0.0)?;
    let light = btf_core::Direction::from_spherical_deg(50.0, 30.0)?;
    let mut sheet = btf_core::image::Image::new(side * scales.len() as u32, side * methods.len() as u32)?;
    let t_synth = Instant::now();
    let pb = progress::bar((methods.len() * scales.len()) as u64, "synthesis");
    for (r, &method) in methods.iter().enumerate() {
        let synth =
            btf_core::synth::Synthesizer::new(model.plane_u.clone(), btf_core::synth::SynthOptions::new(method))?;
        for (c, &scale) in scales.iter().enumerate() {
            let window = btf_core::synth::Window::new(btf_core::position::PlanePoint::ORIGIN, scale, side, side)?;
            let img = crate::cmd_synth::render(&model, &synth, &window, view, light)?;
            for y in 0..side {
                for x in 0..side {
                    sheet.set(c as u32 * side + x, r as u32 * side + y, img.get(x, y));
                }
            }
            pb.inc(1);
        }
    }
    pb.finish_and_clear();
    let p = a.output.join("synthesis.png");
    sheet.save(&p, tm)?;
    sheet.save(&a.output.join("synthesis.exr"), tm)?;
    println!("{}", p.display());
    let n_synth = (methods.len() * scales.len()) as u32 * side * side;
    eprintln!(
        "[cpu] synthesis.png: rows tiling / hex / histogram, columns UV scale 1 / 15 / 45 ({n_synth} queries in {:.1} s)",
        t_synth.elapsed().as_secs_f64()
    );
    steps.push(Step {
        name: format!("dynamic synthesis of the trained f_U, {n_synth} full BTF queries"),
        device: cpu.clone(),
        seconds: t_synth.elapsed().as_secs_f64(),
        files: vec!["synthesis.png".into(), "synthesis.exr".into()],
    });
    figures.push(Figure {
        file: "synthesis.png".into(),
        caption: "The trained Triple Plane's positional plane synthesized on the infinite plane (view at the normal, light 50 deg): rows tiling, hex-tiling, histogram-preserving blending; columns UV scale 1, 15 and 45 example widths across.".into(),
    });

    // A small speed-accuracy sweep (`btf chart` on a smaller material, fewer steps).
    let chart_dir = a.output.join("chart");
    let (chart, chart_note) = if a.chart_steps == 0 {
        (None, "The sweep was not run (--chart-steps 0); `btf chart` runs it on its own.".to_string())
    } else {
        let t_step = Instant::now();
        let mut cfg = crate::cmd_chart::SweepConfig::quick(material);
        cfg.mode = "demo";
        cfg.size = a.size.clamp(btf_core::metrics::SSIM_WINDOW as u32, DEMO_SWEEP_SIZE);
        cfg.steps = a.chart_steps;
        cfg.batch = 1 << 13;
        cfg.slices = 3;
        let pb = progress::bar(0, "chart");
        let r = crate::cmd_chart::sweep(&cfg, &pb);
        pb.finish_and_clear();
        let w = crate::cmd_chart::write_outputs(r?, &chart_dir)?;
        for f in &w.files {
            println!("{}", f.display());
        }
        // The report shows chart.json's `png_error` itself.
        if let Some(e) = &w.png_error {
            eprintln!("warning: the demo goes on without charts: {e}");
        }
        steps.push(Step {
            name: format!(
                "speed-accuracy sweep: {} representations and {} synthesis methods on {} {}x{}",
                w.json["points"].as_array().map_or(0, |p| p.iter().filter(|p| p["kind"] == "representation").count()),
                btf_core::synth::SynthMethod::ALL.len(),
                material.name(),
                cfg.size,
                cfg.size
            ),
            device: cpu.clone(),
            seconds: t_step.elapsed().as_secs_f64(),
            files: w.files.iter().map(|f| format!("chart/{}", rel(f))).collect(),
        });
        (Some((w.json, "chart".to_string())), String::new())
    };

    // Plane and sphere under two lights on the software adapter (the seed's Figs. 1, 6, 7, small).
    let (renders, render_note) = match &software {
        Ok(g) => {
            let t_step = Instant::now();
            match gpu_renders(g, &model, &a.output, tm) {
                Ok((figs, note)) => {
                    for f in &figs {
                        println!("{}", a.output.join(&f.file).display());
                    }
                    eprintln!("[gpu: {}] {note}", g.describe());
                    steps.push(Step {
                        name: format!("GPU renders: plane and sphere under two lights, {RENDER_W}x{RENDER_H}"),
                        device: format!("{} (software adapter)", g.describe()),
                        seconds: t_step.elapsed().as_secs_f64(),
                        files: figs.iter().map(|f| f.file.clone()).collect(),
                    });
                    (figs, note)
                }
                Err(e) => {
                    eprintln!("warning: the GPU renders failed, the demo goes on without them: {e:#}");
                    (Vec::new(), format!("The GPU renders failed on {}: {e:#}", g.describe()))
                }
            }
        }
        Err(e) => {
            eprintln!("[gpu] no software adapter: no mesh renders ({e})");
            (Vec::new(), format!("No GPU renders: no software adapter could be opened ({e})."))
        }
    };
    let report = Report {
        title: format!("btf demo: procedural {} {}x{}", material.name(), a.size, a.size),
        intro: format!(
            "Everything on this page was computed by this run of `btf demo` ({:.1} s in all). The material is the built-in procedural {} ({}), on the UBO2003 dome (81 x 81 directions); values are BTF x cos(theta_light), PNGs at exposure {}.",
            t0.elapsed().as_secs_f64(),
            material.name(),
            material.description(),
            a.exposure
        ),
        cpu: crate::cmd_bench::cpu_name(),
        threads,
        kernel: format!("{:?}", btf_core::model::mlp::Kernel::detect()),
        adapter,
        steps,
        figures,
        renders,
        render_note,
        accuracy,
        accuracy_note: format!(
            "The demo's Triple Plane ({} steps) against the procedural reference on (view, light) pairs held out of training, as `btf eval` measures it: PSNR with peak 1 on linear values, DSSIM = (1 - SSIM)/2, LDR-FLIP on the sRGB tonemap at exposure 1.",
            a.steps
        ),
        chart,
        chart_note,
    };
    let report_path = a.output.join("report.html");
    crate::report::write(&report, &report_path)?;
    println!("{}", report_path.display());
    eprintln!("[cpu] Triple Plane vs reference on held-out (view, light) pairs (left: reference, right: model):");
    eprintln!("  all {} held-out pairs: PSNR {:.2} dB, L1 {:.4}{worst}", all.heldout_pairs, all.psnr_db, all.l1);
    for r in rows_txt {
        eprintln!("{r}");
    }
    eprintln!(
        "done in {:.1} s: open {} (images, metrics, the speed-accuracy chart, devices).",
        t0.elapsed().as_secs_f64(),
        report_path.display()
    );
    Ok(())
}

/// Size of the demo's GPU renders (small: the software adapter runs them on the CPU).
const RENDER_W: u32 = 256;
/// See [`RENDER_W`].
const RENDER_H: u32 = 192;

/// Renders a plane and a sphere with the model (f_U synthesized by histogram-preserving
/// blending) under a directional and a point light on `gpu`; writes renders.png (rows plane /
/// sphere, columns the two lights) and returns its figure and a one-line note.
fn gpu_renders(
    gpu: &btf_gpu::Gpu,
    model: &btf_core::model::neural::NeuralModel,
    out: &std::path::Path,
    tm: Tonemap,
) -> Result<(Vec<Figure>, String)> {
    use btf_core::render::{Camera, Light, Mesh, RenderSettings};
    use glam::Vec3;
    let synth = btf_core::synth::Synthesizer::new(
        model.plane_u.clone(),
        btf_core::synth::SynthOptions::new(btf_core::synth::SynthMethod::Histogram),
    )?;
    let mut renderer = btf_gpu::Renderer::new(gpu, model)?;
    renderer.set_synthesis(Some(&synth))?;
    let lights = [
        ("directional light from azimuth -60, elevation 35 deg", Light::from_angles_deg(-60.0, 35.0, Vec3::splat(1.0))),
        (
            "point light at (1.2, 1.5, 1.2)",
            Light::Point { position: Vec3::new(1.2, 1.5, 1.2), intensity: Vec3::splat(4.0) },
        ),
    ];
    let scenes = [
        ("plane", Mesh::plane(2.0), Camera::orbit(Vec3::ZERO, 2.6, 20.0, 40.0, 40.0), 4.0f32),
        ("sphere", Mesh::sphere(1.0, 64, 32), Camera::orbit(Vec3::ZERO, 3.4, 20.0, 15.0, 40.0), 6.0),
    ];
    let mut sheet: Option<btf_core::image::Image> = None;
    let mut gpu_s = 0.0;
    for (_, mesh, camera, uv_scale) in &scenes {
        renderer.set_mesh(mesh)?;
        let mut row: Option<btf_core::image::Image> = None;
        for (_, light) in &lights {
            let settings = RenderSettings {
                width: RENDER_W,
                height: RENDER_H,
                camera: *camera,
                light: *light,
                uv_scale: *uv_scale,
                exposure: tm.exposure,
            };
            let frame = renderer.render(&settings)?;
            gpu_s += frame.gpu_seconds.unwrap_or(0.0);
            row = Some(match row {
                None => frame.hdr,
                Some(r) => r.hconcat(&frame.hdr)?,
            });
        }
        let row = row.expect("invariant: two lights");
        sheet = Some(match sheet {
            None => row,
            Some(s) => s.vconcat(&row)?,
        });
    }
    let file = "renders.png";
    sheet.expect("invariant: two scenes").save(&out.join(file), tm)?;
    let caption = format!(
        "Rendered on the software adapter ({}, CPU time, not GPU performance), {RENDER_W}x{RENDER_H} each: rows plane (UV scale {}) and sphere (UV scale {}), columns {} and {}; f_U synthesized by histogram-preserving blending.",
        gpu.describe(),
        scenes[0].3,
        scenes[1].3,
        lights[0].0,
        lights[1].0
    );
    let note = format!(
        "renders.png: plane and sphere under two lights on the software adapter ({gpu_s:.2} s by device timestamps)"
    );
    Ok((vec![Figure { file: file.into(), caption }], note))
}
