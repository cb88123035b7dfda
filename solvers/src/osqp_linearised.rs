//! Backend `osqp-linearised`: the nonlinear constraints linearised, each convex QP solved by
//! OSQP (ADMM), re-linearised until the nonlinear constraints hold.
//!
//! # Method
//!
//! **Relaxation first.** With nonlinear rows present, the first QP drops them (their bounds
//! infinite). If its optimum satisfies them to `feas_tol`, it is the NLP's *global* optimum (the
//! relaxation's feasible set contains the NLP's) and is returned after one QP: the common case
//! of an inactive barrier, whatever the nonconvexity elsewhere.
//!
//! **Starts.** Otherwise the problem is nonconvex (the barrier) and has several local optima; a
//! warm start from the previous step's z can reach a different one than z = 0. The iteration
//! therefore runs from z_0 = 0, the documented default start (docs/conventions.md §6), and from `start` only when that run does not
//! solve (within the `max_iter` QPs left), as nlopt-slsqp and sqp-clarabel do: the command is a
//! function of the state, so warm and cold solves agree; `start` still warm-starts OSQP.
//! Problems without nonlinear rows are convex: one QP, warm-started from `start`.
//!
//! **Linearisation.** At iterate z_k the NLP
//! min F(z) = ½zᵀPz + qᵀz s.t. A_eq z = b_eq, A_in z ≤ b_in, g(z) ≥ 0, h(z) = 0 is replaced by
//! the convex QP in z (d = z − z_k)
//!
//! ```text
//! min ½zᵀPz + qᵀz + ½dᵀ(W_k + ρ_k I)d   s.t.  A_eq z = b_eq,  A_in z ≤ b_in,
//!                                           g(z_k) + J_g(z_k) d ≥ 0,  h(z_k) + J_h(z_k) d = 0,
//! ```
//!
//! handed to OSQP as l ≤ A z ≤ u with the rows stacked [A_eq; A_in; J_g; J_h]. Nonlinear
//! equalities h are linearised exactly like g. A nonlinear objective term f is refused
//! ([`truss_opt::OptError::Unsupported`]).
//!
//! **Proximal metric W_k.** The linearisation drops the curvature of g. Near the rigidity
//! boundary that curvature dominates: P = 2RᵀR is smallest exactly along the critical singular
//! direction, so the plain iteration (W = 0) overshoots along the curved constraint and zigzags
//! (on a testbed sweep it hit the 100-QP cap). W_k models the dropped term Σ_j y_j ∇²c_j
//! (y: the QP's multipliers): H_k = P + W_k is updated after every accepted step s by Powell's
//! damped BFGS formula with y_L = P s + (J(z + s) − J(z))ᵀy, starting from W_0 = 0
//! (`model::CurvatureMetric`). It costs no extra evaluations, keeps H positive semidefinite (a
//! convex QP), and gives superlinear convergence. (A first version estimated W by forward
//! differences on the null space of A_eq, clipped to its convex part: faster per iteration on
//! the testbed but r = dim null(A_eq) evaluations per QP — 60 on strip-31, 16 s a step — and
//! its clipping biased the model, so that strip-31 took 63 QPs; damped BFGS takes 21.) The
//! proximal terms vanish at a fixed point, so they change the path, not the solution.
//!
//! **Safeguard: ℓ1-merit line search with a Levenberg–Marquardt weight ρ.** With
//! φ = F + μV (V the sum of all constraint violations; μ = 1.1‖y‖∞ at a feasible z_k, else by
//! Powell's rule μ_k = max(1.1‖y‖∞, ½(μ_{k−1} + 1.1‖y‖∞))) the full step is accepted when its
//! actual merit decrease is at least 0.1 of the model's,
//! pred = μV(z_k) − ∇F(z_k)ᵀd − ½dᵀ(P + W_k)d, or when it is no worse in both F and the worst
//! violation (violation allowed up to `feas_tol`): near the solution the O(‖d‖²) violation the
//! curvature adds would otherwise reject good steps (the Maratos effect). Otherwise the step is
//! halved until the Armijo condition φ(z_k + td) ≤ φ(z_k) + 10⁻⁴·t·(∇Fᵀd − μV) holds (at most
//! 30 halvings) and ρ is raised tenfold (from ρ₀ = 1e-3·max|P_ii| to at most ρ_max = 10⁶ρ₀);
//! a full step with ratio ≥ 0.75 lowers it tenfold (to 0 below ρ₀).
//!
//! **Elastic mode.** A linearisation can be inconsistent although the NLP is feasible (the
//! model is local). When OSQP reports the QP primal infeasible and there are g rows (and no h
//! rows), the step comes from the elastic QP instead: one slack s_j ≥ 0 per g row,
//! g(z_k) + J_g d + s ≥ 0, cost + 10³·max(1, ‖∇F(z_0)‖∞)·Σs, in a second cached workspace.
//!
//! **Convergence.** A full step is accepted, every row (linear and nonlinear) holds to
//! `feas_tol`, and the NLP's KKT residual at z_{k+1} is below `opt_tol`. The QP's stationarity
//! is exact for the model at z_k, so that residual is ‖(J(z_{k+1}) − J(z_k))ᵀy − (W_k + ρ_k I)d‖∞
//! together with the complementarity max_j |y_j c_j(z_{k+1})|; or, with ρ = 0, the step is
//! small (‖d‖∞ ≤ `step_tol`·max(1, ‖z‖∞)). Without nonlinear rows one QP is the answer.
//!
//! **QP accuracy.** OSQP runs at eps 1e-6 with polishing, which solves the KKT system of the
//! active set ADMM has identified exactly; the result is checked independently (primal, scaled
//! dual and complementarity residuals ≤ 1e-9, `qp::QpData::error`) and, if it fails, re-solved
//! from there at eps 1e-9 (`eps_refine`).
//!
//! **Status mapping.** [`Status::Solved`]: converged (or the relaxation was feasible), the last
//! QP Solved and checked. [`Status::AlmostSolved`]: the same with the last QP SolvedInaccurate
//! or failing the check. [`Status::Infeasible`]: inconsistent linear equalities (least-squares
//! residual of A_eq z = b_eq by SVD, before any QP); OSQP PrimalInfeasible(Inaccurate) on the
//! relaxation or on a QP without an elastic form (inconsistent linear rows, or h rows); or a
//! concluded local infeasibility — the violation, above 1e3·`feas_tol`, fell by less than 1 %
//! over 10 accepted steps, or no step length decreases the merit from a point that violates the
//! constraints. [`Status::IterationLimit`]: `max_iter` QPs, or OSQP MaxIterationsReached /
//! TimeLimitReached on one QP. [`Status::NumericalFailure`]: OSQP DualInfeasible (unbounded
//! QP) or NonConvex, NaN from a callback or from OSQP, a failed line search at a feasible
//! point, or a panic inside the osqp wrapper (it panics on C error codes; caught).
//!
//! **Reuse.** The OSQP workspace is kept between calls and updated in place (P, q, A, l, u)
//! while the shape (n and the row counts) is unchanged and the stored sparsity pattern covers
//! the new data; the pattern only grows (union); H is stored dense when there are nonlinear
//! rows, and so are those rows, so the iterations never change it. The primal is warm-started
//! from `start`, the dual from the previous call's final y.
//!
//! **Multipliers.** OSQP's y of the last QP (KKT Hx + c + Aᵀy = 0) mapped to the convention of
//! [`truss_opt::Multipliers`]: y_eq = y, y_in = max(y, 0), y_g = max(−y, 0); the multipliers
//! of h are not reported (the struct has no field for them).

mod iteration;
mod model;
mod qp;

use nalgebra::{DMatrix, DVector};
use truss_opt::{NlpProblem, NlpSolver, RawSolution, Result, SolverSettings, Status};

use crate::registry::OSQP_LINEARISED;
use iteration::{raw, Relaxation};
use model::{equalities_consistent, CurvatureMetric, NonlinearEval};
use qp::{QpData, QpWorkspace, Shape};

/// Settings specific to this backend (the common ones are [`SolverSettings`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OsqpLinearisedOptions {
    /// OSQP's `eps_abs` = `eps_rel` of the first solve of each QP, whose polished solution is
    /// exact when ADMM has identified the active set. Default 1e-6.
    pub eps: f64,
    /// OSQP's `eps_abs` = `eps_rel` of the second solve, when the first failed the independent
    /// check. Default 1e-9, far below `feas_tol`, so that the 1e-6 verification and the 1e-6
    /// objective agreement hold although ADMM is first-order.
    pub eps_refine: f64,
    /// Tolerance of the independent check of a QP solution (primal, scaled dual and
    /// complementarity residuals). Default 1e-9.
    pub qp_tol: f64,
    /// OSQP's infeasibility tolerances `eps_prim_inf` = `eps_dual_inf`. Default 1e-6.
    pub eps_inf: f64,
    /// ADMM iteration cap of one OSQP solve. Default 50 000.
    pub admm_max_iter: u32,
    /// Relative step length below which the unweighted (ρ = 0) iteration has converged.
    /// Default 1e-9.
    pub step_tol: f64,
}

impl Default for OsqpLinearisedOptions {
    fn default() -> Self {
        Self {
            eps: 1e-6,
            eps_refine: 1e-9,
            qp_tol: 1e-9,
            eps_inf: 1e-6,
            admm_max_iter: 50_000,
            step_tol: 1e-9,
        }
    }
}

/// Sequential linearisation of g and h with OSQP QP subproblems (module docs: the method).
#[derive(Debug)]
pub struct OsqpLinearised {
    settings: SolverSettings,
    options: OsqpLinearisedOptions,
    qp: QpWorkspace,
    data: QpData,
    /// The elastic QP's workspace and data (used when a linearisation is inconsistent).
    elastic_qp: QpWorkspace,
    elastic_data: QpData,
    /// Symmetrised P.
    p_sym: DMatrix<f64>,
    /// Proximal metric W_k.
    metric: CurvatureMetric,
    /// Whether the OSQP workspace holds this call's QP (then it is updated, not loaded).
    loaded: bool,
    /// Nonlinear rows at z_k and at the trial point.
    current: NonlinearEval,
    trial: NonlinearEval,
}

impl OsqpLinearised {
    /// With the given common settings and default [`OsqpLinearisedOptions`].
    pub fn new(settings: SolverSettings) -> Self {
        Self::with_options(settings, OsqpLinearisedOptions::default())
    }

    /// With the given common and backend settings.
    pub fn with_options(settings: SolverSettings, options: OsqpLinearisedOptions) -> Self {
        Self {
            settings,
            options,
            qp: QpWorkspace::default(),
            data: QpData::default(),
            elastic_qp: QpWorkspace::default(),
            elastic_data: QpData::default(),
            p_sym: DMatrix::zeros(0, 0),
            metric: CurvatureMetric::default(),
            loaded: false,
            current: NonlinearEval::default(),
            trial: NonlinearEval::default(),
        }
    }

    /// The backend settings in force.
    pub fn options(&self) -> &OsqpLinearisedOptions {
        &self.options
    }

    /// ADMM iterations summed over the OSQP solves of the last call (the reported
    /// `iterations` count QPs).
    pub fn last_admm_iterations(&self) -> usize {
        self.qp.admm_iterations
    }

    /// How many OSQP workspaces have been set up (every other QP was an in-place update).
    pub fn setups(&self) -> usize {
        self.qp.setups
    }

    fn resize(&mut self, problem: &dyn NlpProblem, s: Shape) {
        self.data.resize(s);
        self.data.load_linear(problem);
        self.current.resize(s);
        self.trial.resize(s);
        let p = problem.p();
        self.p_sym = (p + p.transpose()) * 0.5;
        self.metric.reset(s.n);
    }
}

impl NlpSolver for OsqpLinearised {
    fn name(&self) -> &str {
        OSQP_LINEARISED
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        let s = self.validate(problem, start)?;
        self.qp.admm_iterations = 0;
        self.loaded = false;
        if s.n == 0 {
            return Ok(raw(start, Status::Solved, 0, None));
        }
        if !equalities_consistent(problem, self.settings.feas_tol) {
            return Ok(raw(start, Status::Infeasible, 0, None));
        }
        self.resize(problem, s);
        if s.nonlinear_rows() == 0 {
            return self.iterate(problem, start, self.settings.max_iter);
        }
        if self.settings.max_iter == 0 {
            return Ok(raw(start, Status::IterationLimit, 0, None));
        }
        match self.solve_relaxation(problem, start)? {
            Relaxation::Optimal(status) => {
                let x = DVector::from_column_slice(&self.data.x);
                return Ok(raw(&x, status, 1, Some(self.multipliers())));
            }
            Relaxation::Infeasible => return Ok(raw(start, Status::Infeasible, 1, None)),
            Relaxation::Violates | Relaxation::Unavailable => {}
        }
        // Nonconvex: iterate from z = 0 (module docs, starts), from `start` only if that fails.
        let budget = self.settings.max_iter - 1;
        let zero = DVector::zeros(s.n);
        let mut result = self.iterate(problem, &zero, budget)?;
        let used = result.iterations;
        if !result.status.is_solved() && start != &zero && used < budget {
            let retry = self.iterate(problem, start, budget - used)?;
            if retry.status.is_solved() {
                result = RawSolution {
                    iterations: used + retry.iterations,
                    ..retry
                };
            } else {
                result.iterations += retry.iterations;
            }
        }
        result.iterations += 1;
        Ok(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use truss_model::{octahedron_3d, testbed_2d, Truss};
    use truss_opt::{GenericNlp, KktOracle, Multipliers, OptError, Problem, Solution, StepInput};

    /// The paper's defaults (docs/conventions.md §2).
    const ALPHA: f64 = 0.2;
    const SIGMA_MIN: f64 = 0.05;
    const DT: f64 = 0.5;

    fn backend() -> OsqpLinearised {
        OsqpLinearised::new(SolverSettings::default())
    }

    fn v2(x: f64, y: f64) -> DVector<f64> {
        DVector::from_vec(vec![x, y])
    }

    fn paper_at<'a>(
        t: &'a Truss,
        x: &DVector<f64>,
        broken: Vec<usize>,
        v: DVector<f64>,
        barrier: bool,
    ) -> Problem<'a> {
        let mut p = Problem::paper(t, broken);
        if !barrier {
            assert_eq!(p.remove("barrier"), 1);
        }
        p.set_state(&StepInput::new(x.clone(), v)).expect("state");
        p
    }

    fn relative(a: f64, b: f64) -> f64 {
        (a - b).abs() / a.abs().max(b.abs()).max(1e-12)
    }

    /// A pose near the rigidity boundary, built independently of this backend: V6 driven
    /// outward at (0.05, 0) m/s by Euler steps x += Δt ẋ of the barrier-free step solved by the
    /// KKT oracle, stopped at the first pose with σ_crit < 0.1 (σ_min = 0.05). There the
    /// barrier-free step would cut σ_crit by more than α·h, so the barrier must bite.
    fn near_boundary_pose(t: &Truss) -> DVector<f64> {
        let mut x = t.nominal_pose().clone();
        let mut oracle = KktOracle::new();
        for _ in 0..200 {
            if t.sigma_crit(&x).expect("sigma") < 0.1 {
                return x;
            }
            let p = paper_at(t, &x, vec![], v2(0.05, 0.0), false);
            let sol = oracle.solve(&p, None).expect("oracle");
            assert_eq!(sol.status, Status::Solved);
            x += &sol.xdot * DT;
        }
        panic!("the sweep never approached the boundary");
    }

    /// h(x⁺) − (1 − α) h(x_k) for the Euler prediction, by fresh SVDs.
    fn barrier_margin(t: &Truss, x: &DVector<f64>, sol: &Solution) -> f64 {
        let h_now = t.sigma_crit(x).expect("sigma") - SIGMA_MIN;
        let h_next = t.sigma_crit(&(x + &sol.xdot * DT)).expect("sigma") - SIGMA_MIN;
        h_next - (1.0 - ALPHA) * h_now
    }

    /// ‖∇F + A_eqᵀ y_eq + A_inᵀ y_in − J_gᵀ y_g‖∞ at the solution (solution.rs convention).
    fn stationarity(problem: &dyn NlpProblem, z: &DVector<f64>, m: &Multipliers) -> f64 {
        let mut r = problem.p() * z + problem.q() + problem.a_eq().tr_mul(&m.eq);
        if !m.ineq.is_empty() {
            r += problem.a_ineq().tr_mul(&m.ineq);
        }
        if !m.nonlinear.is_empty() {
            let k = problem.num_nonlinear();
            let (mut g, mut j) = (DVector::zeros(k), DMatrix::zeros(k, z.len()));
            problem.nonlinear(z, &mut g, &mut j).expect("g");
            r -= j.tr_mul(&m.nonlinear);
        }
        r.amax()
    }

    #[test]
    fn equality_only_step_agrees_with_the_kkt_oracle() {
        let t = testbed_2d();
        let p = paper_at(&t, t.nominal_pose(), vec![0], v2(0.02, 0.01), false);
        let reference = KktOracle::new().solve(&p, None).expect("oracle");
        let mut b = backend();
        let sol = b.solve(&p, None).expect("solve");
        assert_eq!(sol.status, Status::Solved);
        // One QP, no nonlinear rows. The oracle is exact; the polished OSQP solution is checked
        // to 1e-9, so 1e-6 (the contract's tolerance) has three orders of margin.
        assert_eq!(sol.iterations, 1);
        assert!(
            (&sol.z - &reference.z).amax() < 1e-6,
            "{}",
            sol.z - reference.z
        );
        assert!(relative(sol.objective, reference.objective) < 1e-6);
        assert!(sol.max_violation < 1e-8);
        let m = sol.multipliers.as_ref().expect("multipliers");
        assert!(stationarity(&p, &sol.z, m) < 1e-8);
    }

    #[test]
    fn barrier_holds_and_binds_at_a_near_boundary_pose() {
        let t = testbed_2d();
        let x = near_boundary_pose(&t);
        let free = KktOracle::new()
            .solve(&paper_at(&t, &x, vec![], v2(0.05, 0.0), false), None)
            .expect("oracle");
        // Without the barrier the step breaks the DTCBF: the fixture is in the regime where the
        // nonlinear row is active (not a vacuous test).
        assert!(barrier_margin(&t, &x, &free) < -1e-3);
        let p = paper_at(&t, &x, vec![], v2(0.05, 0.0), true);
        let mut b = backend();
        let sol = b.solve(&p, None).expect("solve");
        assert_eq!(sol.status, Status::Solved, "{sol:?}");
        assert!(sol.violation_of("barrier").expect("piece") <= 1e-6);
        let margin = barrier_margin(&t, &x, &sol);
        assert!(margin >= -1e-6, "h(x⁺) − (1 − α)h(x_k) = {margin}");
        // Active: the optimum sits on the barrier (to the solver's feasibility tolerance).
        assert!(margin <= 1e-6, "barrier not active: {margin}");
        assert!(sol.objective > free.objective);
        let m = sol.multipliers.as_ref().expect("multipliers");
        assert!(m.nonlinear[0] > 0.0);
        // KKT of the NLP itself with the reported multipliers (opt_tol = 1e-7 plus margin).
        assert!(stationarity(&p, &sol.z, m) < 1e-6);
        eprintln!(
            "near-boundary barrier step: {} QPs, {} ADMM iterations",
            sol.iterations,
            b.last_admm_iterations()
        );
    }

    #[test]
    fn default_tolerances_already_reach_the_kkt_point() {
        // Against the same method run to opt_tol 1e-13, feas_tol 1e-12: near the solution the
        // iteration converges superlinearly (the metric W supplies the curvature), so stopping
        // at the default opt_tol 1e-7 leaves z within 1e-7 (measured 1e-8) and the objective
        // within 1e-10 relative (measured 1e-12), far inside the 1e-6 agreement the contract
        // asks of two backends.
        let t = testbed_2d();
        let x = near_boundary_pose(&t);
        let tight = SolverSettings {
            opt_tol: 1e-13,
            feas_tol: 1e-12,
            ..SolverSettings::default()
        };
        for v in [v2(0.05, 0.0), v2(0.03, 0.03), v2(0.0, 0.05)] {
            let p = paper_at(&t, &x, vec![], v, true);
            let default = backend().solve(&p, None).expect("default");
            let reference = OsqpLinearised::new(tight).solve(&p, None).expect("tight");
            assert_eq!(default.status, Status::Solved);
            assert_eq!(reference.status, Status::Solved);
            assert!(default.iterations > 1, "the barrier must be active");
            assert!((&default.z - &reference.z).amax() < 1e-7);
            assert!(relative(default.objective, reference.objective) < 1e-10);
        }
    }

    #[test]
    fn warm_and_cold_starts_agree_and_the_workspace_is_reused() {
        let t = testbed_2d();
        let x = near_boundary_pose(&t);
        let p = paper_at(&t, &x, vec![], v2(0.05, 0.0), true);
        let mut b = backend();
        let cold = b.solve(&p, None).expect("cold");
        let previous = b.solve(&paper_at(&t, &x, vec![], v2(0.04, 0.01), true), None);
        let warm = b
            .solve(&p, Some(&previous.expect("previous").z))
            .expect("warm");
        let again = b.solve(&p, Some(&cold.z)).expect("from the solution");
        for s in [&cold, &warm, &again] {
            assert_eq!(s.status, Status::Solved);
        }
        // Same local optimum from every start: the contract's 1e-6 relative agreement.
        assert!(relative(cold.objective, warm.objective) < 1e-6);
        assert!((&cold.z - &warm.z).amax() < 1e-6);
        assert!((&cold.z - &again.z).amax() < 1e-6);
        // The nonconvex iteration runs from z = 0 whatever the start (module docs): the
        // command is a function of the state, the start only warms OSQP.
        assert!((&cold.z - &warm.z).amax() < 1e-9);
        // Same shape every call: one OSQP setup, then in-place updates.
        assert_eq!(b.setups(), 1);
    }

    #[test]
    fn five_broken_rollers_are_infeasible() {
        let t = testbed_2d();
        let p = paper_at(
            &t,
            t.nominal_pose(),
            vec![0, 1, 2, 3, 4],
            v2(0.02, 0.01),
            true,
        );
        let sol = backend().solve(&p, None).expect("solve");
        assert_eq!(sol.status, Status::Infeasible);
    }

    #[test]
    fn repeated_singular_values_at_nominal_poses_are_handled() {
        // σ_crit is repeated at both nominal poses (testbed: 2, octahedron: 5): the barrier is
        // nonsmooth there. Far from the boundary it must be inactive and cost one QP.
        let t2 = testbed_2d();
        let t3 = octahedron_3d();
        for (t, v) in [
            (&t2, v2(0.02, 0.01)),
            (&t3, DVector::from_vec(vec![0.02, 0.01, 0.0])),
        ] {
            let p = paper_at(t, t.nominal_pose(), vec![], v, true);
            let sol = backend().solve(&p, None).expect("solve");
            assert_eq!(sol.status, Status::Solved, "{}", t.name());
            assert!(sol.max_violation <= 1e-6);
            assert_eq!(sol.iterations, 1);
        }
    }

    #[test]
    fn the_iteration_cap_is_reported_not_hidden() {
        let t = testbed_2d();
        let x = near_boundary_pose(&t);
        let p = paper_at(&t, &x, vec![], v2(0.05, 0.0), true);
        let settings = SolverSettings {
            max_iter: 1,
            ..SolverSettings::default()
        };
        let sol = OsqpLinearised::new(settings)
            .solve(&p, None)
            .expect("solve");
        assert_eq!(sol.status, Status::IterationLimit);
    }

    fn hs21() -> GenericNlp {
        // min 0.01x1² + x2² − 100 (constant dropped) s.t. 10x1 − x2 ≥ 10, 2 ≤ x1 ≤ 50,
        // −50 ≤ x2 ≤ 50.
        GenericNlp::new(2)
            .quadratic(
                DMatrix::from_diagonal(&DVector::from_vec(vec![0.02, 2.0])),
                DVector::zeros(2),
            )
            .and_then(|n| {
                n.inequalities(
                    DMatrix::from_row_slice(1, 2, &[-10.0, 1.0]),
                    DVector::from_vec(vec![-10.0]),
                )
            })
            .and_then(|n| n.bounds(&[2.0, -50.0], &[50.0, 50.0]))
            .expect("hs21")
    }

    #[test]
    fn hs21_reaches_its_optimum() {
        let nlp = hs21();
        let (raw, v) = backend()
            .solve_generic(&nlp, &DVector::from_vec(vec![-1.0, -1.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!(v <= 1e-8);
        let f = nlp.total_objective(&raw.z).expect("f") - 100.0;
        assert!((f + 99.96).abs() < 1e-7, "{f}");
        assert!((&raw.z - DVector::from_vec(vec![2.0, 0.0])).amax() < 1e-6);
    }

    #[test]
    fn hs35_reaches_its_optimum() {
        let p = DMatrix::from_row_slice(3, 3, &[4.0, 2.0, 2.0, 2.0, 4.0, 0.0, 2.0, 0.0, 2.0]);
        let nlp = GenericNlp::new(3)
            .quadratic(p, DVector::from_vec(vec![-8.0, -6.0, -4.0]))
            .and_then(|n| {
                n.inequalities(
                    DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]),
                    DVector::from_vec(vec![3.0]),
                )
            })
            .and_then(|n| n.bounds(&[0.0; 3], &[f64::INFINITY; 3]))
            .expect("hs35");
        let (raw, v) = backend()
            .solve_generic(&nlp, &DVector::from_vec(vec![0.5; 3]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!(v <= 1e-8);
        let f = nlp.total_objective(&raw.z).expect("f") + 9.0;
        assert!((f - 1.0 / 9.0).abs() < 1e-7, "{f}");
        let x = DVector::from_vec(vec![4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0]);
        assert!((&raw.z - x).amax() < 1e-6);
    }

    #[test]
    fn hs71_is_refused_for_its_nonlinear_objective() {
        let nlp = GenericNlp::new(4).nonlinear_objective_fn(Box::new(|z, grad| {
            grad[0] = z[3] * (2.0 * z[0] + z[1] + z[2]);
            grad[1] = z[0] * z[3];
            grad[2] = z[0] * z[3] + 1.0;
            grad[3] = z[0] * (z[0] + z[1] + z[2]);
            z[0] * z[3] * (z[0] + z[1] + z[2]) + z[2]
        }));
        let start = DVector::from_vec(vec![1.0, 5.0, 5.0, 1.0]);
        let e = backend().solve_generic(&nlp, &start);
        assert!(matches!(e, Err(OptError::Unsupported { .. })), "{e:?}");
    }

    /// min ‖x − c‖² (constant dropped) with one nonlinear row `g`.
    fn two_variables(c: f64, g: truss_opt::VectorFn, equality: bool) -> GenericNlp {
        let n = GenericNlp::new(2)
            .quadratic(
                DMatrix::identity(2, 2) * 2.0,
                DVector::from_vec(vec![-2.0 * c; 2]),
            )
            .expect("quadratic");
        if equality {
            n.nonlinear_equalities(1, g)
        } else {
            n.nonlinear_inequalities(1, g)
        }
    }

    #[test]
    fn a_curved_inequality_converges_to_the_tangent_point() {
        // min ‖x − (2, 2)‖² s.t. 1 − x1² − x2² ≥ 0: the optimum is (1, 1)/√2, where it binds.
        let nlp = two_variables(
            2.0,
            Box::new(|z, g, j| {
                g[0] = 1.0 - z[0] * z[0] - z[1] * z[1];
                j[(0, 0)] = -2.0 * z[0];
                j[(0, 1)] = -2.0 * z[1];
            }),
            false,
        );
        let (raw, v) = backend()
            .solve_generic(&nlp, &DVector::zeros(2))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!(v <= 1e-7);
        let s = 0.5f64.sqrt();
        assert!(
            (&raw.z - DVector::from_vec(vec![s, s])).amax() < 1e-6,
            "{}",
            raw.z
        );
        // Multiplier: ∇F = y ∇g at the optimum → 2(s − 2) = y·(−2s) → y = (2 − s)/s.
        let y = raw.multipliers.expect("multipliers").nonlinear[0];
        assert!((y - (2.0 - s) / s).abs() < 1e-5, "{y}");
    }

    #[test]
    fn a_nonlinear_equality_is_linearised_the_same_way() {
        // min ‖x‖² s.t. x1·x2 = 1 from (2, 0.5): the optimum is (1, 1), multiplier 2.
        // (Not ‖x − (2, 2)‖²: its reduced Hessian vanishes at (1, 1), a degenerate optimum
        // where any linearisation method converges sublinearly.)
        let nlp = two_variables(
            0.0,
            Box::new(|z, h, j| {
                h[0] = z[0] * z[1] - 1.0;
                j[(0, 0)] = z[1];
                j[(0, 1)] = z[0];
            }),
            true,
        );
        let (raw, v) = backend()
            .solve_generic(&nlp, &DVector::from_vec(vec![2.0, 0.5]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!(v <= 1e-7);
        assert!(
            (&raw.z - DVector::from_vec(vec![1.0, 1.0])).amax() < 1e-6,
            "{}",
            raw.z
        );
    }

    /// min (x − c)² (constant dropped) in one variable with one nonlinear row `g`.
    fn one_variable(c: f64, g: truss_opt::VectorFn) -> GenericNlp {
        GenericNlp::new(1)
            .quadratic(
                DMatrix::from_element(1, 1, 2.0),
                DVector::from_element(1, -2.0 * c),
            )
            .expect("quadratic")
            .nonlinear_inequalities(1, g)
    }

    #[test]
    fn a_feasible_relaxation_is_the_global_optimum_in_one_qp() {
        // min (x − 2)² s.t. (x − 1)² ≥ 1/4 (x ≤ 0.5 or x ≥ 1.5) from x = 0: linearising at 0
        // leads to the local optimum 0.5 (objective 2.25); the relaxation's optimum x = 2
        // satisfies the row, so it is the global optimum.
        let nlp = one_variable(
            2.0,
            Box::new(|z, g, j| {
                g[0] = (z[0] - 1.0).powi(2) - 0.25;
                j[(0, 0)] = 2.0 * (z[0] - 1.0);
            }),
        );
        let (raw, v) = backend()
            .solve_generic(&nlp, &DVector::zeros(1))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert_eq!(raw.iterations, 1);
        assert!(v == 0.0 && (raw.z[0] - 2.0).abs() < 1e-9, "{}", raw.z);
    }

    #[test]
    fn an_inconsistent_linearisation_takes_an_elastic_step() {
        // min (x − 1)² s.t. x² ≥ 4, x ≤ 3 from x = 0: at 0 the linearised row reads −4 ≥ 0,
        // inconsistent, although the NLP is feasible; the elastic QP moves on and the
        // iteration reaches the optimum x = 2.
        let nlp = one_variable(
            1.0,
            Box::new(|z, g, j| {
                g[0] = z[0] * z[0] - 4.0;
                j[(0, 0)] = 2.0 * z[0];
            }),
        )
        .inequalities(
            DMatrix::from_element(1, 1, 1.0),
            DVector::from_element(1, 3.0),
        )
        .expect("nlp");
        let (raw, v) = backend()
            .solve_generic(&nlp, &DVector::zeros(1))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!(v <= 1e-7);
        assert!((raw.z[0] - 2.0).abs() < 1e-6, "{}", raw.z);
    }

    #[test]
    fn nan_from_a_callback_is_a_numerical_failure() {
        let nlp = two_variables(
            2.0,
            Box::new(|_, g, _| {
                g[0] = f64::NAN;
            }),
            false,
        );
        let (raw, _) = backend()
            .solve_generic(&nlp, &DVector::zeros(2))
            .expect("solve");
        assert_eq!(raw.status, Status::NumericalFailure);
    }

    #[test]
    fn contradictory_inequalities_are_infeasible() {
        // x ≤ 0 and x ≥ 1: consistent equalities (none), so only OSQP can tell.
        let nlp = GenericNlp::new(1)
            .quadratic(DMatrix::identity(1, 1), DVector::zeros(1))
            .and_then(|n| {
                n.inequalities(
                    DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
                    DVector::from_vec(vec![0.0, -1.0]),
                )
            })
            .expect("nlp");
        let (raw, _) = backend()
            .solve_generic(&nlp, &DVector::zeros(1))
            .expect("solve");
        assert_eq!(raw.status, Status::Infeasible);
    }
}
