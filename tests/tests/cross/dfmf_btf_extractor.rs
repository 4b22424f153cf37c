//! Our DFMF writer's files, read by btf-extractor 1.7.0 (an independent UBO2014 reader, PyPI),
//! agree with what our reader returns: every value of every (view, light) image, the angles, and
//! the cosine conversion (`tests/python/check_dfmf.py` says exactly what is compared).
//!
//! Fixtures cover several sizes (square and not), both scalar sizes, both colour models, meta
//! versions 1-4, with and without rotations, and the cosine flag set and unset. btf-extractor
//! assumes as many views as lights and, for f16, K a multiple of 8: the fixtures respect both.

use std::path::PathBuf;
use std::process::Command;

use btf_core::formats::dfmf::{ColourModel, DfmfFactors, DfmfFile, DfmfHeader, FactorizeOptions, factorize};
use btf_core::generate::{Material, ProceduralBtf};
use btf_core::{BtfMeta, BtfSamples, DirectionSet, Precision, SampleSource, no_progress};
use glam::Vec3;
use half::f16;

/// The virtual environment's Python with btf-extractor: `BTF_PYTHON`, or `target/pyenv` made by
/// scripts/test-all.sh. Missing is a failure (with what to run), unless `BTF_SKIP_PYTHON=1`.
fn python() -> Option<PathBuf> {
    if btf_tests::skip_requested("BTF_SKIP_PYTHON") {
        eprintln!("BTF_SKIP_PYTHON=1: skipping the btf-extractor cross-check on request");
        return None;
    }
    let p = std::env::var_os("BTF_PYTHON")
        .map(Into::into)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/pyenv/bin/python"));
    assert!(
        p.exists(),
        "{} is missing: run scripts/test-all.sh (it creates the Python environment with btf-extractor) \
         or set BTF_SKIP_PYTHON=1",
        p.display()
    );
    let import = Command::new(&p).args(["-c", "import btf_extractor, numpy"]).output().expect("running Python");
    assert!(
        import.status.success(),
        "{} cannot import btf_extractor: run scripts/test-all.sh (it installs btf-extractor 1.7.0 into \
         target/pyenv) or set BTF_SKIP_PYTHON=1\n{}",
        p.display(),
        String::from_utf8_lossy(&import.stderr)
    );
    Some(p)
}

/// Unit roundoff of f32 (both readers sum the K products of a texel in f32).
const F32_UNIT_ROUNDOFF: f64 = 1.0 / (1u64 << 24) as f64;

/// Angles: btf-extractor rounds them to 0.1 degree (so 0.05) after an f32 round trip through
/// Cartesian coordinates (below 1e-3 degree).
const ANGLE_TOLERANCE_DEG: f64 = 0.051;

/// Largest coefficient row sum |a| + |b| of the U, V columns of the YUV -> RGB matrix (B row).
const YUV_CHROMA_ROW_SUM: f64 = 2.03211;

struct Fixture {
    name: &'static str,
    /// Views = lights = `n` (btf-extractor needs as many views as lights).
    n: usize,
    w: u32,
    h: u32,
    k: usize,
    scalar: Precision,
    model: ColourModel,
    version: u32,
    rotations: bool,
    cosine_flag: bool,
    procedural: bool,
}

const FIXTURES: [Fixture; 7] = [
    fx("rgb-f32-v2", 4, 8, 6, 5, Precision::F32, ColourModel::Rgb, 2, false, true, false),
    fx("rgb-f16-v3-rot-nocos", 3, 5, 7, 8, Precision::F16, ColourModel::Rgb, 3, true, false, false),
    fx("ylog-f32-v4-rot", 5, 12, 9, 12, Precision::F32, ColourModel::YlogUvOverY, 4, true, true, false),
    fx("ylog-f16-v1-procedural", 4, 16, 16, 16, Precision::F16, ColourModel::YlogUvOverY, 1, false, false, true),
    fx("ylog-f16-v4-nocos", 6, 7, 5, 8, Precision::F16, ColourModel::YlogUvOverY, 4, false, false, false),
    fx("rgb-f32-v4-rot-k1", 2, 3, 4, 1, Precision::F32, ColourModel::Rgb, 4, true, true, false),
    fx("ylog-f16-v4-rot-procedural", 6, 16, 16, 16, Precision::F16, ColourModel::YlogUvOverY, 4, true, true, true),
];

#[allow(clippy::too_many_arguments, reason = "a table row")]
const fn fx(
    name: &'static str,
    n: usize,
    w: u32,
    h: u32,
    k: usize,
    scalar: Precision,
    model: ColourModel,
    version: u32,
    rotations: bool,
    cosine_flag: bool,
    procedural: bool,
) -> Fixture {
    Fixture { name, n, w, h, k, scalar, model, version, rotations, cosine_flag, procedural }
}

/// `n` directions of the UBO2014 dome, spread over its rings.
fn dome(n: usize) -> DirectionSet {
    let all = DirectionSet::ubo2014();
    let angles = (0..n).map(|i| all.angles()[(i * 37) % all.len()]).collect();
    DirectionSet::from_angles("subset", angles).unwrap()
}

/// Smooth, coloured values mostly inside [0, 1] (btf-extractor clamps colour model 11 there).
fn formula_source(n: usize, w: u32, h: u32) -> BtfSamples {
    let d = dome(n);
    let mut b = BtfSamples::zeros(d.clone(), d.clone(), w, h, Precision::F32, BtfMeta::new("formula")).unwrap();
    for v in 0..n {
        for l in 0..n {
            let (dv, dl) = (d.directions()[v].vec(), d.directions()[l].vec());
            for y in 0..h {
                for x in 0..w {
                    let t = ((x as f32 * 0.9 + y as f32 * 0.4).sin() * 0.5 + 0.5, (y as f32 * 0.7).cos() * 0.5 + 0.5);
                    let spec = dv.dot(dl).max(0.0).powi(4);
                    let rgb = Vec3::new(0.55 * t.0 + 0.1, 0.35 * t.1 + 0.15, 0.25 + 0.2 * t.0 * t.1) * dl.z.max(0.05)
                        + Vec3::splat(0.3 * spec);
                    b.set(v, l, x, y, rgb);
                }
            }
        }
    }
    b
}

fn rotations(n: usize) -> Vec<[f32; 9]> {
    (0..n)
        .map(|i| {
            let (s, c) = (i as f32 * 0.3).sin_cos();
            [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]
        })
        .collect()
}

/// The largest sum_k |U[row][k] * SxV[col][k]| per channel, with the factors rounded to the
/// file's scalars: what bounds the difference of two f32 summation orders.
fn max_abs_products(f: &DfmfFactors) -> [f64; 3] {
    std::array::from_fn(|c| {
        let ch = &f.channels[c];
        let k = ch.singular_values.len();
        let round = |x: f32| if ch.scalar == Precision::F16 { f16::from_f32(x).to_f64() } else { x as f64 };
        let u: Vec<f64> = ch.u.iter().map(|x| round(*x).abs()).collect();
        let s: Vec<f64> = ch.sxv.iter().map(|x| round(*x).abs()).collect();
        let mut m = 0f64;
        for ur in u.chunks_exact(k) {
            for sr in s.chunks_exact(k) {
                m = m.max(ur.iter().zip(sr).map(|(a, b)| a * b).sum());
            }
        }
        m
    })
}

#[test]
fn btf_extractor_reads_what_we_write() {
    let Some(py) = python() else { return };
    let dir = btf_tests::output_dir("dfmf_btf_extractor");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("python/check_dfmf.py");
    for fx in &FIXTURES {
        let opts = FactorizeOptions {
            components: fx.k,
            colour_model: fx.model,
            scalar: fx.scalar,
            cosine_flag: fx.cosine_flag,
            header: DfmfHeader {
                version: fx.version,
                xml: format!("<fixture name=\"{}\"/>", fx.name),
                ..Default::default()
            },
            rotations: fx.rotations.then(|| rotations(fx.n)),
            ..Default::default()
        };
        let (factors, _) = if fx.procedural {
            let d = dome(fx.n);
            let src = ProceduralBtf::new(Material::Leather, fx.w, d.clone(), d, 11).unwrap();
            factorize(&src, &opts, &no_progress).unwrap()
        } else {
            factorize(&formula_source(fx.n, fx.w, fx.h), &opts, &no_progress).unwrap()
        };
        let path = dir.join(format!("{}.btf", fx.name));
        factors.save(&path).unwrap();
        let ours = DfmfFile::open(&path).unwrap();
        assert_eq!(ours.info().meta_version, fx.version);
        assert_eq!(ours.info().rotations_present, fx.rotations);

        let (mut raw, mut canonical, mut channels) = (Vec::new(), Vec::new(), Vec::new());
        let (mut e_max, mut chroma_max) = (0f64, 0f64);
        for v in 0..fx.n {
            for l in 0..fx.n {
                for y in 0..fx.h {
                    for x in 0..fx.w {
                        let c = ours.channels(v, l, x, y);
                        e_max = e_max.max((c[0] as f64).exp());
                        chroma_max = chroma_max.max(c[1].abs().max(c[2].abs()) as f64);
                        raw.extend(ours.raw_sample(v, l, x, y).to_array());
                        canonical.extend(ours.sample(v, l, x, y).to_array());
                        channels.extend(c);
                    }
                }
            }
        }
        // Channel tolerance: two f32 summation orders of K products each lie within
        // gamma_K = K u / (1 - K u) of the exact sum (Higham, Accuracy and Stability, 3.1),
        // relative to sum |U SxV|; twice that bounds their difference (channel units).
        let k = fx.k as f64;
        let gamma = k * F32_UNIT_ROUNDOFF / (1.0 - k * F32_UNIT_ROUNDOFF);
        let channel_tol = 2.0 * gamma * max_abs_products(&factors).iter().copied().fold(0.0, f64::max) + 1e-9;
        // RGB tolerance (model 11): the channel bound T through exp (dY <= E T (1 + T)) and the
        // YUV matrix (dU <= E (T + |c| T (1 + T)), rows sum at most YUV_CHROMA_ROW_SUM), plus
        // 16 f32 ulps of the largest value for evaluating exp and the matrix.
        let t = channel_tol;
        let scale = e_max * (1.0 + YUV_CHROMA_ROW_SUM * (1.0 + chroma_max));
        let rgb_tol = scale * (2.0 * t * (1.0 + t)) + 16.0 * F32_UNIT_ROUNDOFF * scale;
        println!("{}: channel tolerance {channel_tol:.2e}, rgb tolerance {rgb_tol:.2e}", fx.name);

        let expected = serde_json::json!({
            "width": fx.w,
            "height": fx.h,
            "colour_model": fx.model.code(),
            "cosine_flag": fx.cosine_flag,
            "views": ours.views().angles(),
            "lights": ours.lights().angles(),
            "raw": raw,
            "canonical": canonical,
            "channels": channels,
            "tolerance": { "channel": channel_tol, "rgb": rgb_tol, "angle_deg": ANGLE_TOLERANCE_DEG },
        });
        let exp_path = dir.join(format!("{}.json", fx.name));
        std::fs::write(&exp_path, serde_json::to_string(&expected).unwrap()).unwrap();
        let out = Command::new(&py).arg(&script).arg(&path).arg(&exp_path).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && stdout.starts_with("ok"),
            "btf-extractor disagrees on {} ({}):\n{stdout}{}",
            fx.name,
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        println!("{}: {}", fx.name, stdout.trim());
    }
}

/// JPEG decoders may round the IDCT and upsample chroma differently (libjpeg-turbo's "fancy"
/// upsampling against zune-jpeg's): a few 8-bit codes on smooth images.
const JPEG_DECODER_TOLERANCE_CODES: u8 = 3;

#[test]
fn btf_extractor_reads_our_ubo2003_archives() {
    use btf_core::formats::ubo2003::{FixtureImage, JpegTransfer, Ubo2003Archive, write_ubo2003_zip};
    let Some(py) = python() else { return };
    let dir = btf_tests::output_dir("ubo2003_btf_extractor");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("python/check_ubo2003.py");
    let deg = |list: &[[f32; 2]]| {
        DirectionSet::from_angles("deg", list.iter().map(|a| [a[0].to_radians(), a[1].to_radians()]).collect()).unwrap()
    };
    let views = deg(&[[0.0, 0.0], [15.0, 60.0], [30.0, 90.0]]);
    let lights = deg(&[[0.0, 0.0], [45.0, 180.0], [60.0, 300.0], [75.0, 15.0]]);
    let (w, h) = (24u32, 16u32);
    let mut src = BtfSamples::zeros(views, lights, w, h, Precision::F32, BtfMeta::new("zip")).unwrap();
    for v in 0..3 {
        for l in 0..4 {
            for y in 0..h {
                for x in 0..w {
                    let (s, t) = (x as f32 / w as f32, y as f32 / h as f32);
                    let b = 0.1 + 0.05 * (v * 4 + l) as f32;
                    src.set(v, l, x, y, Vec3::new(b + 0.4 * s, b + 0.3 * t, 0.7 - 0.4 * s * t));
                }
            }
        }
    }
    for deflate in [false, true] {
        let path = dir.join(format!("ubo2003-deflate-{deflate}.zip"));
        write_ubo2003_zip(&src, &path, FixtureImage::Jpeg { quality: 92, transfer: JpegTransfer::Srgb }, deflate)
            .unwrap();
        let ours = Ubo2003Archive::open(&path).unwrap();
        let mut codes = Vec::new();
        for v in 0..3 {
            for l in 0..4 {
                for y in 0..h {
                    for x in 0..w {
                        codes.extend(ours.code(v, l, x, y).unwrap());
                    }
                }
            }
        }
        let to_deg = |s: &DirectionSet| -> Vec<[f32; 2]> {
            s.angles().iter().map(|a| [a[0].to_degrees().round(), a[1].to_degrees().round()]).collect()
        };
        let expected = serde_json::json!({
            "width": w, "height": h,
            "views": to_deg(ours.views()), "lights": to_deg(ours.lights()),
            "codes": codes, "tolerance": JPEG_DECODER_TOLERANCE_CODES,
        });
        let exp_path = dir.join(format!("ubo2003-deflate-{deflate}.json"));
        std::fs::write(&exp_path, serde_json::to_string(&expected).unwrap()).unwrap();
        let out = Command::new(&py).arg(&script).arg(&path).arg(&exp_path).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && stdout.starts_with("ok"),
            "btf-extractor disagrees on {}:\n{stdout}{}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        println!("ubo2003 deflate={deflate}: {}", stdout.trim());
    }
}
