//! glTF 2.0 scenes (.gltf with external or base64 buffers, .glb) as one [`Mesh`], and a
//! [`Mesh`] as a glTF 2.0 file ([`write_gltf`]).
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
//! the positional plane lies at v = 0, where a glTF texture's top row would.
//!
//! # Files as users have them
//!
//! What the renderer does not use (cameras, materials, textures, images, samplers, animations,
//! skins, morph targets, extensions) is removed from the JSON before the `gltf` crate validates
//! it, so a part it would reject (the Khronos Duck's camera has no `type`; an extension it does
//! not know, even one in `extensionsRequired`) does not stop a load: each removal is a line of
//! [`GltfScene::skipped`] naming the object (`cameras[0]`). A primitive without NORMAL or
//! TEXCOORD_0, or that is not a triangle list, cannot carry the BTF (it needs a tangent frame
//! and a position on the plane): it is skipped with its reason, and a scene where no primitive
//! can carry it is an error listing every reason. Errors give the path once, then the glTF
//! object (`nodes[3]: ...`, `mesh 0 'quad' primitive 0: ...`).
//!
//! # Writing
//!
//! [`write_gltf`] writes a [`Mesh`] as glTF 2.0, .glb or .gltf (buffer embedded as base64 or
//! in a .bin file beside it) by the path's extension: one mesh with one triangle-list
//! primitive, f32 POSITION (with the min / max the specification requires), NORMAL,
//! TEXCOORD_0 and TANGENT, u16 indices below 65535 vertices (else u32), under the node
//! chains of [`GltfWriteOptions::instances`]. Tangents are written as a glTF file means them
//! (w negated, the inverse of the reader's rule above), so writing and loading gives the mesh
//! back. [`GltfWriteOptions`] can leave NORMAL, TEXCOORD_0 or TANGENT out: files without
//! normals or uvs are what the reader must reject with a clear error, files without tangents
//! what it completes with MikkTSpace. The writer never makes a malformed file (the mesh is
//! validated first); tests that need one edit a written file.

use std::path::Path;

use base64::Engine as _;
use glam::{Mat4, Quat, Vec2, Vec3, Vec4};
use serde_json::json;

use super::mesh::{MAX_MESH_VERTICES, Mesh};
use crate::error::{Error, Result};

/// The largest .gltf / .glb file or external buffer read (1 GiB).
pub const MAX_GLTF_BYTES: u64 = 1 << 30;
/// The deepest node hierarchy followed.
pub const MAX_NODE_DEPTH: usize = 64;
/// The most nodes visited (a node reached twice counts twice).
pub const MAX_NODE_VISITS: usize = 1 << 16;

/// A glTF scene as the renderer reads it: the merged mesh and what was skipped on the way,
/// one line per skipped object (named as in the file, e.g. `cameras[0]`), for the caller to
/// show as warnings.
#[derive(Clone, Debug)]
pub struct GltfScene {
    /// Every primitive that can carry the BTF, merged, in world space.
    pub mesh: Mesh,
    /// What was not read and why (parts the renderer does not use, primitives that cannot
    /// carry the BTF).
    pub skipped: Vec<String>,
}

/// Loads the meshes of a .gltf or .glb file, merged, in world space; what was skipped is
/// dropped (use [`load_gltf_scene`] to show it).
pub fn load_gltf(path: &Path) -> Result<Mesh> {
    load_gltf_scene(path).map(|s| s.mesh)
}

/// Loads the meshes of a .gltf or .glb file, merged, in world space, with what was skipped.
///
/// Parts the renderer does not use (cameras, materials, textures, images, samplers,
/// animations, skins, morph targets, extensions) are removed from the JSON before it is
/// validated, so an object the `gltf` crate would reject there (a camera without `type`, an
/// extension it does not know, even a required one) does not stop the load; each removal is a
/// line of [`GltfScene::skipped`]. A primitive that cannot carry the BTF (no TEXCOORD_0, no
/// NORMAL, not a triangle list) is skipped the same way; only a scene where nothing can carry
/// it is an error. Errors name the glTF object (`nodes[2]`, `mesh 0 primitive 1`) after the
/// path, once.
pub fn load_gltf_scene(path: &Path) -> Result<GltfScene> {
    let fail = |why: String| Error::format(path, why);
    let len = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    if len > MAX_GLTF_BYTES {
        return Err(fail(format!("{len} bytes; glTF files are read up to {MAX_GLTF_BYTES}")));
    }
    let bytes = crate::fs::read_limited(path, MAX_GLTF_BYTES, "a glTF file")?;
    check_glb_header(path, &bytes)?;
    // The file's bytes end here: a GLB keeps only its chunks (the BIN chunk may be most of the
    // file), the JSON text only its parsed value.
    let (json, blob) = split_glb(bytes).map_err(|e| fail(format!("not a valid GLB file: {e}")))?;
    let mut doc: serde_json::Value =
        serde_json::from_slice(&json).map_err(|e| fail(format!("not a glTF file: its JSON does not parse: {e}")))?;
    drop(json);
    let version = doc.pointer("/asset/version").and_then(|v| v.as_str()).unwrap_or("");
    if !version.starts_with("2.") {
        return Err(fail(format!("asset.version is \"{version}\"; this reader reads glTF 2.x")));
    }
    let mut skipped = keep_what_the_renderer_reads(&mut doc);
    let root = root_from_json(&doc).map_err(fail)?;
    drop(doc);
    let document = ::gltf::Document::from_json(root).map_err(|e| fail(format!("not a valid glTF 2.0 file: {e}")))?;
    let gltf = ::gltf::Gltf { document, blob };
    let base = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut buffers = Vec::new();
    for b in gltf.document.buffers() {
        if b.length() < MIN_BUFFER_BYTES {
            return Err(fail(format!(
                "buffers[{}]: byteLength {} (a buffer holds at least {MIN_BUFFER_BYTES} bytes)",
                b.index(),
                b.length()
            )));
        }
        let data = match b.source() {
            ::gltf::buffer::Source::Bin => gltf
                .blob
                .clone()
                .ok_or_else(|| fail(format!("buffers[{}] refers to a missing GLB BIN chunk", b.index())))?,
            ::gltf::buffer::Source::Uri(uri) => read_uri(path, base, uri, b.index(), b.length() as u64)?,
        };
        if data.len() < b.length() {
            return Err(fail(format!(
                "buffers[{}] holds {} bytes, less than its byteLength {}",
                b.index(),
                data.len(),
                b.length()
            )));
        }
        buffers.push(data);
    }
    let mut walk = Walk { path, buffers: &buffers, visits: 0, mesh: Mesh::default(), cannot_carry: Vec::new() };
    let scene = gltf.document.default_scene().or_else(|| gltf.document.scenes().next());
    match scene {
        Some(scene) => {
            for node in scene.nodes() {
                walk.visit(node, Mat4::IDENTITY, 0)?;
            }
        }
        None => {
            for m in gltf.document.meshes() {
                add_mesh(path, &buffers, &m, Mat4::IDENTITY, &mut walk.mesh, &mut walk.cannot_carry)?;
            }
        }
    }
    let Walk { mesh, cannot_carry, .. } = walk;
    if mesh.indices.is_empty() {
        return Err(fail(if cannot_carry.is_empty() {
            "no triangles in the scene".into()
        } else {
            format!("nothing in the scene can carry the BTF: {}", cannot_carry.join("; "))
        }));
    }
    mesh.validate().map_err(|e| fail(e.to_string()))?;
    skipped.extend(cannot_carry.into_iter().map(|why| format!("{why}: skipped")));
    Ok(GltfScene { mesh, skipped })
}

/// The top-level arrays of a glTF file the renderer reads; every other top-level member is
/// removed before validation.
const READ_ARRAYS: [&str; 6] = ["scenes", "nodes", "meshes", "accessors", "bufferViews", "buffers"];
/// Members of the objects it reads that point into what it does not read (or are not
/// geometry), removed from each object: `(array, members)`.
const UNREAD_MEMBERS: [(&str, &[&str]); 6] = [
    ("scenes", &["extensions"]),
    ("nodes", &["camera", "skin", "weights", "extensions"]),
    ("meshes", &["weights", "extensions"]),
    ("accessors", &["extensions"]),
    ("bufferViews", &["extensions"]),
    ("buffers", &["extensions"]),
];

/// Removes from a glTF document what the renderer does not use, returning one line per
/// removed kind of object, naming the objects (`cameras[0]`, `materials[0..=11]`).
fn keep_what_the_renderer_reads(doc: &mut serde_json::Value) -> Vec<String> {
    let mut skipped = Vec::new();
    let Some(top) = doc.as_object_mut() else { return skipped };
    let unread: Vec<String> = top
        .keys()
        .filter(|k| !READ_ARRAYS.contains(&k.as_str()) && !matches!(k.as_str(), "asset" | "scene" | "extras"))
        .cloned()
        .collect();
    for key in unread {
        let value = top.remove(&key).unwrap_or_default();
        let line = match (key.as_str(), &value) {
            ("extensionsUsed" | "extensionsRequired", serde_json::Value::Array(names)) => {
                let names: Vec<&str> = names.iter().filter_map(|n| n.as_str()).take(8).collect();
                format!("{key} ({}): not implemented by this reader; ignored", names.join(", "))
            }
            (_, serde_json::Value::Array(items)) if items.is_empty() => continue,
            (_, serde_json::Value::Array(items)) if items.len() == 1 => {
                format!("{key}[0]: skipped (the renderer does not use {key})")
            }
            (_, serde_json::Value::Array(items)) => {
                format!("{key}[0..={}]: skipped (the renderer does not use {key})", items.len() - 1)
            }
            _ => format!("{key}: skipped (the renderer does not use it)"),
        };
        skipped.push(line);
    }
    for (array, members) in UNREAD_MEMBERS {
        let Some(items) = top.get_mut(array).and_then(|a| a.as_array_mut()) else { continue };
        for (i, item) in items.iter_mut().enumerate() {
            let Some(item) = item.as_object_mut() else { continue };
            for m in members {
                if item.remove(*m).is_some() && *m != "extensions" && *m != "weights" {
                    skipped.push(format!("{array}[{i}].{m}: skipped (the renderer does not use it)"));
                }
            }
            if array == "meshes"
                && let Some(prims) = item.get_mut("primitives").and_then(|p| p.as_array_mut())
            {
                for p in prims.iter_mut().filter_map(|p| p.as_object_mut()) {
                    for m in ["material", "targets", "extensions"] {
                        p.remove(m);
                    }
                }
            }
        }
    }
    skipped
}

/// A pruned glTF document as the `gltf` crate's `Root`; when it does not deserialize, the
/// error names the first object that does not (`nodes[3]: missing field ...`).
/// (The value is read in place, never copied: an embedded buffer's base64 text may be most of
/// the document.)
fn root_from_json(doc: &serde_json::Value) -> std::result::Result<::gltf::json::Root, String> {
    use ::gltf::json as j;
    use serde::Deserialize as _;
    fn first_bad<T: serde::de::DeserializeOwned>(doc: &serde_json::Value, key: &str) -> Option<String> {
        let items = doc.get(key)?.as_array()?;
        items.iter().enumerate().find_map(|(i, item)| T::deserialize(item).err().map(|e| format!("{key}[{i}]: {e}")))
    }
    match j::Root::deserialize(doc) {
        Ok(root) => Ok(root),
        Err(e) => {
            let named = first_bad::<j::Scene>(doc, "scenes")
                .or_else(|| first_bad::<j::Node>(doc, "nodes"))
                .or_else(|| first_bad::<j::Mesh>(doc, "meshes"))
                .or_else(|| first_bad::<j::Accessor>(doc, "accessors"))
                .or_else(|| first_bad::<j::buffer::View>(doc, "bufferViews"))
                .or_else(|| first_bad::<j::Buffer>(doc, "buffers"))
                .or_else(|| j::Asset::deserialize(doc.get("asset")?).err().map(|e| format!("asset: {e}")));
            Err(format!("not a valid glTF 2.0 file: {}", named.unwrap_or_else(|| e.to_string())))
        }
    }
}

/// A glTF file's JSON text and, for a GLB, its BIN chunk, each owned, the file's bytes dropped.
fn split_glb(bytes: Vec<u8>) -> std::result::Result<(Vec<u8>, Option<Vec<u8>>), ::gltf::Error> {
    if !bytes.starts_with(b"glTF") {
        return Ok((bytes, None));
    }
    let glb = ::gltf::binary::Glb::from_slice(&bytes)?;
    Ok((glb.json.into_owned(), glb.bin.map(|b| b.into_owned())))
}

/// The smallest `byteLength` a buffer may declare: one triangle's three u8 indices would fit,
/// nothing smaller holds a mesh.
pub const MIN_BUFFER_BYTES: usize = 3;

/// Checks a GLB's 12-byte header: magic, version 2, and a total length that is the file's.
fn check_glb_header(path: &Path, bytes: &[u8]) -> Result<()> {
    if !bytes.starts_with(b"glTF") {
        return Ok(());
    }
    let word = |i: usize| bytes.get(i..i + 4).map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]));
    let (Some(version), Some(length)) = (word(4), word(8)) else {
        return Err(Error::Truncated { path: path.into(), why: "the 12-byte GLB header".into() });
    };
    if version != 2 {
        return Err(Error::format(path, format!("GLB version {version}; this reader reads version 2")));
    }
    if length as usize != bytes.len() {
        return Err(Error::format(path, format!("the GLB header says {length} bytes, the file has {}", bytes.len())));
    }
    Ok(())
}

/// A buffer's bytes from its URI: a base64 data URI, or a relative path to a regular file inside
/// the glTF file's folder (percent escapes decoded first; absolute paths, `..`, links out of the
/// folder, devices, FIFOs and other schemes are refused). At most `length` bytes are read (the
/// buffer's byteLength).
fn read_uri(path: &Path, base: &Path, uri: &str, index: usize, length: u64) -> Result<Vec<u8>> {
    let fail = |why: String| Error::format(path, format!("buffers[{index}]: {why}"));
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
    let decoded = percent_decode(uri);
    let shown: String = decoded.chars().take(80).collect();
    let relative = Path::new(&decoded);
    let escapes =
        relative.components().any(|c| !matches!(c, std::path::Component::Normal(_) | std::path::Component::CurDir));
    if uri.contains(':') || decoded.contains('\\') || decoded.is_empty() || escapes {
        return Err(fail(format!(
            "URI '{shown}': only data URIs and relative paths inside the glTF file's folder are read"
        )));
    }
    let file = base.join(relative);
    // Symbolic links may point anywhere: the resolved file must still be inside the folder.
    let (Ok(real_base), Ok(real_file)) = (base.canonicalize(), file.canonicalize()) else {
        return Err(fail(format!("URI '{shown}': no such file beside {}", path.display())));
    };
    if !real_file.starts_with(&real_base) {
        return Err(fail(format!("URI '{shown}' leads out of the glTF file's folder")));
    }
    let meta = std::fs::metadata(&real_file).map_err(|e| Error::io(&file, e))?;
    if !meta.is_file() {
        return Err(fail(format!("URI '{shown}' is not a regular file")));
    }
    if meta.len() > MAX_GLTF_BYTES {
        return Err(fail(format!("'{shown}' has {} bytes; at most {MAX_GLTF_BYTES} are read", meta.len())));
    }
    use std::io::Read;
    let mut out = Vec::new();
    std::fs::File::open(&real_file)
        .and_then(|f| f.take(length).read_to_end(&mut out))
        .map_err(|e| Error::io(&file, e))?;
    Ok(out)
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

/// What a walk over the scene collects: the merged mesh, the primitives that cannot carry the
/// BTF (with the reason), and the nodes visited so far (bounded).
struct Walk<'a> {
    path: &'a Path,
    buffers: &'a [Vec<u8>],
    visits: usize,
    mesh: Mesh,
    cannot_carry: Vec<String>,
}

impl Walk<'_> {
    fn visit(&mut self, node: ::gltf::Node<'_>, parent: Mat4, depth: usize) -> Result<()> {
        self.visits += 1;
        if depth > MAX_NODE_DEPTH || self.visits > MAX_NODE_VISITS {
            return Err(Error::format(
                self.path,
                format!(
                    "node hierarchy deeper than {MAX_NODE_DEPTH} or more than {MAX_NODE_VISITS} node visits (a cycle?)"
                ),
            ));
        }
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(m) = node.mesh() {
            add_mesh(self.path, self.buffers, &m, world, &mut self.mesh, &mut self.cannot_carry)?;
        }
        for child in node.children() {
            self.visit(child, world, depth + 1)?;
        }
        Ok(())
    }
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

/// Appends a mesh's primitives to `out`; a primitive that cannot carry the BTF (not a triangle
/// list, no NORMAL, no TEXCOORD_0) is named in `cannot_carry` with the reason instead.
fn add_mesh(
    path: &Path,
    buffers: &[Vec<u8>],
    mesh: &::gltf::Mesh<'_>,
    world: Mat4,
    out: &mut Mesh,
    cannot_carry: &mut Vec<String>,
) -> Result<()> {
    use ::gltf::accessor::{DataType as T, Dimensions as D};
    let mesh_name = match mesh.name() {
        Some(n) => format!("mesh {} '{n}'", mesh.index()),
        None => format!("mesh {}", mesh.index()),
    };
    for prim in mesh.primitives() {
        let name = format!("{mesh_name} primitive {}", prim.index());
        let fail = |why: &str| Error::format(path, format!("{name}: {why}"));
        let positions = prim.get(&::gltf::Semantic::Positions);
        let normals = prim.get(&::gltf::Semantic::Normals);
        let uvs = prim.get(&::gltf::Semantic::TexCoords(0));
        let (Some(positions), Some(normals), Some(uvs), ::gltf::mesh::Mode::Triangles) =
            (positions.clone(), normals.clone(), uvs.clone(), prim.mode())
        else {
            let why = if prim.mode() != ::gltf::mesh::Mode::Triangles {
                format!("mode {:?}; only triangle lists are rendered", prim.mode())
            } else if positions.is_none() {
                "no POSITION".to_string()
            } else if normals.is_none() {
                "no NORMAL attribute: the BTF needs a shading frame (export the mesh with normals)".to_string()
            } else {
                "no TEXCOORD_0 attribute: the BTF needs texture coordinates (unwrap the mesh's UVs)".to_string()
            };
            cannot_carry.push(format!("{name}: {why}"));
            continue;
        };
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

/// A node's local transform as glTF stores it: scale, then rotation, then translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeTransform {
    /// Translation.
    pub translation: Vec3,
    /// Unit rotation quaternion.
    pub rotation: Quat,
    /// Scale along the node's axes.
    pub scale: Vec3,
}

impl NodeTransform {
    /// No transform.
    pub const IDENTITY: NodeTransform =
        NodeTransform { translation: Vec3::ZERO, rotation: Quat::IDENTITY, scale: Vec3::ONE };

    /// A translation.
    pub fn from_translation(translation: Vec3) -> NodeTransform {
        NodeTransform { translation, ..NodeTransform::IDENTITY }
    }

    /// A scale.
    pub fn from_scale(scale: Vec3) -> NodeTransform {
        NodeTransform { scale, ..NodeTransform::IDENTITY }
    }

    /// The matrix (translation x rotation x scale).
    pub fn matrix(&self) -> Mat4 {
        Mat4::from_scale_rotation_translation(self.scale, self.rotation, self.translation)
    }
}

impl Default for NodeTransform {
    fn default() -> Self {
        NodeTransform::IDENTITY
    }
}

/// What [`write_gltf`] writes besides positions and indices.
#[derive(Clone, Debug, PartialEq)]
pub struct GltfWriteOptions {
    /// Write NORMAL (the reader rejects a file without).
    pub normals: bool,
    /// Write TEXCOORD_0 (the reader rejects a file without).
    pub uvs: bool,
    /// Write TANGENT (without, the reader computes MikkTSpace tangents).
    pub tangents: bool,
    /// The glTF mesh's name (the reader's messages and primitive names show it).
    pub name: Option<String>,
    /// .gltf only: the name of a file beside the .gltf that holds the buffer (written too; the
    /// JSON holds its percent-escaped URI, so "a b.bin" is referred to as "a%20b.bin"). None:
    /// the buffer is embedded as a base64 data URI. A plain file name, no folders.
    pub external_buffer: Option<String>,
    /// Every instance of the mesh in the scene: a chain of nodes from a root of the scene down
    /// to the node that holds the mesh, parent first (the mesh's world transform is the
    /// product of the chain's matrices in that order). At least one instance, each at least
    /// one node.
    pub instances: Vec<Vec<NodeTransform>>,
}

impl Default for GltfWriteOptions {
    /// Every attribute, unnamed, the buffer embedded, one untransformed instance.
    fn default() -> Self {
        GltfWriteOptions {
            normals: true,
            uvs: true,
            tangents: true,
            name: None,
            external_buffer: None,
            instances: vec![vec![NodeTransform::IDENTITY]],
        }
    }
}

/// glTF's component type of f32.
const COMPONENT_F32: u32 = 5126;
/// glTF's component type of u16.
const COMPONENT_U16: u32 = 5123;
/// glTF's component type of u32.
const COMPONENT_U32: u32 = 5125;
/// glTF's buffer view target of vertex attributes.
const TARGET_ARRAY_BUFFER: u32 = 34962;
/// glTF's buffer view target of indices.
const TARGET_ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// Writes `mesh` as a glTF 2.0 file (see the module docs): .glb, or .gltf with the buffer
/// embedded or in [`GltfWriteOptions::external_buffer`], chosen by `path`'s extension. Every
/// file is written atomically. Errors on an invalid mesh, another extension, an external
/// buffer for a .glb or that is not a plain file name, empty or non-finite instances, a
/// rotation that is not a unit quaternion, and I/O failures.
pub fn write_gltf(mesh: &Mesh, path: &Path, opts: &GltfWriteOptions) -> Result<()> {
    let bad = |why: String| Err(Error::InvalidArgument(format!("writing {}: {why}", path.display())));
    mesh.validate().map_err(|e| Error::InvalidArgument(format!("writing {}: {e}", path.display())))?;
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let glb = match ext.as_deref() {
        Some("glb") => true,
        Some("gltf") => false,
        _ => return bad("the file name must end in .gltf or .glb".into()),
    };
    if glb && opts.external_buffer.is_some() {
        return bad("a .glb holds its buffer; an external buffer needs a .gltf".into());
    }
    if let Some(name) = &opts.external_buffer
        && (name.is_empty() || name == "." || name == ".." || name.contains(['/', '\\']))
    {
        return bad(format!("external buffer '{name}' is not a plain file name"));
    }
    if opts.instances.is_empty() || opts.instances.iter().any(Vec::is_empty) {
        return bad("at least one instance, each of at least one node".into());
    }
    for t in opts.instances.iter().flatten() {
        if !(t.translation.is_finite() && t.scale.is_finite() && t.rotation.is_finite() && t.rotation.is_normalized()) {
            return bad(format!("node transform {t:?}: values must be finite, the rotation a unit quaternion"));
        }
    }
    let (doc, bin) = gltf_document(mesh, opts);
    if glb {
        return crate::fs::write_bytes_atomic(path, &glb_bytes(&doc, &bin));
    }
    let mut doc = doc;
    doc["buffers"][0]["uri"] = match &opts.external_buffer {
        Some(name) => {
            crate::fs::write_bytes_atomic(&path.with_file_name(name), &bin)?;
            json!(percent_encode(name))
        }
        None => json!(format!(
            "data:application/octet-stream;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&bin)
        )),
    };
    let text = serde_json::to_vec_pretty(&doc).map_err(|e| Error::InvalidArgument(format!("glTF JSON: {e}")))?;
    crate::fs::write_bytes_atomic(path, &text)
}

/// The JSON (buffer 0 without a uri) and the buffer of `mesh` under `opts` (validated).
fn gltf_document(mesh: &Mesh, opts: &GltfWriteOptions) -> (serde_json::Value, Vec<u8>) {
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    // One view per accessor, each starting on a 4-byte boundary (glTF's alignment rule).
    let mut push = |bytes: Vec<u8>, target: u32, accessor: serde_json::Value| -> usize {
        views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len(), "target": target}));
        bin.extend_from_slice(&bytes);
        bin.resize(bin.len().next_multiple_of(4), 0);
        let mut accessor = accessor;
        accessor["bufferView"] = json!(views.len() - 1);
        accessors.push(accessor);
        accessors.len() - 1
    };
    let f32s = |v: &mut dyn Iterator<Item = f32>| v.flat_map(f32::to_le_bytes).collect::<Vec<u8>>();
    let n = mesh.positions.len();
    let (lo, hi) = mesh.bounds();
    let mut attributes = serde_json::Map::new();
    let position = push(
        f32s(&mut mesh.positions.iter().flat_map(|v| v.to_array())),
        TARGET_ARRAY_BUFFER,
        json!({"componentType": COMPONENT_F32, "count": n, "type": "VEC3", "min": lo.to_array(), "max": hi.to_array()}),
    );
    attributes.insert("POSITION".into(), json!(position));
    if opts.normals {
        let bytes = f32s(&mut mesh.normals.iter().flat_map(|v| v.to_array()));
        let a = push(bytes, TARGET_ARRAY_BUFFER, json!({"componentType": COMPONENT_F32, "count": n, "type": "VEC3"}));
        attributes.insert("NORMAL".into(), json!(a));
    }
    if opts.uvs {
        let bytes = f32s(&mut mesh.uv0.iter().flat_map(|v| v.to_array()));
        let a = push(bytes, TARGET_ARRAY_BUFFER, json!({"componentType": COMPONENT_F32, "count": n, "type": "VEC2"}));
        attributes.insert("TEXCOORD_0".into(), json!(a));
    }
    if opts.tangents {
        // A file's bitangent points towards decreasing v, ours along increasing v: the file
        // holds the opposite handedness (the reader's rule, inverted).
        let bytes = f32s(&mut mesh.tangents.iter().flat_map(|t| [t.x, t.y, t.z, if t.w < 0.0 { 1.0 } else { -1.0 }]));
        let a = push(bytes, TARGET_ARRAY_BUFFER, json!({"componentType": COMPONENT_F32, "count": n, "type": "VEC4"}));
        attributes.insert("TANGENT".into(), json!(a));
    }
    // u16's largest value is reserved (primitive restart), so u16 holds indices below 65535.
    let (index_bytes, component) = if n < u16::MAX as usize {
        (mesh.indices.iter().flat_map(|&i| (i as u16).to_le_bytes()).collect(), COMPONENT_U16)
    } else {
        (mesh.indices.iter().flat_map(|&i| i.to_le_bytes()).collect(), COMPONENT_U32)
    };
    let indices = push(
        index_bytes,
        TARGET_ELEMENT_ARRAY_BUFFER,
        json!({"componentType": component, "count": mesh.indices.len(), "type": "SCALAR"}),
    );
    let mut nodes = Vec::new();
    let mut roots = Vec::new();
    for chain in &opts.instances {
        roots.push(nodes.len());
        for (k, t) in chain.iter().enumerate() {
            let mut node = serde_json::Map::new();
            if t.translation != Vec3::ZERO {
                node.insert("translation".into(), json!(t.translation.to_array()));
            }
            if t.rotation != Quat::IDENTITY {
                node.insert("rotation".into(), json!(t.rotation.to_array()));
            }
            if t.scale != Vec3::ONE {
                node.insert("scale".into(), json!(t.scale.to_array()));
            }
            if k + 1 < chain.len() {
                node.insert("children".into(), json!([nodes.len() + 1]));
            } else {
                node.insert("mesh".into(), json!(0));
            }
            nodes.push(serde_json::Value::Object(node));
        }
    }
    let mut gltf_mesh = json!({"primitives": [{"attributes": attributes, "indices": indices}]});
    if let Some(name) = &opts.name {
        gltf_mesh["name"] = json!(name);
    }
    let doc = json!({
        "asset": {"version": "2.0", "generator": "btf-core write_gltf"},
        "scene": 0,
        "scenes": [{"nodes": roots}],
        "nodes": nodes,
        "meshes": [gltf_mesh],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": accessors,
    });
    (doc, bin)
}

/// A GLB container: the 12-byte header, the JSON chunk (padded with spaces), the BIN chunk
/// (`bin` is already a multiple of 4 bytes).
fn glb_bytes(doc: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut json = doc.to_string().into_bytes();
    json.resize(json.len().next_multiple_of(4), b' ');
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(bin);
    out
}

/// A file name as a URI reference: every byte but RFC 3986's unreserved characters as %XX
/// (the inverse of `percent_decode`).
fn percent_encode(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'-' | b'.' | b'_' | b'~') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Normals and tangents after a round trip (unit vectors): the reader renormalises what
    /// was written bit for bit, and normalising an f32 unit vector moves each component by a
    /// few ulp of 1 (1.2e-7 each).
    const ROUND_TRIP_UNIT_VECTOR: f32 = 1e-6;
    /// Positions under a node chain (world units, meshes of size ~2 moved by ~3): the reader's
    /// and this test's matrix products round differently, a few ulp of the coordinates.
    const TRANSFORMED_POSITION: f32 = 1e-5;
    /// MikkTSpace's tangent of a flat quad against its analytic +x (unit vectors): rounding
    /// of MikkTSpace's own f32 sums.
    const MIKKTSPACE_FLAT: f32 = 1e-5;

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("btf-gltf-test-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn assert_unit_vectors_close(what: &str, a: impl Iterator<Item = Vec3>, b: impl Iterator<Item = Vec3>) {
        for (i, (x, y)) in a.zip(b).enumerate() {
            let d = (x - y).abs().max_element();
            assert!(d <= ROUND_TRIP_UNIT_VECTOR, "{what} {i}: {x} vs {y}, {d} > {ROUND_TRIP_UNIT_VECTOR}");
        }
    }

    /// Loaded equals written: positions, uvs and indices bit for bit, normals and tangents
    /// within [`ROUND_TRIP_UNIT_VECTOR`], handedness exactly.
    fn assert_round_trip(what: &str, written: &Mesh, loaded: &Mesh) {
        assert_eq!(loaded.positions, written.positions, "{what}: positions");
        assert_eq!(loaded.uv0, written.uv0, "{what}: uvs");
        assert_eq!(loaded.indices, written.indices, "{what}: indices");
        assert_unit_vectors_close(what, loaded.normals.iter().copied(), written.normals.iter().copied());
        let xyz = |m: &Mesh| m.tangents.iter().map(|t| t.truncate()).collect::<Vec<_>>();
        assert_unit_vectors_close(what, xyz(loaded).into_iter(), xyz(written).into_iter());
        let w = |m: &Mesh| m.tangents.iter().map(|t| t.w).collect::<Vec<_>>();
        assert_eq!(w(loaded), w(written), "{what}: handedness");
    }

    #[test]
    fn written_files_load_back_as_the_mesh() {
        let d = dir("round-trip");
        let mut mirrored = Mesh::plane(1.0);
        mirrored.transform(Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
        assert!(mirrored.tangents.iter().all(|t| t.w == -1.0));
        let meshes = [
            ("plane", Mesh::plane(2.0)),
            ("sphere", Mesh::sphere(1.0, 16, 8)),
            ("cloth", Mesh::cloth(2.0, 8)),
            ("mirrored", mirrored),
        ];
        for (name, mesh) in &meshes {
            let named = GltfWriteOptions { name: Some(name.to_string()), ..GltfWriteOptions::default() };
            let external = GltfWriteOptions { external_buffer: Some(format!("{name} data.bin")), ..named.clone() };
            for (file, opts) in [
                (format!("{name}.glb"), &named),
                (format!("{name}.gltf"), &named),
                (format!("{name} external.gltf"), &external),
            ] {
                let path = d.join(&file);
                write_gltf(mesh, &path, opts).unwrap();
                let loaded = load_gltf(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
                assert_round_trip(&file, mesh, &loaded);
                assert_eq!(loaded.primitives.len(), 1);
                assert!(loaded.primitives[0].0.contains(&format!("'{name}'")), "{file}: {:?}", loaded.primitives);
            }
            // The external buffer's name is escaped in the JSON and written unescaped beside it.
            let text = std::fs::read_to_string(d.join(format!("{name} external.gltf"))).unwrap();
            assert!(text.contains(&format!("\"{name}%20data.bin\"")), "{text}");
            assert!(d.join(format!("{name} data.bin")).is_file());
        }
        // More vertices than u16 indices address: u32 indices.
        let big = Mesh::cloth(1.0, 256);
        assert!(big.positions.len() >= u16::MAX as usize);
        let path = d.join("big.glb");
        write_gltf(&big, &path, &GltfWriteOptions::default()).unwrap();
        let g = ::gltf::Gltf::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        let indices = g.meshes().next().unwrap().primitives().next().unwrap().indices().unwrap();
        assert_eq!(indices.data_type(), ::gltf::accessor::DataType::U32);
        assert_round_trip("big.glb", &big, &load_gltf(&path).unwrap());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn written_tangents_mean_what_gltf_says() {
        // Read with the gltf crate alone: a file's bitangent cross(n, t) * w points towards
        // decreasing v (up in the texture image). The plane's v runs along -z, so the file's
        // bitangent is +z, where ours (w = +1) is -z.
        let d = dir("handedness");
        let path = d.join("plane.glb");
        write_gltf(&Mesh::plane(1.0), &path, &GltfWriteOptions::default()).unwrap();
        let g = ::gltf::Gltf::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        let blob = g.blob.clone().unwrap();
        let prim = g.meshes().next().unwrap().primitives().next().unwrap();
        let reader = prim.reader(|_| Some(blob.as_slice()));
        let normals: Vec<Vec3> = reader.read_normals().unwrap().map(Vec3::from_array).collect();
        let tangents: Vec<Vec4> = reader.read_tangents().unwrap().map(Vec4::from_array).collect();
        for (n, t) in normals.iter().zip(&tangents) {
            assert_eq!(t.w, -1.0);
            let bitangent = n.cross(t.truncate()) * t.w;
            assert!((bitangent - Vec3::Z).length() < ROUND_TRIP_UNIT_VECTOR, "file bitangent {bitangent}");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn instances_are_node_chains_applied_parent_first() {
        let d = dir("instances");
        let path = d.join("two.gltf");
        let chain = vec![
            NodeTransform::from_translation(Vec3::new(0.0, 0.5, 0.0)),
            NodeTransform::from_scale(Vec3::splat(2.0)),
        ];
        let turned =
            NodeTransform { rotation: Quat::from_rotation_y(0.7), ..NodeTransform::from_translation(Vec3::X * 3.0) };
        let opts = GltfWriteOptions { instances: vec![chain.clone(), vec![turned]], ..GltfWriteOptions::default() };
        let mesh = Mesh::cloth(1.0, 4);
        write_gltf(&mesh, &path, &opts).unwrap();
        let loaded = load_gltf(&path).unwrap();
        let mut expected = Mesh::default();
        for m in [chain[0].matrix() * chain[1].matrix(), turned.matrix()] {
            let mut copy = mesh.clone();
            copy.transform(m);
            expected.append(copy).unwrap();
        }
        assert_eq!(loaded.primitives.len(), 2);
        assert_eq!(loaded.indices, expected.indices);
        for (i, (a, b)) in loaded.positions.iter().zip(&expected.positions).enumerate() {
            assert!((*a - *b).abs().max_element() < TRANSFORMED_POSITION, "position {i}: {a} vs {b}");
        }
        assert_unit_vectors_close("normal", loaded.normals.iter().copied(), expected.normals.iter().copied());
        let xyz = |m: &Mesh| m.tangents.iter().map(|t| t.truncate()).collect::<Vec<_>>();
        assert_unit_vectors_close("tangent", xyz(&loaded).into_iter(), xyz(&expected).into_iter());
        // translation * scale, not the other order: the first instance's plane lies at y = 0.5.
        let first = &loaded.positions[..mesh.positions.len()];
        let mean_y = first.iter().map(|p| p.y).sum::<f32>() / first.len() as f32;
        let expected_y = 0.5 + 2.0 * mesh.positions.iter().map(|p| p.y).sum::<f32>() / first.len() as f32;
        assert!((mean_y - expected_y).abs() < TRANSFORMED_POSITION, "{mean_y} vs {expected_y}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn omitted_attributes_give_the_readers_errors_or_mikktspace() {
        let d = dir("omitted");
        let quad = GltfWriteOptions { name: Some("quad".into()), ..GltfWriteOptions::default() };
        let cases = [
            (
                "no-uv.glb",
                GltfWriteOptions { uvs: false, ..quad.clone() },
                ["no-uv.glb", "mesh 0 'quad' primitive 0", "TEXCOORD_0"],
            ),
            (
                "no-normal.gltf",
                GltfWriteOptions { normals: false, ..quad.clone() },
                ["no-normal.gltf", "primitive 0", "NORMAL"],
            ),
        ];
        for (file, opts, needles) in cases {
            let path = d.join(file);
            write_gltf(&Mesh::plane(1.0), &path, &opts).unwrap();
            let e = load_gltf(&path).expect_err(file).to_string();
            for n in needles {
                assert!(e.contains(n), "{file}: expected '{n}' in: {e}");
            }
        }
        // Without tangents: MikkTSpace on the unwelded quad, the plane's own frame.
        let path = d.join("no-tangents.gltf");
        write_gltf(&Mesh::plane(1.0), &path, &GltfWriteOptions { tangents: false, ..quad }).unwrap();
        let m = load_gltf(&path).unwrap();
        assert_eq!(m.positions.len(), 6);
        for t in &m.tangents {
            assert!((t.truncate() - Vec3::X).length() < MIKKTSPACE_FLAT && t.w == 1.0, "tangent {t}");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    /// Writes the plane as an embedded .gltf and edits its JSON.
    fn edited(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
        let opts = GltfWriteOptions { name: Some("quad".into()), ..GltfWriteOptions::default() };
        write_gltf(&Mesh::plane(1.0), path, &opts).unwrap();
        let mut doc: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
        edit(&mut doc);
        std::fs::write(path, serde_json::to_vec(&doc).unwrap()).unwrap();
    }

    #[test]
    fn parts_the_renderer_does_not_use_are_skipped_with_their_names() {
        let d = dir("tolerant");
        // The Khronos Duck's case: a camera without `type` (the gltf crate requires it).
        let path = d.join("camera.gltf");
        edited(&path, |doc| {
            doc["cameras"] = json!([{ "perspective": { "yfov": 0.66, "znear": 0.01 } }]);
            doc["nodes"][0]["camera"] = json!(0);
        });
        let s = load_gltf_scene(&path).unwrap();
        assert_eq!(s.mesh.triangle_count(), 2);
        assert!(s.skipped.iter().any(|l| l.starts_with("cameras[0]")), "{:?}", s.skipped);
        assert!(s.skipped.iter().any(|l| l.starts_with("nodes[0].camera")), "{:?}", s.skipped);
        // An extension nobody implements, required, used on a node and on the primitive.
        let path = d.join("extension.gltf");
        edited(&path, |doc| {
            doc["extensionsUsed"] = json!(["VENDOR_made_up"]);
            doc["extensionsRequired"] = json!(["VENDOR_made_up"]);
            doc["nodes"][0]["extensions"] = json!({ "VENDOR_made_up": { "x": 1 } });
            doc["meshes"][0]["primitives"][0]["extensions"] = json!({ "VENDOR_made_up": {} });
        });
        let s = load_gltf_scene(&path).unwrap();
        assert!(s.skipped.iter().any(|l| l.contains("extensionsRequired (VENDOR_made_up)")), "{:?}", s.skipped);
        // A texture-only material: the material, its texture, image and sampler are skipped.
        let path = d.join("material.gltf");
        edited(&path, |doc| {
            doc["materials"] = json!([{ "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 } } }]);
            doc["textures"] = json!([{ "source": 0, "sampler": 0 }]);
            doc["images"] = json!([{ "uri": "missing.png" }]);
            doc["samplers"] = json!([{}]);
            doc["meshes"][0]["primitives"][0]["material"] = json!(0);
        });
        let s = load_gltf_scene(&path).unwrap();
        for kind in ["materials[0]", "textures[0]", "images[0]", "samplers[0]"] {
            assert!(s.skipped.iter().any(|l| l.starts_with(kind)), "{kind}: {:?}", s.skipped);
        }
        // A primitive without TEXCOORD_0 beside one with it: skipped, named; alone: an error.
        let path = d.join("helper.gltf");
        edited(&path, |doc| {
            let mut helper = doc["meshes"][0]["primitives"][0].clone();
            helper["attributes"].as_object_mut().unwrap().remove("TEXCOORD_0");
            doc["meshes"][0]["primitives"].as_array_mut().unwrap().push(helper);
        });
        let s = load_gltf_scene(&path).unwrap();
        assert_eq!(s.mesh.primitives.len(), 1);
        assert!(s.skipped.iter().any(|l| l.starts_with("mesh 0 'quad' primitive 1: no TEXCOORD_0")), "{:?}", s.skipped);
        let path = d.join("no-carrier.gltf");
        edited(&path, |doc| {
            doc["meshes"][0]["primitives"][0]["attributes"].as_object_mut().unwrap().remove("TEXCOORD_0");
        });
        let e = load_gltf_scene(&path).unwrap_err().to_string();
        assert!(
            e.contains("nothing in the scene can carry the BTF") && e.contains("primitive 0: no TEXCOORD_0"),
            "{e}"
        );
        // A malformed object the renderer does read: named, and the path given once.
        let path = d.join("bad-node.gltf");
        edited(&path, |doc| doc["nodes"][0]["mesh"] = json!("zero"));
        let e = load_gltf_scene(&path).unwrap_err().to_string();
        assert!(e.contains("nodes[0]"), "{e}");
        assert_eq!(e.matches("bad-node.gltf").count(), 1, "{e}");
        println!("{e}\n{:?}", s.skipped);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn bad_requests_are_errors() {
        let d = dir("bad");
        let plane = Mesh::plane(1.0);
        let ok = GltfWriteOptions::default();
        let cases: [(&str, Mesh, GltfWriteOptions, &str); 7] = [
            ("a.obj", plane.clone(), ok.clone(), ".gltf or .glb"),
            (
                "a.glb",
                plane.clone(),
                GltfWriteOptions { external_buffer: Some("a.bin".into()), ..ok.clone() },
                "needs a .gltf",
            ),
            (
                "a.gltf",
                plane.clone(),
                GltfWriteOptions { external_buffer: Some("../a.bin".into()), ..ok.clone() },
                "plain file name",
            ),
            ("a.gltf", plane.clone(), GltfWriteOptions { instances: vec![], ..ok.clone() }, "at least one instance"),
            (
                "a.gltf",
                plane.clone(),
                GltfWriteOptions { instances: vec![vec![]], ..ok.clone() },
                "at least one instance",
            ),
            (
                "a.gltf",
                plane.clone(),
                GltfWriteOptions {
                    instances: vec![vec![NodeTransform {
                        rotation: Quat::from_xyzw(0.0, 0.0, 0.0, 2.0),
                        ..NodeTransform::IDENTITY
                    }]],
                    ..ok.clone()
                },
                "unit quaternion",
            ),
            ("a.gltf", Mesh { indices: vec![0, 1, 9], ..plane.clone() }, ok.clone(), "out of range"),
        ];
        for (file, mesh, opts, needle) in cases {
            let e = write_gltf(&mesh, &d.join(file), &opts).expect_err(needle).to_string();
            assert!(e.contains(needle), "{file}: expected '{needle}' in: {e}");
            assert!(!d.join(file).exists(), "{file} was written");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn percent_escapes_encode_what_they_decode() {
        assert_eq!(percent_encode("quad data.bin"), "quad%20data.bin");
        assert_eq!(percent_encode("a-b_c~d.BIN"), "a-b_c~d.BIN");
        for s in ["quad data.bin", "100%.bin", "ü #?.bin"] {
            assert_eq!(percent_decode(&percent_encode(s)), s);
        }
    }

    #[test]
    fn percent_escapes_decode() {
        assert_eq!(percent_decode("a%20b.bin"), "a b.bin");
        assert_eq!(percent_decode("100%"), "100%");
        assert_eq!(percent_decode("%zz"), "%zz");
    }
}
