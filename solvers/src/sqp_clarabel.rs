//! Backend `sqp-clarabel`: sequential quadratic programming, each QP solved by Clarabel.
//!
//! At an iterate z the step comes from the QP in the new point z⁺ = z + d
//!
//! min ½ z⁺ᵀ H z⁺ + (∇F(z) − H z)ᵀ z⁺
//! s.t. A_eq z⁺ = b_eq,  A_in z⁺ ≤ b_in,  g(z) + ∇g(z)(z⁺ − z) ≥ 0,  h(z) + ∇h(z)(z⁺ − z) = 0,
//!
//! F(z) = ½zᵀPz + qᵀz + f(z), H = P + B, and B approximates the curvature of the nonlinear
//! terms of the Lagrangian (Powell-damped BFGS on H seeded with the exact P, module `bfgs`).
//! B starts at 0 when P is positive definite on the null space of A_eq (every truss step),
//! otherwise at I. No other regularisation is used (Clarabel accepts a semidefinite H), except
//! max(1, ‖H‖)·I, added once, if a QP comes out unbounded.
//!
//! **Phase 0.** (a) Without a nonlinear objective term, the first QP is the convex relaxation
//! min ½zᵀPz + qᵀz s.t. the linear rows. For a linear-only problem it is the problem (one
//! iteration). Otherwise, if its minimiser also satisfies the nonlinear rows and the KKT
//! test, it is a global minimiser and is returned, whatever the start. (b) Otherwise a start
//! that violates the linear rows is projected onto them (min ½‖z − start‖², not counted as an
//! iteration), so every iterate satisfies the linear rows exactly. (c) A nonzero start is
//! replaced by the projected zero vector when that violates the nonlinear rows less, or as
//! little with a lower objective.
//!
//! **Globalisation.** Backtracking Armijo search on the ℓ1 merit φ = F + ρ‖c(z)‖₁, with
//! ρ ≥ 1.5 max|y| and large enough for d to descend on φ. One second-order correction (the
//! QP re-solved with the nonlinear rows evaluated at z + d) counters the Maratos effect. The
//! multipliers are Clarabel's duals z of the QP, in the sign convention of
//! [`truss_opt::Multipliers`].
//!
//! **Infeasibility.** If the linearisation is inconsistent (Clarabel's certificate) or nearly
//! so (multipliers above ρ_e = 1e5·max(1, ‖∇F‖∞)), the nonlinear rows are relaxed by ℓ1
//! elastic slacks costing ρ_e each (a second, separately cached QP). Two things end
//! [`Status::Infeasible`]. First, linear rows that cannot hold: a certificate of a QP on the
//! linear rows, or, if Clarabel fails, a least-squares residual of A_eq z = b_eq. Second, an
//! elastic iteration with positive slacks that stops moving, or whose ℓ1 violation stops
//! falling for 10 iterations. The second case is a local conclusion, as for any SQP.
//!
//! **Convergence.** ‖∇F + A_eqᵀy_eq + A_inᵀy_in − ∇gᵀy_g + ∇hᵀy_h‖∞ ≤ `opt_tol`,
//! complementarity max|y·slack| ≤ `opt_tol` and every constraint within `feas_tol`, all
//! measured from the problem data at the new iterate. Clarabel itself runs to gaps of 1e-11
//! and residuals of 1e-10 (`qp::clarabel_settings`). If the steps vanish first (for three
//! iterations), the result is AlmostSolved when within 1e3·`opt_tol`; that happens at
//! optima on coalescing singular values, where the barrier is not smooth.
//!
//! **Reuse.** The three Clarabel solvers (regular, elastic, linear rows) are kept together
//! with their sparsity patterns. A pattern only grows (the union of every nonzero seen), so on
//! steps of one shape the data are overwritten in place and no setup or symbolic
//! factorisation is repeated. The multipliers of nonlinear equalities are not reported,
//! because [`truss_opt::Multipliers`] has no field for them.

mod bfgs;
mod eval;
mod input;
mod qp;
mod step;
mod workspace;

use nalgebra::DVector;
use truss_opt::{
    Multipliers, NlpProblem, NlpSolver, OptError, RawSolution, Result, SolverSettings, Status,
};

use crate::common::{self, input::Accepts};
use crate::registry::SQP_CLARABEL;
use qp::CachedQp;
use step::{Relaxation, Subproblem};
use workspace::Workspace;

/// Penalty safety factor over the largest multiplier.
const PENALTY_FACTOR: f64 = 1.5;
/// Elastic iterations without a relative 1e-6 fall of the ℓ1 violation before the SQP
/// concludes the constraints are (locally) infeasible.
const STALL_LIMIT: usize = 10;
/// Elastic penalty ρ_e per unit of max(1, ‖∇F‖∞): larger than any multiplier of a
/// well-posed linearisation (truss steps: |y| ≲ 1e2), small enough to keep the merit
/// well scaled.
const ELASTIC_PENALTY: f64 = 1e5;

/// SQP with Clarabel QP subproblems. Keeps the Clarabel solvers, the quasi-Newton matrix and
/// every buffer between calls: on problems of identical shape (the controller's steps) no
/// Clarabel setup is repeated once the sparsity pattern has settled.
pub struct SqpClarabel {
    settings: SolverSettings,
    qp: CachedQp,
    elastic: CachedQp,
    linear: CachedQp,
    ws: Option<Workspace>,
}

impl std::fmt::Debug for SqpClarabel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SqpClarabel")
            .field("settings", &self.settings)
            .field("qp", &self.qp)
            .field("elastic", &self.elastic)
            .field("linear", &self.linear)
            .finish_non_exhaustive()
    }
}

impl SqpClarabel {
    /// With the given settings.
    pub fn new(settings: SolverSettings) -> Self {
        Self {
            settings,
            qp: CachedQp::new(qp::clarabel_settings()),
            elastic: CachedQp::new(qp::clarabel_settings()),
            linear: CachedQp::new(qp::clarabel_settings()),
            ws: None,
        }
    }

    /// Clarabel setups so far (regular, elastic and linear-rows QPs): a measure of
    /// workspace reuse.
    pub fn clarabel_setups(&self) -> [usize; 3] {
        [
            self.qp.setups(),
            self.elastic.setups(),
            self.linear.setups(),
        ]
    }
}

impl SqpClarabel {
    /// Status from the measures at the current point, `fallback` when not converged.
    fn verdict(&self, feas: f64, stat: f64, comp: f64, fallback: Status) -> Status {
        let s = &self.settings;
        if feas <= s.feas_tol && stat <= s.opt_tol && comp <= s.opt_tol {
            Status::Solved
        } else if feas <= s.feas_tol && stat <= 1e3 * s.opt_tol && comp <= 1e3 * s.opt_tol {
            Status::AlmostSolved
        } else {
            fallback
        }
    }

    fn finish(&self, status: Status, iterations: usize, with_duals: bool) -> RawSolution {
        let (z, multipliers) = match &self.ws {
            Some(ws) => (
                ws.cur.z.clone(),
                with_duals.then(|| Multipliers {
                    eq: ws.yqp.eq.clone(),
                    ineq: ws.yqp.ineq.clone(),
                    nonlinear: ws.yqp.g.clone(),
                }),
            ),
            None => (DVector::zeros(0), None),
        };
        RawSolution {
            z,
            status,
            iterations,
            multipliers,
        }
    }

    /// Measures at ws.cur with ws.yqp: (violation, stationarity, complementarity).
    fn measures(&mut self, problem: &dyn NlpProblem) -> (f64, f64, f64) {
        match self.ws.as_mut() {
            Some(ws) => {
                let (stat, comp) = ws.cur.kkt_residuals(problem, &ws.yqp, &mut ws.hs);
                (ws.cur.viol_max, stat, comp)
            }
            None => (f64::INFINITY, f64::INFINITY, f64::INFINITY),
        }
    }

    /// Failure of the linear-only QP, or of both QPs: infeasible when A_eq z = b_eq has no
    /// solution, a numerical failure otherwise.
    fn classify_failure(&self, problem: &dyn NlpProblem) -> Status {
        if input::equalities_inconsistent(problem, self.settings.feas_tol) {
            Status::Infeasible
        } else {
            Status::NumericalFailure
        }
    }
}

impl NlpSolver for SqpClarabel {
    fn name(&self) -> &str {
        SQP_CLARABEL
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        // b_in may hold +∞ (a row that is dropped) or −∞ (a row that cannot hold).
        let accepts = Accepts {
            no_variables: false,
            infinite_b_ineq: true,
        };
        common::input::check(SQP_CLARABEL, problem, start, accepts)?;
        let keep: Vec<usize> = (0..problem.b_ineq().len())
            .filter(|&i| problem.b_ineq()[i] < f64::INFINITY)
            .collect();
        if !matches!(&self.ws, Some(ws) if ws.fits(problem, &keep)) {
            self.ws = Some(Workspace::new(problem, keep));
        }
        let Some(ws) = self.ws.as_mut() else {
            return Err(OptError::Backend {
                backend: SQP_CLARABEL.into(),
                message: "workspace allocation".into(),
            });
        };
        ws.cur.z.copy_from(start);
        if problem.b_ineq().iter().any(|&v| v == f64::NEG_INFINITY) {
            // A row A_in z ≤ −∞ can never hold.
            let _ = ws.cur.evaluate(problem);
            return Ok(self.finish(Status::Infeasible, 0, false));
        }
        if !ws.cur.evaluate(problem) {
            return Ok(self.finish(Status::NumericalFailure, 0, false));
        }
        let lay = ws.lay;
        let linear_only = lay.m_g + lay.m_h == 0 && !problem.has_nonlinear_objective();
        ws.fill_linear_rows(problem);
        // Phase 0a (one QP, counted as an iteration): the convex relaxation without the
        // nonlinear rows; the whole answer for linear-only problems.
        let mut done = 0;
        if !problem.has_nonlinear_objective() {
            done = 1;
            match self.relaxation(problem, linear_only) {
                Relaxation::Answer(status) => {
                    let with_duals = status != Status::Infeasible;
                    return Ok(self.finish(status, 1, with_duals));
                }
                Relaxation::Continue => {}
            }
        }
        let Some(ws) = self.ws.as_mut() else {
            return Ok(self.finish(Status::NumericalFailure, done, false));
        };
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
        if let Err(status) = self.project_onto_linear_rows(problem, false) {
            return Ok(self.finish(status, done, false));
        }
        if start.iter().any(|&v| v != 0.0) {
            self.prefer_zero_start(problem);
        }

        let (feas_tol, max_iter) = (self.settings.feas_tol, self.settings.max_iter);
        let mut rho: f64 = 0.0;
        let mut rho_e: f64 = 0.0;
        let mut have_duals = false;
        let mut reset_done = false;
        let mut regularised = false;
        let mut tiny_steps = 0;
        // Elastic stall detection: the best ℓ1 violation so far and the iterations since it
        // last fell by a relative 1e-6.
        let mut best_viol = f64::INFINITY;
        let mut stalled = 0;
        for it in done + 1..=max_iter {
            if let Some(ws) = self.ws.as_ref() {
                rho_e = rho_e.max(ELASTIC_PENALTY * ws.cur.grad.amax().max(1.0));
            }
            let elastic = match self.subproblem(problem, rho_e) {
                Subproblem::Step { elastic } => elastic,
                Subproblem::Infeasible => return Ok(self.finish(Status::Infeasible, it, false)),
                Subproblem::Failed => {
                    let status = self.classify_failure(problem);
                    return Ok(self.finish(status, it, have_duals));
                }
                Subproblem::Unbounded => {
                    if regularised {
                        return Ok(self.finish(Status::NumericalFailure, it, have_duals));
                    }
                    // An unbounded model: add curvature once and retry.
                    regularised = true;
                    if let Some(ws) = self.ws.as_mut() {
                        let shift = ws.h.amax().max(1.0);
                        for i in 0..lay.n {
                            ws.h[(i, i)] += shift;
                        }
                        ws.h0.copy_from(&ws.h);
                    }
                    continue;
                }
            };
            have_duals = true;
            let Some(ws) = self.ws.as_mut() else { break };
            ws.d.copy_from(&ws.zqp);
            ws.d -= &ws.cur.z;
            // Penalty: ρ ≥ 1.5 max|y| and large enough for d to descend on the merit
            // (Nocedal & Wright 18.36 with σ = ½).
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
            rho = rho.max(need);
            let d_norm = ws.d.amax();
            let z_norm = ws.cur.z.amax();
            if !self.line_search(problem, rho, elastic) {
                let Some(ws) = self.ws.as_mut() else { break };
                if !reset_done && ws.h != ws.h0 {
                    // The quasi-Newton model misled the step: restart it once.
                    reset_done = true;
                    ws.h.copy_from(&ws.h0);
                    continue;
                }
                let (feas, stat, comp) = self.measures(problem);
                let status = self.verdict(feas, stat, comp, Status::NumericalFailure);
                return Ok(self.finish(status, it, true));
            }
            let Some(ws) = self.ws.as_mut() else { break };
            // Quasi-Newton update with s = z⁺ − z and y = ∇ₗ(z⁺) − ∇ₗ(z) at the new duals.
            ws.cur
                .nonlinear_lagrangian_gradient(&ws.yqp, &mut ws.gl_cur);
            ws.trial
                .nonlinear_lagrangian_gradient(&ws.yqp, &mut ws.gl_new);
            ws.gl_new -= &ws.gl_cur;
            ws.d.copy_from(&ws.trial.z);
            ws.d -= &ws.cur.z;
            let s_norm = ws.d.amax();
            bfgs::damped_bfgs_update(&mut ws.h, &ws.d, &ws.gl_new, &mut ws.hs);
            std::mem::swap(&mut ws.cur, &mut ws.trial);
            let (feas, stat, comp) = self.measures(problem);
            if self.verdict(feas, stat, comp, Status::IterationLimit) == Status::Solved {
                return Ok(self.finish(Status::Solved, it, true));
            }
            let negligible = 1e-9 * (1.0 + z_norm);
            let viol = self.ws.as_ref().map_or(f64::INFINITY, |ws| ws.cur.viol_l1);
            if viol < best_viol * (1.0 - 1e-6) {
                best_viol = viol;
                stalled = 0;
            } else if elastic {
                stalled += 1;
            }
            if elastic && feas > feas_tol && stalled >= STALL_LIMIT {
                // The slacks stay positive and the violation no longer falls.
                return Ok(self.finish(Status::Infeasible, it, false));
            }
            if elastic && feas > feas_tol && s_norm <= negligible {
                // The elastic iteration no longer moves while its slacks stay positive: a
                // stationary point of the ℓ1 violation (after one restart of the model).
                if !reset_done && d_norm > negligible {
                    reset_done = true;
                    if let Some(ws) = self.ws.as_mut() {
                        ws.h.copy_from(&ws.h0);
                    }
                    continue;
                }
                return Ok(self.finish(Status::Infeasible, it, false));
            }
            // A vanishing QP step, or a step the line search shrinks to nothing: converged as
            // far as the QPs and the merit resolve.
            if d_norm <= negligible || s_norm <= negligible {
                tiny_steps += 1;
                if tiny_steps >= 3 {
                    let status = self.verdict(feas, stat, comp, Status::NumericalFailure);
                    return Ok(self.finish(status, it, true));
                }
            } else {
                tiny_steps = 0;
            }
        }
        Ok(self.finish(Status::IterationLimit, max_iter, have_duals))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use truss_opt::{GenericNlp, KktOracle, Problem, StepInput};

    fn solver() -> SqpClarabel {
        SqpClarabel::new(SolverSettings::default())
    }

    fn v(x: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(x)
    }

    /// The paper's step at the testbed's nominal pose, target velocity (0.02, 0.01) m/s.
    fn nominal_step(truss: &truss_model::Truss, failed: Vec<usize>, barrier: bool) -> Problem<'_> {
        let mut problem = Problem::paper(truss, failed);
        if !barrier {
            problem.remove("barrier");
        }
        let input = StepInput::new(truss.nominal_pose().clone(), v(&[0.02, 0.01]));
        assert!(problem.set_state(&input).is_ok());
        problem
    }

    #[test]
    fn equality_only_truss_step_matches_the_kkt_oracle() {
        let truss = truss_model::testbed_2d();
        let problem = nominal_step(&truss, vec![0], false);
        let ours = solver().solve(&problem, None).expect("solve");
        let exact = KktOracle::new().solve(&problem, None).expect("oracle");
        assert_eq!(ours.status, Status::Solved);
        assert_eq!(exact.status, Status::Solved);
        // Linear-only: the first QP is the problem.
        assert_eq!(ours.iterations, 1);
        // 1e-6 (the brief's bound): Clarabel is asked for residuals of 1e-10 and P is
        // well conditioned on the null space at the nominal pose, so z errors are ~1e-9.
        let dz = (&ours.z - &exact.z).amax();
        assert!(dz <= 1e-6, "z differs by {dz:e}");
        let rel = (ours.objective - exact.objective).abs() / exact.objective.abs().max(1e-12);
        assert!(
            rel <= 1e-6,
            "objective {} vs {}",
            ours.objective,
            exact.objective
        );
        // Multipliers agree with the oracle's (sign convention of solution.rs).
        let (ym, ye) = (
            ours.multipliers.expect("duals"),
            exact.multipliers.expect("duals"),
        );
        assert!((&ym.eq - &ye.eq).amax() <= 1e-6, "{} vs {}", ym.eq, ye.eq);
    }

    #[test]
    fn barrier_holds_on_a_sweep_that_reaches_the_rigidity_boundary() {
        // Drive the target of the testbed along +x at 0.05 m/s with Euler updates
        // x ← x + Δt ẋ, warm-starting from the previous ẋ, until the barrier has been active
        // for five steps (σ_crit falls from 0.76 at the nominal pose to 0.17 at step 55, where
        // the barrier first binds).
        let truss = truss_model::testbed_2d();
        let mut s = solver();
        let mut x = truss.nominal_pose().clone();
        let mut warm: Option<DVector<f64>> = None;
        let mut active_steps = 0;
        for step in 0..120 {
            let mut problem = Problem::paper(&truss, vec![]);
            let input = StepInput::new(x.clone(), v(&[0.05, 0.0]));
            assert!(problem.set_state(&input).is_ok());
            let sol = s.solve(&problem, warm.as_ref()).expect("solve");
            assert_eq!(sol.status, Status::Solved, "step {step}");
            // The framework's own σ recomputation (verify_tol = 1e-6).
            assert!(sol.violation_of("barrier").unwrap_or(f64::INFINITY) <= 1e-6);
            // DTCBF recomputed here: h(x⁺) ≥ (1 − α) h(x_k) − 1e-6 with α = 0.2, σ_min = 0.05.
            let h_now = truss.sigma_crit(&x).expect("σ") - 0.05;
            let x_next = &x + &sol.xdot * 0.5;
            let h_next = truss.sigma_crit(&x_next).expect("σ") - 0.05;
            assert!(
                h_next >= 0.8 * h_now - 1e-6,
                "step {step}: {h_next} < 0.8·{h_now}"
            );
            let y = sol.multipliers.as_ref().map_or(0.0, |m| m.nonlinear.amax());
            if y > 1e-3 {
                // Active: the bound holds with equality (to the feasibility tolerance).
                assert!((h_next - 0.8 * h_now).abs() <= 1e-6, "step {step}");
                active_steps += 1;
                if active_steps == 5 {
                    return;
                }
            }
            x = x_next;
            warm = Some(sol.z.clone());
        }
        panic!("the barrier never became active ({active_steps} active steps)");
    }

    #[test]
    fn five_broken_rollers_are_infeasible() {
        let truss = truss_model::testbed_2d();
        let problem = nominal_step(&truss, vec![0, 1, 2, 3, 4], true);
        let sol = solver().solve(&problem, None).expect("solve");
        assert_eq!(sol.status, Status::Infeasible);
        let problem = nominal_step(&truss, vec![0, 1, 2, 3, 4], false);
        let sol = solver().solve(&problem, None).expect("solve");
        assert_eq!(sol.status, Status::Infeasible);
    }

    #[test]
    fn hs21_linear_problem_in_one_qp() {
        // min 0.01x₁² + x₂² − 100 s.t. 10x₁ − x₂ ≥ 10, 2 ≤ x₁ ≤ 50, −50 ≤ x₂ ≤ 50.
        let p = DMatrix::from_diagonal(&v(&[0.02, 2.0]));
        let nlp = GenericNlp::new(2)
            .quadratic(p, DVector::zeros(2))
            .and_then(|g| g.inequalities(DMatrix::from_row_slice(1, 2, &[-10.0, 1.0]), v(&[-10.0])))
            .and_then(|g| g.bounds(&[2.0, -50.0], &[50.0, 50.0]))
            .expect("hs21");
        let (raw, viol) = solver()
            .solve_generic(&nlp, &v(&[-1.0, -1.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert_eq!(raw.iterations, 1);
        assert!(viol <= 1e-7);
        let f = nlp.total_objective(&raw.z).expect("f") - 100.0;
        // Objective to 1e-8 absolute (Clarabel's gap tolerance is 1e-11), x to 1e-6.
        assert!((f + 99.96).abs() < 1e-8, "{f}");
        assert!((&raw.z - v(&[2.0, 0.0])).amax() < 1e-6, "{}", raw.z);
    }

    #[test]
    fn hs35_quadratic_problem() {
        let p = DMatrix::from_row_slice(3, 3, &[4.0, 2.0, 2.0, 2.0, 4.0, 0.0, 2.0, 0.0, 2.0]);
        let nlp = GenericNlp::new(3)
            .quadratic(p, v(&[-8.0, -6.0, -4.0]))
            .and_then(|g| {
                g.inequalities(DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]), v(&[3.0]))
            })
            .and_then(|g| g.bounds(&[0.0; 3], &[f64::INFINITY; 3]))
            .expect("hs35");
        let (raw, viol) = solver()
            .solve_generic(&nlp, &v(&[0.5, 0.5, 0.5]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert_eq!(raw.iterations, 1);
        assert!(viol <= 1e-7);
        let f = nlp.total_objective(&raw.z).expect("f") + 9.0;
        assert!((f - 1.0 / 9.0).abs() < 1e-8, "{f}");
        assert!((&raw.z - v(&[4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0])).amax() < 1e-6);
    }

    fn hs71() -> GenericNlp {
        GenericNlp::new(4)
            .bounds(&[1.0; 4], &[5.0; 4])
            .expect("bounds")
            .nonlinear_objective_fn(Box::new(|x, grad| {
                let s = x[0] + x[1] + x[2];
                grad[0] = x[3] * s + x[0] * x[3];
                grad[1] = x[0] * x[3];
                grad[2] = x[0] * x[3] + 1.0;
                grad[3] = x[0] * s;
                x[0] * x[3] * s + x[2]
            }))
            .nonlinear_inequalities(
                1,
                Box::new(|x, g, jac| {
                    g[0] = x[0] * x[1] * x[2] * x[3] - 25.0;
                    jac[(0, 0)] = x[1] * x[2] * x[3];
                    jac[(0, 1)] = x[0] * x[2] * x[3];
                    jac[(0, 2)] = x[0] * x[1] * x[3];
                    jac[(0, 3)] = x[0] * x[1] * x[2];
                }),
            )
            .nonlinear_equalities(
                1,
                Box::new(|x, h, jac| {
                    h[0] = x.norm_squared() - 40.0;
                    for i in 0..4 {
                        jac[(0, i)] = 2.0 * x[i];
                    }
                }),
            )
    }

    #[test]
    fn hs71_nonlinear_problem() {
        let nlp = hs71();
        let (raw, viol) = solver()
            .solve_generic(&nlp, &v(&[1.0, 5.0, 5.0, 1.0]))
            .expect("solve");
        assert_eq!(
            raw.status,
            Status::Solved,
            "after {} iterations",
            raw.iterations
        );
        assert!(viol <= 1e-7);
        let f = nlp.total_objective(&raw.z).expect("f");
        // Reference values to 8 digits (HS collection): f to 1e-6, x to 1e-5.
        assert!((f - 17.0140173).abs() < 1e-6, "{f}");
        let x_ref = v(&[1.0, 4.7429994, 3.8211503, 1.3794082]);
        assert!((&raw.z - x_ref).amax() < 1e-5, "{}", raw.z);
        assert!(
            raw.iterations > 1 && raw.iterations < 30,
            "{}",
            raw.iterations
        );
    }

    #[test]
    fn nan_from_a_callback_is_a_numerical_failure() {
        let nlp = GenericNlp::new(2).nonlinear_inequalities(
            1,
            Box::new(|_, g, _| {
                g[0] = f64::NAN;
            }),
        );
        let (raw, _) = solver()
            .solve_generic(&nlp, &v(&[0.0, 0.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::NumericalFailure);
        assert_eq!(raw.z.len(), 2);
    }

    #[test]
    fn warm_and_cold_starts_agree_and_the_setup_is_reused() {
        let truss = truss_model::testbed_2d();
        let problem = nominal_step(&truss, vec![0], true);
        let mut s = solver();
        let cold = s.solve(&problem, None).expect("cold");
        let setups = s.clarabel_setups();
        let warm = s.solve(&problem, Some(&cold.z)).expect("warm");
        assert_eq!(cold.status, Status::Solved);
        assert_eq!(warm.status, Status::Solved);
        // Same problem, same pattern: no new Clarabel setup.
        assert_eq!(s.clarabel_setups(), setups);
        assert!((&cold.z - &warm.z).amax() <= 1e-6);
        let rel = (cold.objective - warm.objective).abs() / cold.objective.abs();
        assert!(rel <= 1e-6);
    }

    #[test]
    fn unconstrained_rosenbrock_converges() {
        // No rows at all (Clarabel with an empty A); P = 0, so B₀ = I.
        let nlp = GenericNlp::new(2).nonlinear_objective_fn(Box::new(|x, g| {
            g[0] = -2.0 * (1.0 - x[0]) - 400.0 * x[0] * (x[1] - x[0] * x[0]);
            g[1] = 200.0 * (x[1] - x[0] * x[0]);
            (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2)
        }));
        let (raw, _) = solver()
            .solve_generic(&nlp, &v(&[-1.2, 1.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        // ‖∇f‖∞ ≤ 1e-7 near (1, 1), where ∇²f has eigenvalues ≥ 0.4: |x − x*| ≲ 3e-7.
        assert!((&raw.z - v(&[1.0, 1.0])).amax() < 1e-6, "{}", raw.z);
    }

    #[test]
    fn infinite_bounds_are_dropped_and_minus_infinity_is_infeasible() {
        let p = DMatrix::identity(1, 1);
        let a = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        let nlp = GenericNlp::new(1)
            .quadratic(p.clone(), v(&[-1.0]))
            .and_then(|g| g.inequalities(a.clone(), v(&[f64::INFINITY, 0.5])))
            .expect("nlp");
        let (raw, _) = solver().solve_generic(&nlp, &v(&[0.0])).expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!((raw.z[0] - 1.0).abs() < 1e-8);
        let bad = GenericNlp::new(1)
            .quadratic(p, v(&[-1.0]))
            .and_then(|g| g.inequalities(a, v(&[f64::NEG_INFINITY, 0.5])))
            .expect("nlp");
        let (raw, _) = solver().solve_generic(&bad, &v(&[0.0])).expect("solve");
        assert_eq!(raw.status, Status::Infeasible);
    }

    #[test]
    fn inconsistent_inequalities_and_an_unbounded_lp_are_not_solved() {
        // x ≤ −1 and x ≥ 1: Clarabel's certificate on the only QP.
        let nlp = GenericNlp::new(1)
            .quadratic(DMatrix::identity(1, 1), v(&[0.0]))
            .and_then(|g| {
                g.inequalities(
                    DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
                    v(&[-1.0, -1.0]),
                )
            })
            .expect("nlp");
        let (raw, _) = solver().solve_generic(&nlp, &v(&[0.0])).expect("solve");
        assert_eq!(raw.status, Status::Infeasible);
        // min x s.t. x ≤ 1: unbounded below, which no status names; never Solved.
        let lp = GenericNlp::new(1)
            .quadratic(DMatrix::zeros(1, 1), v(&[1.0]))
            .and_then(|g| g.inequalities(DMatrix::from_row_slice(1, 1, &[1.0]), v(&[1.0])))
            .expect("lp");
        let (raw, _) = solver().solve_generic(&lp, &v(&[0.0])).expect("solve");
        assert_eq!(raw.status, Status::NumericalFailure);
    }

    #[test]
    fn nonlinear_rows_that_cannot_hold_with_the_linear_ones_are_infeasible() {
        // x² + y² ≤ 1 and x ≥ 2: the elastic QP keeps a positive slack at (2, 0).
        let nlp = GenericNlp::new(2)
            .quadratic(DMatrix::identity(2, 2), DVector::zeros(2))
            .and_then(|g| g.inequalities(DMatrix::from_row_slice(1, 2, &[-1.0, 0.0]), v(&[-2.0])))
            .expect("nlp")
            .nonlinear_inequalities(
                1,
                Box::new(|x, g, j| {
                    g[0] = 1.0 - x.norm_squared();
                    j[(0, 0)] = -2.0 * x[0];
                    j[(0, 1)] = -2.0 * x[1];
                }),
            );
        let (raw, _) = solver()
            .solve_generic(&nlp, &v(&[0.0, 0.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::Infeasible);
    }

    #[test]
    fn active_nonlinear_inequality_and_equality() {
        // min (x − 2)² + (y − 1)² s.t. x² + y² ≤ 1: x* = (2, 1)/√5, y_g = √5 − 1 (from
        // 2(x − c) = −2λx at the boundary), and min x + y s.t. x² + y² = 2: (−1, −1).
        let disc = GenericNlp::new(2)
            .quadratic(DMatrix::identity(2, 2) * 2.0, v(&[-4.0, -2.0]))
            .expect("disc")
            .nonlinear_inequalities(
                1,
                Box::new(|x, g, j| {
                    g[0] = 1.0 - x.norm_squared();
                    j[(0, 0)] = -2.0 * x[0];
                    j[(0, 1)] = -2.0 * x[1];
                }),
            );
        let (raw, _) = solver()
            .solve_generic(&disc, &v(&[0.0, 0.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        let r5 = 5f64.sqrt();
        assert!(
            (&raw.z - v(&[2.0 / r5, 1.0 / r5])).amax() < 1e-7,
            "{}",
            raw.z
        );
        let y = raw.multipliers.expect("duals").nonlinear[0];
        assert!((y - (r5 - 1.0)).abs() < 1e-6, "{y}");
        let circle = GenericNlp::new(2)
            .quadratic(DMatrix::zeros(2, 2), v(&[1.0, 1.0]))
            .expect("circle")
            .nonlinear_equalities(
                1,
                Box::new(|x, h, j| {
                    h[0] = x.norm_squared() - 2.0;
                    j[(0, 0)] = 2.0 * x[0];
                    j[(0, 1)] = 2.0 * x[1];
                }),
            );
        let (raw, _) = solver()
            .solve_generic(&circle, &v(&[0.5, -0.2]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!((&raw.z - v(&[-1.0, -1.0])).amax() < 1e-6, "{}", raw.z);
    }

    /// Regression: an octahedron step with rollers 3 and 6 broken whose motion needs
    /// |ẋ| ≈ 2.4 m/s; no ẋ satisfying the linear rows keeps σ_crit(x⁺) ≥ 0.789 (a random
    /// search over the 3-dimensional feasible affine set found at most 0.536). The QP
    /// multipliers grew without bound (|y| → 1e19) and the SQP hit the iteration cap; the
    /// elastic switch on large multipliers and the stall rule end it as Infeasible with the
    /// linear rows holding.
    #[test]
    fn a_barrier_that_cannot_hold_is_infeasible_not_an_iteration_limit() {
        let truss = truss_model::octahedron_3d();
        let x = v(&[
            0.0,
            0.0,
            0.1,
            0.9737214253132929,
            0.0,
            0.1,
            0.5433666783988896,
            0.866312113576324,
            0.1,
            0.48241520954121614,
            -0.31542465122164737,
            0.9306081823523678,
            -0.00877803828993607,
            0.5980632577867895,
            0.8811823551405452,
            0.9677919397186158,
            0.5348708756780649,
            0.9630730263847714,
        ]);
        let velocity = v(&[
            0.004939210213487363,
            -0.000195989072684697,
            -0.016524614069693373,
        ]);
        let mut problem = Problem::paper(&truss, vec![2, 5]);
        assert!(problem.set_state(&StepInput::new(x, velocity)).is_ok());
        let sol = solver().solve(&problem, None).expect("solve");
        assert_eq!(sol.status, Status::Infeasible);
        for piece in ["motion", "rigid-body", "loop-closure", "broken-rollers"] {
            assert!(
                sol.violation_of(piece).unwrap_or(f64::INFINITY) <= 1e-7,
                "{piece}"
            );
        }
    }

    #[test]
    fn an_overshooting_step_is_cut_by_the_merit_line_search() {
        // min cosh(x) from x = 10 with B₀ = I: the first QP step is −sinh(10) ≈ −1.1e4, where
        // cosh overflows; full steps never settle, Armijo backtracking does.
        let nlp = GenericNlp::new(1).nonlinear_objective_fn(Box::new(|x, g| {
            g[0] = x[0].sinh();
            x[0].cosh()
        }));
        let (raw, _) = solver().solve_generic(&nlp, &v(&[10.0])).expect("solve");
        assert_eq!(raw.status, Status::Solved);
        // |sinh x| ≤ 1e-7 at the end: |x| ≤ 1e-7.
        assert!(raw.z[0].abs() <= 1e-7, "{}", raw.z[0]);
    }
}
