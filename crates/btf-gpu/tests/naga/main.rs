//! btf-gpu's CPU-only shader tests, one test binary: every composed shader validated by naga,
//! host struct sizes and shared constants checked against it.

mod common;
mod render_naga;
mod shaders_naga;
