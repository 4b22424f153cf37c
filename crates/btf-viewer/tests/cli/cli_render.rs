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
    let gpu = d.join("plane-gpu.exr");
    let log = ok_all(&[
        "render",
        s(&m),
        "--scene",
        "plane",
        "--method",
        "tiling",
        "--size",
        "24x16",
        "--software",
        "-o",
        s(&gpu),
    ]);
    assert!(log.contains("adapter") && log.contains("software"), "{log}");
    let gpu_img = Image::load(&gpu).unwrap();
    // The same scene on both: raster vs ray differ by float rounding in the interior and by
    // coverage rules at the plane's edge; the means agree within 2%.
    let (a, b) = (cpu_img.mean(), gpu_img.mean());
    assert!(a.min_element() > 0.0 && ((a - b).abs() / a).max_element() < 0.02, "cpu mean {a}, gpu mean {b}");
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
