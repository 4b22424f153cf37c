//! The scenes `btf render`, the viewer and the benches draw: the built-in plane, sphere and
//! draped cloth, or a glTF file, with the camera framing each one gets by default.

use std::path::PathBuf;

use glam::Vec3;

use super::{Mesh, load_gltf_scene};
use crate::error::{Error, Result};

/// Side of the built-in plane and cloth (scene units).
pub const PLANE_SIZE: f32 = 2.0;
/// Radius of the built-in sphere (scene units).
pub const SPHERE_RADIUS: f32 = 1.0;
/// Quads along each edge of a face of the built-in cube sphere.
pub const SPHERE_FACE_QUADS: u32 = 32;

/// Which mesh.
#[derive(Clone, Debug, PartialEq)]
pub enum Scene {
    /// A [`PLANE_SIZE`] square in the xz plane, y up, uv over [0, 1].
    Plane,
    /// A cube sphere of [`SPHERE_RADIUS`] ([`Mesh::cube_sphere`]: no pinch at the poles).
    Sphere,
    /// A draped heightfield with folds over the plane's square.
    Cloth,
    /// A glTF 2.0 file (`.gltf` or `.glb`).
    File(PathBuf),
}

impl Scene {
    /// `plane`, `sphere`, `cloth`, or a path ending in `.gltf` / `.glb`.
    pub fn parse(s: &str) -> Result<Scene> {
        match s {
            "plane" => Ok(Scene::Plane),
            "sphere" => Ok(Scene::Sphere),
            "cloth" => Ok(Scene::Cloth),
            _ => {
                let p = PathBuf::from(s);
                match p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
                    Some("gltf" | "glb") => Ok(Scene::File(p)),
                    _ => Err(Error::InvalidArgument(format!(
                        "'{s}': expected plane, sphere, cloth or a .gltf / .glb file"
                    ))),
                }
            }
        }
    }

    /// The scene's mesh (a file is loaded and checked) and what of a file was skipped (see
    /// [`super::GltfScene::skipped`]; empty for the built-in scenes), for the caller to show.
    pub fn load(&self) -> Result<(Mesh, Vec<String>)> {
        Ok(match self {
            Scene::Plane => (Mesh::plane(PLANE_SIZE), Vec::new()),
            Scene::Sphere => (Mesh::cube_sphere(SPHERE_RADIUS, SPHERE_FACE_QUADS), Vec::new()),
            Scene::Cloth => (Mesh::cloth(PLANE_SIZE, 128), Vec::new()),
            Scene::File(p) => {
                let s = load_gltf_scene(p)?;
                (s.mesh, s.skipped)
            }
        })
    }

    /// Where the camera orbits and how far away it is by default: the origin at 3 units for
    /// the built-in scenes, a file's bounding-box centre at 2.5 bounding radii.
    pub fn framing(&self, mesh: &Mesh) -> (Vec3, f32) {
        match self {
            Scene::File(_) => {
                let (lo, hi) = mesh.bounds();
                let radius = (0.5 * (hi - lo).length()).max(1e-6);
                (0.5 * (lo + hi), 2.5 * radius)
            }
            _ => (Vec3::ZERO, 3.0),
        }
    }
}
