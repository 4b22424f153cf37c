//! A bounded mutation campaign over every parser of untrusted files, run through the `btf`
//! binary as a user would: for each format a valid fixture written by our own writers, then
//! seeded truncations, byte flips and header edits (numbers in the header replaced by huge,
//! zero, negative and fractional ones), each case run under an address-space limit of 4 GB
//! (`prlimit --as`) and a wall-clock limit (`timeout`).
//!
//! Every case must end with exit 0 or exit 1 and, on 1, one `error: ...` message of bounded
//! length that names the file; never a panic, an abort (allocation failure under the limit), a
//! signal, or a hang. Formats: samples and model files (safetensors), checkpoints, UBO2014 DFMF,
//! UBO2003 ZIP, .npy, PNG, glTF and GLB.

use std::path::{Path, PathBuf};
use std::process::Command;

use btf_core::formats::npy::{Array2, write_npy};
use btf_core::formats::ubo2003::{FixtureImage, JpegTransfer, write_ubo2003_zip};
use btf_core::render::{GltfWriteOptions, Mesh, write_gltf};
use btf_core::rng::Rng;

use crate::common::{dir, ok, s};

/// The address-space limit every case runs under, bytes: a 4 GB process cannot allocate what a
/// hostile header claims without the allocation failing (an abort unless it is fallible).
const ADDRESS_SPACE_BYTES: u64 = 4_000_000_000;
/// A case that runs longer than this is a hang: every fixture is tiny (each valid case runs in
/// well under a second).
const CASE_SECONDS: u32 = 60;
/// The longest error message accepted: a message echoes what is wrong, not a whole header.
const MAX_MESSAGE_BYTES: usize = 2000;

/// The mutants of `valid`: truncations, byte flips, header edits (seeded, bounded).
fn mutants(valid: &[u8], seed: u64, per_kind: usize) -> Vec<(String, Vec<u8>)> {
    let mut rng = Rng::new(seed);
    let n = valid.len();
    let mut out = Vec::new();
    let header = n.min(4096);
    let mut cuts = vec![0, 1, 8, n / 4, n / 2, n.saturating_sub(1)];
    cuts.extend((0..per_kind).map(|_| rng.below(header as u32) as usize));
    cuts.sort_unstable();
    cuts.dedup();
    for c in cuts.into_iter().filter(|&c| c < n) {
        out.push((format!("truncated at {c}"), valid[..c].to_vec()));
    }
    for i in 0..per_kind {
        let mut m = valid.to_vec();
        // Half of the flips in the header region, where the sizes are.
        let at = if i % 2 == 0 { rng.below(header as u32) } else { rng.below(n as u32) } as usize;
        m[at] ^= 1 + rng.below(255) as u8;
        out.push((format!("byte {at} flipped"), m));
    }
    // Runs of ASCII digits in the header: the sizes, counts and offsets of text headers.
    let runs: Vec<(usize, usize)> = {
        let mut r = Vec::new();
        let mut i = 0;
        while i < header {
            if valid[i].is_ascii_digit() {
                let j = (i..header).find(|&j| !valid[j].is_ascii_digit()).unwrap_or(header);
                r.push((i, j));
                i = j;
            } else {
                i += 1;
            }
        }
        r
    };
    for k in 0..per_kind.min(runs.len() * 5) {
        let (a, b) = runs[rng.below(runs.len() as u32) as usize];
        let with = ["99999999999999", "0", "4294967296", "-1", "1e30", "18446744073709551615"][k % 6];
        let mut m = valid[..a].to_vec();
        m.extend_from_slice(with.as_bytes());
        m.extend_from_slice(&valid[b..]);
        out.push((format!("number at {a} set to {with}"), m));
    }
    out
}

/// Runs `btf` with `args` under the limits; checks how it ended. `file` must be named by an
/// error message.
fn run_case(what: &str, args: &[&str], file: &Path) {
    let limit = format!("--as={ADDRESS_SPACE_BYTES}");
    let o = Command::new("prlimit")
        .arg(&limit)
        .arg("--")
        .arg("timeout")
        .arg(CASE_SECONDS.to_string())
        .arg(env!("CARGO_BIN_EXE_btf"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("prlimit and timeout (util-linux, coreutils) are needed: {e}"));
    let err = String::from_utf8_lossy(&o.stderr);
    let code = o.status.code();
    assert_ne!(code, Some(124), "{what}: no answer within {CASE_SECONDS} s (a hang): btf {args:?}");
    assert!(code.is_some(), "{what}: killed by a signal ({:?}): btf {args:?}\n{err}", o.status);
    assert!(!err.contains("panicked"), "{what}: a panic: btf {args:?}\n{err}");
    assert!(!err.contains("memory allocation of"), "{what}: an allocation abort: btf {args:?}\n{err}");
    assert!(matches!(code, Some(0 | 1)), "{what}: exit {code:?}: btf {args:?}\n{err}");
    if code == Some(1) {
        let msg =
            err.lines().find(|l| l.starts_with("error: ")).unwrap_or_else(|| panic!("{what}: no error line:\n{err}"));
        assert!(msg.len() <= MAX_MESSAGE_BYTES, "{what}: a {}-byte message: {}", msg.len(), &msg[..200]);
        let name = file.file_name().unwrap().to_string_lossy();
        assert!(err.contains(name.as_ref()), "{what}: the message does not name {name}:\n{err}");
    }
}

/// Writes every mutant of `valid` to `dir/NAME` (one at a time) and runs `args(path)` on it.
fn campaign(dir: &Path, name: &str, valid: &[u8], seed: u64, args: &dyn Fn(&str) -> Vec<String>) -> usize {
    let path = dir.join(name);
    let cases = mutants(valid, seed, 12);
    for (what, bytes) in &cases {
        std::fs::write(&path, bytes).unwrap();
        let a = args(s(&path));
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        run_case(&format!("{name} {what}"), &a, &path);
    }
    cases.len()
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

#[test]
fn every_parser_survives_its_mutants() {
    let d = dir("mutations", "all");
    let o = |n: &str| d.join(n).display().to_string();
    let out = |n: &str| o(&format!("out-{n}"));
    // Fixtures written by our own writers.
    let samples = d.join("samples.safetensors");
    ok(&["generate", "--material", "stone", "--size", "6", "--precision", "f32", "-o", s(&samples)]);
    let model = d.join("model.safetensors");
    ok(&["train", "procedural:stone:8", "-o", s(&model), "--steps", "3", "--batch", "256", "--hidden", "8"]);
    let ckpt = PathBuf::from(format!("{}.ckpt", model.display()));
    let dfmf = d.join("stone.btf");
    ok(&["convert", s(&samples), s(&dfmf), "--components", "4"]);
    let zip = d.join("stone.zip");
    let src = btf_core::formats::samples_file::load_samples(&samples).unwrap();
    write_ubo2003_zip(&src, &zip, FixtureImage::Jpeg { quality: 90, transfer: JpegTransfer::Srgb }, true).unwrap();
    let npy = d.join("queries.npy");
    let mut rng = Rng::new(3);
    let q: Vec<f32> = (0..16).flat_map(|_| [rng.f32(), rng.f32(), 0.1, 0.2, 0.97, -0.3, 0.1, 0.95]).collect();
    write_npy(&npy, &Array2 { rows: 16, cols: 8, data: q }).unwrap();
    let png = d.join("texture.png");
    let img = btf_core::image::Image::from_pixels(
        8,
        8,
        (0..64).map(|i| glam::Vec3::new((i % 8) as f32 / 8.0, (i / 8) as f32 / 8.0, 0.5)).collect(),
    )
    .unwrap();
    img.save(&png, btf_core::image::Tonemap::default()).unwrap();
    let gltf = d.join("quad.gltf");
    let glb = d.join("quad.glb");
    let mesh = Mesh::plane(2.0);
    write_gltf(&mesh, &gltf, &GltfWriteOptions::default()).unwrap();
    write_gltf(&mesh, &glb, &GltfWriteOptions::default()).unwrap();

    let m = s(&model).to_string();
    let mut n = 0;
    n += campaign(&d, "m-samples.safetensors", &read(&samples), 1, &|p| vec!["info".into(), p.into()]);
    n += campaign(&d, "m-model.safetensors", &read(&model), 2, &|p| {
        vec!["query".into(), p.into(), "--in".into(), s(&npy).into(), "--out".into(), out("q.npy")]
    });
    // A checkpoint is read by --resume beside its model path.
    let resume_model = d.join("resume.safetensors");
    n += campaign(&d, "resume.safetensors.ckpt", &read(&ckpt), 3, &|_| {
        vec![
            "train".into(),
            "procedural:stone:8".into(),
            "-o".into(),
            s(&resume_model).into(),
            "--resume".into(),
            "--steps".into(),
            "4".into(),
        ]
    });
    n += campaign(&d, "m-stone.btf", &read(&dfmf), 4, &|p| vec!["slice".into(), p.into(), "-o".into(), out("s.png")]);
    n += campaign(&d, "m-stone.zip", &read(&zip), 5, &|p| vec!["slice".into(), p.into(), "-o".into(), out("z.png")]);
    n += campaign(&d, "m-queries.npy", &read(&npy), 6, &|p| {
        vec!["query".into(), m.clone(), "--in".into(), p.into(), "--out".into(), out("n.npy")]
    });
    n += campaign(&d, "m-texture.png", &read(&png), 7, &|p| {
        vec!["texture".into(), p.into(), "--size".into(), "16x16".into(), "-o".into(), out("t.png")]
    });
    for (name, bytes, seed) in [("m-quad.gltf", read(&gltf), 8), ("m-quad.glb", read(&glb), 9)] {
        n += campaign(&d, name, &bytes, seed, &|p| {
            let scene = p.to_string();
            vec![
                "render".into(),
                m.clone(),
                "--scene".into(),
                scene,
                "--cpu".into(),
                "--size".into(),
                "8x8".into(),
                "-o".into(),
                out("r.png"),
            ]
        });
    }
    println!("{n} mutated files, every one an error naming the file or a success");
}
