//! Analyses of docs/conventions.md §4: the workspace of the target vertex by radial sweeps and by a
//! reachability program, per roller failure, and the DTCBF against a fixed threshold.
//!
//! - [`sweep`]: the paper's radial sweep along one direction (greedy control steps on the
//!   exact kinematics);
//! - [`reach`]: beyond the paper, the farthest target displacement along a direction over
//!   every configuration the (failed) robot can hold, a nonlinear program;
//! - [`workspace`]: regions over all directions, failure sets, impact ranking, comparisons;
//! - [`polygon`]: the shoelace area.
//!
//! Directions run in parallel (rayon) and are independent and deterministic, so every
//! result is identical whatever the number of threads.

pub mod manipulability;
#[cfg(feature = "figures")]
pub mod plots;
pub mod polygon;
pub mod reach;
mod reach_certify;
mod reach_program;
mod reach_search;
pub mod sweep;
pub mod table_one;
pub mod workspace;

pub use polygon::{area, signed_area};
pub use reach::{
    default_reach_solver, reach_direction, Certified, DirectionReach, ReachConfig, ReachRun,
    ReachSource, ReachStart,
};
pub use sweep::{
    default_fallbacks, displacement_bound, fallbacks_for, sweep_direction, BarrierMode,
    DirectionSweep, StopReason, SweepConfig, VerticalMotion,
};
pub use workspace::{
    analyse, compare_barriers, impact_ranking, job_count, BarrierChoice, BarrierComparison,
    FailureScope, Method, MethodResult, ReachRegion, RegionLike, SoonerDirection, SweepRegion,
    WorkspaceAnalysis, WorkspaceConfig,
};

use thiserror::Error;

/// Why an analysis could not be carried out (a per-direction outcome such as an infeasible
/// step is data, never an error).
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum AnalysisError {
    /// A setting is out of range.
    #[error("workspace setting {field}: {reason}")]
    Config {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The truss model rejected a quantity.
    #[error(transparent)]
    Model(#[from] truss_model::ModelError),
    /// The step problem or a program could not be built.
    #[error(transparent)]
    Opt(solvers::truss_opt::OptError),
    /// Unknown backend.
    #[error(transparent)]
    Solver(#[from] solvers::UnknownSolver),
}

impl AnalysisError {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        Self::Config {
            field,
            reason: reason.into(),
        }
    }
}

impl From<solvers::truss_opt::OptError> for AnalysisError {
    fn from(e: solvers::truss_opt::OptError) -> Self {
        match e {
            solvers::truss_opt::OptError::Model(m) => AnalysisError::Model(m),
            other => AnalysisError::Opt(other),
        }
    }
}
