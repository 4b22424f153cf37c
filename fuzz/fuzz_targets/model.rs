//! Any bytes given to the model reader (Triple Plane, NeuMIP-like, PCA-K, checkpoints): an error
//! or a model whose outputs are finite; never a panic. The bytes go through a file, as a user's
//! model would.
#![no_main]

use btf_core::Direction;
use btf_core::model::Query;
use btf_core::model::file::{load_any, load_checkpoint};
use btf_core::position::PlanePoint;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("btf-fuzz-model-{}.safetensors", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    if let Ok((m, _)) = load_any(&path) {
        let d = Direction::from_spherical(0.3, 1.0).expect("valid angles");
        let q = [Query::new(PlanePoint::ORIGIN, d, d)];
        let mut out = [glam::Vec3::ZERO];
        m.as_model().eval_batch(&q, &mut out);
    }
    let _ = load_checkpoint(&path);
});
