//! The SQP iteration in phases: start (evaluation, phase 0), then per iteration the
//! subproblem, the penalty, the line search, the quasi-Newton update, and the termination
//! test, which [`SqpClarabel::decide`] takes in one place.

use std::ops::ControlFlow;

use nalgebra::DVector;
use truss_opt::{Multipliers, NlpProblem, RawSolution, Status};

use super::bfgs;
use super::input;
use super::step::{Relaxation, Subproblem};
use super::SqpClarabel;

/// Penalty safety factor over the largest multiplier.
const PENALTY_FACTOR: f64 = 1.5;
/// Elastic iterations without a relative 1e-6 fall of the ℓ1 violation before the SQP
/// concludes the constraints are (locally) infeasible.
const STALL_LIMIT: usize = 10;
/// Elastic penalty ρ_e per unit of max(1, ‖∇F‖∞): larger than any multiplier of a
/// well-posed linearisation (truss steps: |y| ≲ 1e2), small enough to keep the merit
/// well scaled.
const ELASTIC_PENALTY: f64 = 1e5;
/// Consecutive vanishing steps after which the iteration stops.
const TINY_STEP_LIMIT: usize = 3;

/// The proximal weight μ of the recovery run: the largest |P_ij|, at least 1e-8. It makes
/// the recovery's first QP steps about as long as a Newton step on F with twice the
/// curvature, short enough to follow the barrier's boundary where the unweighted steps
/// jump across a discontinuity of the kinematic prediction (module docs).
fn proximal_weight(problem: &dyn NlpProblem) -> f64 {
    let p = problem.p();
    if p.is_empty() {
        1e-8
    } else {
        p.amax().max(1e-8)
    }
}

/// What the iteration carries from one iteration to the next besides the iterate.
#[derive(Debug, Clone)]
struct Progress {
    /// ℓ1 merit penalty ρ (never decreases).
    rho: f64,
    /// Elastic penalty ρ_e (never decreases).
    rho_e: f64,
    /// Whether `ws.yqp` holds the duals of a QP solved in this loop.
    have_duals: bool,
    /// Whether the quasi-Newton model was restarted (at most once).
    reset_done: bool,
    /// Whether curvature was added after an unbounded QP (at most once).
    regularised: bool,
    /// Consecutive vanishing steps.
    tiny_steps: usize,
    /// Elastic stall detection: the best ℓ1 violation so far and the iterations since it
    /// last fell by a relative 1e-6.
    best_viol: f64,
    stalled: usize,
}

impl Progress {
    fn new() -> Self {
        Self {
            rho: 0.0,
            rho_e: 0.0,
            have_duals: false,
            reset_done: false,
            regularised: false,
            tiny_steps: 0,
            best_viol: f64::INFINITY,
            stalled: 0,
        }
    }
}

/// What happened in one iteration, for [`SqpClarabel::decide`].
#[derive(Debug, Clone, Copy)]
enum Event {
    /// The QP is unbounded.
    Unbounded,
    /// Clarabel failed on the QP.
    SubproblemFailed,
    /// The linear rows are infeasible.
    SubproblemInfeasible,
    /// No step length was accepted.
    LineSearchFailed,
    /// A step was accepted and the new iterate measured.
    Accepted(Accepted),
}

/// Measures of an accepted step.
#[derive(Debug, Clone, Copy)]
struct Accepted {
    /// Whether the step came from the elastic QP with positive slacks.
    elastic: bool,
    /// ‖d‖∞ of the QP step, ‖s‖∞ of the accepted one, ‖z‖∞ before it.
    d_norm: f64,
    s_norm: f64,
    z_norm: f64,
    /// (violation, stationarity, complementarity) at the new iterate.
    feas: f64,
    stat: f64,
    comp: f64,
}

/// The termination decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Decision {
    /// Go on with the next iteration.
    Continue,
    /// Add max(1, ‖H‖)·I to H (and to its initial value), then go on.
    Regularise,
    /// Restart the quasi-Newton model from its initial value, then go on.
    ResetModel,
    /// Stop with this status, reporting the duals or not.
    Finish { status: Status, with_duals: bool },
    /// Stop with the verdict of the measures at the current iterate (`fallback` when not
    /// converged), reporting the duals.
    Judge { fallback: Status },
}

impl SqpClarabel {
    /// Evaluate the start, run phase 0 and the SQP loop; `ws` fits `problem`.
    pub(super) fn run(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> RawSolution {
        let (done, second_start) = match self.phase0(problem, start) {
            ControlFlow::Continue(v) => v,
            ControlFlow::Break(answer) => return answer,
        };
        // The phase-0 start, kept for the proximal recovery run.
        let phase0_start = self.ws.cur.z.clone();
        let mut answer = self.iterate(problem, done);
        if let Some(z0) = second_start {
            if !answer.status.is_solved() && answer.iterations < self.settings.max_iter {
                // The projected start broke the nonlinear rows (e.g. the barrier's prediction
                // folds the truss there) and the run from it failed: once more from the given
                // start, where the nonlinear rows' linearisation is informative (the first QP
                // step satisfies the linear rows), with the remaining iterations and a fresh
                // quasi-Newton model.
                answer = self.restart(problem, &z0, answer, false);
            }
        }
        if answer.status.is_solved()
            || answer.status == Status::Infeasible
            || answer.iterations >= self.settings.max_iter
            || self.ws.lay.m_g + self.ws.lay.m_h == 0
        {
            return answer;
        }
        // Proximal recovery (module docs): from the phase-0 start with H₀ + μI.
        self.restart(problem, &phase0_start, answer, true)
    }

    /// One more SQP run from `z0` after `failed`, with the iterations left and a fresh
    /// quasi-Newton model (plus the proximal term μI when `proximal`): its answer when it
    /// solves, otherwise `failed` with the iterations of both runs.
    fn restart(
        &mut self,
        problem: &dyn NlpProblem,
        z0: &DVector<f64>,
        failed: RawSolution,
        proximal: bool,
    ) -> RawSolution {
        let ws = &mut self.ws;
        ws.cur.z.copy_from(z0);
        if !ws.cur.evaluate(problem) {
            return failed;
        }
        let saved_h0 = proximal.then(|| ws.h0.clone());
        if proximal {
            let mu = proximal_weight(problem);
            for i in 0..ws.lay.n {
                ws.h0[(i, i)] += mu;
            }
        }
        ws.h.copy_from(&ws.h0);
        let retry = self.iterate(problem, failed.iterations);
        if let Some(h0) = saved_h0 {
            self.ws.h0 = h0;
        }
        if retry.status.is_solved() {
            retry
        } else {
            RawSolution {
                iterations: retry.iterations,
                ..failed
            }
        }
    }

    /// The start and phase 0 (module docs): `Continue` with the iterations used (and the
    /// second start, if any), or `Break` with the answer.
    fn phase0(
        &mut self,
        problem: &dyn NlpProblem,
        start: &DVector<f64>,
    ) -> ControlFlow<RawSolution, (usize, Option<DVector<f64>>)> {
        let ws = &mut self.ws;
        ws.cur.z.copy_from(start);
        if problem.b_ineq().iter().any(|&v| v == f64::NEG_INFINITY) {
            // A row A_in z ≤ −∞ can never hold.
            let _ = ws.cur.evaluate(problem);
            return ControlFlow::Break(self.finish(Status::Infeasible, 0, false));
        }
        // The fast path first (module `fast`, "Order"): its answer does not depend on the
        // start, whose evaluation it then saves.
        if self.fast_path(problem) {
            return ControlFlow::Break(self.finish(Status::Solved, 1, true));
        }
        let ws = &mut self.ws;
        if !ws.cur.evaluate(problem) {
            return ControlFlow::Break(self.finish(Status::NumericalFailure, 0, false));
        }
        let lay = ws.lay;
        let linear_only = lay.m_g + lay.m_h == 0 && !problem.has_nonlinear_objective();
        // The dense staging of the linear rows; on the sparse path only once the relaxation
        // (staged from the CSC matrices) has not answered.
        let sparse = problem.is_sparse();
        if !sparse {
            ws.fill_linear_rows(problem);
        }
        // Phase 0a (one QP, counted as an iteration): the convex relaxation without the
        // nonlinear rows; the whole answer for linear-only problems.
        let mut done = 0;
        if !problem.has_nonlinear_objective() {
            done = 1;
            if let Relaxation::Answer(status) = self.relaxation(problem, linear_only) {
                let with_duals = status != Status::Infeasible;
                return ControlFlow::Break(self.finish(status, 1, with_duals));
            }
        }
        let ws = &mut self.ws;
        if sparse {
            ws.fill_linear_rows(problem);
        }
        ws.h.copy_from(problem.p());
        if !bfgs::reduced_positive_definite(problem.p(), problem.a_eq()) {
            // B₀ = I: the QPs would otherwise be unbounded or degenerate along the null space.
            for i in 0..lay.n {
                ws.h[(i, i)] += 1.0;
            }
        }
        ws.h0.copy_from(&ws.h);
        // Phase 0b and 0c (not counted): project the start onto the linear rows; prefer the
        // projected zero vector when it is the better start.
        // The given start is kept as a second start when the projection breaks the
        // nonlinear rows that held there ([`Self::run`]).
        let (unprojected, nonlinear_before) =
            (self.ws.cur.z.clone(), self.ws.cur.nonlinear_violation());
        if let Err(status) = self.project_onto_linear_rows(problem, false) {
            return ControlFlow::Break(self.finish(status, done, false));
        }
        if start.iter().any(|&v| v != 0.0) {
            self.prefer_zero_start(problem);
        }
        let broke = self.ws.cur.nonlinear_violation() > nonlinear_before + self.settings.feas_tol;
        ControlFlow::Continue((done, broke.then_some(unprojected)))
    }

    /// The SQP loop after `done` phase-0 iterations.
    fn iterate(&mut self, problem: &dyn NlpProblem, done: usize) -> RawSolution {
        let max_iter = self.settings.max_iter;
        let mut progress = Progress::new();
        let keep_h0 = problem.is_sparse() && !problem.has_nonlinear_objective();
        // Each run's direct QP solves start from an empty working set (module `active`).
        self.active.reset();
        // Dense problems below the fast path's size limit only (module `active`, **Size**).
        self.direct_qp = self.direct_dense(problem);
        for it in done + 1..=max_iter {
            // On sparse problems H stays at H₀ for the run's first iterations (module docs).
            self.curvature_free = keep_h0 && it - done <= super::SPARSE_CURVATURE_FREE_ITERS;
            let event = 'iteration: {
                // Subproblem.
                progress.rho_e = progress
                    .rho_e
                    .max(ELASTIC_PENALTY * self.ws.cur.grad.amax().max(1.0));
                let elastic = match self.subproblem(problem, progress.rho_e) {
                    Subproblem::Step { elastic } => elastic,
                    Subproblem::Infeasible => break 'iteration Event::SubproblemInfeasible,
                    Subproblem::Failed => break 'iteration Event::SubproblemFailed,
                    Subproblem::Unbounded => break 'iteration Event::Unbounded,
                };
                progress.have_duals = true;
                // Penalty.
                let ws = &mut self.ws;
                ws.d.copy_from(&ws.zqp);
                ws.d -= &ws.cur.z;
                progress.rho = progress
                    .rho
                    .max(self.penalty(problem, elastic, progress.rho_e));
                let d_norm = self.ws.d.amax();
                let z_norm = self.ws.cur.z.amax();
                // Line search.
                if !self.line_search(problem, progress.rho, elastic) {
                    break 'iteration Event::LineSearchFailed;
                }
                // Quasi-Newton update and the new iterate.
                let s_norm = self.accept_trial();
                let (feas, stat, comp) = self.measures(problem);
                Event::Accepted(Accepted {
                    elastic,
                    d_norm,
                    s_norm,
                    z_norm,
                    feas,
                    stat,
                    comp,
                })
            };
            // Termination.
            match self.decide(problem, &mut progress, event) {
                Decision::Continue => {}
                Decision::Regularise => {
                    let ws = &mut self.ws;
                    let shift = ws.h.amax().max(1.0);
                    for i in 0..ws.lay.n {
                        ws.h[(i, i)] += shift;
                    }
                    ws.h0.copy_from(&ws.h);
                }
                Decision::ResetModel => {
                    let ws = &mut self.ws;
                    ws.h.copy_from(&ws.h0);
                }
                Decision::Finish { status, with_duals } => {
                    return self.finish(status, it, with_duals)
                }
                Decision::Judge { fallback } => {
                    let (feas, stat, comp) = self.measures(problem);
                    let status = self.verdict(feas, stat, comp, fallback);
                    return self.finish(status, it, true);
                }
            }
        }
        self.finish(Status::IterationLimit, max_iter, progress.have_duals)
    }

    /// The penalty the step `ws.d` needs: ρ ≥ 1.5 max|y| and large enough for d to descend
    /// on the merit (Nocedal & Wright 18.36 with σ = ½).
    fn penalty(&mut self, problem: &dyn NlpProblem, elastic: bool, rho_e: f64) -> f64 {
        let feas_tol = self.settings.feas_tol;
        let ws = &mut self.ws;
        let dec = ws.cur.viol_l1 - ws.cur.linearised_violation(problem, &ws.d);
        let mut need = PENALTY_FACTOR * ws.yqp.amax();
        if elastic {
            // The elastic QP descends on F + ρ_e‖c‖₁ itself.
            need = need.max(rho_e);
        } else if dec > 0.1 * feas_tol {
            // (Only for a real decrease: round-off violations of a feasible iterate would
            // otherwise drive ρ up by orders of magnitude and freeze the line search.)
            ws.hs.gemv(1.0, &ws.h, &ws.d, 0.0);
            let model = ws.cur.grad.dot(&ws.d) + 0.5 * ws.d.dot(&ws.hs);
            need = need.max(model / (0.5 * dec));
        }
        need
    }

    /// Quasi-Newton update with s = z⁺ − z and y = ∇ₗ(z⁺) − ∇ₗ(z) at the new duals, then
    /// the trial point becomes the iterate. Returns ‖s‖∞.
    fn accept_trial(&mut self) -> f64 {
        let ws = &mut self.ws;
        ws.cur
            .nonlinear_lagrangian_gradient(&ws.yqp, &mut ws.gl_cur);
        ws.trial
            .nonlinear_lagrangian_gradient(&ws.yqp, &mut ws.gl_new);
        ws.gl_new -= &ws.gl_cur;
        ws.d.copy_from(&ws.trial.z);
        ws.d -= &ws.cur.z;
        let s_norm = ws.d.amax();
        if !self.curvature_free {
            bfgs::damped_bfgs_update(&mut ws.h, &ws.d, &ws.gl_new, &mut ws.hs);
        }
        std::mem::swap(&mut ws.cur, &mut ws.trial);
        s_norm
    }

    /// The termination test of one iteration (module docs: infeasibility, convergence).
    fn decide(&self, problem: &dyn NlpProblem, p: &mut Progress, event: Event) -> Decision {
        let finish = |status, with_duals| Decision::Finish { status, with_duals };
        let a = match event {
            Event::SubproblemInfeasible => return finish(Status::Infeasible, false),
            Event::SubproblemFailed => {
                return finish(self.classify_failure(problem), p.have_duals);
            }
            Event::Unbounded if p.regularised => {
                return finish(Status::NumericalFailure, p.have_duals)
            }
            Event::Unbounded => {
                // An unbounded model: add curvature once and retry.
                p.regularised = true;
                return Decision::Regularise;
            }
            Event::LineSearchFailed if !p.reset_done && self.ws.h != self.ws.h0 => {
                // The quasi-Newton model misled the step: restart it once.
                p.reset_done = true;
                return Decision::ResetModel;
            }
            Event::LineSearchFailed => {
                return Decision::Judge {
                    fallback: Status::NumericalFailure,
                }
            }
            Event::Accepted(a) => a,
        };
        let feas_tol = self.settings.feas_tol;
        if self.verdict(a.feas, a.stat, a.comp, Status::IterationLimit) == Status::Solved {
            return finish(Status::Solved, true);
        }
        let negligible = 1e-9 * (1.0 + a.z_norm);
        let viol = self.ws.cur.viol_l1;
        if viol < p.best_viol * (1.0 - 1e-6) {
            p.best_viol = viol;
            p.stalled = 0;
        } else if a.elastic {
            p.stalled += 1;
        }
        if a.elastic && a.feas > feas_tol && p.stalled >= STALL_LIMIT {
            // The slacks stay positive and the violation no longer falls.
            return finish(Status::Infeasible, false);
        }
        if a.elastic && a.feas > feas_tol && a.s_norm <= negligible {
            // The elastic iteration no longer moves while its slacks stay positive: a
            // stationary point of the ℓ1 violation (after one restart of the model).
            if !p.reset_done && a.d_norm > negligible {
                p.reset_done = true;
                return Decision::ResetModel;
            }
            return finish(Status::Infeasible, false);
        }
        // A vanishing QP step, or a step the line search shrinks to nothing: converged as
        // far as the QPs and the merit resolve.
        if a.d_norm <= negligible || a.s_norm <= negligible {
            p.tiny_steps += 1;
            if p.tiny_steps >= TINY_STEP_LIMIT {
                let status = self.verdict(a.feas, a.stat, a.comp, Status::NumericalFailure);
                return finish(status, true);
            }
        } else {
            p.tiny_steps = 0;
        }
        Decision::Continue
    }

    /// Status from the measures at the current point, `fallback` when not converged.
    /// AlmostSolved needs the measures within 1e3·`opt_tol`, and never above `kkt_tol`, the
    /// verification's stationarity tolerance: a claim the verification would refuse is not
    /// made (`NlpSolver::solve` would report it as Feasible, and the conformance suite's
    /// honesty check fails on it).
    pub(super) fn verdict(&self, feas: f64, stat: f64, comp: f64, fallback: Status) -> Status {
        let s = &self.settings;
        let loose = (1e3 * s.opt_tol).min(s.kkt_tol.max(s.opt_tol));
        if feas <= s.feas_tol && stat <= s.opt_tol && comp <= s.opt_tol {
            Status::Solved
        } else if feas <= s.feas_tol && stat <= loose && comp <= loose {
            Status::AlmostSolved
        } else {
            fallback
        }
    }

    /// The answer: `ws.cur.z`, with the duals of `ws.yqp` when `with_duals`; written into the
    /// buffers `solve_raw_into` left in `spare` when there are any (the same numbers, copied
    /// into reused vectors instead of cloned).
    pub(super) fn finish(
        &mut self,
        status: Status,
        iterations: usize,
        with_duals: bool,
    ) -> RawSolution {
        let ws = &self.ws;
        let Some(mut out) = self.spare.take() else {
            return RawSolution {
                z: ws.cur.z.clone(),
                status,
                iterations,
                multipliers: with_duals.then(|| Multipliers {
                    eq: ws.yqp.eq.clone(),
                    ineq: ws.yqp.ineq.clone(),
                    nonlinear: ws.yqp.g.clone(),
                }),
            };
        };
        copy_into(&mut out.z, &ws.cur.z);
        out.status = status;
        out.iterations = iterations;
        if with_duals {
            match &mut out.multipliers {
                Some(m) => {
                    copy_into(&mut m.eq, &ws.yqp.eq);
                    copy_into(&mut m.ineq, &ws.yqp.ineq);
                    copy_into(&mut m.nonlinear, &ws.yqp.g);
                }
                None => {
                    out.multipliers = Some(Multipliers {
                        eq: ws.yqp.eq.clone(),
                        ineq: ws.yqp.ineq.clone(),
                        nonlinear: ws.yqp.g.clone(),
                    });
                }
            }
        } else {
            out.multipliers = None;
        }
        out
    }

    /// Measures at ws.cur with ws.yqp: (violation, stationarity, complementarity).
    fn measures(&mut self, problem: &dyn NlpProblem) -> (f64, f64, f64) {
        let ws = &mut self.ws;
        let (stat, comp) = ws.cur.kkt_residuals(problem, &ws.yqp, &mut ws.hs);
        (ws.cur.viol_max, stat, comp)
    }

    /// Failure of the linear-only QP, or of both QPs: infeasible when A_eq z = b_eq has no
    /// solution, a numerical failure otherwise.
    pub(super) fn classify_failure(&self, problem: &dyn NlpProblem) -> Status {
        if input::equalities_inconsistent(problem, self.settings.feas_tol) {
            Status::Infeasible
        } else {
            Status::NumericalFailure
        }
    }
}

/// `dst` = `src`, reusing `dst`'s storage when the lengths agree.
fn copy_into(dst: &mut DVector<f64>, src: &DVector<f64>) {
    super::fast::sized_vector(dst, src.len());
    dst.copy_from(src);
}
