//! Files: our safetensors containers (samples now; models later) and format detection.
//!
//! Every reader treats its input as hostile: sizes in headers are checked against the file's
//! length before anything is allocated, and every failure is an [`Error`] naming
//! the file and the problem. Every writer is atomic ([`crate::fs::write_atomic`]).
//! The layouts are documented for Python users in `docs/FORMATS.md`.

pub mod convert;
pub mod describe;
pub mod dfmf;
pub mod npy;
pub mod samples_file;
pub mod tensors;
pub mod ubo2003;

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};

/// What a file is, judged from its first bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileKind {
    /// A safetensors file (our samples or models, or anyone's).
    Safetensors,
    /// A Bonn DFMF `.btf` file (UBO2014).
    Dfmf,
    /// A ZIP archive (UBO2003 / ATRIUM).
    Zip,
    /// Something else.
    Unknown,
}

/// Reads the first bytes of `path` and says what it is.
pub fn sniff(path: &Path) -> Result<FileKind> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut head = [0u8; 16];
    let mut n = 0;
    while n < head.len() {
        match f.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(Error::io(path, e)),
        }
    }
    let head = &head[..n];
    Ok(if head.starts_with(b"!DFMF") {
        FileKind::Dfmf
    } else if head.starts_with(b"PK\x03\x04") {
        FileKind::Zip
    } else if head.len() >= 9 && head[8] == b'{' {
        FileKind::Safetensors
    } else {
        FileKind::Unknown
    })
}
