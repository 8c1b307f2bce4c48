//! One error type for every bad input: it names the file, and where it can the line and
//! the column or key, and says what was expected.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a file something went wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// The file as a whole.
    File,
    /// A line (1-based), optionally a column or key on it.
    Line { line: u64, column: Option<String> },
    /// A config key (dotted path).
    Key(String),
}

/// A bad input or a failed read/write, in one line.
#[derive(Debug, thiserror::Error)]
pub struct Error {
    pub path: PathBuf,
    pub location: Location,
    pub message: String,
    #[source]
    pub source: Option<Box<dyn std::error::Error + Send + Sync>>,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        match &self.location {
            Location::File => {}
            Location::Line { line, column: None } => write!(f, ":{line}")?,
            Location::Line { line, column: Some(column) } => write!(f, ":{line}: column `{column}`")?,
            Location::Key(key) => write!(f, ": key `{key}`")?,
        }
        write!(f, ": {}", self.message)
    }
}

impl Error {
    /// Something about the file as a whole.
    pub fn file(path: &Path, message: impl Into<String>) -> Error {
        Error { path: path.to_path_buf(), location: Location::File, message: message.into(), source: None }
    }

    /// Something on one line, optionally in one column.
    pub fn line(path: &Path, line: u64, column: Option<&str>, message: impl Into<String>) -> Error {
        Error {
            path: path.to_path_buf(),
            location: Location::Line { line, column: column.map(str::to_owned) },
            message: message.into(),
            source: None,
        }
    }

    /// A config key.
    pub fn key(path: &Path, key: impl Into<String>, message: impl Into<String>) -> Error {
        Error { path: path.to_path_buf(), location: Location::Key(key.into()), message: message.into(), source: None }
    }

    /// An I/O failure.
    pub fn io(path: &Path, source: std::io::Error) -> Error {
        Error {
            path: path.to_path_buf(),
            location: Location::File,
            message: source.to_string(),
            source: Some(Box::new(source)),
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
