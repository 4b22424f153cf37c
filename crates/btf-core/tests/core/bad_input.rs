//! Hostile input to the samples file reader: every truncation, seeded byte flips, header edits,
//! wrong versions and shapes. Each must read correctly or fail with a clear error; none may panic
//! or allocate from an unchecked size.

use std::path::PathBuf;

use btf_core::formats::samples_file::{load_samples, save_samples};
use btf_core::formats::tensors::TensorWriter;
use btf_core::{BtfMeta, BtfSamples, DirectionSet, Error, Precision, SampleSource};
use glam::Vec3;

fn tmp(name: &str) -> PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("btf-bad-input");
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn fixture(precision: Precision) -> BtfSamples {
    let d = DirectionSet::from_angles("tiny", vec![[0.0, 0.0], [0.6, 1.0], [1.2, -2.0]]).unwrap();
    let mut b = BtfSamples::zeros(d.clone(), d, 5, 4, precision, BtfMeta::new("fixture")).unwrap();
    for v in 0..3 {
        for l in 0..3 {
            for y in 0..4 {
                for x in 0..5 {
                    b.set(v, l, x, y, Vec3::new(x as f32 * 0.1, y as f32 * 0.2, (v * 3 + l) as f32 * 0.05));
                }
            }
        }
    }
    b
}

#[test]
fn round_trip_both_precisions() {
    for p in [Precision::F16, Precision::F32] {
        let b = fixture(p);
        let path = tmp(&format!("rt-{p:?}.safetensors"));
        save_samples(&b, &path).unwrap();
        let back = load_samples(&path).unwrap();
        assert_eq!(back, b);
        assert_eq!(back.views().name(), "tiny");
    }
}

/// Every truncation length and 2,000 seeded single-byte flips: Ok (then the data must be
/// well-formed) or Err, never a panic.
#[test]
fn truncations_and_flips_never_panic() {
    let path = tmp("mut-src.safetensors");
    save_samples(&fixture(Precision::F16), &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let probe = tmp("mut.safetensors");
    let (mut ok, mut err) = (0, 0);
    for len in 0..bytes.len() {
        std::fs::write(&probe, &bytes[..len]).unwrap();
        match load_samples(&probe) {
            Ok(_) => ok += 1,
            Err(_) => err += 1,
        }
    }
    assert_eq!(ok, 0, "a truncated file must never load");
    let mut s = 0x1234_5678_9abc_def0u64;
    let (mut fok, mut ferr) = (0, 0);
    for _ in 0..2000 {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        let mut m = bytes.clone();
        let i = (s % m.len() as u64) as usize;
        m[i] ^= 1 << ((s >> 32) % 8);
        std::fs::write(&probe, &m).unwrap();
        match load_samples(&probe) {
            Ok(b) => {
                // A flip in the payload may still give a valid file; it must be finite.
                for v in 0..b.views().len() {
                    for l in 0..b.lights().len() {
                        assert!(b.sample(v, l, 0, 0).is_finite());
                    }
                }
                fok += 1
            }
            Err(_) => ferr += 1,
        }
    }
    println!(
        "samples file mutations: {} truncations (0 loaded, {err} errors); 2000 byte flips ({fok} loaded, {ferr} errors)",
        bytes.len()
    );
    assert!(ferr > 0, "some flips (in the header) must be detected");
}

#[test]
fn header_claiming_huge_tensor_is_an_error() {
    // A hand-written header that claims a 10^12-element tensor in a tiny file.
    let header = br#"{"samples":{"dtype":"F32","shape":[1000000,1000000],"data_offsets":[0,4000000000000]}}"#;
    let mut f = (header.len() as u64).to_le_bytes().to_vec();
    f.extend_from_slice(header);
    f.extend_from_slice(&[0u8; 64]);
    let p = tmp("huge.safetensors");
    std::fs::write(&p, &f).unwrap();
    let e = load_samples(&p).unwrap_err();
    assert!(matches!(e, Error::Format { .. }), "{e}");
}

#[test]
fn wrong_format_version_and_shapes_have_their_own_errors() {
    let d = [0.0f32, 0.0];
    let write = |path: &PathBuf, format: &str, version: &str, shape: &[usize]| {
        let n: usize = shape.iter().product();
        let mut w = TensorWriter::new();
        w.meta("format", format)
            .meta("format_version", version)
            .meta("meta", serde_json::to_string(&BtfMeta::new("x")).unwrap())
            .f32("view_angles", &[1, 2], &d)
            .f32("light_angles", &[1, 2], &d)
            .f32("samples", shape, &vec![0.5; n]);
        w.write(path).unwrap();
    };
    let p = tmp("v.safetensors");
    write(&p, "btf-synth.samples", "99", &[1, 1, 2, 2, 3]);
    let e = load_samples(&p).unwrap_err();
    assert!(matches!(e, Error::UnsupportedVersion { .. }), "{e}");
    write(&p, "btf-synth.model", "1", &[1, 1, 2, 2, 3]);
    assert!(load_samples(&p).unwrap_err().to_string().contains("expected 'btf-synth.samples'"));
    write(&p, "btf-synth.samples", "1", &[1, 2, 2, 2, 3]);
    assert!(load_samples(&p).unwrap_err().to_string().contains("expected [1, 1, height, width, 3]"));
    write(&p, "btf-synth.samples", "1", &[1, 1, 2, 2, 4]);
    assert!(load_samples(&p).is_err());
    write(&p, "btf-synth.samples", "1", &[1, 1, 2, 2, 3]);
    assert!(load_samples(&p).is_ok());
}

#[test]
fn nan_values_and_directions_are_errors() {
    let p = tmp("nan.safetensors");
    let mut w = TensorWriter::new();
    w.meta("format", "btf-synth.samples")
        .meta("format_version", "1")
        .meta("meta", serde_json::to_string(&BtfMeta::new("x")).unwrap())
        .f32("view_angles", &[1, 2], &[0.0, 0.0])
        .f32("light_angles", &[1, 2], &[0.0, 0.0])
        .f32("samples", &[1, 1, 1, 1, 3], &[0.0, f32::NAN, 0.0]);
    w.write(&p).unwrap();
    assert!(matches!(load_samples(&p).unwrap_err(), Error::NonFinite { .. }));
    let mut w = TensorWriter::new();
    w.meta("format", "btf-synth.samples")
        .meta("format_version", "1")
        .meta("meta", serde_json::to_string(&BtfMeta::new("x")).unwrap())
        .f32("view_angles", &[1, 2], &[2.5, 0.0]) // theta beyond pi/2: below the horizon
        .f32("light_angles", &[1, 2], &[0.0, 0.0])
        .f32("samples", &[1, 1, 1, 1, 3], &[0.0, 0.0, 0.0]);
    w.write(&p).unwrap();
    let e = load_samples(&p).unwrap_err().to_string();
    assert!(e.contains("view_angles"), "{e}");
}

#[test]
fn missing_file_and_garbage() {
    assert!(matches!(load_samples(&tmp("does-not-exist")).unwrap_err(), Error::Io { .. }));
    let p = tmp("garbage.safetensors");
    std::fs::write(&p, b"hello, this is not a tensor file at all").unwrap();
    assert!(matches!(load_samples(&p).unwrap_err(), Error::Format { .. }));
    std::fs::write(&p, b"").unwrap();
    assert!(load_samples(&p).is_err());
}
