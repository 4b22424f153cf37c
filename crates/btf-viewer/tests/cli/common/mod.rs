//! Helpers shared by the command-line tests: run `btf`, expect success or a clear error, and
//! scratch folders under target/test-output/.

#![allow(dead_code, reason = "each test file uses its own subset of the helpers")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `btf` with `args`.
pub(crate) fn btf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_btf")).args(args).output().expect("running btf")
}

fn expect_success(args: &[&str]) -> Output {
    let o = btf(args);
    assert!(
        o.status.success(),
        "btf {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Runs `btf`, asserts success, returns stdout.
pub(crate) fn ok(args: &[&str]) -> String {
    String::from_utf8_lossy(&expect_success(args).stdout).into_owned()
}

/// Runs `btf`, asserts success, returns stdout followed by stderr.
pub(crate) fn ok_all(args: &[&str]) -> String {
    let o = expect_success(args);
    String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr)
}

/// Runs `btf`, asserts failure with `needle` in stderr and no panic.
pub(crate) fn fails(args: &[&str], needle: &str) {
    let o = btf(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "btf {args:?} should fail");
    assert!(err.contains(needle), "btf {args:?}: expected '{needle}' in:\n{err}");
    assert!(!err.contains("panicked"), "btf {args:?} panicked:\n{err}");
}

/// A fresh folder target/test-output/GROUP/NAME, printed so a person can look.
pub(crate) fn dir(group: &str, name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/test-output").join(group).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    println!("test output: {}", d.display());
    d
}

/// A path as &str.
pub(crate) fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
