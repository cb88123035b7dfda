//! Settings and errors of the manipulability study.

use serde::{Deserialize, Serialize};
use solvers::truss_opt::OptError;
use solvers::UnknownSolver;
use thiserror::Error;
use truss_model::ModelError;

use crate::control::controller::ControllerConfig;

/// Settings of [`run_manipulability`](super::run_manipulability); defaults are docs/conventions.md §2–3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ManipulabilityConfig {
    /// Controller settings (all rollers on). Default [`ControllerConfig::default`].
    pub controller: ControllerConfig,
    /// Side of the square (m). Default 0.45.
    pub side: f64,
    /// Corner tolerance (m). Default 0.005.
    pub corner_tolerance: f64,
    /// Give up after this many periods. Default 600.
    pub max_steps: usize,
    /// Give up after this many consecutive halted periods. Default 20.
    pub max_consecutive_halts: usize,
}

impl Default for ManipulabilityConfig {
    fn default() -> Self {
        Self {
            controller: ControllerConfig::default(),
            side: 0.45,
            corner_tolerance: 0.005,
            max_steps: 600,
            max_consecutive_halts: 20,
        }
    }
}

/// Why the analysis could not be carried out (a halted or incomplete path is not an error:
/// it is reported in [`ManipulabilityResult`](super::ManipulabilityResult)).
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ManipulabilityError {
    /// A setting is out of range.
    #[error("invalid setting {name} = {value}: {reason}")]
    InvalidParameter {
        /// Setting name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// A kinematic quantity or the realisation of the predicted lengths failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The controller could not be built.
    #[error(transparent)]
    Opt(#[from] OptError),
    /// Unknown backend.
    #[error(transparent)]
    Solver(#[from] UnknownSolver),
    /// The full robot's manipulability is zero (or not finite) all along the path.
    #[error("the full robot's largest manipulability along the path is {m_max}: nothing to normalise by")]
    Degenerate {
        /// Largest full-robot manipulability found.
        m_max: f64,
    },
}
