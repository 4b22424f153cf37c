//! Our samples files open with the `safetensors` Python package (an independent reader), and
//! hold what we wrote.

use std::process::Command;

use btf_core::formats::samples_file::save_samples;
use btf_core::{BtfMeta, BtfSamples, DirectionSet, Precision, SampleSource};
use glam::Vec3;

/// f16 storage: relative error at most 2^-11 on values <= 1, so 1e-3 absolute bounds it.
const F16_TOLERANCE: f64 = 1e-3;
/// f32 storage: values are written exactly; the JSON round trip of f32 -> f64 is exact too.
const F32_TOLERANCE: f64 = 1e-7;

#[test]
fn python_reads_what_we_write() {
    let Some(py) = btf_tests::python() else { return };
    let dir = btf_tests::output_dir("python_safetensors");
    let script = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("python/check_samples.py");
    for (precision, tol) in [(Precision::F16, F16_TOLERANCE), (Precision::F32, F32_TOLERANCE)] {
        let d = DirectionSet::ubo2003();
        let mut b = BtfSamples::zeros(d.clone(), d.clone(), 6, 5, precision, BtfMeta::new("python test")).unwrap();
        let mut spots = Vec::new();
        for (k, &(v, l, x, y)) in
            [(0usize, 0usize, 0u32, 0u32), (3, 70, 5, 4), (80, 80, 2, 3), (40, 1, 1, 0)].iter().enumerate()
        {
            let val = Vec3::new(0.1 + k as f32 * 0.2, 0.5, 0.9 - k as f32 * 0.1);
            b.set(v, l, x, y, val);
            let got = b.sample(v, l, x, y);
            spots.push(serde_json::json!([v, l, y, x, got.x, got.y, got.z]));
        }
        let file = dir.join(format!("samples-{precision:?}.safetensors"));
        save_samples(&b, &file).unwrap();
        let expected = serde_json::json!({
            "shape": [81, 81, 5, 6, 3],
            "dtype": format!("{precision:?}").to_uppercase(),
            "views": d.angles(),
            "spots": spots,
            "tolerance": tol,
        });
        let exp_path = dir.join(format!("expected-{precision:?}.json"));
        std::fs::write(&exp_path, serde_json::to_string(&expected).unwrap()).unwrap();
        let out = Command::new(&py).arg(&script).arg(&file).arg(&exp_path).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "python check failed for {precision:?}: {stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.starts_with("ok 4 samples"), "{stdout}");
    }
}
