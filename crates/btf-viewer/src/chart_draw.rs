//! The charts of a speed-accuracy report (`btf chart`, the demo): SVG and PNG through plotters'
//! own backends, a log x axis, the Pareto front drawn as a dashed line through ringed points,
//! a legend, point labels placed so they overlap neither each other nor the points.
//!
//! # Fonts
//!
//! plotters draws text through `ab_glyph` from a TrueType file read at run time: `BTF_FONT`
//! when set, else DejaVu Sans where Debian's `fonts-dejavu-core` (and other distributions)
//! put it. Rejected: plotters' `ttf` feature (font-kit links fontconfig and freetype, C
//! libraries and their -dev packages), rendering the SVG with resvg (a second renderer and font
//! database for the same text), a font embedded in the binary (700 KB of data in the repository).
//! Without a font, chart.json is still written and the error says what to install.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Result, anyhow};
use btf_core::sweep::{ChartFiles, ChartPoint, ChartReport, PointKind};

/// What [`write_outputs`] wrote.
pub(crate) struct Written {
    /// chart.json, then every chart file.
    pub(crate) files: Vec<PathBuf>,
    /// The final report (with `charts` and `png_error`).
    pub(crate) report: ChartReport,
}

/// Draws the charts of `report` into `dir` and writes chart.json (with `charts` and
/// `png_error` filled in). `dir` is created when missing (the folder `-o` names).
pub(crate) fn write_outputs(mut report: ChartReport, dir: &Path) -> Result<Written> {
    btf_core::fs::create_output_dir(dir)?;
    let mut files = Vec::new();
    report.charts.clear();
    report.png_error = match font_once().as_ref() {
        Ok(_) => {
            for spec in specs(&report) {
                let (svg, png) = draw(&spec, dir)?;
                report.charts.insert(spec.name.to_string(), ChartFiles { svg: file_name(&svg), png: file_name(&png) });
                files.push(svg);
                files.push(png);
            }
            None
        }
        Err(e) => Some(e.clone()),
    };
    let path = dir.join("chart.json");
    btf_core::fs::write_bytes_atomic(&path, format!("{}\n", serde_json::to_string_pretty(&report)?).as_bytes())?;
    files.insert(0, path);
    Ok(Written { files, report })
}

fn file_name(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// The registered font, once per process.
pub(crate) fn font_once() -> &'static Result<PathBuf, String> {
    static FONT: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    FONT.get_or_init(register_system_font)
}

/// Where Linux distributions put DejaVu Sans (Debian and Ubuntu: `fonts-dejavu-core`).
const FONT_CANDIDATES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Reads `BTF_FONT` or the first DejaVu Sans found and registers it as plotters' "sans-serif".
fn register_system_font() -> Result<PathBuf, String> {
    let env = std::env::var_os("BTF_FONT").map(PathBuf::from);
    let candidates: Vec<PathBuf> = match &env {
        Some(p) => vec![p.clone()],
        None => FONT_CANDIDATES.iter().map(PathBuf::from).collect(),
    };
    let Some((path, bytes)) = candidates.iter().find_map(|p| std::fs::read(p).ok().map(|b| (p.clone(), b))) else {
        return Err(match env {
            Some(p) => format!("BTF_FONT={} cannot be read", p.display()),
            None => format!(
                "no TrueType font for the chart text: install Debian's fonts-dejavu-core (looked in {}) or set BTF_FONT=/path/to/font.ttf",
                FONT_CANDIDATES.join(", ")
            ),
        });
    };
    // plotters keeps fonts for the life of the process: one file, read once.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, bytes)
        .map_err(|_| format!("{} is not a TrueType/OpenType font", path.display()))?;
    Ok(path)
}

/// One chart: series of labelled points on a log x axis, and its Pareto front.
/// A series: legend label, colour, points (x, y, point label).
type Series = (String, plotters::style::RGBColor, Vec<(f64, f64, String)>);

struct ChartSpec {
    name: &'static str,
    title: String,
    x_desc: &'static str,
    y_desc: &'static str,
    series: Vec<Series>,
    front: Vec<(f64, f64)>,
    /// Where the legend goes (away from where the points usually are).
    legend: plotters::chart::SeriesLabelPosition,
}

const FAMILY_COLOURS: [(&str, &str, plotters::style::RGBColor); 4] = [
    ("triple-plane", "Triple Plane", plotters::style::RGBColor(31, 119, 180)),
    ("neumip", "NeuMIP-like", plotters::style::RGBColor(255, 127, 14)),
    ("pca", "PCA-K", plotters::style::RGBColor(44, 160, 44)),
    ("sh", "SH (3 bands)", plotters::style::RGBColor(227, 119, 194)),
];

const METHOD_COLOURS: [plotters::style::RGBColor; 5] = [
    plotters::style::RGBColor(127, 127, 127),
    plotters::style::RGBColor(140, 86, 75),
    plotters::style::RGBColor(214, 39, 40),
    plotters::style::RGBColor(148, 103, 189),
    plotters::style::RGBColor(23, 190, 207),
];

/// The charts of a report.
fn specs(report: &ChartReport) -> Vec<ChartSpec> {
    let d = &report.data;
    let what = format!(
        "{} {}x{}, {} test pairs, {} threads",
        d.material, d.size, d.size, d.heldout_pairs, report.machine.threads
    );
    let repr_chart = |name, title: &str, x_desc, x: &dyn Fn(&ChartPoint) -> f64, front_ids: &[String]| {
        let y = |p: &ChartPoint| p.accuracy.as_ref().map(|a| a.psnr_db);
        let series = FAMILY_COLOURS
            .iter()
            .map(|(family, label, colour)| {
                let pts = report
                    .points_of(PointKind::Representation)
                    .filter(|p| p.family == *family)
                    .filter_map(|p| Some((x(p), y(p)?, p.id.clone())))
                    .collect();
                (label.to_string(), *colour, pts)
            })
            .collect();
        let front = front_ids.iter().filter_map(|id| report.point(id).and_then(|p| Some((x(p), y(p)?)))).collect();
        ChartSpec {
            name,
            title: format!("{title} ({what})"),
            x_desc,
            y_desc: "test PSNR, dB",
            series,
            front,
            legend: plotters::chart::SeriesLabelPosition::LowerRight,
        }
    };
    let ns = |p: &ChartPoint| p.cost.cpu_ns_per_query;
    let bytes = |p: &ChartPoint| p.cost.model_bytes as f64;
    let rho = |p: &ChartPoint| p.synthesis.as_ref().map(|s| s.plane.autocorrelation_at_period);
    let synth_series = report
        .points_of(PointKind::Synthesis)
        .enumerate()
        .filter_map(|(i, p)| {
            let s = p.synthesis.as_ref()?;
            let label = format!("{} (f_U W1 {:.2} std)", s.method, s.plane.w1_std);
            Some((label, METHOD_COLOURS[i % METHOD_COLOURS.len()], vec![(ns(p), rho(p)?, s.method.clone())]))
        })
        .collect();
    let synth_front = report
        .pareto
        .synthesis_repetition_vs_ns
        .iter()
        .filter_map(|id| report.point(id).and_then(|p| Some((ns(p), rho(p)?))))
        .collect();
    vec![
        repr_chart(
            CHART_NAMES[0],
            "Accuracy vs CPU cost",
            "CPU ns per query (log scale)",
            &ns,
            &report.pareto.psnr_vs_ns,
        ),
        repr_chart(
            CHART_NAMES[1],
            "Accuracy vs storage",
            "model bytes (log scale)",
            &bytes,
            &report.pareto.psnr_vs_bytes,
        ),
        ChartSpec {
            name: CHART_NAMES[2],
            title: format!("Synthesis: repetition vs CPU cost ({what})"),
            x_desc: "CPU ns per full BTF query (log scale)",
            y_desc: "f_U autocorrelation at the example period (1 = repeats)",
            series: synth_series,
            front: synth_front,
            legend: plotters::chart::SeriesLabelPosition::UpperRight,
        },
    ]
}

/// The charts, in the order they are drawn (file stems).
pub(crate) const CHART_NAMES: [&str; 3] = ["psnr-vs-ns", "psnr-vs-bytes", "synthesis-repetition-vs-ns"];

/// Chart size in pixels (SVG user units and PNG pixels).
const CHART_SIZE: (u32, u32) = (960, 640);

/// Draws `spec` as DIR/NAME.svg and DIR/NAME.png (atomically).
fn draw(spec: &ChartSpec, dir: &Path) -> Result<(PathBuf, PathBuf)> {
    use plotters::prelude::*;
    let svg_path = dir.join(format!("{}.svg", spec.name));
    let png_path = dir.join(format!("{}.png", spec.name));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, CHART_SIZE).into_drawing_area();
        draw_on(&root, spec).map_err(|e| anyhow!("drawing {}: {e}", svg_path.display()))?;
        root.present().map_err(|e| anyhow!("drawing {}: {e}", svg_path.display()))?;
    }
    btf_core::fs::write_bytes_atomic(&svg_path, svg.as_bytes())?;
    let (w, h) = CHART_SIZE;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, CHART_SIZE).into_drawing_area();
        draw_on(&root, spec).map_err(|e| anyhow!("drawing {}: {e}", png_path.display()))?;
        root.present().map_err(|e| anyhow!("drawing {}: {e}", png_path.display()))?;
    }
    btf_core::fs::write_atomic(&png_path, |f| {
        let enc = image::codecs::png::PngEncoder::new(f);
        image::ImageEncoder::write_image(enc, &rgb, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })?;
    Ok((svg_path, png_path))
}

/// The x range of a log axis around `xs`: from a power of ten (plotters places log ticks from
/// the first power of ten inside the range on, so a range starting mid-decade would have no
/// label before it) to 1, 2 or 5 times a power of ten.
fn log_range(xs: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) =
        xs.filter(|x| x.is_finite() && *x > 0.0).fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    if lo > hi {
        return 1.0..10.0;
    }
    let (lo, hi) = (lo / 1.2, hi * 1.2);
    let e = hi.log10().floor();
    let end = [1.0, 2.0, 5.0, 10.0].map(|m| m * 10f64.powf(e)).into_iter().find(|v| *v >= hi);
    10f64.powf(lo.log10().floor())..end.unwrap_or(hi)
}

/// Tick labels of a log axis: 1, 2 and 5 times a power of ten (others blank), with k / M.
fn log_label(x: &f64) -> String {
    let e = x.log10().floor();
    let m = x / 10f64.powf(e);
    if ![1.0, 2.0, 5.0].iter().any(|k| (m - k).abs() < 1e-6) {
        return String::new();
    }
    match *x {
        x if x >= 1e6 => format!("{}M", x / 1e6),
        x if x >= 1e4 => format!("{}k", x / 1e3),
        x if x >= 1.0 => format!("{x:.0}"),
        x => format!("{x}"),
    }
}

/// A linear range around `ys` with 8 % margin (at least 0.5 units).
fn lin_range(ys: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = ys.filter(|y| y.is_finite()).fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
    if lo > hi {
        return 0.0..1.0;
    }
    let m = ((hi - lo) * 0.08).max(0.5 * if hi.abs() > 2.0 { 1.0 } else { 0.02 });
    lo - m..hi + m
}

fn draw_on<DB: plotters::prelude::DrawingBackend>(
    root: &plotters::drawing::DrawingArea<DB, plotters::coord::Shift>,
    spec: &ChartSpec,
) -> Result<(), plotters::drawing::DrawingAreaErrorKind<DB::ErrorType>> {
    use plotters::prelude::*;
    root.fill(&WHITE)?;
    let all = || spec.series.iter().flat_map(|s| s.2.iter());
    let xr = log_range(all().map(|p| p.0));
    let yr = lin_range(all().map(|p| p.1));
    let mut chart = ChartBuilder::on(root)
        .caption(&spec.title, ("sans-serif", 20))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(xr.log_scale(), yr)?;
    chart
        .configure_mesh()
        .x_desc(spec.x_desc)
        .y_desc(spec.y_desc)
        .x_labels(40)
        .x_label_formatter(&log_label)
        .x_max_light_lines(0)
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()?;
    if spec.front.len() > 1 {
        chart
            .draw_series(DashedLineSeries::new(spec.front.iter().copied(), 8, 5, BLACK.stroke_width(2)))?
            .label("Pareto front")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    }
    let ring = chart.draw_series(spec.front.iter().map(|&p| Circle::new(p, 9, BLACK.stroke_width(2))))?;
    if spec.front.len() <= 1 {
        ring.label("Pareto front").legend(|(x, y)| Circle::new((x + 10, y), 6, BLACK.stroke_width(2)));
    }
    for (label, colour, pts) in &spec.series {
        if pts.is_empty() {
            continue;
        }
        let c = *colour;
        chart
            .draw_series(pts.iter().map(|(x, y, _)| Circle::new((*x, *y), POINT_RADIUS_PX, c.filled())))?
            .label(label.as_str())
            .legend(move |(x, y)| Circle::new((x + 10, y), POINT_RADIUS_PX, c.filled()));
    }
    // Point labels, placed so that they overlap neither each other nor the points.
    let font: TextStyle = ("sans-serif", 13).into_font().into();
    let named: Vec<(f64, f64, &String)> =
        spec.series.iter().flat_map(|s| s.2.iter()).map(|(x, y, n)| (*x, *y, n)).collect();
    let at: Vec<(i32, i32)> = named.iter().map(|(x, y, _)| chart.backend_coord(&(*x, *y))).collect();
    let sizes: Vec<(i32, i32)> = named
        .iter()
        .map(|(_, _, n)| root.estimate_text_size(n, &font).map(|(w, h)| (w as i32, h as i32)).unwrap_or((0, 0)))
        .collect();
    let offsets = place_labels(&at, &sizes);
    chart.draw_series(
        named
            .iter()
            .zip(offsets)
            .map(|((x, y, n), off)| EmptyElement::at((*x, *y)) + Text::new(n.to_string(), off, font.clone())),
    )?;
    chart
        .configure_series_labels()
        .position(spec.legend.clone())
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Radius of a chart point, pixels.
const POINT_RADIUS_PX: i32 = 5;

/// Label offsets (from the point to the label's top-left corner, pixels): for each point in turn
/// the first of a ring of candidate positions whose box misses every point and every label
/// placed before it; the first candidate when none does. `at` are the points' pixel positions,
/// `sizes` the labels' (width, height).
fn place_labels(at: &[(i32, i32)], sizes: &[(i32, i32)]) -> Vec<(i32, i32)> {
    type Rect = (i32, i32, i32, i32); // x0, y0, x1, y1
    let overlaps = |a: Rect, b: Rect| a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3;
    let r = POINT_RADIUS_PX + 1;
    let dots: Vec<Rect> = at.iter().map(|&(x, y)| (x - r, y - r, x + r, y + r)).collect();
    let mut placed: Vec<Rect> = Vec::with_capacity(at.len());
    at.iter()
        .zip(sizes)
        .map(|(&(x, y), &(w, h))| {
            let gap = POINT_RADIUS_PX + 2;
            let candidates = [
                (gap, -h - 2),
                (gap, 2),
                (-gap - w, -h - 2),
                (-gap - w, 2),
                (gap, -h / 2),
                (-gap - w, -h / 2),
                (-w / 2, -h - gap),
                (-w / 2, gap),
                (gap, -2 * h - 4),
                (gap, h + 4),
                (-gap - w, -2 * h - 4),
                (-gap - w, h + 4),
            ];
            let rect = |(dx, dy): (i32, i32)| (x + dx, y + dy, x + dx + w, y + dy + h);
            let free = |c: &(i32, i32)| {
                let b = rect(*c);
                !placed.iter().chain(&dots).any(|&o| overlaps(b, o))
            };
            let choice = candidates.iter().copied().find(free).unwrap_or(candidates[0]);
            placed.push(rect(choice));
            choice
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn crowded_labels_do_not_overlap() {
        // Four points a few pixels apart (as PCA-3/9/15/24 sit on the CPU-cost chart), labels
        // 40 x 13 pixels: every label box must miss the others and every point.
        let at = [(100, 100), (104, 96), (108, 104), (160, 100)];
        let sizes = [(40, 13); 4];
        let off = super::place_labels(&at, &sizes);
        let rects: Vec<_> =
            at.iter().zip(&off).map(|(&(x, y), &(dx, dy))| (x + dx, y + dy, x + dx + 40, y + dy + 13)).collect();
        for (i, a) in rects.iter().enumerate() {
            for b in &rects[i + 1..] {
                assert!(!(a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3), "labels {a:?} and {b:?} overlap");
            }
            for &(x, y) in &at {
                let r = super::POINT_RADIUS_PX;
                assert!(
                    !(a.0 < x + r && x - r < a.2 && a.1 < y + r && y - r < a.3),
                    "label {a:?} covers the point at ({x}, {y})"
                );
            }
        }
    }

    use super::*;

    #[test]
    fn log_axes_start_and_end_on_labelled_ticks() {
        assert_eq!(log_range([92.0, 5250.0].into_iter()), 10.0..10000.0);
        assert_eq!(log_range([150.0, 700.0].into_iter()), 100.0..1000.0);
        assert_eq!(log_range([15116.0, 722412.0].into_iter()), 10000.0..1e6);
        assert_eq!(log_range([f64::NAN, -1.0].into_iter()), 1.0..10.0);
        assert_eq!(log_label(&200.0), "200");
        assert_eq!(log_label(&300.0), "");
        assert_eq!(log_label(&50000.0), "50k");
        assert_eq!(log_label(&2e6), "2M");
    }
}
