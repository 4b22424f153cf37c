//! `report.html` of `btf demo`: one self-contained page (inline CSS, no script, no network) that
//! links the PNG and SVG files the demo wrote beside it, with relative paths.
//!
//! Sections: the machine and adapter, which step ran on which device, the images side by side,
//! the representation's accuracy against the reference, the speed-accuracy sweep (its charts
//! and table, from `chart/chart.json`), and the synthesis statistics per method. Every number
//! comes from a measurement of this run; a missing measurement is shown as missing, with why.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use btf_core::bench::Machine;
use btf_core::sweep::{ChartReport, PointKind};

/// One step of the demo: what, on which device, how long, what it wrote.
pub(crate) struct Step {
    pub(crate) name: String,
    /// "CPU (N threads)" or the adapter's description.
    pub(crate) device: String,
    pub(crate) seconds: f64,
    /// Files written, relative to the report.
    pub(crate) files: Vec<String>,
}

/// An image on the page.
pub(crate) struct Figure {
    /// Relative to the report.
    pub(crate) file: String,
    pub(crate) caption: String,
}

/// Accuracy of one representation against the reference (a row of the first table).
pub(crate) struct AccuracyRow {
    pub(crate) what: String,
    pub(crate) psnr_db: f64,
    pub(crate) l1: f64,
    pub(crate) dssim: Option<f64>,
    pub(crate) flip: Option<f64>,
}

/// Everything on the page.
pub(crate) struct Report {
    pub(crate) title: String,
    pub(crate) intro: String,
    pub(crate) machine: Machine,
    /// The GPU adapter used, or why none was.
    pub(crate) adapter: String,
    pub(crate) steps: Vec<Step>,
    pub(crate) figures: Vec<Figure>,
    /// GPU renders (empty: `render_note` says why).
    pub(crate) renders: Vec<Figure>,
    pub(crate) render_note: String,
    pub(crate) accuracy: Vec<AccuracyRow>,
    pub(crate) accuracy_note: String,
    /// The sweep's report, and the folder of its files relative to the report.
    pub(crate) chart: Option<(ChartReport, String)>,
    /// Why there is no chart, if there is none.
    pub(crate) chart_note: String,
}

/// HTML-escapes text.
pub(crate) fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// A number with `d` decimals, or a dash for a missing or non-finite one.
fn num(v: Option<f64>, d: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.d$}"),
        Some(x) => format!("{x}"),
        None => "&ndash;".into(),
    }
}

fn kib(v: Option<f64>) -> String {
    v.map_or("&ndash;".into(), |b| format!("{:.1}", b / 1024.0))
}

const CSS: &str = "body{font-family:sans-serif;margin:2em auto;max-width:1200px;color:#222;line-height:1.4}\
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:1.8em;border-bottom:1px solid #ccc}\
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}\
th,td{border:1px solid #bbb;padding:.25em .6em;text-align:right}th{background:#eee}\
td.l,th.l{text-align:left}tr.front td{background:#eef6ff}\
.figs{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}\
figure{margin:0;max-width:100%}figure img{max-width:560px;min-width:160px;image-rendering:pixelated;border:1px solid #ccc}\
figcaption{font-size:.85em;max-width:560px;color:#444}.note{color:#555;font-size:.9em}\
.chart img{max-width:100%;width:900px;border:1px solid #ccc}";

fn figures(html: &mut String, figs: &[Figure]) {
    html.push_str("<div class=\"figs\">\n");
    for f in figs {
        let _ = writeln!(
            html,
            "<figure><a href=\"{0}\"><img src=\"{0}\" alt=\"{1}\"></a><figcaption>{1}</figcaption></figure>",
            esc(&f.file),
            esc(&f.caption)
        );
    }
    html.push_str("</div>\n");
}

/// Writes `report` as HTML to `path` (atomically).
pub(crate) fn write(report: &Report, path: &Path) -> Result<()> {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{CSS}</style></head><body>\n<h1>{}</h1>\n<p>{}</p>\n",
        esc(&report.title),
        esc(&report.title),
        esc(&report.intro)
    );
    // Machine and devices.
    let _ = write!(
        h,
        "<h2>Machine</h2>\n<table><tr><th class=\"l\">CPU</th><td class=\"l\">{}</td></tr><tr><th class=\"l\">threads</th><td class=\"l\">{}</td></tr><tr><th class=\"l\">MLP kernel</th><td class=\"l\">{}</td></tr><tr><th class=\"l\">block encoder</th><td class=\"l\">{}</td></tr><tr><th class=\"l\">GPU adapter</th><td class=\"l\">{}</td></tr></table>\n",
        esc(&report.machine.cpu),
        report.machine.threads,
        esc(&report.machine.kernel),
        esc(&report.machine.encoder),
        esc(&report.adapter)
    );
    h.push_str("<h2>Steps and devices</h2>\n<table id=\"steps\"><tr><th class=\"l\">step</th><th class=\"l\">device</th><th>seconds</th><th class=\"l\">wrote</th></tr>\n");
    for s in &report.steps {
        let files: Vec<String> = s.files.iter().map(|f| format!("<a href=\"{0}\">{0}</a>", esc(f))).collect();
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{:.2}</td><td class=\"l\">{}</td></tr>",
            esc(&s.name),
            esc(&s.device),
            s.seconds,
            files.join(", ")
        );
    }
    h.push_str("</table>\n");
    // Images.
    h.push_str("<h2>Images</h2>\n");
    figures(&mut h, &report.figures);
    h.push_str("<h2>GPU renders</h2>\n");
    let _ = writeln!(h, "<p class=\"note\">{}</p>", esc(&report.render_note));
    if !report.renders.is_empty() {
        figures(&mut h, &report.renders);
    }
    // Accuracy of the demo's model.
    h.push_str("<h2>Representation accuracy against the reference</h2>\n");
    let _ = writeln!(h, "<p class=\"note\">{}</p>", esc(&report.accuracy_note));
    h.push_str("<table id=\"accuracy\"><tr><th class=\"l\">what</th><th>PSNR (dB)</th><th>L1</th><th>DSSIM</th><th>FLIP</th></tr>\n");
    for r in &report.accuracy {
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&r.what),
            num(Some(r.psnr_db), 2),
            num(Some(r.l1), 4),
            num(r.dssim, 4),
            num(r.flip, 4)
        );
    }
    h.push_str("</table>\n");
    // The sweep.
    h.push_str("<h2>Speed against accuracy</h2>\n");
    match &report.chart {
        None => {
            let _ = writeln!(h, "<p class=\"note\">{}</p>", esc(&report.chart_note));
        }
        Some((chart, dir)) => sweep_section(&mut h, chart, dir, &report.chart_note),
    }
    h.push_str("</body></html>\n");
    btf_core::fs::write_bytes_atomic(path, h.as_bytes())?;
    Ok(())
}

fn sweep_section(h: &mut String, chart: &ChartReport, dir: &str, note: &str) {
    let d = &chart.data;
    let _ = writeln!(
        h,
        "<p>Sweep ({:?} mode): {} {}x{} texels on the UBO2003 dome ({} x {} directions, {}), {} held-out (view, light) pairs shared by every representation; neural models trained {} steps of {} samples. GPU: {}.</p>",
        chart.mode,
        esc(&d.material),
        d.size,
        d.size,
        d.views,
        d.lights,
        esc(&d.precision),
        d.heldout_pairs,
        chart.training.steps,
        chart.training.batch,
        esc(chart.gpu.reason.as_deref().or(chart.gpu.adapter.as_deref()).unwrap_or("?"))
    );
    if !note.is_empty() {
        let _ = writeln!(h, "<p class=\"note\">{}</p>", esc(note));
    }
    for n in &chart.notes {
        let _ = writeln!(h, "<p class=\"note\">{}</p>", esc(n));
    }
    if let Some(e) = &chart.png_error {
        let _ = writeln!(h, "<p class=\"note\">Charts not drawn: {}</p>", esc(e));
    }
    // The accuracy charts first, in the order they are drawn (the map is sorted by name).
    let mut names: Vec<&String> = chart.charts.keys().collect();
    names.sort_by_key(|n| {
        (crate::chart_draw::CHART_NAMES.iter().position(|c| c == n).unwrap_or(usize::MAX), n.as_str())
    });
    for name in names {
        let files = &chart.charts[name];
        let (svg, png) = (format!("{dir}/{}", files.svg), format!("{dir}/{}", files.png));
        let _ = writeln!(
            h,
            "<figure class=\"chart\"><img src=\"{}\" alt=\"{}\"><figcaption>{} (<a href=\"{}\">SVG</a>, <a href=\"{}\">PNG</a>)</figcaption></figure>",
            esc(&svg),
            esc(name),
            esc(name),
            esc(&svg),
            esc(&png)
        );
    }
    let (f_ns, f_bytes) = (&chart.pareto.psnr_vs_ns, &chart.pareto.psnr_vs_bytes);
    h.push_str("<h3>Representations</h3>\n<p class=\"note\">Shaded rows are on a Pareto front (ns: front of PSNR vs CPU ns/query; bytes: of PSNR vs model bytes).</p>\n<table id=\"sweep\"><tr><th class=\"l\">id</th><th class=\"l\">representation</th><th>PSNR (dB)</th><th>L1</th><th>DSSIM</th><th>FLIP</th><th>CPU ns/query</th><th>threads</th><th>GPU ms / 1080p</th><th>KiB</th><th>train s</th><th class=\"l\">front</th></tr>\n");
    for p in chart.points_of(PointKind::Representation) {
        let on: Vec<&str> =
            [("ns", f_ns), ("bytes", f_bytes)].iter().filter(|(_, f)| f.contains(&p.id)).map(|(n, _)| *n).collect();
        let c = &p.cost;
        let a = p.accuracy.as_ref();
        let gpu = c.gpu_ms_1080p.map_or_else(
            || format!("<span title=\"{}\">absent</span>", esc(c.gpu_absent.as_deref().unwrap_or(""))),
            |v| format!("{v:.3}"),
        );
        let _ = writeln!(
            h,
            "<tr{}><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td></tr>",
            if on.is_empty() { "" } else { " class=\"front\"" },
            esc(&p.id),
            esc(&p.label),
            num(a.map(|a| a.psnr_db), 2),
            num(a.map(|a| a.l1), 4),
            num(a.and_then(|a| a.dssim), 4),
            num(a.and_then(|a| a.flip), 4),
            num(Some(c.cpu_ns_per_query), 1),
            c.cpu_threads,
            gpu,
            kib(Some(c.model_bytes as f64)),
            num(c.train_s, 1),
            on.join(", ")
        );
    }
    h.push_str("</table>\n");
    h.push_str("<h3>Synthesis statistics per method</h3>\n<p class=\"note\">On the sweep's baseline Triple Plane f_U, 3 x 3 example widths at one pixel per texel. W1 in example standard deviations (0 = the example's histogram); autocorrelation at the example's period (1 = exact repetition); rendered: RGB through the model at view 0, light 50 deg, against the model's own rendering of the example at that pair (what synthesis changes); W1 to the reference slice in linear units beside it. Synthesized positions have no reference, hence no PSNR.</p>\n<table id=\"synthesis\"><tr><th class=\"l\">method</th><th>f_U W1/std</th><th>f_U sliced W1</th><th>f_U autocorr. at period</th><th>f_U gradient energy ratio</th><th>f_U std ratio</th><th>rendered W1/std</th><th>rendered autocorr.</th><th>rendered W1 to reference</th><th>CPU ns/query</th><th>precomputed KiB</th></tr>\n");
    for p in chart.points_of(PointKind::Synthesis) {
        let Some(syn) = &p.synthesis else { continue };
        let (s, r, c) = (&syn.plane, &syn.rendered, &p.cost);
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&syn.method),
            num(Some(s.w1_std), 3),
            num(Some(s.sliced_w1), 3),
            num(Some(s.autocorrelation_at_period), 3),
            num(Some(s.gradient_energy_ratio), 3),
            num(Some(s.std_ratio), 3),
            num(Some(r.w1_std), 3),
            num(Some(r.autocorrelation_at_period), 3),
            num(Some(syn.rendered_w1_vs_reference), 4),
            num(Some(c.cpu_ns_per_query), 1),
            kib(Some(c.precomputed_bytes as f64))
        );
    }
    h.push_str("</table>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup() {
        assert_eq!(esc("<a href=\"x\">&'"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;");
        assert_eq!(num(None, 2), "&ndash;");
        assert_eq!(num(Some(1.23456), 2), "1.23");
    }
}
