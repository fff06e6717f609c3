//! The one error type of the engine crate.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("cannot read scenario {path}: {source}")]
    ReadScenario {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A syntax or type error; `message` carries toml's line and column.
    #[error("scenario {path} is malformed: {message}")]
    ParseScenario { path: PathBuf, message: String },
    /// A value that breaks a constraint: names the field, the value and the constraint.
    #[error("scenario{}: {field} = {value} {constraint}", .path.as_ref().map(|p| format!(" {}", p.display())).unwrap_or_default())]
    Invalid {
        path: Option<PathBuf>,
        field: String,
        value: String,
        constraint: String,
    },
    #[error("run directory {0} already holds a run (pass --force to overwrite it)")]
    RunExists(PathBuf),
    /// (`error`, not `source`: a source would print the OS error twice in an error chain)
    #[error("cannot write {path}: {error}")]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
}

impl WorldError {
    pub fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        constraint: impl Into<String>,
    ) -> Self {
        WorldError::Invalid {
            path: None,
            field: field.into(),
            value: value.to_string(),
            constraint: constraint.into(),
        }
    }

    /// Attach the scenario file to a validation error.
    pub fn in_file(self, file: &std::path::Path) -> Self {
        match self {
            WorldError::Invalid {
                field,
                value,
                constraint,
                ..
            } => WorldError::Invalid {
                path: Some(file.to_path_buf()),
                field,
                value,
                constraint,
            },
            other => other,
        }
    }
}

impl From<swarmseg_control::Invalid> for WorldError {
    fn from(e: swarmseg_control::Invalid) -> Self {
        WorldError::Invalid {
            path: None,
            field: e.field,
            value: e.value,
            constraint: e.constraint,
        }
    }
}
