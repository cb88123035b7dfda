//! [`Error`]: why a closed-loop run or a controller could not be set up or carried out.
//!
//! A run that completes but tracks badly, halts or loses a roller is an outcome (data in
//! [`TrackResult`](crate::control::tracking::TrackResult)), not an error.

use thiserror::Error;

use crate::control::detector::DetectorError;
use crate::control::estimator::EstimatorError;
use crate::control::plant::PlantError;

/// The library error of `truss-ctl`: every message is one line naming the problem.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// The plant rejected a command or its configuration.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The estimator failed.
    #[error("estimator: {0}")]
    Estimator(#[from] EstimatorError),
    /// The controller could not be built.
    #[error(transparent)]
    Opt(#[from] solvers::truss_opt::OptError),
    /// A kinematic quantity failed on the plant's true pose.
    #[error(transparent)]
    Model(#[from] truss_model::ModelError),
    /// Unknown backend.
    #[error(transparent)]
    Solver(#[from] solvers::UnknownSolver),
    /// The failure detector was misconfigured or fed bad data.
    #[error("detector: {0}")]
    Detector(#[from] DetectorError),
}
