//! Rounding: `floor` without libm calls, and to IEEE binary16.
//!
//! The crate builds for baseline x86-64 (SSE2), where `f32::floor` is a call to libm's `floorf`
//! (`roundss` needs SSE4.1): in the plane fetches and the generator's grids that call measured
//! 5 % of a training step. [`floor`] is the same function in a few inline instructions, bit for
//! bit (the sign of zero included), so CPU results and the WGSL twins' `floor` agree as before.

use glam::Vec2;

/// 2^23: every f32 at least this large in magnitude is an integer.
const INTEGRAL_FROM: f32 = 8_388_608.0;

/// floor(x), bit-identical to `f32::floor` for every input (NaN and infinities pass through).
#[inline(always)]
pub(crate) fn floor(x: f32) -> f32 {
    if x.abs() < INTEGRAL_FROM {
        let t = x as i32 as f32;
        if t > x { t - 1.0 } else { t.copysign(x) }
    } else {
        x
    }
}

/// [`floor`] of each component.
#[inline(always)]
pub(crate) fn floor2(v: Vec2) -> Vec2 {
    Vec2::new(floor(v.x), floor(v.y))
}

/// The largest finite IEEE binary16 value.
pub const F16_MAX: f32 = 65504.0;

/// `values` as IEEE binary16 bits, each rounded to nearest (ties to even): a normal value moves
/// by at most 2^-11 of itself, a subnormal one (below 2^-14) by at most 2^-25. Errors on a
/// non-finite value or one beyond [`F16_MAX`] in magnitude, naming the index and `what` holds
/// it and saying what to do `instead`, rather than storing infinity.
pub(crate) fn f16_bits(values: &[f32], what: &str, instead: &str) -> crate::Result<Vec<u16>> {
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !(v.is_finite() && v.abs() <= F16_MAX)) {
        return Err(crate::Error::InvalidArgument(format!(
            "value {v} at index {i} of {what} is outside f16's range (|x| <= {F16_MAX}); {instead}"
        )));
    }
    Ok(values.iter().map(|&v| half::f16::from_f32(v).to_bits()).collect())
}

/// The first value of `v` that is NaN or infinite, with its index.
pub(crate) fn first_non_finite(v: impl IntoIterator<Item = f32>) -> Option<(usize, f32)> {
    v.into_iter().enumerate().find(|(_, x)| !x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn matches_libm_floor_bit_for_bit() {
        let special = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1.5,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            1e-45,
            -1e-45,
            INTEGRAL_FROM - 0.5,
            -(INTEGRAL_FROM - 0.5),
            INTEGRAL_FROM,
            -INTEGRAL_FROM,
            2.5e9,
            -2.5e9,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        let mut rng = Rng::new(3);
        let random = (0..200_000).map(|i| {
            // Magnitudes from 2^-30 to 2^30, both signs.
            let m = (rng.f32() * 60.0 - 30.0).exp2();
            if i % 2 == 0 { m } else { -m }
        });
        for x in special.into_iter().chain(random) {
            assert_eq!(floor(x).to_bits(), x.floor().to_bits(), "floor({x:e})");
        }
        assert!(floor(f32::NAN).is_nan());
        assert_eq!(floor2(Vec2::new(-0.25, 3.75)), Vec2::new(-1.0, 3.0));
    }
}
