// The equilateral triangle grid shared by histogram-preserving blending and hex-tiling, exact at
// any distance from the origin.
// CPU twin: crates/btf-core/src/synth/triangle_grid.rs (same names, same step order; see its
// module docs for the grid, the skew and the fixed point). Of the skewed coordinates only
// 2 sqrt(3) cell.x is not an integer combination of the cell: it is formed in 32.32 fixed
// point with u32 arithmetic (WGSL has no 64-bit integers); vertex ids are wrapping i32; only
// O(1) fractions go through f32. Float constants are written as hex literals, the exact bits
// of the CPU's f32 constants (a decimal literal would be rounded by the shader compiler).

// 2 sqrt(3) (triangle_grid::GRID_SCALE = 3.4641016).
const GRID_SCALE: f32 = 0x1.bb67aep+1f;
// 1 / GRID_SCALE as the CPU rounds it (0.28867513).
const INV_GRID_SCALE: f32 = 0x1.279a74p-2f;
// The fractional part of 2 sqrt(3) in 0.32 fixed point (triangle_grid::SCALE_FRAC_FIXED).
const SCALE_FRAC_FIXED: u32 = 0x76cf5d0bu;
// Circumradius of a vertex's hexagonal support, example widths (triangle_grid::TILE_RADIUS).
const TILE_RADIUS: f32 = 0x1.279a74p-2f;
// sqrt(3) / 2 (0.8660254).
const HALF_SQRT3: f32 = 0x1.bb67aep-1f;

// `TriangleGrid`: the triangle that contains a query: three vertices, their weights, and where
// the query lies relative to each vertex's tile centre.
struct TriangleGrid {
    // Barycentric weights (w1, w2, w3): non-negative, summing to 1.
    w: vec3<f32>,
    // Vertex ids (integer points of skewed space, wrapping i32).
    vertex: array<vec2<i32>, 3>,
    // uv minus the tile centre of each vertex, example widths.
    rel: array<vec2<f32>, 3>,
}

// mul_wide_u32: the 64-bit product of two u32 as (high word, low word), from 16-bit limbs.
fn mul_wide_u32(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let lo = (p00 & 0xffffu) | (mid << 16u);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, lo);
}

// `skewed_coord`'s result: floor (wrapping i32) and fract of the skewed coordinates.
struct SkewedCoord {
    base: vec2<i32>,
    f: vec2<f32>,
}

// skewed_coord: floor and fract of the skewed coordinates of pos, exactly.
fn skewed_coord(pos: PlanePoint) -> SkewedCoord {
    // 2 sqrt(3) cell.x = 3 cell.x + (SCALE_FRAC_FIXED cell.x) / 2^32, the product in 32.32.
    let cx = pos.cell.x;
    // cx.unsigned_abs(): i32::MIN gives 2^31, as on the CPU.
    let cx_bits = bitcast<u32>(cx);
    let cx_abs = select(cx_bits, 0u - cx_bits, cx < 0);
    let wide = mul_wide_u32(SCALE_FRAC_FIXED, cx_abs);
    var hi = wide.x;
    var lo = wide.y;
    if cx < 0 {
        let borrow = select(0u, 1u, lo == 0u);
        lo = (~lo) + 1u;
        hi = (~hi) + borrow;
    }
    let int_x = cx * 3 + bitcast<i32>(hi) - pos.cell.y * 2;
    let lo_frac = f32(lo >> 8u) * (1.0 / 16777216.0);
    let tx = lo_frac + GRID_SCALE * pos.frac.x - 2.0 * pos.frac.y;
    let int_y = pos.cell.y * 4;
    let ty = 4.0 * pos.frac.y;
    return split_skewed(vec2<i32>(int_x, int_y), vec2<f32>(tx, ty));
}

// split_skewed: floor and fract of the skewed coordinates whole + t (integer part, O(1) f32
// part), with wrapping vertex ids.
fn split_skewed(whole: vec2<i32>, t: vec2<f32>) -> SkewedCoord {
    let int_x = whole.x;
    let int_y = whole.y;
    let fl = floor(t);
    var f = t - fl;
    var base = vec2<i32>(int_x + i32(fl.x), int_y + i32(fl.y));
    // t - floor(t) rounds up to 1.0 for tiny negative t.
    if f.x >= 1.0 {
        f.x = 0.0;
        base.x += 1;
    }
    if f.y >= 1.0 {
        f.y = 0.0;
        base.y += 1;
    }
    return SkewedCoord(base, f);
}

// unskew: a skewed-space offset (vertex to query) back in uv units: the inverse skew, then the
// scale.
fn unskew(ds: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(ds.x + 0.5 * ds.y, HALF_SQRT3 * ds.y) * INV_GRID_SCALE;
}

// triangle_grid: the triangle of pos, its vertices, weights and offsets from the tile centres
// (Mikkelsen's branch-free form: s = step(0, -z), s2 = 2s - 1).
fn triangle_grid(pos: PlanePoint) -> TriangleGrid {
    let sc = skewed_coord(pos);
    return triangle_of(sc.base, sc.f);
}

// triangle_of: the triangle at skewed coordinates base_id + f (f in [0, 1)^2).
fn triangle_of(base_id: vec2<i32>, f: vec2<f32>) -> TriangleGrid {
    let z = 1.0 - f.x - f.y;
    let s = select(0.0, 1.0, -z >= 0.0);
    let s2 = 2.0 * s - 1.0;
    let w1 = -z * s2;
    let w2 = s - f.y * s2;
    let w3 = s - f.x * s2;
    let si = i32(s);
    let d1 = vec2<i32>(si, si);
    let d2 = vec2<i32>(si, 1 - si);
    let d3 = vec2<i32>(1 - si, si);
    let vertex1 = base_id + d1;
    let vertex2 = base_id + d2;
    let vertex3 = base_id + d3;
    return TriangleGrid(
        vec3<f32>(w1, w2, w3),
        array<vec2<i32>, 3>(vertex1, vertex2, vertex3),
        array<vec2<f32>, 3>(unskew(f - vec2<f32>(d1)), unskew(f - vec2<f32>(d2)), unskew(f - vec2<f32>(d3))),
    );
}
