//! A training job: a representation fitted to named data and written to a model file, with
//! checkpoints beside it and `resume`. `btf train`, `btf demo` and the viewer's demo material
//! all run this one function ([`run`]), so every model file records its data and training
//! the same way ([`ModelInfo`]).
//!
//! A job's network and training settings are *overrides* ([`NeuralOverrides`],
//! [`TrainOverrides`]): what the user asked for, on top of the library's defaults for a fresh
//! run, or on top of the checkpoint's settings when resuming. Resuming with a setting that
//! differs from the checkpoint's is an error naming it (it would silently train another model);
//! only the step count and the time budget may change.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::Repr;
use super::file::{
    ModelInfo, PcaRecord, ShRecord, TrainingRecord, load_checkpoint, save_checkpoint, save_model, save_pca, save_sh,
};
use super::mlp::Output;
use super::neural::{NeuralConfig, NeuralModel};
use super::pca::PcaModel;
use super::sh::ShModel;
use super::train::{Loss, TrainConfig, TrainStatus, Trainer};
use crate::error::{Error, Result};
use crate::samples::SampleSource;
use crate::source::{DataSpec, SourceInfo};

/// The network a job asks for: unset fields take the base configuration's values (the
/// representation's defaults, or the checkpoint's when resuming).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NeuralOverrides {
    /// Triple Plane or NeuMIP-like (default: Triple Plane).
    pub repr: Option<Repr>,
    /// Channels of f_U.
    pub u_channels: Option<usize>,
    /// Channels of f_H and f_D.
    pub dir_channels: Option<usize>,
    /// Side of f_H and f_D, texels.
    pub dir_resolution: Option<u32>,
    /// Hidden widths.
    pub hidden: Option<Vec<usize>>,
    /// The parallax offset.
    pub parallax: Option<bool>,
    /// What the MLP's output layer applies.
    pub output: Option<Output>,
    /// The blend toward f_D's ring mean at the pole (`model::neural::pole`).
    pub pole_blend: Option<bool>,
}

impl NeuralOverrides {
    /// The overrides applied to the defaults of a fresh job: the paper's configuration of the
    /// representation ([`NeuralConfig::triple_plane`], [`NeuralConfig::neumip`]) with
    /// [`FRESH_OUTPUT`] on the output layer and, for the Triple Plane, the pole blend
    /// ([`FRESH_POLE_BLEND`]).
    pub fn fresh(&self) -> Result<NeuralConfig> {
        let base = match self.repr.unwrap_or(Repr::TriplePlane) {
            Repr::TriplePlane => NeuralConfig::triple_plane().to_builder().pole_blend(FRESH_POLE_BLEND),
            Repr::NeuMip => NeuralConfig::neumip().to_builder(),
            r @ (Repr::Pca | Repr::Sh) => {
                return Err(Error::InvalidArgument(format!("{} is not a neural representation", r.name())));
            }
        };
        self.apply(&base.output(FRESH_OUTPUT).build()?)
    }

    /// The overrides applied to `base` (validated).
    pub fn apply(&self, base: &NeuralConfig) -> Result<NeuralConfig> {
        let mut b = base.to_builder();
        if let Some(r) = self.repr {
            b.repr = r;
        }
        if let Some(v) = self.u_channels {
            b.u_channels = v;
        }
        if let Some(v) = self.dir_channels {
            b.dir_channels = v;
        }
        if let Some(v) = self.dir_resolution {
            b.dir_resolution = v;
        }
        if let Some(v) = &self.hidden {
            b.hidden = v.clone();
        }
        if let Some(v) = self.parallax {
            b.parallax = v;
        }
        if let Some(v) = self.output {
            b = b.output(v);
        }
        if let Some(v) = self.pole_blend {
            b.pole_blend = v;
        }
        b.build()
    }

    /// The settings that differ from `config`, as "name: asked X, checkpoint Y".
    pub fn conflicts(&self, config: &NeuralConfig) -> Vec<String> {
        let mut out = Vec::new();
        let mut check = |name: &str, asked: Option<String>, has: String| {
            if let Some(a) = asked
                && a != has
            {
                out.push(format!("{name}: asked {a}, the checkpoint has {has}"));
            }
        };
        check("--repr", self.repr.map(|r| r.name().to_string()), config.repr().name().to_string());
        check("--u-channels", self.u_channels.map(|v| v.to_string()), config.u_channels().to_string());
        check("--dir-channels", self.dir_channels.map(|v| v.to_string()), config.dir_channels().to_string());
        check("--dir-resolution", self.dir_resolution.map(|v| v.to_string()), config.dir_resolution().to_string());
        check("--hidden", self.hidden.as_ref().map(|v| format!("{v:?}")), format!("{:?}", config.hidden()));
        check("--parallax", self.parallax.map(|v| v.to_string()), config.parallax().to_string());
        check("pole blend (--no-pole-blend)", self.pole_blend.map(|v| v.to_string()), config.pole_blend().to_string());
        check("--output-activation", self.output.map(|v| format!("{v:?}")), format!("{:?}", config.output()));
        out
    }
}

/// The output activation of a freshly trained neural model unless asked otherwise: softplus,
/// which keeps every colour channel alive at every stage of training (a ReLU output is exactly
/// 0 wherever its sum is negative: 0.001-2.8 % of the test samples of 1,000-step models of the
/// built-in materials, black and coloured specks in renders), at the same test PSNR on average
/// (docs/BENCHMARKS.md, "The output activation"). `--output-activation relu` is the paper's.
pub const FRESH_OUTPUT: Output = Output::Softplus;

/// Whether a freshly trained Triple Plane blends f_D toward its ring mean at the pole
/// (`model::neural::pole`) unless asked otherwise: yes. On the built-in materials (48^2, three
/// seeds) the ring variation 0.25 degrees from the mirror direction falls from 0.155 to 0.007
/// at the same mean test PSNR (34.52 dB) and +0.4 dB off the dome (docs/BENCHMARKS.md, "What a
/// user sees"). `--no-pole-blend` is the paper's.
pub const FRESH_POLE_BLEND: bool = true;

/// The training settings a job asks for: unset fields take the library's defaults (fresh) or
/// the checkpoint's (resume).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainOverrides {
    /// Optimiser steps (may grow on resume).
    pub steps: Option<u64>,
    /// Wall-clock budget, seconds (may change on resume).
    pub time_budget_s: Option<f64>,
    /// Samples per step.
    pub batch: Option<usize>,
    /// Seed of initialisation, sampling and the held-out split.
    pub seed: Option<u64>,
    /// Adam learning rate of the planes.
    pub lr_planes: Option<f32>,
    /// Adam learning rate of the MLP.
    pub lr_mlp: Option<f32>,
    /// Initial blur of the planes, texels.
    pub blur_start: Option<f32>,
    /// The loss.
    pub loss: Option<Loss>,
    /// The direction planes' roughness prior.
    pub dir_smoothness: Option<f32>,
    /// Lights per (texel, view) of the training draws (0 = the source's choice).
    pub lights_per_view: Option<usize>,
    /// Chunks per step ([`TrainConfig::chunks`]; 0 = automatic, and on resume the checkpoint's).
    pub chunks: Option<usize>,
}

impl TrainOverrides {
    /// The overrides applied to `base` (validated).
    pub fn apply(&self, base: &TrainConfig) -> Result<TrainConfig> {
        let mut c = base.clone();
        if let Some(v) = self.steps {
            c.steps = v;
        }
        if self.time_budget_s.is_some() {
            c.time_budget_s = self.time_budget_s;
        }
        if let Some(v) = self.batch {
            c.batch = v;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.lr_planes {
            c.lr_planes = v;
        }
        if let Some(v) = self.lr_mlp {
            c.lr_mlp = v;
        }
        if let Some(v) = self.blur_start {
            c.blur_start = v;
        }
        if let Some(v) = self.loss {
            c.loss = v;
        }
        if let Some(v) = self.dir_smoothness {
            c.dir_smoothness = v;
        }
        if let Some(v) = self.lights_per_view {
            c.lights_per_view = v;
        }
        if let Some(v) = self.chunks.filter(|&v| v > 0) {
            c.chunks = v;
        }
        c.validate()?;
        Ok(c)
    }

    /// The settings (other than steps and time) that differ from `config`.
    pub fn conflicts(&self, config: &TrainConfig) -> Vec<String> {
        let mut out = Vec::new();
        let mut check = |name: &str, asked: Option<String>, has: String| {
            if let Some(a) = asked
                && a != has
            {
                out.push(format!("{name}: asked {a}, the checkpoint has {has}"));
            }
        };
        check("--batch", self.batch.map(|v| v.to_string()), config.batch.to_string());
        check("--seed", self.seed.map(|v| v.to_string()), config.seed.to_string());
        check("--lr-planes", self.lr_planes.map(|v| v.to_string()), config.lr_planes.to_string());
        check("--lr-mlp", self.lr_mlp.map(|v| v.to_string()), config.lr_mlp.to_string());
        check("--blur", self.blur_start.map(|v| v.to_string()), config.blur_start.to_string());
        check("--dir-smoothness", self.dir_smoothness.map(|v| v.to_string()), config.dir_smoothness.to_string());
        check("--loss", self.loss.map(|v| v.name().to_string()), config.loss.name().to_string());
        check("--lights-per-view", self.lights_per_view.map(|v| v.to_string()), config.lights_per_view.to_string());
        // 0 (automatic) resumes with the checkpoint's count.
        check("--chunks", self.chunks.filter(|&v| v > 0).map(|v| v.to_string()), config.chunks.to_string());
        out
    }
}

/// What a job fits.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelChoice {
    /// A Triple Plane or NeuMIP-like network.
    Neural(NeuralOverrides),
    /// PCA-K with this many components per colour channel.
    Pca {
        /// Components per channel (5 = the paper's PCA-15).
        components: usize,
        /// Fit every pair, the test pairs included: the upper bound of what PCA-K can hold,
        /// recorded as such ([`TrainingRecord::fitted_on_all`]), not a prediction.
        fit_all: bool,
    },
    /// Spherical harmonics per texel and view (3 bands, 27 coefficients).
    Sh,
}

/// A training job.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainJob {
    /// The training data.
    pub data: DataSpec,
    /// The model file to write; the checkpoint goes beside it ([`checkpoint_path`]).
    pub output: PathBuf,
    /// What to fit.
    pub model: ModelChoice,
    /// How to train it.
    pub train: TrainOverrides,
    /// Write a checkpoint every this many steps (0 = only at the end).
    pub checkpoint_every: u64,
    /// Continue from the checkpoint beside `output`.
    pub resume: bool,
    /// Write the model as it is after these many seconds of training (ascending) beside
    /// `output` ([`snapshot_path`]), for curves of accuracy against training time.
    pub snapshots_s: Vec<f64>,
}

/// What [`run`] reports as it goes.
pub enum JobEvent<'a> {
    /// Training starts: what, on which data, how many held-out pairs, from which step.
    Started {
        /// The representation's name.
        repr: &'static str,
        /// The data, opened.
        source: &'a dyn SampleSource,
        /// Validation pairs (never trained on; the progress's held-out figures).
        validation_pairs: usize,
        /// Test pairs (never trained or validated on).
        test_pairs: usize,
        /// The step it starts from (0, or the checkpoint's).
        from_step: u64,
        /// Steps planned.
        total_steps: u64,
        /// Threads of the pool the steps run on.
        threads: usize,
        /// Chunks each step is cut into ([`TrainConfig::chunks`], resolved; 1 for PCA and SH).
        chunks: usize,
    },
    /// A step's status (neural models).
    Step(&'a TrainStatus),
}

/// What a finished job did.
#[derive(Clone, Debug, PartialEq)]
pub struct JobOutcome {
    /// The final status (neural models).
    pub status: Option<TrainStatus>,
    /// Seconds in all.
    pub elapsed_s: f64,
}

/// The checkpoint path of a model path: `MODEL.ckpt`.
pub fn checkpoint_path(model: &Path) -> PathBuf {
    let mut s = model.as_os_str().to_owned();
    s.push(".ckpt");
    PathBuf::from(s)
}

/// Where the snapshot after `seconds` of training goes: `NAME.at-{seconds}s.safetensors`
/// beside `model` (`NAME.safetensors`).
pub fn snapshot_path(model: &Path, seconds: f64) -> PathBuf {
    let stem = model.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let at = if seconds.fract() == 0.0 { format!("{}", seconds as u64) } else { format!("{seconds}") };
    model.with_file_name(format!("{stem}.at-{at}s.safetensors"))
}

/// Runs `job`: opens the data, trains (or fits), writes checkpoints and the model file
/// atomically, reporting through `on`.
pub fn run(job: &TrainJob, on: &mut dyn FnMut(JobEvent<'_>)) -> Result<JobOutcome> {
    let t0 = Instant::now();
    // The model, and the checkpoint beside it, must not be the data (nor each other's input).
    let ckpt = checkpoint_path(&job.output);
    let inputs: Vec<&Path> = match &job.data {
        DataSpec::File(p) => vec![p.as_path()],
        DataSpec::Procedural { .. } => vec![],
    };
    crate::fs::check_output(&job.output, &inputs, crate::fs::OutputKind::Safetensors)?;
    if let Some(p) = inputs.iter().find(|p| crate::fs::same_file(&ckpt, p)) {
        return Err(Error::InvalidArgument(format!(
            "the checkpoint {} is the input {}: refusing to overwrite it",
            ckpt.display(),
            p.display()
        )));
    }
    crate::fs::clean_stale_temps(&ckpt);
    let src = job.data.open()?;
    let source = SourceInfo::describe(&job.data, src.as_ref());
    match &job.model {
        ModelChoice::Pca { .. } | ModelChoice::Sh => {
            if job.resume {
                return Err(Error::InvalidArgument(
                    "--resume: PCA-K and SH are fitted in one go; they have no checkpoint".into(),
                ));
            }
            let train = job.train.apply(&TrainConfig::default())?;
            let n_pairs = src.views().len() * src.lights().len();
            let split = train.split(n_pairs)?;
            let repr = if job.model == ModelChoice::Sh { Repr::Sh } else { Repr::Pca };
            on(JobEvent::Started {
                repr: repr.name(),
                source: src.as_ref(),
                validation_pairs: split.validation.len(),
                test_pairs: split.test.len(),
                from_step: 0,
                total_steps: 1,
                threads: rayon::current_num_threads(),
                chunks: 1,
            });
            let mut training = TrainingRecord {
                split: Some(split.record()),
                heldout_pairs: split.test.clone(),
                ..TrainingRecord::default()
            };
            let info = |training| ModelInfo { source: Some(source.clone()), training };
            match &job.model {
                ModelChoice::Pca { components, fit_all } => {
                    let pca = if *fit_all {
                        PcaModel::fit(src.as_ref(), *components, train.seed)?
                    } else {
                        PcaModel::fit_split(src.as_ref(), *components, train.seed, &split)?
                    };
                    let elapsed_s = t0.elapsed().as_secs_f64();
                    training.pca = Some(PcaRecord { k: *components, seed: train.seed, elapsed_s });
                    training.fitted_on_all = *fit_all;
                    save_pca(&pca, &info(training), &job.output)?;
                    Ok(JobOutcome { status: None, elapsed_s })
                }
                _ => {
                    let sh = ShModel::fit_split(src.as_ref(), &split)?;
                    let elapsed_s = t0.elapsed().as_secs_f64();
                    training.sh = Some(ShRecord { ridge: sh.ridge(), elapsed_s });
                    save_sh(&sh, &info(training), &job.output)?;
                    Ok(JobOutcome { status: None, elapsed_s })
                }
            }
        }
        ModelChoice::Neural(net) => {
            let (model, config, state) = if job.resume {
                if !ckpt.is_file() {
                    return Err(Error::InvalidArgument(format!("--resume: no checkpoint at {}", ckpt.display())));
                }
                let (model, _info, state, base) = load_checkpoint(&ckpt)?;
                let mut conflicts = net.conflicts(model.config());
                conflicts.extend(job.train.conflicts(&base));
                if !conflicts.is_empty() {
                    return Err(Error::InvalidArgument(format!(
                        "--resume: {} differs from the checkpoint {} ({}); drop the flag to continue, or train anew \
                         without --resume",
                        if conflicts.len() == 1 { "a setting" } else { "settings" },
                        ckpt.display(),
                        conflicts.join("; ")
                    )));
                }
                let mut config = job.train.apply(&base)?;
                config.steps = config.steps.max(base.steps);
                (model, config, Some(state))
            } else {
                let config = job.train.apply(&TrainConfig::default())?;
                let net = net.fresh()?;
                let model = NeuralModel::new(
                    net,
                    src.width(),
                    src.height(),
                    crate::samples::mean_rgb(src.as_ref()),
                    config.seed,
                )?;
                (model, config, None)
            };
            let mut trainer = Trainer::new(src.as_ref(), model, config, state)?;
            // The configuration as run (its chunk count resolved), as the files record it.
            let config = trainer.config().clone();
            trainer.checkpoint = Some((ckpt.clone(), job.checkpoint_every));
            on(JobEvent::Started {
                repr: trainer.model.config().repr().name(),
                source: src.as_ref(),
                validation_pairs: trainer.split().validation.len(),
                test_pairs: trainer.split().test.len(),
                from_step: trainer.step(),
                total_steps: config.steps,
                threads: rayon::current_num_threads(),
                chunks: config.chunks,
            });
            let split = trainer.split().clone();
            let info_for = |status: Option<&TrainStatus>| ModelInfo {
                source: Some(source.clone()),
                training: TrainingRecord {
                    split: Some(split.record()),
                    heldout_pairs: split.test.clone(),
                    config: Some(config.clone()),
                    status: status.cloned(),
                    ..TrainingRecord::default()
                },
            };
            if job.snapshots_s.windows(2).any(|w| w[0] >= w[1])
                || job.snapshots_s.iter().any(|s| !s.is_finite() || *s <= 0.0)
            {
                return Err(Error::InvalidArgument("--snapshots: positive times in ascending order".into()));
            }
            for &at in &job.snapshots_s {
                crate::fs::check_output(&snapshot_path(&job.output, at), &inputs, crate::fs::OutputKind::Safetensors)?;
            }
            let last_status = std::cell::RefCell::new(None::<TrainStatus>);
            let status = trainer.run_with_snapshots(
                &mut |s| {
                    *last_status.borrow_mut() = Some(s.clone());
                    on(JobEvent::Step(s))
                },
                &mut |t| save_checkpoint(&t.model, &info_for(None), t.optimizer_state(), &t.config, &ckpt),
                &job.snapshots_s,
                &mut |t, at| {
                    save_model(&t.model, &info_for(last_status.borrow().as_ref()), &snapshot_path(&job.output, at))
                },
            )?;
            save_model(&trainer.model, &info_for(Some(&status)), &job.output)?;
            Ok(JobOutcome { status: Some(status), elapsed_s: t0.elapsed().as_secs_f64() })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_apply_and_name_their_conflicts() {
        let o = NeuralOverrides { hidden: Some(vec![16, 16]), parallax: Some(true), ..Default::default() };
        let c = o.fresh().unwrap();
        assert_eq!((c.hidden(), c.parallax(), c.u_channels()), (&[16usize, 16][..], true, 8));
        assert!(o.conflicts(&c).is_empty());
        let e = o.conflicts(&NeuralConfig::triple_plane());
        assert_eq!(e.len(), 2, "{e:?}");
        assert!(e[0].contains("--hidden") && e[1].contains("--parallax"), "{e:?}");
        let t = TrainOverrides { lr_mlp: Some(1e-3), steps: Some(5), ..Default::default() };
        let base = TrainConfig::default();
        assert_eq!(t.conflicts(&base).len(), 1);
        assert_eq!(t.apply(&base).unwrap().steps, 5);
        assert!(NeuralOverrides { u_channels: Some(0), ..Default::default() }.fresh().is_err());
        // The chunk count: given, it is the configuration's and a checkpoint's other count is a
        // conflict; 0 (automatic) keeps the base's and conflicts with nothing.
        let ckpt = TrainConfig { chunks: 8, ..TrainConfig::default() };
        let four = TrainOverrides { chunks: Some(4), ..Default::default() };
        assert_eq!(four.apply(&base).unwrap().chunks, 4);
        let e = four.conflicts(&ckpt);
        assert!(e.len() == 1 && e[0].contains("--chunks"), "{e:?}");
        let auto = TrainOverrides { chunks: Some(0), ..Default::default() };
        assert_eq!(auto.apply(&ckpt).unwrap().chunks, 8);
        assert!(auto.conflicts(&ckpt).is_empty());
        assert!(TrainOverrides { chunks: Some(2000), ..Default::default() }.apply(&base).is_err());
    }
}
