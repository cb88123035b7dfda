//! The iteration of the backend (module docs of [`super`]): relaxation, linearised QPs, the
//! step test, the elastic fallback and the convergence and infeasibility tests.

use nalgebra::DVector;
use truss_opt::{Multipliers, NlpProblem, OptError, RawSolution, Result, Status};

use super::model::merit;
use super::qp::{HessianPattern, QpOutcome, Shape};
use super::OsqpLinearised;
use crate::catalogue::OSQP_LINEARISED;
use crate::common::{self, input::Accepts, line_search::sufficient_decrease};

/// A full step is accepted when its actual merit decrease is this fraction of the predicted.
const ACCEPT_RATIO: f64 = 0.1;
/// A full step this successful lowers ρ.
const GOOD_RATIO: f64 = 0.75;
/// Factor by which ρ is raised or lowered.
const RHO_FACTOR: f64 = 10.0;
/// ρ₀ = this · max|P_ii| (floored at 1e-8): the first nonzero weight.
const RHO_START: f64 = 1e-3;
/// ρ_max = this · ρ₀; also the bound on the entries of W (OSQP's KKT matrix stays well scaled).
const RHO_MAX_FACTOR: f64 = 1e6;
/// Penalty of the elastic QP, relative to max(1, ‖∇F(start)‖∞).
const ELASTIC_PENALTY: f64 = 1e3;
/// Step halvings of the line search.
const MAX_BACKTRACKS: usize = 30;
/// The violation has stalled (local infeasibility) when it fell by less than this fraction
/// over the last `STALL_WINDOW` accepted steps.
const STALL_DECREASE: f64 = 0.01;
/// See [`STALL_DECREASE`].
const STALL_WINDOW: usize = 10;
/// ... while every one of those violations exceeded this multiple of `feas_tol`.
const STALL_FLOOR: f64 = 1e3;
/// Consecutive shortened steps at feasible iterates after which a run stops (module docs,
/// recovery).
const CUT_STEP_LIMIT: usize = 10;
/// The recovery run's initial ρ, in units of ρ₀: ρ = max|P_ii|.
const RECOVERY_RHO_FACTOR: f64 = 1e3;

/// What the relaxation (the QP without the nonlinear rows) said.
pub(super) enum Relaxation {
    /// Its optimum satisfies the nonlinear rows: the NLP's global optimum (the relaxation's
    /// feasible set contains the NLP's).
    Optimal(Status),
    /// Its optimum violates them: iterate from `start`.
    Violates,
    /// Even the linear rows are inconsistent.
    Infeasible,
    /// OSQP gave no usable answer (unbounded without the nonlinear rows, cap, failure).
    Unavailable,
}

impl OsqpLinearised {
    /// The QP model at z_k: H = P + W + ρI, c = q − (W + ρI) z_k. On the sparse path H's
    /// upper triangle is written in CSC: P's pattern and the diagonal while W = 0, the whole
    /// triangle once the curvature update has filled W.
    pub(super) fn set_model(&mut self, q: &DVector<f64>, z: &DVector<f64>, rho: f64) {
        if self.sparse {
            self.set_model_sparse(q, z, rho);
            return;
        }
        let mut prox = self.metric.w.clone();
        for i in 0..prox.nrows() {
            prox[(i, i)] += rho;
        }
        self.data.c = q - &prox * z;
        self.data.h = &self.p_sym + prox;
    }

    fn set_model_sparse(&mut self, q: &DVector<f64>, z: &DVector<f64>, rho: f64) {
        self.data.c = q - (self.metric.times(z) + z * rho);
        let Some(sp) = self.data.sparse.as_mut() else {
            return;
        };
        let p = &self.p_upper;
        match self.metric.dense_w() {
            None => {
                sp.h.clone_from(p);
                for &k in &self.p_diag {
                    sp.h.nzval[k] += rho;
                }
            }
            Some(w) => {
                let n = p.ncols;
                let h = &mut sp.h;
                h.nrows = n;
                h.ncols = n;
                h.colptr.clear();
                h.rowval.clear();
                h.nzval.clear();
                h.colptr.push(0);
                for j in 0..n {
                    let (rows, vals) = p.column(j);
                    let mut k = 0;
                    for i in 0..=j {
                        let mut v = w[(i, j)];
                        if k < rows.len() && rows[k] == i {
                            v += vals[k];
                            k += 1;
                        }
                        if i == j {
                            v += rho;
                        }
                        h.rowval.push(i);
                        h.nzval.push(v);
                    }
                    h.colptr.push(h.nzval.len());
                }
            }
        }
    }

    /// The relaxation (module docs): the QP with the nonlinear rows dropped (their bounds
    /// infinite), from `start`. Leaves the workspace loaded with the full pattern.
    pub(super) fn solve_relaxation(
        &mut self,
        problem: &dyn NlpProblem,
        start: &DVector<f64>,
    ) -> Result<Relaxation> {
        let c = &self.current;
        self.data.linearise(start, &c.g, &c.jg, &c.h, &c.jh);
        self.data.relax_nonlinear();
        self.set_model(problem.q(), start, 0.0);
        self.loaded = self
            .qp
            .load(&self.data, self.h_pattern(), start, &self.options)?;
        if !self.loaded {
            return Ok(Relaxation::Unavailable);
        }
        let accurate = match self.qp.solve(&mut self.data, &self.options) {
            QpOutcome::Solved { accurate } => accurate,
            QpOutcome::Infeasible => return Ok(Relaxation::Infeasible),
            QpOutcome::Unconverged | QpOutcome::Failure => return Ok(Relaxation::Unavailable),
        };
        let x = DVector::from_column_slice(&self.data.x);
        if !self.trial.evaluate(problem, &x)? {
            return Ok(Relaxation::Unavailable);
        }
        let violation = self
            .trial
            .max_violation()
            .max(problem.linear_violation(&x).max);
        Ok(if violation <= self.settings.feas_tol {
            Relaxation::Optimal(if accurate {
                Status::Solved
            } else {
                Status::AlmostSolved
            })
        } else {
            Relaxation::Violates
        })
    }

    /// When the linearisation at z_k is inconsistent (the NLP may still be feasible: the
    /// linearisation is only a local model), the elastic QP ([`QpData::elastic_into`]) gives
    /// the step instead, in its own workspace.
    pub(super) fn solve_elastic(&mut self, z: &DVector<f64>, penalty: f64) -> Result<QpOutcome> {
        self.data.elastic_into(penalty, &mut self.elastic_data);
        let mg = self.data.shape.m_g;
        let slack = self.current.g.map(|g| (-g).max(0.0));
        let mut start = DVector::zeros(z.len() + mg);
        start.rows_mut(0, z.len()).copy_from(z);
        start.rows_mut(z.len(), mg).copy_from(&slack);
        if !self
            .elastic_qp
            .load(&self.elastic_data, self.h_pattern(), &start, &self.options)?
        {
            return Ok(QpOutcome::Failure);
        }
        let outcome = self.elastic_qp.solve(&mut self.elastic_data, &self.options);
        self.qp.admm_iterations += std::mem::take(&mut self.elastic_qp.admm_iterations);
        if let QpOutcome::Solved { .. } = outcome {
            self.data.take_elastic_solution(&self.elastic_data);
        }
        Ok(outcome)
    }

    /// Worst violation of every row at z, the nonlinear rows evaluated in `current`.
    pub(super) fn violation(&self, problem: &dyn NlpProblem, z: &DVector<f64>) -> f64 {
        self.current
            .max_violation()
            .max(problem.linear_violation(z).max)
    }

    /// The step length along d from z_k (module docs, safeguard): the full step if the merit
    /// test accepts it, else the first halving that satisfies the Armijo condition. Returns
    /// (t, ratio of actual to predicted decrease of the full step), the rows at z_k + td left
    /// in `trial`; `None` when no step length is accepted.
    pub(super) fn step_length(
        &mut self,
        problem: &dyn NlpProblem,
        z: &DVector<f64>,
        d: &DVector<f64>,
        mu: f64,
    ) -> Result<Option<(f64, f64)>> {
        let q = problem.q();
        let tol = self.settings.feas_tol;
        let f0 = self.objective(problem, z);
        let phi0 = merit(f0, problem, z, &self.current, mu);
        let v0 = problem.linear_violation(z).sum + self.current.sum_violation();
        let v0_max = self.violation(problem, z);
        let slope = (self.p_times(problem, z) + q).dot(d) - mu * v0;
        let pred = -slope - 0.5 * d.dot(&(self.p_times(problem, d) + self.metric.times(d)));
        let roundoff = 16.0 * f64::EPSILON * phi0.abs().max(f64::MIN_POSITIVE);
        let mut full_ratio = f64::NEG_INFINITY;
        let mut t = 1.0_f64;
        for i in 0..=MAX_BACKTRACKS {
            let zt = z + d * t;
            if self.trial.evaluate(problem, &zt)? {
                let ft = self.objective(problem, &zt);
                let phi = merit(ft, problem, &zt, &self.trial, mu);
                let actual = phi0 - phi;
                let accepted = if i == 0 {
                    full_ratio = if pred > roundoff { actual / pred } else { 1.0 };
                    // Within tolerance on every row and no worse than the merit at z_k, or
                    // no worse in either F or the worst violation: the O(‖d‖²) violation the
                    // curvature adds near the solution must not block the full step (Maratos
                    // effect).
                    let vt = self
                        .trial
                        .max_violation()
                        .max(problem.linear_violation(&zt).max);
                    let tolerated = (vt <= tol && ft <= f0 + mu * v0 + roundoff)
                        || (vt <= v0_max.max(tol) && ft <= f0 + roundoff);
                    if tolerated {
                        full_ratio = full_ratio.max(ACCEPT_RATIO);
                    }
                    tolerated
                        || (full_ratio >= ACCEPT_RATIO && (pred > roundoff || actual >= -roundoff))
                } else {
                    sufficient_decrease(phi0, phi, t, slope.min(0.0), roundoff)
                };
                if accepted {
                    return Ok(Some((t, full_ratio)));
                }
            }
            t *= 0.5;
        }
        Ok(None)
    }

    /// OSQP's y split into the nonlinear rows: (y_g, y_h).
    pub(super) fn nonlinear_duals(&self) -> (&[f64], &[f64]) {
        let s = self.data.shape;
        let r0 = s.linear_rows();
        (
            &self.data.y[r0..r0 + s.m_g],
            &self.data.y[r0 + s.m_g..s.rows()],
        )
    }

    pub(super) fn multipliers(&self) -> Multipliers {
        let s = self.data.shape;
        let y = &self.data.y;
        let r0 = s.linear_rows();
        Multipliers {
            eq: DVector::from_column_slice(&y[..s.m_eq]),
            ineq: DVector::from_iterator(s.m_in, y[s.m_eq..r0].iter().map(|v| v.max(0.0))),
            nonlinear: DVector::from_iterator(
                s.m_g,
                y[r0..r0 + s.m_g].iter().map(|v| (-v).max(0.0)),
            ),
        }
    }

    /// The NLP's KKT residual at z_{k+1} = z_k + d (module docs, convergence); the rows at z_k
    /// in `current`, at z_{k+1} in `trial`.
    pub(super) fn kkt_residual(&self, d: &DVector<f64>, rho: f64) -> f64 {
        let (y_g, y_h) = self.nonlinear_duals();
        let stationarity =
            self.current.jacobian_change(&self.trial, y_g, y_h) - self.metric.times(d) - d * rho;
        let complementarity = y_g
            .iter()
            .zip(self.trial.g.iter())
            .chain(y_h.iter().zip(self.trial.h.iter()))
            .fold(0.0_f64, |w, (y, c)| w.max((y * c).abs()));
        stationarity.amax().max(complementarity)
    }
}

/// A [`RawSolution`] with a copy of z.
pub(super) fn raw(
    z: &DVector<f64>,
    status: Status,
    iterations: usize,
    multipliers: Option<Multipliers>,
) -> RawSolution {
    RawSolution {
        z: z.clone(),
        status,
        iterations,
        multipliers,
    }
}

impl OsqpLinearised {
    /// Refuse what this backend cannot take; the shape of what it can.
    pub(super) fn validate(&self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<Shape> {
        if problem.has_nonlinear_objective() {
            return Err(OptError::Unsupported {
                backend: OSQP_LINEARISED.into(),
                reason: "a nonlinear objective term (the QP model has Hessian P only)".into(),
            });
        }
        let accepts = Accepts {
            no_variables: true,
            infinite_b_ineq: false,
        };
        common::input::check(OSQP_LINEARISED, problem, start, accepts)?;
        let s = Shape::of(problem);
        Ok(s)
    }

    /// The linearisation iteration (module docs) from z0, at most `budget` QPs; `iterations`
    /// of the result counts them. `proximal`: the recovery run (module docs), whose weight ρ
    /// starts at max|P_ii| instead of 0.
    pub(super) fn iterate(
        &mut self,
        problem: &dyn NlpProblem,
        z0: &DVector<f64>,
        budget: usize,
        proximal: bool,
    ) -> Result<RawSolution> {
        let s = self.data.shape;
        let mut z = z0.clone();
        if self.sparse {
            self.metric.reset_sparse(s.n);
        } else {
            self.metric.reset(s.n);
        }
        if !self.current.evaluate(problem, &z)? {
            return Ok(raw(&z, Status::NumericalFailure, 0, None));
        }
        let q = problem.q();
        let p_diag = self.p_diag_max(problem);
        // Without curvature in P (a linear objective, e.g. HS39) the weight is scaled by the
        // objective's gradient instead, so that the proximal QP that bounds an LP step is
        // well scaled.
        let scale = if p_diag > 0.0 {
            p_diag.max(1e-8)
        } else {
            (self.p_times(problem, &z) + q).amax().max(1.0)
        };
        let rho_start = RHO_START * scale;
        let rho_max = RHO_MAX_FACTOR * rho_start;
        let mut rho = if proximal {
            RECOVERY_RHO_FACTOR * rho_start
        } else {
            0.0
        };
        let mut mu = 0.0_f64;
        // Consecutive accepted steps shorter than the full one, at feasible iterates.
        let mut cut_steps = 0usize;
        // Fixed per run, so that the elastic steps cannot inflate it through μ.
        let elastic_penalty = ELASTIC_PENALTY * (self.p_times(problem, &z) + q).amax().max(1.0);
        // Worst violation after each accepted step, for the stall test.
        let mut history: Vec<f64> = Vec::with_capacity(budget);
        for k in 1..=budget {
            let c = &self.current;
            self.data.linearise(&z, &c.g, &c.jg, &c.h, &c.jh);
            self.set_model(q, &z, rho);
            let h_pattern = if s.nonlinear_rows() > 0 {
                self.h_pattern()
            } else {
                HessianPattern::Nonzeros
            };
            // On the sparse path the curvature metric W can fill H beyond the stored pattern:
            // then the workspace is set up again (with the union), warm-started from z_k.
            let covered =
                h_pattern == HessianPattern::Dense || self.qp.covers(&self.data, h_pattern);
            let loaded = if self.loaded && covered {
                self.qp.update(&self.data)
            } else if self.loaded {
                self.qp.load(&self.data, h_pattern, &z, &self.options)?
            } else {
                self.qp.load(&self.data, h_pattern, z0, &self.options)?
            };
            self.loaded = loaded;
            if !loaded {
                return Ok(raw(&z, Status::NumericalFailure, k, None));
            }
            let mut outcome = self.qp.solve(&mut self.data, &self.options);
            if outcome == QpOutcome::Infeasible && s.m_g > 0 && s.m_h == 0 {
                outcome = self.solve_elastic(&z, elastic_penalty)?;
            }
            let solved = match outcome {
                QpOutcome::Solved { accurate: true } => Status::Solved,
                QpOutcome::Solved { accurate: false } => Status::AlmostSolved,
                QpOutcome::Infeasible => return Ok(raw(&z, Status::Infeasible, k, None)),
                QpOutcome::Unconverged => {
                    let x = DVector::from_column_slice(&self.data.x);
                    return Ok(raw(&x, Status::IterationLimit, k, None));
                }
                QpOutcome::Failure if rho < rho_max && s.nonlinear_rows() > 0 => {
                    // Typically an unbounded model (a linear objective along the null space
                    // of the linearised rows): the proximal term bounds it; retry stiffer.
                    // (Not for a convex problem: its one QP is the answer, and an unbounded
                    // one stays a numerical failure.)
                    rho = (rho * RHO_FACTOR)
                        .max(RECOVERY_RHO_FACTOR * rho_start)
                        .min(rho_max);
                    continue;
                }
                QpOutcome::Failure => return Ok(raw(&z, Status::NumericalFailure, k, None)),
            };
            let d = DVector::from_column_slice(&self.data.x) - &z;
            if s.nonlinear_rows() == 0 {
                z += &d;
                return Ok(raw(&z, solved, k, Some(self.multipliers())));
            }
            // Step test (module docs, safeguard).
            let y_max = 1.1 * self.data.y.iter().fold(0.0_f64, |w, v| w.max(v.abs()));
            mu = if self.violation(problem, &z) <= self.settings.feas_tol {
                y_max
            } else {
                y_max.max(0.5 * (mu + y_max))
            };
            let Some((t, full_ratio)) = self.step_length(problem, &z, &d, mu)? else {
                // No step decreases the merit: from a point that violates the constraints,
                // local infeasibility (no direction reduces the violation here), which proves
                // nothing about the nonconvex rows elsewhere; from a feasible one, a
                // breakdown. Either way a numerical failure, never `Infeasible`.
                return Ok(raw(
                    &z,
                    Status::NumericalFailure,
                    k,
                    Some(self.multipliers()),
                ));
            };
            let kkt = if t == 1.0 {
                self.kkt_residual(&d, rho)
            } else {
                f64::INFINITY
            };
            let small_step = t == 1.0
                && rho == 0.0
                && d.amax() <= self.options.step_tol * (&z + &d).amax().max(1.0);
            if full_ratio < ACCEPT_RATIO {
                rho = (rho * RHO_FACTOR).clamp(rho_start, rho_max);
            } else if full_ratio >= GOOD_RATIO && rho > 0.0 {
                rho = if rho <= rho_start {
                    0.0
                } else {
                    rho / RHO_FACTOR
                };
            }
            z += &d * t;
            std::mem::swap(&mut self.current, &mut self.trial);
            let violation = self.violation(problem, &z);
            if violation <= self.settings.feas_tol && (small_step || kkt <= self.settings.opt_tol) {
                return Ok(raw(&z, solved, k, Some(self.multipliers())));
            }
            cut_steps = if t < 1.0 && violation <= self.settings.feas_tol {
                cut_steps + 1
            } else {
                0
            };
            if cut_steps >= CUT_STEP_LIMIT {
                // Feasible, and the line search keeps cutting the model's step: the merit is
                // not smooth along it (module docs, recovery); stop rather than creep.
                return Ok(raw(
                    &z,
                    Status::NumericalFailure,
                    k,
                    Some(self.multipliers()),
                ));
            }
            history.push(violation);
            let window = history
                .len()
                .checked_sub(STALL_WINDOW + 1)
                .map(|i| &history[i..]);
            let stalled = window.is_some_and(|w| {
                w.iter().all(|&v| v > STALL_FLOOR * self.settings.feas_tol)
                    && violation >= (1.0 - STALL_DECREASE) * w[0]
            });
            if stalled {
                // Local infeasibility of the nonlinear rows: not a proof (see above).
                return Ok(raw(
                    &z,
                    Status::NumericalFailure,
                    k,
                    Some(self.multipliers()),
                ));
            }
            // Secant pair of the step for the metric: the rows at z_k are now in `trial`.
            let (y_g, y_h) = self.data.y[s.linear_rows()..].split_at(s.m_g);
            let step = &d * t;
            let y_l =
                self.p_times(problem, &step) + self.trial.jacobian_change(&self.current, y_g, y_h);
            if self.sparse {
                self.metric
                    .update_sparse(&self.p_upper, &step, &y_l, rho_max);
            } else {
                self.metric.update(&self.p_sym, &step, &y_l, rho_max);
            }
        }
        Ok(raw(
            &z,
            Status::IterationLimit,
            budget,
            Some(self.multipliers()),
        ))
    }
}
