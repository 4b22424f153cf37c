//! `btf render` end to end: tiny images of the built-in scenes on the software adapter, the CPU
//! reference of the plane, a glTF file, and the errors a user can make.
//!
//! The GPU cases need the software Vulkan driver (`mesa-vulkan-drivers libvulkan1`);
//! `BTF_SKIP_GPU=1` skips them explicitly.

use std::path::Path;

use crate::common::{dir as dir_in, fails, ok_all, s};
use btf_core::image::Image;
use btf_core::render::Mesh;
use btf_core::render::gltf::{GltfWriteOptions, write_gltf};

fn dir(name: &str) -> std::path::PathBuf {
    dir_in("cli-render", name)
}

/// A tiny trained model (6 steps), as the other command-line tests make one.
fn model(d: &std::path::Path) -> std::path::PathBuf {
    let m = d.join("m.safetensors");
    ok_all(&["train", "procedural:leather:16", "-o", s(&m), "--steps", "6", "--batch", "2048", "--hidden", "16,16"]);
    m
}

fn gpu_skipped() -> bool {
    let skip = std::env::var("BTF_SKIP_GPU").is_ok_and(|v| v == "1");
    if skip {
        eprintln!("BTF_SKIP_GPU=1: skipping the GPU renders on request");
    }
    skip
}

/// The fraction of pixels that are not black (a 6-step model is dark, not blank).
fn lit_fraction(img: &Image) -> f32 {
    img.pixels().iter().filter(|p| p.max_element() > 0.0).count() as f32 / img.pixels().len() as f32
}

#[test]
fn help_names_scenes_methods_and_the_cpu_reference() {
    let h = ok_all(&["--help"]);
    assert!(h.contains("render"), "{h}");
    let r = ok_all(&["render", "--help"]);
    for word in [
        "plane",
        "sphere",
        "cloth",
        ".gltf",
        ".glb",
        "histogram",
        "hex",
        "quilt",
        "--cpu",
        "dir:AZ,EL",
        "point:X,Y,Z",
        "below",
    ] {
        assert!(r.contains(word), "render --help lacks '{word}':\n{r}");
    }
}

#[test]
fn renders_the_built_in_scenes_and_the_plane_on_the_cpu() {
    let d = dir("scenes");
    let m = model(&d);
    // The CPU reference of the plane, EXR.
    let cpu = d.join("plane-cpu.exr");
    ok_all(&["render", s(&m), "--scene", "plane", "--method", "tiling", "--size", "24x16", "--cpu", "-o", s(&cpu)]);
    let cpu_img = Image::load(&cpu).unwrap();
    assert_eq!((cpu_img.width(), cpu_img.height()), (24, 16));
    if gpu_skipped() {
        return;
    }
    // The plane on the software GPU, with extra arguments, into `out`: the log.
    let plane_gpu = |out: &Path, extra: &[&str]| {
        let mut a = vec!["render", s(&m), "--scene", "plane", "--method", "tiling", "--size", "24x16", "--software"];
        a.extend_from_slice(extra);
        a.extend(["-o", s(out)]);
        ok_all(&a)
    };
    let gpu = d.join("plane-gpu.exr");
    let log = plane_gpu(&gpu, &[]);
    assert!(log.contains("adapter") && log.contains("software"), "{log}");
    let gpu_img = Image::load(&gpu).unwrap();
    // The same scene on both: raster vs ray differ by float rounding in the interior and by
    // coverage rules at the plane's edge; the means agree within 2%.
    let (a, b) = (cpu_img.mean(), gpu_img.mean());
    assert!(a.min_element() > 0.0 && ((a - b).abs() / a).max_element() < 0.02, "cpu mean {a}, gpu mean {b}");
    // The forward path and the int8 MLP from the command line: the forward image is the
    // deferred one (`parity_render.rs` checks it to the bit), int8 within its quantization error.
    let forward = d.join("plane-gpu-forward-int8.exr");
    let log = plane_gpu(&forward, &["--path", "forward", "--mlp", "int8"]);
    assert!(log.contains("(forward)") && log.contains("int8"), "{log}");
    let c = Image::load(&forward).unwrap().mean();
    assert!(((c - b).abs() / b).max_element() < 0.02, "forward int8 mean {c}, deferred f32 mean {b}");
    for (scene, light) in [("sphere", "dir:30,50"), ("cloth", "point:0.5,1.5,0.5")] {
        let out = d.join(format!("{scene}.png"));
        let render = |device: &str, out: &Path| {
            let mut a = vec!["render", s(&m), "--scene", scene, "--method", "histogram", "--light", light];
            a.extend(["--intensity", "2", "--camera", "-20,40", "--size", "32x24", device, "-o", s(out)]);
            ok_all(&a)
        };
        render("--software", &out);
        // The CPU reference ray-casts the same triangles: the means agree within 3% (edges follow
        // different coverage rules; 8-bit PNG).
        let cpu_out = d.join(format!("{scene}-cpu.png"));
        render("--cpu", &cpu_out);
        let (a, b) = (Image::load(&cpu_out).unwrap().mean(), Image::load(&out).unwrap().mean());
        assert!(((a - b).abs() / a).max_element() < 0.03, "{scene}: cpu mean {a}, gpu mean {b}");
        let img = Image::load(&out).unwrap();
        assert_eq!((img.width(), img.height()), (32, 24));
        assert!(lit_fraction(&img) > 0.2, "{scene}: {} of the pixels are not black", lit_fraction(&img));
        if scene == "sphere" {
            // The corners see no surface: black.
            assert_eq!(img.get(0, 0), glam::Vec3::ZERO, "the corner is not background");
        }
    }
}

#[test]
fn renders_a_gltf_file_and_reports_bad_input() {
    let d = dir("gltf");
    let m = model(&d);
    // A quad as .gltf with a base64 buffer: positions, normals, uvs (no tangents: MikkTSpace).
    let good = d.join("quad.gltf");
    let no_uv = d.join("no-uv.gltf");
    let quad = GltfWriteOptions { tangents: false, ..GltfWriteOptions::default() };
    write_gltf(&Mesh::plane(2.0), &good, &quad).unwrap();
    write_gltf(&Mesh::plane(2.0), &no_uv, &GltfWriteOptions { uvs: false, ..quad }).unwrap();
    let out = d.join("quad.png");
    fails(&["render", s(&m), "--scene", s(&no_uv), "--size", "8x8", "-o", s(&out)], "TEXCOORD_0");
    fails(&["render", s(&m), "--scene", s(&no_uv), "--size", "8x8", "-o", s(&out)], "no-uv.gltf");
    // A file as users have them (the Khronos Duck's camera has no `type`; a helper primitive
    // without uvs beside the quad): skipped with warnings that name them, the quad rendered.
    let messy = d.join("messy.gltf");
    write_gltf(&Mesh::plane(2.0), &messy, &GltfWriteOptions { tangents: false, ..GltfWriteOptions::default() })
        .unwrap();
    let mut doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&messy).unwrap()).unwrap();
    doc["cameras"] = serde_json::json!([{ "perspective": { "yfov": 0.66, "znear": 0.01 } }]);
    let mut helper = doc["meshes"][0]["primitives"][0].clone();
    helper["attributes"].as_object_mut().unwrap().remove("TEXCOORD_0");
    doc["meshes"][0]["primitives"].as_array_mut().unwrap().push(helper);
    std::fs::write(&messy, serde_json::to_vec(&doc).unwrap()).unwrap();
    let messy_png = d.join("messy.png");
    let log = ok_all(&["render", s(&m), "--scene", s(&messy), "--size", "16x16", "--cpu", "-o", s(&messy_png)]);
    assert!(log.contains("warning: cameras[0]") && log.contains("primitive 1: no TEXCOORD_0"), "{log}");
    // The automatic exposure: the lit pixels' 99th luminance percentile at linear 0.9, so the
    // brightest pixels of even a 6-step model are near white (sRGB 0.955), not dark.
    assert!(log.contains("(automatic"), "{log}");
    let img = Image::load(&messy_png).unwrap();
    let brightest = img.pixels().iter().map(|&p| btf_core::image::luminance(p)).fold(0.0, f32::max);
    assert!(brightest > 0.8, "the brightest pixel's luminance is {brightest}");
    fails(&["render", s(&m), "--scene", "cube", "-o", s(&out)], "expected plane, sphere, cloth");
    fails(&["render", s(&m), "--light", "dir:30", "-o", s(&out)], "dir:AZ,EL");
    fails(&["render", s(&m), "--size", "8x8", "--cpu", "-o", s(&d.join("x.jpg"))], ".png or .exr");
    fails(&["render", s(&d.join("missing.safetensors")), "--cpu", "-o", s(&out)], "missing.safetensors");
    if gpu_skipped() {
        return;
    }
    ok_all(&["render", s(&m), "--scene", s(&good), "--method", "hex", "--size", "24x24", "--software", "-o", s(&out)]);
    let img = Image::load(&out).unwrap();
    assert!(lit_fraction(&img) > 0.2, "the glTF quad: {} of the pixels are not black", lit_fraction(&img));
}

/// The material itself as ground truth: `procedural:...` renders it alone, `--truth` beside a
/// model with the difference and the PSNR; the errors a user can make.
#[test]
fn renders_the_procedural_truth_and_compares_a_model_with_it() {
    let d = dir("truth");
    let m = model(&d);
    let truth = d.join("truth.exr");
    let log = ok_all(&["render", "procedural:leather:16", "--size", "24x16", "-o", s(&truth)]);
    assert!(log.contains("ground truth"), "{log}");
    let t = Image::load(&truth).unwrap();
    assert_eq!((t.width(), t.height()), (24, 16));
    assert!(lit_fraction(&t) > 0.3, "the material itself: {} of the pixels are lit", lit_fraction(&t));
    let sheet = d.join("sheet.exr");
    let log = ok_all(&[
        "render",
        s(&m),
        "--truth",
        "procedural:leather:16",
        "--method",
        "none",
        "--cpu",
        "--size",
        "24x16",
        "-o",
        s(&sheet),
    ]);
    assert!(log.contains("PSNR") && log.contains("model | truth"), "{log}");
    let sh = Image::load(&sheet).unwrap();
    assert_eq!((sh.width(), sh.height()), (72, 16), "model | truth | difference");
    // The middle panel is the truth rendered alone.
    for y in 0..16 {
        for x in 0..24 {
            assert_eq!(sh.get(24 + x, y), t.get(x, y), "truth panel at ({x}, {y})");
        }
    }
    fails(&["render", s(&m), "--truth", "procedural:leather:16", "--cpu", "-o", s(&sheet)], "--method none");
    fails(
        &["render", s(&m), "--truth", "procedural:leather:32", "--method", "none", "--cpu", "-o", s(&sheet)],
        "the model's example 16 x 16",
    );
    fails(&["render", s(&m), "--truth", s(&m), "--method", "none", "--cpu", "-o", s(&sheet)], "expected procedural:");
    fails(&["render", "procedural:nosuch:16", "-o", s(&truth)], "nosuch");
}
