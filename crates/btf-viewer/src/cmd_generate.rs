//! `btf generate` and (for now) `btf demo`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use btf_core::formats::samples_file::save_samples;
use btf_core::generate::{Material, ProceduralBtf, generate};
use btf_core::image::Tonemap;
use btf_core::{DirectionSet, Precision, SampleSource};
use clap::Args;

use crate::progress;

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
    /// Linear exposure of the PNG images.
    #[arg(long, default_value_t = 4.0)]
    exposure: f32,
}

/// The demo as far as the pipeline exists: the procedural material, its maps, and slices that
/// show what makes it a BTF (parallax, moving shadows).
pub(crate) fn demo(a: DemoArgs) -> Result<()> {
    if a.size == 0 || a.size > 1024 {
        bail!("--size must be 1..=1024 texels for the demo, got {}", a.size);
    }
    let t0 = Instant::now();
    let material = Material::by_name(&a.material)?;
    let dirs = DirectionSet::ubo2003();
    let src = ProceduralBtf::new(material, a.size, dirs.clone(), dirs.clone(), 1)?;
    std::fs::create_dir_all(&a.output).with_context(|| format!("creating {}", a.output.display()))?;
    eprintln!("[cpu] procedural {} {}x{} on the UBO2003 dome", material.name(), a.size, a.size);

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
    // Train a Triple Plane on the procedural source (samples drawn on demand, nothing
    // materialised) and compare it with the reference on held-out (view, light) pairs.
    let model_path = a.output.join("model.safetensors");
    let spec = format!("procedural:{}:{}:ubo81:1", material.name(), a.size);
    crate::cmd_train::train_quiet(&spec, &model_path, a.steps)?;
    let (model, info) = btf_core::model::file::load_model(&model_path)?;
    let heldout: Vec<u32> = info.training["heldout_pairs"]
        .as_array()
        .map(|v| v.iter().filter_map(|x| x.as_u64().map(|x| x as u32)).collect())
        .unwrap_or_default();
    let nl = dirs.len() as u32;
    let mut cmp: Option<btf_core::image::Image> = None;
    let mut rows_txt = Vec::new();
    for &p in heldout.iter().take(3) {
        let (v, l) = ((p / nl) as usize, (p % nl) as usize);
        let (vd, ld) = (dirs.directions()[v], dirs.directions()[l]);
        let mut reference = btf_core::image::Image::new(a.size, a.size)?;
        let mut queries = Vec::new();
        for y in 0..a.size {
            for x in 0..a.size {
                reference.set(x, y, src.sample(v, l, x, y));
                let uv = glam::Vec2::new((x as f32 + 0.5) / a.size as f32, (y as f32 + 0.5) / a.size as f32);
                queries.push(btf_core::model::Query::new(btf_core::position::PlanePoint::from_uv(uv), vd, ld));
            }
        }
        let mut out = vec![glam::Vec3::ZERO; queries.len()];
        btf_core::model::BtfModel::eval_batch(&model, &queries, &mut out);
        let predicted = btf_core::image::Image::from_pixels(a.size, a.size, out)?;
        let m = btf_core::metrics::all(&reference, &predicted, 1.0, tm)?;
        rows_txt.push(format!(
            "  view {:4.1},{:6.1} light {:4.1},{:6.1}: PSNR {:.2} dB, DSSIM {:.4}, FLIP {:.4}, L1 {:.4}",
            vd.theta().to_degrees(),
            vd.phi().to_degrees(),
            ld.theta().to_degrees(),
            ld.phi().to_degrees(),
            m.psnr,
            m.dssim,
            m.flip,
            m.l1
        ));
        let pair = reference.hconcat(&predicted)?;
        cmp = Some(match cmp {
            None => pair,
            Some(c) => c.vconcat(&pair)?,
        });
    }
    if let Some(c) = cmp {
        let p = a.output.join("model-vs-reference.png");
        c.save(&p, tm)?;
        println!("{}", p.display());
    }
    println!("{}", model_path.display());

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
    eprintln!(
        "[cpu] synthesis.png: rows tiling / hex / histogram, columns UV scale 1 / 15 / 45 ({} queries in {:.1} s)",
        (methods.len() * scales.len()) as u32 * side * side,
        t_synth.elapsed().as_secs_f64()
    );
    eprintln!("[cpu] Triple Plane vs reference on held-out (view, light) pairs (left: reference, right: model):");
    for r in rows_txt {
        eprintln!("{r}");
    }
    eprintln!(
        "done in {:.1} s. Not yet in the demo: GPU rendering of meshes and report.html (issues 6 to 8).",
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
