//! Procedural "measured-like" BTFs: a virtual gonioreflectometer over procedural heightfields.
//!
//! # What it models
//!
//! Each [`Material`] is a set of continuous fields over the infinite plane, in texel units:
//! a height h(p) (0 to a few texels of relief, [`Material::default_relief`]), a diffuse albedo,
//! a GGX roughness alpha, a specular F0 and, for fibres, a sheen weight. Every random choice is an
//! integer hash of lattice coordinates and the seed, so a seed gives the same material on every
//! machine. A [`ProceduralBtf`] "measures" a window [0, N)^2 of such a field the way a
//! gonioreflectometer with rectified images would: for texel (x, y), view v and light l it
//!
//! 1. marches the view ray that meets the reference plane z = 0 (the sample holder, the base of
//!    the relief) at p = (x + 0.5, y + 0.5) from above the relief down to its first hit q
//!    (parallax: tall features shift along the view azimuth; masking: valleys hide at grazing
//!    views), in half-texel steps with a bisection and secant refinement;
//! 2. takes the shading normal at q from the interpolated height gradient;
//! 3. marches from q towards the light until it clears the relief: self-shadowing that moves
//!    with the light, with a narrow penumbra (about 2 degrees of apparent light size) so that
//!    shadow edges do not alias;
//! 4. returns [albedo / pi + GGX specular (+ sheen)] x max(0, n.l) x visibility: the canonical
//!    quantity [`Quantity::ReflectanceCosine`], the radiance for a light of unit irradiance
//!    perpendicular to its beam.
//!
//! The patch is a window of the infinite field and, like a measured patch, is not periodic:
//! rays near its border see the field beyond it (the grids are precomputed with a margin that
//! covers every direction up to 80 degrees from the normal; [`ProceduralBtf::evaluate`] falls back
//! to evaluating the field itself anywhere else). [`GeneratorOptions::tileable`] makes the field
//! periodic instead, for tests of tiling that need a seamless example.
//!
//! # Why
//!
//! The measured databases this project targets (UBO2014, UBO2003) cannot be downloaded here, and
//! a synthesis method must be judged on data that shows what makes a BTF more than a texture of
//! BRDFs: parallax, masking and cast shadows that move with the light. An SVBRDF (albedo, normal
//! and roughness maps) would make every by-example method look better than it is on real data;
//! the tests of this module check that these data differ from any SVBRDF. The generator also
//! gives what no measurement can: the exact continuous ground truth at any position and any
//! pair of directions ([`ProceduralBtf::evaluate`]), and the height and albedo maps.
//!
//! # What it does not model
//!
//! No interreflection (deep grooves and carpet pile are darker than real ones), no subsurface
//! scattering or translucency (leather, fabric and paper look harder than they are), no fibre
//! scattering models beyond a sheen lobe, no spectral effects, no pixel footprint integration
//! (one ray per texel, like a pinhole camera with point sampling: grazing views alias a little
//! more than real images), and none of a real device's noise, registration error, HDR clipping or
//! light fall-off. Values are in "relative" units.
//!
//! # Rejected alternatives
//!
//! - An SVBRDF texture (normal map + BRDF parameters): cheap and smooth, but it has no parallax
//!   and no cast shadows, which are the effects the synthesis must survive.
//! - Horizon maps (precomputed per-texel horizon angles in a few azimuths): faster shadows, but
//!   they quantise the light azimuth and give no parallax; ray marching the one-texel grid is
//!   exact for the discretised surface and costs well under a microsecond a sample.
//! - Marching the analytic field directly: consistent at any resolution but about a hundred
//!   times slower; kept only as the fallback outside the precomputed window.
//! - Full path tracing (interreflection, subsurface): orders of magnitude slower and noisy; its
//!   missing effects are listed above instead.
//! - A tileable patch by default, the `rand` crate, or a `sin()` hash: measured patches are not
//!   tileable (seams are part of what tiling must face), and seeded integer hashing is
//!   deterministic across machines and portable to WGSL.
//! - Keeping each (texel, view)'s view-ray hit depth across a training run (4 bytes a cell, 97
//!   MB at 400^2 on UBO2014's dome; the hit follows from its depth without the march, the same
//!   bits): measured 2026-12-18 on Machine B, a kept depth saves less than a third of a sample
//!   (bricks 128^2: 455 against 643 ns; the shadow march and BRDF remain), a first draw costs
//!   more (the store), and five minutes of bricks at 400^2 on one thread took 1.07x the steps to
//!   the same validation PSNR (38.47 against 38.49 dB) at twice the resident memory: not kept.

mod materials;
mod noise;
mod shading;
#[cfg(test)]
mod tests;

use std::fmt;
use std::sync::Mutex;

use glam::{Vec2, Vec3};
use half::f16;
use rayon::prelude::*;

use crate::Progress;
use crate::direction::{Direction, DirectionSet};
use crate::error::{Error, Result};
use crate::image::Image;
use crate::samples::{BtfMeta, BtfSamples, Precision, Quantity, SampleIndex, SampleSource, SampleValues};

use materials::Field;
use shading::{Grid, OnDemand, Setup};

/// The largest patch side accepted, texels.
pub const MAX_SIZE: u32 = 4096;

/// The largest [`GeneratorOptions::relief_scale`] accepted (bounds the grid's padding and
/// therefore its memory: a 4096 carpet patch needs about 0.6 GiB of grids at 1x, 0.7 GiB at 4x).
pub const MAX_RELIEF_SCALE: f32 = 4.0;

/// The steepest direction (degrees from the normal) for which the precomputed grids hold every
/// lookup of a patch texel; steeper ones fall back to evaluating the field directly.
pub const GRID_MAX_THETA_DEG: f32 = 80.0;

/// A procedural material class, in the spirit of UBO2014's classes (plus bricks).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Material {
    /// Bumpy grain cells between creases; dark, moderately glossy.
    Leather,
    /// Tall rounded fibre tufts with deep gaps; rough, strong shadows, a little sheen.
    Carpet,
    /// A fine plain weave of two-tone threads; sheen.
    Fabric,
    /// Warped growth-ring stripes and pores; low relief, varnished.
    Wood,
    /// Rough fBm relief with grey mineral speckles.
    Stone,
    /// A printed flower-and-trellis motif on embossed paper.
    Wallpaper,
    /// Running-bond bricks with recessed mortar grooves: the strongly structured case that
    /// blending-based synthesis is known to break.
    Bricks,
}

impl Material {
    /// Every material, in a fixed order.
    pub const ALL: [Material; 7] = [
        Material::Leather,
        Material::Carpet,
        Material::Fabric,
        Material::Wood,
        Material::Stone,
        Material::Wallpaper,
        Material::Bricks,
    ];

    /// The lowercase name ("leather", ...), as accepted by [`Material::by_name`].
    pub fn name(self) -> &'static str {
        match self {
            Material::Leather => "leather",
            Material::Carpet => "carpet",
            Material::Fabric => "fabric",
            Material::Wood => "wood",
            Material::Stone => "stone",
            Material::Wallpaper => "wallpaper",
            Material::Bricks => "bricks",
        }
    }

    /// The material called `name` (case-insensitive). Errors with the list of known names.
    pub fn by_name(name: &str) -> Result<Material> {
        Material::ALL.into_iter().find(|m| m.name().eq_ignore_ascii_case(name.trim())).ok_or_else(|| {
            Error::UnknownName {
                kind: "material",
                name: name.to_string(),
                known: Material::ALL.map(Material::name).join(", "),
            }
        })
    }

    /// One sentence on what the material looks like.
    pub fn description(self) -> &'static str {
        match self {
            Material::Leather => "leather: dark bumpy grain cells between creases, moderately glossy",
            Material::Carpet => "carpet: tall rounded fibre tufts with deep gaps, rough, strong self-shadowing",
            Material::Fabric => "fabric: fine two-tone plain weave of threads passing over and under, with sheen",
            Material::Wood => "wood: warped growth-ring stripes and elongated pores, low relief, varnished",
            Material::Stone => "stone: rough fractal relief with dark and light mineral speckles",
            Material::Wallpaper => "wallpaper: printed flower-and-trellis motif on embossed paper",
            Material::Bricks => "bricks: running bond with recessed mortar grooves and tinted bevelled bricks",
        }
    }

    /// Whether the material has a regular, periodic layout (bricks, the weave, the wallpaper
    /// motif): the structure that blending-based synthesis is known to lose.
    pub fn is_structured(self) -> bool {
        matches!(self, Material::Bricks | Material::Fabric | Material::Wallpaper)
    }

    /// Peak-to-base height of the relief at relief scale 1, texels.
    pub fn default_relief(self) -> f32 {
        match self {
            Material::Leather => 1.2,
            Material::Carpet => 4.0,
            Material::Fabric => 1.0,
            Material::Wood => 0.4,
            Material::Stone => 3.0,
            Material::Wallpaper => 0.6,
            Material::Bricks => 2.5,
        }
    }

    /// The nominal period (x, y) of a structured material's layout, texels (a non-tileable
    /// patch uses it as it is; a tileable one snaps it to divide the patch, see
    /// [`ProceduralBtf::layout_period`]).
    pub fn nominal_period(self) -> Option<Vec2> {
        match self {
            Material::Bricks => Some(Vec2::new(24.0, 20.0)),
            Material::Fabric => Some(Vec2::new(8.0, 8.0)),
            Material::Wallpaper => Some(Vec2::new(16.0, 16.0)),
            _ => None,
        }
    }
}

impl fmt::Display for Material {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Material {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Material::by_name(s)
    }
}

/// Options of a [`ProceduralBtf`] beyond material, size and seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeneratorOptions {
    /// Make the field periodic with the patch size (a seamless example). Lattice sizes and
    /// layout periods are snapped to divide the size, so the material changes slightly.
    /// Default false: a window of the infinite, non-repeating field, like a measured patch.
    pub tileable: bool,
    /// Multiplies the material's relief ([`Material::default_relief`]); 0 gives a flat surface,
    /// i.e. the SVBRDF of the same material (no parallax, no shadows). Range 0..=4, default 1.
    pub relief_scale: f32,
}

impl Default for GeneratorOptions {
    fn default() -> Self {
        Self { tileable: false, relief_scale: 1.0 }
    }
}

impl GeneratorOptions {
    fn validate(&self) -> Result<()> {
        if !self.relief_scale.is_finite() || !(0.0..=MAX_RELIEF_SCALE).contains(&self.relief_scale) {
            return Err(Error::InvalidArgument(format!(
                "relief scale {} is outside 0..={MAX_RELIEF_SCALE}",
                self.relief_scale
            )));
        }
        Ok(())
    }
}

/// What one evaluation found: the hit point, its normal, how lit it is, and the value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Where the view ray first meets the surface: (x, y) in texels, z the height above the
    /// reference plane in texels.
    pub position: Vec3,
    /// Unit shading normal there.
    pub normal: Vec3,
    /// Fraction of the light reaching it, [0, 1] (0 = cast shadow; 0.5 = shadow edge).
    pub visibility: f32,
    /// Diffuse albedo there.
    pub albedo: Vec3,
    /// The sample value ([`Quantity::ReflectanceCosine`]), as [`ProceduralBtf::evaluate`] returns.
    pub value: Vec3,
}

/// A procedural BTF patch, evaluated on the fly (see the module docs).
#[derive(Clone)]
pub struct ProceduralBtf {
    material: Material,
    size: u32,
    seed: u64,
    options: GeneratorOptions,
    relief: f32,
    views: DirectionSet,
    lights: DirectionSet,
    meta: BtfMeta,
    field: Field,
    grid: Grid,
}

impl fmt::Debug for ProceduralBtf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ProceduralBtf")
            .field("material", &self.material)
            .field("size", &self.size)
            .field("seed", &self.seed)
            .field("options", &self.options)
            .field("views", &self.views.name())
            .field("lights", &self.lights.name())
            .finish_non_exhaustive()
    }
}

impl ProceduralBtf {
    /// The paper's scale, for tests of what must refuse it: leather, 400^2 texels on UBO2014's
    /// dome (cheap to make: nothing is sampled).
    #[cfg(test)]
    pub(crate) fn seed_scale() -> Self {
        Self::new(Material::Leather, 400, DirectionSet::ubo2014(), DirectionSet::ubo2014(), 1)
            .expect("invariant: 400 is a valid size")
    }

    /// A `size` x `size` patch of `material` for `seed`, sampled at `views` x `lights`, with the
    /// default options. Errors on a size outside 1..=[`MAX_SIZE`].
    pub fn new(material: Material, size: u32, views: DirectionSet, lights: DirectionSet, seed: u64) -> Result<Self> {
        Self::with_options(material, size, views, lights, seed, GeneratorOptions::default())
    }

    /// [`ProceduralBtf::new`] with explicit options. Precomputes the height and attribute grids
    /// (in parallel): about (size + 2 pad)^2 nodes of 36 bytes, pad = 2 relief tan(80 deg) + 3.
    pub fn with_options(
        material: Material,
        size: u32,
        views: DirectionSet,
        lights: DirectionSet,
        seed: u64,
        options: GeneratorOptions,
    ) -> Result<Self> {
        if size == 0 || size > MAX_SIZE {
            return Err(Error::InvalidSize(format!("procedural patch size {size} (must be 1..={MAX_SIZE})")));
        }
        options.validate()?;
        let relief = material.default_relief() * options.relief_scale;
        let field = Field::new(material, seed, options.tileable.then_some(size));
        let pad = Setup::padding(relief, GRID_MAX_THETA_DEG.to_radians().tan());
        let grid = Grid::build(&field, size, pad, relief)?;
        let mut source = format!("procedural:{} seed={seed} size={size}", material.name());
        if options.tileable {
            source.push_str(" tileable");
        }
        if options.relief_scale != 1.0 {
            source.push_str(&format!(" relief={}", options.relief_scale));
        }
        let mut meta = BtfMeta::new(source);
        meta.quantity = Quantity::ReflectanceCosine;
        meta.material = Some(material.name().to_string());
        meta.units = "relative".to_string();
        Ok(Self { material, size, seed, options, relief, views, lights, meta, field, grid })
    }

    /// The same material sampled at other direction sets (the micro-geometry, the albedo and
    /// every value are the same: directions only choose which values a sample index reads). The
    /// off-dome evaluation's ground truth.
    pub fn with_directions(&self, views: DirectionSet, lights: DirectionSet) -> Result<Self> {
        Self::with_options(self.material, self.size, views, lights, self.seed, self.options)
    }

    /// The material.
    pub fn material(&self) -> Material {
        self.material
    }

    /// The patch side, texels.
    pub fn size(&self) -> u32 {
        self.size
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The options it was built with.
    pub fn options(&self) -> GeneratorOptions {
        self.options
    }

    /// Peak-to-base height of the relief, texels (default relief x relief scale).
    pub fn relief(&self) -> f32 {
        self.relief
    }

    /// The period (x, y) of a structured material's layout in this patch, texels (snapped to
    /// divide the size when tileable); `None` for unstructured materials.
    pub fn layout_period(&self) -> Option<Vec2> {
        self.field.layout_period()
    }

    /// The value at continuous texel position `p` (texel (x, y) is p = (x + 0.5, y + 0.5)) for
    /// any pair of directions: the continuous ground truth, defined on the whole plane (outside
    /// the precomputed window it is evaluated from the field itself, about a hundred times
    /// slower). Finite and non-negative; a non-finite `p` gives zero.
    pub fn evaluate(&self, p: Vec2, view: Direction, light: Direction) -> Vec3 {
        self.evaluate_detailed(p, view, light).value
    }

    /// The material itself answering BTF queries, as a model would (the ground truth a render of
    /// a model is compared with): the example window repeated over the plane (texel position
    /// `frac * size`, as a model's tiled f_U), continuous in both directions. Multi-threaded.
    pub fn eval_queries(&self, queries: &[crate::model::Query], out: &mut [Vec3]) {
        assert_eq!(queries.len(), out.len(), "eval_queries: one output per query");
        let size = self.size as f32;
        queries.par_iter().zip(out.par_iter_mut()).for_each(|(q, o)| {
            *o = self.evaluate(q.pos.frac * size, q.view, q.light);
        });
    }

    /// [`ProceduralBtf::evaluate`] with the hit point, normal, visibility and albedo it used.
    pub fn evaluate_detailed(&self, p: Vec2, view: Direction, light: Direction) -> Hit {
        let s = Setup::new(view, light, self.relief);
        let t = self.trace(&s, p, false);
        Hit { position: t.position, normal: t.normal, visibility: t.visibility, albedo: t.albedo, value: t.value }
    }

    /// One evaluation through the grid when every lookup lies inside it, else through the field.
    #[inline]
    fn trace(&self, s: &Setup, p: Vec2, early_out: bool) -> shading::Trace {
        if !p.is_finite() {
            return shading::Trace {
                position: Vec3::ZERO,
                normal: Vec3::Z,
                visibility: 0.0,
                albedo: Vec3::ZERO,
                value: Vec3::ZERO,
            };
        }
        let (lo, hi) = self.grid.interior();
        if p.min_element() - s.reach >= lo && p.max_element() + s.reach <= hi {
            shading::trace(&self.grid, s, p, early_out)
        } else {
            let nodes = OnDemand { field: &self.field, relief: self.relief };
            shading::trace(&nodes, s, p, early_out)
        }
    }

    /// [`shading::view_hit`] through the grid when its lookups lie inside it, else the field
    /// (the two agree to the bit); `p` finite.
    fn view_hit(&self, s: &Setup, p: Vec2) -> shading::ViewHit {
        let (lo, hi) = self.grid.interior();
        if p.min_element() - s.view_reach >= lo && p.max_element() + s.view_reach <= hi {
            shading::view_hit(&self.grid, s, p)
        } else {
            shading::view_hit(&OnDemand { field: &self.field, relief: self.relief }, s, p)
        }
    }

    /// [`shading::shade_hit`] (with the early out) of the hit `h` of texel position `p`, through
    /// the grid or the field as [`ProceduralBtf::trace`] chooses.
    fn shade_hit(&self, s: &Setup, p: Vec2, h: &shading::ViewHit) -> Vec3 {
        let (lo, hi) = self.grid.interior();
        if p.min_element() - s.reach >= lo && p.max_element() + s.reach <= hi {
            shading::shade_hit(&self.grid, s, h, true).value
        } else {
            shading::shade_hit(&OnDemand { field: &self.field, relief: self.relief }, s, h, true).value
        }
    }

    /// The node grid's value of `what` at every texel centre of the patch.
    fn map(&self, what: impl Fn(usize, usize) -> Vec3) -> Result<Image> {
        let mut img = Image::new(self.size, self.size)?;
        for y in 0..self.size {
            for x in 0..self.size {
                let (i, j) = self.grid.index_of_texel(x, y);
                img.set(x, y, what(i, j));
            }
        }
        Ok(img)
    }

    /// Heights at the texel centres, texels above the reference plane, as a grey image.
    pub fn height_map(&self) -> Result<Image> {
        self.map(|i, j| Vec3::splat(self.grid.node_height(i, j)))
    }

    /// Diffuse albedo at the texel centres, linear RGB.
    pub fn albedo_map(&self) -> Result<Image> {
        self.map(|i, j| self.grid.node_attr(i, j).albedo())
    }

    /// Unit shading normals at the texel centres, raw components (x, y, z) in [-1, 1].
    pub fn normal_map(&self) -> Result<Image> {
        self.map(|i, j| self.grid.node_attr(i, j).normal())
    }
}

impl SampleSource for ProceduralBtf {
    fn views(&self) -> &DirectionSet {
        &self.views
    }
    fn lights(&self) -> &DirectionSet {
        &self.lights
    }
    fn width(&self) -> u32 {
        self.size
    }
    fn height(&self) -> u32 {
        self.size
    }
    fn meta(&self) -> &BtfMeta {
        &self.meta
    }
    /// [`ProceduralBtf::evaluate`] at the texel centre; panics on out-of-range direction indices.
    fn sample(&self, view: usize, light: usize, x: u32, y: u32) -> Vec3 {
        let s = Setup::new(self.views.directions()[view], self.lights.directions()[light], self.relief);
        self.trace(&s, Vec2::new(x as f32 + 0.5, y as f32 + 0.5), true).value
    }
    /// [`SampleSource::sample`] of each index, with the view ray's hit computed once for each
    /// run of consecutive indices of one texel and view and shared by their lights (the shadow
    /// march and the BRDF are all a light adds: `trace` = `view_hit` + `shade_hit`, so the same
    /// values as one at a time, tested to the bit). The view hit is about 70 % of a sample's
    /// cost (300 of 420 ns at 64^2, one thread of Machine B), which the trainer's draws share
    /// ([`SampleSource::lights_per_view_hint`]).
    fn sample_batch(&self, idx: &[SampleIndex], out: &mut [Vec3]) {
        let mut k = 0;
        while k < idx.len() {
            let i = idx[k];
            let end = k + idx[k..].iter().take_while(|j| (j.view, j.x, j.y) == (i.view, i.x, i.y)).count();
            let view = self.views.directions()[i.view as usize];
            let p = Vec2::new(i.x as f32 + 0.5, i.y as f32 + 0.5);
            let hit = self.view_hit(&Setup::new(view, self.lights.directions()[i.light as usize], self.relief), p);
            for (o, j) in out[k..end].iter_mut().zip(&idx[k..end]) {
                let s = Setup::new(view, self.lights.directions()[j.light as usize], self.relief);
                *o = self.shade_hit(&s, p, &hit);
            }
            k = end;
        }
    }
    /// [`LIGHTS_PER_VIEW_HIT`].
    fn lights_per_view_hint(&self) -> usize {
        LIGHTS_PER_VIEW_HIT
    }
}

/// Lights a training batch draws per (texel, view) of a generated material when the trainer
/// asks the source (`TrainConfig::lights_per_view` 0), so that [`SampleSource::sample_batch`]
/// shares the view ray's hit between them: with a hit of about 70 % of a sample's cost, 4
/// lights per hit make a training step about 1.4x faster at 400^2 (8: 1.5x); the batch then has
/// a quarter as many (texel, view) as samples, and in the same training time the validation
/// PSNR came out the same (docs/BENCHMARKS.md, the 400^2 section).
pub const LIGHTS_PER_VIEW_HIT: usize = 4;

/// Materialises every (view, light, texel) sample of `src` into a dense container, in parallel
/// over views (each view's hits at every texel computed once, `size^2` x 56 bytes per worker,
/// and shared by its lights). `progress(done, total)` is called once per finished slice, from
/// worker threads but one call at a time (under a lock, so keep it short) and with `done`
/// increasing by one, ending at (total, total).
pub fn generate(src: &ProceduralBtf, precision: Precision, progress: Progress) -> Result<BtfSamples> {
    let mut out =
        BtfSamples::zeros(src.views.clone(), src.lights.clone(), src.size, src.size, precision, src.meta.clone())?;
    let slice = out.slice_len();
    let nl = src.lights.len();
    let total = (src.views.len() * nl) as u64;
    let done = Mutex::new(0u64);
    let finish = || {
        // A panic inside `progress` poisons the lock; the count itself is still valid.
        let mut d = done.lock().unwrap_or_else(|e| e.into_inner());
        *d += 1;
        progress(*d, total);
    };
    // Per view, the view ray's hit at every texel (position, attributes, normal) is computed
    // once and shared by every light: the shadow march and the BRDF are all a light adds
    // (`trace` = `view_hit` + `shade_hit`, the same operations, so the same values).
    let n = src.size as usize;
    let fill = |vi: usize, put: &mut dyn FnMut(usize, usize, Vec3)| {
        let view = src.views.directions()[vi];
        let sv = Setup::new(view, src.lights.directions()[0], src.relief);
        let centre = |t: usize| Vec2::new((t % n) as f32 + 0.5, (t / n) as f32 + 0.5);
        let mut hits: Vec<shading::ViewHit> = Vec::new();
        hits.try_reserve_exact(n * n).map_err(|_| {
            Error::InvalidSize(format!(
                "{n}x{n} view hits ({} MB) for one view",
                (n * n * size_of::<shading::ViewHit>()) >> 20
            ))
        })?;
        hits.extend((0..n * n).map(|t| src.view_hit(&sv, centre(t))));
        for li in 0..nl {
            let s = Setup::new(view, src.lights.directions()[li], src.relief);
            for (t, h) in hits.iter().enumerate() {
                put(li, t * 3, src.shade_hit(&s, centre(t), h));
            }
            finish();
        }
        Ok::<(), Error>(())
    };
    match out.values_mut() {
        SampleValues::F32(values) => values.par_chunks_mut(slice * nl).enumerate().try_for_each(|(vi, chunk)| {
            fill(vi, &mut |li, o, v| chunk[li * slice + o..li * slice + o + 3].copy_from_slice(&v.to_array()))
        })?,
        SampleValues::F16(values) => values.par_chunks_mut(slice * nl).enumerate().try_for_each(|(vi, chunk)| {
            fill(vi, &mut |li, o, v| {
                for c in 0..3 {
                    chunk[li * slice + o + c] = f16::from_f32(v[c]);
                }
            })
        })?,
    }
    Ok(out)
}
