//! `btf bench --gpu --software` end to end at a tiny size: every method's evaluator row (f32 and
//! f16), the tiled plane's hardware-filtered rows and PCA, every renderer row, finite positive times, the software flag and its label, the
//! JSON schema of the module docs of `cmd_bench.rs`; and a bad `--size`.
//!
//! The GPU case needs the software Vulkan driver (`mesa-vulkan-drivers libvulkan1`);
//! `BTF_SKIP_GPU=1` skips it explicitly.

use crate::common::{fails, ok};
use serde_json::Value;

/// The positional sources the GPU evaluator and renderer support.
const METHODS: [&str; 6] = ["tiled", "tiling", "linear", "histogram", "hex", "quilt"];

/// GPU vs CPU on the default Triple Plane (small-noise planes, tiled, f32): float rounding plus
/// WGSL atan2 through the concentric map; the parity tests bound it far tighter per stage.
const GPU_CPU_MAX_DIFF: f64 = 1e-3;

/// f16 vs f32 on the bench's random model: its features are below 1, so f16's 2^-11 relative
/// rounding moves each by < 5e-4 and the outputs by about 1e-4 (measured 9e-5; the per-query
/// bound is checked in tests/tests/gpu_f16.rs). A fast path that read wrong values would differ
/// by the features' own size (~0.1 through the MLP).
const F16_VS_F32_MAX: f64 = 1e-2;

/// Hardware-filtered vs exact on the bench's random model (features below 1): lavapipe filters
/// float textures with f32 weights (measured in tests/tests/gpu_hw_filter.rs), so the f32 row
/// differs by rounding and the f16 row by f16's rounding, as `F16_VS_F32_MAX`; 8-bit hardware
/// weights would move the features by < 2^-8 of their neighbour differences, also far below
/// what a wrong texel or layer gives (~0.1 through the MLP).
const HW_VS_EXACT_MAX: f64 = 1e-2;

/// The plane scene fills the frame: every pixel but a few at the far corners sees the lit plane.
const MIN_COVERED_FRACTION: f64 = 0.9;

fn positive(row: &Value, key: &str) -> f64 {
    let v = row[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {row}"));
    assert!(v.is_finite() && v > 0.0, "{key} = {v} in {row}");
    v
}

/// Checks one timed row: times finite and positive, min <= median, the 1920x1080 scaling.
fn check_times(row: &Value, queries: f64) {
    for prefix in ["ms", "wall_ms", "ms_per_1920x1080"] {
        let (median, min) = (positive(row, &format!("{prefix}_median")), positive(row, &format!("{prefix}_min")));
        assert!(min <= median, "{prefix}: min {min} > median {median} in {row}");
    }
    let scaled = positive(row, "ms_per_1920x1080_median") / positive(row, "ms_median");
    let want = 1920.0 * 1080.0 / queries;
    assert!((scaled / want - 1.0).abs() < 1e-9, "scaled by {scaled}, want {want}");
}

fn find<'a>(rows: &'a Value, method: &str, precision: &str) -> &'a Value {
    find_fetch(rows, method, precision, "exact")
}

/// The eval row of `method`, `precision` and `fetch` (render rows have no `fetch`: exact).
fn find_fetch<'a>(rows: &'a Value, method: &str, precision: &str, fetch: &str) -> &'a Value {
    rows.as_array()
        .unwrap()
        .iter()
        .find(|r| {
            r["method"] == method && r["precision"] == precision && r["fetch"].as_str().unwrap_or("exact") == fetch
        })
        .unwrap_or_else(|| panic!("no {method} {precision} {fetch} row in {rows}"))
}

#[test]
fn bench_gpu_software_reports_every_method() {
    if std::env::var("BTF_SKIP_GPU").is_ok_and(|v| v == "1") {
        eprintln!("BTF_SKIP_GPU=1: skipping a GPU test on request");
        return;
    }
    let (w, h) = (32u32, 24u32);
    let size = format!("{w}x{h}");
    let out = ok(&[
        "bench",
        "--json",
        "--queries",
        "1024",
        "--batch",
        "1024",
        "--repeat",
        "2",
        "--gpu",
        "--software",
        "--size",
        &size,
    ]);
    let r: Value = serde_json::from_str(&out).unwrap();
    let g = &r["gpu"];
    assert_eq!(g["schema"], "btf.bench.gpu/1");
    assert_eq!(g["software"], true);
    assert_eq!(g["device_type"], "Cpu");
    assert!(!g["adapter_name"].as_str().unwrap().is_empty());
    assert!(g["note"].as_str().unwrap().contains("never GPU performance"), "{}", g["note"]);
    assert!(["device_timestamps", "wall_clock"].contains(&g["timing"].as_str().unwrap()));
    assert_eq!((g["width"].as_u64(), g["height"].as_u64()), (Some(w as u64), Some(h as u64)));
    let queries = (w * h) as f64;
    assert_eq!(g["queries"].as_f64(), Some(queries));
    let diff = g["max_abs_diff_vs_cpu"].as_f64().unwrap();
    assert!(diff < GPU_CPU_MAX_DIFF, "GPU differs from CPU by {diff}");

    let eval = &g["eval"];
    // f32 and f16 per method, the tiled plane's two hardware rows, PCA.
    assert_eq!(eval.as_array().unwrap().len(), 2 * METHODS.len() + 2 + 1, "{eval}");
    for m in METHODS {
        check_times(find(eval, m, "f32"), queries);
        let f16 = find(eval, m, "f16");
        check_times(f16, queries);
        let d = positive(f16, "max_abs_diff_vs_f32");
        assert!(d < F16_VS_F32_MAX, "{m}: f16 differs from f32 by {d}");
        assert!(find(eval, m, "f32")["max_abs_diff_vs_f32"].is_null());
        assert_eq!(find(eval, m, "f32")["dispatches"], 1);
    }
    check_times(find(eval, "pca", "f32"), queries);
    for row in eval.as_array().unwrap() {
        let fetch = row["fetch"].as_str().unwrap_or_else(|| panic!("no fetch in {row}"));
        assert!(fetch == "exact" || (fetch == "hardware" && row["method"] == "tiled"), "{row}");
        assert_eq!(row["texture_format"].is_null(), fetch == "exact", "{row}");
    }
    for p in ["f32", "f16"] {
        let hw = find_fetch(eval, "tiled", p, "hardware");
        check_times(hw, queries);
        let format = hw["texture_format"].as_str().unwrap();
        assert!(["Rgba32Float", "Rgba16Float"].contains(&format), "{hw}");
        if p == "f16" {
            assert_eq!(format, "Rgba16Float", "{hw}");
        }
        let d = hw["max_abs_diff_vs_f32"].as_f64().unwrap_or_else(|| panic!("no diff in {hw}"));
        assert!(d.is_finite() && d < HW_VS_EXACT_MAX, "hardware {p} differs from exact f32 by {d}");
    }

    assert!(g["render_error"].is_null(), "{}", g["render_error"]);
    let render = &g["render"];
    assert_eq!(render.as_array().unwrap().len(), 2 * METHODS.len(), "{render}");
    for m in METHODS {
        for p in ["f32", "f16"] {
            let row = find(render, m, p);
            check_times(row, queries);
            assert_eq!(row["scene"], "plane");
            let covered = positive(row, "covered_fraction");
            assert!((MIN_COVERED_FRACTION..=1.0).contains(&covered), "{m} {p}: covered {covered}");
        }
    }
    assert!(g["target"]["met"].is_null(), "a software adapter never judges the GPU target: {}", g["target"]);
    assert!(g["target"]["ms_per_1920x1080"].is_null());
}

#[test]
fn bench_rejects_a_bad_size() {
    fails(&["bench", "--gpu", "--size", "0x5"], "expected WxH");
    fails(&["bench", "--gpu", "--size", "1920"], "expected WxH");
}
