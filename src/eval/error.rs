//! The error of every evaluation step.

use std::path::{Path, PathBuf};

use crate::train::trainer;

/// Anything that can go wrong in the pipeline; each names what it was doing.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("{context}")]
    Data {
        context: String,
        source: crate::data::store::DataError,
    },
    #[error("simulating the {what} set")]
    Sim {
        what: String,
        source: crate::robot::experiment::SimError,
    },
    #[error("{context}")]
    Dataset {
        context: String,
        source: crate::data::dataset::DatasetError,
    },
    #[error("training {row}")]
    Train {
        row: String,
        // Boxed: a training error is large and rare, and every pipeline
        // result carries the size of the largest variant.
        source: Box<trainer::TrainError>,
    },
    #[error("evaluating")]
    Checkpoint(#[from] crate::train::checkpoint::CheckpointError),
    #[error("figure")]
    Plot(#[from] crate::plot::FigureError),
    #[error("report")]
    Report(#[from] crate::eval::report::ReportError),
    #[error(transparent)]
    File(#[from] crate::fsio::FileError),
    #[error("{dir}: cannot create or list folder")]
    Dir {
        dir: PathBuf,
        source: std::io::Error,
    },
    #[error("{what}: cannot serialise")]
    Json {
        what: &'static str,
        source: serde_json::Error,
    },
    #[error("protocol: {field} {problem}")]
    Protocol { field: String, problem: String },
    #[error("reference row {name}")]
    Reference {
        name: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

pub(crate) fn mkdir(dir: &Path) -> Result<(), PipelineError> {
    std::fs::create_dir_all(dir).map_err(|source| PipelineError::Dir {
        dir: dir.to_path_buf(),
        source,
    })
}
