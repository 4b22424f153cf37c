//! Any bytes given to the glTF / GLB reader: an error or a valid mesh; never a panic, a read
//! outside the file's folder or an unbounded allocation. The bytes go through a file (the
//! reader resolves buffer URIs against its folder).
#![no_main]

use btf_core::render::load_gltf;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = std::env::temp_dir().join(format!("btf-fuzz-gltf-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        return;
    }
    let ext = if data.starts_with(b"glTF") { "glb" } else { "gltf" };
    let path = dir.join(format!("fuzz.{ext}"));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    if let Ok(mesh) = load_gltf(&path) {
        mesh.validate().expect("a loaded mesh is valid");
    }
});
