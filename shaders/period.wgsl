// Periodic synthesis: the triangle grid and its vertex ids repeating after whole example widths
// along u and/or v (a closed surface whose uv wraps shows no seam).
// CPU twin: crates/btf-core/src/synth/period.rs (same names, same step order; its module docs
// derive the rescaled grid along u and the canonical vertex ids). Integer steps are exact on
// both sides; the f32 steps are multiplications and additions in the CPU's order.

// `Period` (host struct `GpuPeriod` in crates/btf-core/src/gpu_layout/synth.rs, 16 bytes): the
// period in example widths along u and v (0 = none), N_u = round(2 sqrt(3) P_u) and 1 / P_u.
struct GpuPeriod {
    u: u32,
    v: u32,
    ids_u: u32,
    inv_u: f32,
}

// rem_floor: a modulo b in [0, b) (b > 0).
fn rem_floor(a: i32, b: i32) -> i32 {
    let r = a % b;
    return select(r, r + b, r < 0);
}

// periodic_coord: floor and fract of the skewed coordinates of pos on the periodic grid.
fn periodic_coord(pos: PlanePoint, period: GpuPeriod) -> SkewedCoord {
    let cell_y = select(pos.cell.y, rem_floor(pos.cell.y, i32(period.v)), period.v > 0u);
    if period.u == 0u {
        return skewed_coord(PlanePoint(vec2<i32>(pos.cell.x, cell_y), pos.frac));
    }
    let cell_x = u32(rem_floor(pos.cell.x, i32(period.u)));
    let num = period.ids_u * cell_x;
    let quotient = num / period.u;
    let remainder = num - quotient * period.u;
    let rate = f32(period.ids_u) * period.inv_u;
    let tx = f32(remainder) * period.inv_u + rate * pos.frac.x - 2.0 * pos.frac.y;
    let int_x = i32(quotient) - cell_y * 2;
    let int_y = cell_y * 4;
    return split_skewed(vec2<i32>(int_x, int_y), vec2<f32>(tx, 4.0 * pos.frac.y));
}

// canonical_vertex: the representative of vertex under the period: 0 <= id.y < 4 P_v (moving
// id.x by 2 P_v per 4 P_v in id.y), then id.x modulo N_u.
fn canonical_vertex(vertex: vec2<i32>, period: GpuPeriod) -> vec2<i32> {
    var id = vertex;
    if period.v > 0u {
        let rows = 4 * i32(period.v);
        let y = rem_floor(id.y, rows);
        let turns = (id.y - y) / rows;
        id = vec2<i32>(id.x + turns * (2 * i32(period.v)), y);
    }
    if period.u > 0u {
        id.x = rem_floor(id.x, i32(period.ids_u));
    }
    return id;
}

// periodic_grid: the triangle of pos on the periodic grid, with canonical vertex ids (the
// aperiodic triangle_grid without a period).
fn periodic_grid(pos: PlanePoint, period: GpuPeriod) -> TriangleGrid {
    if period.u == 0u && period.v == 0u {
        return triangle_grid(pos);
    }
    let sc = periodic_coord(pos, period);
    var g = triangle_of(sc.base, sc.f);
    for (var i = 0u; i < 3u; i++) {
        g.vertex[i] = canonical_vertex(g.vertex[i], period);
    }
    return g;
}
