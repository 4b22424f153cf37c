// Integer hashes of integer vertex coordinates: the random choices of every synthesis method.
// CPU twin: crates/btf-core/src/synth/hash.rs (same names, same constants, same order). u32
// arithmetic only (WGSL multiplies wrap), so CPU and GPU draw bit-identical random numbers.

// 2^32 / golden ratio (hash::GOLDEN).
const GOLDEN: u32 = 0x9e3779b9u;

// hash_u32: lowbias32, a bijective 32-bit integer mixer (two multiply-xorshift rounds).
fn hash_u32(x_in: u32) -> u32 {
    var x = x_in;
    x ^= x >> 16u;
    x = x * 0x7feb352du;
    x ^= x >> 15u;
    x = x * 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

// hash_vertex: the hash of a vertex id (wrapping i32 coordinates, reinterpreted as u32) under seed.
fn hash_vertex(vertex: vec2<i32>, seed: u32) -> u32 {
    return hash_u32(bitcast<u32>(vertex.x) ^ hash_u32(bitcast<u32>(vertex.y) ^ hash_u32(seed + GOLDEN)));
}

// unit_f32: the top 24 bits of h as a float in [0, 1), exact on every device.
fn unit_f32(h: u32) -> f32 {
    return f32(h >> 8u) * (1.0 / 16777216.0);
}

// vertex_random: four independent uniform numbers in [0, 1) for a vertex (offset x, offset y,
// rotation, spare), each a further round of the hash chain.
fn vertex_random(vertex: vec2<i32>, seed: u32) -> vec4<f32> {
    let h0 = hash_vertex(vertex, seed);
    let h1 = hash_u32(h0 + GOLDEN);
    let h2 = hash_u32(h1 + GOLDEN);
    let h3 = hash_u32(h2 + GOLDEN);
    return vec4<f32>(unit_f32(h0), unit_f32(h1), unit_f32(h2), unit_f32(h3));
}
