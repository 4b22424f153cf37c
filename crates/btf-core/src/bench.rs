//! What `btf bench` measures: the machine, the query sets and models it times, the CPU
//! inference and training throughput, and the schema of its JSON ([`BenchReport`]; the GPU half
//! is filled by btf-gpu's bench, [`GpuBench`]).
//!
//! # The CPU figures
//!
//! - **Inference**: [`BtfModel::eval_batch`] of `queries` random queries (uniform positions,
//!   views and lights up to 74.5 degrees, seed 5) through the paper's Triple Plane
//!   (8 + 8 + 8 -> 32 -> 32 -> 32 -> 3 on a 64 x 64 positional plane, randomly initialised:
//!   the cost depends on the shape, not the weights), fastest of `repeat` (every row's batch
//!   once per round, round robin, so that a drifting host moves all rows alike); then the same
//!   queries with the MLP in 8 bits ([`Int8Neural`], the best [`Int8Kernel`](crate::model::mlp::int8::Int8Kernel) here), with its
//!   relative RMS difference from the f32 outputs on these queries (the accuracy cost on
//!   trained models, in dB on test pairs, is measured by `btf eval --mlp int8` and tabled in
//!   docs/BENCHMARKS.md); then both again with the feature planes in binary16
//!   ([`NeuralModel::with_f16_planes`]: 16 bytes per 8-channel texel instead of 32), each with
//!   its difference from the f32 row (`btf eval --planes f16` for trained models). The
//!   positional plane is [`BENCH_PLANE_SIZE`] a side unless `plane_size` says otherwise: at
//!   UBO2014's 400, f_U is 5.1 MB in f32, beyond a core's L2.
//! - **Training**: one Adam step (sample, forward, loss, backward, plane scatter, update; no
//!   blur) of `batch` samples of the procedural leather (64^2, whatever `plane_size` says) on
//!   the UBO2003 dome, after one warm-up step, fastest of `repeat`.
//!
//! # The GPU figures
//!
//! A frame's worth of queries ([`frame_queries`], default 1920 x 1080 = 2,073,600) laid out as an
//! image of the plane: pixel (x, y) looks at plane position ((x + 0.5) / H, (y + 0.5) / H) x 8
//! example widths with a one-pixel footprint (8 / H), the view tilting from 20 to 49 degrees
//! down the frame and turning +-8.6 degrees across it, one fixed light: neighbouring queries
//! are neighbours on the plane, as in a rendered frame. PCA-15 ([`random_pca`]) is random on
//! the UBO2003 dome (81 x 81 directions: each query searches both sets).
//!
//! Timings share the machine with whatever else runs on it; every report names the machine
//! ([`Machine`]) and the thread count.

use std::time::Instant;

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::direction::{Direction, DirectionSet};
use crate::error::Result;
use crate::model::mlp::Kernel;
use crate::model::neural::{BlockEncoder, Int8Neural, NeuralModel};
use crate::model::pca::PcaModel;
use crate::model::plane::FeaturePlane;
use crate::model::train::{TrainConfig, Trainer};
use crate::model::{BtfModel, Query};
use crate::position::PlanePoint;
use crate::rng::Rng;

/// The machine a figure was measured on.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Machine {
    /// The CPU's name (`/proc/cpuinfo`'s model name).
    pub cpu: String,
    /// Threads of the pool the CPU figures ran on.
    pub threads: usize,
    /// The MLP kernel this CPU runs ([`Kernel::detect`]).
    pub kernel: String,
    /// The neural query's block encoder this CPU runs ([`BlockEncoder::detect`]; empty in
    /// reports written before it was recorded).
    #[serde(default)]
    pub encoder: String,
}

impl Machine {
    /// This machine, now.
    pub fn detect() -> Self {
        Self {
            cpu: cpu_name(),
            threads: rayon::current_num_threads(),
            kernel: format!("{:?}", Kernel::detect()),
            encoder: format!("{:?}", BlockEncoder::detect()),
        }
    }
}

/// The CPU's name as `/proc/cpuinfo` gives it, or "unknown CPU".
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Side of the benchmark models' positional plane, texels.
pub const BENCH_PLANE_SIZE: u32 = 64;

/// Example widths across the height of the frame-like batch.
pub const BENCH_UV_SCALE: f32 = 8.0;

/// Queries of one 1920 x 1080 frame: what `ms_per_1920x1080` figures scale to.
pub const FRAME_QUERIES: f64 = 1920.0 * 1080.0;

/// The model every bench times: what a fresh `btf train` makes (the paper's Triple Plane shape
/// with [`crate::model::job::FRESH_OUTPUT`] and the pole blend; the parallax offset when
/// `parallax`) on a `plane_size` x `plane_size` positional plane ([`BENCH_PLANE_SIZE`] unless
/// asked), randomly initialised with seed 1.
pub fn bench_model(parallax: bool, plane_size: u32) -> Result<NeuralModel> {
    let config = crate::model::job::NeuralOverrides { parallax: Some(parallax), ..Default::default() }.fresh()?;
    NeuralModel::new(config, plane_size, plane_size, Vec3::splat(0.2), 1)
}

/// `n` random queries: uniform positions in the example, views and lights with polar angles
/// uniform in [0, 1.3) rad and any azimuth (seeded).
pub fn random_queries(n: usize, seed: u64) -> Vec<Query> {
    let mut rng = Rng::new(seed);
    let dir = |rng: &mut Rng| {
        Direction::from_spherical(rng.f32() * 1.3, rng.f32() * std::f32::consts::TAU)
            .expect("invariant: angles below 1.3 rad are on the hemisphere")
    };
    (0..n)
        .map(|_| {
            let (v, l) = (dir(&mut rng), dir(&mut rng));
            Query::new(PlanePoint::from_uv(Vec2::new(rng.f32(), rng.f32())), v, l)
        })
        .collect()
}

/// The frame-like batch of the module docs: pixel (x, y) of a `w` x `h` image.
pub fn frame_queries(w: u32, h: u32) -> Result<Vec<Query>> {
    let light = Direction::from_spherical(0.8, 2.0)?;
    let mut out = Vec::with_capacity(w as usize * h as usize);
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = ((x as f32 + 0.5) / w as f32, (y as f32 + 0.5) / h as f32);
            let view = Direction::from_spherical(0.35 + 0.5 * fy, 0.3 * (fx - 0.5))?;
            let uv = Vec2::new(x as f32 + 0.5, y as f32 + 0.5) / h as f32 * BENCH_UV_SCALE;
            let mut q = Query::new(PlanePoint::new(uv.floor().as_ivec2(), uv - uv.floor()), view, light);
            q.footprint = BENCH_UV_SCALE / h as f32;
            out.push(q);
        }
    }
    Ok(out)
}

/// A random PCA-15 (K = 5) on the UBO2003 dome with a `size` x `size` coefficient plane: the
/// shape of the accuracy tables' PCA baseline (timing does not depend on the values).
pub fn random_pca(size: u32, seed: u64) -> Result<PcaModel> {
    let k = 5;
    let dome = DirectionSet::ubo2003();
    let pairs = dome.len() * dome.len();
    let mut rng = Rng::new(seed);
    let mut r = || rng.f32() - 0.5;
    let coeffs =
        FeaturePlane::from_data(size, size, 3 * k, (0..size as usize * size as usize * 3 * k).map(|_| r()).collect())?;
    let mean = (0..pairs).map(|_| [r(), r(), r()]).collect();
    let basis = (0..pairs * 3 * k).map(|_| r()).collect();
    PcaModel::from_parts(k, coeffs, mean, basis, vec![true; pairs], dome.clone(), dome)
}

/// What the CPU bench runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CpuBenchConfig {
    /// Queries per inference batch.
    pub queries: usize,
    /// Samples per training step.
    pub batch: usize,
    /// Repetitions of each measurement (the best counts).
    pub repeat: usize,
    /// The model with the parallax offset.
    pub parallax: bool,
    /// Side of the model's positional plane, texels ([`BENCH_PLANE_SIZE`] by default).
    pub plane_size: u32,
}

/// `btf bench --json`: the CPU figures, and the GPU's when asked for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// The GPU bench (`btf bench --gpu`), else `None`.
    pub gpu: Option<GpuBench>,
    /// The machine.
    pub machine: Machine,
    /// CPU inference.
    pub inference: InferenceBench,
    /// CPU inference with the int8 MLP.
    pub inference_int8: InferenceBench,
    /// CPU inference with the feature planes in f16: the f32 MLP, then the int8 one (empty in
    /// reports written before it was measured).
    #[serde(default)]
    pub inference_f16_planes: Vec<InferenceBench>,
    /// CPU training.
    pub training: TrainingBench,
}

/// The CPU half of [`BenchReport`], what [`cpu_bench`] measures.
#[derive(Clone, Debug, PartialEq)]
pub struct CpuBench {
    /// f32 planes, f32 MLP.
    pub inference: InferenceBench,
    /// f32 planes, int8 MLP.
    pub inference_int8: InferenceBench,
    /// f16 planes: the f32 MLP, then the int8 one.
    pub inference_f16_planes: Vec<InferenceBench>,
    /// Training.
    pub training: TrainingBench,
}

/// CPU inference throughput.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InferenceBench {
    /// What was timed.
    pub what: String,
    /// With the parallax offset.
    pub parallax: bool,
    /// Queries per batch.
    pub queries: usize,
    /// Seconds of the fastest batch.
    pub seconds: f64,
    /// Queries per second.
    pub queries_per_s: f64,
    /// MLP GFLOP/s (2 per multiply-add; int8 rows: operations, 2 per multiply-add).
    pub mlp_gflops: f64,
    /// The MLP's arithmetic and kernel, e.g. `f32 (Avx512)`, `int8 (Vnni)`.
    pub mlp: String,
    /// The feature planes' precision: `f32` or `f16` (`f32` in reports written before).
    #[serde(default = "f32_name")]
    pub planes: String,
    /// Side of the positional plane, texels ([`BENCH_PLANE_SIZE`] in reports written before).
    #[serde(default = "default_plane_size")]
    pub plane_size: u32,
    /// Rows other than f32 planes with the f32 MLP: the relative RMS difference of the outputs
    /// from that row's, on these queries.
    pub relative_rms_vs_f32: Option<f64>,
}

fn f32_name() -> String {
    "f32".into()
}

fn default_plane_size() -> u32 {
    BENCH_PLANE_SIZE
}

/// CPU training throughput.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingBench {
    /// What was timed.
    pub what: String,
    /// Samples per step.
    pub batch: usize,
    /// Seconds of the fastest step.
    pub seconds_per_step: f64,
    /// Samples per second.
    pub samples_per_s: f64,
    /// MLP GFLOP/s of forward + backward (3 x the forward's).
    pub mlp_gflops_fwd_bwd: f64,
}

/// The fastest of `repeat` (at least one) timed calls of `f`, seconds.
fn fastest(repeat: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut best = f64::MAX;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        f()?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(best)
}

/// The CPU half of [`BenchReport`]: f32 and int8 inference on f32 and f16 planes, training.
pub fn cpu_bench(cfg: &CpuBenchConfig) -> Result<CpuBench> {
    let model = bench_model(cfg.parallax, cfg.plane_size)?;
    let half = model.with_f16_planes()?;
    let with = if cfg.parallax { " with the parallax offset (2 positional fetches)" } else { "" };
    let macs = model.mlp().macs() as f64;
    let queries = random_queries(cfg.queries, 5);
    let size = cfg.plane_size;
    let what = format!(
        "Triple Plane 8+8+8 -> 32 -> 32 -> 32 -> 3{with}, {size}x{size} f_U, full query (Rusinkiewicz, plane \
         fetches, MLP)"
    );
    let (f32_row, int8_row, f16_rows) = {
        let (int8, int8_half) = (Int8Neural::new(&model), Int8Neural::new(&half));
        let (f32_mlp, int8_mlp) = (format!("f32 ({:?})", Kernel::detect()), format!("int8 ({:?})", int8.kernel()));
        // f32 planes and MLP first: the reference the other rows' outputs are compared with.
        let rows: [(&dyn BtfModel, &str, &str); 4] = [
            (&model, &f32_mlp, "f32"),
            (&int8, &int8_mlp, "f32"),
            (&half, &f32_mlp, "f16"),
            (&int8_half, &int8_mlp, "f16"),
        ];
        // Round robin, the fastest of `repeat` per row: a host whose speed drifts over seconds
        // (shared cloud cores) moves every row alike.
        let mut outs = vec![vec![Vec3::ZERO; queries.len()]; rows.len()];
        let mut best = [f64::MAX; 4];
        for _ in 0..cfg.repeat.max(1) {
            for ((m, _, _), (out, b)) in rows.iter().zip(outs.iter_mut().zip(&mut best)) {
                let t = Instant::now();
                m.eval_batch(&queries, out);
                *b = b.min(t.elapsed().as_secs_f64());
            }
        }
        let inference = rows.iter().zip(&outs).zip(best).enumerate().map(|(i, (((_, mlp, planes), out), seconds))| {
            let relative_rms_vs_f32 = (i > 0).then(|| {
                let (err, mag) = outs[0].iter().zip(out).fold((0.0f64, 0.0f64), |(e, m), (a, b)| {
                    (e + (*a - *b).length_squared() as f64, m + a.length_squared() as f64)
                });
                (err / mag.max(f64::MIN_POSITIVE)).sqrt()
            });
            let qps = cfg.queries as f64 / seconds;
            InferenceBench {
                what: what.clone(),
                parallax: cfg.parallax,
                queries: cfg.queries,
                seconds,
                queries_per_s: qps,
                mlp_gflops: qps * macs * 2.0 / 1e9,
                mlp: mlp.to_string(),
                planes: planes.to_string(),
                plane_size: size,
                relative_rms_vs_f32,
            }
        });
        let [f32_row, int8_row, f16_f32, f16_int8]: [InferenceBench; 4] =
            inference.collect::<Vec<_>>().try_into().expect("invariant: one row per variant");
        (f32_row, int8_row, vec![f16_f32, f16_int8])
    };

    let src = crate::generate::ProceduralBtf::new(
        crate::generate::Material::Leather,
        BENCH_PLANE_SIZE,
        DirectionSet::ubo2003(),
        DirectionSet::ubo2003(),
        1,
    )?;
    let dense = crate::generate::generate(&src, crate::Precision::F16, &crate::no_progress)?;
    let train_cfg =
        TrainConfig { steps: 1 << 30, batch: cfg.batch, blur_start: 0.0, validate_every: 0, ..TrainConfig::default() };
    // Training always on the 64^2 leather: a dense copy at 400^2 would be 6.3 GB.
    drop(model);
    let mut trainer = Trainer::new(&dense, bench_model(cfg.parallax, BENCH_PLANE_SIZE)?, train_cfg, None)?;
    trainer.train_step()?; // warm-up
    let best_train = fastest(cfg.repeat, || trainer.train_step().map(|_| ()))?;
    let sps = cfg.batch as f64 / best_train;
    Ok(CpuBench {
        inference: f32_row,
        inference_int8: int8_row,
        inference_f16_planes: f16_rows,
        training: TrainingBench {
            what: "one Adam step: sample, forward, L1, backward, plane scatter, update (no blur)".into(),
            batch: cfg.batch,
            seconds_per_step: best_train,
            samples_per_s: sps,
            mlp_gflops_fwd_bwd: sps * macs * 6.0 / 1e9,
        },
    })
}

/// `btf bench --gpu`: the schema `btf.bench.gpu/1`, filled by btf-gpu.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GpuBench {
    /// `btf.bench.gpu/1`.
    pub schema: String,
    /// "NAME (BACKEND, TYPE)".
    pub adapter: String,
    /// The adapter's name.
    pub adapter_name: String,
    /// `DiscreteGpu`, `Cpu`, ...
    pub device_type: String,
    /// A software adapter: every figure is CPU time of a driver, not GPU performance.
    pub software: bool,
    /// What the figures are (software and wall-clock caveats).
    pub note: String,
    /// How `ms` was measured.
    pub timing: Timing,
    /// Batch width (queries laid out as an image).
    pub width: u32,
    /// Batch height.
    pub height: u32,
    /// Queries per batch.
    pub queries: usize,
    /// Timed repeats after one warm-up.
    pub repeats: usize,
    /// The model and that it is untrained.
    pub model: String,
    /// The tiled f32 path against the CPU reference on the same queries.
    pub max_abs_diff_vs_cpu: Option<f32>,
    /// Evaluator rows.
    pub eval: Vec<EvalRow>,
    /// Renderer rows.
    pub render: Vec<RenderRow>,
    /// Why the renderer could not run on this device.
    pub render_error: Option<String>,
    /// The target and whether it was met (not judged on a software adapter or without
    /// timestamps).
    pub target: BenchTarget,
}

/// How GPU milliseconds were measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Timing {
    /// Device timestamps around the passes.
    DeviceTimestamps,
    /// Wall clock (the adapter has no timestamp queries).
    WallClock,
}

/// Median and min of one row, in the timing's milliseconds and wall milliseconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowTimes {
    /// Median ms by `timing`.
    pub ms_median: f64,
    /// Min ms by `timing`.
    pub ms_min: f64,
    /// Median wall ms.
    pub wall_ms_median: f64,
    /// Min wall ms.
    pub wall_ms_min: f64,
    /// Median scaled to 1920 x 1080 queries.
    pub ms_per_1920x1080_median: f64,
    /// Min scaled to 1920 x 1080 queries.
    pub ms_per_1920x1080_min: f64,
}

impl RowTimes {
    /// The row of `device` and `wall` seconds per repeat (not empty) of `queries` queries.
    pub fn from_seconds(device: &mut [f64], wall: &mut [f64], queries: usize) -> Self {
        let scale = FRAME_QUERIES / queries as f64;
        let median_min = |v: &mut [f64]| {
            v.sort_by(f64::total_cmp);
            (v[v.len() / 2], v[0])
        };
        let (dm, dn) = median_min(device);
        let (wm, wn) = median_min(wall);
        Self {
            ms_median: dm * 1e3,
            ms_min: dn * 1e3,
            wall_ms_median: wm * 1e3,
            wall_ms_min: wn * 1e3,
            ms_per_1920x1080_median: dm * 1e3 * scale,
            ms_per_1920x1080_min: dn * 1e3 * scale,
        }
    }
}

/// One evaluator row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// `tiled`, a synthesis method's name, or `pca`.
    pub method: String,
    /// `f32` or `f16` planes.
    pub precision: String,
    /// The MLP's arithmetic: `f32` or `int8` (`MlpArith::name`).
    pub mlp: String,
    /// `exact` (4-tap fetch weighted in f32) or `hardware` (texture sampler; `tiled` only).
    pub fetch: String,
    /// The texture format of a hardware row.
    pub texture_format: Option<String>,
    /// Where the MLP's parameters were read from: `uniform` or `storage`
    /// (`btf_gpu::MlpParams::name`; `none` for PCA, which has no MLP; empty in reports
    /// written before the choice existed, which read storage).
    #[serde(default)]
    pub mlp_memory: String,
    /// The times.
    #[serde(flatten)]
    pub times: RowTimes,
    /// Dispatches per batch.
    pub dispatches: usize,
    /// f16, int8 and hardware rows: against the same method's exact f32 row.
    pub max_abs_diff_vs_f32: Option<f32>,
}

/// One renderer row (the plane scene).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderRow {
    /// The positional source.
    pub method: String,
    /// `f32` or `f16` planes.
    pub precision: String,
    /// The MLP's arithmetic: `f32` or `int8`.
    pub mlp: String,
    /// The renderer's path: `deferred` (G-buffer, compute shading) or `forward` (the query in
    /// the fragment shader).
    pub path: String,
    /// The scene.
    pub scene: String,
    /// The times of the three passes.
    #[serde(flatten)]
    pub times: RowTimes,
    /// Pixels with non-zero radiance.
    pub covered_fraction: f64,
}

/// A bench's target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchTarget {
    /// The target in words.
    pub what: String,
    /// The measured figure (absent when not judged).
    pub ms_per_1920x1080: Option<f64>,
    /// Whether it was met (absent when not judged).
    pub met: Option<bool>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_queries_are_neighbours_on_the_plane() {
        let q = frame_queries(4, 2).unwrap();
        assert_eq!(q.len(), 8);
        let d = q[1].pos.to_f64() - q[0].pos.to_f64();
        assert!((d.x - (BENCH_UV_SCALE / 2.0) as f64).abs() < 1e-6 && d.y.abs() < 1e-9, "{d}");
        assert!((q[0].footprint - BENCH_UV_SCALE / 2.0).abs() < 1e-6);
    }

    #[test]
    fn row_times_scale_to_a_frame() {
        let t = RowTimes::from_seconds(&mut [0.003, 0.001, 0.002], &mut [0.01, 0.01, 0.01], 1920 * 540);
        assert_eq!((t.ms_median, t.ms_min), (2.0, 1.0));
        assert!((t.ms_per_1920x1080_median - 4.0).abs() < 1e-12);
    }

    #[test]
    fn random_pca_is_a_valid_model() {
        let p = random_pca(4, 3).unwrap();
        assert_eq!(p.k(), 5);
        assert!(random_queries(3, 1).iter().all(|q| q.view.vec().z >= 0.0));
    }
}
