// Interpolation weights of a direction over a measured direction set: inverse-squared-angle
// weights of the NEIGHBOURS nearest measured directions, exact at a measured direction.
// CPU twin: crates/btf-core/src/lookup.rs (`direction_weights_excluding`, with
// `Direction::angle_to` of crates/btf-core/src/direction.rs); same names, same step order (an
// insertion sort that keeps the earlier index on ties). A set is x, y, z per direction in
// `planes`, starting at `offset`.

// Measured directions blended per query direction (lookup::NEIGHBOURS).
const NEIGHBOURS: u32 = 3u;
// lookup::EXACT_ANGLE, radians (1e-4 as the CPU rounds it).
const EXACT_ANGLE: f32 = 0x1.a36e2ep-14f;
// f32::MAX, the CPU's initial "no neighbour yet" angle.
const F32_MAX: f32 = 0x1.fffffep+127f;
// usize::MAX of the CPU: no direction (no neighbour yet; nothing excluded).
const NO_DIRECTION: u32 = 0xffffffffu;

// The weights of one direction: `n` (index, weight) pairs summing to 1.
struct DirectionWeights {
    index: array<u32, NEIGHBOURS>,
    weight: array<f32, NEIGHBOURS>,
    n: u32,
}

// Direction::angle_to: the angle between two unit vectors, atan2(|a x b|, a . b).
fn direction_angle_to(a: vec3<f32>, b: vec3<f32>) -> f32 {
    return atan2(length(cross(a, b)), dot(a, b));
}

// direction_weights_excluding: the weights of d over the `count` directions at `offset` but
// `exclude` (NO_DIRECTION: none excluded, `direction_weights`).
fn direction_weights_excluding(offset: u32, count: u32, d: vec3<f32>, exclude: u32) -> DirectionWeights {
    var best_index = array<u32, NEIGHBOURS>(NO_DIRECTION, NO_DIRECTION, NO_DIRECTION);
    var best_angle = array<f32, NEIGHBOURS>(F32_MAX, F32_MAX, F32_MAX);
    for (var i = 0u; i < count; i++) {
        if i == exclude {
            continue;
        }
        let o = offset + 3u * i;
        let m = vec3<f32>(planes[o], planes[o + 1u], planes[o + 2u]);
        let a = direction_angle_to(m, d);
        if a < best_angle[NEIGHBOURS - 1u] {
            var k = NEIGHBOURS - 1u;
            while k > 0u && best_angle[k - 1u] > a {
                best_index[k] = best_index[k - 1u];
                best_angle[k] = best_angle[k - 1u];
                k -= 1u;
            }
            best_index[k] = i;
            best_angle[k] = a;
        }
    }
    var out = DirectionWeights(array<u32, NEIGHBOURS>(0u, 0u, 0u), array<f32, NEIGHBOURS>(0.0, 0.0, 0.0), 0u);
    if best_angle[0] <= EXACT_ANGLE {
        out.index[0] = best_index[0];
        out.weight[0] = 1.0;
        out.n = 1u;
        return out;
    }
    var n = 0u;
    for (var k = 0u; k < NEIGHBOURS; k++) {
        if best_index[k] != NO_DIRECTION {
            n += 1u;
        }
    }
    var total = 0.0;
    for (var k = 0u; k < n; k++) {
        let w = 1.0 / (best_angle[k] * best_angle[k]);
        out.index[k] = best_index[k];
        out.weight[k] = w;
        total += w;
    }
    for (var k = 0u; k < n; k++) {
        out.weight[k] /= total;
    }
    out.n = n;
    return out;
}
