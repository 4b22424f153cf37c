//! `btf eval`: accuracy of a model against measured data on held-out (view, light) pairs, with
//! the speed it was measured at. The measurement is `btf_core::evaluate::evaluate_model`
//! (shared with `btf chart` and the demo's report).

use std::path::PathBuf;

use anyhow::Result;
use btf_core::evaluate::{EvalOptions, evaluate_model, evaluate_off_dome};
use btf_core::image::Tonemap;
use btf_core::model::file::load_any;
use btf_core::model::mlp::MlpArith;
use btf_core::model::plane::PlanePrecision;
use btf_core::source::DataSpec;
use btf_core::split::PairSet;
use clap::Args;

/// Arguments of `btf eval`.
#[derive(Args)]
#[command(after_help = "\
The pairs are the ones the model file records: the test set by default (never trained on, never \
chosen on), the validation set with --set validation (what choices are made on). Text output ends \
with the worst pairs and their share of the squared error: one bright pair can hold most of a data \
set's error. --json prints `btf_core::evaluate::Accuracy`.")]
pub(crate) struct EvalArgs {
    /// Model file.
    model: PathBuf,
    /// The measured data it represents (samples file, .btf, .zip or procedural:...).
    data: String,
    /// Which recorded pairs to judge the model on.
    #[arg(long, value_enum, default_value_t = PairSet::Test)]
    set: PairSet,
    /// Also judge the model at this many random (view, light) pairs off the dome, against the
    /// generator itself (procedural data only: its ground truth is continuous); 0 = not.
    #[arg(long, default_value_t = 0)]
    off_dome: usize,
    /// The generator the off-dome pairs are judged against, `procedural:MATERIAL:SIZE:DOME:SEED`
    /// (default: DATA itself when it is procedural; give it when DATA is a file written from
    /// it by `btf generate`).
    #[arg(long)]
    truth: Option<String>,
    /// Pairs rendered as full slices for DSSIM and FLIP.
    #[arg(long, default_value_t = 6)]
    slices: usize,
    /// Most held-out samples used for L1 and PSNR (deterministic subsample), at least 1.
    #[arg(long, default_value_t = 1 << 20, value_parser = clap::value_parser!(u64).range(1..))]
    max_samples: u64,
    /// Linear exposure of the tonemap FLIP sees (LDR-FLIP compares sRGB images), > 0.
    #[arg(long, default_value_t = 1.0)]
    exposure: f32,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// The MLP's arithmetic: f32 (the model as trained), int8 (weights per output neuron and
    /// each layer's input with static scales in 8 bits, sums in i32; the VNNI kernel where the
    /// CPU has it, the same bits as the scalar reference) or f16 (weights, inputs, products and
    /// sums in binary16, as the GPU's SHADER_F16 path; emulated, slower than f32 here). The
    /// accuracy the path costs; neural models only.
    #[arg(long, value_enum, default_value_t = MlpArith::F32)]
    mlp: MlpArith,
    /// The feature planes' precision: f32 (as trained) or f16 (every plane value rounded to
    /// binary16, as the GPU's f16 planes; the CPU's block encoders then read 16 bytes per
    /// 8-channel texel). Combines with --mlp. Neural models only.
    #[arg(long, value_enum, default_value_t = PlanePrecision::F32)]
    planes: PlanePrecision,
}

pub(crate) fn run(a: EvalArgs) -> Result<()> {
    let (model, info) = load_any(&a.model)?;
    let neural = match &model {
        btf_core::model::file::AnyModel::Neural(m) => Some(m),
        _ => None,
    };
    for (flag, value, default) in [("--mlp", a.mlp.name(), "f32"), ("--planes", a.planes.name(), "f32")] {
        if value != default && neural.is_none() {
            anyhow::bail!(
                "{flag} {value} needs a neural model; {} is a {}",
                a.model.display(),
                model.as_model().repr().name()
            );
        }
    }
    let half_planes = match (neural, a.planes) {
        (Some(m), PlanePrecision::F16) => {
            eprintln!("the feature planes in f16 (every value rounded to binary16)");
            Some(m.with_f16_planes()?)
        }
        _ => None,
    };
    let neural = half_planes.as_ref().or(neural);
    let int8 = match (neural, a.mlp) {
        (Some(m), MlpArith::Int8) => Some(btf_core::model::neural::Int8Neural::new(m)),
        _ => None,
    };
    let half = match (neural, a.mlp) {
        (Some(m), MlpArith::F16) => Some(btf_core::model::neural::HalfNeural::new(m)?),
        _ => None,
    };
    let judged: &dyn btf_core::model::BtfModel = match (&int8, &half) {
        (Some(q), _) => {
            eprintln!(
                "the MLP in int8 (8-bit weights per output neuron and inputs per query, i32 sums; {:?} kernel)",
                q.kernel()
            );
            q
        }
        (_, Some(h)) => {
            eprintln!("the MLP in f16 (binary16 weights, inputs, products and sums; emulated on the CPU)");
            h
        }
        _ => half_planes.as_ref().map_or(model.as_model(), |h| h),
    };
    let src = DataSpec::parse(&a.data)?.open()?;
    let opts = EvalOptions {
        slices: a.slices,
        max_samples: a.max_samples as usize,
        tonemap: Tonemap::new(a.exposure)?,
        timing_repeats: 1,
        pole_rings: true,
    };
    let mut r = evaluate_model(judged, &info, src.as_ref(), a.set, &a.model.display().to_string(), &a.data, &opts)?;
    r.file_bytes = std::fs::metadata(&a.model).ok().map(|m| m.len());
    let off = if a.off_dome > 0 {
        let spec = a.truth.as_deref().unwrap_or(&a.data);
        let DataSpec::Procedural { material, size, dome, seed } = DataSpec::parse(spec)? else {
            anyhow::bail!(
                "--off-dome needs a generator as ground truth between directions: procedural DATA, or --truth \
                 procedural:MATERIAL:SIZE:DOME:SEED"
            );
        };
        if (size, size) != (src.width(), src.height()) {
            anyhow::bail!("--truth {spec} is {size} x {size} texels, the data {} x {}", src.width(), src.height());
        }
        let dirs = btf_core::DirectionSet::dome(dome);
        let truth = btf_core::generate::ProceduralBtf::new(material, size, dirs.clone(), dirs, seed)?;
        // The off-dome pairs follow the model's split seed: another seed, other pairs.
        let split_seed = info.training.split.as_ref().map_or(1, |s| s.seed);
        Some(evaluate_off_dome(judged, &truth, a.off_dome, split_seed, &opts)?)
    } else {
        None
    };
    if a.json {
        let out = match &off {
            Some(o) => serde_json::to_string_pretty(&serde_json::json!({ "recorded": r, "off_dome": o }))?,
            None => serde_json::to_string_pretty(&r)?,
        };
        return crate::print_stdout(&format!("{out}\n"));
    }
    match off {
        Some(o) => crate::print_stdout(&format!("{r}{o}")),
        None => crate::print_stdout(&format!("{r}")),
    }
}
