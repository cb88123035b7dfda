//! [`CliError`]: everything that can make a `truss` command fail.

use solvers::truss_opt::OptError;
use solvers::UnknownSolver;
use thiserror::Error;
use truss_model::ModelError;

/// Why a `truss` command failed. Every message is a single line; the binary prints it as
/// `error: <message>` and exits with status 2.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CliError {
    /// The truss (preset, generator or description file) was rejected, or a kinematic
    /// quantity does not exist at the requested pose.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The step problem could not be assembled or handed to the backend.
    #[error(transparent)]
    Opt(OptError),
    /// `--solver` names no compiled-in backend.
    #[error(transparent)]
    UnknownSolver(#[from] UnknownSolver),
    /// An input file or option value is malformed (the message names it).
    #[error("{message}")]
    Input {
        /// What is wrong, naming the file or option.
        message: String,
    },
    /// A closed-loop run failed (plant, estimator or controller setup).
    #[error(transparent)]
    Track(#[from] crate::Error),
    /// The command line itself is malformed (unknown option, missing value, conflicting
    /// options); the message is clap's, flattened to one line.
    #[error("{message}")]
    Usage {
        /// What clap reported.
        message: String,
    },
    /// An output file, directory or stream could not be written.
    #[error("cannot write {path}: {message}")]
    Write {
        /// File, directory or stream ("standard output").
        path: String,
        /// OS message.
        message: String,
    },
    /// The link to a robot or the emulator failed (endpoint, handshake, roller map, I/O).
    #[error(transparent)]
    Hardware(#[from] crate::hardware::HardwareError),
    /// A report could not be encoded as JSON.
    #[error("cannot encode JSON output: {0}")]
    Json(#[from] serde_json::Error),
}

impl CliError {
    /// A write failure on `path`.
    pub fn write(path: impl Into<String>, error: &std::io::Error) -> Self {
        Self::Write {
            path: path.into(),
            message: error.to_string(),
        }
    }
}

impl From<OptError> for CliError {
    fn from(e: OptError) -> Self {
        match e {
            OptError::Model(m) => CliError::Model(m),
            other => CliError::Opt(other),
        }
    }
}
