//! The one error for a file or folder that could not be read or written: the path and the
//! operating system's reason. Every library area's error wraps it (`File` variants).

use std::path::PathBuf;

/// What was being done to the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    Read,
    Write,
}

impl std::fmt::Display for Access {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Access::Read => "read",
            Access::Write => "write",
        })
    }
}

#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot {access}: {source}")]
pub struct FileError {
    pub path: PathBuf,
    pub access: Access,
    pub source: std::io::Error,
}

impl FileError {
    /// For `map_err`: reading `path` failed.
    pub fn read(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> FileError {
        let path = path.into();
        move |source| FileError {
            path,
            access: Access::Read,
            source,
        }
    }

    /// For `map_err`: writing `path` (or making it) failed.
    pub fn write(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> FileError {
        let path = path.into();
        move |source| FileError {
            path,
            access: Access::Write,
            source,
        }
    }

    /// Writing `path` failed for a reason that is not the operating system's (an encoder's).
    pub fn write_other(path: impl Into<PathBuf>, reason: impl std::fmt::Display) -> FileError {
        FileError::write(path)(std::io::Error::other(reason.to_string()))
    }
}
