//! The exact oracle for equality-only problems: the KKT system solved directly.
//!
//! min ½ zᵀPz + qᵀz s.t. A z = b has the optimality system
//! [P Aᵀ; A 0] [z; y] = [−q; b]. It is solved by SVD in the least-squares sense, so
//! redundant (dependent but consistent) rows are accepted; an inconsistent system (residual
//! above tolerance) is reported [`Status::Infeasible`].

use nalgebra::{DMatrix, DVector};

use crate::{
    Multipliers, NlpProblem, NlpSolver, OptError, RawSolution, Result, SolverSettings, Status,
};

/// Direct KKT solve; refuses problems with inequalities.
#[derive(Debug, Clone, Default)]
pub struct KktOracle {
    settings: SolverSettings,
}

impl KktOracle {
    /// With default settings.
    pub fn new() -> Self {
        Self::default()
    }
}

impl NlpSolver for KktOracle {
    fn name(&self) -> &str {
        "kkt-oracle"
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(
        &mut self,
        problem: &dyn NlpProblem,
        _start: &DVector<f64>,
    ) -> Result<RawSolution> {
        if problem.a_ineq().nrows() > 0
            || problem.num_nonlinear() > 0
            || problem.num_nonlinear_eq() > 0
            || problem.has_nonlinear_objective()
        {
            return Err(OptError::Unsupported {
                backend: self.name().into(),
                reason: "the oracle solves equality-constrained problems only".into(),
            });
        }
        let (n, m) = (problem.num_vars(), problem.a_eq().nrows());
        let mut k = DMatrix::zeros(n + m, n + m);
        k.view_mut((0, 0), (n, n)).copy_from(problem.p());
        k.view_mut((n, 0), (m, n)).copy_from(problem.a_eq());
        k.view_mut((0, n), (n, m))
            .copy_from(&problem.a_eq().transpose());
        let mut rhs = DVector::zeros(n + m);
        rhs.rows_mut(0, n).copy_from(&(-problem.q()));
        rhs.rows_mut(n, m).copy_from(problem.b_eq());
        let scale = k.amax().max(1.0);
        let tol = self.settings.feas_tol * rhs.amax().max(1.0);
        // LU first: exact and backward stable when the KKT matrix is nonsingular (independent
        // rows). Dependent rows make it singular; then the SVD least-squares path decides.
        if let Some(sol) = k.clone().lu().solve(&rhs) {
            if sol.iter().all(|v| v.is_finite()) && (&k * &sol - &rhs).amax() <= tol {
                return Ok(RawSolution {
                    z: sol.rows(0, n).into_owned(),
                    status: Status::Solved,
                    iterations: 1,
                    multipliers: Some(Multipliers {
                        eq: sol.rows(n, m).into_owned(),
                        ineq: DVector::zeros(0),
                        nonlinear: DVector::zeros(0),
                    }),
                });
            }
        }
        let svd = k.clone().svd(true, true);
        let backend_error = |e: &str| OptError::Backend {
            backend: self.name().into(),
            message: e.to_string(),
        };
        let mut sol = svd.solve(&rhs, 1e-12 * scale).map_err(backend_error)?;
        // Two steps of iterative refinement: nalgebra's SVD can leave relative residuals of
        // ~1e-5 on these indefinite KKT matrices (dimforge/nalgebra#1172), enough to misjudge
        // a consistent system as infeasible.
        for _ in 0..2 {
            let correction = svd
                .solve(&(&rhs - &k * &sol), 1e-12 * scale)
                .map_err(backend_error)?;
            sol += correction;
        }
        let residual = (&k * &sol - &rhs).amax();
        let status = if residual <= tol {
            Status::Solved
        } else {
            Status::Infeasible
        };
        Ok(RawSolution {
            z: sol.rows(0, n).into_owned(),
            status,
            iterations: 1,
            multipliers: Some(Multipliers {
                eq: sol.rows(n, m).into_owned(),
                ineq: DVector::zeros(0),
                nonlinear: DVector::zeros(0),
            }),
        })
    }
}
