//! Hostile and careless input, one test per class of failure: what must never happen (a panic,
//! an abort on allocation failure, a hang, reading outside a glTF file's folder, destroying an
//! input, inf or NaN written with exit 0) and what should not (stale temporary files, values out
//! of range accepted, memory used before a size is checked, misleading messages). Each case
//! runs the `btf` binary; the allocation cases run under an address-space limit.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use btf_core::render::{GltfWriteOptions, Mesh, write_gltf};

use crate::common::{btf, dir, fails, ok, s};

/// The address-space limit of the allocation cases: what a careless request would exceed.
const ADDRESS_SPACE_BYTES: u64 = 4_000_000_000;

/// Runs `btf` under the address-space limit and a wall-clock limit of `seconds`.
fn limited(args: &[&str], seconds: u32) -> Output {
    Command::new("prlimit")
        .arg(format!("--as={ADDRESS_SPACE_BYTES}"))
        .arg("--")
        .arg("timeout")
        .arg(seconds.to_string())
        .arg(env!("CARGO_BIN_EXE_btf"))
        .args(args)
        .output()
        .expect("prlimit (util-linux) and timeout (coreutils) are needed")
}

/// Runs `btf` under the limits and expects a clean error containing `needle`.
fn refused(args: &[&str], needle: &str) {
    let o = limited(args, 60);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(124), "btf {args:?} did not end within 60 s");
    // 1: an error of the command; 2: clap's usage error (a value out of the option's range).
    assert!(matches!(o.status.code(), Some(1 | 2)), "btf {args:?} ended with {:?}:\n{err}", o.status);
    assert!(err.contains(needle), "btf {args:?}: expected '{needle}' in:\n{err}");
    assert!(!err.contains("panicked") && !err.contains("memory allocation"), "{err}");
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// A PNG that declares `w` x `h` RGB pixels and holds one tiny (incomplete) IDAT chunk: a few
/// hundred bytes claiming gigabytes.
fn png_declaring(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        out.extend_from_slice(&body);
        out.extend_from_slice(&crc32(&body).to_be_bytes());
    };
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &[0x78, 0x01, 0x01, 0x00, 0x00, 0xff, 0xff]);
    chunk(b"IEND", &[]);
    out
}

/// A tiny trained model (the shape every case below needs).
fn tiny_model(d: &Path) -> PathBuf {
    let m = d.join("m.safetensors");
    ok(&["train", "procedural:stone:8", "-o", s(&m), "--steps", "2", "--batch", "256", "--hidden", "8"]);
    m
}

#[test]
fn never_a_panic_abort_or_hang() {
    let d = dir("hostile", "never");
    let m = tiny_model(&d);
    // A duration that does not fit a Duration.
    fails(&["train", "procedural:stone:8", "-o", s(&d.join("t.safetensors")), "--time", "1e20s"], "at most a year");
    // Sizes that drive allocations, under a 4 GB address space.
    let big = d.join("big.png");
    std::fs::write(&big, png_declaring(16384, 8192)).unwrap();
    refused(&["texture", s(&big), "-o", s(&d.join("o.png"))], "declares 16384x8192 pixels");
    let wide = d.join("wide.png");
    std::fs::write(&wide, png_declaring(16384, 2048)).unwrap();
    refused(&["texture", s(&wide), "-o", s(&d.join("o.png"))], "synthesis examples are read up to 16777216 pixels");
    refused(
        &["render", s(&m), "--cpu", "--size", "20000x20000", "-o", s(&d.join("r.png"))],
        "pixels; a frame has at most",
    );
    refused(
        &["train", "procedural:stone:8", "-o", s(&d.join("b.safetensors")), "--blur", "1e9", "--steps", "1"],
        "blur 1000000000 texels outside",
    );
    let small = d.join("small.png");
    btf_core::image::Image::new(16, 16).unwrap().save(&small, btf_core::image::Tonemap::default()).unwrap();
    refused(
        &["texture", s(&small), "--method", "quilt", "--quilt-size", "1000", "-o", s(&d.join("q.png"))],
        "ask for a smaller quilt size",
    );
    refused(
        &["texture", s(&small), "--method", "quilt", "--quilt-size", "2000", "-o", s(&d.join("q.png"))],
        "quilt size 2000 outside",
    );
    // Work far beyond the input's size.
    refused(
        &["convert", "procedural:stone:4", s(&d.join("c.btf")), "--power-iterations", "1000000"],
        "--power-iterations",
    );
    let o = limited(
        &[
            "train",
            "procedural:stone:8",
            "-o",
            s(&d.join("dir.safetensors")),
            "--dir-resolution",
            "512",
            "--dir-channels",
            "32",
            "--batch",
            "16",
            "--steps",
            "3",
        ],
        60,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Writes a one-quad .gltf with its buffer in `buffer.bin` beside it, then sets buffer 0's URI.
fn gltf_with_uri(d: &Path, name: &str, uri: &str, byte_length: Option<u64>) -> PathBuf {
    let p = d.join(name);
    let opts = GltfWriteOptions { external_buffer: Some("buffer.bin".into()), ..GltfWriteOptions::default() };
    write_gltf(&Mesh::plane(1.0), &p, &opts).unwrap();
    let mut doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    doc["buffers"][0]["uri"] = serde_json::json!(uri);
    if let Some(n) = byte_length {
        doc["buffers"][0]["byteLength"] = serde_json::json!(n);
    }
    std::fs::write(&p, doc.to_string()).unwrap();
    p
}

#[test]
fn gltf_buffers_stay_inside_the_files_folder() {
    let d = dir("hostile", "gltf");
    let m = tiny_model(&d);
    let inner = d.join("inner");
    std::fs::create_dir_all(&inner).unwrap();
    // A buffer beside the folder, reachable only by escaping it.
    gltf_with_uri(&d, "outer.gltf", "buffer.bin", None);
    std::fs::copy(d.join("buffer.bin"), d.join("outside.bin")).unwrap();
    let render = |scene: &Path| {
        vec![
            "render".to_string(),
            s(&m).into(),
            "--scene".into(),
            s(scene).into(),
            "--cpu".into(),
            "--size".into(),
            "8x8".into(),
            "-o".into(),
            s(&d.join("r.png")).into(),
        ]
    };
    let run = |scene: &Path, needle: &str| {
        let a = render(scene);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        fails(&a, needle);
    };
    for (name, uri) in [
        ("abs.gltf", "/etc/passwd"),
        ("dotdot.gltf", "../outside.bin"),
        ("escaped.gltf", "%2E%2E%2Foutside.bin"),
        ("slash.gltf", "..%2Foutside.bin"),
        ("scheme.gltf", "file:///etc/passwd"),
    ] {
        run(&gltf_with_uri(&inner, name, uri, None), "only data URIs and relative paths inside");
    }
    // A link out of the folder.
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(d.join("outside.bin"), inner.join("link.bin")).unwrap();
        run(&gltf_with_uri(&inner, "link.gltf", "link.bin", None), "leads out of the glTF file's folder");
        std::os::unix::fs::symlink("/dev/zero", inner.join("zero.bin")).unwrap();
        run(&gltf_with_uri(&inner, "zero.gltf", "zero.bin", None), "leads out of the glTF file's folder");
    }
    // A FIFO is not a regular file (reading one would block forever).
    let fifo = inner.join("fifo.bin");
    if Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success()) {
        let p = gltf_with_uri(&inner, "fifo.gltf", "fifo.bin", None);
        let a = render(&p);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let o = limited(&a, 30);
        assert_eq!(o.status.code(), Some(1), "a FIFO buffer: {:?}", o.status);
        assert!(String::from_utf8_lossy(&o.stderr).contains("not a regular file"));
    }
    // At most byteLength is read: a 140-byte buffer that points at a large file reads 140.
    let large = inner.join("large.bin");
    let mut bytes = std::fs::read(inner.join("buffer.bin")).unwrap();
    bytes.resize(50 << 20, 0);
    std::fs::write(&large, bytes).unwrap();
    let p = gltf_with_uri(&inner, "large.gltf", "large.bin", None);
    let a = render(&p);
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    let o =
        Command::new("prlimit").args(["--as=600000000", "--", env!("CARGO_BIN_EXE_btf")]).args(&a).output().unwrap();
    assert!(o.status.success(), "reads only byteLength of a large buffer: {}", String::from_utf8_lossy(&o.stderr));
    // Declared lengths and versions that no valid file has.
    run(&gltf_with_uri(&inner, "len0.gltf", "buffer.bin", Some(0)), "byteLength 0");
    run(&gltf_with_uri(&inner, "len1.gltf", "buffer.bin", Some(1)), "byteLength 1");
    let v1 = gltf_with_uri(&inner, "v1.gltf", "buffer.bin", None);
    let text = std::fs::read_to_string(&v1).unwrap().replace("\"version\":\"2.0\"", "\"version\":\"1.0\"");
    std::fs::write(&v1, text).unwrap();
    run(&v1, "asset.version is \"1.0\"");
    let glb = inner.join("short.glb");
    write_gltf(&Mesh::plane(1.0), &glb, &GltfWriteOptions::default()).unwrap();
    let mut b = std::fs::read(&glb).unwrap();
    b[8..12].copy_from_slice(&20u32.to_le_bytes());
    std::fs::write(&glb, b).unwrap();
    run(&glb, "the GLB header says 20 bytes");
}

#[test]
fn inputs_are_never_overwritten() {
    let d = dir("hostile", "inputs");
    let data = d.join("data.safetensors");
    ok(&["generate", "--material", "stone", "--size", "6", "-o", s(&data)]);
    let before = std::fs::read(&data).unwrap();
    fails(&["train", s(&data), "-o", s(&data), "--steps", "1"], "refusing to overwrite it");
    let link = d.join("link.safetensors");
    std::fs::hard_link(&data, &link).unwrap();
    fails(&["train", s(&data), "-o", s(&link), "--steps", "1"], "refusing to overwrite it");
    let m = tiny_model(&d);
    let q = d.join("q.npy");
    btf_core::formats::npy::write_npy(
        &q,
        &btf_core::formats::npy::Array2 { rows: 1, cols: 8, data: vec![0.5, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0] },
    )
    .unwrap();
    let model_before = std::fs::read(&m).unwrap();
    fails(&["query", s(&m), "--in", s(&q), "--out", s(&m)], "must end in .npy");
    fails(&["query", s(&m), "--in", s(&q), "--out", s(&q)], "refusing to overwrite it");
    fails(&["slice", s(&data), "-o", s(&d.join("x.safetensors"))], "must end in .png or .exr");
    assert_eq!(std::fs::read(&data).unwrap(), before, "the samples survive");
    assert_eq!(std::fs::read(&m).unwrap(), model_before, "the model survives");
    // A folder that does not exist is an error, not created.
    fails(&["slice", s(&data), "-o", s(&d.join("no/such/x.png"))], "does not exist");
    assert!(!d.join("no").exists());
}

#[test]
fn non_finite_results_are_errors() {
    let d = dir("hostile", "nonfinite");
    let m = tiny_model(&d);
    // Finite but huge weights overflow to inf in the first layer.
    let (model, info) = btf_core::model::file::load_model(&m).unwrap();
    let mut p = model.mlp().params();
    p.iter_mut().for_each(|v| *v = 3e38);
    let mut huge = model.clone();
    huge.set_mlp_params(&p).unwrap();
    let hm = d.join("huge.safetensors");
    btf_core::model::file::save_model(&huge, &info, &hm).unwrap();
    let q = d.join("q.npy");
    btf_core::formats::npy::write_npy(
        &q,
        &btf_core::formats::npy::Array2 { rows: 1, cols: 8, data: vec![0.5, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0] },
    )
    .unwrap();
    fails(&["query", s(&hm), "--in", s(&q), "--out", s(&d.join("o.npy"))], "non-finite output");
    assert!(!d.join("o.npy").exists());
    fails(&["eval", s(&hm), "procedural:stone:8"], "non-finite output");
    // A checkpoint that claims a step beyond its own plan.
    let ck = PathBuf::from(format!("{}.ckpt", m.display()));
    let f = btf_core::formats::tensors::TensorFile::open(&ck).unwrap();
    let mut meta = f.metadata().clone();
    meta.insert("checkpoint_step".into(), "999999999999".into());
    drop(f);
    rewrite_metadata(&ck, &meta);
    fails(&["train", "procedural:stone:8", "-o", s(&m), "--resume"], "beyond the 2 steps");
    // Resuming with flags that differ from the checkpoint's is an error, not ignored.
    let m2 = d.join("m2.safetensors");
    ok(&["train", "procedural:stone:8", "-o", s(&m2), "--steps", "2", "--batch", "256", "--hidden", "8"]);
    fails(
        &["train", "procedural:stone:8", "-o", s(&m2), "--resume", "--steps", "4", "--hidden", "16"],
        "--hidden: asked [16]",
    );
    fails(
        &["train", "procedural:stone:8", "-o", s(&m2), "--resume", "--steps", "4", "--repr", "neumip"],
        "--repr: asked neumip",
    );
}

/// Rewrites a safetensors file's metadata, keeping its tensors.
fn rewrite_metadata(path: &Path, meta: &std::collections::HashMap<String, String>) {
    let b = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(&b[8..8 + n]).unwrap();
    header.insert("__metadata__".into(), serde_json::to_value(meta).unwrap());
    let mut h = serde_json::to_vec(&serde_json::Value::Object(header)).unwrap();
    while !(8 + h.len()).is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&h);
    out.extend_from_slice(&b[8 + n..]);
    std::fs::write(path, out).unwrap();
}

#[test]
fn stale_temporaries_are_cleaned() {
    let d = dir("hostile", "temps");
    let m = d.join("m.safetensors");
    // What a killed writer leaves: `.NAME.PID.tmp` of a process that no longer runs.
    let stale = [d.join(".m.safetensors.0.tmp"), d.join(".m.safetensors.ckpt.0.tmp")];
    for p in &stale {
        std::fs::write(p, vec![0u8; 1 << 16]).unwrap();
    }
    ok(&["train", "procedural:stone:8", "-o", s(&m), "--steps", "2", "--batch", "256", "--hidden", "8"]);
    for p in &stale {
        assert!(!p.exists(), "{} is left behind", p.display());
    }
    std::fs::write(&stale[1], b"x").unwrap();
    ok(&["train", "procedural:stone:8", "-o", s(&m), "--steps", "3", "--resume"]);
    assert!(!stale[1].exists(), "--resume cleans the checkpoint's stale temporaries");
}

#[test]
fn values_out_of_range_are_refused() {
    let d = dir("hostile", "range");
    let png = d.join("t.png");
    btf_core::image::Image::new(16, 16).unwrap().save(&png, btf_core::image::Tonemap::default()).unwrap();
    let o = s(&d.join("o.png")).to_string();
    for (flag, value, needle) in [
        ("--contrast", "1", "hex contrast 1 outside"),
        ("--contrast", "nan", "hex contrast NaN outside"),
        ("--rotation", "2", "hex rotation 2 outside"),
        ("--exposure", "nan", "exposure NaN"),
        ("--exposure", "0", "exposure 0"),
        ("--lut-width", "3", "LUT width 3 outside"),
    ] {
        fails(&["texture", s(&png), flag, value, "-o", &o], needle);
    }
    let t = s(&d.join("m.safetensors")).to_string();
    fails(&["train", "procedural:stone:8", "-o", &t, "--blur", "nan"], "blur NaN texels outside");
    fails(&["train", "procedural:stone:8", "-o", &t, "--lr-mlp", "0"], "learning rates");
    fails(&["eval", "x.safetensors", "procedural:stone:8", "--max-samples", "0"], "--max-samples");
    fails(&["generate", "--size", "4096", "-o", s(&d.join("g.safetensors"))], "limit of a dense container");
    // Files whose metadata disagrees with what they hold, or says nothing of their version.
    let pca = d.join("pca.safetensors");
    ok(&["train", "procedural:stone:8", "--repr", "pca", "--components", "2", "-o", s(&pca)]);
    let meta = btf_core::formats::tensors::TensorFile::open(&pca).unwrap().metadata().clone();
    let mut no_version = meta.clone();
    no_version.remove("format_version");
    rewrite_metadata(&pca, &no_version);
    fails(&["info", s(&pca)], "metadata entry 'format_version' is missing");
    let mut unknown = meta;
    unknown.insert("format_version".into(), "7".into());
    rewrite_metadata(&pca, &unknown);
    fails(&["info", s(&pca)], "unsupported version 7");
    let samples = d.join("s.safetensors");
    ok(&["generate", "--material", "stone", "--size", "4", "-o", s(&samples)]);
    let mut meta = btf_core::formats::tensors::TensorFile::open(&samples).unwrap().metadata().clone();
    meta.insert("view_set".into(), "ubo151".into());
    rewrite_metadata(&samples, &meta);
    fails(&["info", s(&samples)], "metadata 'view_set' says ubo151");
}

#[test]
fn messages_say_what_is_wrong_once() {
    let d = dir("hostile", "messages");
    let m = tiny_model(&d);
    let o = btf(&["synth", s(&m), "--size", "16384x16384", "-o", s(&d.join("s.png"))]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("268435456 pixels") && err.contains("more than the"), "{err}");
    let missing = d.join("missing.safetensors");
    let o = btf(&["info", s(&missing)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.matches("No such file or directory").count(), 1, "said once: {err}");
    // slice reads every BTF file by its content.
    let data = d.join("data.safetensors");
    ok(&["generate", "--material", "stone", "--size", "6", "-o", s(&data)]);
    let btf_file = d.join("data.btf");
    ok(&["convert", s(&data), s(&btf_file), "--components", "4"]);
    ok(&["slice", s(&btf_file), "-o", s(&d.join("s.png"))]);
    // A tensor's problem names the tensor.
    let mut b = std::fs::read(&m).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(b[8..8 + n].to_vec()).unwrap();
    let at = header.find("\"plane_u\"").unwrap();
    let dt = at + header[at..].find("F32").unwrap();
    b[8 + dt..8 + dt + 3].copy_from_slice(b"I32");
    let bad = d.join("bad.safetensors");
    std::fs::write(&bad, b).unwrap();
    fails(&["info", s(&bad)], "tensor 'plane_u'");
}
