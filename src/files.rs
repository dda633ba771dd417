//! The one error for a file or folder: it could not be read or written (the path and the
//! operating system's reason), or what it holds is wrong (the path, where in it, and
//! why). Every library area's error wraps it (`File` variants).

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
pub enum FileError {
    /// Reading or writing it failed. The operating system's reason is part of the
    /// message, not a source of its own, so that a chain of errors names it once.
    #[error("{path}: cannot {access}: {reason}")]
    Io {
        path: PathBuf,
        access: Access,
        reason: std::io::Error,
    },
    /// What it holds is wrong.
    #[error("{0}")]
    Content(Box<BadContent>),
}

/// What is wrong with what a file holds: on `line`, or in camera `camera`'s part, where
/// that is known.
#[derive(Debug)]
pub struct BadContent {
    pub path: PathBuf,
    pub line: Option<u64>,
    pub camera: Option<String>,
    pub message: String,
}

impl std::fmt::Display for BadContent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some(line) = self.line {
            write!(f, " line {line}")?;
        }
        if let Some(camera) = &self.camera {
            write!(f, " (camera \"{camera}\")")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl FileError {
    /// For `map_err`: reading `path` failed.
    pub fn read(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> FileError {
        FileError::io(path.into(), Access::Read)
    }

    /// For `map_err`: writing `path` (or making it) failed.
    pub fn write(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> FileError {
        FileError::io(path.into(), Access::Write)
    }

    fn io(path: PathBuf, access: Access) -> impl FnOnce(std::io::Error) -> FileError {
        move |reason| FileError::Io {
            path,
            access,
            reason,
        }
    }

    /// Writing `path` failed for a reason that is not the operating system's (an encoder's).
    pub fn write_other(path: impl Into<PathBuf>, reason: impl std::fmt::Display) -> FileError {
        FileError::write(path)(std::io::Error::other(reason.to_string()))
    }

    /// What `path` holds is wrong.
    pub fn content(path: impl Into<PathBuf>, message: String) -> FileError {
        FileError::content_at(path.into(), None, None, message)
    }

    /// What `path` holds on `line` is wrong.
    pub fn at_line(path: impl Into<PathBuf>, line: u64, message: String) -> FileError {
        FileError::content_at(path.into(), Some(line), None, message)
    }

    /// What `path` holds for camera `camera` is wrong.
    pub fn camera(path: impl Into<PathBuf>, camera: String, message: String) -> FileError {
        FileError::content_at(path.into(), None, Some(camera), message)
    }

    fn content_at(
        path: PathBuf,
        line: Option<u64>,
        camera: Option<String>,
        message: String,
    ) -> FileError {
        FileError::Content(Box::new(BadContent {
            path,
            line,
            camera,
            message,
        }))
    }

    /// The file's path.
    pub fn path(&self) -> &std::path::Path {
        match self {
            FileError::Io { path, .. } => path,
            FileError::Content(bad) => &bad.path,
        }
    }
}
