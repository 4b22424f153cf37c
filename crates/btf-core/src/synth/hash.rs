//! Integer hashes of integer vertex coordinates: the random choices of every synthesis method.
//!
//! GPU twin: `shaders/hash.wgsl`, same names, same constants, u32 arithmetic only
//! (wrapping multiplies, shifts, xors), so CPU and GPU draw bit-identical random numbers.
//!
//! # Why an integer hash
//!
//! The common shader hash `fract(sin(dot(p, k)) * 43758.5453)` is rejected: `sin` of a large
//! argument is computed differently by every GPU (and by the CPU), and beyond a few thousand
//! tiles its argument has no fractional digits left, so tiles far from the origin share offsets
//! (visible repetition and blockiness). A hash of the integer vertex id has no such limit: every
//! vertex of the 2^32 x 2^32 id space gets its own numbers, identical on every device.
//!
//! The mixing function is Chris Wellons' "lowbias32" (two multiply-xorshift rounds, found by
//! search for low avalanche bias); it is a bijection of u32, so distinct inputs never collide
//! before they are combined. Vertex coordinates and the seed are combined by nesting
//! (`hash(x ^ hash(y ^ hash(seed + GOLDEN)))`), which keeps (x, y) and (y, x) apart. Rejected: PCG-style
//! linear congruential steps alone (poor low bits), xxHash/Murmur (more code for the same quality
//! on 64-bit inputs), a 64-bit hash (WGSL has no 64-bit integers).

use glam::{IVec2, Vec4};

/// lowbias32: a bijective 32-bit integer mixer (two multiply-xorshift rounds).
#[inline]
pub fn hash_u32(x: u32) -> u32 {
    let mut x = x;
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// The hash of a vertex id (wrapping i32 coordinates, reinterpreted as u32) under `seed`.
#[inline]
pub fn hash_vertex(vertex: IVec2, seed: u32) -> u32 {
    hash_u32((vertex.x as u32) ^ hash_u32((vertex.y as u32) ^ hash_u32(seed.wrapping_add(GOLDEN))))
}

/// 2^32 / golden ratio: added before hashing so that zero (a fixed point of the mixer) never
/// reaches it, and between rounds of the chain.
pub const GOLDEN: u32 = 0x9e37_79b9;

/// The top 24 bits of `h` as a float in [0, 1): exact in f32 on every device.
#[inline]
pub fn unit_f32(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Four independent uniform numbers in [0, 1) for a vertex: (offset x, offset y, rotation,
/// spare), each a further round of the hash chain.
#[inline]
pub fn vertex_random(vertex: IVec2, seed: u32) -> Vec4 {
    let h0 = hash_vertex(vertex, seed);
    let h1 = hash_u32(h0.wrapping_add(GOLDEN));
    let h2 = hash_u32(h1.wrapping_add(GOLDEN));
    let h3 = hash_u32(h2.wrapping_add(GOLDEN));
    Vec4::new(unit_f32(h0), unit_f32(h1), unit_f32(h2), unit_f32(h3))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known answers: the WGSL twin must reproduce these bits exactly.
    #[test]
    fn known_answers() {
        assert_eq!(hash_u32(1), 0x6889_90c0, "{:#x}", hash_u32(1));
        assert_eq!(hash_vertex(IVec2::ZERO, 0), 0x944f_b554, "{:#x}", hash_vertex(IVec2::ZERO, 0));
        assert_eq!(hash_vertex(IVec2::new(3, -7), 42), 0x2e87_d462, "{:#x}", hash_vertex(IVec2::new(3, -7), 42));
        let r = vertex_random(IVec2::ZERO, 0);
        assert_eq!(r.y, unit_f32(0xdb10_4d37), "the chain's second round");
        assert_eq!(
            hash_vertex(IVec2::new(i32::MAX, i32::MIN), 1),
            0xab52_a3fa,
            "{:#x}",
            hash_vertex(IVec2::new(i32::MAX, i32::MIN), 1)
        );
    }

    #[test]
    fn uniform_and_uncorrelated_between_neighbours() {
        // 16 bins over 2^16 vertices of a block: chi-square with 15 degrees of freedom; the
        // 99.9% quantile is 37.7.
        const CHI2_15_P999: f64 = 37.7;
        let mut bins = [0u32; 16];
        let mut prod = 0.0f64;
        let n = 256;
        for y in 0..n {
            for x in 0..n {
                let a = vertex_random(IVec2::new(x, y), 5);
                let b = vertex_random(IVec2::new(x + 1, y), 5);
                bins[(a.x * 16.0) as usize] += 1;
                prod += ((a.x - 0.5) * (b.x - 0.5)) as f64;
            }
        }
        let expect = (n * n) as f64 / 16.0;
        let chi2: f64 = bins.iter().map(|&b| (b as f64 - expect).powi(2) / expect).sum();
        assert!(chi2 < CHI2_15_P999, "chi-square {chi2} over {bins:?}");
        // Correlation of horizontal neighbours: standard error 1/sqrt(n^2) = 0.004.
        let corr = prod / (n * n) as f64 / (1.0 / 12.0);
        assert!(corr.abs() < 0.02, "neighbour correlation {corr}");
    }

    #[test]
    fn far_vertices_are_distinct_and_in_range() {
        let far = [0, 1 << 20, 1 << 30, i32::MAX, i32::MIN, -1];
        let mut seen = std::collections::HashSet::new();
        for &x in &far {
            for &y in &far {
                let r = vertex_random(IVec2::new(x, y), 9);
                assert!(r.min_element() >= 0.0 && r.max_element() < 1.0);
                assert!(seen.insert(hash_vertex(IVec2::new(x, y), 9)), "collision at ({x}, {y})");
            }
        }
        assert_ne!(hash_vertex(IVec2::new(1, 2), 0), hash_vertex(IVec2::new(2, 1), 0));
        assert_ne!(hash_vertex(IVec2::new(1, 2), 0), hash_vertex(IVec2::new(1, 2), 1));
    }
}
