//! `btf demo`: the README's main job. Each step is a library function (`btf_core::demo`,
//! `btf_gpu::demo`, the training job, the sweep); this file runs them in order, writes their
//! files and the report (`crate::report`), and says on which device each ran.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use btf_core::DirectionSet;
use btf_core::bench::Machine;
use btf_core::demo::{
    DemoConfig, HeldoutComparison, SHEET_EXAMPLES, SHEET_METHODS, SHEET_ZOOM_EXAMPLES, heldout_comparison,
};
use btf_core::direction::Direction;
use btf_core::evaluate::{Accuracy, EvalOptions, evaluate};
use btf_core::generate::{Material, ProceduralBtf};
use btf_core::image::{Image, Tonemap};
use btf_core::model::file::load_model;
use btf_core::model::job::{JobEvent, ModelChoice, TrainJob, TrainOverrides};
use btf_core::model::neural::NeuralModel;
use btf_core::sweep::{GpuProbe, SweepConfig};
use clap::Args;

use crate::args::parse_exposure;
use crate::progress;
use crate::report::{AccuracyRow, Figure, Report, Step};

/// Arguments of `btf demo`.
#[derive(Args)]
#[command(after_help = "\
Writes into the output folder (created when missing): the material's maps and reference slices, \
the trained model, held-out comparisons, the synthesis sheet, GPU renders on the software \
adapter, the speed-accuracy chart, and report.html, which shows them all with the device each \
step ran on.")]
pub(crate) struct DemoArgs {
    /// Output folder; created when missing.
    #[arg(short, long, default_value_os_t = crate::default_out_dir().join("demo"))]
    output: PathBuf,
    /// Material of the demo.
    #[arg(long, value_enum, default_value_t = Material::Leather)]
    material: Material,
    /// Side of the example in texels, 1..=1024.
    #[arg(long, default_value_t = 128)]
    size: u32,
    /// Training steps of the Triple Plane model.
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    /// Training steps of each neural model in the speed-accuracy sweep (0 = no sweep).
    #[arg(long, default_value_t = 300)]
    chart_steps: u64,
    /// Linear exposure of the PNG images, > 0 [default: automatic per image, the 99th
    /// percentile of the lit pixels' luminance at linear 0.9].
    #[arg(long, value_parser = parse_exposure)]
    exposure: Option<f32>,
}

/// The name of a file under the demo's folder, for the report.
fn rel(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Runs the demo's steps in order, recording each for the report.
struct Demo {
    out: PathBuf,
    /// The exposure asked for; `None`: each image's own ([`Tonemap::auto`]).
    exposure: Option<f32>,
    cpu: String,
    steps: Vec<Step>,
}

impl Demo {
    /// Saves `img` as `name` in the output folder (PNG at the demo's exposure or its own
    /// automatic one, or EXR) and prints its path.
    fn save(&self, img: &Image, name: &str) -> Result<String> {
        let p = self.out.join(name);
        img.save(&p, Tonemap::given_or_auto(self.exposure, img)?)?;
        println!("{}", p.display());
        Ok(rel(&p))
    }

    fn step(&mut self, name: impl Into<String>, device: impl Into<String>, t0: Instant, files: Vec<String>) {
        self.steps.push(Step { name: name.into(), device: device.into(), seconds: t0.elapsed().as_secs_f64(), files });
    }
}

pub(crate) fn run(a: DemoArgs) -> Result<()> {
    let cfg = DemoConfig { material: a.material, size: a.size, steps: a.steps, seed: 1 };
    cfg.validate()?;
    let t0 = Instant::now();
    btf_core::fs::create_output_dir(&a.output)?;
    let threads = rayon::current_num_threads();
    let mut demo = Demo {
        out: a.output.clone(),
        exposure: a.exposure,
        cpu: format!("CPU ({threads} threads)"),
        steps: Vec::new(),
    };
    let material = cfg.material;
    eprintln!("[cpu] procedural {} {}x{} on the UBO2003 dome", material.name(), cfg.size, cfg.size);

    // 1. The material's maps and slices, evaluated on the fly.
    let t_step = Instant::now();
    let dirs = DirectionSet::dome(btf_core::demo::DEMO_DOME);
    let src = ProceduralBtf::new(material, cfg.size, dirs.clone(), dirs.clone(), cfg.seed)?;
    let pb = progress::bar(15, "slices");
    let sheets = btf_core::demo::material_sheets(&src, &mut || pb.inc(1));
    pb.finish_and_clear();
    let sheets = sheets?;
    let files = vec![
        demo.save(&sheets.height, "height.png")?,
        demo.save(&sheets.albedo, "albedo.png")?,
        demo.save(&sheets.slices, "slices.png")?,
        demo.save(&sheets.slices, "slices.exr")?,
    ];
    eprintln!(
        "slices.png: rows view 0/45/75 deg, columns light azimuth 0/90/180/270 at 60 deg and light at the normal."
    );
    let cpu = demo.cpu.clone();
    demo.step("procedural material: maps and slices (evaluated on the fly)", &cpu, t_step, files);
    let mut figures = vec![
        Figure { file: "height.png".into(), caption: "Height of the micro-geometry (black: base, white: peak).".into() },
        Figure { file: "albedo.png".into(), caption: "Albedo.".into() },
        Figure {
            file: "slices.png".into(),
            caption: "Reference slices: rows view 0 / 45 / 75 deg; columns light at 60 deg from azimuth 0 / 90 / 180 / 270, and at the normal. Shadows move with the light; the grazing view shows parallax.".into(),
        },
    ];

    // 2. Train the Triple Plane on the procedural source (samples drawn on demand).
    let t_step = Instant::now();
    let model_path = a.output.join("model.safetensors");
    let model = train(&cfg, &model_path)?;
    println!("{}", model_path.display());
    demo.step(format!("train the Triple Plane ({} steps)", cfg.steps), &cpu, t_step, vec![rel(&model_path)]);
    let (model, info) = model;

    // 3. Held-out pairs: three slices side by side, and every pair as `btf eval` judges it.
    let t_step = Instant::now();
    let heldout = info.training.heldout_pairs.clone();
    let comparison = heldout_comparison(&model, &src, &heldout, 3)?;
    let opts = EvalOptions {
        slices: 3,
        max_samples: 1 << 16,
        tonemap: Tonemap::default(),
        timing_repeats: 1,
        pole_rings: true,
    };
    let all = evaluate(&model, &src, &heldout, &opts)?;
    let file = demo.save(&comparison.sheet, "model-vs-reference.png")?;
    figures.push(Figure {
        file: file.clone(),
        caption: "Held-out (view, light) pairs never trained on: reference (left) and Triple Plane (right).".into(),
    });
    demo.step("held-out accuracy of the Triple Plane (PSNR, L1, DSSIM, FLIP)", &cpu, t_step, vec![file]);
    let (accuracy, rows_txt) = accuracy_rows(&all, &comparison);

    // 4. The same held-out slices on the software GPU adapter: the evaluator against the CPU.
    let t_step = Instant::now();
    let software = btf_gpu::Gpu::new(btf_gpu::AdapterChoice::Software);
    let adapter = match &software {
        Ok(g) => format!("{} (software adapter: its timings are CPU time, never GPU figures)", g.describe()),
        Err(e) => format!("none: {e}"),
    };
    match &software {
        Ok(g) => {
            let name = match btf_gpu::demo::evaluator_check(g, &model, &comparison.queries) {
                Ok(diff) => {
                    eprintln!(
                        "[gpu: {}] {} held-out queries on the GPU evaluator, max |GPU - CPU| {diff:.2e}",
                        g.describe(),
                        comparison.queries.len()
                    );
                    format!(
                        "GPU evaluator: the {} held-out slice queries, max |GPU - CPU| = {diff:.2e}",
                        comparison.queries.len()
                    )
                }
                Err(e) => {
                    eprintln!("warning: the GPU evaluator failed, the demo goes on without it: {e}");
                    format!("GPU evaluator: failed ({e})")
                }
            };
            demo.step(name, format!("{} (software adapter)", g.describe()), t_step, vec![]);
        }
        Err(e) => {
            eprintln!("[gpu] no software adapter, the GPU steps are skipped: {e}");
            demo.step(format!("GPU evaluator: not run, no software adapter ({e})"), "none", t_step, vec![]);
        }
    }

    // 5. Dynamic synthesis of the trained positional plane.
    let t_synth = Instant::now();
    let view = Direction::from_spherical_deg(0.0, 0.0)?;
    let light = Direction::from_spherical_deg(50.0, 30.0)?;
    let pb = progress::bar((SHEET_METHODS.len() * 2) as u64, "synthesis");
    let sheet = btf_core::demo::synthesis_sheet(&model, view, light, &mut || pb.inc(1));
    pb.finish_and_clear();
    let sheet = sheet?;
    // PNG only: the sheet's EXR would take 76 MB at the default 128^2.
    let files = vec![demo.save(&sheet, "synthesis.png")?];
    let n_synth = (sheet.width() * sheet.height()) as u64;
    eprintln!(
        "[cpu] synthesis.png: columns tiling / hex / histogram / structure, {SHEET_EXAMPLES} x {SHEET_EXAMPLES} example widths on top, their corner's {SHEET_ZOOM_EXAMPLES} x {SHEET_ZOOM_EXAMPLES} below ({n_synth} queries in {:.1} s)",
        t_synth.elapsed().as_secs_f64()
    );
    demo.step(format!("dynamic synthesis of the trained f_U, {n_synth} full BTF queries"), &cpu, t_synth, files);
    figures.push(Figure {
        file: "synthesis.png".into(),
        caption: format!("The trained Triple Plane's positional plane synthesized on the infinite plane (view at the normal, light 50 deg), columns tiling, hex-tiling, histogram-preserving blending and the structure-preserving blend (offsets drawn from the autocovariance; on a stochastic material such as the demo's leather it finds no layout and blends like histogram blending): on top {SHEET_EXAMPLES} x {SHEET_EXAMPLES} example widths at one texel per pixel (tiling repeats the example on a visible grid; the blends do not), below the top-left {SHEET_ZOOM_EXAMPLES} x {SHEET_ZOOM_EXAMPLES} example widths (outlined in red) magnified, where the blends' seams and contrast show."),
    });

    // 5b. Large renders on the CPU reference: a plane to the horizon and the draped cloth.
    let t_step = Instant::now();
    let large = btf_core::demo::large_renders(&model)?;
    let file = demo.save(&large, "renders-large.png")?;
    let (w, h) = btf_core::demo::LARGE_RENDER_SIZE;
    eprintln!(
        "[cpu] renders-large.png: a plane to the horizon and the draped cloth, {w}x{h} each ({:.1} s)",
        t_step.elapsed().as_secs_f64()
    );
    demo.step(format!("large renders on the CPU ray-cast reference, 2 x {w}x{h}"), &cpu, t_step, vec![file]);
    figures.push(Figure {
        file: "renders-large.png".into(),
        caption: format!("The trained model with histogram-preserving blending on the CPU ray-cast reference, {w} x {h} each: a {:.0}-unit plane receding to the horizon with {:.0} example widths across it under a low light (no repetition over hundreds of example widths; far away the synthesis is prefiltered), and the draped cloth under a grazing light, where the BTF's shadows and parallax show.", btf_core::demo::LARGE_PLANE_SIZE, btf_core::demo::LARGE_PLANE_UV_SCALE),
    });

    // 6. A small speed-accuracy sweep.
    let (chart, chart_note) = if a.chart_steps == 0 {
        (None, "The sweep was not run (--chart-steps 0); `btf chart` runs it on its own.".to_string())
    } else {
        let t_step = Instant::now();
        let sweep = SweepConfig::demo(material, cfg.size, a.chart_steps);
        let pb = progress::bar(0, "chart");
        let r = btf_core::sweep::run(&sweep, &GpuProbe::none("not probed in the demo"), &mut progress::steps(&pb));
        pb.finish_and_clear();
        let w = crate::chart_draw::write_outputs(r?, &a.output.join("chart"))?;
        for f in &w.files {
            println!("{}", f.display());
        }
        // The report shows the chart's `png_error` itself.
        if let Some(e) = &w.report.png_error {
            eprintln!("warning: the demo goes on without charts: {e}");
        }
        let n_repr = w.report.points_of(btf_core::sweep::PointKind::Representation).count();
        demo.step(
            format!(
                "speed-accuracy sweep: {n_repr} representations and {} synthesis methods on {} {}x{}",
                btf_core::synth::SynthMethod::ALL.len(),
                material.name(),
                sweep.size,
                sweep.size
            ),
            &cpu,
            t_step,
            w.files.iter().map(|f| format!("chart/{}", rel(f))).collect(),
        );
        (Some((w.report, "chart".to_string())), String::new())
    };

    // 7. Plane and sphere under two lights on the software adapter.
    let (renders, render_note) = match &software {
        Ok(g) => {
            let t_step = Instant::now();
            match btf_gpu::demo::renders(g, &model, a.exposure.unwrap_or(1.0)) {
                Ok(sheet) => {
                    let file = demo.save(&sheet.hdr, "renders.png")?;
                    let note = format!(
                        "renders.png: plane and sphere under two lights on the software adapter ({:.2} s by device timestamps)",
                        sheet.gpu_seconds
                    );
                    eprintln!("[gpu: {}] {note}", g.describe());
                    let (w, h) = btf_gpu::demo::RENDER_SIZE;
                    demo.step(
                        format!("GPU renders: plane and sphere under two lights, {w}x{h}"),
                        format!("{} (software adapter)", g.describe()),
                        t_step,
                        vec![file.clone()],
                    );
                    (vec![Figure { file, caption: render_caption(g) }], note)
                }
                Err(e) => {
                    eprintln!("warning: the GPU renders failed, the demo goes on without them: {e}");
                    (Vec::new(), format!("The GPU renders failed on {}: {e}", g.describe()))
                }
            }
        }
        Err(e) => {
            eprintln!("[gpu] no software adapter: no mesh renders ({e})");
            (Vec::new(), format!("No GPU renders: no software adapter could be opened ({e})."))
        }
    };
    let report = Report {
        title: format!("btf demo: procedural {} {}x{}", material.name(), cfg.size, cfg.size),
        intro: format!(
            "Everything on this page was computed by this run of `btf demo` ({:.1} s in all). The material is the built-in procedural {} ({}), on the UBO2003 dome (81 x 81 directions); values are BTF x cos(theta_light), PNGs at {}.",
            t0.elapsed().as_secs_f64(),
            material.name(),
            material.description(),
            a.exposure.map_or(
                "each image's automatic exposure (the 99th percentile of its lit pixels' luminance at linear 0.9)"
                    .to_string(),
                |e| format!("exposure {e}")
            )
        ),
        machine: Machine::detect(),
        adapter,
        steps: demo.steps,
        figures,
        renders,
        render_note,
        accuracy,
        accuracy_note: format!(
            "The demo's Triple Plane ({} steps) against the procedural reference on (view, light) pairs held out of training, as `btf eval` measures it: PSNR with peak 1 on linear values, DSSIM = (1 - SSIM)/2, LDR-FLIP on the sRGB tonemap at exposure 1.",
            cfg.steps
        ),
        chart,
        chart_note,
    };
    let report_path = a.output.join("report.html");
    crate::report::write(&report, &report_path)?;
    println!("{}", report_path.display());
    eprintln!("[cpu] Triple Plane vs reference on held-out (view, light) pairs (left: reference, right: model):");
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

/// Trains the demo's model into `path` (the training job, with a progress bar) and reads it back.
fn train(cfg: &DemoConfig, path: &Path) -> Result<(NeuralModel, btf_core::model::file::ModelInfo)> {
    let t = cfg.training();
    let job = TrainJob {
        data: cfg.data(),
        output: path.to_path_buf(),
        model: ModelChoice::Neural(Default::default()),
        train: TrainOverrides { steps: Some(t.steps), batch: Some(t.batch), seed: Some(t.seed), ..Default::default() },
        checkpoint_every: 0,
        resume: false,
        snapshots_s: Vec::new(),
    };
    let pb = progress::bar(cfg.steps, "train");
    let r = btf_core::model::job::run(&job, &mut |e| {
        if let JobEvent::Step(s) = e {
            pb.set_position(s.step);
        }
    });
    pb.finish_and_clear();
    r?;
    Ok(load_model(path)?)
}

/// The accuracy table's rows (every held-out pair first, then the slices) and their console
/// lines.
fn accuracy_rows(all: &Accuracy, c: &HeldoutComparison) -> (Vec<AccuracyRow>, Vec<String>) {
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
    let mut rows = vec![AccuracyRow {
        what: format!(
            "all {} held-out pairs ({} samples; DSSIM, FLIP on {} slices at exposure 1{worst})",
            all.heldout_pairs, all.samples, all.slices
        ),
        psnr_db: all.psnr_db,
        l1: all.l1,
        dssim: all.dssim,
        flip: all.flip,
    }];
    let mut txt = vec![format!(
        "  all {} held-out pairs: PSNR {:.2} dB, L1 {:.4}{worst}",
        all.heldout_pairs, all.psnr_db, all.l1
    )];
    for s in &c.slices {
        let what = format!(
            "held-out slice: view {:.1}, {:.1} deg; light {:.1}, {:.1} deg",
            s.view_deg[0], s.view_deg[1], s.light_deg[0], s.light_deg[1]
        );
        let m = &s.metrics;
        txt.push(format!("  {what}: PSNR {:.2} dB, DSSIM {:.4}, FLIP {:.4}, L1 {:.4}", m.psnr, m.dssim, m.flip, m.l1));
        rows.push(AccuracyRow { what, psnr_db: m.psnr, l1: m.l1, dssim: Some(m.dssim), flip: Some(m.flip) });
    }
    (rows, txt)
}

fn render_caption(g: &btf_gpu::Gpu) -> String {
    let scenes = btf_gpu::demo::demo_scenes();
    let lights = btf_gpu::demo::demo_lights();
    let (w, h) = btf_gpu::demo::RENDER_SIZE;
    format!(
        "Rendered on the software adapter ({}, CPU time, not GPU performance), {w}x{h} each: rows plane (UV scale {}) and sphere (UV scale {}), columns {} and {}; f_U synthesized by histogram-preserving blending.",
        g.describe(),
        scenes[0].uv_scale,
        scenes[1].uv_scale,
        lights[0].0,
        lights[1].0
    )
}
