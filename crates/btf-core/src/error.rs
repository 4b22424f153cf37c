//! The one error type of btf-core.

use std::path::PathBuf;

/// Everything that can go wrong in btf-core. Each variant names the problem, so that a message
/// shown to a user says what to fix.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A direction had a NaN or infinite component.
    #[error("direction {what} is not finite: {value:?}")]
    NonFiniteDirection {
        /// Which direction ("view", "light", ...).
        what: &'static str,
        /// The offending value.
        value: [f32; 3],
    },
    /// A direction had (near) zero length and cannot be normalised.
    #[error("direction {what} has zero length")]
    ZeroDirection {
        /// Which direction.
        what: &'static str,
    },
    /// A direction points below the surface (z < 0 in the local frame).
    #[error("direction {what} is below the horizon (z = {z}); BTFs are defined on the upper hemisphere only")]
    BelowHorizon {
        /// Which direction.
        what: &'static str,
        /// Its z component after normalisation.
        z: f32,
    },
    /// Spherical angles out of range or not finite.
    #[error("spherical angles (theta = {theta}, phi = {phi}) are invalid: {why}")]
    InvalidAngles {
        /// Polar angle in radians.
        theta: f32,
        /// Azimuth in radians.
        phi: f32,
        /// What is wrong.
        why: &'static str,
    },
    /// A size (width, height, count) is zero, too large, or overflows.
    #[error("invalid size: {0}")]
    InvalidSize(String),
    /// A file is not in the expected format (wrong signature, inconsistent header, ...).
    #[error("{path}: {why}")]
    Format {
        /// The file (or a description of the source).
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// A file ended before its header said it would.
    #[error("{path}: truncated: {why}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// What was being read.
        why: String,
    },
    /// A file's version is not one this build understands.
    #[error("{path}: unsupported version {found} (this build reads {supported})")]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// Version in the file.
        found: String,
        /// Versions understood.
        supported: String,
    },
    /// A value that must be finite was NaN or infinite.
    #[error("{what}: non-finite value {value}")]
    NonFinite {
        /// Where it was found.
        what: String,
        /// The value.
        value: f32,
    },
    /// An argument is out of its documented range.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// Unknown name (material, direction set, ...).
    #[error("unknown {kind} '{name}' (known: {known})")]
    UnknownName {
        /// What kind of name.
        kind: &'static str,
        /// The name given.
        name: String,
        /// The names that exist.
        known: String,
    },
    /// Two images or datasets that must match in shape do not.
    #[error("shape mismatch: {0}")]
    ShapeMismatch(String),
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An error from the EXR encoder or decoder.
    #[error("{path}: EXR: {why}")]
    Exr {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        why: String,
    },
    /// Training diverged (NaN or exploding loss).
    #[error(
        "training diverged at step {step} (loss {loss}); {}",
        match checkpoint { Some(p) => format!("the last good checkpoint is {}", p.display()), None => "no checkpoint was written".to_string() }
    )]
    Diverged {
        /// The step that failed.
        step: u64,
        /// Its loss.
        loss: f64,
        /// The last good checkpoint, if any.
        checkpoint: Option<PathBuf>,
    },
    /// An error from the PNG encoder or decoder.
    #[error("{path}: image: {why}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The codec's message.
        why: String,
    },
}

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }

    /// An [`Error::Format`] for `path`.
    pub fn format(path: impl Into<PathBuf>, why: impl Into<String>) -> Self {
        Error::Format { path: path.into(), why: why.into() }
    }
}
