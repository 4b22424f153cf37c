//! Dense measured BTF samples and the sample-source interface that training consumes.
//!
//! Layout of [`BtfSamples`]: views x lights x height x width x RGB, row-major, view slowest.
//! Rows run top to bottom: y = 0 is the first row of the image as it is displayed.
//!
//! The canonical quantity is [`Quantity::ReflectanceCosine`]: the BTF value times the cosine of
//! the light's polar angle in the macroscopic frame, i.e. the outgoing radiance for a light of unit
//! irradiance measured perpendicular to its beam. Rendering multiplies it by the light's
//! intensity and nothing else. Sources that store plain reflectance say so in their metadata and
//! are converted on load ([`BtfSamples::to_canonical`]).

use glam::Vec3;
use half::f16;
use serde::{Deserialize, Serialize};

use crate::direction::DirectionSet;
use crate::error::{Error, Result};

/// The most bytes a dense container may hold (64 GiB). Bounds a mistaken size before it reaches
/// the allocator; the allocator's own failure is caught too ([`Vec::try_reserve_exact`]).
pub const MAX_DENSE_BYTES: u64 = 64 << 30;

/// The largest width or height accepted (2^16 texels).
pub const MAX_SIDE: u32 = 1 << 16;

/// What a sample value means.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quantity {
    /// BTF times cos(theta_light): radiance for unit perpendicular irradiance (canonical).
    ReflectanceCosine,
    /// The BTF itself (1/sr), without the light cosine.
    Reflectance,
}

/// Scalar storage of a dense container.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Precision {
    /// IEEE half: 2 bytes a value, 11-bit mantissa (relative error <= 2^-11).
    F16,
    /// IEEE single: 4 bytes a value.
    F32,
}

impl Precision {
    /// Bytes per scalar.
    pub fn bytes(self) -> u64 {
        match self {
            Precision::F16 => 2,
            Precision::F32 => 4,
        }
    }
}

/// Descriptive metadata that travels with samples and models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BtfMeta {
    /// What the values mean.
    pub quantity: Quantity,
    /// Where the data came from ("procedural:leather seed=1", a file name, ...).
    pub source: String,
    /// Material name, if known.
    #[serde(default)]
    pub material: Option<String>,
    /// Units of the values ("relative" for procedural data).
    #[serde(default = "default_units")]
    pub units: String,
    /// Size of one texel in millimetres, if known.
    #[serde(default)]
    pub texel_mm: Option<f32>,
}

fn default_units() -> String {
    "relative".to_string()
}

impl BtfMeta {
    /// Metadata for data in the canonical quantity from `source`.
    pub fn new(source: impl Into<String>) -> Self {
        Self {
            quantity: Quantity::ReflectanceCosine,
            source: source.into(),
            material: None,
            units: default_units(),
            texel_mm: None,
        }
    }
}

/// The values of a dense container.
#[derive(Clone, Debug, PartialEq)]
pub enum SampleValues {
    /// Half-precision values.
    F16(Vec<f16>),
    /// Single-precision values.
    F32(Vec<f32>),
}

/// Anything that answers measured samples at (view index, light index, x, y): a dense container,
/// a procedural material evaluated on the fly, a factorised file read lazily. Training reads
/// every source through this trait.
pub trait SampleSource: Sync {
    /// View directions.
    fn views(&self) -> &DirectionSet;
    /// Light directions.
    fn lights(&self) -> &DirectionSet;
    /// Width in texels.
    fn width(&self) -> u32;
    /// Height in texels.
    fn height(&self) -> u32;
    /// What the values mean.
    fn meta(&self) -> &BtfMeta;
    /// One RGB sample. Indices must be in range (callers validate once); out-of-range indices
    /// may panic.
    fn sample(&self, view: usize, light: usize, x: u32, y: u32) -> Vec3;
    /// Many samples at once: `out[i]` receives `idx[i]`. Sources override this when batching is
    /// faster (e.g. sharing factor rows).
    fn sample_batch(&self, idx: &[SampleIndex], out: &mut [Vec3]) {
        for (o, i) in out.iter_mut().zip(idx) {
            *o = self.sample(i.view as usize, i.light as usize, i.x, i.y);
        }
    }
    /// How many lights a random training batch should draw per (texel, view) for this source:
    /// more than 1 where a sample's cost is mostly per (texel, view) and [`Self::sample_batch`]
    /// shares it between consecutive indices of one texel and view (the generator's view ray:
    /// [`crate::generate::ProceduralBtf`]); 1 (independent draws) by default.
    fn lights_per_view_hint(&self) -> usize {
        1
    }
}

/// The address of one measured sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SampleIndex {
    /// View index.
    pub view: u32,
    /// Light index.
    pub light: u32,
    /// Column.
    pub x: u32,
    /// Row (0 = top).
    pub y: u32,
}

/// Samples [`mean_rgb`] draws: enough for the mean to 1 % of a sample's spread.
pub const MEAN_RGB_SAMPLES: u32 = 4096;

/// The mean RGB of [`MEAN_RGB_SAMPLES`] seeded random samples of `src` (seed 3): the initial
/// output bias of a neural model (`btf train`, the demo, the viewer's demo, `btf chart`).
pub fn mean_rgb<S: SampleSource + ?Sized>(src: &S) -> Vec3 {
    let mut rng = crate::rng::Rng::new(3);
    let idx: Vec<SampleIndex> = (0..MEAN_RGB_SAMPLES)
        .map(|_| SampleIndex {
            view: rng.below(src.views().len() as u32),
            light: rng.below(src.lights().len() as u32),
            x: rng.below(src.width()),
            y: rng.below(src.height()),
        })
        .collect();
    let mut v = vec![Vec3::ZERO; idx.len()];
    src.sample_batch(&idx, &mut v);
    v.iter().copied().sum::<Vec3>() / v.len() as f32
}

/// Bytes of a dense container of that shape and precision ([`checked_scalar_count`]'s checks).
pub fn checked_byte_len(views: usize, lights: usize, width: u32, height: u32, precision: Precision) -> Result<u64> {
    Ok(checked_scalar_count(views, lights, width, height, precision)? as u64 * precision.bytes())
}

/// Scalars of a dense container of that shape, checked: nothing empty, sides at most
/// [`MAX_SIDE`], at most [`MAX_DENSE_BYTES`] bytes in `precision`.
pub fn checked_scalar_count(
    views: usize,
    lights: usize,
    width: u32,
    height: u32,
    precision: Precision,
) -> Result<usize> {
    if views == 0 || lights == 0 || width == 0 || height == 0 {
        return Err(Error::InvalidSize(format!(
            "empty BTF: {views} views x {lights} lights x {width}x{height} texels"
        )));
    }
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(Error::InvalidSize(format!("{width}x{height} texels exceeds the maximum side of {MAX_SIDE}")));
    }
    let n = (views as u64)
        .checked_mul(lights as u64)
        .and_then(|n| n.checked_mul(width as u64))
        .and_then(|n| n.checked_mul(height as u64))
        .and_then(|n| n.checked_mul(3))
        .ok_or_else(|| Error::InvalidSize("sample count overflows 64 bits".into()))?;
    let bytes = n.saturating_mul(precision.bytes());
    if bytes > MAX_DENSE_BYTES {
        return Err(Error::InvalidSize(format!(
            "{views} views x {lights} lights x {width}x{height} texels x 3 needs {:.1} GiB, over the \
             {} GiB limit of a dense container; use a factorised (DFMF) source or a smaller crop",
            bytes as f64 / (1u64 << 30) as f64,
            MAX_DENSE_BYTES >> 30
        )));
    }
    usize::try_from(n).map_err(|_| Error::InvalidSize("sample count exceeds usize".into()))
}

/// Allocates `n` zeroed values, reporting failure instead of aborting; a large buffer is
/// offered transparent huge pages first ([`advise_huge_pages`]).
pub(crate) fn try_zeroed<T: Clone + Default>(n: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        Error::InvalidSize(format!(
            "cannot allocate {n} values ({} bytes): the allocation failed (the machine's memory or the \
             process's address-space limit)",
            n as u64 * size_of::<T>() as u64
        ))
    })?;
    advise_huge_pages(v.spare_capacity_mut());
    v.resize(n, T::default());
    Ok(v)
}

/// Asks Linux to back `buf`'s whole 2 MiB pages with transparent huge pages
/// (`madvise(MADV_HUGEPAGE)`), before they are first touched: a training batch reads samples
/// at random all over a dense container (154 MB for 64^2 texels on UBO2003's dome), and with 4
/// KiB pages nearly every read misses the TLB. Measured on a Zen 1 EPYC: random 6-byte reads of
/// a 154 MB buffer, prefetched 16 ahead, 31 ns each with 4 KiB pages and 15 ns with 2 MiB
/// ones. A hint only: ignored where the kernel has THP off ("never"), on other systems, and
/// for buffers under 4 MiB; the values are the same either way.
pub(crate) fn advise_huge_pages<T>(buf: &mut [T]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let (start, len) = (buf.as_mut_ptr() as usize, std::mem::size_of_val(buf));
        if len < 2 * HUGE {
            return;
        }
        // At least 2 HUGE bytes hold at least one whole aligned page: lo < hi.
        let (lo, hi) = (start.next_multiple_of(HUGE), (start + len) / HUGE * HUGE);
        // SAFETY: [lo, hi) lies inside `buf`, memory this process owns (mapped by its
        // allocator); MADV_HUGEPAGE changes only how the kernel backs those pages, never their
        // contents or mapping, and its failure (e.g. EINVAL where THP is compiled out) leaves
        // them as they were, so its result is ignored.
        unsafe { libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE) };
    }
    #[cfg(not(target_os = "linux"))]
    let _ = buf;
}

/// A dense BTF: every (view, light, texel) sample in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct BtfSamples {
    views: DirectionSet,
    lights: DirectionSet,
    width: u32,
    height: u32,
    values: SampleValues,
    meta: BtfMeta,
}

impl BtfSamples {
    /// A zero-filled container. Sizes are validated before anything is allocated.
    pub fn zeros(
        views: DirectionSet,
        lights: DirectionSet,
        width: u32,
        height: u32,
        precision: Precision,
        meta: BtfMeta,
    ) -> Result<Self> {
        let n = checked_scalar_count(views.len(), lights.len(), width, height, precision)?;
        let values = match precision {
            Precision::F16 => SampleValues::F16(try_zeroed(n)?),
            Precision::F32 => SampleValues::F32(try_zeroed(n)?),
        };
        Ok(Self { views, lights, width, height, values, meta })
    }

    /// A container around existing values; their count must match the shape, and every value
    /// must be finite.
    pub fn from_values(
        views: DirectionSet,
        lights: DirectionSet,
        width: u32,
        height: u32,
        values: SampleValues,
        meta: BtfMeta,
    ) -> Result<Self> {
        let precision = match &values {
            SampleValues::F16(_) => Precision::F16,
            SampleValues::F32(_) => Precision::F32,
        };
        let n = checked_scalar_count(views.len(), lights.len(), width, height, precision)?;
        let len = match &values {
            SampleValues::F16(v) => v.len(),
            SampleValues::F32(v) => v.len(),
        };
        if len != n {
            return Err(Error::ShapeMismatch(format!(
                "{len} values for {} views x {} lights x {width}x{height} x 3 = {n}",
                views.len(),
                lights.len()
            )));
        }
        let bad = match &values {
            SampleValues::F16(v) => v.iter().position(|x| !x.is_finite()).map(|i| (i, v[i].to_f32())),
            SampleValues::F32(v) => v.iter().position(|x| !x.is_finite()).map(|i| (i, v[i])),
        };
        if let Some((i, value)) = bad {
            return Err(Error::NonFinite { what: format!("sample value #{i}"), value });
        }
        Ok(Self { views, lights, width, height, values, meta })
    }

    /// Scalar storage.
    pub fn precision(&self) -> Precision {
        match self.values {
            SampleValues::F16(_) => Precision::F16,
            SampleValues::F32(_) => Precision::F32,
        }
    }

    /// The raw values (layout in the module docs).
    pub fn values(&self) -> &SampleValues {
        &self.values
    }

    /// Bytes held by the values.
    pub fn byte_len(&self) -> u64 {
        let n = match &self.values {
            SampleValues::F16(v) => v.len(),
            SampleValues::F32(v) => v.len(),
        };
        n as u64 * self.precision().bytes()
    }

    /// Scalars in one (view, light) slice: width * height * 3.
    pub fn slice_len(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }

    /// Index of the first scalar of sample (view, light, x, y).
    #[inline]
    fn offset(&self, view: usize, light: usize, x: u32, y: u32) -> usize {
        (((view * self.lights.len() + light) * self.height as usize + y as usize) * self.width as usize + x as usize)
            * 3
    }

    /// Asks the CPU to bring sample `i`'s cache line in ([`prefetch_line`]): a hint only, any
    /// index.
    #[inline]
    fn prefetch(&self, i: &SampleIndex) {
        let o = self.offset(i.view as usize, i.light as usize, i.x, i.y);
        prefetch_line(match &self.values {
            SampleValues::F16(v) => v.as_ptr().wrapping_add(o).cast::<u8>(),
            SampleValues::F32(v) => v.as_ptr().wrapping_add(o).cast::<u8>(),
        });
    }

    /// Writes sample (view, light, x, y). Panics on out-of-range indices.
    pub fn set(&mut self, view: usize, light: usize, x: u32, y: u32, rgb: Vec3) {
        let o = self.offset(view, light, x, y);
        match &mut self.values {
            SampleValues::F16(v) => {
                for c in 0..3 {
                    v[o + c] = f16::from_f32(rgb[c]);
                }
            }
            SampleValues::F32(v) => v[o..o + 3].copy_from_slice(&rgb.to_array()),
        }
    }

    /// Mutable access to the (view, light) slices in order, as f32 or f16 chunks of
    /// [`slice_len`](Self::slice_len) scalars, for parallel filling.
    pub fn values_mut(&mut self) -> &mut SampleValues {
        &mut self.values
    }

    /// Converts to the canonical quantity in place (multiplies plain reflectance by cos(theta_l)).
    pub fn to_canonical(&mut self) {
        if self.meta.quantity == Quantity::ReflectanceCosine {
            return;
        }
        let slice = self.slice_len();
        let nl = self.lights.len();
        let cosines: Vec<f32> = self.lights.directions().iter().map(|d| d.vec().z).collect();
        match &mut self.values {
            SampleValues::F16(v) => v.chunks_mut(slice).enumerate().for_each(|(i, c)| {
                let k = cosines[i % nl];
                c.iter_mut().for_each(|x| *x = f16::from_f32(x.to_f32() * k));
            }),
            SampleValues::F32(v) => v.chunks_mut(slice).enumerate().for_each(|(i, c)| {
                let k = cosines[i % nl];
                c.iter_mut().for_each(|x| *x *= k);
            }),
        }
        self.meta.quantity = Quantity::ReflectanceCosine;
    }

    /// Metadata, mutable.
    pub fn meta_mut(&mut self) -> &mut BtfMeta {
        &mut self.meta
    }

    /// One (view, light) slice as a linear RGB image.
    pub fn slice_image(&self, view: usize, light: usize) -> Result<crate::image::Image> {
        if view >= self.views.len() || light >= self.lights.len() {
            return Err(Error::InvalidArgument(format!(
                "slice (view {view}, light {light}) out of range ({} views, {} lights)",
                self.views.len(),
                self.lights.len()
            )));
        }
        let mut img = crate::image::Image::new(self.width, self.height)?;
        for y in 0..self.height {
            for x in 0..self.width {
                img.set(x, y, self.sample(view, light, x, y));
            }
        }
        Ok(img)
    }
}

impl SampleSource for BtfSamples {
    fn views(&self) -> &DirectionSet {
        &self.views
    }
    fn lights(&self) -> &DirectionSet {
        &self.lights
    }
    fn width(&self) -> u32 {
        self.width
    }
    fn height(&self) -> u32 {
        self.height
    }
    fn meta(&self) -> &BtfMeta {
        &self.meta
    }
    #[inline]
    fn sample(&self, view: usize, light: usize, x: u32, y: u32) -> Vec3 {
        let o = self.offset(view, light, x, y);
        match &self.values {
            SampleValues::F16(v) => Vec3::new(v[o].to_f32(), v[o + 1].to_f32(), v[o + 2].to_f32()),
            SampleValues::F32(v) => Vec3::new(v[o], v[o + 1], v[o + 2]),
        }
    }
    /// [`SampleSource::sample`] of each, with the sample 16 places on (`PREFETCH_AHEAD`) already
    /// asked for: a training batch's samples lie at random pairs across the whole array (161 MB
    /// for 64^2 texels on UBO2003's dome in f16), so nearly every one is a cache miss, and one
    /// at a time they were 13 % of a training step (perf, Machine B).
    fn sample_batch(&self, idx: &[SampleIndex], out: &mut [Vec3]) {
        read_prefetched(
            idx,
            out,
            PREFETCH_AHEAD,
            |i| self.prefetch(i),
            |i| self.sample(i.view as usize, i.light as usize, i.x, i.y),
        );
    }
}

/// `out[k] = read(&idx[k])` in order, with `prefetch` asked for the sample `ahead` places on
/// (and for the first `ahead` before the first read): the batched read of sources whose
/// random batches are bound by memory latency (dense samples, a DFMF file's factor rows).
#[inline]
pub(crate) fn read_prefetched<T>(
    idx: &[SampleIndex],
    out: &mut [T],
    ahead: usize,
    prefetch: impl Fn(&SampleIndex),
    read: impl Fn(&SampleIndex) -> T,
) {
    idx.iter().take(ahead).for_each(&prefetch);
    for (k, (o, i)) in out.iter_mut().zip(idx).enumerate() {
        if let Some(next) = idx.get(k + ahead) {
            prefetch(next);
        }
        *o = read(i);
    }
}

/// How far ahead [`BtfSamples`]' batched reads prefetch: enough misses in flight to cover a
/// memory latency at a few nanoseconds per sample.
const PREFETCH_AHEAD: usize = 16;

/// A cache prefetch hint for the line holding `p` (x86-64; a no-op elsewhere), for sources
/// whose batched reads know their next addresses (dense samples, a DFMF file's factor rows).
/// Prefetches do not fault and do not read memory architecturally, so any address is fine.
#[inline(always)]
pub(crate) fn prefetch_line(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: a prefetch is a hint: it never dereferences `p` architecturally and cannot fault.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(p as *const i8) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> BtfSamples {
        let d = DirectionSet::from_angles("t", vec![[0.0, 0.0], [0.5, 1.0]]).unwrap();
        BtfSamples::zeros(d.clone(), d, 3, 2, Precision::F32, BtfMeta::new("test")).unwrap()
    }

    #[test]
    fn set_and_get() {
        let mut b = tiny();
        b.set(1, 0, 2, 1, Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(b.sample(1, 0, 2, 1), Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(b.sample(0, 1, 2, 1), Vec3::ZERO);
    }

    #[test]
    fn absurd_sizes_are_errors_not_allocations() {
        let d = DirectionSet::ubo2014();
        let e = BtfSamples::zeros(d.clone(), d.clone(), 60000, 60000, Precision::F32, BtfMeta::new("x"));
        assert!(matches!(e, Err(Error::InvalidSize(_))), "{e:?}");
        let e = BtfSamples::zeros(d.clone(), d.clone(), 0, 4, Precision::F32, BtfMeta::new("x"));
        assert!(matches!(e, Err(Error::InvalidSize(_))));
        let e = BtfSamples::zeros(d.clone(), d, MAX_SIDE + 1, 1, Precision::F16, BtfMeta::new("x"));
        assert!(matches!(e, Err(Error::InvalidSize(_))));
    }

    #[test]
    fn huge_page_hints_leave_the_values_alone() {
        // Large enough for whole 2 MiB pages, and a slice that starts off any page boundary.
        let mut v: Vec<f16> = try_zeroed(5 << 20).unwrap();
        assert!(v.iter().all(|x| x.to_bits() == 0));
        v.iter_mut().enumerate().for_each(|(i, x)| *x = f16::from_f32((i % 1000) as f32));
        advise_huge_pages(&mut v[3..]);
        advise_huge_pages(&mut v[..10]); // too small: nothing asked
        assert!(v.iter().enumerate().all(|(i, x)| x.to_f32() == (i % 1000) as f32));
    }

    #[test]
    fn from_values_checks_count_and_finiteness() {
        let d = DirectionSet::from_angles("t", vec![[0.0, 0.0]]).unwrap();
        let e = BtfSamples::from_values(d.clone(), d.clone(), 1, 1, SampleValues::F32(vec![0.0; 4]), BtfMeta::new("x"));
        assert!(matches!(e, Err(Error::ShapeMismatch(_))));
        let e =
            BtfSamples::from_values(d.clone(), d, 1, 1, SampleValues::F32(vec![0.0, f32::NAN, 0.0]), BtfMeta::new("x"));
        assert!(matches!(e, Err(Error::NonFinite { .. })));
    }

    #[test]
    fn canonical_conversion_multiplies_by_light_cosine() {
        let mut b = tiny();
        b.meta_mut().quantity = Quantity::Reflectance;
        b.set(0, 1, 0, 0, Vec3::ONE);
        b.to_canonical();
        let k = 0.5f32.cos();
        assert!((b.sample(0, 1, 0, 0).x - k).abs() < 1e-6);
        assert_eq!(b.meta().quantity, Quantity::ReflectanceCosine);
    }
}
