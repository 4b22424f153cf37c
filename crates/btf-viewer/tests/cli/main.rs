//! The `btf` command line and viewer end to end, one test binary: each module runs the built
//! `btf` on one area (commands, bench, chart, render, synthesis, the offscreen viewer, the
//! window under `xvfb-run`, report.html in headless Chromium).

mod browser;
mod cli;
mod cli_bench;
mod cli_chart;
mod cli_render;
mod cli_synth;
mod common;
mod hostile;
mod mutations;
mod view_common;
mod view_offscreen;
mod view_window;
