//! Backend argmin (being implemented).

use nalgebra::DVector;
use truss_opt::{NlpProblem, NlpSolver, OptError, RawSolution, Result, SolverSettings};

/// Backend argmin.
#[derive(Debug, Clone)]
pub struct ArgminAugmentedLagrangian {
    settings: SolverSettings,
}

impl ArgminAugmentedLagrangian {
    /// With the given settings.
    pub fn new(settings: SolverSettings) -> Self {
        Self { settings }
    }
}

impl NlpSolver for ArgminAugmentedLagrangian {
    fn name(&self) -> &str {
        "argmin"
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
            backend: "argmin".into(),
            reason: "not implemented yet".into(),
        })
    }
}
