//! glTF 2.0 scenes (.gltf with external or base64 buffers, .glb) as one [`Mesh`].
//!
//! The JSON is parsed and validated by the `gltf` crate; everything that decides how much we
//! read or allocate is checked here first, so a hostile file is an error, not a panic or an
//! unbounded allocation: the file and each external buffer at most [`MAX_GLTF_BYTES`], each
//! buffer at least its declared length, every accessor we read (positions, normals, tangents,
//! uv0, indices) dense (no sparse storage), of the type the specification requires, with a
//! stride no smaller than its element and all its elements inside its buffer view, every view
//! inside its buffer, every index inside its primitive's vertices, [`MAX_MESH_VERTICES`]
//! vertices in total, node hierarchies at most [`MAX_NODE_DEPTH`] deep and [`MAX_NODE_VISITS`]
//! nodes visited.
//!
//! What is read: the default scene (else the first; else every mesh untransformed), each
//! node's world transform applied to its meshes (normals by the inverse transpose), every
//! triangle-list primitive's POSITION, NORMAL, TEXCOORD_0 (float, or normalized u8 / u16) and,
//! when present, TANGENT; primitives without TANGENT get MikkTSpace tangents (the glTF
//! specification's rule). Handedness: a glTF file's bitangent `cross(normal, tangent) * w` is
//! the +Y axis of its normal maps, up in the texture image, i.e. towards decreasing v (glTF's
//! v runs down the image); ours runs along increasing v (the direction of the positional
//! plane's rows), so a file's w is negated on load. MikkTSpace on the file's uv already gives
//! ours (three.js negates it for glTF for the same reason). uv is used as stored: row 0 of
//! the positional plane lies at v = 0, where a glTF texture's top row would. A primitive without NORMAL or TEXCOORD_0, or that is not a triangle
//! list, is an error naming the file, the mesh and the primitive (the BTF needs a tangent
//! frame and a position on the plane). Materials, textures, skins and morph targets are
//! ignored.

use std::path::Path;

use base64::Engine as _;
use glam::{Mat4, Vec2, Vec3, Vec4};

use super::mesh::{MAX_MESH_VERTICES, Mesh};
use crate::error::{Error, Result};

/// The largest .gltf / .glb file or external buffer read (1 GiB).
pub const MAX_GLTF_BYTES: u64 = 1 << 30;
/// The deepest node hierarchy followed.
pub const MAX_NODE_DEPTH: usize = 64;
/// The most nodes visited (a node reached twice counts twice).
pub const MAX_NODE_VISITS: usize = 1 << 16;

/// Loads the meshes of a .gltf or .glb file, merged, in world space.
pub fn load_gltf(path: &Path) -> Result<Mesh> {
    let fail = |why: String| Error::format(path, why);
    let len = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    if len > MAX_GLTF_BYTES {
        return Err(fail(format!("{len} bytes; glTF files are read up to {MAX_GLTF_BYTES}")));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let gltf = ::gltf::Gltf::from_slice(&bytes).map_err(|e| fail(format!("not a valid glTF 2.0 file: {e}")))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut buffers = Vec::new();
    for b in gltf.document.buffers() {
        let data = match b.source() {
            ::gltf::buffer::Source::Bin => gltf
                .blob
                .clone()
                .ok_or_else(|| fail(format!("buffer {} refers to a missing GLB BIN chunk", b.index())))?,
            ::gltf::buffer::Source::Uri(uri) => read_uri(path, base, uri)?,
        };
        if data.len() < b.length() {
            return Err(fail(format!(
                "buffer {} holds {} bytes, less than its byteLength {}",
                b.index(),
                data.len(),
                b.length()
            )));
        }
        buffers.push(data);
    }
    let mut mesh = Mesh::default();
    let mut visits = 0usize;
    let scene = gltf.document.default_scene().or_else(|| gltf.document.scenes().next());
    match scene {
        Some(scene) => {
            for node in scene.nodes() {
                visit(path, &buffers, node, Mat4::IDENTITY, 0, &mut visits, &mut mesh)?;
            }
        }
        None => {
            for m in gltf.document.meshes() {
                add_mesh(path, &buffers, &m, Mat4::IDENTITY, &mut mesh)?;
            }
        }
    }
    if mesh.indices.is_empty() {
        return Err(fail("no triangles in the scene".into()));
    }
    mesh.validate().map_err(|e| fail(e.to_string()))?;
    Ok(mesh)
}

fn read_uri(path: &Path, base: &Path, uri: &str) -> Result<Vec<u8>> {
    let fail = |why: String| Error::format(path, why);
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, payload) =
            rest.split_once(";base64,").ok_or_else(|| fail("a data URI that is not base64".to_string()))?;
        if payload.len() as u64 > MAX_GLTF_BYTES / 3 * 4 {
            return Err(fail(format!("a data URI of {} characters", payload.len())));
        }
        return base64::engine::general_purpose::STANDARD
            .decode(payload)
            .map_err(|e| fail(format!("a base64 buffer does not decode: {e}")));
    }
    if uri.contains("://") {
        return Err(fail(format!("buffer URI '{uri}': only relative file paths and data URIs are read")));
    }
    let decoded = percent_decode(uri);
    let file = base.join(&decoded);
    let len = std::fs::metadata(&file).map_err(|e| Error::io(&file, e))?.len();
    if len > MAX_GLTF_BYTES {
        return Err(fail(format!("buffer '{decoded}' has {len} bytes; at most {MAX_GLTF_BYTES} are read")));
    }
    std::fs::read(&file).map_err(|e| Error::io(&file, e))
}

/// %XX escapes of a URI reference (glTF URIs are RFC 3986).
fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%'
            && i + 2 < b.len()
            && let Ok(v) = u8::from_str_radix(std::str::from_utf8(&b[i + 1..i + 3]).unwrap_or("zz"), 16)
        {
            out.push(v);
            i += 3;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn visit(
    path: &Path,
    buffers: &[Vec<u8>],
    node: ::gltf::Node<'_>,
    parent: Mat4,
    depth: usize,
    visits: &mut usize,
    out: &mut Mesh,
) -> Result<()> {
    *visits += 1;
    if depth > MAX_NODE_DEPTH || *visits > MAX_NODE_VISITS {
        return Err(Error::format(
            path,
            format!(
                "node hierarchy deeper than {MAX_NODE_DEPTH} or more than {MAX_NODE_VISITS} node visits (a cycle?)"
            ),
        ));
    }
    let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
    if let Some(m) = node.mesh() {
        add_mesh(path, buffers, &m, world, out)?;
    }
    for child in node.children() {
        visit(path, buffers, child, world, depth + 1, visits, out)?;
    }
    Ok(())
}

/// Checks that `accessor` can be read as `count` dense elements of `size` bytes.
fn check_accessor(
    path: &Path,
    buffers: &[Vec<u8>],
    what: &str,
    accessor: &::gltf::Accessor<'_>,
    allowed: &[(::gltf::accessor::DataType, ::gltf::accessor::Dimensions)],
) -> Result<usize> {
    let fail = |why: String| Error::format(path, format!("{what}: {why}"));
    if accessor.sparse().is_some() {
        return Err(fail("sparse accessors are not supported".into()));
    }
    if !allowed.contains(&(accessor.data_type(), accessor.dimensions())) {
        return Err(fail(format!("unsupported type {:?} {:?}", accessor.dimensions(), accessor.data_type())));
    }
    let count = accessor.count();
    if count == 0 || count > 3 * MAX_MESH_VERTICES {
        return Err(fail(format!("{count} elements (1..={} allowed)", 3 * MAX_MESH_VERTICES)));
    }
    let view = accessor.view().ok_or_else(|| fail("no buffer view".into()))?;
    let size = accessor.size();
    let stride = view.stride().unwrap_or(size);
    if stride < size {
        return Err(fail(format!("stride {stride} is smaller than the element ({size} bytes)")));
    }
    let end = (count as u64 - 1) * stride as u64 + size as u64 + accessor.offset() as u64;
    if end > view.length() as u64 {
        return Err(fail(format!("elements end at byte {end}, past the view's {} bytes", view.length())));
    }
    let buffer_len = buffers.get(view.buffer().index()).map_or(0, |b| b.len()) as u64;
    if view.offset() as u64 + view.length() as u64 > buffer_len {
        return Err(fail(format!("buffer view {} lies outside its buffer", view.index())));
    }
    Ok(count)
}

fn add_mesh(path: &Path, buffers: &[Vec<u8>], mesh: &::gltf::Mesh<'_>, world: Mat4, out: &mut Mesh) -> Result<()> {
    use ::gltf::accessor::{DataType as T, Dimensions as D};
    let mesh_name = match mesh.name() {
        Some(n) => format!("mesh {} '{n}'", mesh.index()),
        None => format!("mesh {}", mesh.index()),
    };
    for prim in mesh.primitives() {
        let name = format!("{mesh_name} primitive {}", prim.index());
        let fail = |why: &str| Error::format(path, format!("{name}: {why}"));
        if prim.mode() != ::gltf::mesh::Mode::Triangles {
            return Err(fail(&format!("mode {:?}; only triangle lists are rendered", prim.mode())));
        }
        let positions = prim.get(&::gltf::Semantic::Positions).ok_or_else(|| fail("no POSITION"))?;
        let normals = prim
            .get(&::gltf::Semantic::Normals)
            .ok_or_else(|| fail("no NORMAL attribute: the BTF needs a shading frame (export the mesh with normals)"))?;
        let uvs = prim.get(&::gltf::Semantic::TexCoords(0)).ok_or_else(|| {
            fail("no TEXCOORD_0 attribute: the BTF needs texture coordinates (unwrap the mesh's UVs)")
        })?;
        let tangents = prim.get(&::gltf::Semantic::Tangents);
        let n = check_accessor(path, buffers, &format!("{name} POSITION"), &positions, &[(T::F32, D::Vec3)])?;
        let check_len = |what: &str, a: &::gltf::Accessor<'_>, allowed| -> Result<()> {
            let c = check_accessor(path, buffers, &format!("{name} {what}"), a, allowed)?;
            if c != n {
                return Err(fail(&format!("{what} has {c} elements for {n} positions")));
            }
            Ok(())
        };
        check_len("NORMAL", &normals, &[(T::F32, D::Vec3)])?;
        check_len("TEXCOORD_0", &uvs, &[(T::F32, D::Vec2), (T::U8, D::Vec2), (T::U16, D::Vec2)])?;
        if let Some(t) = &tangents {
            check_len("TANGENT", t, &[(T::F32, D::Vec4)])?;
        }
        if let Some(i) = prim.indices() {
            check_accessor(
                path,
                buffers,
                &format!("{name} indices"),
                &i,
                &[(T::U8, D::Scalar), (T::U16, D::Scalar), (T::U32, D::Scalar)],
            )?;
        }
        if out.positions.len() + n > MAX_MESH_VERTICES {
            return Err(fail(&format!("more than {MAX_MESH_VERTICES} vertices in the scene")));
        }
        let reader = prim.reader(|b| buffers.get(b.index()).map(|v| v.as_slice()));
        let missing = || fail("an attribute could not be read");
        let mut m = Mesh {
            positions: reader.read_positions().ok_or_else(missing)?.map(Vec3::from_array).collect(),
            normals: reader
                .read_normals()
                .ok_or_else(missing)?
                .map(|v| Vec3::from_array(v).normalize_or_zero())
                .collect(),
            uv0: reader.read_tex_coords(0).ok_or_else(missing)?.into_f32().map(Vec2::from_array).collect(),
            ..Mesh::default()
        };
        if m.normals.contains(&Vec3::ZERO) {
            return Err(fail("a NORMAL has zero length"));
        }
        m.indices = match reader.read_indices() {
            Some(i) => i.into_u32().collect(),
            None => (0..n as u32).collect(),
        };
        if !m.indices.len().is_multiple_of(3) {
            return Err(fail(&format!("{} indices is not a whole number of triangles", m.indices.len())));
        }
        if let Some(i) = m.indices.iter().find(|&&i| i as usize >= n) {
            return Err(fail(&format!("index {i} out of range for {n} vertices")));
        }
        m.primitives.push((name.clone(), 0..m.indices.len() as u32));
        match reader.read_tangents() {
            Some(t) => {
                m.tangents = t
                    .map(|v| {
                        // glTF's bitangent, cross(n, t) * w, is +Y of its normal maps: up in
                        // the image, towards decreasing v. Ours points along increasing v.
                        let v = Vec4::from_array(v);
                        v.truncate().normalize_or_zero().extend(if v.w < 0.0 { 1.0 } else { -1.0 })
                    })
                    .collect()
            }
            None => {
                m.tangents = vec![Vec4::ZERO; n];
                m.generate_tangents()?;
            }
        }
        if m.positions.len() != m.tangents.len() || m.uv0.len() != m.positions.len() {
            return Err(missing());
        }
        m.transform(world);
        out.append(m)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_escapes_decode() {
        assert_eq!(percent_decode("a%20b.bin"), "a b.bin");
        assert_eq!(percent_decode("100%"), "100%");
        assert_eq!(percent_decode("%zz"), "%zz");
    }
}
