//! The PCA-K baseline's layouts: its shape, its dispatch uniform and its packed buffer.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::model::pca::PcaModel;

use super::{GpuPlane, push_plane, push_values};

/// A [`PcaModel`]'s shape and where its data lies in the `planes` buffer (64 bytes). Must match
/// `GpuPca` in `shaders/pca.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuPca {
    /// Components per colour channel (K).
    pub k: u32,
    /// Measured view directions.
    pub n_views: u32,
    /// Measured light directions.
    pub n_lights: u32,
    /// Padding (0).
    pub pad0: u32,
    /// The coefficient plane (3 K channels, channel-major `c * K + k`), fetched wrapping.
    pub coeffs: GpuPlane,
    /// Index in `planes` of the mean ABRDF (`[pairs][3]`).
    pub mean_offset: u32,
    /// Index in `planes` of the basis ABRDFs (`[pairs][3][K]`).
    pub basis_offset: u32,
    /// Index in `planes` of the fitted flags (one per pair: 1.0 fitted, 0.0 held out).
    pub fitted_offset: u32,
    /// Index in `planes` of the view directions (x, y, z per direction).
    pub views_offset: u32,
    /// Index in `planes` of the light directions (x, y, z per direction).
    pub lights_offset: u32,
    /// Padding (0).
    pub pad1: u32,
    /// Padding (0).
    pub pad2: u32,
    /// Padding (0).
    pub pad3: u32,
}

/// The uniform of one dispatch of the PCA evaluator (80 bytes). Must match `GpuPcaParams` in
/// `shaders/pca.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuPcaParams {
    /// Queries in this dispatch; invocations past it return at once.
    pub n_queries: u32,
    /// Padding (0).
    pub pad0: u32,
    /// Padding (0).
    pub pad1: u32,
    /// Padding (0).
    pub pad2: u32,
    /// The model.
    pub pca: GpuPca,
}

/// A [`PcaModel`] packed into one f32 buffer (the PCA evaluator's `planes`).
#[derive(Clone, Debug, PartialEq)]
pub struct GpuPcaData {
    /// Shape and offsets.
    pub pca: GpuPca,
    /// The coefficient plane, then mean, basis, fitted flags, view and light directions.
    pub planes: Vec<f32>,
}

impl GpuPcaData {
    /// Packs `model`. Errors when the buffer would not be u32-addressable.
    pub fn from_model(model: &PcaModel) -> Result<Self> {
        model.validate()?;
        let k = model.k;
        let (nv, nl) = (model.views.len(), model.lights.len());
        let mut planes = Vec::new();
        let coeffs = push_plane(&mut planes, &model.coeffs)?;
        let flat_mean: Vec<f32> = model.mean.iter().flatten().copied().collect();
        let mean_offset = push_values(&mut planes, &flat_mean)?;
        let basis_offset = push_values(&mut planes, &model.basis)?;
        let fitted: Vec<f32> = model.fitted.iter().map(|&f| if f { 1.0 } else { 0.0 }).collect();
        let fitted_offset = push_values(&mut planes, &fitted)?;
        let xyz = |set: &crate::direction::DirectionSet| -> Vec<f32> {
            set.directions().iter().flat_map(|d| d.vec().to_array()).collect()
        };
        let views_offset = push_values(&mut planes, &xyz(&model.views))?;
        let lights_offset = push_values(&mut planes, &xyz(&model.lights))?;
        let pca = GpuPca {
            k: k as u32,
            n_views: nv as u32,
            n_lights: nl as u32,
            coeffs,
            mean_offset,
            basis_offset,
            fitted_offset,
            views_offset,
            lights_offset,
            ..GpuPca::default()
        };
        Ok(Self { pca, planes })
    }
}
