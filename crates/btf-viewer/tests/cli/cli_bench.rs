//! `btf bench --gpu --software` end to end at a tiny size: every method's evaluator row (f32 and
//! f16), the tiled plane's hardware-filtered rows and PCA, every renderer row, finite positive times, the software flag and its label, the
//! JSON schema (`btf_core::bench::BenchReport`); and a bad `--size`.
//!
//! The GPU case needs the software Vulkan driver (`mesa-vulkan-drivers libvulkan1`);
//! `BTF_SKIP_GPU=1` skips it explicitly.

use crate::common::{fails, ok};
use btf_core::bench::{BenchReport, EvalRow, RowTimes};

/// The positional sources the GPU evaluator and renderer support.
const METHODS: [&str; 8] =
    ["tiled", "tiling", "linear", "histogram", "hex", "quilt", "structure", "structure-triangle"];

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

/// The int8 MLP against the f32 one on the bench's model: each of the four layers rounds its
/// inputs and weights to 8 bits (half a step of 1/127 of the largest each), about 1 % of an
/// output of order 0.2-1 through four layers at worst (`btf bench` prints the RMS: 0.1 %).
const INT8_VS_F32_MAX: f64 = 2e-2;
/// The f16 MLP against the f32 one: binary16 rounds each of ~100 products and sums per output
/// to 2^-11 relative, measured 1e-2 at most on N(0, 1) planes (`gpu_f16_mlp.rs`); the same
/// bound as int8's.
const F16_MLP_VS_F32_MAX: f64 = 2e-2;

/// The plane scene fills the frame: every pixel but a few at the far corners sees the lit plane.
const MIN_COVERED_FRACTION: f64 = 0.9;

fn positive(v: f64, what: &str) -> f64 {
    assert!(v.is_finite() && v > 0.0, "{what} = {v}");
    v
}

/// Checks one timed row: times finite and positive, min <= median, the 1920x1080 scaling.
fn check_times(t: &RowTimes, queries: f64) {
    for (what, median, min) in [
        ("ms", t.ms_median, t.ms_min),
        ("wall_ms", t.wall_ms_median, t.wall_ms_min),
        ("ms_per_1920x1080", t.ms_per_1920x1080_median, t.ms_per_1920x1080_min),
    ] {
        let (median, min) = (positive(median, what), positive(min, what));
        assert!(min <= median, "{what}: min {min} > median {median} in {t:?}");
    }
    let scaled = t.ms_per_1920x1080_median / t.ms_median;
    let want = 1920.0 * 1080.0 / queries;
    assert!((scaled / want - 1.0).abs() < 1e-9, "scaled by {scaled}, want {want}");
}

/// The exact eval row of `method` and `precision`.
fn find<'a>(rows: &'a [EvalRow], method: &str, precision: &str) -> &'a EvalRow {
    find_fetch(rows, method, precision, "exact")
}

/// The eval row of `method`, `precision` and `fetch` (the first: the MLP's parameters where
/// the evaluator puts them by default; a row with them forced into storage follows it).
fn find_fetch<'a>(rows: &'a [EvalRow], method: &str, precision: &str, fetch: &str) -> &'a EvalRow {
    rows.iter()
        .find(|r| r.method == method && r.precision == precision && r.fetch == fetch && r.mlp == "f32")
        .unwrap_or_else(|| panic!("no {method} {precision} {fetch} row in {rows:?}"))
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
    let r: BenchReport = serde_json::from_str(&out).unwrap();
    let g = r.gpu.expect("a gpu section with --gpu");
    assert_eq!(g.schema, "btf.bench.gpu/1");
    assert!(g.software);
    assert_eq!(g.device_type, "Cpu");
    assert!(!g.adapter_name.is_empty());
    assert!(g.note.contains("never GPU performance"), "{}", g.note);
    assert_eq!((g.width, g.height), (w, h));
    let queries = (w * h) as f64;
    assert_eq!(g.queries as f64, queries);
    let diff = g.max_abs_diff_vs_cpu.unwrap() as f64;
    assert!(diff < GPU_CPU_MAX_DIFF, "GPU differs from CPU by {diff}");

    let eval = &g.eval;
    // f32 and f16 planes and the int8 and f16 MLPs per method (lavapipe has SHADER_F16), the
    // tiled plane's two hardware rows, the weights in storage for tiled and histogram, PCA.
    assert_eq!(eval.len(), 4 * METHODS.len() + 2 + 2 + 1, "{eval:?}");
    for m in ["tiled", "histogram"] {
        // The same weights from the other memory: the same arithmetic, so the same values.
        let uniform = find(eval, m, "f32");
        assert_eq!(uniform.mlp_memory, "uniform", "{uniform:?}");
        let storage = eval
            .iter()
            .find(|r| r.method == m && r.mlp_memory == "storage")
            .unwrap_or_else(|| panic!("no {m} storage row"));
        check_times(&storage.times, queries);
        assert!(storage.max_abs_diff_vs_f32.unwrap() < 1e-5, "{storage:?}");
    }
    assert_eq!(find(eval, "pca", "f32").mlp_memory, "none");
    for m in METHODS {
        check_times(&find(eval, m, "f32").times, queries);
        let f16 = find(eval, m, "f16");
        check_times(&f16.times, queries);
        let d = positive(f16.max_abs_diff_vs_f32.unwrap() as f64, "max_abs_diff_vs_f32");
        assert!(d < F16_VS_F32_MAX, "{m}: f16 differs from f32 by {d}");
        assert!(find(eval, m, "f32").max_abs_diff_vs_f32.is_none());
        assert_eq!(find(eval, m, "f32").dispatches, 1);
        let int8 = eval.iter().find(|r| r.method == m && r.mlp == "int8").unwrap_or_else(|| panic!("no {m} int8 row"));
        check_times(&int8.times, queries);
        let d = positive(int8.max_abs_diff_vs_f32.unwrap() as f64, "int8 max_abs_diff_vs_f32");
        assert!(d < INT8_VS_F32_MAX, "{m}: the int8 MLP differs from f32 by {d}");
        let half =
            eval.iter().find(|r| r.method == m && r.mlp == "f16").unwrap_or_else(|| panic!("no {m} f16 MLP row"));
        check_times(&half.times, queries);
        let d = positive(half.max_abs_diff_vs_f32.unwrap() as f64, "f16 MLP max_abs_diff_vs_f32");
        assert!(d < F16_MLP_VS_F32_MAX, "{m}: the f16 MLP differs from f32 by {d}");
    }
    check_times(&find(eval, "pca", "f32").times, queries);
    for row in eval {
        assert!(row.fetch == "exact" || (row.fetch == "hardware" && row.method == "tiled"), "{row:?}");
        assert_eq!(row.texture_format.is_none(), row.fetch == "exact", "{row:?}");
    }
    for p in ["f32", "f16"] {
        let hw = find_fetch(eval, "tiled", p, "hardware");
        check_times(&hw.times, queries);
        let format = hw.texture_format.as_deref().unwrap();
        assert!(["Rgba32Float", "Rgba16Float"].contains(&format), "{hw:?}");
        if p == "f16" {
            assert_eq!(format, "Rgba16Float", "{hw:?}");
        }
        let d = hw.max_abs_diff_vs_f32.unwrap_or_else(|| panic!("no diff in {hw:?}")) as f64;
        assert!(d.is_finite() && d < HW_VS_EXACT_MAX, "hardware {p} differs from exact f32 by {d}");
    }

    assert!(g.render_error.is_none(), "{:?}", g.render_error);
    // Deferred: f32 and f16 planes and the int8 MLP per method; forward: tiled and histogram.
    assert_eq!(g.render.len(), 3 * METHODS.len() + 2, "{:?}", g.render);
    for m in ["tiled", "histogram"] {
        let row = g.render.iter().find(|r| r.method == m && r.path == "forward").unwrap();
        check_times(&row.times, queries);
        assert!((MIN_COVERED_FRACTION..=1.0).contains(&row.covered_fraction), "{row:?}");
    }
    for m in METHODS {
        for (p, mlp) in [("f32", "f32"), ("f16", "f32"), ("f32", "int8")] {
            let row = g
                .render
                .iter()
                .find(|r| r.method == m && r.precision == p && r.mlp == mlp && r.path == "deferred")
                .unwrap();
            check_times(&row.times, queries);
            assert_eq!(row.scene, "plane");
            let covered = positive(row.covered_fraction, "covered_fraction");
            assert!((MIN_COVERED_FRACTION..=1.0).contains(&covered), "{m} {p}: covered {covered}");
        }
    }
    assert!(g.target.met.is_none(), "a software adapter never judges the GPU target: {:?}", g.target);
    assert!(g.target.ms_per_1920x1080.is_none());
}

#[test]
fn bench_rejects_a_bad_size() {
    fails(&["bench", "--gpu", "--size", "0x5"], "each side must be 1..=");
    fails(&["bench", "--gpu", "--size", "1920"], "expected WxH");
}
