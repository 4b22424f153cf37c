//! Moving BTFs between formats: a cropping view of any [`SampleSource`] and a dense copy of one.
//! `btf convert` is these two plus a reader and a writer.

use glam::Vec3;
use rayon::prelude::*;

use crate::Progress;
use crate::direction::DirectionSet;
use crate::error::{Error, Result};
use crate::samples::{BtfMeta, BtfSamples, Precision, SampleIndex, SampleSource, SampleValues};

/// A rectangle of texels of another source, itself a source (nothing is copied).
pub struct Crop<'a, S: ?Sized> {
    src: &'a S,
    x0: u32,
    y0: u32,
    width: u32,
    height: u32,
    meta: BtfMeta,
}

impl<'a, S: SampleSource + ?Sized> Crop<'a, S> {
    /// Texels `x0..x0 + width`, `y0..y0 + height` of `src` (y = 0 is the top row). Errors when
    /// the rectangle is empty or does not lie inside the source.
    pub fn new(src: &'a S, x0: u32, y0: u32, width: u32, height: u32) -> Result<Self> {
        let fits = |o: u32, n: u32, side: u32| n > 0 && o.checked_add(n).is_some_and(|e| e <= side);
        if !fits(x0, width, src.width()) || !fits(y0, height, src.height()) {
            return Err(Error::InvalidArgument(format!(
                "crop {x0},{y0},{width},{height} (x, y, width, height) does not lie inside the {} x {} texels of the source",
                src.width(),
                src.height()
            )));
        }
        let mut meta = src.meta().clone();
        meta.source = format!("{} crop={x0},{y0},{width},{height}", meta.source);
        Ok(Self { src, x0, y0, width, height, meta })
    }
}

impl<S: SampleSource + ?Sized> SampleSource for Crop<'_, S> {
    fn views(&self) -> &DirectionSet {
        self.src.views()
    }
    fn lights(&self) -> &DirectionSet {
        self.src.lights()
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
    fn sample(&self, view: usize, light: usize, x: u32, y: u32) -> Vec3 {
        debug_assert!(x < self.width && y < self.height, "sample index out of range");
        self.src.sample(view, light, x + self.x0, y + self.y0)
    }
    fn sample_batch(&self, idx: &[SampleIndex], out: &mut [Vec3]) {
        let moved: Vec<SampleIndex> =
            idx.iter().map(|i| SampleIndex { x: i.x + self.x0, y: i.y + self.y0, ..*i }).collect();
        self.src.sample_batch(&moved, out);
    }
}

/// Every sample of `src` in a dense container (validated size, parallel over slices).
pub fn to_dense<S: SampleSource + ?Sized>(src: &S, precision: Precision, progress: Progress) -> Result<BtfSamples> {
    let (nl, w, h) = (src.lights().len(), src.width(), src.height());
    let mut out = BtfSamples::zeros(src.views().clone(), src.lights().clone(), w, h, precision, src.meta().clone())?;
    let slice = out.slice_len();
    let total = (src.views().len() * nl) as u64;
    let done = std::sync::atomic::AtomicU64::new(0);
    let fill = |i: usize, write: &mut dyn FnMut(usize, Vec3)| {
        let idx: Vec<SampleIndex> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| SampleIndex { view: (i / nl) as u32, light: (i % nl) as u32, x, y })
            .collect();
        let mut rgb = vec![Vec3::ZERO; idx.len()];
        src.sample_batch(&idx, &mut rgb);
        for (t, v) in rgb.into_iter().enumerate() {
            write(t, v);
        }
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(d, total);
    };
    match out.values_mut() {
        SampleValues::F16(v) => v.par_chunks_mut(slice).enumerate().for_each(|(i, s)| {
            fill(i, &mut |t, rgb| {
                for c in 0..3 {
                    s[3 * t + c] = half::f16::from_f32(rgb[c]);
                }
            })
        }),
        SampleValues::F32(v) => v
            .par_chunks_mut(slice)
            .enumerate()
            .for_each(|(i, s)| fill(i, &mut |t, rgb| s[3 * t..3 * t + 3].copy_from_slice(&rgb.to_array()))),
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn source() -> BtfSamples {
        let d = DirectionSet::from_angles("t", vec![[0.0, 0.0], [0.4, 1.0]]).unwrap();
        let mut b = BtfSamples::zeros(d.clone(), d, 4, 3, Precision::F32, BtfMeta::new("t")).unwrap();
        for v in 0..2 {
            for l in 0..2 {
                for y in 0..3 {
                    for x in 0..4 {
                        b.set(v, l, x, y, Vec3::new(x as f32, y as f32, (v * 2 + l) as f32));
                    }
                }
            }
        }
        b
    }

    #[test]
    fn crop_offsets_and_bounds() {
        let b = source();
        let c = Crop::new(&b, 1, 1, 3, 2).unwrap();
        assert_eq!(c.sample(1, 1, 0, 0), Vec3::new(1.0, 1.0, 3.0));
        assert_eq!(c.sample(0, 1, 2, 1), Vec3::new(3.0, 2.0, 1.0));
        let mut out = [Vec3::ZERO; 1];
        c.sample_batch(&[SampleIndex { view: 1, light: 0, x: 2, y: 1 }], &mut out);
        assert_eq!(out[0], Vec3::new(3.0, 2.0, 2.0));
        assert!(Crop::new(&b, 2, 0, 3, 1).is_err());
        assert!(Crop::new(&b, 0, 0, 0, 1).is_err());
        assert!(Crop::new(&b, u32::MAX, 0, 2, 1).is_err());
    }

    #[test]
    fn dense_copy_is_exact() {
        let b = source();
        let d = to_dense(&b, Precision::F32, &crate::no_progress).unwrap();
        assert_eq!(d, b);
    }
}
