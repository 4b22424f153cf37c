// Positions on the infinite plane, exact at any distance: an integer cell (which copy of the
// example) plus a fraction in [0, 1) within it.
// CPU twin: crates/btf-core/src/position.rs (`PlanePoint`); host layout `GpuPlanePoint` in
// crates/btf-core/src/gpu_layout.rs.

// Must match `GpuPlanePoint` in crates/btf-core/src/gpu_layout.rs (16 bytes).
struct PlanePoint {
    cell: vec2<i32>,
    frac: vec2<f32>,
}

// PlanePoint::new: from a cell and any offset (carried into the cell so frac ends in [0, 1)).
fn plane_point_new(cell: vec2<i32>, offset: vec2<f32>) -> PlanePoint {
    let fl = floor(offset);
    var frac = offset - fl;
    var c = cell + vec2<i32>(fl);
    // offset - floor(offset) can round up to exactly 1.0 for tiny negative offsets.
    if frac.x >= 1.0 {
        frac.x = 0.0;
        c.x += 1;
    }
    if frac.y >= 1.0 {
        frac.y = 0.0;
        c.y += 1;
    }
    return PlanePoint(c, frac);
}

// PlanePoint::offset: this point moved by `delta` example widths.
fn plane_point_offset(p: PlanePoint, delta: vec2<f32>) -> PlanePoint {
    return plane_point_new(p.cell, p.frac + delta);
}
