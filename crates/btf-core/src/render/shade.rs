//! The shading pass's rule (twin of `shaders/shade.wgsl`): radiance = BTF(query) x the light's
//! colour and scale, black below the horizon.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

use super::{GBufferTexel, Light, RenderSettings};
use crate::error::{Error, Result};
use crate::model::neural::{NeuralModel, TiledPlane};
use crate::model::{PositionalFeatures, Query};

/// The shading rule (twin of `shade_main` in `shaders/shade.wgsl`) for one pixel: black unless
/// [`GBufferTexel::lit`], else the model's BTF at the query (f_U from `source`) times the
/// light's colour and scale.
pub fn shade(model: &NeuralModel, source: &dyn PositionalFeatures, texel: &GBufferTexel, light: &Light) -> Vec3 {
    let mut out = [Vec3::ZERO];
    shade_batch(model, source, std::slice::from_ref(texel), light, &mut out);
    out[0]
}

/// [`shade`] for many pixels at once (multi-threaded through `eval_batch_with`). Panics when
/// `out` and `texels` differ in length or `source`'s channels differ from the model's f_U
/// ([`check_source`] says so without panicking).
pub fn shade_batch(
    model: &NeuralModel,
    source: &dyn PositionalFeatures,
    texels: &[GBufferTexel],
    light: &Light,
    out: &mut [Vec3],
) {
    shade_batch_with(&|q: &[Query], o: &mut [Vec3]| model.eval_batch_with(source, q, o), texels, light, out)
}

/// A batch of BTF queries answered into RGB (a model, or the material itself).
pub type EvalFn<'a> = dyn Fn(&[Query], &mut [Vec3]) + Sync + 'a;

/// [`shade_batch`] with any BTF: `eval` answers the lit pixels' queries.
pub fn shade_batch_with(eval: &EvalFn<'_>, texels: &[GBufferTexel], light: &Light, out: &mut [Vec3]) {
    assert_eq!(texels.len(), out.len(), "shade_batch: one output per texel");
    let lit: Vec<(usize, Query)> = texels.iter().enumerate().filter_map(|(i, t)| Some((i, t.query()?))).collect();
    let queries: Vec<Query> = lit.iter().map(|(_, q)| *q).collect();
    let mut rgb = vec![Vec3::ZERO; queries.len()];
    if !queries.is_empty() {
        eval(&queries, &mut rgb);
    }
    out.fill(Vec3::ZERO);
    let color = light.color();
    for ((i, _), v) in lit.iter().zip(rgb) {
        out[*i] = v * color * texels[*i].light_scale;
    }
}

/// Errors when `source`'s channel count differs from `model`'s f_U.
pub fn check_source(model: &NeuralModel, source: &dyn PositionalFeatures) -> Result<()> {
    if source.channels() != model.config.u_channels() {
        return Err(Error::ShapeMismatch(format!(
            "a {}-channel positional source for a model with {} positional channels",
            source.channels(),
            model.config.u_channels()
        )));
    }
    Ok(())
}

/// The model's own tiled f_U: the positional source of an unsynthesized render.
pub fn tiled(model: &NeuralModel) -> TiledPlane<'_> {
    TiledPlane(&model.plane_u)
}

/// The uniform of the shading and tonemap passes (32 bytes). Must match `GpuShadeParams` in
/// `shaders/shade.wgsl` and `shaders/tonemap.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuShadeParams {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Linear scale before the tonemap.
    pub exposure: f32,
    /// Padding (0).
    pub pad0: u32,
    /// The light's RGB irradiance or intensity, 0.
    pub color: [f32; 4],
}

impl GpuShadeParams {
    /// The uniform of `settings`.
    pub fn new(settings: &RenderSettings) -> Self {
        Self {
            width: settings.width,
            height: settings.height,
            exposure: settings.exposure,
            pad0: 0,
            color: settings.light.color().extend(0.0).to_array(),
        }
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::neural::NeuralConfig;
    use crate::render::gbuffer::SurfacePoint;
    use crate::render::gbuffer_texel;
    use glam::{Vec2, Vec4};

    #[test]
    fn sizes_are_what_the_docs_say() {
        assert_eq!(size_of::<GpuShadeParams>(), 32);
    }

    fn flat(normal: Vec3, tangent: Vec4) -> SurfacePoint {
        SurfacePoint { position: Vec3::ZERO, normal, tangent, uv: Vec2::new(0.25, 1.75) }
    }

    #[test]
    fn below_the_horizon_and_uncovered_are_black() {
        let m = NeuralModel::new(NeuralConfig::triple_plane(), 8, 8, Vec3::splat(0.4), 3).unwrap();
        let light = Light::Directional { towards: Vec3::Y, irradiance: Vec3::new(1.0, 2.0, 3.0) };
        let above = gbuffer_texel(&flat(Vec3::Y, Vec4::X), 0.0, Vec3::new(0.3, 1.0, 0.2), &light, 1.0);
        let below_view = gbuffer_texel(&flat(Vec3::Y, Vec4::X), 0.0, Vec3::new(0.3, -1.0, 0.2), &light, 1.0);
        let light_below = Light::Directional { towards: -Vec3::Y, irradiance: Vec3::ONE };
        let below_light = gbuffer_texel(&flat(Vec3::Y, Vec4::X), 0.0, Vec3::new(0.3, 1.0, 0.2), &light_below, 1.0);
        let src = tiled(&m);
        let lit = shade(&m, &src, &above, &light);
        let expected = m.eval_one(&above.query().unwrap()) * Vec3::new(1.0, 2.0, 3.0);
        assert!((lit - expected).abs().max_element() < 1e-4, "{lit} vs {expected}");
        assert!(lit.abs().max_element() > 0.0);
        for t in [below_view, below_light, GBufferTexel::UNCOVERED] {
            assert!(!t.lit());
            assert_eq!(shade(&m, &src, &t, &light), Vec3::ZERO);
        }
    }
}
