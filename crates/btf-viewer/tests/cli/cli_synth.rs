//! `btf synth` and `btf texture` end to end: every method on tiny data, far coordinates,
//! determinism, and their errors.

use crate::common::{dir as dir_in, fails, ok_all, s};

fn dir(name: &str) -> std::path::PathBuf {
    dir_in("cli-synth", name)
}

const METHODS: [&str; 5] = ["tiling", "linear", "histogram", "hex", "quilt"];

#[test]
fn help_lists_synth_and_texture() {
    let h = ok_all(&["--help"]);
    assert!(h.contains("synth") && h.contains("texture"), "{h}");
    let t = ok_all(&["synth", "--help"]);
    for m in METHODS {
        assert!(t.contains(m), "synth --help lacks {m}:\n{t}");
    }
}

#[test]
fn texture_every_method() {
    let d = dir("texture");
    let src = btf_core::generate::ProceduralBtf::new(
        btf_core::generate::Material::Bricks,
        48,
        btf_core::DirectionSet::ubo2003(),
        btf_core::DirectionSet::ubo2003(),
        1,
    )
    .unwrap();
    let ex = d.join("bricks.png");
    src.albedo_map().unwrap().save_png(&ex, Default::default()).unwrap();
    for m in METHODS {
        for at in ["0,0", "1e7,-2.5"] {
            let out = d.join(format!("{m}-{}.png", at.replace(',', "_")));
            let log = ok_all(&[
                "texture",
                s(&ex),
                "--method",
                m,
                "--uv-scale",
                "3",
                "--at",
                at,
                "--size",
                "40x30",
                "-o",
                s(&out),
            ]);
            assert!(log.contains(m), "{log}");
            let img = btf_core::image::Image::load(&out).unwrap();
            assert_eq!((img.width(), img.height()), (40, 30));
            assert!(img.mean().min_element() > 0.01, "{m} at {at}: black");
        }
    }
    // EXR output, and the same command twice gives the same file.
    let a = d.join("a.exr");
    let b = d.join("b.exr");
    for p in [&a, &b] {
        ok_all(&[
            "texture",
            s(&ex),
            "--method",
            "hex",
            "--rotation",
            "0.5",
            "--at",
            "-3,7",
            "--size",
            "16x16",
            "-o",
            s(p),
        ]);
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let q = ok_all(&[
        "texture",
        s(&ex),
        "--method",
        "quilt",
        "--quilt-size",
        "2",
        "--size",
        "8x8",
        "-o",
        s(&d.join("q.png")),
    ]);
    assert!(q.contains("quilt memory"), "quilting reports its memory:\n{q}");
}

#[test]
fn synth_a_trained_model() {
    let d = dir("synth");
    let m = d.join("model.safetensors");
    ok_all(&["train", "procedural:leather:16", "-o", s(&m), "--steps", "6", "--batch", "2048", "--hidden", "16,16"]);
    for method in METHODS {
        for ext in ["png", "exr"] {
            let out = d.join(format!("{method}.{ext}"));
            ok_all(&[
                "synth",
                s(&m),
                "--method",
                method,
                "--uv-scale",
                "2.5",
                "--at",
                "100000,3",
                "--size",
                "24x16",
                "--view",
                "30,0",
                "--light",
                "45,90",
                "-o",
                s(&out),
            ]);
            let img = btf_core::image::Image::load(&out).unwrap();
            assert_eq!((img.width(), img.height()), (24, 16));
            assert!(img.pixels().iter().all(|p| p.is_finite()), "{method}");
        }
    }
    // Tiling at the texel rate on the example's own grid is the model's plain evaluation.
    let out = d.join("grid.exr");
    ok_all(&[
        "synth",
        s(&m),
        "--method",
        "tiling",
        "--uv-scale",
        "1",
        "--size",
        "16x16",
        "--view",
        "0,0",
        "--light",
        "30,0",
        "-o",
        s(&out),
    ]);
    let img = btf_core::image::Image::load(&out).unwrap();
    let (model, _) = btf_core::model::file::load_model(&m).unwrap();
    let v = btf_core::Direction::from_spherical_deg(0.0, 0.0).unwrap();
    let l = btf_core::Direction::from_spherical_deg(30.0, 0.0).unwrap();
    for (x, y) in [(0, 0), (5, 9), (15, 15)] {
        let uv = glam::Vec2::new((x as f32 + 0.5) / 16.0, (y as f32 + 0.5) / 16.0);
        let want = model.eval_one(&btf_core::model::Query::new(btf_core::position::PlanePoint::from_uv(uv), v, l));
        let got = img.get(x, y);
        // Batched kernels vs the scalar path, footprint of one texel (level 0): float rounding.
        assert!((got - want).abs().max_element() < 1e-4, "({x}, {y}): {got} vs {want}");
    }
}

#[test]
fn bad_synthesis_arguments_are_clear_errors() {
    let d = dir("bad");
    let png = d.join("t.png");
    btf_core::image::Image::new(4, 4).unwrap().save_png(&png, Default::default()).unwrap();
    let o = d.join("o.png");
    fails(
        &["texture", s(&png), "--method", "wang", "-o", s(&o)],
        "possible values: tiling, linear, histogram, hex, quilt",
    );
    fails(&["texture", s(&png), "--size", "0x5", "-o", s(&o)], "1..=");
    fails(&["texture", s(&png), "--size", "12", "-o", s(&o)], "expected WxH");
    fails(&["texture", s(&png), "--at", "1e12,0", "-o", s(&o)], "2^30");
    fails(&["texture", s(&png), "--uv-scale", "0", "-o", s(&o)], "uv scale");
    fails(&["texture", s(&png), "--method", "hex", "--contrast", "1", "-o", s(&o)], "contrast");
    fails(&["texture", s(&d.join("missing.png")), "-o", s(&o)], "missing.png");
    let pca = d.join("pca.safetensors");
    ok_all(&["train", "procedural:stone:8", "-o", s(&pca), "--repr", "pca", "--components", "2"]);
    fails(&["synth", s(&pca), "-o", s(&o)], "PCA-K has none");
}
