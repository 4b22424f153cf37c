//! CPU-vs-GPU parity: one small trait ([`Backend`]) that the CPU reference and the GPU (software
//! adapter) both implement, so each test body is written once and run on both; comparisons with
//! named tolerances ([`Tolerance`]); on failure, the values (CSV) or images (PNG, EXR) of both
//! sides and their difference under `target/test-output/parity/STAGE/`.
//!
//! Every stage returns flat f32 values with a fixed number per input (`stride`), so one
//! comparison and one CSV writer serve every stage.

use std::fmt::Write as _;

use btf_core::Direction;
use btf_core::concentric::{disk_to_square, hemisphere_to_plane};
use btf_core::gpu_layout::{GpuPlanePoint, GpuQuery};
use btf_core::image::{Image, Tonemap};
use btf_core::model::neural::{NeuralModel, TiledPlane};
use btf_core::model::plane::Addressing;
use btf_core::model::{PositionalFeatures, Query};
use btf_core::position::PlanePoint;
use btf_core::rusinkiewicz::half_diff;
use btf_core::synth::hash::{hash_vertex, vertex_random};
use btf_core::synth::triangle_grid::triangle_grid;
pub use btf_gpu::stages::TRIANGLE_GRID_VALUES;
use btf_gpu::stages::{Stage, StageRunner};
use glam::{IVec2, Vec2, Vec3};

/// One probe of every plane fetch of a model (see [`Stage::PlaneFetch`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FetchProbe {
    /// Position of the tiled f_U fetch.
    pub pos: PlanePoint,
    /// Plane coordinates of the f_H fetch (clamp).
    pub uv_h: Vec2,
    /// Plane coordinates of the f_D fetch (clamp).
    pub uv_d: Vec2,
    /// Plane coordinates of a raw wrapped f_U fetch (any value, far outside [0, 1) included).
    pub uv_wrap: Vec2,
}

/// What both sides compute, stage by stage, for one model.
pub trait Backend {
    /// "cpu" or "gpu".
    fn name(&self) -> &'static str;
    /// `half_diff`: h (x, y, z) then d (x, y, z) per pair.
    fn half_diff(&self, pairs: &[(Direction, Direction)]) -> Vec<f32>;
    /// `hemisphere_to_plane(v)` (2 values), then `disk_to_square(q)` (2 values) per input.
    fn concentric(&self, inputs: &[(Vec3, Vec2)]) -> Vec<f32>;
    /// `PlanePoint::offset(delta)` per (point, delta).
    fn plane_point(&self, inputs: &[(PlanePoint, Vec2)]) -> Vec<PlanePoint>;
    /// `triangle_grid(pos)` and hashes under `seed` per (pos, seed): the 22 values of
    /// [`Stage::TriangleGrid`] (integers as their bits).
    fn triangle_grid(&self, inputs: &[(PlanePoint, u32)]) -> Vec<f32>;
    /// The model's fetches per probe: f_U tiled, f_H, f_D, f_U wrapped (channels of each).
    fn plane_fetch(&self, probes: &[FetchProbe]) -> Vec<f32>;
    /// `Mlp::eval_one` on `inputs` (n_in values per query): n_out values per query.
    fn mlp(&self, inputs: &[f32]) -> Vec<f32>;
    /// The full query.
    fn eval(&self, queries: &[Query]) -> Vec<Vec3>;
}

/// The CPU reference (btf-core's scalar paths).
pub struct Cpu<'a>(pub &'a NeuralModel);

impl Backend for Cpu<'_> {
    fn name(&self) -> &'static str {
        "cpu"
    }
    fn half_diff(&self, pairs: &[(Direction, Direction)]) -> Vec<f32> {
        pairs
            .iter()
            .flat_map(|&(v, l)| {
                let hd = half_diff(v, l);
                [hd.half.to_array(), hd.diff.to_array()].concat()
            })
            .collect()
    }
    fn concentric(&self, inputs: &[(Vec3, Vec2)]) -> Vec<f32> {
        inputs
            .iter()
            .flat_map(|&(v, q)| {
                let (uv, s) = (hemisphere_to_plane(v), disk_to_square(q));
                [uv.x, uv.y, s.x, s.y]
            })
            .collect()
    }
    fn plane_point(&self, inputs: &[(PlanePoint, Vec2)]) -> Vec<PlanePoint> {
        inputs.iter().map(|&(p, d)| p.offset(d)).collect()
    }
    fn triangle_grid(&self, inputs: &[(PlanePoint, u32)]) -> Vec<f32> {
        let mut out = Vec::with_capacity(inputs.len() * TRIANGLE_GRID_VALUES);
        for &(pos, seed) in inputs {
            let g = triangle_grid(pos);
            let bits = |i: i32| f32::from_bits(i as u32);
            out.extend(g.vertex.iter().flat_map(|v| [bits(v.x), bits(v.y)]));
            out.extend(g.w);
            out.extend(g.rel.iter().flat_map(|r| r.to_array()));
            out.extend(g.vertex.iter().map(|&v| f32::from_bits(hash_vertex(v, seed))));
            out.extend(vertex_random(g.vertex[0], seed).to_array());
        }
        out
    }
    fn plane_fetch(&self, probes: &[FetchProbe]) -> Vec<f32> {
        let m = self.0;
        let cu = m.plane_u().channels();
        let cd = m.plane_h().map_or(0, |p| p.channels());
        let mut out = Vec::new();
        let mut f = vec![0.0f32; 2 * cu + 2 * cd];
        for p in probes {
            TiledPlane(m.plane_u()).fetch(p.pos, 0.0, &mut f[..cu]);
            if let (Some(ph), Some(pd)) = (&m.plane_h(), &m.plane_d()) {
                ph.fetch(&ph.taps(p.uv_h, Addressing::Clamp), &mut f[cu..cu + cd]);
                pd.fetch(&pd.taps(p.uv_d, Addressing::Clamp), &mut f[cu + cd..cu + 2 * cd]);
            }
            m.plane_u().fetch(&m.plane_u().taps(p.uv_wrap, Addressing::Wrap), &mut f[cu + 2 * cd..]);
            out.extend_from_slice(&f);
        }
        out
    }
    fn mlp(&self, inputs: &[f32]) -> Vec<f32> {
        inputs.chunks(self.0.mlp().n_in()).flat_map(|x| self.0.mlp().eval_one(x)).collect()
    }
    fn eval(&self, queries: &[Query]) -> Vec<Vec3> {
        queries.iter().map(|q| self.0.eval_one(q)).collect()
    }
}

/// The GPU: the evaluator and the stage debug entries of btf-gpu.
pub struct Gpu {
    runner: StageRunner,
}

impl Gpu {
    /// Uploads `model`. Panics with the GPU's error (this is a test helper).
    pub fn new(gpu: &btf_gpu::Gpu, model: &NeuralModel) -> Self {
        Self { runner: StageRunner::new(gpu, model).unwrap_or_else(|e| panic!("uploading the model: {e}")) }
    }

    /// The evaluator (for timing).
    pub fn evaluator(&self) -> &btf_gpu::Evaluator {
        self.runner.evaluator()
    }

    fn run(&self, stage: Stage, queries: &[GpuQuery], debug_in: &[f32]) -> Vec<f32> {
        self.runner.run(stage, queries, debug_in).unwrap_or_else(|e| panic!("{stage:?}: {e}"))
    }
}

fn vec4(v: Vec3, w: f32) -> [f32; 4] {
    [v.x, v.y, v.z, w]
}

impl Backend for Gpu {
    fn name(&self) -> &'static str {
        "gpu"
    }
    fn half_diff(&self, pairs: &[(Direction, Direction)]) -> Vec<f32> {
        let q: Vec<GpuQuery> = pairs
            .iter()
            .map(|&(v, l)| GpuQuery { view: vec4(v.vec(), 0.0), light: vec4(l.vec(), 0.0), ..Default::default() })
            .collect();
        let raw = self.run(Stage::HalfDiff, &q, &[]);
        raw.chunks(8).flat_map(|c| [c[0], c[1], c[2], c[4], c[5], c[6]]).collect()
    }
    fn concentric(&self, inputs: &[(Vec3, Vec2)]) -> Vec<f32> {
        let q: Vec<GpuQuery> = inputs
            .iter()
            .map(|&(v, d)| GpuQuery { view: vec4(v, 0.0), light: [d.x, d.y, 0.0, 0.0], ..Default::default() })
            .collect();
        self.run(Stage::Concentric, &q, &[])
    }
    fn plane_point(&self, inputs: &[(PlanePoint, Vec2)]) -> Vec<PlanePoint> {
        let q: Vec<GpuQuery> = inputs
            .iter()
            .map(|&(p, d)| GpuQuery { pos: p.into(), view: [d.x, d.y, 0.0, 0.0], ..Default::default() })
            .collect();
        let raw = self.run(Stage::PlanePoint, &q, &[]);
        raw.chunks(4)
            .map(|c| PlanePoint {
                cell: IVec2::new(c[0].to_bits() as i32, c[1].to_bits() as i32),
                frac: Vec2::new(c[2], c[3]),
            })
            .collect()
    }
    fn triangle_grid(&self, inputs: &[(PlanePoint, u32)]) -> Vec<f32> {
        let q: Vec<GpuQuery> = inputs
            .iter()
            .map(|&(p, seed)| GpuQuery {
                pos: p.into(),
                light: [0.0, 0.0, 0.0, f32::from_bits(seed)],
                ..Default::default()
            })
            .collect();
        self.run(Stage::TriangleGrid, &q, &[])
    }
    fn plane_fetch(&self, probes: &[FetchProbe]) -> Vec<f32> {
        let q: Vec<GpuQuery> = probes
            .iter()
            .map(|p| GpuQuery {
                pos: GpuPlanePoint::from(p.pos),
                view: [p.uv_h.x, p.uv_h.y, p.uv_d.x, p.uv_d.y],
                light: [p.uv_wrap.x, p.uv_wrap.y, 0.0, 0.0],
            })
            .collect();
        self.run(Stage::PlaneFetch, &q, &[])
    }
    fn mlp(&self, inputs: &[f32]) -> Vec<f32> {
        let n_in = self.runner.n_in();
        let q = vec![GpuQuery::default(); inputs.len() / n_in];
        self.run(Stage::Mlp, &q, inputs)
    }
    fn eval(&self, queries: &[Query]) -> Vec<Vec3> {
        self.evaluator().eval(queries).unwrap_or_else(|e| panic!("eval: {e}"))
    }
}

/// Agreement of a GPU value `g` with the CPU's `c`: |g - c| <= abs + rel |c|.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Absolute part, in the stage's unit.
    pub abs: f32,
    /// Relative part (of |cpu|).
    pub rel: f32,
}

impl Tolerance {
    /// True when `gpu` agrees with `cpu`.
    pub fn accepts(self, cpu: f32, gpu: f32) -> bool {
        (gpu - cpu).abs() <= self.abs + self.rel * cpu.abs()
    }
}

/// |cpu| below which a relative error is not reported (it would be dominated by the absolute
/// part of every tolerance).
const REL_FLOOR: f32 = 1e-3;

/// The outcome of one stage's comparison.
#[must_use = "a comparison does nothing until checked with `assert_within`"]
#[derive(Clone, Debug)]
pub struct Comparison {
    /// The stage's name (also the output folder's).
    pub stage: String,
    /// Values per input.
    pub stride: usize,
    /// Largest |gpu - cpu|.
    pub max_abs: f32,
    /// Largest |gpu - cpu| / |cpu| over values with |cpu| >= 1e-3.
    pub max_rel: f32,
    /// Input index of the largest |gpu - cpu|.
    pub worst: usize,
    cpu: Vec<f32>,
    gpu: Vec<f32>,
    /// Per-value absolute allowance on top of the tolerance (empty: none).
    extra: Vec<f32>,
}

/// Compares flat values (`stride` per input).
pub fn compare(stage: &str, stride: usize, cpu: &[f32], gpu: &[f32]) -> Comparison {
    assert_eq!(cpu.len(), gpu.len(), "{stage}: cpu gave {} values, gpu {}", cpu.len(), gpu.len());
    let (mut max_abs, mut max_rel, mut worst) = (0.0f32, 0.0f32, 0);
    for (i, (c, g)) in cpu.iter().zip(gpu).enumerate() {
        let d = if c.is_nan() || g.is_nan() { f32::INFINITY } else { (g - c).abs() };
        if d > max_abs {
            max_abs = d;
            worst = i / stride;
        }
        if c.abs() >= REL_FLOOR {
            max_rel = max_rel.max(d / c.abs());
        }
    }
    Comparison {
        stage: stage.to_string(),
        stride,
        max_abs,
        max_rel,
        worst,
        cpu: cpu.to_vec(),
        gpu: gpu.to_vec(),
        extra: Vec::new(),
    }
}

/// Compares RGB values.
pub fn compare_rgb(stage: &str, cpu: &[Vec3], gpu: &[Vec3]) -> Comparison {
    let flat = |v: &[Vec3]| v.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>();
    compare(stage, 3, &flat(cpu), &flat(gpu))
}

impl Comparison {
    /// Adds a per-value absolute allowance (one per value, same unit), e.g. an upstream stage's
    /// tolerance propagated through the model; reported as the largest allowance.
    pub fn with_allowance(mut self, extra: Vec<f32>) -> Self {
        assert_eq!(extra.len(), self.cpu.len(), "{}: one allowance per value", self.stage);
        self.extra = extra;
        self
    }

    fn bound(&self, tol: Tolerance, i: usize) -> f32 {
        tol.abs + tol.rel * self.cpu[i].abs() + self.extra.get(i).copied().unwrap_or(0.0)
    }

    fn accepts(&self, tol: Tolerance, i: usize) -> bool {
        (self.gpu[i] - self.cpu[i]).abs() <= self.bound(tol, i)
    }

    fn failures(&self, tol: Tolerance) -> Vec<usize> {
        let mut bad: Vec<usize> =
            (0..self.cpu.len()).filter(|&i| !self.accepts(tol, i)).map(|i| i / self.stride).collect();
        bad.dedup();
        bad
    }

    fn summary(&self, tol: Tolerance) -> String {
        let extra = match self.extra.iter().copied().reduce(f32::max) {
            Some(m) => format!(" + per-value allowance up to {m:.1e}"),
            None => String::new(),
        };
        format!(
            "{}: {} inputs x {} values, max |gpu - cpu| = {:.3e} (input {}), max relative = {:.3e}; tolerance abs {:.1e} + rel {:.1e}{extra}",
            self.stage,
            self.cpu.len() / self.stride.max(1),
            self.stride,
            self.max_abs,
            self.worst,
            self.max_rel,
            tol.abs,
            tol.rel
        )
    }

    /// Prints the errors; on failure writes `cpu,gpu,diff` per value to
    /// `target/test-output/parity/STAGE/values.csv` (with `labels[i]` describing input i, when
    /// given) and panics naming the file.
    pub fn assert_within(self, tol: Tolerance, labels: &[String]) {
        println!("{}", self.summary(tol));
        let bad = self.failures(tol);
        if bad.is_empty() {
            return;
        }
        let dir = crate::output_dir(&format!("parity/{}", self.stage));
        let path = dir.join("values.csv");
        let mut csv = String::from("input,value,cpu,gpu,diff,bound,within,label\n");
        for (i, (c, g)) in self.cpu.iter().zip(&self.gpu).enumerate() {
            let input = i / self.stride;
            let label = labels.get(input).map_or("", |s| s.as_str());
            let (bound, ok) = (self.bound(tol, i), self.accepts(tol, i));
            let _ = writeln!(csv, "{input},{},{c:e},{g:e},{:e},{bound:e},{ok},\"{label}\"", i % self.stride, g - c);
        }
        std::fs::write(&path, csv).expect("writing the parity CSV");
        panic!(
            "{}\n{} of {} inputs outside the tolerance (first: {:?}); values in {}",
            self.summary(tol),
            bad.len(),
            self.cpu.len() / self.stride,
            &bad[..bad.len().min(8)],
            path.display()
        );
    }

    /// [`Comparison::assert_within`] for RGB values laid out as a `width` x `height` image:
    /// on failure writes cpu, gpu (PNG and EXR) and diff.png (|gpu - cpu| / tolerance, so 1 =
    /// white = at the tolerance) under `target/test-output/parity/STAGE/`.
    pub fn assert_within_image(self, tol: Tolerance, width: u32, height: u32) {
        assert_eq!(self.stride, 3, "images need RGB values");
        assert_eq!(self.cpu.len(), (width * height * 3) as usize, "{}: image size", self.stage);
        println!("{}", self.summary(tol));
        let bad = self.failures(tol);
        if bad.is_empty() {
            return;
        }
        let dir = crate::output_dir(&format!("parity/{}", self.stage));
        let image = |f: &dyn Fn(usize) -> f32| {
            let px = (0..(width * height) as usize).map(|p| Vec3::new(f(3 * p), f(3 * p + 1), f(3 * p + 2))).collect();
            Image::from_pixels(width, height, px).expect("invariant: sizes checked above")
        };
        let save = |img: &Image, name: &str| {
            for ext in ["png", "exr"] {
                img.save(&dir.join(format!("{name}.{ext}")), Tonemap::default()).expect("writing a parity image");
            }
        };
        save(&image(&|i| self.cpu[i]), "cpu");
        save(&image(&|i| self.gpu[i]), "gpu");
        save(&image(&|i| (self.gpu[i] - self.cpu[i]).abs() / self.bound(tol, i)), "diff");
        panic!(
            "{}\n{} of {} pixels outside the tolerance (first: {:?}); images in {}",
            self.summary(tol),
            bad.len(),
            width * height,
            &bad[..bad.len().min(8)],
            dir.display()
        );
    }
}
