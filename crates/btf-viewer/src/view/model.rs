//! Where the viewer's model comes from: a model file, or the built-in demo material (the
//! procedural leather, trained on first use in a background thread with its progress shown in
//! the window and the terminal, then cached), and the measured reference a model is compared
//! with.
//!
//! The cache: `$XDG_CACHE_HOME/btf` (else `~/.cache/btf`, or `--cache-dir`), one model file per
//! (material, size, steps, seed) named after them, written atomically (`save_model` goes
//! through `btf_core::fs::write_atomic`), so an interrupted first run leaves no half file and
//! the next run trains again. Rejected: caching inside the working directory (`out/`), which
//! would retrain for every folder the viewer is started from.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result, bail};
use btf_core::SampleSource;
use btf_core::model::BtfModel;
use btf_core::model::file::{AnyModel, ModelInfo, load_any, save_model};
use btf_core::model::neural::{NeuralConfig, NeuralModel};
use btf_core::model::train::{TrainConfig, Trainer};

/// The demo material.
pub(crate) const DEMO_MATERIAL: &str = "leather";
/// Its dome (the smaller one: training data for the demo is drawn on demand).
const DEMO_DIRS: &str = "ubo81";
/// Seed of the material, the initialisation and the sampling.
const DEMO_SEED: u64 = 1;
/// Samples per training step of the demo (the command line's `btf demo` uses the same).
const DEMO_BATCH: usize = 1 << 14;

/// What to train for the demo.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct DemoSpec {
    /// Side of the example, texels.
    pub(crate) size: u32,
    /// Training steps.
    pub(crate) steps: u64,
}

impl DemoSpec {
    /// The data spec the trainer and the reference read (`procedural:...`).
    pub(crate) fn source_spec(&self) -> String {
        format!("procedural:{DEMO_MATERIAL}:{}:{DEMO_DIRS}:{DEMO_SEED}", self.size)
    }

    /// The cache file name.
    pub(crate) fn file_name(&self) -> String {
        format!(
            "demo-{DEMO_MATERIAL}-{}px-{}steps-seed{DEMO_SEED}-v{}.safetensors",
            self.size,
            self.steps,
            btf_core::model::file::MODEL_FORMAT_VERSION
        )
    }
}

/// The cache folder: `override_dir`, else `$XDG_CACHE_HOME/btf`, else `$HOME/.cache/btf`.
pub(crate) fn cache_dir(override_dir: Option<&Path>) -> Result<PathBuf> {
    if let Some(d) = override_dir {
        return Ok(d.to_path_buf());
    }
    let non_empty = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    if let Some(x) = non_empty("XDG_CACHE_HOME") {
        return Ok(x.join("btf"));
    }
    if let Some(h) = non_empty("HOME") {
        return Ok(h.join(".cache").join("btf"));
    }
    bail!("no cache folder: set XDG_CACHE_HOME or HOME, or pass --cache-dir")
}

/// Progress of the demo's training, shared with the window.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct TrainProgress {
    /// Steps done.
    pub(crate) step: u64,
    /// Steps planned.
    pub(crate) total: u64,
    /// Last minibatch L1.
    pub(crate) loss: f64,
}

/// A demo training running in a background thread.
pub(crate) struct DemoJob {
    /// Shared progress.
    pub(crate) progress: Arc<Mutex<TrainProgress>>,
    handle: Option<std::thread::JoinHandle<Result<PathBuf>>>,
}

impl DemoJob {
    /// Trains `spec` into `path` in a new thread (terminal progress bar included).
    pub(crate) fn start(spec: DemoSpec, path: PathBuf) -> DemoJob {
        let progress = Arc::new(Mutex::new(TrainProgress { step: 0, total: spec.steps, loss: f64::NAN }));
        let shared = progress.clone();
        let handle = std::thread::spawn(move || train_demo(&spec, &path, &shared).map(|()| path));
        DemoJob { progress, handle: Some(handle) }
    }

    /// The trained model's path once the thread has ended (Some(Err) when it failed).
    pub(crate) fn poll(&mut self) -> Option<Result<PathBuf>> {
        if !self.handle.as_ref().is_some_and(|h| h.is_finished()) {
            return None;
        }
        let h = self.handle.take()?;
        Some(h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("the demo's training thread panicked"))))
    }
}

fn train_demo(spec: &DemoSpec, path: &Path, shared: &Mutex<TrainProgress>) -> Result<()> {
    let source_spec = spec.source_spec();
    let src = crate::source::open(&source_spec)?;
    let model = NeuralModel::new(
        NeuralConfig::triple_plane(),
        src.width(),
        src.height(),
        btf_core::samples::mean_rgb(src.as_ref()),
        DEMO_SEED,
    )?;
    let config = TrainConfig { steps: spec.steps, batch: DEMO_BATCH, seed: DEMO_SEED, ..TrainConfig::default() };
    let mut trainer = Trainer::new(src.as_ref(), model, config.clone(), None)?;
    eprintln!(
        "[cpu] btf view: training the demo material ({source_spec}, {} steps) into {}",
        spec.steps,
        path.display()
    );
    let pb = crate::progress::bar(spec.steps, "train demo");
    let status = trainer.run(
        &mut |s| {
            pb.set_position(s.step);
            if let Ok(mut p) = shared.lock() {
                *p = TrainProgress { step: s.step, total: s.total_steps, loss: s.loss };
            }
        },
        &mut |_| Ok(()),
    );
    pb.finish_and_clear();
    let status = status?;
    let info = ModelInfo {
        source: crate::source::describe(&source_spec, src.as_ref()),
        training: serde_json::json!({ "config": config, "status": status, "heldout_pairs": trainer.heldout_pairs() }),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating the cache folder {}", dir.display()))?;
    }
    save_model(&trainer.model, &info, path).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("[cpu] btf view: demo trained in {:.1} s, cached at {}", status.elapsed_s, path.display());
    Ok(())
}

/// Where the reference of a model comes from, or why there is none.
pub(crate) enum Reference {
    /// The measured data (or the procedural material) it was trained on.
    Available(Box<dyn SampleSource>),
    /// Why it is not available.
    Missing(String),
}

/// A loaded model.
pub(crate) struct Loaded {
    /// What the window calls it.
    pub(crate) name: String,
    /// The model.
    pub(crate) model: Arc<NeuralModel>,
    /// The training data's spec from the model file (`procedural:...` or a path), if recorded.
    pub(crate) source_spec: Option<String>,
    /// The reference, opened on first use (`None` until then).
    pub(crate) reference: Option<Reference>,
}

impl Loaded {
    /// Reads a model file. PCA models are an error (the GPU renders the neural models only).
    pub(crate) fn open(path: &Path) -> Result<Loaded> {
        let (model, info) = load_any(path)?;
        let model = match model {
            AnyModel::Neural(m) => m,
            AnyModel::Pca(p) => bail!(
                "{} is a {} model: the viewer renders Triple Plane and NeuMIP-like models (train one with `btf train`)",
                path.display(),
                p.repr().name()
            ),
        };
        let source_spec = info.source["spec"].as_str().map(str::to_string);
        let name = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
        Ok(Loaded { name, model: Arc::new(model), source_spec, reference: None })
    }

    /// The reference (opened now if it was not yet): the procedural material for the demo, the
    /// training data for a model file when it is still where the file says.
    pub(crate) fn reference(&mut self) -> &Reference {
        if self.reference.is_none() {
            let r = match &self.source_spec {
                None => Reference::Missing("the model file does not say what it was trained on".into()),
                Some(spec) if !spec.starts_with("procedural:") && !Path::new(spec).exists() => {
                    Reference::Missing(format!("its training data '{spec}' is not available on this machine"))
                }
                Some(spec) => match crate::source::open(spec) {
                    Ok(src)
                        if (src.width(), src.height()) == (self.model.plane_u.width(), self.model.plane_u.height()) =>
                    {
                        Reference::Available(src)
                    }
                    Ok(src) => Reference::Missing(format!(
                        "its training data '{spec}' is {}x{} texels, the model's plane {}x{}",
                        src.width(),
                        src.height(),
                        self.model.plane_u.width(),
                        self.model.plane_u.height()
                    )),
                    Err(e) => Reference::Missing(format!("its training data '{spec}' could not be opened: {e:#}")),
                },
            };
            self.reference = Some(r);
        }
        self.reference.as_ref().expect("invariant: set above")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demo_names_carry_every_parameter() {
        let a = DemoSpec { size: 64, steps: 2000 };
        let b = DemoSpec { size: 16, steps: 2000 };
        let c = DemoSpec { size: 64, steps: 50 };
        assert_ne!(a.file_name(), b.file_name());
        assert_ne!(a.file_name(), c.file_name());
        assert_eq!(a.source_spec(), "procedural:leather:64:ubo81:1");
        assert!(a.file_name().ends_with(".safetensors"));
    }

    #[test]
    fn cache_dir_override_wins() {
        assert_eq!(cache_dir(Some(Path::new("/x/y"))).unwrap(), PathBuf::from("/x/y"));
    }
}
