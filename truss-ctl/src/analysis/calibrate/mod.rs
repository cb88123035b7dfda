//! Calibration of the simulated plant against a measured Table I (docs/closed-loop.md,
//! "Calibrated plant").
//!
//! - [`paper`]: the paper's Table I as data ([`TargetTable`]);
//! - [`profile`]: the plant file ([`PlantProfile`]) and the bounded parameters ([`Param`]);
//! - [`fit`]: the fit (BOBYQA over the parameters scaled to [0, 1], minimising the mean
//!   squared relative error of the RMSE means of the fitted cells, every seed of every cell
//!   in parallel, deterministic) and the held-out report;
//! - [`sensitivity`](mod@sensitivity): the finite-difference sensitivity of the cells to the parameters
//!   ([`Sensitivity`]), whose singular values say which parameters a set of cells
//!   identifies.

pub mod fit;
pub mod paper;
pub mod profile;
pub mod sensitivity;

use thiserror::Error;

pub use fit::{
    calibrate, evaluate_cells, predict_table, CalibrationConfig, CalibrationReport, CellReport,
    FitCells, FittedParam, Relation,
};
pub use paper::{PaperCell, TargetTable, PAPER_TABLE1_TOML};
pub use profile::{Param, PlantProfile, CALIBRATION_LOAD_N};
pub use sensitivity::{sensitivity, Sensitivity};

/// Why a calibration (or reading a plant or target file) failed.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CalibrationError {
    /// A setting or a file's value is out of range.
    #[error("calibration {field}: {reason}")]
    Config {
        /// What is wrong where.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A file is not valid TOML for its type.
    #[error("{what}: {reason}")]
    Parse {
        /// Which file type.
        what: &'static str,
        /// The parser's message.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The path.
        path: String,
        /// The system's message.
        reason: String,
    },
    /// The optimiser refused to start.
    #[error("optimiser: {0}")]
    Optimiser(String),
    /// A simulated run failed (not an outcome such as an incomplete square).
    #[error(transparent)]
    Control(#[from] crate::Error),
}

impl CalibrationError {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        Self::Config {
            field,
            reason: reason.into(),
        }
    }
}
