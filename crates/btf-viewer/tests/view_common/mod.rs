//! Helpers of the viewer tests: the GPU skip switch, running `btf view` with a deadline, and
//! image statistics of what it saved.

#![allow(dead_code, reason = "each viewer test file uses its own subset of the helpers")]

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use btf_core::image::{Image, linear_to_srgb};

/// Set to 1 to skip the tests that need a GPU adapter (or a virtual X server) on purpose.
pub(crate) const SKIP_VAR: &str = "BTF_SKIP_GPU";

/// The demo material of the tests: tiny and barely trained (what is tested is the viewer).
pub(crate) const DEMO_ARGS: [&str; 4] = ["--demo-size", "16", "--demo-steps", "20"];

/// The longest a viewer run may take before the test kills it and fails.
pub(crate) const RUN_DEADLINE: Duration = Duration::from_secs(420);

/// True (with a note) when the GPU tests are skipped on purpose.
pub(crate) fn skipped(test: &str) -> bool {
    let skip = std::env::var_os(SKIP_VAR).is_some_and(|v| v == "1");
    if skip {
        eprintln!("{test}: skipped ({SKIP_VAR}=1)");
    }
    skip
}

/// Runs `cmd` to completion or kills it at [`RUN_DEADLINE`] (then fails the test).
pub(crate) fn run_with_deadline(mut cmd: Command) -> Output {
    let what = format!("{cmd:?}");
    // A private runtime folder silences the software Vulkan driver's WSI warnings.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        let d = std::env::temp_dir().join(format!("btf-view-runtime-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        cmd.env("XDG_RUNTIME_DIR", d);
    }
    let mut child =
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap_or_else(|e| panic!("starting {what}: {e}"));
    let start = Instant::now();
    loop {
        if child.try_wait().expect("waiting for the viewer").is_some() {
            return child.wait_with_output().expect("collecting the viewer's output");
        }
        if start.elapsed() > RUN_DEADLINE {
            let _ = child.kill();
            let o = child.wait_with_output().expect("collecting the viewer's output");
            panic!(
                "{what} ran past {RUN_DEADLINE:?} and was killed:\n{}{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Asserts success and no panic; returns stdout followed by stderr.
pub(crate) fn expect_success(o: &Output, what: &str) -> String {
    let all = String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{what} failed ({}):\n{all}", o.status);
    assert!(!all.contains("panicked"), "{what} panicked:\n{all}");
    all
}

/// An image's pixels as sRGB-encoded values in [0, 1] (what a PNG stores), channel by channel.
pub(crate) fn encoded(img: &Image) -> Vec<f64> {
    img.pixels().iter().flat_map(|p| p.to_array()).map(|c| linear_to_srgb(c) as f64).collect()
}

/// Loads a PNG, failing the test with the path when it cannot.
pub(crate) fn load(path: &Path) -> Image {
    assert!(path.exists(), "{} was not written", path.display());
    Image::load(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

/// Standard deviation of the encoded values, in 8-bit levels.
pub(crate) fn std_levels(img: &Image) -> f64 {
    let v = encoded(img);
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt() * 255.0
}

/// Mean absolute difference of the encoded values, in 8-bit levels (sizes must match).
pub(crate) fn mean_diff_levels(a: &Image, b: &Image) -> f64 {
    assert_eq!((a.width(), a.height()), (b.width(), b.height()), "comparing images of different sizes");
    let (x, y) = (encoded(a), encoded(b));
    x.iter().zip(&y).map(|(p, q)| (p - q).abs()).sum::<f64>() / x.len() as f64 * 255.0
}

/// The sub-image of `img` in the box (x0, y0)..(x1, y1) given as fractions of its size.
pub(crate) fn crop(img: &Image, x0: f32, y0: f32, x1: f32, y1: f32) -> Image {
    let (w, h) = (img.width() as f32, img.height() as f32);
    let (ax, ay, bx, by) = ((x0 * w) as u32, (y0 * h) as u32, (x1 * w) as u32, (y1 * h) as u32);
    let mut out = Image::new(bx - ax, by - ay).unwrap();
    for y in ay..by {
        for x in ax..bx {
            out.set(x - ax, y - ay, img.get(x, y));
        }
    }
    out
}

/// Writes a binary glTF (.glb) of the quad `Mesh::plane(2.0)` is: corners (-1, 0, 1), (1, 0, 1),
/// (1, 0, -1), (-1, 0, -1) with uv (0, 0), (1, 0), (1, 1), (0, 1), normal +y, no tangents (the
/// loader computes MikkTSpace ones).
pub(crate) fn write_quad_glb(path: &Path) {
    let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let mut bin = f32s(&[-1., 0., 1., 1., 0., 1., 1., 0., -1., -1., 0., -1.]);
    bin.extend(f32s(&[0., 1., 0., 0., 1., 0., 0., 1., 0., 0., 1., 0.]));
    bin.extend(f32s(&[0., 0., 1., 0., 1., 1., 0., 1.]));
    bin.extend([0u16, 1, 2, 0, 2, 3].iter().flat_map(|i| i.to_le_bytes()));
    bin.resize(bin.len().next_multiple_of(4), 0);
    let json = serde_json::json!({
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2}, "indices": 3}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 48},
            {"buffer": 0, "byteOffset": 96, "byteLength": 32},
            {"buffer": 0, "byteOffset": 128, "byteLength": 12}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-1, 0, -1], "max": [1, 0, 1]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 3, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    let mut text = serde_json::to_vec(&json).unwrap();
    text.resize(text.len().next_multiple_of(4), b' ');
    let total = 12 + 8 + text.len() + 8 + bin.len();
    let mut glb = Vec::with_capacity(total);
    glb.extend(b"glTF");
    glb.extend(2u32.to_le_bytes());
    glb.extend((total as u32).to_le_bytes());
    glb.extend((text.len() as u32).to_le_bytes());
    glb.extend(b"JSON");
    glb.extend(&text);
    glb.extend((bin.len() as u32).to_le_bytes());
    glb.extend(b"BIN\0");
    glb.extend(&bin);
    std::fs::write(path, glb).unwrap();
}
