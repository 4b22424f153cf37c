//! `btf query`: batch evaluation of a model for other tools, through .npy files.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use btf_core::Direction;
use btf_core::formats::npy::{Array2, read_npy, write_npy};
use btf_core::model::Query;
use btf_core::model::file::load_any;
use btf_core::position::PlanePoint;
use clap::Args;
use glam::{DVec2, Vec3};

/// Arguments of `btf query`.
#[derive(Args)]
#[command(after_help = "QUERIES.npy: float32 or float64, shape (N, 8), columns u, v, view x, y, z, light x, y, z \
    (u, v in example units, any magnitude: 1 = one example width; directions in the local frame, z = normal, \
    normalised on read). RGB.npy: float32, shape (N, 3), linear RGB (BTF x cos theta_light).")]
pub(crate) struct QueryArgs {
    /// Model file.
    model: PathBuf,
    /// Queries (.npy, N x 8).
    #[arg(long = "in")]
    input: PathBuf,
    /// Output (.npy, N x 3).
    #[arg(long = "out")]
    output: PathBuf,
}

pub(crate) fn run(a: QueryArgs) -> Result<()> {
    btf_core::fs::check_output(&a.output, &[&a.model, &a.input], btf_core::fs::OutputKind::Npy)?;
    let (model, _) = load_any(&a.model)?;
    let q = read_npy(&a.input)?;
    if q.cols != 8 {
        bail!("{}: {} columns, expected 8 (u, v, view xyz, light xyz)", a.input.display(), q.cols);
    }
    let queries: Vec<Query> = q
        .data
        .chunks_exact(8)
        .enumerate()
        .map(|(i, r)| {
            let view = Direction::try_new_named(Vec3::new(r[2], r[3], r[4]), "view")
                .with_context(|| format!("query row {i}"))?;
            let light = Direction::try_new_named(Vec3::new(r[5], r[6], r[7]), "light")
                .with_context(|| format!("query row {i}"))?;
            if !(r[0].is_finite() && r[1].is_finite()) {
                bail!("query row {i}: position ({}, {}) is not finite", r[0], r[1]);
            }
            Ok(Query::new(PlanePoint::from_f64(DVec2::new(r[0] as f64, r[1] as f64)), view, light))
        })
        .collect::<Result<_>>()?;
    let mut out = vec![Vec3::ZERO; queries.len()];
    model.as_model().eval_batch(&queries, &mut out);
    btf_core::evaluate::check_finite_outputs(&out, &a.model.display().to_string())?;
    write_npy(&a.output, &Array2 { rows: out.len(), cols: 3, data: out.iter().flat_map(|v| v.to_array()).collect() })?;
    eprintln!("[cpu] {} queries -> {}", out.len(), a.output.display());
    Ok(())
}
