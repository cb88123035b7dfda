//! Closed-loop control of isoperimetric truss robots (docs/conventions.md §3–5): the `truss` command line,
//! and (as they land) the controller, simulated plant, estimators and analyses it drives.
//!
//! The binary is a thin shell over [`cli`]: [`cli::parse`] reads the arguments,
//! [`cli::run`] executes a subcommand, and every failure is a [`CliError`] whose message is
//! one line.

pub mod analysis;
pub mod bench;
pub mod cli;
pub mod controller;
pub mod detector;
mod error;
pub mod estimator;
pub mod figures;
pub mod path;
pub mod plant;
pub mod table_one;
pub mod tracking;

pub use detector::{
    DetectorConfig, DetectorError, FailureDetection, FailureDetector, SpeedFactorEstimate,
    WindowTest,
};
pub use error::CliError;
pub use estimator::{
    Estimator, EstimatorError, ForwardKinematicsConfig, ForwardKinematicsEstimator, Integrator,
    OpenLoopEstimator,
};
pub use plant::{
    EdgeBowing, Plant, PlantError, SimulatedPlant, SimulatedPlantConfig, SpeedFactor, TimedFailure,
};
