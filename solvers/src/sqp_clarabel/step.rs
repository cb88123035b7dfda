//! The QP steps: phase 0 (the relaxation without the nonlinear rows, the projection onto the
//! linear rows), the SQP subproblem (regular QP, elastic fallback), and the merit line
//! search with its second-order correction.

use truss_opt::{NlpProblem, Status};

use super::active::ActiveSetQp;
use super::qp::{CachedQp, QpStatus};
use super::SqpClarabel;
use crate::common::line_search::sufficient_decrease;

/// Backtracking steps before the line search gives up.
const MAX_BACKTRACKS: usize = 40;

/// Outcome of the relaxation.
pub(super) enum Relaxation {
    /// Its solution is the answer, with this status (in `ws.cur`, duals in `ws.yqp`).
    Answer(Status),
    /// The SQP proceeds from the start (still in `ws.cur`).
    Continue,
}

/// Outcome of one subproblem.
pub(super) enum Subproblem {
    /// A step in `ws.zqp`/`ws.yqp`; `elastic` when the slacks were needed.
    Step { elastic: bool },
    /// The linear rows are infeasible.
    Infeasible,
    /// The QP is unbounded.
    Unbounded,
    /// Clarabel failed.
    Failed,
}

impl SqpClarabel {
    /// Solve the regular QP at `ws.cur`; fall back to the elastic QP when it is infeasible
    /// and there are nonlinear rows to relax.
    pub(super) fn subproblem(&mut self, problem: &dyn NlpProblem, rho_e: f64) -> Subproblem {
        let ws = &mut self.ws;
        let lay = ws.lay;
        let nonlinear_rows = lay.m_g + lay.m_h > 0;
        ws.fill_nonlinear_rows(false);
        // H is dense once BFGS has run; at H₀ (sparse problems, module docs) it has P's pattern.
        let dense_h = (nonlinear_rows || problem.has_nonlinear_objective()) && !self.curvature_free;
        // The direct active-set solve first (module `active`); Clarabel when it declines.
        if self.direct_qp && self.active.solve(ws.regular_qp()) {
            ws.zqp.copy_from_slice(self.active.x());
            ws.read_duals(self.active.z());
            if !nonlinear_rows || ws.yqp.amax() <= rho_e {
                return Subproblem::Step { elastic: false };
            }
        } else if let Some(outcome) = self.regular_by_clarabel(dense_h, nonlinear_rows, rho_e) {
            return outcome;
        }
        self.elastic_subproblem(dense_h, rho_e)
    }

    /// The regular QP by Clarabel: `Some` with the outcome, `None` when the elastic QP is
    /// to be solved.
    fn regular_by_clarabel(
        &mut self,
        dense_h: bool,
        nonlinear_rows: bool,
        rho_e: f64,
    ) -> Option<Subproblem> {
        let ws = &mut self.ws;
        let status = self.qp.solve(ws.regular_qp(), dense_h, &ws.blocks);
        match status {
            QpStatus::Solved | QpStatus::Inaccurate => {
                ws.zqp.copy_from_slice(self.qp.x());
                ws.read_duals(self.qp.z());
                // Multipliers above the elastic penalty mean a nearly inconsistent
                // linearisation: the elastic QP is the better model there.
                if !nonlinear_rows || ws.yqp.amax() <= rho_e {
                    return Some(Subproblem::Step { elastic: false });
                }
                None
            }
            QpStatus::DualInfeasible => Some(Subproblem::Unbounded),
            QpStatus::Failed if !nonlinear_rows => Some(Subproblem::Failed),
            QpStatus::PrimalInfeasible if !nonlinear_rows => Some(Subproblem::Infeasible),
            QpStatus::PrimalInfeasible | QpStatus::Failed => None,
        }
    }

    /// The ℓ1 elastic QP, solved by Clarabel.
    fn elastic_subproblem(&mut self, dense_h: bool, rho_e: f64) -> Subproblem {
        let ws = &mut self.ws;
        let lay = ws.lay;
        // ℓ1 elastic QP: each unit of slack costs ρ_e, above any multiplier of a consistent
        // linearisation, so slacks appear only where the linearisation is inconsistent.
        ws.fill_elastic(rho_e);
        let status = self
            .elastic
            .solve(ws.elastic_qp(), dense_h, &ws.elastic_blocks);
        match status {
            QpStatus::Solved | QpStatus::Inaccurate => {
                let x = self.elastic.x();
                ws.zqp.copy_from_slice(&x[..lay.n]);
                let slack: f64 = x[lay.n..].iter().map(|v| v.max(0.0)).sum();
                ws.read_duals(self.elastic.z());
                Subproblem::Step {
                    elastic: slack > self.settings.feas_tol,
                }
            }
            QpStatus::PrimalInfeasible => Subproblem::Infeasible,
            QpStatus::DualInfeasible => Subproblem::Unbounded,
            QpStatus::Failed => Subproblem::Failed,
        }
    }

    /// Phase 0a: min ½zᵀPz + qᵀz subject to the linear rows alone (only without a nonlinear
    /// objective term f, so that this is a convex relaxation of the problem). For a
    /// linear-only problem it is the problem. Otherwise its minimiser, when it satisfies the
    /// nonlinear rows as well and passes the KKT test, is a global minimiser of the whole
    /// problem (a relaxation's minimiser that is feasible), returned whatever the start:
    /// warm and cold solves then agree on every step where the barrier is not binding.
    /// Its infeasibility certificate proves the linear rows inconsistent.
    pub(super) fn relaxation(&mut self, problem: &dyn NlpProblem, linear_only: bool) -> Relaxation {
        // The fast path (the equality-constrained QP, when it leaves every inequality inactive,
        // is the relaxation's minimiser and the problem's; module `fast`) was tried in phase 0,
        // before the start was evaluated.
        let direct_on = self.direct_dense(problem);
        let mut direct = false;
        let ws = &mut self.ws;
        // A problem stored sparse is staged from its CSC matrices, into its own solver.
        let sparse = problem.is_sparse();
        let status = if sparse {
            ws.stage_relaxation_csc(problem);
            ws.solve_relaxation_csc()
        } else {
            ws.stage_relaxation(problem);
            let (status, answered) = self.solve_linear_rows(direct_on);
            direct = answered;
            status
        };
        let ws = &mut self.ws;
        match status {
            QpStatus::Solved | QpStatus::Inaccurate => {}
            QpStatus::PrimalInfeasible => return Relaxation::Answer(Status::Infeasible),
            QpStatus::DualInfeasible if linear_only => {
                return Relaxation::Answer(Status::NumericalFailure)
            }
            QpStatus::Failed if linear_only => {
                return Relaxation::Answer(self.classify_failure(problem))
            }
            QpStatus::DualInfeasible | QpStatus::Failed => return Relaxation::Continue,
        }
        if sparse {
            let (x, z) = (ws.sparse_linear.x().to_vec(), ws.sparse_linear.z().to_vec());
            ws.trial.z.copy_from_slice(&x);
            ws.read_linear_duals(&z);
        } else {
            let (x, z) = linear_answer(&self.linear_active, &self.linear, direct);
            ws.trial.z.copy_from_slice(x);
            ws.read_linear_duals(z);
        }
        // Accepted below only with y_g = 0 (the relaxation has no nonlinear rows): a proof
        // that every nonlinear row is ≥ 0 stands for their values (`Point::evaluate_inactive`;
        // the same violation, stationarity and complementarity bit for bit). When the answer
        // is not accepted, `ws.trial` is evaluated afresh before any later use.
        if !ws.trial.evaluate_inactive(problem, 0.0) {
            return if linear_only {
                std::mem::swap(&mut ws.cur, &mut ws.trial);
                Relaxation::Answer(Status::NumericalFailure)
            } else {
                Relaxation::Continue
            };
        }
        let (stat, comp) = ws.trial.kkt_residuals(problem, &ws.yqp, &mut ws.hs);
        let feas = ws.trial.viol_max;
        let status = self.verdict(feas, stat, comp, Status::NumericalFailure);
        if linear_only || status == Status::Solved {
            let ws = &mut self.ws;
            std::mem::swap(&mut ws.cur, &mut ws.trial);
            Relaxation::Answer(status)
        } else {
            Relaxation::Continue
        }
    }

    /// Phase 0b: a start violating the linear constraints is replaced by its Euclidean
    /// projection onto them, min ½‖z − start‖² s.t. the linear rows (one QP). Every later
    /// iterate then satisfies them too (each step does), so the merit and the elastic slacks
    /// measure the nonlinear rows alone. Projects `ws.cur` (or `ws.trial`, evaluated), in
    /// place; `Err` carries the final status.
    pub(super) fn project_onto_linear_rows(
        &mut self,
        problem: &dyn NlpProblem,
        of_trial: bool,
    ) -> std::result::Result<(), Status> {
        let direct_on = self.direct_dense(problem);
        let ws = &mut self.ws;
        let point = if of_trial { &ws.trial } else { &ws.cur };
        if point.linear_violation() <= self.settings.feas_tol {
            return Ok(());
        }
        ws.stage_projection(of_trial);
        let (status, direct) = self.solve_linear_rows(direct_on);
        let ws = &mut self.ws;
        match status {
            QpStatus::Solved | QpStatus::Inaccurate => {
                let point = if of_trial { &mut ws.trial } else { &mut ws.cur };
                point
                    .z
                    .copy_from_slice(linear_answer(&self.linear_active, &self.linear, direct).0);
                if point.evaluate(problem) {
                    Ok(())
                } else {
                    Err(Status::NumericalFailure)
                }
            }
            QpStatus::PrimalInfeasible => Err(Status::Infeasible),
            QpStatus::DualInfeasible | QpStatus::Failed => Err(self.classify_failure(problem)),
        }
    }

    /// The linear-rows QP as staged (relaxation or projection): by the direct active-set solve
    /// when `direct_on` and it proves its answer (module `active`), otherwise by Clarabel.
    /// Returns the status and whether the answer is the direct solve's.
    fn solve_linear_rows(&mut self, direct_on: bool) -> (QpStatus, bool) {
        self.linear_active.reset();
        if direct_on && self.linear_active.solve(self.ws.linear_qp()) {
            return (QpStatus::Solved, true);
        }
        (self.linear.solve(self.ws.linear_qp(), false, &[]), false)
    }

    /// Phase 0c, for a nonzero start: the zero vector (projected) replaces the projected
    /// start when it violates the nonlinear rows less (by more than `feas_tol`), or as
    /// little and has a lower objective. The barrier problem is nonconvex; a previous ẋ that
    /// no longer suits the new state would otherwise lead to another, often much worse, local
    /// minimiser than the cold solve finds.
    pub(super) fn prefer_zero_start(&mut self, problem: &dyn NlpProblem) {
        let ws = &mut self.ws;
        ws.trial.z.fill(0.0);
        if !ws.trial.evaluate(problem) || self.project_onto_linear_rows(problem, true).is_err() {
            return;
        }
        let tol = self.settings.feas_tol;
        let ws = &mut self.ws;
        let (start, zero) = (&ws.cur, &ws.trial);
        let less_violated = zero.viol_l1 < start.viol_l1 - tol;
        let as_violated_and_lower = zero.viol_l1 <= start.viol_l1 + tol && zero.f < start.f;
        if less_violated || as_violated_and_lower {
            std::mem::swap(&mut ws.cur, &mut ws.trial);
        }
    }

    /// Backtracking on the ℓ1 merit along ws.d, with one second-order correction. On
    /// success `ws.trial` holds the accepted, evaluated point.
    pub(super) fn line_search(
        &mut self,
        problem: &dyn NlpProblem,
        rho: f64,
        elastic: bool,
    ) -> bool {
        let ws = &mut self.ws;
        let lay = ws.lay;
        let phi0 = ws.cur.f + rho * ws.cur.viol_l1;
        let dec = ws.cur.viol_l1 - ws.cur.linearised_violation(problem, &ws.d);
        let slope = (ws.cur.grad.dot(&ws.d) - rho * dec).min(0.0);
        // Round-off level of φ: changes below it are not decisions.
        let noise = 1e-13
            * (ws.cur.f.abs() + ws.cur.grad.dot(&ws.cur.z).abs() + rho * ws.cur.viol_l1)
            + f64::MIN_POSITIVE;
        let mut alpha = 1.0;
        for k in 0..MAX_BACKTRACKS {
            ws.trial.z.copy_from(&ws.cur.z);
            ws.trial.z.axpy(alpha, &ws.d, 1.0);
            let ok = ws.trial.evaluate(problem);
            let phi = ws.trial.f + rho * ws.trial.viol_l1;
            if ok && sufficient_decrease(phi0, phi, alpha, slope, noise) {
                return true;
            }
            if k == 0 && ok && !elastic && lay.m_g + lay.m_h > 0 {
                // Second-order correction: re-solve with the nonlinear rows' values at z + d.
                ws.fill_nonlinear_rows(true);
                let dense = !self.curvature_free;
                let solved = if self.direct_qp && self.active.solve(ws.regular_qp()) {
                    ws.trial.z.copy_from_slice(self.active.x());
                    true
                } else if self.qp.solve(ws.regular_qp(), dense, &ws.blocks) == QpStatus::Solved {
                    ws.trial.z.copy_from_slice(self.qp.x());
                    true
                } else {
                    false
                };
                if solved && ws.trial.evaluate(problem) {
                    let phi_soc = ws.trial.f + rho * ws.trial.viol_l1;
                    if sufficient_decrease(phi0, phi_soc, 1.0, slope, noise) {
                        return true;
                    }
                }
            }
            alpha *= if ok && phi.is_finite() {
                // Minimiser of the quadratic through φ(0), φ'(0), φ(α), kept in [0.1, 0.5]α.
                let curv = phi - phi0 - slope * alpha;
                if curv > 0.0 {
                    (-slope * alpha / (2.0 * curv)).clamp(0.1, 0.5)
                } else {
                    0.5
                }
            } else {
                0.1
            };
        }
        false
    }
}

/// The answer (x, z) of the linear-rows QP just solved: the direct solve's when `direct`,
/// otherwise Clarabel's.
fn linear_answer<'a>(
    active: &'a ActiveSetQp,
    clarabel: &'a CachedQp,
    direct: bool,
) -> (&'a [f64], &'a [f64]) {
    if direct {
        (active.x(), active.z())
    } else {
        (clarabel.x(), clarabel.z())
    }
}
