//! `btf chart --quick`: every point of the sweep is present with finite numbers, the Pareto
//! fronts are non-empty and really non-dominated, and the SVG and PNG charts are valid files.

use crate::common::{dir, ok, s};
use btf_core::sweep::{ChartPoint, ChartReport, PointKind, SweepMode};
use serde_json::Value;

/// The representations the sweep promises (Triple Plane variants, NeuMIP-like, PCA-K).
const REPRESENTATIONS: [&str; 14] = [
    "tp", "tp-u4", "tp-u16", "tp-h16", "tp-h64", "tp-d16", "tp-d64", "tp-par", "neumip", "pca-3", "pca-9", "pca-15",
    "pca-24", "sh",
];
/// The synthesis methods.
const SYNTHESIS: [&str; 6] =
    ["synth-tiling", "synth-linear", "synth-histogram", "synth-hex", "synth-quilt", "synth-structure"];
/// The charts, each as SVG and PNG.
const CHARTS: [&str; 3] = ["psnr-vs-ns", "psnr-vs-bytes", "synthesis-repetition-vs-ns"];
/// A trained or fitted model, however briefly, is far better than noise on held-out pairs of
/// the procedural leather (peak 1; measured above 20 dB even after 30 steps).
const MIN_PSNR_DB: f64 = 10.0;

fn f(x: f64, what: &str) -> f64 {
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
    points: &[&ChartPoint],
    ids: &[String],
    cost: &dyn Fn(&ChartPoint) -> f64,
    quality: &dyn Fn(&ChartPoint) -> f64,
    name: &str,
) {
    assert!(!ids.is_empty(), "{name}: empty Pareto front");
    let dominates = |a: &ChartPoint, b: &ChartPoint| {
        let (ca, qa, cb, qb) = (cost(a), quality(a), cost(b), quality(b));
        ca <= cb && qa >= qb && (ca < cb || qa > qb)
    };
    let by_id = |id: &str| *points.iter().find(|p| p.id == id).unwrap_or_else(|| panic!("{name}: unknown id {id}"));
    for id in ids {
        let p = by_id(id);
        for q in points {
            assert!(!dominates(q, p), "{name}: {} dominates front point {id}", q.id);
        }
    }
    for q in points {
        if !ids.contains(&q.id) {
            assert!(ids.iter().any(|f| dominates(by_id(f), q)), "{name}: {} is off the front but not dominated", q.id);
        }
    }
}

fn read_report(path: &std::path::Path) -> (ChartReport, Value) {
    let text = std::fs::read_to_string(path).unwrap();
    (ChartReport::from_json(&text, "chart.json").unwrap(), serde_json::from_str(&text).unwrap())
}

#[test]
fn quick_chart_has_every_point_a_real_front_and_valid_images() {
    let d = dir("cli_chart", "quick");
    let out = ok(&["chart", "--quick", "-o", s(&d)]);
    assert!(out.contains("chart.json"), "btf chart prints what it wrote:\n{out}");
    let (r, json) = read_report(&d.join("chart.json"));
    assert_eq!(r.mode, SweepMode::Quick);
    all_numbers_finite(&json, "chart");
    assert!(r.machine.threads >= 1);
    assert!(r.png_error.is_none(), "charts not drawn: {:?}", r.png_error);
    let ids: Vec<&str> = r.points.iter().map(|p| p.id.as_str()).collect();
    for id in REPRESENTATIONS.iter().chain(&SYNTHESIS) {
        assert!(ids.contains(id), "point {id} missing from {ids:?}");
    }
    assert_eq!(r.points.len(), REPRESENTATIONS.len() + SYNTHESIS.len(), "{ids:?}");
    for p in &r.points {
        let (id, c) = (&p.id, &p.cost);
        assert_eq!(p.path, "f32", "{id}");
        assert!(f(c.cpu_ns_per_query, "ns") > 0.0, "{id}");
        assert!(c.cpu_threads >= 1 && c.model_bytes > 0, "{id}");
        // A GPU figure is there or its absence is explained, never both.
        for (ms, why) in [(c.gpu_ms_1080p, &c.gpu_absent), (c.gpu_ms_1080p_f16, &c.gpu_f16_absent)] {
            assert_ne!(ms.is_none(), why.is_none(), "{id}: {c:?}");
            if !r.gpu.hardware {
                assert!(ms.is_none(), "{id}: a GPU figure without a hardware adapter");
            }
        }
        match p.kind {
            PointKind::Representation => {
                let a = p.accuracy.as_ref().unwrap();
                assert!(f(a.psnr_db, "psnr") > MIN_PSNR_DB, "{id}: {a:?}");
                assert!(a.dssim.unwrap() >= 0.0 && a.flip.unwrap() >= 0.0, "{id}: {a:?}");
                assert_eq!(a.heldout_pairs, r.data.heldout_pairs, "{id}: every representation on the same pairs");
            }
            PointKind::Synthesis => {
                assert!(p.accuracy.is_none() && p.accuracy_absent.is_some(), "{id}");
                let syn = p.synthesis.as_ref().unwrap();
                for (part, st) in [("plane", &syn.plane), ("rendered", &syn.rendered)] {
                    assert!(f(st.w1_std, "w1") >= 0.0, "{id} {part}");
                    let rho = f(st.autocorrelation_at_period, "autocorrelation");
                    assert!((-1.0..=1.0 + 1e-9).contains(&rho), "{id} {part}: {rho}");
                }
            }
        }
    }
    // Tiling repeats exactly at the period on f_U (the synth_repetition test's bound).
    let tiling = r.point("synth-tiling").unwrap();
    let rho = |p: &ChartPoint| p.synthesis.as_ref().unwrap().plane.autocorrelation_at_period;
    assert!(rho(tiling) > 0.99, "{tiling:?}");

    let reprs: Vec<&ChartPoint> = r.points_of(PointKind::Representation).collect();
    let synth: Vec<&ChartPoint> = r.points_of(PointKind::Synthesis).collect();
    let psnr = |p: &ChartPoint| p.accuracy.as_ref().unwrap().psnr_db;
    let ns = |p: &ChartPoint| p.cost.cpu_ns_per_query;
    check_front(&reprs, &r.pareto.psnr_vs_ns, &ns, &psnr, "psnr_vs_ns");
    check_front(&reprs, &r.pareto.psnr_vs_bytes, &|p| p.cost.model_bytes as f64, &psnr, "psnr_vs_bytes");
    check_front(&synth, &r.pareto.synthesis_repetition_vs_ns, &ns, &|p| -rho(p), "synthesis_repetition_vs_ns");

    for name in CHARTS {
        let files = &r.charts[name];
        assert_eq!(files.svg, format!("{name}.svg"));
        assert_eq!(files.png, format!("{name}.png"));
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
    let (r2, _) = read_report(&again.join("chart.json"));
    assert_eq!(r2.points, r.points);
    for name in CHARTS {
        assert_eq!(
            std::fs::read_to_string(again.join(format!("{name}.svg"))).unwrap(),
            std::fs::read_to_string(d.join(format!("{name}.svg"))).unwrap(),
            "{name}.svg differs when redrawn"
        );
    }
    crate::common::fails(
        &["chart", "--redraw", s(&again.join("psnr-vs-ns.svg")), "-o", s(&again)],
        "not a chart report",
    );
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
    let (r, _) = read_report(&d.join("chart.json"));
    assert!(r.png_error.as_deref().is_some_and(|e| e.contains("no-such-font.ttf")), "{:?}", r.png_error);
    assert_eq!(r.gpu.reason.as_deref(), Some("not probed (--no-gpu)"));
    assert!(!d.join("psnr-vs-ns.svg").exists() && !d.join("psnr-vs-ns.png").exists());
    crate::common::fails(&["chart", "--quick", "--size", "5", "-o", s(&d)], "--size must be 11..=256");
    crate::common::fails(&["chart", "--quick", "--steps", "0", "-o", s(&d)], "--steps must be at least 1");
}
