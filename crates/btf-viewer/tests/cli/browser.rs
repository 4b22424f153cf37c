//! report.html in a real browser: headless Chromium loads the page `btf demo` wrote, every
//! image on it must decode (a copy of the page with a one-line check script beside it, so
//! relative links resolve the same way), and a screenshot of the page is saved for a person.
//!
//! The browser is `BTF_BROWSER`, or `chromium-headless-shell` / `chromium` on the PATH
//! (scripts/test-all.sh installs Debian's `chromium-headless-shell` when missing). Without one
//! the test fails, unless `BTF_SKIP_BROWSER=1` asks to skip it.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::view_common::run_with_deadline;

/// Set to 1 to skip the browser check on purpose.
const SKIP_VAR: &str = "BTF_SKIP_BROWSER";

/// Milliseconds of virtual time the page gets to load its images.
const VIRTUAL_TIME_MS: u32 = 10_000;

/// The check the copy of the page runs once everything loaded: loaded / total images and the
/// sources of broken ones, written into an attribute of the body that `--dump-dom` prints.
const CHECK_SCRIPT: &str = "<script>window.addEventListener('load', () => { const i = [...document.images]; \
     const bad = i.filter(x => !(x.complete && x.naturalWidth > 0)).map(x => x.getAttribute('src')); \
     document.body.setAttribute('data-image-check', (i.length - bad.length) + '/' + i.length + ' broken:' + \
     bad.join(',')); });</script>";

/// The browser to use, or `None` when skipping was asked for.
fn browser() -> Option<PathBuf> {
    if std::env::var_os(SKIP_VAR).is_some_and(|v| v == "1") {
        eprintln!("{SKIP_VAR}=1: skipping the browser check of report.html on request");
        return None;
    }
    if let Some(b) = std::env::var_os("BTF_BROWSER") {
        return Some(PathBuf::from(b));
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in ["chromium-headless-shell", "chromium", "google-chrome"] {
        if let Some(p) = std::env::split_paths(&path).map(|d| d.join(name)).find(|p| p.is_file()) {
            return Some(p);
        }
    }
    panic!(
        "report.html must be opened in a browser: no chromium-headless-shell or chromium on the PATH; run \
         scripts/test-all.sh (it installs Debian's chromium-headless-shell) or set {SKIP_VAR}=1 to skip explicitly"
    );
}

fn headless(browser: &Path) -> Command {
    let mut c = Command::new(browser);
    // --no-sandbox: CI runs as root, where Chromium's sandbox refuses to start.
    c.args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--allow-file-access-from-files"]);
    c
}

/// Opens `dir/report.html` in the browser: at least `min_images` images, every one decoded;
/// a screenshot of the page to `screenshot`. Returns the images' count.
pub(crate) fn check_report(dir: &Path, min_images: usize, screenshot: &Path) -> Option<usize> {
    let browser = browser()?;
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let checked = dir.join("report-browser-check.html");
    std::fs::write(&checked, html.replace("</body>", &format!("{CHECK_SCRIPT}</body>"))).unwrap();
    let url = |p: &Path| format!("file://{}", std::fs::canonicalize(p).unwrap().display());
    let mut c = headless(&browser);
    c.arg(format!("--virtual-time-budget={VIRTUAL_TIME_MS}")).arg("--dump-dom").arg(url(&checked));
    let out = run_with_deadline(c);
    let _ = std::fs::remove_file(&checked);
    let dom = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{} --dump-dom failed: {}", browser.display(), String::from_utf8_lossy(&out.stderr));
    let attr = "data-image-check=\"";
    let at = dom.find(attr).unwrap_or_else(|| panic!("the browser did not run the image check; DOM:\n{dom}"));
    let result = &dom[at + attr.len()..];
    let result = &result[..result.find('"').unwrap()];
    let (counts, broken) = result.split_once(" broken:").unwrap();
    let (loaded, total) = counts.split_once('/').unwrap();
    let (loaded, total): (usize, usize) = (loaded.parse().unwrap(), total.parse().unwrap());
    assert!(broken.is_empty() && loaded == total, "report.html in {}: broken images {broken}", browser.display());
    assert!(total >= min_images, "report.html shows only {total} images");
    let mut c = headless(&browser);
    c.arg("--window-size=1280,3200")
        .arg(format!("--screenshot={}", screenshot.display()))
        .arg(url(&dir.join("report.html")));
    let out = run_with_deadline(c);
    assert!(
        out.status.success(),
        "{} --screenshot failed: {}",
        browser.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let shot = btf_core::image::Image::load(screenshot).unwrap();
    let px = shot.pixels();
    assert!(px.iter().any(|p| (*p - px[0]).abs().max_element() > 0.1), "the screenshot of report.html is blank");
    println!("report.html in {}: {total} images, all decoded; screenshot {}", browser.display(), screenshot.display());
    Some(total)
}
