//! Backend nlopt-slsqp (being implemented).

use nalgebra::DVector;
use truss_opt::{NlpProblem, NlpSolver, OptError, RawSolution, Result, SolverSettings};

/// Backend nlopt-slsqp.
#[derive(Debug, Clone)]
pub struct NloptSlsqp {
    settings: SolverSettings,
}

impl NloptSlsqp {
    /// With the given settings.
    pub fn new(settings: SolverSettings) -> Self {
        Self { settings }
    }
}

impl NlpSolver for NloptSlsqp {
    fn name(&self) -> &str {
        "nlopt-slsqp"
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
            backend: "nlopt-slsqp".into(),
            reason: "not implemented yet".into(),
        })
    }
}
