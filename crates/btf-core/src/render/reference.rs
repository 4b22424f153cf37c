//! The CPU reference renderer: one ray per pixel centre, then the same G-buffer and shading
//! rules as the GPU ([`super::gbuffer_texel`], [`super::shade_batch`]).
//!
//! - [`plane_gbuffer`] / [`render_plane`]: the plane scene ([`Mesh::plane`]) as the exact
//!   infinite plane y = 0 cut to its square.
//! - [`mesh_gbuffer`] / [`render_mesh`]: any [`Mesh`] (sphere, cloth, glTF): rays against its
//!   triangles through a bounding-volume hierarchy, the nearest hit inside the camera's depth
//!   range (as the rasteriser clips) wins, and its vertex attributes are blended with the hit's
//!   barycentric coordinates (the perspective-correct weights the rasteriser interpolates with).
//!
//! The footprint follows the rasteriser's `dpdxFine` / `dpdyFine` exactly: pixels are paired
//! in 2 x 2 quads, and both pixels of a pair get the difference of uv * uv_scale between the
//! pair's odd and even pixel (same row for x, same column for y). The rasteriser's helper
//! invocations extrapolate the attributes of the triangle being drawn, so the rays through the
//! two pixel centres are intersected with the plane of the triangle this pixel hit (for the
//! plane scene: the infinite plane y = 0), inside the triangle or not. The footprint is the
//! longer of the two differences.
//!
//! Edges differ from the rasteriser by design (its coverage rules against a ray's inside test),
//! and so may the surface seen where two surfaces are closer than the depth buffer resolves.

use glam::{Vec2, Vec3, Vec4};
use rayon::prelude::*;

use super::{
    EvalFn, GBufferTexel, Mesh, RenderSettings, SurfacePoint, check_source, gbuffer_texel, shade_batch,
    shade_batch_with,
};
use crate::error::Result;
use crate::image::Image;
use crate::model::PositionalFeatures;
use crate::model::neural::NeuralModel;

/// Where the ray through image point `pixel` meets the plane y = 0 (any distance ahead), as
/// (world position, uv of [`super::Mesh::plane`] of side `size`).
fn hit(settings: &RenderSettings, size: f32, pixel: Vec2) -> Option<(Vec3, Vec2)> {
    let c = &settings.camera;
    let d = c.ray_direction(pixel, settings.width, settings.height);
    if d.y.abs() < 1e-12 {
        return None;
    }
    let t = -c.eye.y / d.y;
    if t.is_nan() || t <= 0.0 {
        return None;
    }
    let p = c.eye + t * d;
    let h = 0.5 * size;
    Some((p, Vec2::new((p.x + h) / size, (h - p.z) / size)))
}

/// The footprint of pixel (x, y), as `dpdxFine` / `dpdyFine` give it: the longer of the uv *
/// `uv_scale` differences between the odd and the even pixel of its 2 x 2 quad, along its row
/// and along its column; `uv_at` is the uv seen through an image point (`None`: no value there,
/// that axis does not count).
fn quad_footprint(x: usize, y: usize, uv_scale: f32, uv_at: impl Fn(Vec2) -> Option<Vec2>) -> f32 {
    let centre = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
    let (x0, y0) = ((x & !1) as f32 + 0.5, (y & !1) as f32 + 0.5);
    let pairs = [
        (Vec2::new(x0, centre.y), Vec2::new(x0 + 1.0, centre.y)),
        (Vec2::new(centre.x, y0), Vec2::new(centre.x, y0 + 1.0)),
    ];
    let mut footprint = 0.0f32;
    for (even, odd) in pairs {
        if let (Some(a), Some(b)) = (uv_at(even), uv_at(odd)) {
            footprint = footprint.max(((b - a) * uv_scale).length());
        }
    }
    footprint
}

/// The G-buffer of the plane scene: one texel per pixel, rows top to bottom.
pub fn plane_gbuffer(settings: &RenderSettings, size: f32) -> Result<Vec<GBufferTexel>> {
    settings.validate()?;
    let (w, h) = (settings.width as usize, settings.height as usize);
    let h_size = 0.5 * size;
    let mut out = vec![GBufferTexel::UNCOVERED; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, texel) in row.iter_mut().enumerate() {
            let centre = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let Some((p, uv)) = hit(settings, size, centre) else { continue };
            if p.x.abs() > h_size || p.z.abs() > h_size {
                continue;
            }
            let footprint = quad_footprint(x, y, settings.uv_scale, |px| hit(settings, size, px).map(|h| h.1));
            let s = SurfacePoint { position: p, normal: Vec3::Y, tangent: Vec4::new(1.0, 0.0, 0.0, 1.0), uv };
            *texel = gbuffer_texel(&s, footprint, settings.camera.eye, &settings.light, settings.uv_scale);
        }
    });
    Ok(out)
}

/// Renders the plane of side `size` with `model` (f_U from `source`) into a linear HDR image.
/// Errors on invalid settings or a source whose channels differ from the model's f_U.
pub fn render_plane(
    model: &NeuralModel,
    source: &dyn PositionalFeatures,
    settings: &RenderSettings,
    size: f32,
) -> Result<Image> {
    shaded(model, source, settings, || plane_gbuffer(settings, size))
}

/// Checks `source` against `model`, then shades the G-buffer `gbuffer` makes into an HDR image.
fn shaded(
    model: &NeuralModel,
    source: &dyn PositionalFeatures,
    settings: &RenderSettings,
    gbuffer: impl FnOnce() -> Result<Vec<GBufferTexel>>,
) -> Result<Image> {
    check_source(model, source)?;
    let texels = gbuffer()?;
    let mut rgb = vec![Vec3::ZERO; texels.len()];
    shade_batch(model, source, &texels, &settings.light, &mut rgb);
    Image::from_pixels(settings.width, settings.height, rgb)
}

/// Renders the plane of side `size` with any BTF (`eval`: a model, or a procedural material's
/// [`crate::generate::ProceduralBtf::eval_queries`], the ground truth) into a linear HDR image.
pub fn render_plane_with(eval: &EvalFn<'_>, settings: &RenderSettings, size: f32) -> Result<Image> {
    let texels = plane_gbuffer(settings, size)?;
    let mut rgb = vec![Vec3::ZERO; texels.len()];
    shade_batch_with(eval, &texels, &settings.light, &mut rgb);
    Image::from_pixels(settings.width, settings.height, rgb)
}

/// Renders `mesh` with any BTF (see [`render_plane_with`]) by ray casting.
pub fn render_mesh_with(eval: &EvalFn<'_>, mesh: &Mesh, settings: &RenderSettings) -> Result<Image> {
    let texels = mesh_gbuffer(mesh, settings)?;
    let mut rgb = vec![Vec3::ZERO; texels.len()];
    shade_batch_with(eval, &texels, &settings.light, &mut rgb);
    Image::from_pixels(settings.width, settings.height, rgb)
}

/// The gain of [`TruthComparison::difference`].
pub const TRUTH_DIFFERENCE_GAIN: f32 = 4.0;

/// A render of a model against the same render of the material itself (a procedural
/// material's ground truth: [`render_plane_with`] / [`render_mesh_with`] of its
/// `eval_queries`), as `btf render --truth` and the viewer's compare view show it.
#[derive(Clone, Debug)]
pub struct TruthComparison {
    /// |model - truth| x [`TRUTH_DIFFERENCE_GAIN`] per pixel (linear).
    pub difference: Image,
    /// PSNR over the pixels either render covers (linear radiance, peak 1), dB.
    pub psnr: f64,
    /// How many pixels either render covers.
    pub pixels: usize,
}

/// Compares a model's render with the truth's (same size and settings).
pub fn compare_with_truth(model: &Image, truth: &Image) -> Result<TruthComparison> {
    if (model.width(), model.height()) != (truth.width(), truth.height()) {
        return Err(crate::error::Error::InvalidArgument(format!(
            "comparing a {}x{} render with a {}x{} truth: the same size is needed",
            model.width(),
            model.height(),
            truth.width(),
            truth.height()
        )));
    }
    let mut difference = truth.clone();
    let (mut se, mut pixels) = (0.0f64, 0usize);
    for (d, (m, t)) in difference.pixels_mut().iter_mut().zip(model.pixels().iter().zip(truth.pixels())) {
        let e = *m - *t;
        if m.max_element() > 0.0 || t.max_element() > 0.0 {
            se += e.dot(e) as f64;
            pixels += 1;
        }
        *d = e.abs() * TRUTH_DIFFERENCE_GAIN;
    }
    let psnr = crate::metrics::psnr_from_mse(se / (3 * pixels.max(1)) as f64, 1.0);
    Ok(TruthComparison { difference, psnr, pixels })
}

/// Triangles per leaf of the hierarchy at most.
const LEAF_TRIANGLES: usize = 4;

/// A node of [`Bvh`]: a box and either two children (`count` = 0: nodes `first` and `right`)
/// or `count` triangles from `first` in [`Bvh::triangles`].
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: Vec3,
    hi: Vec3,
    right: u32,
    first: u32,
    count: u32,
}

/// A bounding-volume hierarchy over a mesh's triangles (median splits on the longest axis of
/// the centroids' box).
struct Bvh {
    nodes: Vec<Node>,
    /// Triangle indices in leaf order.
    triangles: Vec<u32>,
}

impl Bvh {
    fn new(mesh: &Mesh) -> Bvh {
        let n = mesh.indices.len() / 3;
        let centroids: Vec<Vec3> = (0..n as u32).map(|t| corners(mesh, t).iter().sum::<Vec3>() / 3.0).collect();
        let mut bvh =
            Bvh { nodes: Vec::with_capacity(2 * n.div_ceil(LEAF_TRIANGLES)), triangles: (0..n as u32).collect() };
        // Explicit stack of (node index, range of `triangles`): no recursion depth to worry about.
        let mut todo = vec![(bvh.push_node(mesh, 0, n), 0usize, n)];
        while let Some((node, start, end)) = todo.pop() {
            if end - start <= LEAF_TRIANGLES {
                continue;
            }
            let (lo, hi) =
                bvh.triangles[start..end].iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &t| {
                    (lo.min(centroids[t as usize]), hi.max(centroids[t as usize]))
                });
            let extent = hi - lo;
            let axis = if extent.x >= extent.y && extent.x >= extent.z {
                0
            } else if extent.y >= extent.z {
                1
            } else {
                2
            };
            let mid = start + (end - start) / 2;
            bvh.triangles[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
                centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis])
            });
            let left = bvh.push_node(mesh, start, mid);
            let right = bvh.push_node(mesh, mid, end);
            let n = &mut bvh.nodes[node as usize];
            (n.count, n.first, n.right) = (0, left, right);
            todo.push((right, mid, end));
            todo.push((left, start, mid));
        }
        bvh
    }

    /// Appends a leaf over `triangles[start..end]` (split later when large) and returns its index.
    fn push_node(&mut self, mesh: &Mesh, start: usize, end: usize) -> u32 {
        let (lo, hi) = self.triangles[start..end].iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &t| {
            corners(mesh, t).iter().fold((lo, hi), |(lo, hi), &p| (lo.min(p), hi.max(p)))
        });
        self.nodes.push(Node { lo, hi, right: 0, first: start as u32, count: (end - start) as u32 });
        (self.nodes.len() - 1) as u32
    }
}

/// Where `origin + t * dir` meets the plane of triangle (a, b, c): (t, b1, b2) with the point at
/// (1 - b1 - b2) a + b1 b + b2 c (Moller-Trumbore), inside the triangle or not; `None` when the
/// ray is parallel to the plane.
fn plane_hit(origin: Vec3, dir: Vec3, [a, b, c]: [Vec3; 3]) -> Option<(f32, f32, f32)> {
    let (e1, e2) = (b - a, c - a);
    let p = dir.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-20 {
        return None;
    }
    let inv = 1.0 / det;
    let s = origin - a;
    let b1 = s.dot(p) * inv;
    let q = s.cross(e1);
    let b2 = dir.dot(q) * inv;
    let t = e2.dot(q) * inv;
    Some((t, b1, b2))
}

/// The nearest hit of the ray with a triangle of `mesh` whose depth along `forward` is in
/// `range`: (triangle, t, b1, b2).
fn nearest_hit(
    mesh: &Mesh,
    bvh: &Bvh,
    origin: Vec3,
    dir: Vec3,
    forward: Vec3,
    range: (f32, f32),
    stack: &mut Vec<u32>,
) -> Option<(u32, f32, f32, f32)> {
    // t along the unit ray = depth / cos(angle to the viewing direction).
    let cos = dir.dot(forward);
    if cos <= 0.0 {
        return None;
    }
    let (t_min, mut t_max) = (range.0 / cos, range.1 / cos);
    let inv = dir.recip();
    let mut best = None;
    stack.clear();
    stack.push(0);
    while let Some(i) = stack.pop() {
        let node = bvh.nodes[i as usize];
        let (a, b) = ((node.lo - origin) * inv, (node.hi - origin) * inv);
        let (near, far) = (a.min(b).max_element().max(t_min), a.max(b).min_element().min(t_max));
        if near > far {
            continue;
        }
        if node.count == 0 {
            stack.push(node.right);
            stack.push(node.first);
            continue;
        }
        for &t in &bvh.triangles[node.first as usize..(node.first + node.count) as usize] {
            let Some((d, b1, b2)) = plane_hit(origin, dir, corners(mesh, t)) else { continue };
            if b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0 && d >= t_min && d < t_max {
                t_max = d;
                best = Some((t, d, b1, b2));
            }
        }
    }
    best
}

/// The corners of triangle `t` of `mesh`.
fn corners(mesh: &Mesh, t: u32) -> [Vec3; 3] {
    let i = &mesh.indices[3 * t as usize..3 * t as usize + 3];
    [mesh.positions[i[0] as usize], mesh.positions[i[1] as usize], mesh.positions[i[2] as usize]]
}

/// The vertex attributes of triangle `t` of `mesh` blended at barycentric (b1, b2).
fn surface_point(mesh: &Mesh, t: u32, b1: f32, b2: f32) -> SurfacePoint {
    let i = &mesh.indices[3 * t as usize..3 * t as usize + 3];
    let (i0, i1, i2) = (i[0] as usize, i[1] as usize, i[2] as usize);
    let b0 = 1.0 - b1 - b2;
    SurfacePoint {
        position: b0 * mesh.positions[i0] + b1 * mesh.positions[i1] + b2 * mesh.positions[i2],
        normal: b0 * mesh.normals[i0] + b1 * mesh.normals[i1] + b2 * mesh.normals[i2],
        tangent: b0 * mesh.tangents[i0] + b1 * mesh.tangents[i1] + b2 * mesh.tangents[i2],
        uv: b0 * mesh.uv0[i0] + b1 * mesh.uv0[i1] + b2 * mesh.uv0[i2],
    }
}

/// The G-buffer of `mesh` (validated first): one texel per pixel, rows top to bottom.
pub fn mesh_gbuffer(mesh: &Mesh, settings: &RenderSettings) -> Result<Vec<GBufferTexel>> {
    settings.validate()?;
    mesh.validate()?;
    let bvh = Bvh::new(mesh);
    let c = &settings.camera;
    let forward = (c.target - c.eye).normalize();
    let range = c.depth_range();
    let (w, h) = (settings.width as usize, settings.height as usize);
    let ray = |px: Vec2| c.ray_direction(px, settings.width, settings.height);
    let mut out = vec![GBufferTexel::UNCOVERED; w * h];
    out.par_chunks_mut(w).enumerate().for_each_init(Vec::new, |stack, (y, row)| {
        for (x, texel) in row.iter_mut().enumerate() {
            let centre = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let Some((t, _, b1, b2)) = nearest_hit(mesh, &bvh, c.eye, ray(centre), forward, range, stack) else {
                continue;
            };
            let corners = corners(mesh, t);
            // uv where the ray through `px` meets this triangle's plane (the helper lanes' value).
            let uv_at = |px: Vec2| {
                plane_hit(c.eye, ray(px), corners)
                    .filter(|h| h.0 > 0.0)
                    .map(|(_, b1, b2)| surface_point(mesh, t, b1, b2).uv)
            };
            let footprint = quad_footprint(x, y, settings.uv_scale, uv_at);
            let s = surface_point(mesh, t, b1, b2);
            *texel = gbuffer_texel(&s, footprint, c.eye, &settings.light, settings.uv_scale);
        }
    });
    Ok(out)
}

/// Renders `mesh` with `model` (f_U from `source`) into a linear HDR image by ray casting
/// ([`mesh_gbuffer`]). Errors on invalid settings or mesh, or a source whose channels differ
/// from the model's f_U.
pub fn render_mesh(
    model: &NeuralModel,
    source: &dyn PositionalFeatures,
    mesh: &Mesh,
    settings: &RenderSettings,
) -> Result<Image> {
    shaded(model, source, settings, || mesh_gbuffer(mesh, settings))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Camera, Light};

    #[test]
    fn looking_straight_down_covers_the_centre_with_linear_uv() {
        let s = RenderSettings {
            width: 32,
            height: 32,
            camera: Camera::orbit(Vec3::ZERO, 2.0, 0.0, 89.5, 30.0),
            light: Light::from_angles_deg(0.0, 45.0, Vec3::ONE),
            uv_scale: 3.0,
            exposure: 1.0,
        };
        let g = plane_gbuffer(&s, 2.0).unwrap();
        assert!(g.iter().all(|t| t.covered), "a 30-degree view 2 units above a 2-unit plane sees only the plane");
        let c = g[16 * 32 + 16];
        // Near the centre uv is about 0.5 * 3 example widths.
        let p = c.pos.cell.as_vec2() + c.pos.frac;
        assert!((p - Vec2::splat(1.5)).abs().max_element() < 0.05, "{p}");
        // Footprint: the image spans 2 * 2 * tan(15 deg) = 1.07 world units, 32 pixels, times 3 / 2.
        let expected = 2.0 * 2.0 * 15f32.to_radians().tan() / 32.0 * 1.5;
        assert!((c.footprint - expected).abs() < 0.02 * expected, "{} vs {expected}", c.footprint);
        assert!(c.view.z > 0.99 && c.light.z > 0.7);
        // Seen from below, everything is below the horizon.
        let below = RenderSettings { camera: Camera::orbit(Vec3::ZERO, 2.0, 0.0, -60.0, 30.0), ..s };
        assert!(plane_gbuffer(&below, 2.0).unwrap().iter().all(|t| !t.lit()));
    }

    /// The plane mesh ray-cast as triangles against the exact plane path: float rounding of two
    /// intersection formulas (example widths and unit-vector components).
    const MESH_VS_PLANE_TOLERANCE: f64 = 2e-5;

    #[test]
    fn the_plane_mesh_ray_cast_matches_the_exact_plane() {
        let s = RenderSettings {
            width: 40,
            height: 30,
            camera: Camera::orbit(Vec3::ZERO, 2.6, 35.0, 35.0, 50.0),
            light: Light::Point { position: Vec3::new(0.3, 0.8, 0.4), intensity: Vec3::ONE },
            uv_scale: 3.0,
            exposure: 1.0,
        };
        let exact = plane_gbuffer(&s, 2.0).unwrap();
        let cast = mesh_gbuffer(&Mesh::plane(2.0), &s).unwrap();
        let both = exact.iter().zip(&cast).filter(|(a, b)| a.covered && b.covered).count();
        let differ = exact.iter().zip(&cast).filter(|(a, b)| a.covered != b.covered).count();
        assert!(both > 40 * 30 / 4, "{both} pixels covered by both");
        assert!(differ <= 2, "coverage differs at {differ} pixels (only pixel centres on the edge may)");
        for (a, b) in exact.iter().zip(&cast).filter(|(a, b)| a.covered && b.covered) {
            let d = [
                (a.pos.to_f64() - b.pos.to_f64()).abs().max_element(),
                (a.view - b.view).abs().max_element() as f64,
                (a.light - b.light).abs().max_element() as f64,
                ((a.footprint - b.footprint) / a.footprint) as f64,
            ];
            assert!(d.iter().all(|&e| e.abs() <= MESH_VS_PLANE_TOLERANCE), "{d:?}");
        }
        // Seen from below the plane's back faces are hit, and are below the horizon.
        let below = RenderSettings { camera: Camera::orbit(Vec3::ZERO, 2.0, 0.0, -60.0, 30.0), ..s };
        let g = mesh_gbuffer(&Mesh::plane(2.0), &below).unwrap();
        assert!(g.iter().any(|t| t.covered) && g.iter().all(|t| !t.lit()));
    }

    #[test]
    fn the_nearest_surface_inside_the_depth_range_wins() {
        let s = RenderSettings {
            width: 16,
            height: 16,
            camera: Camera::orbit(Vec3::ZERO, 3.0, 0.0, 89.0, 20.0),
            light: Light::from_angles_deg(0.0, 45.0, Vec3::ONE),
            uv_scale: 1.0,
            exposure: 1.0,
        };
        // Planes at y = 0, y = 0.5 (uv + 0.25) and just in front of the eye, closer than the
        // near plane (1e-3 of the camera's distance; uv + 0.5).
        let near = s.camera.depth_range().0;
        let mut m = Mesh::plane(2.0);
        for (y, shift) in [(0.5, 0.25), (s.camera.eye.y - 0.5 * near, 0.5)] {
            let mut p = Mesh::plane(2.0);
            p.positions.iter_mut().for_each(|q| q.y = y);
            p.uv0.iter_mut().for_each(|uv| *uv += shift);
            let n = m.positions.len() as u32;
            m.positions.extend(p.positions);
            m.normals.extend(p.normals);
            m.tangents.extend(p.tangents);
            m.uv0.extend(p.uv0);
            m.indices.extend(p.indices.iter().map(|i| i + n));
        }
        m.primitives = vec![("three planes".into(), 0..m.indices.len() as u32)];
        let c = mesh_gbuffer(&m, &s).unwrap()[8 * 16 + 8];
        let uv = c.pos.cell.as_vec2() + c.pos.frac;
        assert!((uv - Vec2::splat(0.75)).abs().max_element() < 0.05, "not the upper plane's uv: {uv}");
    }

    #[test]
    fn the_hierarchy_finds_the_same_hits_as_testing_every_triangle() {
        let s = RenderSettings {
            width: 48,
            height: 36,
            camera: Camera::orbit(Vec3::ZERO, 2.5, 30.0, 35.0, 50.0),
            light: Light::from_angles_deg(0.0, 45.0, Vec3::ONE),
            uv_scale: 1.0,
            exposure: 1.0,
        };
        let c = &s.camera;
        let forward = (c.target - c.eye).normalize();
        for mesh in [Mesh::sphere(1.0, 24, 12), Mesh::cloth(2.0, 24)] {
            let bvh = Bvh::new(&mesh);
            assert!(bvh.nodes.len() > 10, "a hierarchy of {} nodes", bvh.nodes.len());
            let n = (mesh.indices.len() / 3) as u32;
            let flat = Bvh {
                nodes: vec![Node { lo: Vec3::splat(-1e30), hi: Vec3::splat(1e30), right: 0, first: 0, count: n }],
                triangles: (0..n).collect(),
            };
            let (mut stack, mut hits) = (Vec::new(), 0);
            for y in 0..s.height {
                for x in 0..s.width {
                    let d = c.ray_direction(Vec2::new(x as f32 + 0.5, y as f32 + 0.5), s.width, s.height);
                    let a = nearest_hit(&mesh, &bvh, c.eye, d, forward, c.depth_range(), &mut stack);
                    let b = nearest_hit(&mesh, &flat, c.eye, d, forward, c.depth_range(), &mut stack);
                    assert_eq!(a, b, "pixel ({x}, {y})");
                    hits += a.is_some() as usize;
                }
            }
            assert!(hits > (s.width * s.height / 4) as usize, "{hits} hits");
        }
    }
}

#[cfg(test)]
mod pole_tests {
    use super::*;
    use crate::model::neural::NeuralConfig;
    use crate::render::{Camera, Light};

    /// Luminance std / mean on a ring of `radius` pixels around image point `c`.
    fn ring_variation(img: &Image, c: Vec2, radius: f32) -> f64 {
        let lum: Vec<f64> = (0..48)
            .map(|k| {
                let a = std::f32::consts::TAU * k as f32 / 48.0;
                let p = c + radius * Vec2::new(a.cos(), a.sin());
                crate::image::luminance(img.get(p.x as u32, p.y as u32)) as f64
            })
            .collect();
        let mean = lum.iter().sum::<f64>() / lum.len() as f64;
        (lum.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / lum.len() as f64).sqrt() / mean
    }

    /// The UV sphere pinches its texture into a star at each pole (the tangent frame turns a
    /// whole revolution there); the cube sphere does not: on a ring of a few pixels around the
    /// image of the north pole, seen from above, the cube sphere's luminance varies several
    /// times less.
    #[test]
    fn the_cube_sphere_has_no_star_at_the_pole() {
        let config = NeuralConfig::triple_plane().to_builder().output(crate::model::mlp::Output::Softplus);
        let mut model = NeuralModel::new(config.build().unwrap(), 16, 16, Vec3::splat(0.3), 2).unwrap();
        let mut rng = crate::rng::Rng::new(3);
        // Texture in f_U only: constant direction planes leave no star of their own (a
        // highlight's), so what the ring sees is the mesh's parametrisation.
        let mut plane = 0;
        model.edit_plane_values(|p| {
            p.iter_mut().for_each(|v| *v = if plane == 0 { 0.6 * rng.normal() } else { 0.1 });
            plane += 1;
        });
        let settings = RenderSettings {
            width: 128,
            height: 128,
            camera: Camera::orbit(Vec3::ZERO, 3.0, 0.0, 89.5, 30.0),
            light: Light::from_angles_deg(30.0, 60.0, Vec3::ONE),
            // A texel of f_U spans about 5 pixels on the cube sphere near the pole; around the
            // UV sphere's pole a ring of any radius crosses a whole row of the example.
            uv_scale: 1.0,
            exposure: 1.0,
        };
        let pole = settings.camera.view_projection(128, 128).project_point3(Vec3::Y);
        let c = Vec2::new((pole.x + 1.0) * 64.0, (1.0 - pole.y) * 64.0);
        let tiled = crate::render::tiled(&model);
        let mut out = Vec::new();
        for (name, mesh) in [("uv sphere", Mesh::sphere(1.0, 96, 48)), ("cube sphere", Mesh::cube_sphere(1.0, 32))] {
            let img = render_mesh(&model, &tiled, &mesh, &settings).unwrap();
            let v: Vec<f64> = [2.0, 4.0].iter().map(|&r| ring_variation(&img, c, r)).collect();
            println!("{name}: ring variation around the pole at 2 / 4 px: {v:.3?}");
            out.push(v);
        }
        assert!(out[1][0] < 0.5 * out[0][0] && out[1][1] < 0.5 * out[0][1], "uv {:?}, cube {:?}", out[0], out[1]);
    }
}
