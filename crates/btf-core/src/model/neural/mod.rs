//! The neural representations: Triple Plane (the paper's) and NeuMIP-like, sharing planes, MLP
//! and evaluation code.
//!
//! Encoding of one query (input rows of the MLP, in this order):
//! 1. f_U at the query position (`u_channels` features; wraps), through a
//!    [`PositionalFeatures`] source (the plane tiled by default, or a synthesis method);
//! 2. Triple Plane: f_H at the concentric-map coordinates of h, then f_D at those of d (clamp);
//!    NeuMIP-like: view.x, view.y, light.x, light.y.
//!
//! GPU twin: `shaders/neural.wgsl` (same order of inputs).
#![allow(
    clippy::needless_range_loop,
    reason = "explicit lane and row indices keep the kernels in the shape LLVM vectorises, and comparable to the WGSL twin"
)]

use glam::{Vec2, Vec3};
use rayon::prelude::*;

use super::mlp::f16::HalfMlp;
use super::mlp::int8::{Int8Kernel, QuantizedMlp};
use super::mlp::{Activations, Kernel, LANES, Mlp, Output};
use super::plane::{Addressing, FeaturePlane, Taps};
use super::{BtfModel, PositionalFeatures, Query, Repr};
use crate::concentric::hemisphere_to_plane;
use crate::error::{Error, Result};
use crate::position::PlanePoint;
use crate::rusinkiewicz::half_diff;

mod backward;
pub mod pole;
#[cfg(target_arch = "x86_64")]
pub mod simd;
#[cfg(target_arch = "x86_64")]
mod simd_avx2;

pub use backward::TrainSample;

/// The steepest view the parallax offset follows: below this cosine of the view's polar angle
/// (75.5 degrees) the offset stops growing, so grazing views cannot throw the fetch arbitrarily
/// far. Unitless; UBO2003's and UBO2014's domes reach 75 degrees.
pub const PARALLAX_MIN_COS: f32 = 0.25;

/// Texels of parallax height per unit of f_U's channel 0. Adam moves a plane value by about the
/// plane learning rate (1e-2) per step whatever its gradient, so unscaled heights crawled (the
/// carpet's learned height stayed under 1 texel of its 4); on the carpet (default network,
/// 2,000 steps) scales 16, 32 and 64 gave 41.0, 41.1 and 41.0 dB, scale 1 38.8, no offset 38.6.
pub const PARALLAX_HEIGHT_SCALE: f32 = 32.0;

/// How far the parallax offset moves the positional fetch per unit of f_U's channel 0, in
/// texels along (x, y): [`PARALLAX_HEIGHT_SCALE`] * view.xy / max(view.z, [`PARALLAX_MIN_COS`]).
/// A point `z` texels above the reference plane is seen where it covers the plane point moved
/// by `z` view.xy / view.z (first-order parallax: the height is read at the unmoved point).
/// GPU twin: `parallax_slope` in `shaders/neural.wgsl`.
#[inline]
pub fn parallax_slope(view: crate::Direction) -> Vec2 {
    let v = view.vec();
    PARALLAX_HEIGHT_SCALE * v.truncate() / v.z.max(PARALLAX_MIN_COS)
}

/// The largest |channel 0| the parallax offset follows (1,024 texels of height at
/// [`PARALLAX_HEIGHT_SCALE`]): a model file's finite but absurd heights (1e30) then move the
/// fetch by at most 4,096 texels instead of overflowing the plane point's cell. Trained heights
/// stay near the relief (carpet: under 6 texels).
pub const PARALLAX_MAX_HEIGHT: f32 = 32.0;

/// The parallax offset in plane coordinates (example widths and heights) of channel 0's value
/// `height` (clamped to +-[`PARALLAX_MAX_HEIGHT`]) along `slope` ([`parallax_slope`]) on the
/// positional plane `plane`.
#[inline]
fn parallax_shift(height: f32, slope: Vec2, plane: &FeaturePlane) -> Vec2 {
    height.clamp(-PARALLAX_MAX_HEIGHT, PARALLAX_MAX_HEIGHT) * slope
        / Vec2::new(plane.width() as f32, plane.height() as f32)
}

/// Configuration of a neural representation (stored in the model file). Always valid: it is
/// built through [`NeuralConfigBuilder::build`] (or read from a file, which validates it the
/// same way), so no value that would be rejected later can be held.
///
/// ```
/// use btf_core::model::neural::NeuralConfig;
/// let wide = NeuralConfig::triple_plane().to_builder().hidden(&[128, 128, 128]).u_channels(16).build()?;
/// assert_eq!(wide.widths(), vec![32, 128, 128, 128, 3]);
/// assert!(NeuralConfig::triple_plane().to_builder().u_channels(0).build().is_err());
/// # Ok::<(), btf_core::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "NeuralConfigBuilder", into = "NeuralConfigBuilder")]
pub struct NeuralConfig {
    repr: Repr,
    u_channels: usize,
    dir_channels: usize,
    dir_resolution: u32,
    hidden: Vec<usize>,
    output: Output,
    parallax: bool,
    pole_blend: bool,
}

/// The fields of a [`NeuralConfig`] before validation (and its layout in model files).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NeuralConfigBuilder {
    /// `triple-plane` or `neumip`.
    pub repr: Repr,
    /// Channels of the positional plane (the paper: 8), 1..=64.
    pub u_channels: usize,
    /// Channels of each direction plane (the paper: 8; unused by NeuMIP-like), 1..=64.
    pub dir_channels: usize,
    /// Side of the direction planes in texels (default 32), 2..=1024.
    pub dir_resolution: u32,
    /// Hidden layer widths (the paper: [32, 32, 32]), 1 to 16 layers of 1..=256.
    pub hidden: Vec<usize>,
    /// ReLU on the output layer (the paper: yes).
    pub output_relu: bool,
    /// Softplus on the output layer instead ([`Output::Softplus`]: every channel stays alive;
    /// excludes `output_relu`). Files without the field have none.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub output_softplus: bool,
    /// Parallax offset (beyond the paper, off by default): channel 0 of f_U is a learned height
    /// ([`PARALLAX_HEIGHT_SCALE`] texels per unit), and the positional features are fetched a
    /// second time at the position moved by that height along the view ([`parallax_slope`]).
    /// Files without the field have none.
    #[serde(default)]
    pub parallax: bool,
    /// Continuity at the pole of the half vector (beyond the paper): f_D's features blended
    /// toward their ring mean as theta_h -> 0 ([`pole`]). Triple Plane only. Files without the
    /// field have none.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub pole_blend: bool,
}

impl NeuralConfigBuilder {
    /// Sets the representation.
    pub fn repr(mut self, v: Repr) -> Self {
        self.repr = v;
        self
    }
    /// Sets the positional channels.
    pub fn u_channels(mut self, v: usize) -> Self {
        self.u_channels = v;
        self
    }
    /// Sets the direction channels.
    pub fn dir_channels(mut self, v: usize) -> Self {
        self.dir_channels = v;
        self
    }
    /// Sets the direction planes' side.
    pub fn dir_resolution(mut self, v: u32) -> Self {
        self.dir_resolution = v;
        self
    }
    /// Sets the hidden widths.
    pub fn hidden(mut self, v: &[usize]) -> Self {
        self.hidden = v.to_vec();
        self
    }
    /// Sets what the output layer applies.
    pub fn output(mut self, v: Output) -> Self {
        self.output_relu = v == Output::Relu;
        self.output_softplus = v == Output::Softplus;
        self
    }
    /// Sets the parallax offset.
    pub fn parallax(mut self, v: bool) -> Self {
        self.parallax = v;
        self
    }
    /// Sets the blend toward f_D's ring mean at the pole ([`pole`]).
    pub fn pole_blend(mut self, v: bool) -> Self {
        self.pole_blend = v;
        self
    }

    /// The validated configuration; errors name the field and its range.
    pub fn build(self) -> Result<NeuralConfig> {
        if !matches!(self.repr, Repr::TriplePlane | Repr::NeuMip) {
            return Err(Error::InvalidArgument(format!("{} is not a neural representation", self.repr.name())));
        }
        let max = super::plane::MAX_CHANNELS;
        if self.u_channels == 0 || self.u_channels > max {
            return Err(Error::InvalidArgument(format!("u_channels {} outside 1..={max}", self.u_channels)));
        }
        if self.repr == Repr::TriplePlane {
            if self.dir_channels == 0 || self.dir_channels > max {
                return Err(Error::InvalidArgument(format!("dir_channels {} outside 1..={max}", self.dir_channels)));
            }
            if !(2..=1024).contains(&self.dir_resolution) {
                return Err(Error::InvalidArgument(format!("dir_resolution {} outside 2..=1024", self.dir_resolution)));
            }
        }
        if self.output_relu && self.output_softplus {
            return Err(Error::InvalidArgument("output_relu and output_softplus are both set: choose one".into()));
        }
        if self.pole_blend && self.repr != Repr::TriplePlane {
            return Err(Error::InvalidArgument("pole_blend is for the Triple Plane (NeuMIP-like has no f_D)".into()));
        }
        if self.hidden.is_empty() || self.hidden.len() > 16 {
            return Err(Error::InvalidArgument(format!("{} hidden layers: 1 to 16 are allowed", self.hidden.len())));
        }
        if let Some(w) = self.hidden.iter().find(|&&w| w == 0 || w > super::mlp::MAX_WIDTH) {
            return Err(Error::InvalidArgument(format!("hidden width {w} outside 1..={}", super::mlp::MAX_WIDTH)));
        }
        let c = NeuralConfig {
            repr: self.repr,
            u_channels: self.u_channels,
            dir_channels: self.dir_channels,
            dir_resolution: self.dir_resolution,
            hidden: self.hidden,
            output: match (self.output_relu, self.output_softplus) {
                (true, _) => Output::Relu,
                (_, true) => Output::Softplus,
                _ => Output::Linear,
            },
            parallax: self.parallax,
            pole_blend: self.pole_blend,
        };
        if let Some(w) = c.widths().iter().find(|&&w| w > super::mlp::MAX_WIDTH) {
            return Err(Error::InvalidArgument(format!(
                "the MLP's input takes {w} features, more than {}",
                super::mlp::MAX_WIDTH
            )));
        }
        Ok(c)
    }
}

impl TryFrom<NeuralConfigBuilder> for NeuralConfig {
    type Error = Error;
    fn try_from(b: NeuralConfigBuilder) -> Result<Self> {
        b.build()
    }
}

impl From<NeuralConfig> for NeuralConfigBuilder {
    fn from(c: NeuralConfig) -> Self {
        c.to_builder()
    }
}

impl NeuralConfig {
    /// The paper's Triple Plane: 8 + 8 + 8 -> 32 -> 32 -> 32 -> 3, direction planes 32 x 32.
    pub fn triple_plane() -> Self {
        Self {
            repr: Repr::TriplePlane,
            u_channels: 8,
            dir_channels: 8,
            dir_resolution: 32,
            hidden: vec![32, 32, 32],
            output: Output::Relu,
            parallax: false,
            pole_blend: false,
        }
    }

    /// NeuMIP-like with the same positional plane and hidden widths.
    pub fn neumip() -> Self {
        Self { repr: Repr::NeuMip, ..Self::triple_plane() }
    }

    /// This configuration's fields, to change some and [`build`](NeuralConfigBuilder::build)
    /// again.
    pub fn to_builder(&self) -> NeuralConfigBuilder {
        NeuralConfigBuilder {
            repr: self.repr,
            u_channels: self.u_channels,
            dir_channels: self.dir_channels,
            dir_resolution: self.dir_resolution,
            hidden: self.hidden.clone(),
            output_relu: self.output == Output::Relu,
            output_softplus: self.output == Output::Softplus,
            parallax: self.parallax,
            pole_blend: self.pole_blend,
        }
    }

    /// `triple-plane` or `neumip`.
    pub fn repr(&self) -> Repr {
        self.repr
    }
    /// Channels of the positional plane.
    pub fn u_channels(&self) -> usize {
        self.u_channels
    }
    /// Channels of each direction plane.
    pub fn dir_channels(&self) -> usize {
        self.dir_channels
    }
    /// Side of the direction planes, texels.
    pub fn dir_resolution(&self) -> u32 {
        self.dir_resolution
    }
    /// Hidden layer widths.
    pub fn hidden(&self) -> &[usize] {
        &self.hidden
    }
    /// What the output layer applies.
    pub fn output(&self) -> Output {
        self.output
    }
    /// Whether f_U's channel 0 is a parallax height ([`NeuralConfigBuilder::parallax`]).
    pub fn parallax(&self) -> bool {
        self.parallax
    }
    /// Whether f_D is blended toward its ring mean at the pole ([`pole`]).
    pub fn pole_blend(&self) -> bool {
        self.pole_blend
    }

    /// MLP input width.
    pub fn mlp_inputs(&self) -> usize {
        match self.repr {
            Repr::TriplePlane => self.u_channels + 2 * self.dir_channels,
            _ => self.u_channels + 4,
        }
    }

    /// MLP widths, input first.
    pub fn widths(&self) -> Vec<usize> {
        let mut w = vec![self.mlp_inputs()];
        w.extend(&self.hidden);
        w.push(3);
        w
    }
}

/// A trained (or training) neural BTF.
#[derive(Clone, Debug, PartialEq)]
pub struct NeuralModel {
    /// The configuration.
    pub(crate) config: NeuralConfig,
    /// f_U: example width x height x u_channels.
    pub(crate) plane_u: FeaturePlane,
    /// f_H (Triple Plane only).
    pub(crate) plane_h: Option<FeaturePlane>,
    /// f_D (Triple Plane only).
    pub(crate) plane_d: Option<FeaturePlane>,
    /// The MLP.
    pub(crate) mlp: Mlp,
    /// R, f_D's ring means ([`pole::ring_table`]), when the configuration blends toward them;
    /// derived from f_D, rebuilt whenever it changes ([`NeuralModel::refresh_ring`]).
    pub(crate) ring_d: Option<FeaturePlane>,
}

/// Plane coordinates (or raw inputs) of a (view, light) pair, precomputable per measured pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionCode {
    /// Concentric-map coordinates of h (Triple Plane) or (view.x, view.y) (NeuMIP-like).
    pub a: Vec2,
    /// Concentric-map coordinates of d (Triple Plane) or (light.x, light.y) (NeuMIP-like).
    pub b: Vec2,
    /// The pole blend ([`pole`]): (w, |d.xy|), the ring weight and d's ring coordinate; w = 0
    /// without the blend.
    pub ring: Vec2,
}

/// The tiled example plane: the default positional source.
pub struct TiledPlane<'a>(pub &'a FeaturePlane);

impl PositionalFeatures for TiledPlane<'_> {
    fn channels(&self) -> usize {
        self.0.channels()
    }
    #[inline]
    fn fetch(&self, pos: PlanePoint, _footprint: f32, out: &mut [f32]) {
        self.0.fetch(&self.0.taps(pos.frac, Addressing::Wrap), out)
    }
    fn tiled_plane(&self) -> Option<&FeaturePlane> {
        Some(self.0)
    }
}

/// Taps of one block, kept for the backward pass.
#[derive(Clone, Debug)]
pub(crate) struct BlockTaps {
    /// f_U at the (parallax-moved) position whose features feed the MLP.
    pub(crate) u: [Taps; LANES],
    /// f_U at the unmoved position, where the parallax height (channel 0) is read.
    pub(crate) z: [Taps; LANES],
    /// Parallax slope of each lane's view ([`parallax_slope`]; zero where the height is clamped).
    pub(crate) slope: [Vec2; LANES],
    pub(crate) h: [Taps; LANES],
    pub(crate) d: [Taps; LANES],
    /// Taps in the ring table R and the ring weight w of each lane (w = 0: no blend).
    pub(crate) ring: [Taps; LANES],
    pub(crate) ring_w: [f32; LANES],
}

impl Default for BlockTaps {
    fn default() -> Self {
        let t = Taps { offsets: [0; 4], weights: [0.0; 4] };
        Self {
            u: [t; LANES],
            z: [t; LANES],
            slope: [Vec2::ZERO; LANES],
            h: [t; LANES],
            d: [t; LANES],
            ring: [t; LANES],
            ring_w: [0.0; LANES],
        }
    }
}

/// Which encoder fills the MLP inputs of a block of [`LANES`] queries in a batch: the
/// AVX-512 one (`simd.rs`), its AVX2 twin (`simd_avx2.rs`), or the scalar one (the reference
/// and the fallback). The SIMD encoders' inputs agree with the scalar one's within
/// `simd::ENCODER_TOLERANCE`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockEncoder {
    /// AVX-512F and FMA: 16 queries per zmm register.
    Avx512,
    /// AVX2 and FMA: 16 queries in pairs of ymm registers.
    Avx2,
    /// One query at a time.
    Scalar,
}

impl BlockEncoder {
    /// The best encoder this CPU runs.
    pub fn detect() -> Self {
        [BlockEncoder::Avx512, BlockEncoder::Avx2]
            .into_iter()
            .find(|e| e.is_supported())
            .unwrap_or(BlockEncoder::Scalar)
    }

    /// Whether this CPU has the encoder's instructions.
    pub fn is_supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            BlockEncoder::Avx512 => simd::supported(),
            #[cfg(target_arch = "x86_64")]
            BlockEncoder::Avx2 => simd_avx2::supported(),
            #[cfg(not(target_arch = "x86_64"))]
            BlockEncoder::Avx512 | BlockEncoder::Avx2 => false,
            BlockEncoder::Scalar => true,
        }
    }
}

impl NeuralModel {
    /// A model from its parts (what a file holds), checked against `config`
    /// ([`validate`](Self::validate)).
    pub fn from_parts(
        config: NeuralConfig,
        plane_u: FeaturePlane,
        plane_h: Option<FeaturePlane>,
        plane_d: Option<FeaturePlane>,
        mlp: Mlp,
    ) -> Result<Self> {
        let mut m = Self { config, plane_u, plane_h, plane_d, mlp, ring_d: None };
        m.validate()?;
        m.refresh_ring();
        Ok(m)
    }

    /// The configuration.
    pub fn config(&self) -> &NeuralConfig {
        &self.config
    }
    /// f_U: example width x height x u_channels.
    pub fn plane_u(&self) -> &FeaturePlane {
        &self.plane_u
    }
    /// f_H (Triple Plane only).
    pub fn plane_h(&self) -> Option<&FeaturePlane> {
        self.plane_h.as_ref()
    }
    /// f_D (Triple Plane only).
    pub fn plane_d(&self) -> Option<&FeaturePlane> {
        self.plane_d.as_ref()
    }
    /// The MLP.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }
    /// R, f_D's ring means, when the configuration blends toward them ([`pole`]).
    pub fn ring_d(&self) -> Option<&FeaturePlane> {
        self.ring_d.as_ref()
    }

    /// Rebuilds R from f_D ([`pole::ring_table`]); call after changing f_D's values (the
    /// constructors and the trainer do).
    pub fn refresh_ring(&mut self) {
        self.refresh_ring_with(None);
    }

    /// [`Self::refresh_ring`] through the ring points' taps where given and they fit f_D's
    /// shape ([`pole::RingTaps`]: a trainer keeps them), found afresh otherwise.
    pub fn refresh_ring_with(&mut self, taps: Option<&pole::RingTaps>) {
        self.ring_d = match (&self.plane_d, self.config.pole_blend) {
            (Some(pd), true) => Some(match taps {
                Some(t) if t.fits(pd) => pole::ring_table_with(pd, t),
                _ => pole::ring_table(pd),
            }),
            _ => None,
        };
    }

    /// The trained feature planes: f_U, then f_H and f_D where the representation has them
    /// (not the ring table R, which is derived).
    fn planes(&self) -> impl Iterator<Item = &FeaturePlane> {
        [Some(&self.plane_u), self.plane_h.as_ref(), self.plane_d.as_ref()].into_iter().flatten()
    }

    /// Changes the values of the model's feature planes in place, one call of `f` per plane
    /// (f_U, then f_H and f_D where the representation has them); their shapes stay, and what
    /// is derived from them (the ring table R) is rebuilt after.
    pub fn edit_plane_values(&mut self, mut f: impl FnMut(&mut [f32])) {
        for p in [Some(&mut self.plane_u), self.plane_h.as_mut(), self.plane_d.as_mut()].into_iter().flatten() {
            f(p.data_mut());
        }
        self.refresh_ring();
    }

    /// This model with its feature planes in binary16 ([`FeaturePlane::to_f16`]: f_U, f_H, f_D
    /// and the ring table R, which stays the f32 f_D's ring means rounded, as the GPU's f16
    /// planes hold it): the CPU twin of `btf_gpu::PlanePrecision::F16`, what f16 planes cost
    /// in accuracy (`btf eval --planes f16`) and gain in speed (`btf bench`: the block encoders
    /// read 16 bytes per 8-channel texel). The MLP stays f32 ([`Int8Neural`] over this model
    /// for both). Errors on a plane value beyond f16's range (|x| > 65504).
    pub fn with_f16_planes(&self) -> Result<Self> {
        let half = |p: &Option<FeaturePlane>| p.as_ref().map(FeaturePlane::to_f16).transpose();
        Ok(Self {
            config: self.config.clone(),
            plane_u: self.plane_u.to_f16()?,
            plane_h: half(&self.plane_h)?,
            plane_d: half(&self.plane_d)?,
            mlp: self.mlp.clone(),
            ring_d: half(&self.ring_d)?,
        })
    }

    /// Whether the feature planes are held in binary16 ([`NeuralModel::with_f16_planes`]).
    pub fn has_f16_planes(&self) -> bool {
        self.plane_u.f16_bits().is_some()
    }

    /// The values of f_U, to change in place.
    pub fn plane_u_values_mut(&mut self) -> &mut [f32] {
        self.plane_u.data_mut()
    }

    /// Sets the MLP's parameters (the flat order of [`Mlp::params`]). Errors on a wrong length.
    pub fn set_mlp_params(&mut self, p: &[f32]) -> Result<()> {
        self.mlp.set_params(p)
    }

    /// A freshly initialised model for an example of `width` x `height` texels: planes with
    /// small seeded noise (N(0, 0.1^2)), He-uniform MLP, output biases at `mean_rgb`.
    pub fn new(config: NeuralConfig, width: u32, height: u32, mean_rgb: Vec3, seed: u64) -> Result<Self> {
        let mut rng = crate::rng::Rng::new(seed ^ 0xB7F);
        let mut noise_plane = |w: u32, h: u32, c: usize| -> Result<FeaturePlane> {
            let mut p = FeaturePlane::zeros(w, h, c)?;
            p.data_mut().iter_mut().for_each(|v| *v = 0.1 * rng.normal());
            Ok(p)
        };
        let plane_u = noise_plane(width, height, config.u_channels)?;
        let (plane_h, plane_d) = if config.repr == Repr::TriplePlane {
            let r = config.dir_resolution;
            (Some(noise_plane(r, r, config.dir_channels)?), Some(noise_plane(r, r, config.dir_channels)?))
        } else {
            (None, None)
        };
        let bias = match config.output {
            // The output starts at the mean: the softplus's inverse of it.
            Output::Softplus => mean_rgb.to_array().map(|m| {
                let m = m.max(1e-4);
                m + (-(-m).exp_m1()).ln()
            }),
            _ => mean_rgb.to_array(),
        };
        let mlp = Mlp::new(&config.widths(), config.output, &bias, seed)?;
        let mut m = Self { config, plane_u, plane_h, plane_d, mlp, ring_d: None };
        m.refresh_ring();
        Ok(m)
    }

    /// Checks that planes and MLP agree with the configuration and hold finite values.
    pub fn validate(&self) -> Result<()> {
        self.mlp.validate()?;
        if self.mlp.widths() != self.config.widths() {
            return Err(Error::ShapeMismatch(format!(
                "MLP widths {:?} do not match the configuration {:?}",
                self.mlp.widths(),
                self.config.widths()
            )));
        }
        if self.mlp.output() != self.config.output {
            return Err(Error::ShapeMismatch(format!(
                "the MLP's output activation {:?} differs from the configuration's {:?}",
                self.mlp.output(),
                self.config.output
            )));
        }
        if self.plane_u.channels() != self.config.u_channels {
            return Err(Error::ShapeMismatch("positional plane channels differ from the configuration".into()));
        }
        if self.config.repr == Repr::TriplePlane {
            for (name, p) in [("f_H", &self.plane_h), ("f_D", &self.plane_d)] {
                let p = p.as_ref().ok_or_else(|| Error::ShapeMismatch(format!("{name} is missing")))?;
                if p.channels() != self.config.dir_channels
                    || p.width() != self.config.dir_resolution
                    || p.height() != self.config.dir_resolution
                {
                    return Err(Error::ShapeMismatch(format!("{name} shape differs from the configuration")));
                }
            }
        }
        for (name, p) in [("f_U", Some(&self.plane_u)), ("f_H", self.plane_h.as_ref()), ("f_D", self.plane_d.as_ref())]
        {
            if let Some((i, v)) = p.and_then(|p| crate::num::first_non_finite(p.data().iter().copied())) {
                return Err(Error::NonFinite { what: format!("{name} value {i}"), value: v });
            }
        }
        Ok(())
    }

    /// The direction code of a (view, light) pair.
    #[inline]
    pub fn direction_code(&self, view: crate::Direction, light: crate::Direction) -> DirectionCode {
        match self.config.repr {
            Repr::TriplePlane => {
                let hd = half_diff(view, light);
                let ring = if self.config.pole_blend {
                    let w = pole::ring_weight(hd.half, pole::pole_blend_sin(self.config.dir_resolution));
                    Vec2::new(w, pole::ring_coord(hd.diff).x)
                } else {
                    Vec2::ZERO
                };
                DirectionCode { a: hemisphere_to_plane(hd.half), b: hemisphere_to_plane(hd.diff), ring }
            }
            _ => DirectionCode { a: view.vec().truncate(), b: light.vec().truncate(), ring: Vec2::ZERO },
        }
    }

    /// Fills the input rows of lane `l` from the positional features already in `u` and a
    /// direction code; records the direction taps for training.
    #[inline]
    fn encode_directions(&self, l: usize, code: DirectionCode, acts: &mut Activations, taps: &mut BlockTaps) {
        let cu = self.config.u_channels;
        let input = acts.input_mut();
        match (&self.plane_h, &self.plane_d) {
            (Some(ph), Some(pd)) => {
                let cd = self.config.dir_channels;
                let mut f = [0.0f32; super::plane::MAX_CHANNELS];
                taps.h[l] = ph.taps(code.a, Addressing::Clamp);
                ph.fetch(&taps.h[l], &mut f);
                for c in 0..cd {
                    input[cu + c][l] = f[c];
                }
                taps.d[l] = pd.taps(code.b, Addressing::Clamp);
                pd.fetch(&taps.d[l], &mut f);
                taps.ring_w[l] = 0.0;
                if let Some(r) = self.ring_d.as_ref().filter(|_| code.ring.x > 0.0) {
                    taps.ring[l] = r.taps(Vec2::new(code.ring.y, 0.5), Addressing::Clamp);
                    taps.ring_w[l] = code.ring.x;
                    pole::blend_ring(r, &taps.ring[l], code.ring.x, &mut f[..cd]);
                }
                for c in 0..cd {
                    input[cu + cd + c][l] = f[c];
                }
            }
            _ => {
                let raw = [code.a.x, code.a.y, code.b.x, code.b.y];
                for (c, v) in raw.iter().enumerate() {
                    input[cu + c][l] = *v;
                }
            }
        }
    }

    /// The MLP's positional inputs of query `q` from `source` into `out[..u_channels]`: the
    /// features at the query position or, with a parallax offset, at that position moved by
    /// the height found there (channel 0) along the view.
    #[inline]
    pub fn positional_features(&self, source: &dyn PositionalFeatures, q: &Query, out: &mut [f32]) {
        source.fetch(q.pos, q.footprint, out);
        if self.config.parallax {
            let shift = parallax_shift(out[0], parallax_slope(q.view), &self.plane_u);
            source.fetch(q.pos.offset(shift), q.footprint, out);
        }
    }

    /// Evaluates `queries` with positional features from `source`, multi-threaded.
    pub fn eval_batch_with(&self, source: &dyn PositionalFeatures, queries: &[Query], out: &mut [Vec3]) {
        let kernel = Kernel::detect();
        self.eval_blocks(source, queries, out, &|acts| self.mlp.forward(kernel, acts));
    }

    /// Evaluates `queries` block by block ([`LANES`] at a time, multi-threaded): the encoder
    /// fills each block's MLP input, `forward` fills its output rows.
    fn eval_blocks(
        &self,
        source: &dyn PositionalFeatures,
        queries: &[Query],
        out: &mut [Vec3],
        forward: &(dyn Fn(&mut Activations) + Sync),
    ) {
        assert_eq!(queries.len(), out.len(), "eval_batch: one output per query");
        assert_eq!(source.channels(), self.config.u_channels, "positional source channel count");
        const CHUNK: usize = 64 * LANES;
        let encoder = BlockEncoder::detect();
        queries.par_chunks(CHUNK).zip(out.par_chunks_mut(CHUNK)).for_each_init(
            || (Activations::new(&self.mlp), BlockTaps::default()),
            |(acts, taps), (qs, os)| {
                for (qb, ob) in qs.chunks(LANES).zip(os.chunks_mut(LANES)) {
                    self.fill_block_with(encoder, source, qb, acts, taps);
                    forward(acts);
                    let o = acts.output();
                    for (l, dst) in ob.iter_mut().enumerate() {
                        *dst = Vec3::new(o[0][l], o[1][l], o[2][l]);
                    }
                }
            },
        );
    }

    /// The MLP input rows of one block (1..=[`LANES`] queries, a short block repeating its
    /// last) by `encoder`.
    ///
    /// # Panics
    /// If this CPU lacks the encoder's instructions (take it from [`BlockEncoder::detect`]).
    fn fill_block_with(
        &self,
        encoder: BlockEncoder,
        source: &dyn PositionalFeatures,
        qs: &[Query],
        acts: &mut Activations,
        taps: &mut BlockTaps,
    ) {
        assert!(encoder.is_supported(), "block encoder {encoder:?} needs instructions this CPU lacks");
        match encoder {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked AVX-512F, FMA and F16C.
            BlockEncoder::Avx512 => unsafe { simd::fill_block(self, source, qs, acts) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the assertion above checked AVX2, FMA and F16C.
            BlockEncoder::Avx2 => unsafe { simd_avx2::fill_block(self, source, qs, acts) },
            _ => self.fill_block(source, qs, acts, taps),
        }
    }

    /// The MLP input rows of one block.
    fn fill_block(&self, source: &dyn PositionalFeatures, qs: &[Query], acts: &mut Activations, taps: &mut BlockTaps) {
        let cu = self.config.u_channels;
        let mut f = [0.0f32; super::plane::MAX_CHANNELS];
        for l in 0..LANES {
            // Short blocks repeat their last query; the extra lanes are not read back.
            let q = &qs[l.min(qs.len() - 1)];
            self.positional_features(source, q, &mut f);
            let input = acts.input_mut();
            for c in 0..cu {
                input[c][l] = f[c];
            }
            let code = self.direction_code(q.view, q.light);
            self.encode_directions(l, code, acts, taps);
        }
    }

    /// One query, scalar path (tests, the GPU twin's reference).
    pub fn eval_one(&self, q: &Query) -> Vec3 {
        let o = self.mlp.eval_one(&self.mlp_input(q));
        Vec3::new(o[0], o[1], o[2])
    }

    /// The MLP's input for one query (f_U, then f_H and f_D or the raw directions), scalar path.
    pub fn mlp_input(&self, q: &Query) -> Vec<f32> {
        let mut input = vec![0.0f32; self.config.mlp_inputs()];
        self.positional_features(&TiledPlane(&self.plane_u), q, &mut input);
        let code = self.direction_code(q.view, q.light);
        let cu = self.config.u_channels;
        match (&self.plane_h, &self.plane_d) {
            (Some(ph), Some(pd)) => {
                let cd = self.config.dir_channels;
                ph.fetch(&ph.taps(code.a, Addressing::Clamp), &mut input[cu..cu + cd]);
                pd.fetch(&pd.taps(code.b, Addressing::Clamp), &mut input[cu + cd..cu + 2 * cd]);
                if let Some(r) = self.ring_d.as_ref().filter(|_| code.ring.x > 0.0) {
                    let t = r.taps(Vec2::new(code.ring.y, 0.5), Addressing::Clamp);
                    pole::blend_ring(r, &t, code.ring.x, &mut input[cu + cd..cu + 2 * cd]);
                }
            }
            _ => input[cu..cu + 4].copy_from_slice(&[code.a.x, code.a.y, code.b.x, code.b.y]),
        }
        input
    }
}

/// Queries the int8 MLP's activation scales are calibrated on ([`NeuralModel::int8_mlp`]).
pub const INT8_CALIBRATION_QUERIES: usize = 8192;

impl NeuralModel {
    /// The MLP in 8 bits, its activation scales calibrated on this model's own MLP inputs at
    /// [`INT8_CALIBRATION_QUERIES`] seeded queries: positions uniform over the example, lights
    /// uniform in solid angle up to 80 degrees, views either uniform the same way or (every
    /// second query) within 5 degrees of the light's mirror direction, where highlights put the
    /// largest activations. Deterministic: the CPU kernels and the GPU get the same codes.
    pub fn int8_mlp(&self) -> QuantizedMlp {
        let mut rng = crate::rng::Rng::new(0x1178_ca1b);
        let mut queries = Vec::with_capacity(INT8_CALIBRATION_QUERIES);
        for k in 0..INT8_CALIBRATION_QUERIES {
            let (tl, pl) = rng.cone(80f32.to_radians());
            let (tv, pv) = if k % 2 == 0 {
                rng.cone(80f32.to_radians())
            } else {
                // Within 5 degrees of the mirror direction (theta_l, phi_l + pi).
                let (d, a) = rng.cone(5f32.to_radians());
                ((tl + d * a.cos()).clamp(0.0, 1.45), pl + std::f32::consts::PI + d * a.sin())
            };
            let (Ok(l), Ok(v)) = (crate::Direction::from_spherical(tl, pl), crate::Direction::from_spherical(tv, pv))
            else {
                continue;
            };
            queries.push(Query::new(PlanePoint::from_uv(Vec2::new(rng.f32(), rng.f32())), v, l));
        }
        let inputs: Vec<Vec<f32>> = queries.iter().map(|q| self.mlp_input(q)).collect();
        QuantizedMlp::calibrated(&self.mlp, &inputs)
    }
}

/// A neural model evaluated with its MLP in 8-bit integers ([`QuantizedMlp`]; planes and
/// encodings as the f32 model): what the int8 path costs in accuracy (`btf eval --mlp int8`)
/// and how fast it runs (`btf bench`). Blocks of [`LANES`] queries through the best
/// [`Int8Kernel`] this CPU has (every kernel gives the scalar reference's bits).
pub struct Int8Neural<'a> {
    model: &'a NeuralModel,
    mlp: QuantizedMlp,
    kernel: Int8Kernel,
}

impl<'a> Int8Neural<'a> {
    /// `model` with its MLP quantized.
    pub fn new(model: &'a NeuralModel) -> Self {
        Self::with_kernel(model, Int8Kernel::detect())
    }

    /// `model` with its MLP quantized, evaluated with `kernel`.
    ///
    /// # Panics
    /// If this CPU lacks `kernel`'s instructions.
    pub fn with_kernel(model: &'a NeuralModel, kernel: Int8Kernel) -> Self {
        assert!(kernel.is_supported(), "int8 kernel {kernel:?} needs instructions this CPU lacks");
        Self { model, mlp: model.int8_mlp(), kernel }
    }

    /// The kernel that runs.
    pub fn kernel(&self) -> Int8Kernel {
        self.kernel
    }

    /// One query through the scalar reference.
    pub fn eval_one(&self, q: &Query) -> Vec3 {
        let y = self.mlp.eval_one(&self.model.mlp_input(q));
        Vec3::new(y[0], y[1], y[2])
    }
}

impl BtfModel for Int8Neural<'_> {
    fn eval_batch(&self, queries: &[Query], out: &mut [Vec3]) {
        let m = self.model;
        m.eval_blocks(&TiledPlane(&m.plane_u), queries, out, &|acts| self.mlp.forward(self.kernel, acts));
    }
    fn stored_bytes(&self) -> u64 {
        self.model.stored_bytes() - 4 * self.model.mlp.param_count() as u64 + self.mlp.bytes() as u64
    }
    fn parameters(&self) -> u64 {
        self.model.parameters()
    }
    fn repr(&self) -> Repr {
        self.model.repr()
    }
    fn macs_per_query(&self) -> usize {
        self.model.macs_per_query()
    }
}

/// A neural model evaluated with its MLP in binary16 ([`HalfMlp`], an emulation on the CPU:
/// the reference of the GPU's `SHADER_F16` path and what it costs in accuracy, `btf eval --mlp
/// f16`; not a fast path). Planes and encodings as the f32 model.
pub struct HalfNeural<'a> {
    model: &'a NeuralModel,
    mlp: HalfMlp,
}

impl<'a> HalfNeural<'a> {
    /// `model` with its MLP in f16. Errors when a parameter is beyond f16's range.
    pub fn new(model: &'a NeuralModel) -> Result<Self> {
        Ok(Self { model, mlp: HalfMlp::new(&model.mlp)? })
    }

    /// The MLP in f16.
    pub fn mlp(&self) -> &HalfMlp {
        &self.mlp
    }
}

impl BtfModel for HalfNeural<'_> {
    fn eval_batch(&self, queries: &[Query], out: &mut [Vec3]) {
        let m = self.model;
        m.eval_blocks(&TiledPlane(&m.plane_u), queries, out, &|acts| self.mlp.forward(acts));
    }
    fn stored_bytes(&self) -> u64 {
        self.model.stored_bytes() - 4 * self.model.mlp.param_count() as u64 + self.mlp.bytes() as u64
    }
    fn parameters(&self) -> u64 {
        self.model.parameters()
    }
    fn repr(&self) -> Repr {
        self.model.repr()
    }
    fn macs_per_query(&self) -> usize {
        self.model.macs_per_query()
    }
}

impl BtfModel for NeuralModel {
    fn eval_batch(&self, queries: &[Query], out: &mut [Vec3]) {
        self.eval_batch_with(&TiledPlane(&self.plane_u), queries, out)
    }
    fn stored_bytes(&self) -> u64 {
        let planes: usize = self.planes().map(|p| p.data().len() * p.bytes_per_value()).sum();
        (planes + 4 * self.mlp.param_count()) as u64
    }
    fn parameters(&self) -> u64 {
        (self.planes().map(|p| p.data().len()).sum::<usize>() + self.mlp.param_count()) as u64
    }
    fn repr(&self) -> Repr {
        self.config.repr
    }
    fn macs_per_query(&self) -> usize {
        self.mlp.macs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Direction;

    /// Batched (blocked, FMA) and scalar evaluation agree within float rounding through four
    /// layers: 1e-4 absolute on outputs of order 0.1-1.
    const BATCH_VS_SCALAR: f32 = 1e-4;

    /// `n` seeded queries: views and lights up to 1.5 rad, positions across three example widths.
    fn random_queries(rng: &mut crate::rng::Rng, n: usize) -> Vec<Query> {
        (0..n)
            .map(|_| {
                let v = Direction::from_spherical(rng.f32() * 1.5, rng.f32() * 6.0).unwrap();
                let l = Direction::from_spherical(rng.f32() * 1.5, rng.f32() * 6.0).unwrap();
                Query::new(PlanePoint::from_uv(Vec2::new(rng.f32() * 3.0 - 1.0, rng.f32())), v, l)
            })
            .collect()
    }

    #[test]
    fn batch_matches_scalar_for_both_reprs() {
        for cfg in [NeuralConfig::triple_plane(), NeuralConfig::neumip()] {
            let m = NeuralModel::new(cfg, 8, 6, Vec3::splat(0.3), 4).unwrap();
            let mut rng = crate::rng::Rng::new(2);
            let qs = random_queries(&mut rng, 37);
            let mut out = vec![Vec3::ZERO; qs.len()];
            m.eval_batch(&qs, &mut out);
            for (q, o) in qs.iter().zip(&out) {
                let s = m.eval_one(q);
                assert!((s - *o).abs().max_element() < BATCH_VS_SCALAR, "{:?}: {s} vs {o}", m.config.repr);
            }
        }
    }

    /// The int8 model's blocked batch (the block encoder and the best int8 kernel here) against
    /// its scalar reference per query. The kernels give the reference's bits on the same inputs
    /// (`int8::tests`); the block encoder's inputs differ by up to `simd::ENCODER_TOLERANCE`,
    /// which moves outputs by as much (BATCH_VS_SCALAR) except where an input sits on a
    /// rounding boundary between two codes: one code step of one input moves an output by up
    /// to max |W| max |x| / 127 per layer (~0.01 for these N(0, 1) planes), so a few outputs
    /// may differ by that much, and the RMS stays at the encoder's level.
    #[test]
    fn int8_batch_matches_its_scalar_reference() {
        for cfg in [NeuralConfig::triple_plane(), NeuralConfig::neumip()] {
            let mut m = NeuralModel::new(cfg, 8, 6, Vec3::splat(0.3), 4).unwrap();
            let mut rng = crate::rng::Rng::new(5);
            m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
            let qs = random_queries(&mut rng, 400);
            let q8 = Int8Neural::new(&m);
            let mut out = vec![Vec3::ZERO; qs.len()];
            q8.eval_batch(&qs, &mut out);
            let (mut sq, mut far) = (0.0f64, 0);
            for (q, o) in qs.iter().zip(&out) {
                let e = (q8.eval_one(q) - *o).abs().max_element();
                assert!(e < 0.05, "{:?} {:?}: {e}", m.config.repr, q8.kernel());
                far += usize::from(e > BATCH_VS_SCALAR);
                sq += (e as f64).powi(2);
            }
            let rms = (sq / qs.len() as f64).sqrt();
            assert!(far * 20 <= qs.len() && rms < 5e-3, "{far} of {} beyond {BATCH_VS_SCALAR}, RMS {rms}", qs.len());
        }
    }

    /// Outputs of one texel for the mirror pairs of one ring agree to within the f32 rounding of
    /// the pole rule's d (a few 1e-7), times the plane's slope (32 texels per unit, N(0, 1)
    /// texels: up to ~4 per texel) and the random network's gain: 1e-4 absolute (measured 1.6e-5).
    const MIRROR_RING_SPREAD: f32 = 1e-4;

    /// Where the Triple Plane cannot follow the data, recorded: at the pole (exact mirror pairs)
    /// its inputs do not depend on the pair's azimuth, so every mirror pair of a ring gets one
    /// image (the measured ones differ: glints face the light; see docs/BENCHMARKS.md, the
    /// leather's ceiling). NeuMIP-like, fed raw directions, keeps the azimuth.
    #[test]
    fn mirror_pairs_of_a_ring_look_alike_to_the_triple_plane() {
        let ring: Vec<(Direction, Direction)> = (0..24)
            .map(|k| {
                let phi = k as f32 * std::f32::consts::TAU / 24.0;
                let v = Direction::from_spherical(75f32.to_radians(), phi).unwrap();
                (v, Direction::from_spherical(75f32.to_radians(), phi + std::f32::consts::PI).unwrap())
            })
            .collect();
        let eval = |m: &NeuralModel| -> Vec<Vec3> {
            let p = PlanePoint::from_uv(Vec2::new(0.3, 0.6));
            ring.iter().map(|&(v, l)| m.eval_one(&Query::new(p, v, l))).collect()
        };
        let spread = |o: &[Vec3]| o.iter().map(|x| (*x - o[0]).abs().max_element()).fold(0.0f32, f32::max);
        let mut tp = NeuralModel::new(NeuralConfig::triple_plane(), 8, 8, Vec3::splat(0.3), 4).unwrap();
        let mut np = NeuralModel::new(NeuralConfig::neumip(), 8, 8, Vec3::splat(0.3), 4).unwrap();
        let mut rng = crate::rng::Rng::new(3);
        for m in [&mut tp, &mut np] {
            m.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
        }
        let (tp_spread, np_spread) = (spread(&eval(&tp)), spread(&eval(&np)));
        assert!(tp_spread <= MIRROR_RING_SPREAD, "Triple Plane spread {tp_spread}");
        assert!(np_spread > 100.0 * MIRROR_RING_SPREAD, "NeuMIP-like spread {np_spread}");
    }

    /// A model file's heights are finite but may be absurd (1e30, f32::MAX): the second fetch
    /// moves only as far as [`PARALLAX_MAX_HEIGHT`] moves it, even at far cells (no overflow
    /// of the plane point's cell).
    #[test]
    fn absurd_parallax_heights_are_bounded() {
        /// Features whose channel 0 is a fixed height; records where it was fetched.
        struct Height(f32, std::sync::Mutex<Vec<PlanePoint>>);
        impl PositionalFeatures for Height {
            fn channels(&self) -> usize {
                8
            }
            fn fetch(&self, pos: PlanePoint, _footprint: f32, out: &mut [f32]) {
                self.1.lock().unwrap().push(pos);
                out[..8].fill(0.0);
                out[0] = self.0;
            }
        }
        let cfg = NeuralConfigBuilder { parallax: true, ..NeuralConfig::triple_plane().to_builder() }.build().unwrap();
        let m = NeuralModel::new(cfg, 8, 8, Vec3::splat(0.3), 4).unwrap();
        let view = Direction::from_spherical(1.5, 0.4).unwrap();
        let light = Direction::from_spherical(0.2, 2.0).unwrap();
        let far = i32::MAX - 1000;
        let q = Query::new(PlanePoint::new(glam::IVec2::new(far, -far), Vec2::new(0.3, 0.7)), view, light);
        let moved_to = |h: f32| {
            let source = Height(h, std::sync::Mutex::new(Vec::new()));
            let mut out = [0.0f32; 8];
            m.positional_features(&source, &q, &mut out);
            let fetched = source.1.into_inner().unwrap();
            assert_eq!(fetched.len(), 2, "one fetch for the height, one moved");
            fetched[1]
        };
        let bound = moved_to(PARALLAX_MAX_HEIGHT);
        assert_ne!(bound, q.pos, "the bound still moves the fetch");
        // At most 1,024 texels x the slope at the steepest view (1 / PARALLAX_MIN_COS) over 8.
        assert!((bound.to_f64() - q.pos.to_f64()).abs().max_element() <= 1024.0 * 4.0 / 8.0 + 1.0);
        for h in [1e30, f32::MAX] {
            assert_eq!(moved_to(h), bound, "height {h} is clamped");
            assert_eq!(moved_to(-h), moved_to(-PARALLAX_MAX_HEIGHT), "height {} is clamped", -h);
        }
    }
}
