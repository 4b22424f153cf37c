//! Model files and training checkpoints (safetensors; `docs/FORMATS.md`, "Model file").
//!
//! Tensors: `plane_u` [H, W, C_u], `plane_h` and `plane_d` [R, R, C_d] (Triple Plane only),
//! `mlp.{k}.weight` `[out, in]` and `mlp.{k}.bias` `[out]` for every layer k (input first). A
//! checkpoint adds `adam.{group}.m` and `adam.{group}.v` (flat) for every parameter group.
//! Metadata: `format` = `btf-synth.model`, `format_version` = `1`, `config` (JSON of
//! [`NeuralConfig`]), `conventions` (JSON: frame, plane addressing, concentric map, quantity),
//! `source` (JSON of [`SourceInfo`]: the data's name, metadata and shape), `training` (JSON summary), and for a
//! checkpoint `checkpoint_step` and `train_config`.

use std::path::Path;

use super::mlp::{Layer, Mlp};
use super::neural::{NeuralConfig, NeuralModel};
use super::plane::FeaturePlane;
use super::train::TrainStatus;
use super::train::{Adam, OptimizerState, TrainConfig};
use crate::error::{Error, Result};
use crate::formats::tensors::{TensorFile, TensorWriter};
use crate::source::SourceInfo;
use crate::split::{PairSet, SplitRecord};

/// The `format` metadata value of a model file.
pub const MODEL_FORMAT: &str = "btf-synth.model";
/// The version this build writes and reads.
pub const MODEL_FORMAT_VERSION: &str = "1";

/// The conventions every model file states.
pub fn conventions() -> serde_json::Value {
    serde_json::json!({
        "frame": "z = normal, x = tangent (increasing u), y = bitangent",
        "directions": "view towards the camera, light towards the light",
        "rusinkiewicz": "MERL: h = normalize(view + light); d = Ry(-theta_h) Rz(-phi_h) light; where |h.xy| < 1e-4, phi_h = the light's azimuth",
        "plane_coordinates": "inverse Shirley-Chiu concentric map of (x, y), then [-1,1] -> [0,1]",
        "texel_centres": "(i + 0.5) / size",
        "addressing": { "plane_u": "wrap", "plane_h": "clamp", "plane_d": "clamp" },
        "input_order": "f_U, f_H, f_D (triple-plane) or f_U, view.x, view.y, light.x, light.y (neumip)",
        "activation": "ReLU after every hidden layer; after the output: ReLU when config.output_relu, softplus ln(1 + e^x) when config.output_softplus, else none",
        "quantity": "reflectance-cosine (BTF x cos theta_light)",
        "rows": "y = 0 is the top row",
    })
}

/// What a model file records besides its parameters: its data (metadata `source`) and its
/// training (metadata `training`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ModelInfo {
    /// The data it was trained on (absent in files written by other tools).
    pub source: Option<SourceInfo>,
    /// How it was trained.
    pub training: TrainingRecord,
}

/// A model file's metadata `training`.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TrainingRecord {
    /// The split of the data's (view, light) pairs it was trained with (absent in files of
    /// earlier builds, which recorded only `heldout_pairs`).
    pub split: Option<SplitRecord>,
    /// The test pairs (pair = view * lights + light), kept under the name earlier builds wrote
    /// for the pairs they held out; the same as `split.test`.
    pub heldout_pairs: Vec<u32>,
    /// The training configuration (neural models).
    pub config: Option<TrainConfig>,
    /// The final status (neural models; absent in checkpoints, which are mid-run).
    #[serde(deserialize_with = "lenient")]
    pub status: Option<TrainStatus>,
    /// How a PCA-K model was fitted.
    pub pca: Option<PcaRecord>,
    /// How an SH model was fitted.
    pub sh: Option<ShRecord>,
    /// Fitted on every pair, the test pairs included: an upper bound of the representation
    /// (what it could hold), not a prediction of unseen pairs. Reports label it.
    pub fitted_on_all: bool,
}

impl TrainingRecord {
    /// The recorded pairs of `set`: from the split, or for files of earlier builds their held-out
    /// pairs as the test set (they have no validation set). `None` when not recorded.
    pub fn pairs(&self, set: PairSet) -> Option<&[u32]> {
        match (&self.split, set) {
            (Some(s), set) => s.pairs(set),
            (None, PairSet::Test) if !self.heldout_pairs.is_empty() => Some(&self.heldout_pairs),
            _ => None,
        }
    }
}

/// How a PCA-K model was fitted.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PcaRecord {
    /// Components per colour channel.
    pub k: usize,
    /// Seed of the randomized SVD and the held-out split.
    pub seed: u64,
    /// Seconds of the fit.
    pub elapsed_s: f64,
}

/// How an SH model was fitted.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShRecord {
    /// The ridge chosen on validation (relative to the mean diagonal of `B^T B`).
    pub ridge: f32,
    /// Seconds of the fit.
    pub elapsed_s: f64,
}

/// A status that does not parse (files of earlier builds wrote a partial one) reads as none:
/// it is a description, nothing depends on it.
fn lenient<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Option<TrainStatus>, D::Error> {
    let v = <serde_json::Value as serde::Deserialize>::deserialize(d)?;
    Ok(serde_json::from_value(v).ok())
}

/// Reads metadata `key` as JSON of `T`: absent is `T::default()`, unparsable is an error naming
/// the key.
fn meta_json<T: serde::de::DeserializeOwned + Default>(f: &TensorFile, key: &str) -> Result<T> {
    match f.metadata().get(key) {
        None => Ok(T::default()),
        Some(s) if s == "null" => Ok(T::default()),
        Some(s) => {
            serde_json::from_str(s).map_err(|e| Error::format(f.path(), format!("metadata '{key}' is not valid: {e}")))
        }
    }
}

fn read_info(f: &TensorFile) -> Result<ModelInfo> {
    Ok(ModelInfo { source: meta_json(f, "source")?, training: meta_json(f, "training")? })
}

fn info_json(info: &ModelInfo) -> (String, String) {
    let j = |v: Result<String, serde_json::Error>| v.expect("invariant: model records serialise");
    (j(serde_json::to_string(&info.source)), j(serde_json::to_string(&info.training)))
}

fn plane_shape(p: &FeaturePlane) -> [usize; 3] {
    [p.height() as usize, p.width() as usize, p.channels()]
}

fn writer(model: &NeuralModel, info: &ModelInfo) -> TensorWriter {
    let mut w = TensorWriter::new();
    let (source, training) = info_json(info);
    w.meta("format", MODEL_FORMAT)
        .meta("format_version", MODEL_FORMAT_VERSION)
        .meta("config", serde_json::to_string(&model.config).expect("invariant: config serialises"))
        .meta("conventions", conventions().to_string())
        .meta("source", source)
        .meta("training", training)
        .f32("plane_u", &plane_shape(&model.plane_u), model.plane_u.data());
    if let (Some(h), Some(d)) = (&model.plane_h, &model.plane_d) {
        w.f32("plane_h", &plane_shape(h), h.data()).f32("plane_d", &plane_shape(d), d.data());
    }
    for (k, l) in model.mlp.layers.iter().enumerate() {
        w.f32(&format!("mlp.{k}.weight"), &[l.n_out, l.n_in], &l.weight).f32(
            &format!("mlp.{k}.bias"),
            &[l.n_out],
            &l.bias,
        );
    }
    w
}

/// Writes a model file atomically.
pub fn save_model(model: &NeuralModel, info: &ModelInfo, path: &Path) -> Result<()> {
    writer(model, info).write(path)
}

/// Writes a checkpoint (model + optimiser state) atomically.
pub fn save_checkpoint(
    model: &NeuralModel,
    info: &ModelInfo,
    state: &OptimizerState,
    config: &TrainConfig,
    path: &Path,
) -> Result<()> {
    let mut w = writer(model, info);
    w.meta("checkpoint_step", state.step.to_string())
        .meta("train_config", serde_json::to_string(config).expect("invariant: config serialises"));
    for ((name, _), adam) in model.param_groups().iter().zip(&state.adam) {
        w.f32(&format!("adam.{name}.m"), &[adam.m.len()], &adam.m).f32(
            &format!("adam.{name}.v"),
            &[adam.v.len()],
            &adam.v,
        );
    }
    w.write(path)
}

fn read_plane(f: &TensorFile, name: &str) -> Result<FeaturePlane> {
    let (shape, data) = f.f32(name, None)?;
    if shape.len() != 3 {
        return Err(Error::format(f.path(), format!("tensor '{name}' has shape {shape:?}, expected [H, W, C]")));
    }
    let (h, w) = (u32::try_from(shape[0]), u32::try_from(shape[1]));
    let (Ok(h), Ok(w)) = (h, w) else { return Err(Error::format(f.path(), format!("tensor '{name}' too large"))) };
    FeaturePlane::from_data(w, h, shape[2], data).map_err(|e| Error::format(f.path(), format!("tensor '{name}': {e}")))
}

/// Checks `format` and `format_version`.
fn check_format(f: &TensorFile) -> Result<()> {
    let path = f.path();
    let format = f.require_meta("format")?;
    if format != MODEL_FORMAT {
        return Err(Error::format(path, format!("format is '{format}', expected '{MODEL_FORMAT}'")));
    }
    let version = f.require_meta("format_version")?;
    if version != MODEL_FORMAT_VERSION {
        return Err(Error::UnsupportedVersion {
            path: path.into(),
            found: version.into(),
            supported: MODEL_FORMAT_VERSION.into(),
        });
    }
    Ok(())
}

fn read_model(f: &TensorFile) -> Result<(NeuralModel, ModelInfo)> {
    let path = f.path();
    check_format(f)?;
    let config: NeuralConfig = serde_json::from_str(f.require_meta("config")?)
        .map_err(|e| Error::format(path, format!("metadata 'config' is not valid: {e}")))?;
    let plane_u = read_plane(f, "plane_u")?;
    let (plane_h, plane_d) = if config.repr() == super::Repr::TriplePlane {
        (Some(read_plane(f, "plane_h")?), Some(read_plane(f, "plane_d")?))
    } else {
        (None, None)
    };
    let widths = config.widths();
    let mut layers = Vec::new();
    for k in 0..widths.len() - 1 {
        let (n_in, n_out) = (widths[k], widths[k + 1]);
        let (_, weight) = f.f32(&format!("mlp.{k}.weight"), Some(&[n_out, n_in]))?;
        let (_, bias) = f.f32(&format!("mlp.{k}.bias"), Some(&[n_out]))?;
        layers.push(Layer::new(n_in, n_out, weight, bias).map_err(|e| Error::format(path, e.to_string()))?);
    }
    let extra = format!("mlp.{}.weight", widths.len() - 1);
    if f.names()?.contains(&extra) {
        return Err(Error::format(
            path,
            format!("tensor '{extra}': a layer beyond the {} the configuration has", widths.len() - 1),
        ));
    }
    let mlp = Mlp::from_layers(layers, config.output()).map_err(|e| Error::format(path, e.to_string()))?;
    let model = NeuralModel::from_parts(config, plane_u, plane_h, plane_d, mlp)
        .map_err(|e| Error::format(path, e.to_string()))?;
    Ok((model, read_info(f)?))
}

/// Reads a model file (or the model part of a checkpoint).
pub fn load_model(path: &Path) -> Result<(NeuralModel, ModelInfo)> {
    read_model(&TensorFile::open(path)?)
}

/// Reads a checkpoint: model, info, optimiser state and the training configuration it ran with.
pub fn load_checkpoint(path: &Path) -> Result<(NeuralModel, ModelInfo, OptimizerState, TrainConfig)> {
    let f = TensorFile::open(path)?;
    let (model, info) = read_model(&f)?;
    let step: u64 = f
        .require_meta("checkpoint_step")?
        .parse()
        .map_err(|_| Error::format(path, "metadata 'checkpoint_step' is not a number"))?;
    let config: TrainConfig = serde_json::from_str(f.require_meta("train_config")?)
        .map_err(|e| Error::format(path, format!("metadata 'train_config' is not valid: {e}")))?;
    config.validate().map_err(|e| Error::format(path, format!("metadata 'train_config': {e}")))?;
    if step > config.steps {
        return Err(Error::format(
            path,
            format!("checkpoint_step {step} is beyond the {} steps of its own training configuration", config.steps),
        ));
    }
    let mut adam = Vec::new();
    for (name, n) in model.param_groups() {
        let (_, m) = f.f32(&format!("adam.{name}.m"), Some(&[n]))?;
        let (_, v) = f.f32(&format!("adam.{name}.v"), Some(&[n]))?;
        // Second moments are averages of squares: never negative (finiteness is checked on read).
        if let Some(i) = v.iter().position(|x| *x < 0.0) {
            return Err(Error::format(
                path,
                format!("tensor 'adam.{name}.v' element {i} is {} (a second moment is >= 0)", v[i]),
            ));
        }
        adam.push(Adam { m, v });
    }
    Ok((model, info, OptimizerState { step, adam }, config))
}

/// Any stored representation.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyModel {
    /// Triple Plane or NeuMIP-like.
    Neural(NeuralModel),
    /// PCA-K.
    Pca(super::pca::PcaModel),
    /// Spherical harmonics per texel and view.
    Sh(super::sh::ShModel),
}

impl AnyModel {
    /// The model behind the common interface.
    pub fn as_model(&self) -> &dyn super::BtfModel {
        match self {
            AnyModel::Neural(m) => m,
            AnyModel::Pca(m) => m,
            AnyModel::Sh(m) => m,
        }
    }
}

/// Writes a PCA model atomically: tensors `pca.coeffs` [H, W, 3K] (channel-major c * K + k),
/// `pca.mean` `[pairs, 3]`, `pca.basis` `[pairs, 3, K]`, `pca.fitted` `[pairs]` (1 fitted, 0 held out),
/// `view_angles` / `light_angles` [n, 2]; `config` = {"repr": "pca", "k": K}.
pub fn save_pca(model: &super::pca::PcaModel, info: &ModelInfo, path: &Path) -> Result<()> {
    let pairs = model.mean.len();
    let flat = |s: &crate::DirectionSet| s.angles().iter().flatten().copied().collect::<Vec<f32>>();
    let mean: Vec<f32> = model.mean.iter().flatten().copied().collect();
    let fitted: Vec<f32> = model.fitted.iter().map(|&f| if f { 1.0 } else { 0.0 }).collect();
    let mut w = TensorWriter::new();
    let (source, training) = info_json(info);
    w.meta("format", MODEL_FORMAT)
        .meta("format_version", MODEL_FORMAT_VERSION)
        .meta(
            "config",
            serde_json::json!({ "repr": "pca", "k": model.k, "interpolation": model.interpolation }).to_string(),
        )
        .meta("conventions", conventions().to_string())
        .meta("source", source)
        .meta("training", training)
        .meta("view_set", model.views.name())
        .meta("light_set", model.lights.name())
        .f32("pca.coeffs", &plane_shape(&model.coeffs), model.coeffs.data())
        .f32("pca.mean", &[pairs, 3], &mean)
        .f32("pca.basis", &[pairs, 3, model.k], &model.basis)
        .f32("pca.fitted", &[pairs], &fitted)
        .f32("view_angles", &[model.views.len(), 2], &flat(&model.views))
        .f32("light_angles", &[model.lights.len(), 2], &flat(&model.lights));
    w.write(path)
}

fn read_pca(f: &TensorFile) -> Result<super::pca::PcaModel> {
    let path = f.path();
    let config: PcaConfig = serde_json::from_str(f.require_meta("config")?)
        .map_err(|e| Error::format(path, format!("metadata 'config' is not valid: {e}")))?;
    let k = config.k;
    if !(1..=64).contains(&k) {
        return Err(Error::format(path, format!("config.k is {k}; it must be 1..=64")));
    }
    let views = read_directions(f, "view_angles", "view_set")?;
    let lights = read_directions(f, "light_angles", "light_set")?;
    let pairs = views.len() * lights.len();
    let coeffs = read_plane(f, "pca.coeffs")?;
    if coeffs.channels() != 3 * k {
        return Err(Error::format(
            path,
            format!("tensor 'pca.coeffs' has {} channels, expected {}", coeffs.channels(), 3 * k),
        ));
    }
    let (_, mean) = f.f32("pca.mean", Some(&[pairs, 3]))?;
    let (_, basis) = f.f32("pca.basis", Some(&[pairs, 3, k]))?;
    let (_, fitted) = f.f32("pca.fitted", Some(&[pairs]))?;
    let fitted = fitted
        .iter()
        .map(|&v| match v {
            0.0 => Ok(false),
            1.0 => Ok(true),
            v => Err(Error::format(path, format!("tensor 'pca.fitted' holds {v}; each flag is 0 or 1"))),
        })
        .collect::<Result<_>>()?;
    super::pca::PcaModel::from_parts(
        k,
        coeffs,
        mean.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        basis,
        fitted,
        views,
        lights,
    )
    .and_then(|m| m.with_interpolation(config.interpolation))
    .map_err(|e| Error::format(path, e.to_string()))
}

/// Writes an SH model atomically: tensors `sh.coeffs` [H, W, views, 27] (channel-major
/// c * 9 + function, the real SH of bands 0..=2 in the order Y00, Y1-1, Y10, Y11, Y2-2, Y2-1,
/// Y20, Y21, Y22 of the light direction), `view_angles` / `light_angles` [n, 2];
/// `config` = {"repr": "sh", "bands": 3, "ridge": r}.
pub fn save_sh(model: &super::sh::ShModel, info: &ModelInfo, path: &Path) -> Result<()> {
    let flat = |s: &crate::DirectionSet| s.angles().iter().flatten().copied().collect::<Vec<f32>>();
    let mut w = TensorWriter::new();
    let (source, training) = info_json(info);
    let shape = [model.height() as usize, model.width() as usize, model.views().len(), super::sh::SH_COEFFS];
    w.meta("format", MODEL_FORMAT)
        .meta("format_version", MODEL_FORMAT_VERSION)
        .meta("config", serde_json::json!({ "repr": "sh", "bands": 3, "ridge": model.ridge() }).to_string())
        .meta("conventions", conventions().to_string())
        .meta("source", source)
        .meta("training", training)
        .meta("view_set", model.views().name())
        .meta("light_set", model.lights().name())
        .f32("sh.coeffs", &shape, model.coeffs())
        .f32("view_angles", &[model.views().len(), 2], &flat(model.views()))
        .f32("light_angles", &[model.lights().len(), 2], &flat(model.lights()));
    w.write(path)
}

/// Metadata `config` of an SH model.
#[derive(serde::Deserialize)]
struct ShConfig {
    /// SH bands (3: l = 0, 1, 2).
    bands: u32,
    /// The fit's ridge.
    ridge: f32,
}

fn read_directions(f: &TensorFile, name: &str, key: &str) -> Result<crate::DirectionSet> {
    let path = f.path();
    let (shape, a) = f.f32(name, None)?;
    if shape.len() != 2 || shape[1] != 2 {
        return Err(Error::format(path, format!("tensor '{name}' has shape {shape:?}, expected [n, 2]")));
    }
    let set = f.metadata().get(key).cloned().unwrap_or_else(|| "custom".into());
    crate::DirectionSet::from_angles(&set, a.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
        .map_err(|e| Error::format(path, format!("tensor '{name}': {e}")))
}

fn read_sh(f: &TensorFile) -> Result<super::sh::ShModel> {
    let path = f.path();
    let config: ShConfig = serde_json::from_str(f.require_meta("config")?)
        .map_err(|e| Error::format(path, format!("metadata 'config' is not valid: {e}")))?;
    if config.bands != 3 {
        return Err(Error::format(path, format!("config.bands is {}; this build reads 3-band SH", config.bands)));
    }
    let views = read_directions(f, "view_angles", "view_set")?;
    let lights = read_directions(f, "light_angles", "light_set")?;
    let (shape, coeffs) = f.f32("sh.coeffs", None)?;
    if shape.len() != 4 || shape[2] != views.len() || shape[3] != super::sh::SH_COEFFS {
        return Err(Error::format(
            path,
            format!(
                "tensor 'sh.coeffs' has shape {shape:?}, expected [H, W, {}, {}]",
                views.len(),
                super::sh::SH_COEFFS
            ),
        ));
    }
    let side = |n: usize, what: &str| {
        u32::try_from(n).map_err(|_| Error::format(path, format!("tensor 'sh.coeffs': {what} {n} is too large")))
    };
    super::sh::ShModel::from_parts(
        side(shape[1], "width")?,
        side(shape[0], "height")?,
        coeffs,
        views,
        lights,
        config.ridge,
    )
    .map_err(|e| Error::format(path, e.to_string()))
}

/// The part of metadata `config` that says which representation a file holds.
#[derive(serde::Deserialize)]
struct ReprOf {
    repr: super::Repr,
}

/// Metadata `config` of a PCA model.
#[derive(serde::Deserialize)]
struct PcaConfig {
    /// Components per colour channel.
    k: usize,
    /// How queries off the fitted pairs are predicted (files of earlier builds: angular).
    #[serde(default)]
    interpolation: super::pca::PcaInterpolation,
}

/// Reads any model file (Triple Plane, NeuMIP-like, PCA or SH).
pub fn load_any(path: &Path) -> Result<(AnyModel, ModelInfo)> {
    let f = TensorFile::open(path)?;
    let config: ReprOf = serde_json::from_str(f.require_meta("config")?)
        .map_err(|e| Error::format(path, format!("metadata 'config' is not valid: {e}")))?;
    match config.repr {
        super::Repr::Pca => {
            check_format(&f)?;
            return Ok((AnyModel::Pca(read_pca(&f)?), read_info(&f)?));
        }
        super::Repr::Sh => {
            check_format(&f)?;
            return Ok((AnyModel::Sh(read_sh(&f)?), read_info(&f)?));
        }
        super::Repr::TriplePlane | super::Repr::NeuMip => {}
    }
    let (m, info) = read_model(&f)?;
    Ok((AnyModel::Neural(m), info))
}
