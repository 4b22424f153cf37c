//! Learned representations of a BTF: the Triple Plane model and its baselines.
//!
//! - [`neural::NeuralModel`] with [`Repr::TriplePlane`]: positional plane f_U (wraps),
//!   half-vector plane f_H and difference plane f_D (clamp), concatenated and recombined by an
//!   MLP (24 -> 32 -> 32 -> 32 -> 3 by default). The paper's representation.
//! - [`neural::NeuralModel`] with [`Repr::NeuMip`]: "NeuMIP-like", the paper's modified NeuMIP:
//!   positional plane only, the MLP fed the raw view and light (x, y).
//! - [`pca::PcaModel`]: per-texel ABRDF PCA with K components per channel (PCA-15 = 5 per
//!   channel in the paper's comparison).
//! - [`sh::ShModel`]: per texel and view, the light lobe in 3-band spherical harmonics
//!   (Kawasaki et al. 2005, the paper's third baseline).
//!
//! Every representation answers the same [`Query`] through [`BtfModel::eval_batch`]; positions
//! may come from a synthesis method through [`PositionalFeatures`] without changing the model.

pub mod file;
pub mod job;
pub mod mlp;
pub mod neural;
pub mod pca;
pub mod plane;
pub mod sh;
pub mod train;

use glam::Vec3;

use crate::direction::Direction;
use crate::position::PlanePoint;

/// One query: where on the (infinite) plane, from where it is seen, and where the light is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Query {
    /// Position in example units.
    pub pos: PlanePoint,
    /// Towards the camera.
    pub view: Direction,
    /// Towards the light.
    pub light: Direction,
    /// Size of the query's footprint in example units (0 = a point sample); synthesis methods
    /// use it to pick prefiltered data under minification.
    pub footprint: f32,
}

impl Query {
    /// A point query.
    pub fn new(pos: PlanePoint, view: Direction, light: Direction) -> Self {
        Self { pos, view, light, footprint: 0.0 }
    }
}

/// A source of positional features for a query position: the example plane tiled (the default),
/// or a dynamic synthesis method over it.
pub trait PositionalFeatures: Sync {
    /// Features per position.
    fn channels(&self) -> usize;
    /// Writes the features at `pos` (footprint in example units) into `out[..channels]`.
    fn fetch(&self, pos: PlanePoint, footprint: f32, out: &mut [f32]);
    /// The plane, where this source is a plane tiled over the infinite plane (the block
    /// encoder then fetches it 16 queries at a time).
    fn tiled_plane(&self) -> Option<&plane::FeaturePlane> {
        None
    }
}

/// Which representation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Repr {
    /// f_U, f_H, f_D and an MLP (the paper's).
    TriplePlane,
    /// f_U and an MLP fed raw view and light (x, y).
    #[serde(rename = "neumip")]
    #[cfg_attr(feature = "clap", value(name = "neumip"))]
    NeuMip,
    /// Per-texel ABRDF PCA (`--components` per channel).
    Pca,
    /// Per texel and view, the light lobe in 3-band spherical harmonics (27 coefficients).
    Sh,
}

impl Repr {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Repr::TriplePlane => "triple-plane",
            Repr::NeuMip => "neumip",
            Repr::Pca => "pca",
            Repr::Sh => "sh",
        }
    }
}

/// What every representation offers.
pub trait BtfModel: Sync {
    /// Evaluates `queries` into `out` (same length), multi-threaded.
    fn eval_batch(&self, queries: &[Query], out: &mut [Vec3]);
    /// Bytes of the parameters as the representation stores them (f32, unless a reduced
    /// precision says otherwise: int8 or f16 MLP weights, f16 planes).
    fn stored_bytes(&self) -> u64;
    /// Parameters (stored values), whatever their precision; `stored_bytes / 4` unless the
    /// representation says otherwise.
    fn parameters(&self) -> u64 {
        self.stored_bytes() / 4
    }
    /// The representation.
    fn repr(&self) -> Repr;
    /// Multiply-adds per query spent in dense layers (0 for PCA's dot products, which are
    /// reported as `K * 3`).
    fn macs_per_query(&self) -> usize;
}
