//! Helpers of the viewer tests: the GPU skip switch, running `btf view` with a deadline, and
//! image statistics of what it saved.

#![allow(dead_code, reason = "each viewer test file uses its own subset of the helpers")]

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use btf_core::image::{Image, linear_to_srgb};
use btf_core::render::Mesh;
use btf_core::render::gltf::{GltfWriteOptions, write_gltf};

/// Set to 1 to skip the tests that need a GPU adapter (or a virtual X server) on purpose.
pub(crate) const SKIP_VAR: &str = "BTF_SKIP_GPU";

/// The demo material of the tests: tiny and barely trained (what is tested is the viewer).
pub(crate) const DEMO_ARGS: [&str; 4] = ["--demo-size", "16", "--demo-steps", "300"];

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

/// Writes a binary glTF (.glb) of the quad `Mesh::plane(2.0)`: corners (-1, 0, 1), (1, 0, 1),
/// (1, 0, -1), (-1, 0, -1) with uv (0, 0), (1, 0), (1, 1), (0, 1), normal +y, no tangents (the
/// loader computes MikkTSpace ones).
pub(crate) fn write_quad_glb(path: &Path) {
    let opts = GltfWriteOptions { tangents: false, ..GltfWriteOptions::default() };
    write_gltf(&Mesh::plane(2.0), path, &opts).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}
