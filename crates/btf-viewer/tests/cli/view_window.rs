//! The real window, end to end: `xvfb-run -a btf view --script FILE` opens eframe on a virtual
//! X server (wgpu on the software adapter), the script switches the method and the UV scale and
//! saves window screenshots (`ViewportCommand::Screenshot`), and this test checks them.
//!
//! Needs `xvfb xauth` and the software Vulkan driver (`mesa-vulkan-drivers libvulkan1`);
//! `scripts/test-all.sh` installs them. Missing, the test fails saying so; `BTF_SKIP_GPU=1`
//! skips it.

use std::process::Command;

use crate::view_common::*;

/// The window's inner size, pixels (at one pixel per point, forced below).
const SIZE: (u32, u32) = (640, 400);
/// Below this standard deviation (8-bit levels) an image counts as blank.
const NOT_BLANK_MIN_STD: f64 = 3.0;
/// Two screenshots that should show different scenes differ at least this much there (mean,
/// 8-bit levels).
const DIFFERENT_MIN_MEAN: f64 = 2.0;

#[test]
fn window_switches_method_and_uv_scale_and_saves_screenshots() {
    if skipped("window") {
        return;
    }
    match Command::new("xvfb-run").arg("--help").output() {
        Ok(_) => {}
        Err(e) => panic!(
            "xvfb-run is needed for the viewer's window test ({e}): install `xvfb xauth` \
             (scripts/test-all.sh does), or set {SKIP_VAR}=1 to skip the GPU tests"
        ),
    }
    let dir = crate::common::dir("view", "window");
    let d = |n: &str| dir.join(n).display().to_string();
    let script = format!(
        "method tiling\nuv-scale 1\nwait-frames 2\nscreenshot {}\n\
         method histogram\nuv-scale 15\nwait-frames 2\nscreenshot {}\n\
         light 200 20\nwait-frames 2\nscreenshot {}\nquit\n",
        d("tiling-1.png"),
        d("histogram-15.png"),
        d("histogram-15-light.png"),
    );
    let s = dir.join("script.txt");
    std::fs::write(&s, script).unwrap();
    let size = format!("{}x{}", SIZE.0, SIZE.1);
    let mut cmd = Command::new("xvfb-run");
    cmd.args(["-a", "-s", "-screen 0 1024x768x24", env!("CARGO_BIN_EXE_btf"), "view", "--software"])
        .args(["--size", &size, "--script", crate::common::s(&s), "--cache-dir", crate::common::s(&dir.join("cache"))])
        .args(DEMO_ARGS)
        // winit would otherwise derive a scale factor from the virtual screen's DPI.
        .env("WINIT_X11_SCALE_FACTOR", "1");
    let out = expect_success(&run_with_deadline(cmd), "xvfb-run btf view");
    assert!(out.contains("Cpu"), "the software adapter is named:\n{out}");

    let shots: Vec<_> = ["tiling-1", "histogram-15", "histogram-15-light"]
        .into_iter()
        .map(|n| (n, load(&dir.join(format!("{n}.png")))))
        .collect();
    for (n, img) in &shots {
        assert_eq!((img.width(), img.height()), SIZE, "{n}: a screenshot is the whole window");
        let s = std_levels(img);
        assert!(s > NOT_BLANK_MIN_STD, "{n} looks blank: std {s:.2} levels");
    }
    // The scene is the right part of the window (the controls are on the left, the status at
    // the bottom); each change of the script changes it.
    let scene = |i: &btf_core::image::Image| crop(i, 0.7, 0.05, 0.98, 0.55);
    for (a, b) in [(0, 1), (1, 2)] {
        let s = std_levels(&scene(&shots[a].1));
        assert!(s > NOT_BLANK_MIN_STD, "{}: the scene area looks blank (std {s:.2})", shots[a].0);
        let m = mean_diff_levels(&scene(&shots[a].1), &scene(&shots[b].1));
        eprintln!("{} vs {}, scene area: {m:.2} levels", shots[a].0, shots[b].0);
        assert!(m > DIFFERENT_MIN_MEAN, "{} and {} should differ in the scene: {m:.2} levels", shots[a].0, shots[b].0);
    }
}
