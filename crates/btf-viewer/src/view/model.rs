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

use anyhow::{Result, bail};
use btf_core::SampleSource;
use btf_core::demo::DemoConfig;
use btf_core::model::file::{AnyModel, load_any};
use btf_core::model::job::{JobEvent, ModelChoice, TrainJob, TrainOverrides};
use btf_core::model::neural::NeuralModel;
use btf_core::source::DataSpec;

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
    pub(crate) fn start(spec: DemoConfig, path: PathBuf) -> DemoJob {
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

fn train_demo(spec: &DemoConfig, path: &Path, shared: &Mutex<TrainProgress>) -> Result<()> {
    if let Some(dir) = path.parent() {
        btf_core::fs::create_output_dir(dir)?;
    }
    let t = spec.training();
    let job = TrainJob {
        data: spec.data(),
        output: path.to_path_buf(),
        model: ModelChoice::Neural(Default::default()),
        train: TrainOverrides { steps: Some(t.steps), batch: Some(t.batch), seed: Some(t.seed), ..Default::default() },
        checkpoint_every: 0,
        resume: false,
        snapshots_s: Vec::new(),
    };
    eprintln!(
        "[cpu] btf view: training the demo material ({}, {} steps) into {}",
        job.data,
        spec.steps,
        path.display()
    );
    let pb = crate::progress::bar(spec.steps, "train demo");
    let outcome = btf_core::model::job::run(&job, &mut |e| {
        if let JobEvent::Step(s) = e {
            pb.set_position(s.step);
            if let Ok(mut p) = shared.lock() {
                *p = TrainProgress { step: s.step, total: s.total_steps, loss: s.loss };
            }
        }
    });
    pb.finish_and_clear();
    let outcome = outcome?;
    // The cache keeps the model, not the checkpoint of a finished run.
    let _ = std::fs::remove_file(btf_core::model::job::checkpoint_path(path));
    eprintln!("[cpu] btf view: demo trained in {:.1} s, cached at {}", outcome.elapsed_s, path.display());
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
    /// The procedural material itself when the model was trained on one (`procedural:...`),
    /// built on first use (`None` until then; `Some(None)`: not procedural).
    pub(crate) truth: Option<Option<Arc<btf_core::generate::ProceduralBtf>>>,
}

impl Loaded {
    /// Reads a model file. PCA and SH models are an error (the GPU renders the neural models only).
    pub(crate) fn open(path: &Path) -> Result<Loaded> {
        let (model, info) = load_any(path)?;
        let model = match model {
            AnyModel::Neural(m) => m,
            m @ (AnyModel::Pca(_) | AnyModel::Sh(_)) => bail!(
                "{} is a {} model: the viewer renders Triple Plane and NeuMIP-like models (train one with `btf train`)",
                path.display(),
                m.as_model().repr().name()
            ),
        };
        let source_spec = info.source.and_then(|s| s.spec);
        let name = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
        Ok(Loaded { name, model: Arc::new(model), source_spec, reference: None, truth: None })
    }

    /// The reference (opened now if it was not yet): the procedural material for the demo, the
    /// training data for a model file when it is still where the file says.
    pub(crate) fn reference(&mut self) -> &Reference {
        if self.reference.is_none() {
            let r = match &self.source_spec {
                None => Reference::Missing("the model file does not say what it was trained on".into()),
                Some(spec) => match DataSpec::parse(spec).and_then(|d| {
                    if let DataSpec::File(p) = &d
                        && !p.exists()
                    {
                        return Err(btf_core::Error::InvalidArgument(format!(
                            "its training data '{spec}' is not available on this machine"
                        )));
                    }
                    d.open()
                }) {
                    Ok(src)
                        if (src.width(), src.height())
                            == (self.model.plane_u().width(), self.model.plane_u().height()) =>
                    {
                        Reference::Available(src)
                    }
                    Ok(src) => Reference::Missing(format!(
                        "its training data '{spec}' is {}x{} texels, the model's plane {}x{}",
                        src.width(),
                        src.height(),
                        self.model.plane_u().width(),
                        self.model.plane_u().height()
                    )),
                    Err(btf_core::Error::InvalidArgument(why)) => Reference::Missing(why),
                    Err(e) => Reference::Missing(format!("its training data '{spec}' could not be opened: {e}")),
                },
            };
            self.reference = Some(r);
        }
        self.reference.as_ref().expect("invariant: set above")
    }

    /// The procedural material the model was trained on, at the model's size, evaluated
    /// continuously in view and light (the ground truth of a render); `None` for measured data.
    pub(crate) fn truth(&mut self) -> Option<Arc<btf_core::generate::ProceduralBtf>> {
        if self.truth.is_none() {
            let plane = self.model.plane_u();
            let g = self
                .source_spec
                .as_deref()
                .and_then(|spec| DataSpec::parse(spec).ok()?.generator().ok().flatten())
                .filter(|g| (g.size(), g.size()) == (plane.width(), plane.height()));
            self.truth = Some(g.map(Arc::new));
        }
        self.truth.clone().flatten()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_dir_override_wins() {
        assert_eq!(cache_dir(Some(Path::new("/x/y"))).unwrap(), PathBuf::from("/x/y"));
    }
}
