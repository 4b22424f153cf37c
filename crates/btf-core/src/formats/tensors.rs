//! A thin layer over the `safetensors` crate: typed reads with shape checks, and an atomic writer.
//! Shared by sample files and model files.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use half::f16;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::error::{Error, Result};

#[cfg(not(target_endian = "little"))]
compile_error!("safetensors data is little-endian; this crate reinterprets it in place");

/// The largest safetensors file read (the 64 GiB of a dense container plus its header): larger
/// files are an error before anything is allocated; smaller ones are read with a fallible
/// allocation.
pub const MAX_TENSOR_FILE_BYTES: u64 = crate::samples::MAX_DENSE_BYTES + MAX_HEADER_BYTES;

/// The longest header accepted (the safetensors crate's own limit is 100 MB; ours hold a few
/// KB of JSON).
pub const MAX_HEADER_BYTES: u64 = 1 << 24;

/// Checks the header before the safetensors crate does, so that each problem is named with the
/// tensor it belongs to: the header length against the file, the JSON, and for every tensor a
/// known dtype, its shape's size against its byte range, and the range inside the data.
fn check_header(path: &Path, b: &[u8]) -> Result<()> {
    let bad = |why: String| Error::format(path, format!("not a valid safetensors file: {why}"));
    let n = b.get(..8).map(|h| u64::from_le_bytes(h.try_into().expect("invariant: 8 bytes"))).ok_or_else(|| {
        Error::Truncated { path: path.into(), why: format!("{} bytes, less than the 8-byte header length", b.len()) }
    })?;
    if n > MAX_HEADER_BYTES {
        return Err(bad(format!("a header of {n} bytes (at most {MAX_HEADER_BYTES})")));
    }
    let header = b.get(8..8 + n as usize).ok_or_else(|| Error::Truncated {
        path: path.into(),
        why: format!("the header says {n} bytes, the file holds {} after the length", b.len() - 8),
    })?;
    let data_len = (b.len() - 8 - n as usize) as u64;
    let json: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|e| bad(format!("the header is not a JSON object: {e}")))?;
    for (name, v) in &json {
        if name == "__metadata__" {
            continue;
        }
        let shown: String = name.chars().take(64).collect();
        let t = |why: String| bad(format!("tensor '{shown}': {why}"));
        let dtype = v.get("dtype").and_then(|d| d.as_str()).ok_or_else(|| t("no dtype".into()))?;
        let size = match dtype {
            "F64" | "I64" | "U64" => 8,
            "F32" | "I32" | "U32" => 4,
            "F16" | "BF16" | "I16" | "U16" => 2,
            "I8" | "U8" | "BOOL" => 1,
            d => {
                return Err(t(format!(
                    "dtype '{}' is not one this build reads",
                    d.chars().take(16).collect::<String>()
                )));
            }
        };
        let dims = v.get("shape").and_then(|s| s.as_array()).ok_or_else(|| t("no shape".into()))?;
        let elems = dims.iter().try_fold(1u64, |acc, d| d.as_u64().and_then(|d| acc.checked_mul(d)));
        let elems = elems.ok_or_else(|| t("a shape that is not a list of sizes, or overflows".into()))?;
        let offsets = v.get("data_offsets").and_then(|o| o.as_array()).ok_or_else(|| t("no data_offsets".into()))?;
        let (Some(begin), Some(end)) =
            (offsets.first().and_then(|o| o.as_u64()), offsets.get(1).and_then(|o| o.as_u64()))
        else {
            return Err(t("data_offsets are not two sizes".into()));
        };
        if begin > end || end > data_len {
            return Err(t(format!("bytes {begin}..{end} outside the {data_len} bytes of data")));
        }
        if elems.checked_mul(size) != Some(end - begin) {
            return Err(t(format!(
                "shape {dims:?} of {dtype} needs {} bytes, its range holds {}",
                elems.saturating_mul(size),
                end - begin
            )));
        }
    }
    Ok(())
}

/// A safetensors file read into memory, with its `__metadata__` map.
pub struct TensorFile {
    path: PathBuf,
    bytes: Vec<u8>,
    metadata: HashMap<String, String>,
}

impl TensorFile {
    /// Reads and validates the header (the safetensors crate checks every tensor's offsets
    /// against the buffer's length).
    pub fn open(path: &Path) -> Result<Self> {
        let bytes = crate::fs::read_limited(path, MAX_TENSOR_FILE_BYTES, "a safetensors file")?;
        check_header(path, &bytes)?;
        let metadata = {
            let (_, meta) = SafeTensors::read_metadata(&bytes)
                .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))?;
            SafeTensors::deserialize(&bytes)
                .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))?;
            meta.metadata().clone().unwrap_or_default()
        };
        Ok(Self { path: path.to_path_buf(), bytes, metadata })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The `__metadata__` string map.
    pub fn metadata(&self) -> &HashMap<String, String> {
        &self.metadata
    }

    /// A metadata entry that must exist.
    pub fn require_meta(&self, key: &str) -> Result<&str> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| Error::format(&self.path, format!("metadata entry '{key}' is missing")))
    }

    fn view(&self, name: &str) -> Result<TensorView<'_>> {
        let st = SafeTensors::deserialize(&self.bytes)
            .map_err(|e| Error::format(&self.path, format!("not a valid safetensors file: {e}")))?;
        st.tensor(name).map_err(|_| Error::format(&self.path, format!("tensor '{name}' is missing")))
    }

    /// Names of all tensors, sorted.
    pub fn names(&self) -> Result<Vec<String>> {
        let st = SafeTensors::deserialize(&self.bytes)
            .map_err(|e| Error::format(&self.path, format!("not a valid safetensors file: {e}")))?;
        let mut n: Vec<String> = st.names().into_iter().map(str::to_string).collect();
        n.sort();
        Ok(n)
    }

    /// Shape and dtype of a tensor.
    pub fn shape(&self, name: &str) -> Result<(Vec<usize>, Dtype)> {
        let v = self.view(name)?;
        Ok((v.shape().to_vec(), v.dtype()))
    }

    fn check_shape(&self, name: &str, got: &[usize], expected: Option<&[usize]>) -> Result<()> {
        if let Some(e) = expected
            && e != got
        {
            return Err(Error::format(&self.path, format!("tensor '{name}' has shape {got:?}, expected {e:?}")));
        }
        Ok(())
    }

    /// An f32 tensor (F32, or F16 widened), with an optional expected shape. Non-finite values
    /// are an error.
    pub fn f32(&self, name: &str, expected_shape: Option<&[usize]>) -> Result<(Vec<usize>, Vec<f32>)> {
        let v = self.view(name)?;
        self.check_shape(name, v.shape(), expected_shape)?;
        // Allocated by `try_zeroed`: a failed allocation is an error, and a large tensor (a dense
        // sample container) gets huge pages for its random reads.
        let data: Vec<f32> = match v.dtype() {
            Dtype::F32 => {
                let mut data = crate::samples::try_zeroed(v.data().len() / 4)?;
                bytemuck::cast_slice_mut::<f32, u8>(&mut data).copy_from_slice(v.data());
                data
            }
            Dtype::F16 => {
                let mut data = crate::samples::try_zeroed(v.data().len() / 2)?;
                for (x, b) in data.iter_mut().zip(v.data().chunks_exact(2)) {
                    *x = f16::from_ne_bytes([b[0], b[1]]).to_f32(); // native order, as the copies beside it
                }
                data
            }
            d => {
                return Err(Error::format(&self.path, format!("tensor '{name}' has dtype {d:?}, expected F32 or F16")));
            }
        };
        if let Some(i) = data.iter().position(|x| !x.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("{}: tensor '{name}' element {i}", self.path.display()),
                value: data[i],
            });
        }
        Ok((v.shape().to_vec(), data))
    }

    /// An F16 tensor as stored, with an optional expected shape.
    pub fn f16(&self, name: &str, expected_shape: Option<&[usize]>) -> Result<(Vec<usize>, Vec<f16>)> {
        let v = self.view(name)?;
        self.check_shape(name, v.shape(), expected_shape)?;
        if v.dtype() != Dtype::F16 {
            return Err(Error::format(&self.path, format!("tensor '{name}' has dtype {:?}, expected F16", v.dtype())));
        }
        let mut data: Vec<f16> = crate::samples::try_zeroed(v.data().len() / 2)?;
        bytemuck::cast_slice_mut::<f16, u8>(&mut data).copy_from_slice(v.data());
        if let Some(i) = data.iter().position(|x| !x.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("{}: tensor '{name}' element {i}", self.path.display()),
                value: data[i].to_f32(),
            });
        }
        Ok((v.shape().to_vec(), data))
    }
}

/// Collects tensors and metadata, then writes one safetensors file atomically.
#[derive(Default)]
pub struct TensorWriter {
    tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
    metadata: HashMap<String, String>,
}

impl TensorWriter {
    /// An empty writer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a metadata entry.
    pub fn meta(&mut self, key: &str, value: impl Into<String>) -> &mut Self {
        self.metadata.insert(key.to_string(), value.into());
        self
    }

    /// Adds an f32 tensor.
    pub fn f32(&mut self, name: &str, shape: &[usize], data: &[f32]) -> &mut Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        self.tensors.push((name.to_string(), Dtype::F32, shape.to_vec(), bytemuck::cast_slice(data).to_vec()));
        self
    }

    /// Adds an f16 tensor.
    pub fn f16(&mut self, name: &str, shape: &[usize], data: &[f16]) -> &mut Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        self.tensors.push((name.to_string(), Dtype::F16, shape.to_vec(), bytemuck::cast_slice(data).to_vec()));
        self
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let views = self
            .tensors
            .iter()
            .map(|(n, d, s, b)| {
                TensorView::new(*d, s.clone(), b)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| Error::InvalidArgument(format!("tensor '{n}': {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        let bytes = safetensors::serialize(views, Some(self.metadata.clone()))
            .map_err(|e| Error::InvalidArgument(format!("cannot serialise {}: {e}", path.display())))?;
        crate::fs::write_bytes_atomic(path, &bytes)
    }
}
