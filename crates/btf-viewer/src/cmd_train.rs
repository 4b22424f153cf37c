//! `btf train`: a training job (`btf_core::model::job`) from the command line, with a progress
//! bar, checkpoints and `--resume`.

use std::path::PathBuf;

use anyhow::Result;
use btf_core::model::Repr;
use btf_core::model::job::{JobEvent, ModelChoice, NeuralOverrides, TrainJob, TrainOverrides, checkpoint_path};
use btf_core::model::mlp::Output;
use btf_core::model::train::Loss;
use btf_core::source::DataSpec;
use clap::Args;

use crate::args::{Widths, parse_duration, parse_widths};
use crate::progress;

/// Arguments of `btf train`.
#[derive(Args)]
#[command(after_help = format!(
    "DATA is {}.\n\nWith --resume, the network and training flags must agree with the checkpoint's (left out, they \
     take its values); --steps may grow and --time may change.",
    btf_core::source::DATA_HELP
))]
pub(crate) struct TrainArgs {
    /// Training data (see below).
    input: String,
    /// Output model file (.safetensors). The checkpoint is written beside it as MODEL.ckpt.
    #[arg(short, long)]
    output: PathBuf,
    /// Representation (default triple-plane).
    #[arg(long, value_enum)]
    repr: Option<Repr>,
    /// PCA components per colour channel (pca only; 5 = the paper's PCA-15), 1..=64.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=64))]
    components: u64,
    /// PCA only: fit every (view, light) pair, the test pairs included. The model is an upper
    /// bound of what PCA-K can hold, not a prediction; `btf eval` labels it so.
    #[arg(long)]
    fit_all: bool,
    /// Optimiser steps [default: 2000].
    #[arg(long)]
    steps: Option<u64>,
    /// Wall-clock budget, e.g. 90s, 5m, 1h (stops early when it runs out; at most a year). The
    /// blur and learning-rate schedules follow the budget's fraction spent when it is ahead of
    /// the steps', so the model is annealed when the clock ends it: give --steps beyond what
    /// the budget reaches (e.g. --steps 1000000) to train for the whole budget.
    #[arg(long, value_parser = parse_duration)]
    time: Option<f64>,
    /// Samples per step [default: 32768].
    #[arg(long)]
    batch: Option<usize>,
    /// Weight of a roughness prior on the direction planes (the mean squared difference of
    /// neighbouring texels of f_H and f_D, added to the loss), so that what lies between the
    /// dome's measured directions follows its neighbours [default: 0.3, chosen on validation
    /// pairs; 0 = none, the paper's].
    #[arg(long)]
    dir_smoothness: Option<f32>,
    /// Training loss [default: l1].
    #[arg(long, value_enum)]
    loss: Option<Loss>,
    /// Lights each batch draws per (texel, view): 1 = every sample independent; 0 = the
    /// data's choice (procedural data: 4, sharing the generator's view ray between them, 1.4x
    /// the samples per second at 400^2, the same validation PSNR in the same time as measured;
    /// files: 1) [default: 1].
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=1024))]
    lights_per_view: Option<u64>,
    /// Chunks each step is cut into: each draws its samples from its own seeded stream into its
    /// own gradient buffers, summed in chunk order, so the same seed and chunk count train the
    /// same model on any machine, whatever its threads. 0 = automatic: up to 4 per thread where
    /// their buffers are cheap (small planes), so that a slower core takes fewer; 1 per thread
    /// at UBO2014's 400^2 (the count used is printed and recorded in the model; a resume keeps
    /// the checkpoint's) [default: 0].
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=1024))]
    chunks: Option<u64>,
    /// Channels of the positional plane [default: 8].
    #[arg(long)]
    u_channels: Option<usize>,
    /// Channels of each direction plane [default: 8].
    #[arg(long)]
    dir_channels: Option<usize>,
    /// Side of the direction planes, texels [default: 32].
    #[arg(long)]
    dir_resolution: Option<u32>,
    /// Hidden layer widths, comma-separated [default: 32,32,32, the paper's network]. What a
    /// wider or narrower network buys in test PSNR and costs per query is charted by `btf chart`
    /// (its one-change variants tp-h16 and tp-h64; figures in docs/BENCHMARKS.md).
    #[arg(long, value_parser = parse_widths)]
    hidden: Option<Widths>,
    /// Parallax offset (beyond the paper; off = the paper's model): the first positional
    /// channel becomes a learned height and f_U is fetched again where that height moves the
    /// view ray, for relief whose texture slides with the view. A second positional fetch per
    /// query.
    #[arg(long)]
    parallax: bool,
    /// What the MLP's output layer applies [default: softplus]. softplus, ln(1 + e^x), keeps
    /// every colour channel alive at every stage of training; relu is the paper's, exactly 0
    /// wherever its sum is negative (black and coloured specks in a briefly trained model's
    /// renders); linear is for tests.
    #[arg(long, value_enum)]
    output_activation: Option<Output>,
    /// Without the pole blend (the paper's model). By default a Triple Plane blends f_D's
    /// features toward their mean over the ring |d.xy| as theta_h -> 0 (within one f_H
    /// texel), where the half vector's azimuth is undefined, so the model is continuous there;
    /// without it a highlight's centre shows a star. `btf eval` prints the ring variation.
    #[arg(long)]
    no_pole_blend: bool,
    /// Seed of initialisation, sampling and the held-out split [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Adam learning rate of the planes at the start [default: 0.01].
    #[arg(long)]
    lr_planes: Option<f32>,
    /// Adam learning rate of the MLP at the start [default: 0.002].
    #[arg(long)]
    lr_mlp: Option<f32>,
    /// Initial blur of the planes, texels, 0..=64 (0 = no coarse-to-fine) [default: 2].
    #[arg(long)]
    blur: Option<f32>,
    /// Write a checkpoint every this many steps (0 = only at the end).
    #[arg(long, default_value_t = 250)]
    checkpoint_every: u64,
    /// Continue from OUTPUT.ckpt.
    #[arg(long)]
    resume: bool,
    /// Also write the model as it is after these training times, comma-separated (e.g.
    /// 1m,2m,5m,10m), as OUTPUT-STEM.at-SECONDSs.safetensors: accuracy against training time.
    #[arg(long, value_delimiter = ',', value_parser = parse_duration)]
    snapshots: Vec<f64>,
}

pub(crate) fn run(a: TrainArgs) -> Result<()> {
    let data = DataSpec::parse(&a.input)?;
    if a.fit_all && a.repr != Some(Repr::Pca) {
        anyhow::bail!(
            "--fit-all is for --repr pca (the upper bound of PCA-K); the other representations never see the test pairs"
        );
    }
    let model = match a.repr {
        Some(Repr::Pca) => ModelChoice::Pca { components: a.components as usize, fit_all: a.fit_all },
        Some(Repr::Sh) => ModelChoice::Sh,
        repr => ModelChoice::Neural(NeuralOverrides {
            repr,
            u_channels: a.u_channels,
            dir_channels: a.dir_channels,
            dir_resolution: a.dir_resolution,
            hidden: a.hidden.clone().map(|w| w.0),
            parallax: a.parallax.then_some(true),
            output: a.output_activation,
            pole_blend: a.no_pole_blend.then_some(false),
        }),
    };
    let job = TrainJob {
        data,
        output: a.output.clone(),
        model,
        train: TrainOverrides {
            steps: a.steps,
            time_budget_s: a.time,
            batch: a.batch,
            seed: a.seed,
            lr_planes: a.lr_planes,
            lr_mlp: a.lr_mlp,
            blur_start: a.blur,
            loss: a.loss,
            dir_smoothness: a.dir_smoothness,
            lights_per_view: a.lights_per_view.map(|v| v as usize),
            chunks: a.chunks.map(|v| v as usize),
        },
        checkpoint_every: a.checkpoint_every,
        resume: a.resume,
        snapshots_s: a.snapshots.clone(),
    };
    let pb = progress::bar(0, "train");
    let input = a.input.clone();
    let outcome = btf_core::model::job::run(&job, &mut |e| match e {
        JobEvent::Started { repr, source, validation_pairs, test_pairs, from_step, total_steps, threads, chunks } => {
            if from_step > 0 {
                pb.suspend(|| {
                    eprintln!("resuming from {} at step {from_step}", checkpoint_path(&job.output).display())
                });
            }
            pb.suspend(|| {
                eprintln!(
                    "[cpu] training {repr} on {input} ({}x{}, {} x {} directions; {validation_pairs} validation and {test_pairs} test pairs held out), {threads} thread{} ({chunks} chunk{} a step), kernel {:?}",
                    source.width(),
                    source.height(),
                    source.views().len(),
                    source.lights().len(),
                    if threads == 1 { "" } else { "s" },
                    if chunks == 1 { "" } else { "s" },
                    btf_core::model::mlp::Kernel::detect()
                )
            });
            pb.set_length(total_steps);
            pb.set_position(from_step);
        }
        JobEvent::Step(s) => {
            pb.set_position(s.step);
            pb.set_message(format!(
                "L1 {:.4} validation {} {:.2}M/s",
                s.loss,
                s.val_psnr.map_or("-".to_string(), |p| format!("{p:.2} dB")),
                s.samples_per_s / 1e6
            ));
        }
    });
    pb.finish_and_clear();
    let outcome = outcome?;
    match &outcome.status {
        Some(status) => eprintln!(
            "trained {} steps in {:.1} s ({:.2} M samples/s): final L1 {}, validation L1 {}, PSNR {} (report test figures with btf eval)",
            status.step,
            status.elapsed_s,
            status.samples_per_s / 1e6,
            if status.loss.is_finite() { format!("{:.4}", status.loss) } else { "-".into() },
            status.val_l1.map_or("-".into(), |v| format!("{v:.4}")),
            status.val_psnr.map_or("-".into(), |v| format!("{v:.2} dB")),
        ),
        None => eprintln!("fitted in {:.1} s", outcome.elapsed_s),
    }
    println!("{}", a.output.display());
    Ok(())
}
