//! The OSQP workspace kept between calls: loaded or updated in place, the two-stage solve
//! (eps, then eps_refine) and the mapping of OSQP's statuses.

use std::panic::{catch_unwind, AssertUnwindSafe};

use nalgebra::DVector;
use truss_opt::{OptError, Result};

use super::data::{HessianPattern, QpData, Shape};
use super::pattern::Pattern;
use crate::catalogue::OSQP_LINEARISED;
use crate::osqp_linearised::{OsqpLinearisedOptions, SPARSE_MIN_VARS};

/// What one QP gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum QpOutcome {
    /// Solved; x and y are in the [`QpData`]. `accurate` when OSQP said Solved and the
    /// independent check passed.
    Solved { accurate: bool },
    /// The constraints are inconsistent (OSQP PrimalInfeasible, exact or inaccurate).
    Infeasible,
    /// ADMM hit its cap (MaxIterationsReached, TimeLimitReached); x is in the [`QpData`].
    Unconverged,
    /// DualInfeasible (unbounded), NonConvex, NaN or a failure inside the wrapper.
    Failure,
}

/// The OSQP workspace and the patterns it was built with.
struct Cache {
    shape: Shape,
    h_pattern: Pattern,
    a_pattern: Pattern,
    solver: osqp::Problem,
    /// Last dual, the next call's dual warm start.
    y: Vec<f64>,
}

/// The reusable OSQP workspace. The osqp wrapper panics when the C library returns an error
/// code; every call into it is guarded, a caught panic drops the workspace and reads as a
/// [`QpOutcome::Failure`].
#[derive(Default)]
pub(crate) struct QpWorkspace {
    cache: Option<Cache>,
    h_values: Vec<f64>,
    a_values: Vec<f64>,
    /// Workspaces set up so far (every other QP was an in-place update).
    pub setups: usize,
    /// ADMM iterations since the counter was last reset.
    pub admm_iterations: usize,
}

impl std::fmt::Debug for QpWorkspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpWorkspace")
            .field("shape", &self.cache.as_ref().map(|c| c.shape))
            .field("setups", &self.setups)
            .finish_non_exhaustive()
    }
}

fn guarded(f: impl FnOnce()) -> bool {
    catch_unwind(AssertUnwindSafe(f)).is_ok()
}

impl QpWorkspace {
    /// Load the whole QP: update the cached workspace in place when its shape matches and its
    /// pattern covers the data, set a new one up otherwise (pattern = union with the old one,
    /// so it only grows). H's stored entries as `h_pattern` says. Primal warm start `start`;
    /// dual warm start the previous call's y. `Ok(false)` on a wrapper failure.
    pub fn load(
        &mut self,
        data: &QpData,
        h_pattern: HessianPattern,
        start: &DVector<f64>,
        options: &OsqpLinearisedOptions,
    ) -> Result<bool> {
        let s = data.shape;
        let (hm, am) = data.patterns(h_pattern);
        if let Some(c) = self
            .cache
            .as_mut()
            .filter(|c| c.shape == s && c.h_pattern.covers(&hm) && c.a_pattern.covers(&am))
        {
            data.gather(
                &c.h_pattern,
                &c.a_pattern,
                &mut self.h_values,
                &mut self.a_values,
            );
            let (hp, ap, solver, y) = (&c.h_pattern, &c.a_pattern, &mut c.solver, &c.y);
            let (hv, av) = (&self.h_values, &self.a_values);
            let ok = guarded(|| {
                solver.update_P_A(hp.csc(hv), ap.csc(av));
                solver.update_lin_cost(data.c.as_slice());
                solver.update_bounds(&data.lower, &data.upper);
                solver.warm_start(start.as_slice(), y);
            });
            if !ok {
                self.cache = None;
            }
            return Ok(ok);
        }
        let (h_pattern, a_pattern): (Pattern, Pattern) = match self.cache.take() {
            Some(c) if c.shape == s => (c.h_pattern.union(&hm), c.a_pattern.union(&am)),
            _ => (hm, am),
        };
        data.gather(
            &h_pattern,
            &a_pattern,
            &mut self.h_values,
            &mut self.a_values,
        );
        let settings = osqp_settings(options, data.shape.n >= SPARSE_MIN_VARS);
        let (hv, av) = (&self.h_values, &self.a_values);
        let mut built = None;
        let ok = guarded(|| {
            built = Some(
                osqp::Problem::new(
                    h_pattern.csc(hv),
                    data.c.as_slice(),
                    a_pattern.csc(av),
                    &data.lower,
                    &data.upper,
                    &settings,
                )
                .map(|mut solver| {
                    solver.warm_start_x(start.as_slice());
                    solver
                }),
            );
        });
        match built {
            Some(Ok(solver)) if ok => {
                self.setups += 1;
                self.cache = Some(Cache {
                    shape: s,
                    h_pattern,
                    a_pattern,
                    solver,
                    y: vec![0.0; s.rows()],
                });
                Ok(true)
            }
            Some(Err(osqp::SetupError::NonConvex)) => Err(OptError::Unsupported {
                backend: OSQP_LINEARISED.into(),
                reason: "P is not positive semidefinite".into(),
            }),
            Some(Err(e)) => Err(OptError::Backend {
                backend: OSQP_LINEARISED.into(),
                message: e.to_string(),
            }),
            _ => Ok(false),
        }
    }

    /// Whether the cached workspace has `data`'s shape and its patterns cover `data` staged
    /// as `h_pattern` says (then [`QpWorkspace::update`] loses no entry).
    pub fn covers(&self, data: &QpData, h_pattern: HessianPattern) -> bool {
        let Some(c) = self.cache.as_ref() else {
            return false;
        };
        if c.shape != data.shape {
            return false;
        }
        let (hm, am) = data.patterns(h_pattern);
        c.h_pattern.covers(&hm) && c.a_pattern.covers(&am)
    }

    /// Stored entries of the cached workspace's H (upper triangle) and A, for tests and
    /// measurements.
    #[cfg(test)]
    pub fn stored_entries(&self) -> Option<(usize, usize)> {
        self.cache
            .as_ref()
            .map(|c| (c.h_pattern.entries(), c.a_pattern.entries()))
    }

    /// In-place update after [`QpWorkspace::load`] of everything that changes between the
    /// iterations: H, c, the nonlinear rows and their bounds. False on a wrapper failure.
    pub fn update(&mut self, data: &QpData) -> bool {
        let Some(c) = self.cache.as_mut() else {
            return false;
        };
        data.gather(
            &c.h_pattern,
            &c.a_pattern,
            &mut self.h_values,
            &mut self.a_values,
        );
        let (hp, ap, solver) = (&c.h_pattern, &c.a_pattern, &mut c.solver);
        let (hv, av) = (&self.h_values, &self.a_values);
        let ok = guarded(|| {
            solver.update_P_A(hp.csc(hv), ap.csc(av));
            solver.update_bounds(&data.lower, &data.upper);
            solver.update_lin_cost(data.c.as_slice());
        });
        if !ok {
            self.cache = None;
        }
        ok
    }

    /// Solve: first at `options.eps` with polishing, which is exact when ADMM has identified
    /// the active set; if the result is inaccurate or fails [`QpData::error`] ≤ `qp_tol`, once
    /// more from there at `eps_refine` (not after an ADMM cap: a tighter tolerance would not
    /// help). x and y land in `data`.
    pub fn solve(&mut self, data: &mut QpData, options: &OsqpLinearisedOptions) -> QpOutcome {
        match self.run(data) {
            QpOutcome::Solved { .. } if data.error() <= options.qp_tol => {
                return QpOutcome::Solved { accurate: true }
            }
            o @ (QpOutcome::Infeasible | QpOutcome::Failure | QpOutcome::Unconverged) => return o,
            _ => {}
        }
        if !self.set_eps(options.eps_refine) {
            return QpOutcome::Failure;
        }
        let outcome = match self.run(data) {
            QpOutcome::Solved { accurate } => QpOutcome::Solved {
                accurate: accurate && data.error() <= options.qp_tol,
            },
            o => o,
        };
        if !self.set_eps(options.eps) {
            return QpOutcome::Failure;
        }
        outcome
    }

    fn set_eps(&mut self, eps: f64) -> bool {
        let Some(c) = self.cache.as_mut() else {
            return false;
        };
        let solver = &mut c.solver;
        let ok = guarded(|| {
            solver.update_eps_abs(eps);
            solver.update_eps_rel(eps);
        });
        if !ok {
            self.cache = None;
        }
        ok
    }

    /// One OSQP run at the tolerances in force.
    fn run(&mut self, data: &mut QpData) -> QpOutcome {
        let Some(c) = self.cache.as_mut() else {
            return QpOutcome::Failure;
        };
        let (x, y) = (&mut data.x, &mut data.y);
        let solver = &mut c.solver;
        let mut result = (QpOutcome::Failure, 0);
        let ok = guarded(|| {
            let status = solver.solve();
            let iterations = status.iter() as usize;
            let mut copy = |sol: &osqp::Solution| {
                x.copy_from_slice(sol.x());
                y.copy_from_slice(sol.y());
            };
            let outcome = match &status {
                osqp::Status::Solved(sol) => {
                    copy(sol);
                    QpOutcome::Solved { accurate: true }
                }
                osqp::Status::SolvedInaccurate(sol) => {
                    copy(sol);
                    QpOutcome::Solved { accurate: false }
                }
                osqp::Status::MaxIterationsReached(sol) | osqp::Status::TimeLimitReached(sol) => {
                    copy(sol);
                    QpOutcome::Unconverged
                }
                osqp::Status::PrimalInfeasible(_) | osqp::Status::PrimalInfeasibleInaccurate(_) => {
                    QpOutcome::Infeasible
                }
                _ => QpOutcome::Failure,
            };
            result = (outcome, iterations);
        });
        let (mut outcome, iterations) = result;
        self.admm_iterations += iterations;
        let finite = x.iter().chain(y.iter()).all(|v| v.is_finite());
        if !ok || (!finite && matches!(outcome, QpOutcome::Solved { .. } | QpOutcome::Unconverged))
        {
            outcome = QpOutcome::Failure;
        }
        match (outcome, self.cache.as_mut()) {
            (QpOutcome::Failure, _) => self.cache = None,
            (_, Some(c)) => c.y.copy_from_slice(y),
            (_, None) => {}
        }
        outcome
    }
}

/// OSQP's polishing regularisation δ and refinement steps from [`SPARSE_MIN_VARS`] variables
/// on, whichever the staging (so that the staging does not change the answer); below,
/// OSQP's default δ = 1e-6 and 10 steps (the presets' results bit for bit). Polishing solves
/// the active set's KKT system regularised by ±δI and refines against the unregularised one;
/// each step reduces the error by about δ/λ for the KKT's eigenvalues λ. A large truss
/// step's data are small (the length-rate objective at 0.02 m/s: objectives of 1e-6 to 1e-9)
/// and ill-conditioned, so at δ = 1e-6 with 10 steps the refinement does not converge and
/// polishing keeps ADMM's eps-accurate point: on octahedron-chain-64 ẋ was 5·10⁻⁵ (relative)
/// from the exact optimum although the independent check passed, and on strip-1001 the check
/// failed and the re-solve at eps 1e-9 ran 4 475 ADMM iterations to an `AlmostSolved` point
/// whose objective was 2.7 times the optimum. With δ = 1e-10 and 50 steps the first polish
/// is exact on every large step measured (strip-101, strip-301, strip-1001,
/// octahedron-chain-16/32/64: ẋ within 1e-10 of the KKT oracle or objectives within 1e-9 of
/// sqp-clarabel's, 50 ADMM iterations); δ = 1e-12 is too small (the factor loses accuracy),
/// and δ = 1e-8 left strip-1001 0.7 % above its optimum (docs/solvers/osqp-linearised.md,
/// item 8).
const POLISH_DELTA_LARGE: f64 = 1e-10;
/// See [`POLISH_DELTA_LARGE`].
const POLISH_REFINE_LARGE: u32 = 50;

fn osqp_settings(o: &OsqpLinearisedOptions, large: bool) -> osqp::Settings {
    let settings = osqp::Settings::default()
        .verbose(false)
        .eps_abs(o.eps)
        .eps_rel(o.eps)
        .eps_prim_inf(o.eps_inf)
        .eps_dual_inf(o.eps_inf)
        .max_iter(o.admm_max_iter)
        .polish(true)
        .polish_refine_iter(10)
        .warm_start(true)
        // A fixed interval: the default (a fraction of the measured setup time) makes the
        // iterates depend on the machine's timing.
        .adaptive_rho_interval(Some(25));
    if large {
        settings
            .delta(POLISH_DELTA_LARGE)
            .polish_refine_iter(POLISH_REFINE_LARGE)
    } else {
        settings
    }
}
