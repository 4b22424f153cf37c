//! `btf chart --quick`: every point of the sweep is present with finite numbers, the Pareto
//! fronts are non-empty and really non-dominated, and the SVG and PNG charts are valid files.

use crate::common::{dir, ok, s};
use serde_json::Value;

/// The representations the sweep promises (Triple Plane variants, NeuMIP-like, PCA-K).
const REPRESENTATIONS: [&str; 13] = [
    "tp", "tp-u4", "tp-u16", "tp-h16", "tp-h64", "tp-d16", "tp-d64", "tp-par", "neumip", "pca-3", "pca-9", "pca-15",
    "pca-24",
];
/// The synthesis methods.
const SYNTHESIS: [&str; 5] = ["synth-tiling", "synth-linear", "synth-histogram", "synth-hex", "synth-quilt"];
/// The charts, each as SVG and PNG.
const CHARTS: [&str; 3] = ["psnr-vs-ns", "psnr-vs-bytes", "synthesis-repetition-vs-ns"];
/// A trained or fitted model, however briefly, is far better than noise on held-out pairs of
/// the procedural leather (peak 1; measured above 20 dB even after 30 steps).
const MIN_PSNR_DB: f64 = 10.0;

fn f(v: &Value, what: &str) -> f64 {
    let x = v.as_f64().unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite(), "{what} = {x} is not finite");
    x
}

/// Every number in `v`, recursively, is finite (JSON has no NaN, but a serializer writes null
/// for one: nulls are allowed only where the schema says so, checked separately).
fn all_numbers_finite(v: &Value, path: &str) {
    match v {
        Value::Number(n) => assert!(n.as_f64().is_some_and(f64::is_finite), "{path} = {n}"),
        Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| all_numbers_finite(x, &format!("{path}[{i}]"))),
        Value::Object(o) => o.iter().for_each(|(k, x)| all_numbers_finite(x, &format!("{path}.{k}"))),
        _ => {}
    }
}

/// Checks that `front` (ids) is non-empty, non-dominated among `points` by (cost, quality), and
/// that every point off the front is dominated by a point on it.
fn check_front(
    points: &[&Value],
    front: &Value,
    cost: &dyn Fn(&Value) -> f64,
    quality: &dyn Fn(&Value) -> f64,
    name: &str,
) {
    let ids: Vec<&str> = front
        .as_array()
        .unwrap_or_else(|| panic!("{name} is not a list"))
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(!ids.is_empty(), "{name}: empty Pareto front");
    let dominates = |a: &Value, b: &Value| {
        let (ca, qa, cb, qb) = (cost(a), quality(a), cost(b), quality(b));
        ca <= cb && qa >= qb && (ca < cb || qa > qb)
    };
    let by_id = |id: &str| *points.iter().find(|p| p["id"] == id).unwrap_or_else(|| panic!("{name}: unknown id {id}"));
    for id in &ids {
        let p = by_id(id);
        for q in points {
            assert!(!dominates(q, p), "{name}: {} dominates front point {id}", q["id"]);
        }
    }
    for q in points {
        let id = q["id"].as_str().unwrap();
        if !ids.contains(&id) {
            assert!(ids.iter().any(|f| dominates(by_id(f), q)), "{name}: {id} is off the front but not dominated");
        }
    }
}

#[test]
fn quick_chart_has_every_point_a_real_front_and_valid_images() {
    let d = dir("cli_chart", "quick");
    let out = ok(&["chart", "--quick", "-o", s(&d)]);
    assert!(out.contains("chart.json"), "btf chart prints what it wrote:\n{out}");
    let json: Value = serde_json::from_str(&std::fs::read_to_string(d.join("chart.json")).unwrap()).unwrap();
    assert_eq!(json["schema"], "btf-chart/1");
    assert_eq!(json["mode"], "quick");
    all_numbers_finite(&json, "chart");
    assert!(json["machine"]["threads"].as_u64().unwrap() >= 1);
    assert!(json["png_error"].is_null(), "charts not drawn: {}", json["png_error"]);
    let points: Vec<&Value> = json["points"].as_array().unwrap().iter().collect();
    let ids: Vec<&str> = points.iter().map(|p| p["id"].as_str().unwrap()).collect();
    for id in REPRESENTATIONS.iter().chain(&SYNTHESIS) {
        assert!(ids.contains(id), "point {id} missing from {ids:?}");
    }
    assert_eq!(points.len(), REPRESENTATIONS.len() + SYNTHESIS.len(), "{ids:?}");
    let heldout = json["data"]["heldout_pairs"].as_u64().unwrap();
    for p in &points {
        let id = p["id"].as_str().unwrap();
        assert_eq!(p["path"], "f32", "{id}");
        let c = &p["cost"];
        assert!(f(&c["cpu_ns_per_query"], "ns") > 0.0, "{id}");
        assert!(f(&c["cpu_threads"], "threads") >= 1.0, "{id}");
        assert!(f(&c["model_bytes"], "bytes") > 0.0, "{id}");
        // A GPU figure is there or its absence is explained, never both.
        for (ms, why) in [("gpu_ms_1080p", "gpu_absent"), ("gpu_ms_1080p_f16", "gpu_f16_absent")] {
            assert_ne!(c[ms].is_null(), c[why].is_null(), "{id}: {c}");
            if json["gpu"]["hardware"] == false {
                assert!(c[ms].is_null(), "{id}: a GPU figure ({ms}) without a hardware adapter");
            }
        }
        if p["kind"] == "representation" {
            let a = &p["accuracy"];
            assert!(f(&a["psnr_db"], "psnr") > MIN_PSNR_DB, "{id}: {a}");
            assert!(f(&a["dssim"], "dssim") >= 0.0 && f(&a["flip"], "flip") >= 0.0, "{id}: {a}");
            assert_eq!(a["heldout_pairs"].as_u64(), Some(heldout), "{id}: every representation on the same pairs");
        } else {
            assert!(p["accuracy"].is_null() && p["accuracy_absent"].is_string(), "{id}");
            for part in ["plane", "rendered"] {
                let st = &p["synthesis"][part];
                assert!(f(&st["w1_std"], "w1") >= 0.0, "{id} {part}");
                let rho = f(&st["autocorrelation_at_period"], "autocorrelation");
                assert!((-1.0..=1.0 + 1e-9).contains(&rho), "{id} {part}: {rho}");
            }
        }
    }
    // Tiling repeats exactly at the period on f_U (the synth_repetition test's bound).
    let tiling = points.iter().find(|p| p["id"] == "synth-tiling").unwrap();
    assert!(f(&tiling["synthesis"]["plane"]["autocorrelation_at_period"], "rho") > 0.99, "{tiling}");

    let reprs: Vec<&Value> = points.iter().copied().filter(|p| p["kind"] == "representation").collect();
    let synth: Vec<&Value> = points.iter().copied().filter(|p| p["kind"] == "synthesis").collect();
    let psnr = |p: &Value| f(&p["accuracy"]["psnr_db"], "psnr");
    check_front(
        &reprs,
        &json["pareto"]["psnr_vs_ns"],
        &|p| f(&p["cost"]["cpu_ns_per_query"], "ns"),
        &psnr,
        "psnr_vs_ns",
    );
    check_front(
        &reprs,
        &json["pareto"]["psnr_vs_bytes"],
        &|p| f(&p["cost"]["model_bytes"], "bytes"),
        &psnr,
        "psnr_vs_bytes",
    );
    check_front(
        &synth,
        &json["pareto"]["synthesis_repetition_vs_ns"],
        &|p| f(&p["cost"]["cpu_ns_per_query"], "ns"),
        &|p| -f(&p["synthesis"]["plane"]["autocorrelation_at_period"], "rho"),
        "synthesis_repetition_vs_ns",
    );

    for name in CHARTS {
        let files = &json["charts"][name];
        assert_eq!(files["svg"], format!("{name}.svg"));
        assert_eq!(files["png"], format!("{name}.png"));
        let svg = std::fs::read_to_string(d.join(format!("{name}.svg"))).unwrap();
        assert!(svg.trim_start().starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{name}.svg");
        assert!(svg.contains("Pareto front") && svg.contains("log scale"), "{name}.svg lacks its legend or axis label");
        let png = btf_core::image::Image::load(&d.join(format!("{name}.png"))).unwrap();
        assert_eq!((png.width(), png.height()), (960, 640), "{name}.png");
        // White background with dark text and coloured points: not a blank image.
        let dark = png.pixels().iter().filter(|p| p.max_element() < 0.2).count();
        assert!(dark > 500, "{name}.png has {dark} dark pixels: no text or axes?");
    }

    // --redraw draws the same charts from the JSON alone, and refuses what is not a chart.
    let again = dir("cli_chart", "redraw");
    ok(&["chart", "--redraw", s(&d.join("chart.json")), "-o", s(&again)]);
    let json2: Value = serde_json::from_str(&std::fs::read_to_string(again.join("chart.json")).unwrap()).unwrap();
    assert_eq!(json2["points"], json["points"]);
    for name in CHARTS {
        assert_eq!(
            std::fs::read_to_string(again.join(format!("{name}.svg"))).unwrap(),
            std::fs::read_to_string(d.join(format!("{name}.svg"))).unwrap(),
            "{name}.svg differs when redrawn"
        );
    }
    crate::common::fails(&["chart", "--redraw", s(&again.join("psnr-vs-ns.svg")), "-o", s(&again)], "not JSON");
}

/// Without a usable font the charts cannot be drawn: a clear error naming what to do, and
/// chart.json still written with the reason. Bad sizes are refused before any work.
#[test]
fn missing_font_is_a_clear_error_and_keeps_the_json() {
    let d = dir("cli_chart", "no_font");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_btf"))
        .args(["chart", "--quick", "--no-gpu", "-o", s(&d)])
        .env("BTF_FONT", d.join("no-such-font.ttf"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "btf chart without a font should fail");
    assert!(err.contains("BTF_FONT") && err.contains("cannot be read"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let json: Value = serde_json::from_str(&std::fs::read_to_string(d.join("chart.json")).unwrap()).unwrap();
    assert!(json["png_error"].as_str().is_some_and(|e| e.contains("no-such-font.ttf")), "{}", json["png_error"]);
    assert_eq!(json["gpu"]["reason"], "not probed (--no-gpu)");
    assert!(!d.join("psnr-vs-ns.svg").exists() && !d.join("psnr-vs-ns.png").exists());
    crate::common::fails(&["chart", "--quick", "--size", "5", "-o", s(&d)], "--size must be 11..=256");
    crate::common::fails(&["chart", "--quick", "--steps", "0", "-o", s(&d)], "--steps must be at least 1");
}
