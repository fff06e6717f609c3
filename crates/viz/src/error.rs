//! The one error type of the crate.

use std::path::PathBuf;

/// Everything that can go wrong while reading a run directory or writing a picture.
///
/// Every variant names the file it is about; CSV errors also name the 1-based line.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: missing (is {} {}?)", path.display(), dir.display(), written_by(path))]
    Missing { path: PathBuf, dir: PathBuf },
    #[error("{}:{line}: {message}", path.display())]
    Csv {
        path: PathBuf,
        /// 1-based line number (the header is line 1).
        line: usize,
        message: String,
    },
    #[error("{}: {message}", path.display())]
    Scenario { path: PathBuf, message: String },
    /// A `trajectory.parquet` / `metrics.parquet` that cannot be read or lacks a column.
    #[error("{}: {message}", path.display())]
    Parquet { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Json { path: PathBuf, message: String },
    #[error("{}: no data ({what})", path.display())]
    Empty { path: PathBuf, what: String },
    #[error("drawing {}: {message}", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("encoding {}: {message}", path.display())]
    Encode { path: PathBuf, message: String },
    #[error("the embedded font could not be loaded")]
    Font,
}

/// What writes the directory that should hold `path`, for [`VizError::Missing`].
fn written_by(path: &std::path::Path) -> &'static str {
    match path.file_name().and_then(|n| n.to_str()) {
        Some("sweep.csv") => "a sweep directory written by `swarmseg sweep`",
        Some("fig-5-18-series.csv" | "fig-5-18-series-thesis-scale.csv") => {
            "a batch directory written by `swarmseg batch fig-5-18`"
        }
        _ => "a run directory written by `swarmseg sim` / `swarmseg run`",
    }
}

impl From<swarmseg_world::columnar::ReadError> for VizError {
    fn from(e: swarmseg_world::columnar::ReadError) -> Self {
        VizError::Parquet {
            path: e.path,
            message: e.message,
        }
    }
}

impl VizError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> VizError {
        let path = path.into();
        move |source| VizError::Io { path, source }
    }

    pub(crate) fn csv(path: &std::path::Path, line: usize, message: impl Into<String>) -> VizError {
        VizError::Csv {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }
}

/// Turn a plotters drawing error into a [`VizError::Draw`] naming the output file.
pub(crate) fn draw_err<E: std::error::Error + Send + Sync>(
    path: &std::path::Path,
) -> impl FnOnce(plotters::drawing::DrawingAreaErrorKind<E>) -> VizError + '_ {
    move |e| VizError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}
