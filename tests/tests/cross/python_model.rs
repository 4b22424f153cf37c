//! The model file can be rebuilt in Python from docs/FORMATS.md alone: the documented snippet
//! (extracted from the document by the script) evaluates the same values as btf-core.

use std::process::Command;

use btf_core::Direction;
use btf_core::model::Query;
use btf_core::model::file::{ModelInfo, save_model};
use btf_core::model::neural::{NeuralConfig, NeuralConfigBuilder, NeuralModel};
use btf_core::position::PlanePoint;
use btf_core::rng::Rng;
use glam::{Vec2, Vec3};

/// f32 (ours) against float64 (numpy) through 4 layers of width 32 on outputs of order 1:
/// a few f32 ulps per multiply-add, ~1e-5 in all.
const PYTHON_MODEL_TOLERANCE: f64 = 1e-4;

#[test]
fn python_rebuilds_the_model_from_the_docs() {
    check_python_rebuild("python_model", NeuralConfig::triple_plane());
}

/// The parallax offset as documented: heights of a few texels moved along grazing views.
#[test]
fn python_rebuilds_a_parallax_model_from_the_docs() {
    check_python_rebuild(
        "python_model_parallax",
        NeuralConfigBuilder { parallax: true, ..NeuralConfig::triple_plane().to_builder() }.build().unwrap(),
    );
}

/// The pole blend as documented: the ring table rebuilt in Python from f_D; a fifth of the
/// queries are exact mirror pairs (w = 1) and more lie within the blend.
#[test]
fn python_rebuilds_a_pole_blend_model_from_the_docs() {
    check_python_rebuild(
        "python_model_pole_blend",
        NeuralConfigBuilder {
            pole_blend: true,
            output_softplus: true,
            output_relu: false,
            ..NeuralConfig::triple_plane().to_builder()
        }
        .build()
        .unwrap(),
    );
}

fn check_python_rebuild(name: &str, config: NeuralConfig) {
    let Some(py) = btf_tests::python() else { return };
    let dir = btf_tests::output_dir(name);
    let mut model = NeuralModel::new(config, 12, 10, Vec3::splat(0.4), 5).unwrap();
    // Make the planes matter (fresh planes are small noise).
    let mut rng = Rng::new(8);
    model.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
    if model.config().parallax() {
        // Channel 0 is the height: N(0, 1) / 8 units are N(0, 4) texels.
        let c = model.config().u_channels();
        model.plane_u_values_mut().iter_mut().step_by(c).for_each(|v| *v /= 8.0);
    }
    let path = dir.join("model.safetensors");
    save_model(&model, &ModelInfo::default(), &path).unwrap();
    let mut queries = Vec::new();
    for i in 0..40 {
        let u = Vec2::new(rng.f32(), rng.f32());
        let v = Direction::from_spherical(rng.f32() * 1.4, rng.f32() * std::f32::consts::TAU).unwrap();
        let l = if i < 8 {
            // Exact mirror pairs from f32 angles, as a measured dome has them: the pole rule.
            let (theta, phi) = (v.vec().z.acos(), v.vec().y.atan2(v.vec().x));
            Direction::from_spherical(theta, phi + std::f32::consts::PI).unwrap()
        } else if i < 16 {
            // Near mirror pairs (theta_h up to a few degrees): inside the pole blend.
            let (theta, phi) = (v.vec().z.acos(), v.vec().y.atan2(v.vec().x));
            Direction::from_spherical(theta + 0.05 * (rng.f32() - 0.5), phi + std::f32::consts::PI + 0.05).unwrap()
        } else {
            Direction::from_spherical(rng.f32() * 1.4, rng.f32() * std::f32::consts::TAU).unwrap()
        };
        let o = model.eval_one(&Query::new(PlanePoint::from_uv(u), v, l));
        let (v, l) = (v.vec(), l.vec());
        queries.push(serde_json::json!([u.x, u.y, v.x, v.y, v.z, l.x, l.y, l.z, o.x, o.y, o.z]));
    }
    let exp = dir.join("expected.json");
    std::fs::write(&exp, serde_json::json!({ "queries": queries, "tolerance": PYTHON_MODEL_TOLERANCE }).to_string())
        .unwrap();
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(&py)
        .arg(root.join("tests/python/check_model.py"))
        .arg(root.join("docs/FORMATS.md"))
        .arg(&path)
        .arg(&exp)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "python model check failed: {stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.starts_with("ok 40 queries"), "{stdout}");
    println!("{stdout}");
}
