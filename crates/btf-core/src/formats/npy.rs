//! NumPy `.npy` files (format versions 1-3) holding 2D little-endian float arrays, for
//! `btf query`: read `<f4` or `<f8` in C order, write `<f4`. Anything else is a clear error.

use std::path::Path;

use crate::error::{Error, Result};

/// A 2D float array: rows x cols, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Array2 {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Values, row-major.
    pub data: Vec<f32>,
}

const MAGIC: &[u8] = b"\x93NUMPY";

/// Reads a 2D float32 or float64 C-order array (float64 is narrowed to f32).
pub fn read_npy(path: &Path) -> Result<Array2> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_npy(&bytes, path)
}

fn parse_npy(b: &[u8], path: &Path) -> Result<Array2> {
    let bad = |why: &str| Error::format(path, format!("not a supported .npy file: {why}"));
    if b.len() < 10 || &b[..6] != MAGIC {
        return Err(bad("missing the \\x93NUMPY magic"));
    }
    let major = b[6];
    let (hlen, start): (usize, usize) = match major {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 => {
            if b.len() < 12 {
                return Err(bad("truncated header"));
            }
            (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12)
        }
        v => {
            return Err(Error::UnsupportedVersion {
                path: path.into(),
                found: v.to_string(),
                supported: "1, 2, 3".into(),
            });
        }
    };
    let header = b.get(start..start.saturating_add(hlen)).ok_or_else(|| bad("truncated header"))?;
    let header = std::str::from_utf8(header).map_err(|_| bad("header is not text"))?;
    let field = |key: &str| -> Option<&str> {
        let i = header.find(&format!("'{key}'"))?;
        Some(header[i + key.len() + 2..].trim_start().trim_start_matches(':').trim_start())
    };
    let descr = field("descr").ok_or_else(|| bad("no 'descr'"))?;
    let elem = if descr.starts_with("'<f4'") {
        4
    } else if descr.starts_with("'<f8'") {
        8
    } else {
        return Err(bad(&format!("dtype {} (expected '<f4' or '<f8')", descr.split(',').next().unwrap_or(""))));
    };
    if !field("fortran_order").is_some_and(|f| f.starts_with("False")) {
        return Err(bad("Fortran order is not supported (save with np.ascontiguousarray)"));
    }
    let shape = field("shape").ok_or_else(|| bad("no 'shape'"))?;
    let inner = shape.trim_start_matches('(').split(')').next().unwrap_or("");
    let dims: Vec<usize> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| bad("bad shape")))
        .collect::<Result<_>>()?;
    if dims.len() != 2 {
        return Err(bad(&format!("shape {dims:?} is not 2D")));
    }
    let (rows, cols) = (dims[0], dims[1]);
    let n = rows.checked_mul(cols).and_then(|n| n.checked_mul(elem)).ok_or_else(|| bad("shape overflows"))?;
    let data_start = start + hlen;
    if b.len() - data_start.min(b.len()) != n {
        return Err(Error::Truncated {
            path: path.into(),
            why: format!(
                "{} data bytes for shape ({rows}, {cols}) of {elem}-byte floats, expected {n}",
                b.len() - data_start.min(b.len())
            ),
        });
    }
    let raw = &b[data_start..];
    let data: Vec<f32> = if elem == 4 {
        raw.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    } else {
        raw.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("invariant: 8 bytes")) as f32).collect()
    };
    Ok(Array2 { rows, cols, data })
}

/// Writes a 2D `<f4` array atomically (format version 1).
pub fn write_npy(path: &Path, a: &Array2) -> Result<()> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}", a.rows, a.cols);
    // Pad so that the data starts on a 64-byte boundary, ending the header with '\n'.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * a.data.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in &a.data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    crate::fs::write_bytes_atomic(path, &out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let dir = std::env::temp_dir().join(format!("btf-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        let a = Array2 { rows: 2, cols: 3, data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5] };
        write_npy(&p, &a).unwrap();
        assert_eq!(read_npy(&p).unwrap(), a);
        let bytes = std::fs::read(&p).unwrap();
        for cut in [0, 5, 9, 20, bytes.len() - 1] {
            assert!(parse_npy(&bytes[..cut], &p).is_err(), "truncated at {cut}");
        }
        let mut wrong = bytes.clone();
        let i = bytes.windows(3).position(|w| w == b"<f4").unwrap();
        wrong[i + 1] = b'i';
        assert!(parse_npy(&wrong, &p).unwrap_err().to_string().contains("dtype"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
