//! The error of the analyses.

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
