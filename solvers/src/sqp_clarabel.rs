//! Backend sqp-clarabel (being implemented).

use nalgebra::DVector;
use truss_opt::{NlpProblem, NlpSolver, OptError, RawSolution, Result, SolverSettings};

/// Backend sqp-clarabel.
#[derive(Debug, Clone)]
pub struct SqpClarabel {
    settings: SolverSettings,
}

impl SqpClarabel {
    /// With the given settings.
    pub fn new(settings: SolverSettings) -> Self {
        Self { settings }
    }
}

impl NlpSolver for SqpClarabel {
    fn name(&self) -> &str {
        "sqp-clarabel"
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
            backend: "sqp-clarabel".into(),
            reason: "not implemented yet".into(),
        })
    }
}
