//! The DFMF writer and reader against each other and against the layout: exact reconstruction at
//! full rank, the orientation of rows, the cosine flag, every meta version, rotations, and a
//! distinct error for each kind of bad header.

use std::path::PathBuf;

use btf_core::formats::dfmf::{
    ColourModel, DfmfFactors, DfmfFile, DfmfHeader, FactorizeOptions, SIGNATURE, factorize, write_dfmf,
};
use btf_core::generate::{Material, ProceduralBtf};
use btf_core::{BtfMeta, BtfSamples, DirectionSet, Error, Precision, Quantity, SampleIndex, SampleSource, no_progress};
use glam::Vec3;

fn tmp(name: &str) -> PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("btf-dfmf-rt");
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn dirs(n: usize) -> DirectionSet {
    let angles = (0..n).map(|i| [0.2 + 1.1 * i as f32 / n as f32, 0.7 * i as f32 - 1.0]).collect();
    DirectionSet::from_angles("test", angles).unwrap()
}

/// A rank-`r` BTF (in RGB) with positive values below 1.
fn low_rank(nv: usize, nl: usize, w: u32, h: u32, r: usize) -> BtfSamples {
    let mut b = BtfSamples::zeros(dirs(nv), dirs(nl), w, h, Precision::F32, BtfMeta::new("low rank")).unwrap();
    for v in 0..nv {
        for l in 0..nl {
            for y in 0..h {
                for x in 0..w {
                    let mut c = Vec3::ZERO;
                    for j in 0..r {
                        let a = 0.5 + 0.4 * ((v * 3 + l * 5 + j * 7) as f32 * 0.9).sin();
                        let t = 0.5 + 0.4 * ((x as f32 * (j + 1) as f32 * 0.7) + y as f32 * 1.3 * j as f32).cos();
                        c += a * t * Vec3::new(1.0, 0.8 - 0.2 * j as f32, 0.3 + 0.2 * j as f32) / r as f32;
                    }
                    b.set(v, l, x, y, c * 0.8);
                }
            }
        }
    }
    b
}

fn max_diff(a: &dyn SampleSource, b: &dyn SampleSource) -> f32 {
    let mut m = 0f32;
    for v in 0..a.views().len() {
        for l in 0..a.lights().len() {
            for y in 0..a.height() {
                for x in 0..a.width() {
                    m = m.max((a.sample(v, l, x, y) - b.sample(v, l, x, y)).abs().max_element());
                }
            }
        }
    }
    m
}

fn opts(k: usize, model: ColourModel, scalar: Precision) -> FactorizeOptions {
    FactorizeOptions { components: k, colour_model: model, scalar, ..Default::default() }
}

fn read(f: &DfmfFactors) -> DfmfFile {
    DfmfFile::from_bytes(f.to_bytes().unwrap(), "fixture.btf").unwrap()
}

/// f32 factors of an exact rank-3 matrix: only f32 rounding of U, SxV and the sums remains.
const RANK_EXACT_F32_TOLERANCE: f32 = 2e-6;

#[test]
fn exact_rank_round_trip_rgb_f32() {
    let src = low_rank(4, 5, 7, 6, 3);
    let (f, report) = factorize(&src, &opts(3, ColourModel::Rgb, Precision::F32), &no_progress).unwrap();
    assert!(report.relative_residual.iter().all(|r| *r < 1e-6), "{report:?}");
    let file = read(&f);
    let d = max_diff(&src, &file);
    assert!(d < RANK_EXACT_F32_TOLERANCE, "max |ours - source| = {d}, tolerance {RANK_EXACT_F32_TOLERANCE}");
}

/// Full rank (K = rows) in colour model 11 with f16 scalars: the factorisation is exact, f16
/// rounding of U and SxV (relative 2^-11 each, summed over 16 products) and the exp of model 11
/// leave a relative error below 1%; values here are below 1.
const FULL_RANK_F16_TOLERANCE: f32 = 1e-2;

#[test]
fn full_rank_round_trip_model_11_f16_procedural() {
    let d = dirs(4);
    let src = ProceduralBtf::new(Material::Leather, 8, d.clone(), d, 3).unwrap();
    // No luminance floor: the codec path alone, exact up to f16 rounding even on dark samples.
    let o = FactorizeOptions { luminance_floor: Some(0.0), ..opts(16, ColourModel::YlogUvOverY, Precision::F16) };
    let (f, report) = factorize(&src, &o, &no_progress).unwrap();
    assert_eq!(report.components, 16);
    assert!(report.relative_residual.iter().all(|r| *r < 1e-6), "{report:?}");
    let file = read(&f);
    let mut worst = 0f32;
    for v in 0..4 {
        for l in 0..4 {
            for y in 0..8 {
                for x in 0..8 {
                    let (a, b) = (src.sample(v, l, x, y), file.sample(v, l, x, y));
                    worst = worst.max(((a - b).abs() / (a.abs() + Vec3::splat(1e-3))).max_element());
                }
            }
        }
    }
    assert!(worst < FULL_RANK_F16_TOLERANCE, "max relative error {worst}, tolerance {FULL_RANK_F16_TOLERANCE}");
}

/// The ylog writer's defaults (luminance floor, linear-space weights) against the plain log
/// factorisation, on a dark material truncated hard: measured 33.5 dB plain against 41.7 dB by
/// default on carpet 64^2 x 151^2 at K = 32 (docs/BENCHMARKS.md); here a small case.
#[test]
fn ylog_writer_keeps_dark_materials_faithful() {
    let d = dirs(9);
    let src = ProceduralBtf::new(Material::Carpet, 24, d.clone(), d, 2).unwrap();
    let run = |o: FactorizeOptions| factorize(&src, &o, &no_progress).unwrap().1.reconstruction;
    let plain =
        run(FactorizeOptions { luminance_floor: Some(0.0), ..opts(8, ColourModel::YlogUvOverY, Precision::F32) });
    let ours = run(opts(8, ColourModel::YlogUvOverY, Precision::F32));
    let rgb = run(opts(8, ColourModel::Rgb, Precision::F32));
    eprintln!("plain {plain:?}\nours {ours:?}\nrgb {rgb:?}");
    assert!(ours.psnr_db > plain.psnr_db + 5.0, "floor and weights: {ours:?} against {plain:?}");
    assert!(ours.decoded_max < 2.0 * ours.source_max, "{ours:?}");
    assert!(ours.psnr_db > rgb.psnr_db - 3.0, "ylog {ours:?}, rgb {rgb:?}");
}

#[test]
fn truncation_error_falls_with_components() {
    let d = dirs(5);
    let src = ProceduralBtf::new(Material::Fabric, 12, d.clone(), d, 1).unwrap();
    let mut last = f64::MAX;
    for k in [1, 4, 12, 25] {
        let (_, r) = factorize(&src, &opts(k, ColourModel::YlogUvOverY, Precision::F32), &no_progress).unwrap();
        let res = r.relative_residual[0];
        println!("K = {k}: relative residual of log Y {res:.2e}");
        assert!(res <= last + 1e-9, "K = {k}: {res} > {last}");
        last = res;
    }
    assert!(last < 1e-6, "full rank must be exact, got {last}");
}

/// Rows of the file run bottom-up: the file's column 0 is our bottom-left texel (x 0, y h-1).
#[test]
fn orientation_file_rows_are_bottom_up() {
    let (w, h) = (3u32, 4u32);
    let mut src = BtfSamples::zeros(dirs(1), dirs(1), w, h, Precision::F32, BtfMeta::new("rows")).unwrap();
    for y in 0..h {
        for x in 0..w {
            src.set(0, 0, x, y, Vec3::new(y as f32 + 1.0, x as f32 + 1.0, 1.0));
        }
    }
    let (f, _) = factorize(&src, &opts(1, ColourModel::Rgb, Precision::F32), &no_progress).unwrap();
    // Straight from the factors: column y_file * w + x.
    let value = |c: usize, col: usize| f.channels[c].u[0] * f.channels[c].sxv[col];
    for y_file in 0..h as usize {
        let want = (h as usize - 1 - y_file) as f32 + 1.0;
        assert!((value(0, y_file * w as usize) - want).abs() < 1e-5, "file row {y_file}");
    }
    let file = read(&f);
    assert!((file.sample(0, 0, 2, 0) - Vec3::new(1.0, 3.0, 1.0)).abs().max_element() < 1e-5);
    assert!((file.sample(0, 0, 0, 3) - Vec3::new(4.0, 1.0, 1.0)).abs().max_element() < 1e-5);
}

#[test]
fn cosine_flag_converts_to_the_canonical_quantity() {
    let src = low_rank(3, 3, 4, 4, 2);
    for flag in [true, false] {
        let o = FactorizeOptions { cosine_flag: flag, ..opts(2, ColourModel::Rgb, Precision::F32) };
        let (f, _) = factorize(&src, &o, &no_progress).unwrap();
        let file = read(&f);
        assert_eq!(file.includes_cosine(), flag);
        assert_eq!(file.meta().quantity, Quantity::ReflectanceCosine);
        for l in 0..3 {
            let cos = src.lights().directions()[l].vec().z;
            let (canon, raw) = (file.sample(1, l, 2, 3), file.raw_sample(1, l, 2, 3));
            let want = src.sample(1, l, 2, 3);
            assert!((canon - want).abs().max_element() < 1e-5, "flag {flag} light {l}");
            let raw_want = if flag { want } else { want / cos };
            assert!((raw - raw_want).abs().max_element() < 1e-5, "flag {flag} light {l}: raw {raw} vs {raw_want}");
        }
    }
    // A plain-reflectance source is multiplied by the cosine on the way in.
    let mut refl = low_rank(2, 2, 2, 2, 1);
    refl.meta_mut().quantity = Quantity::Reflectance;
    let (f, _) = factorize(&refl, &opts(1, ColourModel::Rgb, Precision::F32), &no_progress).unwrap();
    let file = read(&f);
    let cos = refl.lights().directions()[1].vec().z;
    assert!((file.sample(0, 1, 1, 1) - refl.sample(0, 1, 1, 1) * cos).abs().max_element() < 1e-5);
}

#[test]
fn every_meta_version_and_rotations_round_trip() {
    let src = low_rank(2, 3, 5, 3, 2);
    for version in 1..=4u32 {
        for rotations in [None, Some(vec![[1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]; 2])] {
            let header = DfmfHeader {
                version,
                measurement_setup: "gonio".into(),
                image_sensor: "sensor".into(),
                light_source: "led".into(),
                pixels_per_mm: 4.0,
                rgb_scale: [1.0, 0.9, 1.1],
                xml: "<btf version=\"1\"/>".into(),
                channel_names: ["Y".into(), "U".into(), "V".into()],
            };
            let o = FactorizeOptions {
                header,
                rotations: rotations.clone(),
                cosine_flag: version > 1,
                ..opts(2, ColourModel::Rgb, Precision::F32)
            };
            let (f, _) = factorize(&src, &o, &no_progress).unwrap();
            let file = read(&f);
            let i = file.info();
            assert_eq!(i.meta_version, version);
            assert_eq!(i.measurement_setup, "gonio");
            assert_eq!(i.light_source, "led");
            assert_eq!(i.cosine_flag, (version > 1).then_some(true));
            assert_eq!(i.xml.as_deref(), (version > 2).then_some("<btf version=\"1\"/>"));
            assert_eq!(i.channel_names, if version > 3 { ["Y", "U", "V"] } else { ["R", "G", "B"] });
            assert_eq!(i.rotations_present, rotations.is_some());
            assert_eq!(file.rotations(), rotations.as_deref().unwrap_or(&[]));
            assert_eq!(file.meta().texel_mm, Some(0.25));
            assert!(i.colour_transform_is_identity());
            assert!(max_diff(&src, &file) < 1e-5, "version {version}");
            assert!(i.summary().contains("meta version"));
        }
    }
}

/// A meta block whose size starts with the byte 'R' would read as the rotation marker: the
/// writer pads the XML by one byte.
#[test]
fn meta_size_never_looks_like_the_rotation_marker() {
    let src = low_rank(1, 1, 1, 1, 1);
    // Version 3: size = 272 + xml length; 0x152 = 338 -> 66 bytes of XML.
    let header = DfmfHeader { version: 3, xml: "x".repeat(66), ..Default::default() };
    let o = FactorizeOptions { header, ..opts(1, ColourModel::Rgb, Precision::F32) };
    let (f, _) = factorize(&src, &o, &no_progress).unwrap();
    let bytes = f.to_bytes().unwrap();
    assert_ne!(bytes[SIGNATURE.len()], b'R');
    let file = DfmfFile::from_bytes(bytes, "r.btf").unwrap();
    assert!(!file.info().rotations_present);
    assert_eq!(file.info().xml.as_deref().map(str::len), Some(67));
}

#[test]
fn open_read_and_bytes_agree_and_batches_match_samples() {
    let src = low_rank(3, 4, 40, 30, 3);
    let path = tmp("agree.btf");
    let report = write_dfmf(&src, &path, &opts(8, ColourModel::YlogUvOverY, Precision::F16), &no_progress).unwrap();
    assert_eq!(report.components, 8);
    let mapped = DfmfFile::open(&path).unwrap();
    let read = DfmfFile::read(&path).unwrap();
    let bytes = DfmfFile::from_bytes(std::fs::read(&path).unwrap(), &path).unwrap();
    assert_eq!(mapped.info(), read.info());
    assert_eq!(mapped.info().file_bytes, std::fs::metadata(&path).unwrap().len());
    // A batch larger than the parallel threshold, seeded.
    let mut s = 12345u64;
    let mut next = |n: u32| {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 33) % n as u64) as u32
    };
    let idx: Vec<SampleIndex> =
        (0..5000).map(|_| SampleIndex { view: next(3), light: next(4), x: next(40), y: next(30) }).collect();
    let mut out = vec![Vec3::ZERO; idx.len()];
    mapped.sample_batch(&idx, &mut out);
    for (i, o) in idx.iter().zip(&out) {
        let want = read.sample(i.view as usize, i.light as usize, i.x, i.y);
        assert_eq!(*o, want);
        assert_eq!(bytes.sample(i.view as usize, i.light as usize, i.x, i.y), want);
    }
    assert_eq!(mapped.meta().material.as_deref(), Some("agree"));
}

// ---- bad input: one distinct message per kind of problem ----

fn fixture_bytes() -> (Vec<u8>, DfmfFile) {
    let src = low_rank(2, 2, 3, 2, 1);
    let (f, _) = factorize(&src, &opts(2, ColourModel::Rgb, Precision::F32), &no_progress).unwrap();
    let bytes = f.to_bytes().unwrap();
    let file = DfmfFile::from_bytes(bytes.clone(), "ok.btf").unwrap();
    (bytes, file)
}

fn field(file: &DfmfFile, name: &str) -> usize {
    file.header_fields().iter().find(|f| f.name == name).unwrap_or_else(|| panic!("no field {name}")).offset as usize
}

fn err(bytes: Vec<u8>) -> Error {
    DfmfFile::from_bytes(bytes, "bad.btf").expect_err("must be rejected")
}

fn put(bytes: &mut [u8], at: usize, v: u32) {
    bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn wrong_signature() {
    let (mut b, _) = fixture_bytes();
    b[1] = b'X';
    let e = err(b);
    assert!(matches!(e, Error::Format { .. }) && e.to_string().contains("wrong signature"), "{e}");
    let e = err(b"PK\x03\x04 not a btf".to_vec());
    assert!(e.to_string().contains("wrong signature"), "{e}");
    assert!(err(Vec::new()).to_string().contains("wrong signature"));
}

#[test]
fn unknown_colour_model() {
    let (mut b, file) = fixture_bytes();
    put(&mut b, field(&file, "colour_model"), 7);
    let e = err(b);
    assert!(e.to_string().contains("unknown colour model 7"), "{e}");
}

#[test]
fn unsupported_meta_version() {
    let (mut b, file) = fixture_bytes();
    put(&mut b, field(&file, "meta.version"), 5);
    assert!(matches!(err(b), Error::UnsupportedVersion { .. }));
}

#[test]
fn inconsistent_rows_and_columns() {
    let (b, file) = fixture_bytes();
    let mut r = b.clone();
    put(&mut r, field(&file, "channel[1].rows"), 5);
    let e = err(r);
    assert!(e.to_string().contains("inconsistent row count"), "{e}");
    let mut c = b.clone();
    put(&mut c, field(&file, "channel[2].cols"), 7);
    let e = err(c);
    assert!(e.to_string().contains("inconsistent column count"), "{e}");
}

#[test]
fn nan_and_inf_factors() {
    let (b, file) = fixture_bytes();
    // The last 4 bytes are the last SxV value of channel 2.
    for (bad, name) in [(f32::NAN, "NaN"), (f32::INFINITY, "inf")] {
        let mut m = b.clone();
        let n = m.len();
        m[n - 4..].copy_from_slice(&bad.to_le_bytes());
        let e = err(m);
        assert!(matches!(e, Error::NonFinite { .. }), "{name}: {e}");
        assert!(e.to_string().contains("channel 2 SxV[5][1]"), "{e}");
    }
    // A finite but absurd factor has its own message.
    let mut m = b.clone();
    let at = field(&file, "channel[0].cols") + 4 + 8; // first U value of channel 0
    m[at..at + 4].copy_from_slice(&1e20f32.to_le_bytes());
    let e = err(m);
    assert!(e.to_string().contains("exceeds the factor limit"), "{e}");
}

#[test]
fn meta_size_field_is_checked() {
    let (mut b, file) = fixture_bytes();
    let at = field(&file, "meta.size");
    let size = u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    put(&mut b, at, size + 4);
    let e = err(b);
    assert!(e.to_string().contains("meta block size field says"), "{e}");
}

#[test]
fn trailing_bytes_and_truncation() {
    let (b, _) = fixture_bytes();
    let mut t = b.clone();
    t.push(0);
    assert!(err(t).to_string().contains("1 unexpected bytes after the factorisation"));
    let e = err(b[..b.len() - 1].to_vec());
    assert!(matches!(e, Error::Truncated { .. }), "{e}");
}

#[test]
fn light_lists_must_match() {
    let (mut b, file) = fixture_bytes();
    // View 1's light count is followed by its light list; change its first theta.
    let at = field(&file, "view[1].light_count") + 4;
    b[at..at + 4].copy_from_slice(&0.3f32.to_le_bytes());
    let e = err(b);
    assert!(e.to_string().contains("light list of view 1 differs"), "{e}");
    let (mut b, file) = fixture_bytes();
    put(&mut b, field(&file, "view[1].light_count"), 1);
    assert!(err(b).to_string().contains("view 1 has 1 lights"));
}

/// A header that claims 10^12 texels (or K = 2^16 components) in a 1 KB file is an error found
/// before any allocation.
#[test]
fn huge_claims_in_a_small_file() {
    let (b, file) = fixture_bytes();
    assert!(b.len() < 1024);
    let mut m = b.clone();
    put(&mut m, field(&file, "width"), 1_000_000);
    put(&mut m, field(&file, "height"), 1_000_000);
    let e = err(m);
    assert!(e.to_string().contains("exceeds the maximum side"), "{e}");
    let mut m = b.clone();
    put(&mut m, field(&file, "width"), 65_536);
    put(&mut m, field(&file, "height"), 65_536);
    assert!(err(m).to_string().contains("inconsistent column count"));
    let mut m = b.clone();
    put(&mut m, field(&file, "channel[0].components"), 65_536);
    assert!(matches!(err(m), Error::Truncated { .. }));
    let mut m = b.clone();
    put(&mut m, field(&file, "views.count"), u32::MAX);
    assert!(matches!(err(m), Error::Truncated { .. }));
    let mut m = b;
    put(&mut m, field(&file, "view[0].light_count"), u32::MAX);
    assert!(matches!(err(m), Error::Truncated { .. }));
}

#[test]
fn f16_overflow_is_refused_by_the_writer() {
    let mut src = low_rank(1, 1, 1, 1, 1);
    src.set(0, 0, 0, 0, Vec3::splat(1e6));
    let r = factorize(&src, &opts(1, ColourModel::Rgb, Precision::F16), &no_progress);
    assert!(r.is_err_and(|e| e.to_string().contains("write f32 scalars")));
}

/// The randomized SVD (2 power iterations, 10 extra columns) keeps within 1% of the optimal
/// rank-K residual, which the exact eigenvalues of A A^T give (Eckart-Young).
const RANDOMIZED_SVD_SLACK: f64 = 1.01;

#[test]
fn randomized_svd_is_near_optimal() {
    use btf_core::formats::dfmf::svd::symmetric_eigen;
    let d = dirs(5);
    let src = ProceduralBtf::new(Material::Leather, 8, d.clone(), d, 5).unwrap();
    let (rows, cols) = (25usize, 64usize);
    for k in [2usize, 6] {
        let (_, report) = factorize(&src, &opts(k, ColourModel::Rgb, Precision::F32), &no_progress).unwrap();
        for c in 0..3 {
            let mut a = vec![0f64; rows * cols];
            for r in 0..rows {
                for col in 0..cols {
                    let (x, y_file) = ((col % 8) as u32, (col / 8) as u32);
                    a[r * cols + col] = src.sample(r / 5, r % 5, x, 7 - y_file)[c] as f64;
                }
            }
            let mut g = vec![0f64; rows * rows];
            for i in 0..rows {
                for j in 0..rows {
                    g[i * rows + j] = (0..cols).map(|t| a[i * cols + t] * a[j * cols + t]).sum();
                }
            }
            let (vals, _) = symmetric_eigen(&g, rows);
            let total: f64 = vals.iter().sum();
            let optimal = (vals[k..].iter().map(|v| v.max(0.0)).sum::<f64>() / total).sqrt();
            let got = report.relative_residual[c];
            assert!(got <= optimal * RANDOMIZED_SVD_SLACK + 1e-7, "K {k} channel {c}: {got} vs optimal {optimal}");
        }
    }
}

/// A file from another writer, without rotations, whose meta size starts with the byte 'R':
/// the reader falls back to reading that byte as the size (btflib-style readers fail here).
#[test]
fn a_meta_size_starting_with_r_still_reads() {
    let src = low_rank(1, 1, 1, 1, 1);
    let header = DfmfHeader { version: 3, xml: "x".repeat(65), ..Default::default() };
    let o = FactorizeOptions { header, ..opts(1, ColourModel::Rgb, Precision::F32) };
    let (f, _) = factorize(&src, &o, &no_progress).unwrap();
    let mut b = f.to_bytes().unwrap();
    let file = DfmfFile::from_bytes(b.clone(), "r.btf").unwrap();
    let (size_at, xml_at) = (field(&file, "meta.size"), field(&file, "meta.xml_length"));
    assert_eq!(u32::from_le_bytes(b[size_at..size_at + 4].try_into().unwrap()), 0x151);
    put(&mut b, size_at, 0x152);
    put(&mut b, xml_at, 66);
    b.insert(xml_at + 4 + 65, b'y');
    assert_eq!(b[SIGNATURE.len()], b'R');
    let back = DfmfFile::from_bytes(b, "r.btf").unwrap();
    assert!(!back.info().rotations_present);
    assert_eq!(back.info().xml.as_deref().map(str::len), Some(66));
    assert!(max_diff(&src, &back) < 1e-6);
}

/// What `btf convert` does: samples -> DFMF -> crop -> dense samples, and DFMF -> cropped DFMF.
#[test]
fn convert_pipeline_keeps_values_and_orientation() {
    use btf_core::formats::convert::{Crop, to_dense};
    let src = low_rank(3, 3, 10, 8, 2);
    let path = tmp("pipeline.btf");
    write_dfmf(&src, &path, &opts(2, ColourModel::Rgb, Precision::F32), &no_progress).unwrap();
    let file = DfmfFile::open(&path).unwrap();
    let crop = Crop::new(&file, 3, 2, 5, 4).unwrap();
    let dense = to_dense(&crop, Precision::F32, &no_progress).unwrap();
    let want = Crop::new(&src, 3, 2, 5, 4).unwrap();
    assert!(max_diff(&dense, &want) < 1e-5);
    assert!(dense.meta().source.ends_with("crop=3,2,5,4"));
    let again = tmp("pipeline-crop.btf");
    write_dfmf(&crop, &again, &opts(2, ColourModel::Rgb, Precision::F32), &no_progress).unwrap();
    let back = DfmfFile::open(&again).unwrap();
    assert_eq!((back.width(), back.height()), (5, 4));
    assert!(max_diff(&back, &want) < 1e-5);
}

/// The frame survives the file: a relief's texture moves with tilted views the same way after
/// the writer's and the reader's row flips as in the source (btf_core::frame_check).
#[test]
fn a_written_file_keeps_the_frame() {
    use btf_core::frame_check::{FrameVerdict, check_frame};
    let t = 60f32.to_radians();
    let views = DirectionSet::from_angles(
        "tilts",
        vec![
            [0.0, 0.0],
            [t, 0.0],
            [t, std::f32::consts::PI],
            [t, std::f32::consts::FRAC_PI_2],
            [t, -std::f32::consts::FRAC_PI_2],
        ],
    )
    .unwrap();
    let lights = DirectionSet::from_angles("top", vec![[0.0, 0.0]]).unwrap();
    let src = ProceduralBtf::new(Material::Carpet, 48, views, lights, 1).unwrap();
    let before = check_frame(&src).unwrap();
    assert_eq!(before.verdict, FrameVerdict::Agrees, "{before}");
    let (f, _) = factorize(&src, &opts(5, ColourModel::Rgb, Precision::F32), &no_progress).unwrap();
    let after = check_frame(&read(&f)).unwrap();
    assert_eq!(after.verdict, FrameVerdict::Agrees, "{after}");
    for (a, b) in before.shift_x.iter().chain(&before.shift_y).zip(after.shift_x.iter().chain(&after.shift_y)) {
        assert!((a - b).abs() < 0.05, "{before}{after}");
    }
}
