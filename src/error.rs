//! The library's error type: every failure a user can cause (a missing or corrupt file, frames of
//! different size, an image too small or too large, non-finite input) is one of these variants,
//! never a panic.

use std::path::PathBuf;

/// Errors returned by the epiflow library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said (in the message itself, not as a `source`, so that
        /// the CLI's `{:#}` chain does not print it twice).
        error: std::io::Error,
    },
    /// A file exists but its content is not what its format requires.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Inputs that are individually fine but do not fit together or are outside the supported range.
    #[error("{0}")]
    Invalid(String),
    /// The optimiser failed (it reports non-finite values or an internal error).
    #[error("solver: {0}")]
    Solver(String),
}

impl Error {
    /// A format error for `path`.
    pub fn format(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Format { path: path.into(), reason: reason.into() }
    }
    /// An I/O error for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), error: source }
    }
}

/// Result with the library's error.
pub type Result<T> = std::result::Result<T, Error>;
