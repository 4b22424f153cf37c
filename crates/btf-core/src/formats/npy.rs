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

/// The largest .npy file read (1 GiB: 22 M queries of 8 float32 columns, or 11 M in float64).
pub const MAX_NPY_BYTES: u64 = 1 << 30;

/// The longest header accepted (NumPy writes under 128 bytes for 2D arrays; the format allows
/// 4 GiB in version 2).
pub const MAX_HEADER_BYTES: usize = 1 << 16;

/// Reads a 2D float32 or float64 C-order array (float64 is narrowed to f32), at most
/// [`MAX_NPY_BYTES`].
pub fn read_npy(path: &Path) -> Result<Array2> {
    let bytes = crate::fs::read_limited(path, MAX_NPY_BYTES, "a .npy file")?;
    parse_npy(&bytes, path)
}

/// `s` cut to `n` characters for a message (a hostile header is not echoed whole).
fn excerpt(s: &str, n: usize) -> String {
    if s.chars().count() <= n { s.to_string() } else { format!("{}...", s.chars().take(n).collect::<String>()) }
}

/// The value of one header key.
#[derive(Debug, PartialEq)]
enum Value {
    Str(String),
    Bool(bool),
    Tuple(Vec<u64>),
}

/// Parses the header's Python dict literal: `{'descr': '<f4', 'fortran_order': False,
/// 'shape': (3, 8), }` (keys in any order, each once; trailing comma and spaces allowed).
fn parse_header(h: &str) -> std::result::Result<Vec<(String, Value)>, String> {
    let b = h.trim_end_matches(['\n', ' ', '\0']).as_bytes();
    let mut i = 0;
    let skip = |i: &mut usize| {
        while *i < b.len() && b[*i] == b' ' {
            *i += 1;
        }
    };
    let expect = |i: &mut usize, c: u8| -> std::result::Result<(), String> {
        skip(i);
        if b.get(*i) == Some(&c) {
            *i += 1;
            Ok(())
        } else {
            Err(format!("expected '{}' at byte {}", c as char, *i))
        }
    };
    let string = |i: &mut usize| -> std::result::Result<String, String> {
        skip(i);
        let q = *b.get(*i).ok_or("a string expected at the end")?;
        if q != b'\'' && q != b'"' {
            return Err(format!("a quoted string expected at byte {}", *i));
        }
        let end = b[*i + 1..].iter().position(|&c| c == q).ok_or("an unterminated string")?;
        let v = String::from_utf8_lossy(&b[*i + 1..*i + 1 + end]).into_owned();
        *i += end + 2;
        Ok(v)
    };
    expect(&mut i, b'{')?;
    let mut out: Vec<(String, Value)> = Vec::new();
    loop {
        skip(&mut i);
        if b.get(i) == Some(&b'}') {
            i += 1;
            break;
        }
        let key = string(&mut i)?;
        expect(&mut i, b':')?;
        skip(&mut i);
        let value = match b.get(i) {
            Some(b'\'' | b'"') => Value::Str(string(&mut i)?),
            Some(b'T') if b[i..].starts_with(b"True") => {
                i += 4;
                Value::Bool(true)
            }
            Some(b'F') if b[i..].starts_with(b"False") => {
                i += 5;
                Value::Bool(false)
            }
            Some(b'(') => {
                i += 1;
                let end = b[i..].iter().position(|&c| c == b')').ok_or("an unterminated tuple")?;
                let inner = std::str::from_utf8(&b[i..i + end]).map_err(|_| "a tuple that is not text")?;
                i += end + 1;
                let dims = inner
                    .split(',')
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .map(|s| s.parse::<u64>().map_err(|_| format!("'{}' is not a dimension", excerpt(s, 24))))
                    .collect::<std::result::Result<Vec<u64>, String>>()?;
                Value::Tuple(dims)
            }
            _ => return Err(format!("an unknown value for '{}'", excerpt(&key, 24))),
        };
        if out.iter().any(|(k, _)| *k == key) {
            return Err(format!("the key '{}' appears twice", excerpt(&key, 24)));
        }
        out.push((key, value));
        skip(&mut i);
        match b.get(i) {
            Some(b',') => i += 1,
            Some(b'}') => {}
            _ => return Err(format!("',' or '}}' expected at byte {i}")),
        }
    }
    skip(&mut i);
    if i != b.len() {
        return Err(format!("{} bytes after the header's dict", b.len() - i));
    }
    Ok(out)
}

/// Parses the bytes of a .npy file; `path` names it in errors.
pub fn parse_npy(b: &[u8], path: &Path) -> Result<Array2> {
    let bad = |why: &str| Error::format(path, format!("not a supported .npy file: {why}"));
    if b.len() < 10 || &b[..6] != MAGIC {
        return Err(bad("missing the \\x93NUMPY magic"));
    }
    let major = b[6];
    let (hlen, start): (usize, usize) = match major {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 => {
            if b.len() < 12 {
                return Err(Error::Truncated { path: path.into(), why: "the header length field".into() });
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
    if hlen > MAX_HEADER_BYTES {
        return Err(bad(&format!("a header of {hlen} bytes (at most {MAX_HEADER_BYTES})")));
    }
    let header = b.get(start..start + hlen).ok_or_else(|| Error::Truncated {
        path: path.into(),
        why: format!(
            "the header says {hlen} bytes, the file holds {} after the preamble",
            b.len() - start.min(b.len())
        ),
    })?;
    let header = std::str::from_utf8(header).map_err(|_| bad("the header is not text"))?;
    let dict = parse_header(header).map_err(|e| bad(&format!("header {}: {e}", excerpt(header.trim_end(), 80))))?;
    let get = |key: &str| dict.iter().find(|(k, _)| k == key).map(|(_, v)| v);
    if let Some((k, _)) = dict.iter().find(|(k, _)| !["descr", "fortran_order", "shape"].contains(&k.as_str())) {
        return Err(bad(&format!("an unknown header key '{}'", excerpt(k, 24))));
    }
    let elem = match get("descr") {
        Some(Value::Str(d)) if d == "<f4" => 4,
        Some(Value::Str(d)) if d == "<f8" => 8,
        Some(Value::Str(d)) => return Err(bad(&format!("dtype '{}' (expected '<f4' or '<f8')", excerpt(d, 24)))),
        _ => return Err(bad("no 'descr' string")),
    };
    match get("fortran_order") {
        Some(Value::Bool(false)) => {}
        Some(Value::Bool(true)) => return Err(bad("Fortran order is not supported (save with np.ascontiguousarray)")),
        _ => return Err(bad("no 'fortran_order' True or False")),
    }
    let dims = match get("shape") {
        Some(Value::Tuple(d)) => d,
        _ => return Err(bad("no 'shape' tuple")),
    };
    if dims.len() != 2 {
        return Err(bad(&format!("shape {dims:?} is not 2D")));
    }
    let (rows, cols) = (dims[0], dims[1]);
    let n = rows
        .checked_mul(cols)
        .and_then(|n| n.checked_mul(elem))
        .filter(|&n| n <= MAX_NPY_BYTES)
        .ok_or_else(|| bad(&format!("shape ({rows}, {cols}) needs more than the {MAX_NPY_BYTES} bytes read")))?
        as usize;
    let data_start = start + hlen;
    let have = b.len() - data_start;
    if have < n {
        return Err(Error::Truncated {
            path: path.into(),
            why: format!("{have} data bytes for shape ({rows}, {cols}) of {elem}-byte floats, expected {n}"),
        });
    }
    if have > n {
        return Err(bad(&format!("{} bytes after the data of shape ({rows}, {cols})", have - n)));
    }
    let raw = &b[data_start..];
    let data: Vec<f32> = if elem == 4 {
        raw.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    } else {
        raw.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("invariant: 8 bytes")) as f32).collect()
    };
    Ok(Array2 { rows: rows as usize, cols: cols as usize, data })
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

    /// A file of the given header and `data` bytes.
    fn npy(header: &str, data: usize) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&[1, 0]);
        b.extend_from_slice(&(header.len() as u16).to_le_bytes());
        b.extend_from_slice(header.as_bytes());
        b.extend(std::iter::repeat_n(0u8, data));
        b
    }

    #[test]
    fn headers_are_parsed_not_searched() {
        let p = Path::new("q.npy");
        let err = |b: &[u8]| parse_npy(b, p).unwrap_err().to_string();
        let ok = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }\n";
        assert_eq!(parse_npy(&npy(ok, 24), p).unwrap().rows, 2);
        let reordered = "{'shape': (2, 3), 'descr': '<f4', 'fortran_order': False}";
        assert_eq!(parse_npy(&npy(reordered, 24), p).unwrap().cols, 3);
        assert!(err(&npy(ok, 28)).contains("4 bytes after the data"), "extra bytes are not a truncation");
        assert!(err(&npy(ok, 20)).contains("truncated"));
        let twice = "{'descr': '<f4', 'descr': '<f8', 'fortran_order': False, 'shape': (2, 3)}";
        assert!(err(&npy(twice, 24)).contains("appears twice"));
        let unknown = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), 'x': 'y'}";
        assert!(err(&npy(unknown, 24)).contains("unknown header key 'x'"));
        let huge = format!("{{'descr': '{}', 'fortran_order': False, 'shape': (2, 3)}}", "A".repeat(50_000));
        let e = err(&npy(&huge, 24));
        assert!(e.len() < 400, "a {}-byte message echoes the header", e.len());
        let big = "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296)}";
        assert!(err(&npy(big, 0)).contains("more than"));
    }
}
