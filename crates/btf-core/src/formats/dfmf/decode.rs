//! Decoding and checking the factors of a DFMF file: little-endian f16 / f32 scalars, the
//! finiteness check at open, and the per-sample dot product.

use std::path::Path;

use half::f16;
use rayon::prelude::*;

use super::MAX_FACTOR_MAGNITUDE;
use crate::error::{Error, Result};
use crate::samples::Precision;

/// Checks every scalar of a factor (finite; |x| <= MAX_FACTOR_MAGNITUDE), in parallel.
pub(super) fn check_factors(
    path: &Path,
    c: usize,
    name: &str,
    bytes: &[u8],
    scalar: Precision,
    k: usize,
) -> Result<()> {
    let s = scalar.bytes() as usize;
    const CHUNK: usize = 1 << 16;
    let bad = bytes.par_chunks(CHUNK * s).enumerate().find_map_first(|(ci, chunk)| {
        chunk.chunks_exact(s).enumerate().find_map(|(i, v)| {
            let x = match scalar {
                Precision::F16 => f16::from_bits(u16::from_le_bytes([v[0], v[1]])).to_f32(),
                Precision::F32 => f32::from_le_bytes([v[0], v[1], v[2], v[3]]),
            };
            (!x.is_finite() || x.abs() > MAX_FACTOR_MAGNITUDE).then_some((ci * CHUNK + i, x))
        })
    });
    if let Some((i, x)) = bad {
        let what = format!("{}: channel {c} {name}[{}][{}]", path.display(), i / k, i % k);
        if !x.is_finite() {
            return Err(Error::NonFinite { what: format!("{what}: factor"), value: x });
        }
        return Err(Error::format(
            path,
            format!(
                "channel {c} {name}[{}][{}] = {x:e} exceeds the factor limit {MAX_FACTOR_MAGNITUDE:e}",
                i / k,
                i % k
            ),
        ));
    }
    Ok(())
}

/// Decodes little-endian scalars into `out` (`out.len()` values).
pub(super) fn decode_into(bytes: &[u8], scalar: Precision, out: &mut [f32]) {
    match scalar {
        Precision::F16 => {
            for (o, v) in out.iter_mut().zip(bytes.chunks_exact(2)) {
                *o = f16::from_bits(u16::from_le_bytes([v[0], v[1]])).to_f32();
            }
        }
        Precision::F32 => {
            for (o, v) in out.iter_mut().zip(bytes.chunks_exact(4)) {
                *o = f32::from_le_bytes([v[0], v[1], v[2], v[3]]);
            }
        }
    }
}

/// 2^112 as f32: rescales the exponent of an f16 moved into f32 bit positions.
const F16_EXP_SCALE: f32 = f32::from_bits(0x7780_0000);

/// f16 bits -> f32 for finite values (normals and subnormals alike; every factor was checked
/// finite at open): the magnitude bits shifted into place, rescaled by 2^112, then the sign.
/// Branch-free, so the dot product below vectorises.
#[inline(always)]
fn f16_bits_to_f32(h: u16) -> f32 {
    let mag = f32::from_bits(((h & 0x7fff) as u32) << 13) * F16_EXP_SCALE;
    f32::from_bits(mag.to_bits() | (((h & 0x8000) as u32) << 16))
}

/// sum_k u[k] * v[k] with v stored as little-endian scalars. Eight lanes, reduced as
/// ((l0 + l4) + (l1 + l5)) + ((l2 + l6) + (l3 + l7)): the summation order of btf-extractor's
/// f16 path (AVX lanes), so both agree to the last bit there.
#[inline]
pub(super) fn dot(u: &[f32], v: &[u8], scalar: Precision) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if scalar == Precision::F16 && std::is_x86_feature_detected!("avx") && std::is_x86_feature_detected!("f16c") {
        // SAFETY: the CPU has AVX and F16C (checked on the line above).
        return unsafe { dot_f16c(u, v) };
    }
    dot_portable(u, v, scalar)
}

/// [`dot`] of f16 scalars in one ymm register: eight values converted by `vcvtph2ps` (exact,
/// as [`f16_bits_to_f32`]), multiplied and added without fusing into the same eight lanes and
/// reduced in the same order as [`dot_portable`], so the same bits. The portable code,
/// compiled for SSE2, converted by shifts and masks and was a tenth of a training step from a
/// UBO2014-sized file (`perf record` of `dfmf_train`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,f16c")]
fn dot_f16c(u: &[f32], v: &[u8]) -> f32 {
    use std::arch::x86_64::*;
    let mut acc = _mm256_setzero_ps();
    let (uc, vc) = (u.chunks_exact(8), v.chunks_exact(16));
    let (ur, vr) = (uc.remainder(), vc.remainder());
    for (a, b) in uc.zip(vc) {
        // SAFETY: `a` is 8 readable f32 (32 bytes) and `b` 16 readable bytes; the unaligned
        // loads need no alignment.
        let (a, b) = unsafe { (_mm256_loadu_ps(a.as_ptr()), _mm_loadu_si128(b.as_ptr().cast())) };
        acc = _mm256_add_ps(acc, _mm256_mul_ps(a, _mm256_cvtph_ps(b)));
    }
    let mut lanes = [0f32; 8];
    // SAFETY: `lanes` is 8 writable f32 (32 bytes); no alignment requirement.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), acc) };
    for (j, (a, b)) in ur.iter().zip(vr.chunks_exact(2)).enumerate() {
        lanes[j] += a * f16_bits_to_f32(u16::from_le_bytes([b[0], b[1]]));
    }
    let s: [f32; 4] = std::array::from_fn(|j| lanes[j] + lanes[j + 4]);
    (s[0] + s[1]) + (s[2] + s[3])
}

/// [`dot`] in portable code (the reference; f32 scalars always).
#[inline]
fn dot_portable(u: &[f32], v: &[u8], scalar: Precision) -> f32 {
    let mut acc = [0f32; 8];
    match scalar {
        Precision::F16 => {
            let mut uc = u.chunks_exact(8);
            let mut vc = v.chunks_exact(16);
            for (a, b) in (&mut uc).zip(&mut vc) {
                for j in 0..8 {
                    acc[j] += a[j] * f16_bits_to_f32(u16::from_le_bytes([b[2 * j], b[2 * j + 1]]));
                }
            }
            for (j, (a, b)) in uc.remainder().iter().zip(vc.remainder().chunks_exact(2)).enumerate() {
                acc[j] += a * f16_bits_to_f32(u16::from_le_bytes([b[0], b[1]]));
            }
        }
        Precision::F32 => {
            let mut uc = u.chunks_exact(8);
            let mut vc = v.chunks_exact(32);
            for (a, b) in (&mut uc).zip(&mut vc) {
                for j in 0..8 {
                    acc[j] += a[j] * f32::from_le_bytes([b[4 * j], b[4 * j + 1], b[4 * j + 2], b[4 * j + 3]]);
                }
            }
            for (j, (a, b)) in uc.remainder().iter().zip(vc.remainder().chunks_exact(4)).enumerate() {
                acc[j] += a * f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
        }
    }
    let s: [f32; 4] = std::array::from_fn(|j| acc[j] + acc[j + 4]);
    (s[0] + s[1]) + (s[2] + s[3])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f16_bit_conversion_is_exact_for_every_finite_value() {
        for h in 0..=u16::MAX {
            let x = f16::from_bits(h);
            if x.is_finite() {
                assert_eq!(f16_bits_to_f32(h).to_bits(), x.to_f32().to_bits(), "bits {h:#06x}");
            }
        }
    }

    #[test]
    fn the_f16c_dot_gives_the_portable_bits() {
        #[cfg(target_arch = "x86_64")]
        {
            if !(std::is_x86_feature_detected!("avx") && std::is_x86_feature_detected!("f16c")) {
                eprintln!("no F16C here: the portable dot is the only one");
                return;
            }
            let mut r = crate::rng::Rng::new(5);
            for k in [1usize, 7, 8, 9, 16, 31, 32, 33, 64, 65, 130] {
                let u: Vec<f32> = (0..k).map(|_| r.normal()).collect();
                // Normals, subnormals (6e-8) and both signs of zero among the f16 values.
                let v: Vec<u16> = (0..k)
                    .map(|i| match i % 5 {
                        0 => 0x8000,
                        1 => (r.below(0x3ff) + 1) as u16 | if i % 2 == 0 { 0x8000 } else { 0 },
                        _ => f16::from_f32(r.normal() * 100.0).to_bits(),
                    })
                    .collect();
                let bytes: Vec<u8> = v.iter().flat_map(|h| h.to_le_bytes()).collect();
                // SAFETY: the CPU has AVX and F16C (checked above).
                let fast = unsafe { dot_f16c(&u, &bytes) };
                assert_eq!(fast.to_bits(), dot_portable(&u, &bytes, Precision::F16).to_bits(), "k={k}");
            }
        }
    }

    #[test]
    fn dot_matches_plain_sum() {
        for k in [1usize, 7, 8, 9, 64, 65, 130] {
            let u: Vec<f32> = (0..k).map(|i| (i as f32 * 0.37).sin()).collect();
            let v: Vec<f32> = (0..k).map(|i| (i as f32 * 0.11).cos()).collect();
            let want: f64 = u.iter().zip(&v).map(|(a, b)| *a as f64 * f16::from_f32(*b).to_f64()).sum();
            let b16: Vec<u8> = v.iter().flat_map(|x| f16::from_f32(*x).to_le_bytes()).collect();
            assert!((dot(&u, &b16, Precision::F16) as f64 - want).abs() < 1e-5, "k={k}");
            let want: f64 = u.iter().zip(&v).map(|(a, b)| *a as f64 * *b as f64).sum();
            let b32: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            assert!((dot(&u, &b32, Precision::F32) as f64 - want).abs() < 1e-5, "k={k}");
        }
    }
}
