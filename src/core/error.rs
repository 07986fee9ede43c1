//! Error types. Every error that user input or I/O can cause is a value of
//! [`Error`], naming the file (where there is one) and what is wrong.

use std::path::PathBuf;

/// Everything that can go wrong in lumenmesh, as a value.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its content is wrong.
    #[error("{}: {message}", path.display())]
    BadFile { path: PathBuf, message: String },
    /// A configuration value is out of its range.
    #[error("config: {0}")]
    Config(String),
    /// The study cannot be meshed (e.g. it holds no lumen).
    #[error("{0}")]
    Study(String),
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    pub fn bad_file(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::BadFile {
            path: path.into(),
            message: message.into(),
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
