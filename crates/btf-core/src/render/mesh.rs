//! Triangle meshes with the shading frame a BTF needs: positions, normals, tangents with
//! handedness and one set of texture coordinates.
//!
//! The tangent frame: `tangent.xyz` points along increasing u, the bitangent is
//! `cross(normal, tangent.xyz) * tangent.w` (`w = +-1`) and points along increasing v, the
//! direction of the positional plane's rows; this is what MikkTSpace gives on the mesh's uv
//! (glTF files store the opposite sign, negated on load: [`super::gltf`]). The BTF's local
//! frame is (tangent, bitangent, normal) = (x, y, z), the generator's (x along texel columns,
//! y along rows, z up), so w = +1 shows the material as measured and w = -1 (mirrored uv, as
//! on a glTF mesh whose texture reads unmirrored) its mirror image, consistently in position
//! and direction.
//!
//! Built-in meshes carry analytic tangents (dP/du made orthogonal to the normal); loaded meshes
//! without tangents get MikkTSpace tangents ([`Mesh::generate_tangents`], the `bevy_mikktspace`
//! crate: a safe-Rust port, byte-identical to the reference C code). MikkTSpace assigns
//! tangents per face corner, so the mesh is unwelded first (three vertices per triangle), as
//! the glTF specification recommends; rejected: averaging per-corner results back onto shared
//! vertices, which differs from what every other tool computes.

use glam::{Vec2, Vec3, Vec4};

use crate::error::{Error, Result};

/// The most vertices (and, separately, triangle corners) a mesh may have: bounds what a file
/// can make us allocate (2^24 vertices are 0.8 GiB of vertex data).
pub const MAX_MESH_VERTICES: usize = 1 << 24;

/// A triangle mesh (all primitives of a scene merged; [`Mesh::primitives`] keeps where each
/// starts).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Positions (world).
    pub positions: Vec<Vec3>,
    /// Unit normals.
    pub normals: Vec<Vec3>,
    /// Unit tangents along increasing u, with the handedness in w (+-1).
    pub tangents: Vec<Vec4>,
    /// Texture coordinates (set 0): example units are `uv * uv_scale`.
    pub uv0: Vec<Vec2>,
    /// Three indices per triangle.
    pub indices: Vec<u32>,
    /// One entry per merged primitive: its name and its range of `indices`.
    pub primitives: Vec<(String, std::ops::Range<u32>)>,
    /// Where the uv wraps on the surface, in uv units along u and v (0: it does not): the UV
    /// sphere's and the cube sphere's u wraps at 1. [`Mesh::synthesis_period`] turns it into
    /// the synthesis period that makes the wrap seamless.
    pub uv_period: Vec2,
}

impl Mesh {
    /// Checks lengths, index ranges, finiteness and the limits.
    pub fn validate(&self) -> Result<()> {
        let n = self.positions.len();
        let bad = |why: String| Err(Error::InvalidArgument(format!("mesh: {why}")));
        if n == 0 || self.indices.is_empty() {
            return bad("no triangles".into());
        }
        if n > MAX_MESH_VERTICES || self.indices.len() > 3 * MAX_MESH_VERTICES {
            return bad(format!("{n} vertices, {} indices (at most {MAX_MESH_VERTICES} vertices)", self.indices.len()));
        }
        if self.normals.len() != n || self.tangents.len() != n || self.uv0.len() != n {
            return bad(format!(
                "{n} positions but {} normals, {} tangents, {} uvs",
                self.normals.len(),
                self.tangents.len(),
                self.uv0.len()
            ));
        }
        if !self.indices.len().is_multiple_of(3) {
            return bad(format!("{} indices is not a multiple of 3", self.indices.len()));
        }
        if let Some(i) = self.indices.iter().find(|&&i| i as usize >= n) {
            return bad(format!("index {i} out of range for {n} vertices"));
        }
        let finite = self.positions.iter().all(|p| p.is_finite())
            && self.normals.iter().all(|p| p.is_finite())
            && self.tangents.iter().all(|p| p.is_finite())
            && self.uv0.iter().all(|p| p.is_finite());
        if !finite {
            return bad("a vertex attribute is not finite".into());
        }
        Ok(())
    }

    /// Triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// The axis-aligned bounds (min, max) of the positions.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let lo = self.positions.iter().copied().fold(Vec3::splat(f32::INFINITY), Vec3::min);
        let hi = self.positions.iter().copied().fold(Vec3::splat(f32::NEG_INFINITY), Vec3::max);
        (lo, hi)
    }

    /// A square of side `size` in the xz plane at y = 0, normal +y, centred at the origin:
    /// u along +x, v along -z (so that (tangent, bitangent, normal) is right-handed, w = +1:
    /// the sample as measured, seen from above; row 0 of the positional plane lies at +z),
    /// uv in [0, 1]^2.
    pub fn plane(size: f32) -> Mesh {
        let h = 0.5 * size;
        let positions =
            vec![Vec3::new(-h, 0.0, h), Vec3::new(h, 0.0, h), Vec3::new(h, 0.0, -h), Vec3::new(-h, 0.0, -h)];
        let uv0 = vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)];
        let indices = vec![0, 1, 2, 0, 2, 3];
        Mesh {
            positions,
            normals: vec![Vec3::Y; 4],
            tangents: vec![Vec4::new(1.0, 0.0, 0.0, 1.0); 4],
            uv0,
            primitives: vec![("plane".into(), 0..6)],
            indices,
            uv_period: Vec2::ZERO,
        }
    }

    /// A UV sphere of `radius` at the origin with `segments` (>= 3) around and `rings` (>= 2)
    /// from pole to pole. u in [0, 1] around +y (the seam duplicated; u wraps at 1,
    /// [`Mesh::uv_period`]), v in [0, 1/2] from the north pole: one example unit spans the same
    /// arc length along both axes at the equator.
    pub fn sphere(radius: f32, segments: u32, rings: u32) -> Mesh {
        let (segments, rings) = (segments.max(3), rings.max(2));
        let mut m = Mesh { uv_period: Vec2::new(1.0, 0.0), ..Mesh::default() };
        for r in 0..=rings {
            let theta = std::f32::consts::PI * r as f32 / rings as f32;
            for s in 0..=segments {
                let phi = std::f32::consts::TAU * s as f32 / segments as f32;
                let n = Vec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
                // dP/dphi is along (-sin phi, 0, cos phi): defined at the poles too.
                let t = Vec3::new(-phi.sin(), 0.0, phi.cos());
                m.positions.push(radius * n);
                m.normals.push(n);
                // dP/dtheta (increasing v) = (cos t cos p, -sin t, cos t sin p); cross(n, t) is
                // along it, so w = +1.
                m.tangents.push(t.extend(1.0));
                m.uv0.push(Vec2::new(s as f32 / segments as f32, 0.5 * r as f32 / rings as f32));
            }
        }
        let row = segments + 1;
        for r in 0..rings {
            for s in 0..segments {
                let (a, b, c, d) = (r * row + s, r * row + s + 1, (r + 1) * row + s + 1, (r + 1) * row + s);
                m.indices.extend_from_slice(&[a, c, d, a, b, c]);
            }
        }
        m.primitives.push(("sphere".into(), 0..m.indices.len() as u32));
        m
    }

    /// A cube sphere of `radius` at the origin: each face of a cube, an `n` x `n` grid
    /// (n >= 1) spaced by equal angles, pushed onto the sphere. No pole pinches (a UV sphere's
    /// tangent frame turns a whole revolution around each pole, which shows as a star). Each
    /// face's uv is a square of side 1/4 (one uv unit spans four faces' arc, 2 pi r, as around
    /// the UV sphere's equator), laid out so that as many of the cube's 12 edges as a plane
    /// layout allows are continuous in uv: the four side faces +Z, +X, -Z, -X form a belt
    /// u in [0, 1), v in [1/4, 1/2) whose u wraps at 1 ([`Mesh::uv_period`], made seamless by a
    /// synthesis period), the top face lies above +Z and the bottom face below it. The other six
    /// edges (three around each cap) are uv seams: a closed cube layout cannot avoid them. Frames
    /// are exact: the tangent is the face's u axis projected onto the tangent plane (the
    /// direction of dP/du), the handedness that of dP/dv.
    pub fn cube_sphere(radius: f32, n: u32) -> Mesh {
        let n = n.max(1);
        let mut m = Mesh { uv_period: Vec2::new(1.0, 0.0), ..Mesh::default() };
        // (face centre, u axis, v axis, uv corner): e_u x e_v = centre, so each grid runs
        // counter-clockwise seen from outside; neighbours in the layout share their edge's
        // points at the same uv.
        let faces = [
            (Vec3::Z, Vec3::X, Vec3::Y, Vec2::new(0.0, 0.25)),
            (Vec3::X, Vec3::NEG_Z, Vec3::Y, Vec2::new(0.25, 0.25)),
            (Vec3::NEG_Z, Vec3::NEG_X, Vec3::Y, Vec2::new(0.5, 0.25)),
            (Vec3::NEG_X, Vec3::Z, Vec3::Y, Vec2::new(0.75, 0.25)),
            (Vec3::Y, Vec3::X, Vec3::NEG_Z, Vec2::new(0.0, 0.5)),
            (Vec3::NEG_Y, Vec3::X, Vec3::Z, Vec2::new(0.0, 0.0)),
        ];
        for (c, e_u, e_v, offset) in faces {
            debug_assert!((e_u.cross(e_v) - c).length() < 1e-6);
            let base = m.positions.len() as u32;
            for j in 0..=n {
                for i in 0..=n {
                    let (s, t) = (-1.0 + 2.0 * i as f32 / n as f32, -1.0 + 2.0 * j as f32 / n as f32);
                    let q = (c
                        + (s * std::f32::consts::FRAC_PI_4).tan() * e_u
                        + (t * std::f32::consts::FRAC_PI_4).tan() * e_v)
                        .normalize();
                    let tangent = (e_u - e_u.dot(q) * q).normalize();
                    let dv = e_v - e_v.dot(q) * q;
                    let w = if q.cross(tangent).dot(dv) >= 0.0 { 1.0 } else { -1.0 };
                    m.positions.push(radius * q);
                    m.normals.push(q);
                    m.tangents.push(tangent.extend(w));
                    m.uv0.push(offset + 0.25 * Vec2::new(i as f32, j as f32) / n as f32);
                }
            }
            let row = n + 1;
            for j in 0..n {
                for i in 0..n {
                    let a = base + j * row + i;
                    let (b, cc, d) = (a + 1, a + row + 1, a + row);
                    m.indices.extend_from_slice(&[a, b, cc, a, cc, d]);
                }
            }
        }
        m.primitives.push(("cube sphere".into(), 0..m.indices.len() as u32));
        m
    }

    /// The synthesis period that makes this mesh's uv wrap seamless at `uv_scale` example
    /// widths per uv unit: [`Mesh::uv_period`] times the scale, when that is a whole number of
    /// example widths; otherwise no period along that axis and a warning saying what shows and
    /// what to change.
    pub fn synthesis_period(&self, uv_scale: f32) -> (crate::synth::Period, Vec<String>) {
        synthesis_period(self.uv_period, uv_scale)
    }

    /// A draped cloth of side `size` over the xz plane: a heightfield with soft diagonal folds
    /// and a sag towards the middle, `n` x `n` quads, uv in [0, 1]^2 laid out like
    /// [`Mesh::plane`]. Normals and tangents are analytic (from the height's derivatives).
    pub fn cloth(size: f32, n: u32) -> Mesh {
        let n = n.max(2);
        // Height and its gradient, in units of `size`.
        let height = |x: f32, z: f32| -> (f32, Vec2) {
            let (a, k1) = (0.035, 9.0);
            let (b, k2) = (0.02, 15.0);
            let (c, k3) = (0.06, std::f32::consts::PI);
            let f1 = k1 * (x + 0.35 * z);
            let f2 = k2 * (z - 0.2 * x) + 1.3;
            let y = a * f1.sin() + b * f2.sin() + c * (k3 * x).cos() * (k3 * z).cos();
            let dx = a * k1 * f1.cos() - 0.2 * b * k2 * f2.cos() - c * k3 * (k3 * x).sin() * (k3 * z).cos();
            let dz = 0.35 * a * k1 * f1.cos() + b * k2 * f2.cos() - c * k3 * (k3 * x).cos() * (k3 * z).sin();
            (y, Vec2::new(dx, dz))
        };
        let mut m = Mesh::default();
        for j in 0..=n {
            for i in 0..=n {
                let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                let (x, z) = (u - 0.5, 0.5 - v);
                let (y, g) = height(x, z);
                m.positions.push(Vec3::new(x * size, y * size, z * size));
                // P(x, z) = (x, y(x, z), z) (scaled): dP/dx = (1, dy/dx, 0), dP/dz = (0, dy/dz, 1).
                let normal = Vec3::new(-g.x, 1.0, -g.y).normalize();
                let dpdu = Vec3::new(1.0, g.x, 0.0);
                let t = (dpdu - normal * normal.dot(dpdu)).normalize();
                let dpdv = -Vec3::new(0.0, g.y, 1.0);
                let w = if normal.cross(t).dot(dpdv) >= 0.0 { 1.0 } else { -1.0 };
                m.normals.push(normal);
                m.tangents.push(t.extend(w));
                m.uv0.push(Vec2::new(u, v));
            }
        }
        let row = n + 1;
        for j in 0..n {
            for i in 0..n {
                let (a, b, c, d) = (j * row + i, j * row + i + 1, (j + 1) * row + i + 1, (j + 1) * row + i);
                m.indices.extend_from_slice(&[a, b, c, a, c, d]);
            }
        }
        m.primitives.push(("cloth".into(), 0..m.indices.len() as u32));
        m
    }

    /// Applies an affine transform (positions by `m`, normals by its inverse transpose,
    /// tangents by `m`'s linear part; both renormalised). A transform with a negative
    /// determinant flips the triangle winding and the tangents' handedness.
    pub fn transform(&mut self, m: glam::Mat4) {
        let linear = glam::Mat3::from_mat4(m);
        let normal_matrix = linear.inverse().transpose();
        let flip = linear.determinant() < 0.0;
        for p in &mut self.positions {
            *p = m.transform_point3(*p);
        }
        for n in &mut self.normals {
            *n = (normal_matrix * *n).normalize_or_zero();
        }
        for t in &mut self.tangents {
            let w = if flip { -t.w } else { t.w };
            *t = (linear * t.truncate()).normalize_or_zero().extend(w);
        }
        if flip {
            for tri in self.indices.chunks_exact_mut(3) {
                tri.swap(1, 2);
            }
        }
    }

    /// Appends `other` (indices offset), keeping its primitive list.
    pub fn append(&mut self, other: Mesh) -> Result<()> {
        let base = self.positions.len();
        let first = self.indices.len() as u32;
        if base + other.positions.len() > MAX_MESH_VERTICES {
            return Err(Error::InvalidSize(format!("more than {MAX_MESH_VERTICES} vertices in one scene")));
        }
        self.positions.extend(other.positions);
        self.normals.extend(other.normals);
        self.tangents.extend(other.tangents);
        self.uv0.extend(other.uv0);
        self.indices.extend(other.indices.iter().map(|&i| i + base as u32));
        for (name, r) in other.primitives {
            self.primitives.push((name, r.start + first..r.end + first));
        }
        Ok(())
    }

    /// Replaces the tangents by MikkTSpace tangents (from positions, normals and uv0), after
    /// unwelding the mesh to three vertices per triangle (see the module docs). Triangles
    /// whose tangent MikkTSpace leaves undefined (degenerate, isolated) get any unit vector
    /// orthogonal to their normal, w = +1.
    pub fn generate_tangents(&mut self) -> Result<()> {
        if self.indices.len() > MAX_MESH_VERTICES {
            return Err(Error::InvalidSize(format!(
                "{} triangle corners: unwelding for MikkTSpace allows at most {MAX_MESH_VERTICES}",
                self.indices.len()
            )));
        }
        let pick = |v: &[Vec3]| self.indices.iter().map(|&i| v[i as usize]).collect::<Vec<_>>();
        let positions = pick(&self.positions);
        let normals = pick(&self.normals);
        let uv0: Vec<Vec2> = self.indices.iter().map(|&i| self.uv0[i as usize]).collect();
        let n = positions.len();
        let mut g = Unwelded { positions: &positions, normals: &normals, uv0: &uv0, tangents: vec![None; n] };
        bevy_mikktspace::generate_tangents(&mut g).map_err(|e| Error::InvalidArgument(format!("MikkTSpace: {e:?}")))?;
        self.tangents = g
            .tangents
            .iter()
            .zip(&normals)
            .map(|(t, nrm)| t.unwrap_or_else(|| nrm.any_orthonormal_vector().extend(1.0)))
            .collect();
        self.positions = positions;
        self.normals = normals;
        self.uv0 = uv0;
        self.indices = (0..n as u32).collect();
        Ok(())
    }
}

struct Unwelded<'a> {
    positions: &'a [Vec3],
    normals: &'a [Vec3],
    uv0: &'a [Vec2],
    tangents: Vec<Option<Vec4>>,
}

impl bevy_mikktspace::Geometry for Unwelded<'_> {
    fn num_faces(&self) -> usize {
        self.positions.len() / 3
    }
    fn num_vertices_of_face(&self, _face: usize) -> usize {
        3
    }
    fn position(&self, face: usize, vert: usize) -> [f32; 3] {
        self.positions[3 * face + vert].to_array()
    }
    fn normal(&self, face: usize, vert: usize) -> [f32; 3] {
        self.normals[3 * face + vert].to_array()
    }
    fn tex_coord(&self, face: usize, vert: usize) -> [f32; 2] {
        self.uv0[3 * face + vert].to_array()
    }
    fn set_tangent(&mut self, t: Option<bevy_mikktspace::TangentSpace>, face: usize, vert: usize) {
        self.tangents[3 * face + vert] = t.map(|t| Vec4::from_array(t.tangent_encoded()));
    }
}

/// [`Mesh::synthesis_period`] of a mesh whose uv wraps every `uv_period` uv units.
pub fn synthesis_period(uv_period: Vec2, uv_scale: f32) -> (crate::synth::Period, Vec<String>) {
    let mut warnings = Vec::new();

    let mut whole = [0u32; 2];
    for (axis, (name, p)) in [("u", uv_period.x), ("v", uv_period.y)].into_iter().enumerate() {
        if p <= 0.0 {
            continue;
        }
        let widths = p as f64 * uv_scale as f64;
        let rounded = widths.round();
        // f32 uv scales of whole numbers are exact; 1e-6 leaves a residual seam of at most that.
        if (widths - rounded).abs() < 1e-6 && rounded >= 1.0 && rounded <= crate::synth::period::MAX_PERIOD as f64 {
            whole[axis] = rounded as u32;
        } else {
            warnings.push(format!(
                "the mesh's uv wraps along {name} every {widths:.3} example widths (uv scale {uv_scale}), not a whole \
                 number from 1 to {}: synthesis cannot be periodic there and a seam shows where {name} = 0 meets \
                 {name} = {p}; a uv scale of {} makes it seamless",
                crate::synth::period::MAX_PERIOD,
                (rounded.clamp(1.0, crate::synth::period::MAX_PERIOD as f64) / p as f64)
            ));
        }
    }
    let period = crate::synth::Period::new(whole[0], whole[1]).expect("invariant: checked against MAX_PERIOD");
    (period, warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MikkTSpace against analytic tangents on a smooth mesh: both are dP/du made orthogonal
    /// to the normal, but MikkTSpace estimates dP/du from each triangle's edges (a chord of a
    /// 32-segment sphere deviates by about pi/32 / 2 ~ 0.05 rad) and averages the faces
    /// around a vertex. 0.1 in the unit vector (about 6 degrees) bounds that.
    const MIKKTSPACE_VS_ANALYTIC: f32 = 0.1;

    fn check_frames(m: &Mesh) {
        m.validate().unwrap();
        for i in 0..m.positions.len() {
            let (n, t) = (m.normals[i], m.tangents[i]);
            assert!((n.length() - 1.0).abs() < 1e-5 && (t.truncate().length() - 1.0).abs() < 1e-5, "vertex {i}");
            assert!(n.dot(t.truncate()).abs() < 1e-5, "vertex {i}: tangent not orthogonal to the normal");
            assert!(t.w == 1.0 || t.w == -1.0);
        }
    }

    /// For each triangle, the analytic tangent points along +du and the bitangent along +dv
    /// (the triangle's own uv gradient).
    fn check_uv_orientation(m: &Mesh) {
        for tri in m.indices.chunks_exact(3) {
            let [a, b, c] = [tri[0], tri[1], tri[2]].map(|i| i as usize);
            let (e1, e2) = (m.positions[b] - m.positions[a], m.positions[c] - m.positions[a]);
            let (d1, d2) = (m.uv0[b] - m.uv0[a], m.uv0[c] - m.uv0[a]);
            let det = d1.x * d2.y - d1.y * d2.x;
            // Degenerate in uv, or in position (the poles: sin(pi) is not 0 in f32).
            if det.abs() < 1e-12 || e1.cross(e2).length() <= 1e-5 * e1.length() * e2.length() {
                continue;
            }
            let dpdu = (e1 * d2.y - e2 * d1.y) / det;
            let dpdv = (e2 * d1.x - e1 * d2.x) / det;
            let n = m.normals[a];
            let t = m.tangents[a];
            let bt = n.cross(t.truncate()) * t.w;
            assert!(t.truncate().dot(dpdu) > 0.0, "tangent against du at triangle {tri:?}");
            assert!(bt.dot(dpdv) > 0.0, "bitangent against dv at triangle {tri:?}");
        }
    }

    #[test]
    fn cube_sphere_uv_is_continuous_but_for_three_edges_around_each_cap() {
        let m = Mesh::cube_sphere(1.0, 8);
        assert_eq!(m.uv_period, Vec2::new(1.0, 0.0));
        // Coincident vertices (the faces' shared edges) must have the same uv modulo the period,
        // except on the six edges a cube layout must cut: the caps' edges with +X, -Z, -X.
        let wrap = |uv: Vec2| Vec2::new(uv.x - uv.x.floor(), uv.y);
        let (mut continuous, mut cut) = (0, 0);
        for i in 0..m.positions.len() {
            for j in i + 1..m.positions.len() {
                if (m.positions[i] - m.positions[j]).length() > 1e-5 {
                    continue;
                }
                let d = wrap(m.uv0[i]) - wrap(m.uv0[j]);
                let d = Vec2::new(d.x - d.x.round(), d.y);
                if d.length() < 1e-5 {
                    continuous += 1;
                    continue;
                }
                cut += 1;
                let q = m.positions[i];
                let on_cap_edge = q.y.abs() >= q.x.abs().max(q.z.abs()) - 1e-5;
                let on_plus_z = q.z >= q.x.abs() - 1e-5;
                let corner = on_plus_z && (q.z - q.x.abs()).abs() < 1e-5;
                assert!(on_cap_edge && (!on_plus_z || corner), "a uv seam off the caps' three cut edges at {q}");
            }
        }
        // Six edges of 9 points are continuous (the belt's four, the caps' edges with +Z), six
        // are cut (7 inner points each, and the corners).
        assert!(continuous >= 6 * 9 && cut >= 6 * 7, "{continuous} continuous, {cut} cut");
        let (p, w) = m.synthesis_period(15.0);
        assert_eq!((p.u(), p.v(), w.len()), (15, 0, 0));
        let (p, w) = m.synthesis_period(15.5);
        assert!(p.is_none() && w.len() == 1 && w[0].contains("seam"), "{w:?}");
        assert!(Mesh::plane(1.0).synthesis_period(7.3).0.is_none());
    }

    #[test]
    fn built_in_meshes_have_consistent_frames() {
        for m in [Mesh::plane(2.0), Mesh::sphere(1.0, 24, 12), Mesh::cube_sphere(1.0, 6), Mesh::cloth(2.0, 16)] {
            check_frames(&m);
            check_uv_orientation(&m);
        }
        let c = Mesh::cube_sphere(2.0, 5);
        for (p, n) in c.positions.iter().zip(&c.normals) {
            assert!((p.length() - 2.0).abs() < 1e-5 && (*p / 2.0 - *n).length() < 1e-5);
        }
        let s = Mesh::sphere(2.0, 16, 8);
        for (p, n) in s.positions.iter().zip(&s.normals) {
            assert!((p.length() - 2.0).abs() < 1e-5 && (*p / 2.0 - *n).length() < 1e-5);
        }
        // Front faces wind counter-clockwise seen from the side the normal points to.
        for m in [Mesh::plane(1.0), Mesh::sphere(1.0, 8, 4), Mesh::cube_sphere(1.0, 3), Mesh::cloth(1.0, 4)] {
            for tri in m.indices.chunks_exact(3) {
                let [a, b, c] = [tri[0], tri[1], tri[2]].map(|i| m.positions[i as usize]);
                let face = (b - a).cross(c - a);
                if face.length() > 1e-5 * (b - a).length() * (c - a).length() {
                    assert!(face.dot(m.normals[tri[0] as usize]) > 0.0, "winding of {tri:?}");
                }
            }
        }
    }

    #[test]
    fn mikktspace_agrees_with_analytic_tangents() {
        for analytic in [Mesh::plane(1.0), Mesh::sphere(1.0, 32, 16), Mesh::cloth(1.0, 24)] {
            let mut m = analytic.clone();
            m.tangents.iter_mut().for_each(|t| *t = Vec4::ZERO);
            m.generate_tangents().unwrap();
            check_frames(&m);
            assert_eq!(m.indices.len(), analytic.indices.len());
            let mut worst = 0.0f32;
            for (k, &i) in analytic.indices.iter().enumerate() {
                let a = analytic.tangents[i as usize];
                let g = m.tangents[k];
                // The poles of the sphere: every triangle there has its own dP/du.
                if analytic.normals[i as usize].y.abs() > 0.99 {
                    continue;
                }
                assert_eq!(a.w, g.w, "handedness at corner {k}");
                worst = worst.max((a.truncate() - g.truncate()).length());
            }
            assert!(worst < MIKKTSPACE_VS_ANALYTIC, "MikkTSpace vs analytic: {worst} >= {MIKKTSPACE_VS_ANALYTIC}");
        }
        // Mirrored uvs give w = -1.
        let mut m = Mesh::plane(1.0);
        m.uv0.iter_mut().for_each(|uv| uv.y = 1.0 - uv.y);
        m.generate_tangents().unwrap();
        assert!(m.tangents.iter().all(|t| t.w == -1.0), "{:?}", m.tangents);
    }

    #[test]
    fn transform_keeps_frames_and_mirrors_flip_handedness() {
        let mut m = Mesh::cloth(1.0, 6);
        m.transform(glam::Mat4::from_scale_rotation_translation(
            Vec3::new(2.0, 0.5, 1.0),
            glam::Quat::from_rotation_y(0.7),
            Vec3::X,
        ));
        check_frames(&m);
        let mut mirrored = Mesh::plane(1.0);
        mirrored.transform(glam::Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
        check_frames(&mirrored);
        check_uv_orientation(&mirrored);
        assert!(mirrored.tangents.iter().all(|t| t.w == -1.0));
    }

    #[test]
    fn bad_meshes_are_errors() {
        let mut m = Mesh::plane(1.0);
        m.indices[2] = 99;
        assert!(m.validate().is_err());
        let mut m = Mesh::plane(1.0);
        m.uv0.pop();
        assert!(m.validate().is_err());
        let mut m = Mesh::plane(1.0);
        m.positions[0].x = f32::NAN;
        assert!(m.validate().is_err());
        assert!(Mesh::default().validate().is_err());
    }
}
