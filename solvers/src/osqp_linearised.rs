//! Backend osqp-linearised (being implemented).

use nalgebra::DVector;
use truss_opt::{NlpProblem, NlpSolver, OptError, RawSolution, Result, SolverSettings};

/// Backend osqp-linearised.
#[derive(Debug, Clone)]
pub struct OsqpLinearised {
    settings: SolverSettings,
}

impl OsqpLinearised {
    /// With the given settings.
    pub fn new(settings: SolverSettings) -> Self {
        Self { settings }
    }
}

impl NlpSolver for OsqpLinearised {
    fn name(&self) -> &str {
        "osqp-linearised"
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(
        &mut self,
        _problem: &dyn NlpProblem,
        _start: &DVector<f64>,
    ) -> Result<RawSolution> {
        Err(OptError::Unsupported {
            backend: "osqp-linearised".into(),
            reason: "not implemented yet".into(),
        })
    }
}
