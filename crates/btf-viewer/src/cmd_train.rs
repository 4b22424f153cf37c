//! `btf train`: fit a representation to measured data, with checkpoints and resume.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use btf_core::SampleSource;
use btf_core::model::Repr;
use btf_core::model::file::{ModelInfo, load_checkpoint, save_checkpoint, save_model};
use btf_core::model::neural::{NeuralConfig, NeuralModel};
use btf_core::model::train::{TrainConfig, Trainer};
use clap::Args;

use crate::progress;

/// Arguments of `btf train`.
#[derive(Args)]
pub(crate) struct TrainArgs {
    /// Training data: a samples file, or procedural:MATERIAL[:SIZE[:DIRS[:SEED]]].
    input: String,
    /// Output model file (.safetensors). The checkpoint is written beside it as MODEL.ckpt.
    #[arg(short, long)]
    output: PathBuf,
    /// Representation: triple-plane (the seed's), neumip (positional plane + raw directions) or
    /// pca (per-texel ABRDF PCA, --components per channel).
    #[arg(long, default_value = "triple-plane", value_parser = ["triple-plane", "neumip", "pca"])]
    repr: String,
    /// PCA components per colour channel (pca only; 5 = the seed's PCA-15).
    #[arg(long, default_value_t = 5)]
    components: usize,
    /// Optimiser steps.
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    /// Wall-clock budget, e.g. 90s, 5m, 1h (stops early when it runs out).
    #[arg(long, value_parser = parse_duration)]
    time: Option<f64>,
    /// Samples per step.
    #[arg(long, default_value_t = 1 << 15)]
    batch: usize,
    /// Training loss: l1 (the seed's, robust to outliers) or l2 (mean squared error, what PSNR
    /// measures).
    #[arg(long, default_value = "l1", value_parser = ["l1", "l2"])]
    loss: String,
    /// Channels of the positional plane.
    #[arg(long, default_value_t = 8)]
    u_channels: usize,
    /// Channels of each direction plane.
    #[arg(long, default_value_t = 8)]
    dir_channels: usize,
    /// Side of the direction planes, texels.
    #[arg(long, default_value_t = 32)]
    dir_resolution: u32,
    /// Hidden layer widths, comma-separated. The default is the seed's network; for accuracy,
    /// `--hidden 128,128,128 --u-channels 16 --steps 6000 --parallax` (3-5x the CPU cost per
    /// query) beat PCA-15 by 3.1-9.6 dB of held-out PSNR at 60 % of its storage on every
    /// built-in material (without --parallax: -0.4 to +8.2 dB); see docs/BENCHMARKS.md.
    #[arg(long, default_value = "32,32,32")]
    hidden: String,
    /// Parallax offset (beyond the seed; off = the seed's model): the first positional channel
    /// becomes a learned height and f_U is fetched again where that height moves the view ray,
    /// for relief whose texture slides with the view (carpet pile: +3.5-3.8 dB of held-out PSNR
    /// on the wide network; see docs/BENCHMARKS.md). A second positional fetch per query.
    #[arg(long)]
    parallax: bool,
    /// Seed of initialisation, sampling and the held-out split.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Adam learning rate of the planes at the start (default: the library's).
    #[arg(long)]
    lr_planes: Option<f32>,
    /// Adam learning rate of the MLP at the start.
    #[arg(long)]
    lr_mlp: Option<f32>,
    /// Initial blur of the planes, texels (0 = no coarse-to-fine).
    #[arg(long)]
    blur: Option<f32>,
    /// Write a checkpoint every this many steps (0 = only at the end).
    #[arg(long, default_value_t = 250)]
    checkpoint_every: u64,
    /// Continue from OUTPUT.ckpt.
    #[arg(long)]
    resume: bool,
}

/// Parses "90", "90s", "5m", "1h".
pub(crate) fn parse_duration(s: &str) -> Result<f64, String> {
    let (num, mult) = match s.chars().last() {
        Some('s') => (&s[..s.len() - 1], 1.0),
        Some('m') => (&s[..s.len() - 1], 60.0),
        Some('h') => (&s[..s.len() - 1], 3600.0),
        _ => (s, 1.0),
    };
    let v: f64 = num.trim().parse().map_err(|_| format!("'{s}' is not a duration (e.g. 90s, 5m, 1h)"))?;
    if !(v > 0.0 && v.is_finite()) {
        return Err(format!("'{s}': the duration must be positive"));
    }
    Ok(v * mult)
}

/// The checkpoint path of a model path.
pub(crate) fn checkpoint_path(model: &Path) -> PathBuf {
    let mut s = model.as_os_str().to_owned();
    s.push(".ckpt");
    PathBuf::from(s)
}

pub(crate) fn run(a: TrainArgs) -> Result<()> {
    let src = crate::source::open(&a.input)?;
    if a.repr == "pca" {
        return train_pca(&a, src.as_ref());
    }
    let hidden: Vec<usize> = a
        .hidden
        .split(',')
        .map(|s| s.trim().parse::<usize>().with_context(|| format!("--hidden: '{s}' is not a width")))
        .collect::<Result<_>>()?;
    let repr = if a.repr == "neumip" { Repr::NeuMip } else { Repr::TriplePlane };
    let ckpt = checkpoint_path(&a.output);
    let (model, config, state) = if a.resume {
        if !ckpt.exists() {
            bail!("--resume: no checkpoint at {}", ckpt.display());
        }
        let (model, _info, state, mut config) = load_checkpoint(&ckpt)?;
        eprintln!("resuming from {} at step {}", ckpt.display(), state.step);
        config.steps = a.steps.max(config.steps);
        config.time_budget_s = a.time;
        (model, config, Some(state))
    } else {
        let cfg = NeuralConfig {
            repr,
            u_channels: a.u_channels,
            dir_channels: a.dir_channels,
            dir_resolution: a.dir_resolution,
            hidden,
            output_relu: true,
            parallax: a.parallax,
        };
        let model =
            NeuralModel::new(cfg, src.width(), src.height(), btf_core::samples::mean_rgb(src.as_ref()), a.seed)?;
        let d = TrainConfig::default();
        let config = TrainConfig {
            steps: a.steps,
            time_budget_s: a.time,
            batch: a.batch,
            seed: a.seed,
            lr_planes: a.lr_planes.unwrap_or(d.lr_planes),
            lr_mlp: a.lr_mlp.unwrap_or(d.lr_mlp),
            blur_start: a.blur.unwrap_or(d.blur_start),
            loss: if a.loss == "l2" { btf_core::model::train::Loss::L2 } else { btf_core::model::train::Loss::L1 },
            ..d
        };
        (model, config, None)
    };
    let info_source = crate::source::describe(&a.input, src.as_ref());
    let mut trainer = Trainer::new(src.as_ref(), model, config.clone(), state)?;
    trainer.checkpoint = Some((ckpt.clone(), a.checkpoint_every));
    eprintln!(
        "[cpu] training {} on {} ({}x{}, {} x {} directions, {} held-out pairs), {} threads, kernel {:?}",
        trainer.model.config.repr.name(),
        a.input,
        src.width(),
        src.height(),
        src.views().len(),
        src.lights().len(),
        trainer.heldout_pairs().len(),
        config.chunks,
        btf_core::model::mlp::Kernel::detect()
    );
    let pb = progress::bar(config.steps, "train");
    pb.set_position(trainer.step());
    let heldout: Vec<u32> = trainer.heldout_pairs().to_vec();
    let info_for = |status: Option<&btf_core::model::train::TrainStatus>| ModelInfo {
        source: info_source.clone(),
        training: serde_json::json!({ "config": config, "status": status, "heldout_pairs": heldout }),
    };
    let status = trainer.run(
        &mut |s| {
            pb.set_position(s.step);
            pb.set_message(format!(
                "L1 {:.4} val {} {:.2}M/s",
                s.loss,
                s.val_psnr.map_or("-".to_string(), |p| format!("{p:.2} dB")),
                s.samples_per_s / 1e6
            ));
        },
        &mut |t| save_checkpoint(&t.model, &info_for(None), t.optimizer_state(), &t.config, &ckpt),
    );
    pb.finish_and_clear();
    let status = status?;
    save_model(&trainer.model, &info_for(Some(&status)), &a.output)
        .with_context(|| format!("writing {}", a.output.display()))?;
    eprintln!(
        "trained {} steps in {:.1} s ({:.2} M samples/s): final L1 {:.4}, held-out L1 {}, PSNR {}",
        status.step,
        status.elapsed_s,
        status.samples_per_s / 1e6,
        status.loss,
        status.val_l1.map_or("-".into(), |v| format!("{v:.4}")),
        status.val_psnr.map_or("-".into(), |v| format!("{v:.2} dB")),
    );
    println!("{}", a.output.display());
    Ok(())
}

/// Trains the default Triple Plane on `spec` for `steps` steps with a progress bar and writes
/// `output` (used by `btf demo`).
pub(crate) fn train_quiet(spec: &str, output: &Path, steps: u64) -> Result<()> {
    run(TrainArgs {
        input: spec.to_string(),
        output: output.to_path_buf(),
        repr: "triple-plane".into(),
        steps,
        time: None,
        batch: 1 << 14,
        loss: "l1".into(),
        u_channels: 8,
        dir_channels: 8,
        dir_resolution: 32,
        hidden: "32,32,32".into(),
        components: 5,
        seed: 1,
        lr_planes: None,
        lr_mlp: None,
        blur: None,
        checkpoint_every: 0,
        resume: false,
        parallax: false,
    })
}

fn train_pca(a: &TrainArgs, src: &dyn SampleSource) -> Result<()> {
    let t0 = std::time::Instant::now();
    let config = TrainConfig { seed: a.seed, ..TrainConfig::default() };
    let n_pairs = src.views().len() * src.lights().len();
    let (_, heldout) = btf_core::model::train::heldout_split(n_pairs, config.holdout_fraction, config.seed);
    eprintln!(
        "[cpu] fitting PCA-{} ({} per channel) on {} ({} held-out pairs)",
        3 * a.components,
        a.components,
        a.input,
        heldout.len()
    );
    let pca = btf_core::model::pca::PcaModel::fit_excluding(src, a.components, a.seed, &heldout)?;
    let info = ModelInfo {
        source: crate::source::describe(&a.input, src),
        training: serde_json::json!({
            "repr": "pca", "k": a.components, "seed": a.seed, "heldout_pairs": heldout,
            "status": { "elapsed_s": t0.elapsed().as_secs_f64() },
        }),
    };
    btf_core::model::file::save_pca(&pca, &info, &a.output)
        .with_context(|| format!("writing {}", a.output.display()))?;
    eprintln!("fitted in {:.1} s", t0.elapsed().as_secs_f64());
    println!("{}", a.output.display());
    Ok(())
}
