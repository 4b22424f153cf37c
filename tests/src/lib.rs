//! Shared helpers of the cross-crate tests (`tests/tests/*.rs`).

use std::path::PathBuf;

pub mod parity;

/// A fresh scratch folder under the workspace's `target/test-output/NAME`, printed so a person
/// can look at what a test wrote.
pub fn output_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/test-output").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("creating the test output folder");
    println!("test output: {}", d.display());
    d
}

/// The path of `target/test-output/NAME` (without creating or clearing it).
pub fn output_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/test-output").join(name)
}

/// True when the caller asked to skip a class of tests with `VAR=1`.
pub fn skip_requested(var: &str) -> bool {
    std::env::var(var).map(|v| v == "1").unwrap_or(false)
}

/// The GPU for tests: the software adapter. Panics with what to install when there is none,
/// unless `BTF_SKIP_GPU=1` (then `None`).
pub fn software_gpu() -> Option<btf_gpu::Gpu> {
    if skip_requested("BTF_SKIP_GPU") {
        eprintln!("BTF_SKIP_GPU=1: skipping a GPU test on request");
        return None;
    }
    match btf_gpu::Gpu::new(btf_gpu::AdapterChoice::Software) {
        Ok(g) => Some(g),
        Err(e) => panic!(
            "{e}\nGPU tests need the software Vulkan adapter: run scripts/test-all.sh (it installs \
             mesa-vulkan-drivers) or set BTF_SKIP_GPU=1 to skip them explicitly"
        ),
    }
}

/// The virtual environment's Python: `BTF_PYTHON`, or `target/pyenv` made by scripts/test-all.sh.
pub fn python() -> Option<std::path::PathBuf> {
    if skip_requested("BTF_SKIP_PYTHON") {
        eprintln!("BTF_SKIP_PYTHON=1: skipping a Python cross-check on request");
        return None;
    }
    let p = std::env::var_os("BTF_PYTHON")
        .map(Into::into)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/pyenv/bin/python"));
    assert!(
        p.exists(),
        "{} is missing: run scripts/test-all.sh (it creates the Python environment) or set BTF_SKIP_PYTHON=1",
        p.display()
    );
    Some(p)
}
