//! The `btf` command line end to end: every subcommand on tiny data, and its errors.

use crate::common::{dir as dir_in, fails, ok, ok_all, s};

fn dir(name: &str) -> std::path::PathBuf {
    dir_in("cli", name)
}

#[test]
fn help_lists_every_subcommand() {
    let h = ok(&["--help"]);
    for cmd in
        ["bench", "chart", "convert", "demo", "eval", "generate", "info", "query", "slice", "synth", "texture", "train"]
    {
        assert!(h.contains(cmd), "--help lacks {cmd}:\n{h}");
    }
    let g = ok(&["generate", "--help"]);
    assert!(g.contains("bricks") && g.contains("leather"), "generate --help lists materials:\n{g}");
}

#[test]
fn generate_info_slice() {
    let d = dir("generate");
    let f = d.join("stone.safetensors");
    ok(&["generate", "--material", "stone", "--size", "12", "--dirs", "ubo81", "--seed", "3", "-o", s(&f)]);
    let info: serde_json::Value = serde_json::from_str(&ok(&["info", s(&f), "--json"])).unwrap();
    assert_eq!(info["width"], 12);
    assert_eq!(info["views"]["count"], 81);
    assert_eq!(info["meta"]["quantity"], "reflectance-cosine");
    assert!(info["values"]["max"].as_f64().unwrap() > 0.0);
    let text = ok(&["info", s(&f)]);
    assert!(text.contains("ubo81") && text.contains("f16"), "{text}");
    for ext in ["png", "exr"] {
        let out = d.join(format!("slice.{ext}"));
        ok(&["slice", s(&f), "--view", "30,0", "--light", "60,90", "-o", s(&out)]);
        let img = btf_core::image::Image::load(&out).unwrap();
        assert_eq!((img.width(), img.height()), (12, 12));
        assert!(img.mean().max_element() > 0.0, "slice is black");
    }
}

#[test]
fn train_checkpoint_and_resume() {
    let d = dir("train");
    let m = d.join("model.safetensors");
    let common = ["--batch", "2048", "--checkpoint-every", "10", "--hidden", "16,16", "--loss", "l2"];
    let mut a = vec!["train", "procedural:leather:16", "-o", s(&m), "--steps", "20"];
    a.extend(common);
    ok(&a);
    assert!(m.exists() && d.join("model.safetensors.ckpt").exists());
    let (model, info) = btf_core::model::file::load_model(&m).unwrap();
    assert_eq!(model.plane_u().width(), 16);
    assert_eq!(info.training.status.as_ref().map(|s| s.step), Some(20));
    let loss = |i: &btf_core::model::file::ModelInfo| i.training.config.as_ref().map(|c| c.loss);
    assert_eq!(loss(&info), Some(btf_core::model::train::Loss::L2), "{info:?}");
    // Resume to 30 steps.
    let mut a = vec!["train", "procedural:leather:16", "-o", s(&m), "--steps", "30", "--resume"];
    a.extend(common);
    ok(&a);
    let (_, info) = btf_core::model::file::load_model(&m).unwrap();
    assert_eq!(info.training.status.as_ref().map(|s| s.step), Some(30));
    assert_eq!(loss(&info), Some(btf_core::model::train::Loss::L2), "the resumed run's loss");
}

#[test]
fn bad_input_is_a_clear_error() {
    let d = dir("bad");
    let junk = d.join("junk.safetensors");
    std::fs::write(&junk, b"not a file we know").unwrap();
    fails(&["info", s(&junk)], "not a file this build knows");
    fails(&["info", s(&d.join("missing.safetensors"))], "No such file");
    fails(&["generate", "--material", "velvet", "-o", s(&d.join("x.safetensors"))], "possible values: leather");
    fails(&["generate", "--size", "0", "-o", s(&d.join("x.safetensors"))], "size");
    fails(&["generate", "-o", s(&d.join("x"))], "must end in .safetensors");
    fails(&["generate", "--dirs", "ubo7", "-o", s(&d.join("x.safetensors"))], "possible values: ubo151, ubo81");
    fails(&["slice", s(&junk), "--view", "100,0", "-o", s(&d.join("x.png"))], "theta must lie in [0, pi/2]");
    fails(&["slice", s(&junk), "--light", "nan,0", "-o", s(&d.join("x.png"))], "not finite");
    fails(&["train", "procedural:leather:16", "-o", s(&d.join("m.safetensors")), "--resume"], "no checkpoint");
    fails(&["train", "procedural:leather:16", "-o", s(&d.join("m")), "--time", "0s"], "must be positive");
    fails(&["train", "procedural:leather:16", "-o", s(&d.join("m")), "--loss", "huber"], "possible values: l1, l2");
}

#[test]
fn convert_between_formats_and_train_on_dfmf() {
    let d = dir("convert");
    let st = d.join("wood.safetensors");
    let bt = d.join("wood.btf");
    let back = d.join("back.safetensors");
    ok(&["generate", "--material", "wood", "--size", "12", "-o", s(&st)]);
    let out = ok(&["convert", s(&st), s(&bt), "--components", "8"]);
    assert!(out.contains("reconstruction against the input") && out.contains("luminance floor"), "{out}");
    // The frame check measures the file; an 8-texel example is too small for it, and says so.
    let tiny = d.join("tiny.btf");
    ok(&["convert", "procedural:wood:8", s(&tiny), "--components", "2"]);
    fails(&["info", s(&tiny), "--frame-check"], "at least 12 x 12 texels");
    let big = d.join("carpet.btf");
    ok(&["convert", "procedural:carpet:24", s(&big), "--components", "16", "--colour-model", "rgb"]);
    let text = ok(&["info", s(&big), "--frame-check"]);
    assert!(text.contains("frame check") && text.contains("agrees"), "{text}");
    let info: serde_json::Value = serde_json::from_str(&ok(&["info", s(&bt), "--json"])).unwrap();
    assert_eq!(info["format"], "ubo2014-dfmf");
    assert_eq!(info["width"], 12);
    assert!(ok(&["info", s(&bt)]).contains("12"));
    ok(&["convert", s(&bt), s(&back), "--crop", "2,3,8,6"]);
    let info: serde_json::Value = serde_json::from_str(&ok(&["info", s(&back), "--json"])).unwrap();
    assert_eq!((info["width"].as_u64(), info["height"].as_u64()), (Some(8), Some(6)));
    ok(&["train", s(&bt), "-o", s(&d.join("m.safetensors")), "--steps", "3", "--batch", "1024", "--hidden", "8"]);
    fails(&["convert", s(&st), s(&d.join("x.txt"))], "");
}

#[test]
fn eval_query_and_pca() {
    use btf_core::formats::npy::{Array2, read_npy, write_npy};
    let d = dir("eval");
    let m = d.join("tp.safetensors");
    let pca = d.join("pca.safetensors");
    let data = "procedural:stone:12";
    // The Triple Plane with the parallax offset: eval and query go through its second fetch.
    ok(&["train", data, "-o", s(&m), "--steps", "8", "--batch", "2048", "--hidden", "16", "--parallax"]);
    ok(&["train", data, "-o", s(&pca), "--repr", "pca", "--components", "3"]);
    let sh = d.join("sh.safetensors");
    ok(&["train", data, "-o", s(&sh), "--repr", "sh"]);
    for (model, repr) in [(&m, "triple-plane"), (&pca, "pca"), (&sh, "sh")] {
        let r: serde_json::Value =
            serde_json::from_str(&ok(&["eval", s(model), data, "--json", "--slices", "2"])).unwrap();
        assert_eq!(r["repr"], repr);
        assert!(r["heldout_pairs"].as_u64().unwrap() > 0);
        let psnr = r["psnr_db"].as_f64().unwrap();
        assert!(psnr.is_finite() && psnr > 10.0, "{repr}: PSNR {psnr}");
        assert!(r["dssim"].as_f64().unwrap() >= 0.0 && r["flip"].as_f64().unwrap() >= 0.0);
        assert!(r["cpu_ns_per_query"].as_f64().unwrap() > 0.0);
        // The worst pairs, worst first, with shares of the squared error that sum to at most 1.
        let worst = r["worst_pairs"].as_array().unwrap();
        assert_eq!(worst.len(), btf_core::evaluate::WORST_PAIRS);
        let shares: Vec<f64> = worst.iter().map(|p| p["se_share"].as_f64().unwrap()).collect();
        assert!(shares.windows(2).all(|w| w[0] >= w[1]) && shares.iter().sum::<f64>() <= 1.0 + 1e-9, "{shares:?}");
    }
    // The MLP in int8: the same pairs, a PSNR within a few tenths of a dB of f32's (the
    // quantization's cost; measured on the protocol's models in docs/BENCHMARKS.md), smaller
    // MLP bytes; refused on a model without an MLP.
    let json = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["eval", s(&m), data, "--json", "--slices", "0"];
        args.extend_from_slice(extra);
        serde_json::from_str(&ok(&args)).unwrap()
    };
    let (f32_eval, int8_eval) = (json(&[]), json(&["--mlp", "int8"]));
    let (a, b) = (f32_eval["psnr_db"].as_f64().unwrap(), int8_eval["psnr_db"].as_f64().unwrap());
    assert!((a - b).abs() < 0.5, "int8 MLP: {b} dB against f32's {a}");
    assert_eq!(f32_eval["heldout_pairs"], int8_eval["heldout_pairs"]);
    assert!(int8_eval["model_bytes"].as_u64().unwrap() < f32_eval["model_bytes"].as_u64().unwrap());
    assert_eq!(int8_eval["parameters"], f32_eval["parameters"], "int8 stores as many values, in fewer bytes");
    fails(&["eval", s(&pca), data, "--mlp", "int8"], "needs a neural model");
    // The planes in f16: every value within 2^-11 of itself, so within a hundredth of a dB
    // (measured at most 0.0004 dB on trained models, docs/BENCHMARKS.md), about half the bytes
    // (the planes are most of them), with the int8 MLP too.
    let (half, both) = (json(&["--planes", "f16"]), json(&["--planes", "f16", "--mlp", "int8"]));
    let c = half["psnr_db"].as_f64().unwrap();
    assert!((a - c).abs() < 0.01, "f16 planes: {c} dB against f32's {a}");
    let (full, halved) = (f32_eval["model_bytes"].as_u64().unwrap(), half["model_bytes"].as_u64().unwrap());
    assert!(halved < full && 2 * halved > full, "{halved} bytes against {full}");
    assert!(both["model_bytes"].as_u64().unwrap() < halved);
    assert_eq!(half["parameters"], f32_eval["parameters"]);
    fails(&["eval", s(&pca), data, "--planes", "f16"], "--planes f16 needs a neural model");
    let text = ok(&["eval", s(&m), data, "--slices", "0"]);
    assert!(text.contains("worst test pairs") && text.contains("% of the squared error"), "{text}");
    assert!(!text.contains("UPPER BOUND"), "{text}");
    // PCA fitted on every pair is an upper bound, and says so; --fit-all is PCA's alone.
    let all = d.join("pca-all.safetensors");
    ok(&["train", data, "-o", s(&all), "--repr", "pca", "--components", "3", "--fit-all"]);
    let text = ok(&["eval", s(&all), data, "--slices", "0"]);
    assert!(text.contains("UPPER BOUND"), "{text}");
    let r: serde_json::Value = serde_json::from_str(&ok(&["eval", s(&all), data, "--json", "--slices", "0"])).unwrap();
    assert_eq!(r["upper_bound"], true);
    assert!(r["file_bytes"].as_u64().unwrap() > r["model_bytes"].as_u64().unwrap());
    assert_eq!(r["parameters"].as_u64().unwrap() * 4, r["model_bytes"].as_u64().unwrap());
    fails(&["train", data, "-o", s(&d.join("x.safetensors")), "--fit-all"], "--fit-all is for --repr pca");
    // Snapshots for curves of accuracy against training time, each a model file.
    let timed = d.join("timed.safetensors");
    ok(&[
        "train",
        data,
        "-o",
        s(&timed),
        "--time",
        "1s",
        "--steps",
        "1000000",
        "--batch",
        "512",
        "--snapshots",
        "0.2s,0.5s",
    ]);
    for at in ["0.2", "0.5"] {
        let snap = d.join(format!("timed.at-{at}s.safetensors"));
        let r: serde_json::Value =
            serde_json::from_str(&ok(&["eval", s(&snap), data, "--json", "--slices", "0"])).unwrap();
        assert!(r["psnr_db"].as_f64().unwrap() > 10.0, "{at}: {r}");
    }
    fails(&["train", data, "-o", s(&timed), "--snapshots", "2s,1s"], "ascending");
    // Off the dome, against the generator: from procedural data, or from a file with --truth.
    let r: serde_json::Value =
        serde_json::from_str(&ok(&["eval", s(&sh), data, "--off-dome", "16", "--slices", "0", "--json"])).unwrap();
    assert_eq!(r["off_dome"]["set"], "off-dome");
    assert_eq!(r["off_dome"]["heldout_pairs"], 16);
    assert!(r["off_dome"]["psnr_db"].as_f64().unwrap() > 10.0 && r["recorded"]["psnr_db"].as_f64().unwrap() > 10.0);
    let file = d.join("stone.safetensors");
    ok(&["generate", "--material", "stone", "--size", "12", "-o", s(&file)]);
    fails(&["eval", s(&sh), s(&file), "--off-dome", "16"], "--truth");
    fails(&["eval", s(&sh), s(&file), "--off-dome", "16", "--truth", "procedural:stone:16"], "16 x 16 texels");
    let via_file: serde_json::Value = serde_json::from_str(&ok(&[
        "eval",
        s(&sh),
        s(&file),
        "--off-dome",
        "16",
        "--slices",
        "0",
        "--json",
        "--truth",
        "procedural:stone:12",
    ]))
    .unwrap();
    assert_eq!(via_file["off_dome"]["psnr_db"], r["off_dome"]["psnr_db"], "the same generator, the same pairs");
    // The viewer and the GPU take neural models only: an SH file is a clear error there.
    fails(&["render", s(&sh), "-o", s(&d.join("r.png"))], "sh model");
    // Queries at far coordinates and arbitrary directions, against the library.
    let q = d.join("q.npy");
    let rows: Vec<[f32; 8]> = vec![
        [0.25, 0.5, 0.0, 0.0, 1.0, 0.5, 0.0, 0.8],
        [1e5 + 0.25, -3.5, 0.3, 0.2, 0.9, -0.4, 0.1, 0.7],
        [0.9, 0.1, 0.96, 0.0, 0.26, 0.0, -0.96, 0.26],
    ];
    write_npy(&q, &Array2 { rows: 3, cols: 8, data: rows.iter().flatten().copied().collect() }).unwrap();
    let out = d.join("rgb.npy");
    ok(&["query", s(&m), "--in", s(&q), "--out", s(&out)]);
    let rgb = read_npy(&out).unwrap();
    assert_eq!((rgb.rows, rgb.cols), (3, 3));
    let (model, _) = btf_core::model::file::load_model(&m).unwrap();
    assert!(model.config().parallax(), "--parallax is stored in the model file");
    for (i, r) in rows.iter().enumerate() {
        let v = btf_core::Direction::try_new(glam::Vec3::new(r[2], r[3], r[4])).unwrap();
        let l = btf_core::Direction::try_new(glam::Vec3::new(r[5], r[6], r[7])).unwrap();
        let p = btf_core::position::PlanePoint::from_f64(glam::DVec2::new(r[0] as f64, r[1] as f64));
        let want = model.eval_one(&btf_core::model::Query::new(p, v, l));
        for c in 0..3 {
            // Batched FMA kernels vs the scalar reference: float rounding only.
            assert!((rgb.data[3 * i + c] - want[c]).abs() < 1e-4, "row {i}: {} vs {}", rgb.data[3 * i + c], want[c]);
        }
    }
    // A below-horizon direction is an error naming the row.
    write_npy(&q, &Array2 { rows: 1, cols: 8, data: vec![0.0, 0.0, 0.0, 0.6, -0.8, 0.0, 0.0, 1.0] }).unwrap();
    fails(&["query", s(&m), "--in", s(&q), "--out", s(&out)], "row 0");
    write_npy(&q, &Array2 { rows: 1, cols: 7, data: vec![0.0; 7] }).unwrap();
    fails(&["query", s(&m), "--in", s(&q), "--out", s(&out)], "expected 8");
    fails(&["eval", s(&m), "procedural:stone:20"], "evaluate it on its own data");
}

/// The README's main job, small: every file it promises is written, the images are not blank,
/// and report.html links only files that exist and holds the metrics tables.
#[test]
fn demo_writes_every_file_and_the_report() {
    let d = dir("demo");
    let out = ok(&["demo", "-o", s(&d), "--size", "16", "--steps", "20", "--chart-steps", "5"]);
    for f in [
        "height.png",
        "albedo.png",
        "slices.png",
        "slices.exr",
        "model.safetensors",
        "model-vs-reference.png",
        "synthesis.png",
        "renders-large.png",
        "report.html",
        "chart/chart.json",
        "chart/psnr-vs-ns.svg",
        "chart/psnr-vs-ns.png",
    ] {
        assert!(d.join(f).exists(), "demo did not write {f}:\n{out}");
    }
    assert!(out.contains("report.html"), "the demo prints where the report is:\n{out}");
    for f in ["slices.exr", "synthesis.png", "renders-large.png"] {
        let img = btf_core::image::Image::load(&d.join(f)).unwrap();
        assert!(img.mean().max_element() > 0.0, "{f} is black");
    }
    let html = std::fs::read_to_string(d.join("report.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>") && html.trim_end().ends_with("</html>"));
    // Self-contained: no network, no script.
    for bad in ["http://", "https://", "<script"] {
        assert!(!html.contains(bad), "report.html contains {bad}");
    }
    // Every relative link and image exists.
    let mut links = 0;
    for attr in ["src=\"", "href=\""] {
        for part in html.split(attr).skip(1) {
            let target = &part[..part.find('"').unwrap()];
            assert!(d.join(target).is_file(), "report.html links {target}, which does not exist");
            links += 1;
        }
    }
    for f in
        ["slices.png", "model-vs-reference.png", "synthesis.png", "chart/psnr-vs-ns.svg", "chart/psnr-vs-bytes.png"]
    {
        assert!(html.contains(&format!("\"{f}\"")), "report.html does not show {f}");
    }
    assert!(links >= 8, "only {links} links in report.html");
    // A real browser loads the page and decodes every image on it.
    let shots = dir("demo-browser");
    crate::browser::check_report(&d, 8, &shots.join("report.png"));
    // The tables: accuracy of the demo's model, the sweep, the synthesis statistics, the devices.
    for id in ["accuracy", "sweep", "synthesis", "steps"] {
        assert!(html.contains(&format!("<table id=\"{id}\"")), "report.html lacks the {id} table");
    }
    for text in ["PSNR (dB)", "DSSIM", "FLIP", "CPU ns/query", "autocorr. at period", "histogram", "quilt", "threads"] {
        assert!(html.contains(text), "report.html lacks '{text}'");
    }
    let accuracy = &html[html.find("<table id=\"accuracy\"").unwrap()..];
    let accuracy = &accuracy[..accuracy.find("</table>").unwrap()];
    assert_eq!(accuracy.matches("<tr>").count(), 1 + 1 + 3, "header, all held-out pairs, 3 slices:\n{accuracy}");
    assert!(
        accuracy.contains("% of the squared error"),
        "the accuracy table does not name the worst pair:\n{accuracy}"
    );
    // Which step ran where: the CPU, and the software adapter (or why not).
    assert!(html.contains("CPU ("), "report.html does not name the CPU steps' device");
    assert!(html.contains("software adapter"), "report.html does not say what ran on the software adapter");
    // GPU tests fail without an adapter unless skipped on purpose (scripts/test-all.sh).
    if std::env::var_os("BTF_SKIP_GPU").is_none() {
        let renders = btf_core::image::Image::load(&d.join("renders.png")).unwrap();
        assert_eq!((renders.width(), renders.height()), (2 * 256, 2 * 192), "2 x 2 renders of 256 x 192");
        assert!(renders.mean().max_element() > 0.0, "renders.png is black");
        assert!(html.contains("\"renders.png\""), "report.html does not show the renders");
        assert!(html.contains("GPU evaluator: the 768 held-out slice queries"), "the GPU check is not reported");
    }
}

/// `btf bench` reports CPU throughput (`gpu` is null without `--gpu`; the GPU rows, on the
/// software adapter, are checked in `cli_bench.rs`).
/// A briefly trained model of the darkest material (leather, mean 0.011) has no colour channel
/// at exactly 0 with the default softplus output; the paper's ReLU output has some (what a
/// render shows as black and coloured specks).
#[test]
fn briefly_trained_models_keep_every_channel_alive() {
    let d = dir("dead-channels");
    let dead = |act: Option<&str>| -> f64 {
        let m = d.join(format!("m-{}.safetensors", act.unwrap_or("default")));
        let mut a = vec!["train", "procedural:leather:16", "-o", s(&m), "--steps", "200", "--batch", "4096"];
        if let Some(act) = act {
            a.extend(["--output-activation", act]);
        }
        ok_all(&a);
        let json = ok(&["eval", s(&m), "procedural:leather:16", "--json", "--slices", "0"]);
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        v["dead_channel_fraction"].as_f64().unwrap()
    };
    let (softplus, relu) = (dead(None), dead(Some("relu")));
    println!("dead channels after 200 steps: softplus {softplus}, relu {relu}");
    assert_eq!(softplus, 0.0, "the default output keeps every channel alive");
    assert!(relu > 0.0, "the ReLU output should show dead channels here (the test's premise)");
}

#[test]
fn bench_reports_cpu_throughput() {
    let bench = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["bench", "--json", "--queries", "4096", "--batch", "1024", "--repeat", "1"];
        args.extend_from_slice(extra);
        serde_json::from_str(&ok(&args)).unwrap()
    };
    let r = bench(&[]);
    assert!(r["inference"]["queries_per_s"].as_f64().unwrap() > 0.0);
    assert!(r["training"]["samples_per_s"].as_f64().unwrap() > 0.0);
    assert!(r["gpu"].is_null(), "no --gpu, no GPU rows: {}", r["gpu"]);
    assert_eq!(r["inference"]["parallax"], false);
    let p = bench(&["--parallax"]);
    assert_eq!(p["inference"]["parallax"], true);
    assert!(p["inference"]["what"].as_str().unwrap().contains("parallax"), "{}", p["inference"]["what"]);
    assert!(p["training"]["samples_per_s"].as_f64().unwrap() > 0.0);
    // The f16 planes' rows (f32 and int8 MLP), at UBO2014's plane size when asked.
    let rows = r["inference_f16_planes"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (row, mlp) in rows.iter().zip(["f32", "int8"]) {
        assert_eq!(row["planes"], "f16");
        assert!(row["mlp"].as_str().unwrap().starts_with(mlp), "{}", row["mlp"]);
        assert!(row["queries_per_s"].as_f64().unwrap() > 0.0);
    }
    assert!(rows[0]["relative_rms_vs_f32"].as_f64().unwrap() < 1e-3, "f16 planes alone: {}", rows[0]);
    assert_eq!(r["inference"]["planes"], "f32");
    let big = bench(&["--plane-size", "400"]);
    assert_eq!(big["inference"]["plane_size"], 400);
    assert!(big["inference"]["what"].as_str().unwrap().contains("400x400 f_U"), "{}", big["inference"]["what"]);
    fails(&["bench", "--plane-size", "0"], "--plane-size");
}
