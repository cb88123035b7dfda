//! Backend `argmin`: null-space elimination of the linear equalities and a
//! Powell–Hestenes–Rockafellar augmented Lagrangian for everything else, each subproblem
//! minimised by argmin's L-BFGS (Moré–Thuente line search), finished by an active-set Newton
//! polish.
//!
//! **Elimination** (`argmin_al/nullspace.rs`). z = z_p + N y with z_p the minimum-norm
//! least-squares solution of A_eq z = b_eq and N an orthonormal basis of ker A_eq, both from
//! one SVD (cached while A_eq, b_eq are unchanged). If ‖A_eq z_p − b_eq‖∞ >
//! feas_tol · max(1, ‖b_eq‖∞) the equalities are inconsistent and the solve ends
//! [`Status::Infeasible`] without iterating. The variables are then rescaled, y = T⁻¹ Nᵀ(z − z_p)
//! with T = L⁻ᵀ from the Cholesky factor of NᵀPN + 10⁻³·mean-diag·I
//! (`argmin_al/reduced.rs`), so that the reduced quadratic is ≈ I and L-BFGS needs few
//! iterations whatever the weights of the pieces.
//!
//! **Augmented Lagrangian** (`argmin_al/merit.rs`). Every remaining row is written c(y) ≥ 0
//! (linear rows b − A_in z, normalised to unit reduced gradient; nonlinear rows g) or
//! h(y) = 0, and outer iteration j minimises
//! L_ρ(y; λ, ν) = F(y) + Σ_i [(1/2ρ) max(0, λ_i − ρ c_i)² − λ_i²/(2ρ)] + νᵀh + (ρ/2)‖h‖²
//! to ‖∇L_ρ‖₂ ≤ ω_j, then sets λ ← max(0, λ − ρc), ν ← ν + ρh. With
//! V = max(|min(c_i, λ_i/ρ)|, |h_j|) in the problem's units (zero exactly at a KKT pair), ρ
//! grows tenfold whenever V does not fall below a quarter of its previous value (and is still
//! above 0.1 · feas_tol), starting from ρ₀ = 0.1 · max(1, max |P_r|) (see
//! [`AlOptions::rho_init`]); ω_j starts at 0.1 · √opt_tol · s (s = max(1, ‖∇F‖₂)) and shrinks
//! tenfold per iteration to 0.1 · opt_tol · s.
//!
//! **Polish** (`argmin_al/polish.rs`). Once V ≤ √feas_tol and the stationarity is
//! ≤ √opt_tol · s, the rows with a positive multiplier or a slack ≤ feas_tol are taken as
//! equalities and Newton's method is run on their KKT system (exact P_r, the nonlinear rows'
//! curvature by central differences, SVD solve with iterative refinement), with primal-dual
//! active-set corrections (drop the most negative multiplier, add the most violated row). The
//! result is kept only if it is a KKT point of the whole problem to 0.1 · feas_tol and
//! 0.1 · opt_tol · s with inequality multipliers ≥ 0, within 10 % of the AL iterate; this gives
//! near machine-precision feasibility and objective values, which a penalty method alone
//! reaches only slowly.
//!
//! **Status.** Solved: polish accepted, or stationarity ≤ opt_tol · s with V ≤ 0.1 · feas_tol
//! (or V ≤ feas_tol for three outer iterations). At the cap ([`SolverSettings::max_iter`] outer
//! iterations or the inner budget): Solved if the last iterate meets V ≤ feas_tol and
//! stationarity ≤ opt_tol · s, AlmostSolved if the stationarity is only within √opt_tol · s,
//! IterationLimit otherwise. Infeasible: inconsistent equalities, a violated row that is
//! constant on the affine set, or ρ at its cap for three outer iterations with V still above
//! feas_tol (a conclusion, not a proof, on nonconvex problems). NumericalFailure: a callback
//! returned NaN/∞ (z is then the last finite iterate). Iterations = outer AL iterations.
//!
//! **Multipliers** (solution.rs convention): y_in and y_g are the AL (or polished) λ mapped back
//! through the row normalisation; y_eq = −(A_eqᵀ)⁺ (∇f + A_inᵀy_in − ∇gᵀy_g + ∇hᵀν) from the
//! elimination's SVD. Reported when the solve succeeded, else None.

mod merit;
mod nullspace;
mod polish;
mod reduced;

use nalgebra::{DMatrix, DVector};
use truss_opt::{
    Multipliers, NlpProblem, NlpSolver, OptError, RawSolution, Result, SolverSettings, Status,
};

use crate::common::{self, input::Accepts};
use crate::registry::ARGMIN;
use merit::{AlMultipliers, EvalFailure};
use nullspace::NullSpace;
use reduced::{Evaluator, Point, ReducedData};

/// Tuning of the augmented Lagrangian; the common tolerances are in [`SolverSettings`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlOptions {
    /// Initial penalty ρ₀, multiplied by max(1, max |P_r|) so that it is relative to the
    /// objective's curvature. Default 0.1: a weak first penalty makes the first inner
    /// minimiser (nearly) that of the objective alone, whatever the start, so that warm and
    /// cold starts follow the same path to the same local optimum of the nonconvex barrier
    /// problem (with 10 or 1, the conformance property `warm_equals_cold` found a split
    /// within 256–768 cases; with 0.1, none in 768).
    pub rho_init: f64,
    /// Factor by which ρ grows when V does not drop by `decrease`. Default 10.
    pub rho_growth: f64,
    /// Required decrease factor of V per outer iteration. Default 0.25.
    pub decrease: f64,
    /// Cap on ρ (relative, like `rho_init`). Default 1e10.
    pub rho_max: f64,
    /// L-BFGS iteration cap of one inner solve. Default 500.
    pub inner_max_iter: usize,
    /// L-BFGS iterations summed over one solve, at most; reaching it is an iteration limit.
    /// Default 20 000.
    pub inner_total_max_iter: usize,
    /// Run the active-set Newton polish. Default true.
    pub polish: bool,
}

impl Default for AlOptions {
    fn default() -> Self {
        Self {
            rho_init: 0.1,
            rho_growth: 10.0,
            decrease: 0.25,
            rho_max: 1e10,
            inner_max_iter: 500,
            inner_total_max_iter: 20_000,
            polish: true,
        }
    }
}

/// Polish attempts per solve, at most (each costs a few Newton steps).
const MAX_POLISH_ATTEMPTS: usize = 5;
/// Outer iterations spent trying to reach V ≤ 0.1 · feas_tol once V ≤ feas_tol holds (without
/// an accepted polish); a larger ρ would only worsen the inner problems' conditioning.
const TIGHTENING_ITERATIONS: usize = 3;
/// Outer iterations at ρ = ρ_max without feasibility before concluding Infeasible.
const STALL_AT_RHO_MAX: usize = 3;

/// The `argmin` backend: null-space elimination + PHR augmented Lagrangian around argmin's
/// L-BFGS, with an active-set Newton polish (see the module documentation).
#[derive(Debug, Clone)]
pub struct ArgminAugmentedLagrangian {
    settings: SolverSettings,
    options: AlOptions,
    /// The last elimination, reused while A_eq and b_eq are unchanged.
    nullspace: Option<NullSpace>,
    /// Outer iterations, L-BFGS iterations and merit evaluations of the last solve.
    last_counts: SolveCounts,
}

/// Work counts of one solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SolveCounts {
    /// Outer augmented-Lagrangian iterations.
    pub outer: usize,
    /// L-BFGS iterations over all inner solves.
    pub inner: usize,
    /// Merit (cost + gradient) evaluations over all inner solves.
    pub evaluations: usize,
    /// Newton iterations of the accepted polish (0 if none was accepted).
    pub polish: usize,
}

/// How the outer loop ended.
struct Outcome {
    y: DVector<f64>,
    lam: AlMultipliers,
    status: Status,
    iterations: usize,
}

impl ArgminAugmentedLagrangian {
    /// With the given settings and default [`AlOptions`].
    pub fn new(settings: SolverSettings) -> Self {
        Self {
            settings,
            options: AlOptions::default(),
            nullspace: None,
            last_counts: SolveCounts::default(),
        }
    }

    /// Replace the augmented-Lagrangian options, validated: ρ₀ > 0, growth > 1,
    /// decrease ∈ (0, 1), ρ_max ≥ ρ₀, at least one inner iteration.
    pub fn with_options(mut self, options: AlOptions) -> Result<Self> {
        let invalid = |name: &str, value: f64, reason: &str| {
            Err(OptError::InvalidParameter {
                name: name.into(),
                value,
                reason: reason.into(),
            })
        };
        let o = &options;
        if !(o.rho_init.is_finite() && o.rho_init > 0.0) {
            return invalid("rho_init", o.rho_init, "must be positive and finite");
        }
        if !(o.rho_growth.is_finite() && o.rho_growth > 1.0) {
            return invalid("rho_growth", o.rho_growth, "must exceed 1");
        }
        if !(o.decrease > 0.0 && o.decrease < 1.0) {
            return invalid("decrease", o.decrease, "must lie in (0, 1)");
        }
        if o.rho_max.is_nan() || o.rho_max < o.rho_init {
            return invalid("rho_max", o.rho_max, "must be at least rho_init");
        }
        if o.inner_max_iter == 0 || o.inner_total_max_iter == 0 {
            return invalid("inner_max_iter", 0.0, "must be at least 1");
        }
        self.options = options;
        Ok(self)
    }

    /// The augmented-Lagrangian options in force.
    pub fn options(&self) -> &AlOptions {
        &self.options
    }

    /// Work counts of the last solve.
    pub fn last_counts(&self) -> SolveCounts {
        self.last_counts
    }

    /// The outer loop on the reduced problem from y0.
    fn augmented_lagrangian(&mut self, eval: &Evaluator<'_>, y0: DVector<f64>) -> Result<Outcome> {
        let d = eval.data;
        let (feas_tol, opt_tol) = (self.settings.feas_tol, self.settings.opt_tol);
        let opts = self.options;
        let mut pt = Point::new(d);
        let mut lam = AlMultipliers::zeros(d);
        let mut y = y0;
        let fail = |y: DVector<f64>, lam: AlMultipliers, status, iterations| Outcome {
            y,
            lam,
            status,
            iterations,
        };
        if !eval.evaluate(&y, &mut pt)? {
            return Ok(fail(y, lam, Status::NumericalFailure, 0));
        }
        let curvature = d.p_r.amax().max(1.0);
        let rho_max = opts.rho_max * curvature;
        let mut rho = opts.rho_init * curvature;
        let mut omega = 0.1 * opt_tol.sqrt() * pt.grad_f.norm().max(1.0);
        let mut v_prev = f64::INFINITY;
        let (mut polish_tries, mut stalled, mut tightened) = (0, 0, 0);
        let mut last = (f64::INFINITY, f64::INFINITY, 1.0);
        for it in 1..=self.settings.max_iter {
            let budget = opts
                .inner_max_iter
                .min(opts.inner_total_max_iter - self.last_counts.inner);
            if budget == 0 {
                return Ok(self.at_cap(y, lam, last, it - 1));
            }
            let s = pt.grad_f.norm().max(1.0);
            let tol = omega.max(0.1 * opt_tol * s);
            let out = merit::minimise(eval, &lam, rho, &y, tol, budget);
            self.last_counts.inner += out.iterations.max(1).min(budget);
            self.last_counts.evaluations += out.evaluations;
            self.last_counts.outer = it;
            match out.failure {
                Some(EvalFailure::Error(e)) => return Err(e),
                Some(EvalFailure::NonFinite) => {
                    let y = if eval.evaluate(&out.y, &mut pt)? {
                        out.y
                    } else {
                        y
                    };
                    return Ok(fail(y, lam, Status::NumericalFailure, it));
                }
                None => {}
            }
            y = out.y;
            if !eval.evaluate(&y, &mut pt)? {
                return Ok(fail(y, lam, Status::NumericalFailure, it));
            }
            let v = lam.update(&pt, d, rho);
            let s = pt.grad_f.norm().max(1.0);
            let stat = lam.lagrangian_gradient(&pt, d).norm();
            last = (v, stat, s);
            if opts.polish
                && polish_tries < MAX_POLISH_ATTEMPTS
                && v <= feas_tol.sqrt()
                && stat <= opt_tol.sqrt() * s
            {
                polish_tries += 1;
                if let Some(p) = polish::polish(eval, &y, &lam, feas_tol)? {
                    let near = (&p.y - &y).norm() <= 0.1 * (y.norm() + 1e-3);
                    let signs =
                        p.worst_sign >= -1e-8 * p.lam.lin.amax().max(p.lam.g.amax()).max(1.0);
                    if near
                        && signs
                        && p.violation <= 0.1 * feas_tol
                        && p.stationarity <= 0.1 * opt_tol * s
                    {
                        self.last_counts.polish = p.iterations;
                        return Ok(Outcome {
                            y: p.y,
                            lam: p.lam,
                            status: Status::Solved,
                            iterations: it,
                        });
                    }
                }
            }
            let converged = v <= feas_tol && stat <= opt_tol * s;
            if converged && (v <= 0.1 * feas_tol || tightened >= TIGHTENING_ITERATIONS) {
                return Ok(Outcome {
                    y,
                    lam,
                    status: Status::Solved,
                    iterations: it,
                });
            }
            tightened += usize::from(converged);
            if v > opts.decrease * v_prev && v > 0.1 * feas_tol {
                rho = (rho * opts.rho_growth).min(rho_max);
            }
            if rho >= rho_max && v > feas_tol {
                stalled += 1;
                if stalled >= STALL_AT_RHO_MAX {
                    return Ok(fail(y, lam, Status::Infeasible, it));
                }
            } else {
                stalled = 0;
            }
            v_prev = v;
            omega = (0.1 * omega).max(0.1 * opt_tol * s);
        }
        Ok(self.at_cap(y, lam, last, self.settings.max_iter))
    }

    /// Status at the iteration cap, from the last (V, stationarity, s).
    fn at_cap(
        &self,
        y: DVector<f64>,
        lam: AlMultipliers,
        (v, stat, s): (f64, f64, f64),
        iterations: usize,
    ) -> Outcome {
        let (feas_tol, opt_tol) = (self.settings.feas_tol, self.settings.opt_tol);
        let status = if v <= feas_tol && stat <= opt_tol * s {
            Status::Solved
        } else if v <= feas_tol && stat <= opt_tol.sqrt() * s {
            Status::AlmostSolved
        } else {
            Status::IterationLimit
        };
        Outcome {
            y,
            lam,
            status,
            iterations,
        }
    }
}

/// Full-space multipliers of z from the reduced ones.
fn full_multipliers(
    problem: &dyn NlpProblem,
    ns: &NullSpace,
    data: &ReducedData,
    lam: &AlMultipliers,
    z: &DVector<f64>,
) -> Result<Multipliers> {
    let n = problem.num_vars();
    let mut y_in = DVector::zeros(problem.a_ineq().nrows());
    for (r, &(i, scale)) in data.lin_rows.iter().enumerate() {
        y_in[i] = lam.lin[r] * scale;
    }
    let mut r_d = problem.total_gradient(z)?;
    if !y_in.is_empty() {
        r_d += problem.a_ineq().tr_mul(&y_in);
    }
    if data.m_g > 0 {
        let mut g = DVector::zeros(data.m_g);
        let mut jac = DMatrix::zeros(data.m_g, n);
        problem.nonlinear(z, &mut g, &mut jac)?;
        r_d -= jac.tr_mul(&lam.g);
    }
    if data.m_h > 0 {
        let mut h = DVector::zeros(data.m_h);
        let mut jac = DMatrix::zeros(data.m_h, n);
        problem.nonlinear_eq(z, &mut h, &mut jac)?;
        r_d += jac.tr_mul(&lam.h);
    }
    Ok(Multipliers {
        eq: ns.eq_multipliers(&r_d),
        ineq: y_in,
        nonlinear: lam.g.clone(),
    })
}

impl NlpSolver for ArgminAugmentedLagrangian {
    fn name(&self) -> &str {
        ARGMIN
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        let accepts = Accepts {
            no_variables: true,
            infinite_b_ineq: false,
        };
        common::input::check(ARGMIN, problem, start, accepts)?;
        self.last_counts = SolveCounts::default();
        let (a_eq, b_eq) = (problem.a_eq(), problem.b_eq());
        let cached = self.nullspace.take().filter(|ns| ns.matches(a_eq, b_eq));
        let Some(ns) = cached.or_else(|| NullSpace::compute(a_eq, b_eq)) else {
            return Ok(RawSolution {
                z: start.clone(),
                status: Status::NumericalFailure,
                iterations: 0,
                multipliers: None,
            });
        };
        let feas_tol = self.settings.feas_tol;
        let infeasible_eq = ns.residual > feas_tol * b_eq.amax().max(1.0);
        let data = ReducedData::build(problem, &ns);
        let y0 = data.coordinates(&ns, start);
        let result = if infeasible_eq || data.constant_violation > feas_tol {
            Ok(RawSolution {
                z: data.lift(&ns, &y0),
                status: Status::Infeasible,
                iterations: 0,
                multipliers: None,
            })
        } else {
            self.solve_reduced(problem, &ns, &data, y0)
        };
        self.nullspace = Some(ns);
        result
    }
}

impl ArgminAugmentedLagrangian {
    /// Everything after the elimination.
    fn solve_reduced(
        &mut self,
        problem: &dyn NlpProblem,
        ns: &NullSpace,
        data: &ReducedData,
        y0: DVector<f64>,
    ) -> Result<RawSolution> {
        let eval = Evaluator::new(problem, ns, data);
        let outcome = if data.k == 0 {
            // The equalities fix z: only check the other rows there.
            let mut pt = Point::new(data);
            let status = if !eval.evaluate(&y0, &mut pt)? {
                Status::NumericalFailure
            } else if pt.violation(data) <= self.settings.feas_tol {
                Status::Solved
            } else {
                Status::Infeasible
            };
            Outcome {
                y: y0,
                lam: AlMultipliers::zeros(data),
                status,
                iterations: 0,
            }
        } else {
            self.augmented_lagrangian(&eval, y0)?
        };
        let z = data.lift(ns, &outcome.y);
        let multipliers = if outcome.status.is_solved() {
            Some(full_multipliers(problem, ns, data, &outcome.lam, &z)?)
        } else {
            None
        };
        Ok(RawSolution {
            z,
            status: outcome.status,
            iterations: outcome.iterations,
            multipliers,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use truss_model::{octahedron_3d, testbed_2d, Truss};
    use truss_opt::{GenericNlp, KktOracle, Problem, StepInput};

    fn solver() -> ArgminAugmentedLagrangian {
        ArgminAugmentedLagrangian::new(SolverSettings::default())
    }

    fn vec(v: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(v)
    }

    /// ‖∇f + A_eqᵀy_eq + A_inᵀy_in − ∇gᵀy_g‖∞ at z, with a fresh Jacobian.
    fn kkt_residual(problem: &dyn NlpProblem, z: &DVector<f64>, m: &Multipliers) -> f64 {
        let mut r = problem.total_gradient(z).unwrap_or_else(|_| z * f64::NAN);
        r += problem.a_eq().tr_mul(&m.eq) + problem.a_ineq().tr_mul(&m.ineq);
        if problem.num_nonlinear() > 0 {
            let mut g = DVector::zeros(problem.num_nonlinear());
            let mut jac = DMatrix::zeros(problem.num_nonlinear(), problem.num_vars());
            problem
                .nonlinear(z, &mut g, &mut jac)
                .expect("barrier rows");
            r -= jac.tr_mul(&m.nonlinear);
        }
        r.amax()
    }

    fn step_problem<'a>(
        truss: &'a Truss,
        failed: Vec<usize>,
        x: &DVector<f64>,
        v: &[f64],
    ) -> Problem<'a> {
        let mut problem = Problem::paper(truss, failed);
        problem
            .set_state(&StepInput::new(x.clone(), vec(v)))
            .expect("assemble");
        problem
    }

    #[test]
    fn equality_only_step_matches_the_kkt_oracle() {
        let truss = testbed_2d();
        let mut problem = Problem::paper(&truss, vec![0]);
        assert_eq!(problem.remove("barrier"), 1);
        problem
            .set_state(&StepInput::new(
                truss.nominal_pose().clone(),
                vec(&[0.02, 0.01]),
            ))
            .expect("assemble");
        let exact = KktOracle::new().solve(&problem, None).expect("oracle");
        assert_eq!(exact.status, Status::Solved);
        let mut s = solver();
        let sol = s.solve(&problem, None).expect("solve");
        assert_eq!(sol.status, Status::Solved);
        // The Newton polish solves the reduced quadratic exactly: only rounding (‖P‖ ~ 1,
        // cond(NᵀPN) ≲ 1e3) separates the two, far below the brief's 1e-6.
        let dz = (&sol.z - &exact.z).amax();
        assert!(dz <= 1e-9, "z differs by {dz:e}");
        let rel = (sol.objective - exact.objective).abs() / exact.objective.abs().max(1e-12);
        assert!(
            rel <= 1e-9,
            "objective {} vs {}",
            sol.objective,
            exact.objective
        );
        // Equality multipliers: both are the minimum-norm solution of Aᵀy = −(Pz + q).
        let (m, e) = (
            sol.multipliers.as_ref().expect("multipliers"),
            exact.multipliers.as_ref().expect("oracle multipliers"),
        );
        assert!((&m.eq - &e.eq).amax() <= 1e-6 * e.eq.amax().max(1.0));
        assert!(sol.iterations <= 2, "{} outer iterations", sol.iterations);
    }

    /// Drive the testbed's V6 down (velocity (0, −0.05) m/s, Euler updates x += Δt ẋ) until the
    /// DTCBF row is active with σ_crit < 0.1: T3 flattens and σ_crit falls towards σ_min.
    fn near_boundary_pose(truss: &Truss, s: &mut ArgminAugmentedLagrangian) -> DVector<f64> {
        let mut x = truss.nominal_pose().clone();
        for _ in 0..80 {
            let problem = step_problem(truss, vec![], &x, &[0.0, -0.05]);
            let sol = s.solve(&problem, None).expect("solve");
            assert_eq!(sol.status, Status::Solved);
            let h = truss.sigma_crit(&x).expect("σ") - 0.05;
            let h_next = truss.sigma_crit(&(&x + &sol.xdot * 0.5)).expect("σ⁺") - 0.05;
            if h_next - 0.8 * h <= 1e-9 && h < 0.05 {
                return x;
            }
            x += &sol.xdot * 0.5;
        }
        panic!("the barrier never became active");
    }

    #[test]
    fn barrier_step_near_the_rigidity_boundary_is_solved_and_safe() {
        let truss = testbed_2d();
        let mut s = solver();
        let x = near_boundary_pose(&truss, &mut s);
        let h = truss.sigma_crit(&x).expect("σ") - 0.05;
        assert!(h < 0.05, "σ_crit − σ_min = {h} is not near the boundary");
        let problem = step_problem(&truss, vec![], &x, &[0.0, -0.05]);
        let sol = s.solve(&problem, None).expect("solve");
        assert_eq!(sol.status, Status::Solved);
        let counts = s.last_counts();
        assert!(sol.violation_of("barrier").expect("barrier piece") <= 1e-6);
        // The DTCBF inequality recomputed from scratch with a fresh SVD at x⁺ = x + Δt ẋ.
        let h_next = truss.sigma_crit(&(&x + &sol.xdot * 0.5)).expect("σ⁺") - 0.05;
        assert!(
            h_next >= 0.8 * h - 1e-6,
            "h(x⁺) = {h_next}, (1−α)h = {}",
            0.8 * h
        );
        // Active: the motion alone would cross the bound, so the row binds (to polish accuracy).
        assert!(
            (h_next - 0.8 * h).abs() <= 1e-9,
            "barrier not active: {h_next} vs {}",
            0.8 * h
        );
        // The barrier costs something: the optimum lies above the barrier-free optimum.
        let mut free = step_problem(&truss, vec![], &x, &[0.0, -0.05]);
        free.remove("barrier");
        free.set_state(&StepInput::new(x.clone(), vec(&[0.0, -0.05])))
            .expect("assemble");
        let unconstrained = KktOracle::new().solve(&free, None).expect("oracle");
        assert!(sol.objective > unconstrained.objective);
        // First-order optimality with the reported multipliers, at the polish's accuracy
        // (gradients ~1e-2; 1e-8 leaves two orders of margin over opt_tol·0.1).
        let m = sol.multipliers.as_ref().expect("multipliers");
        assert!(m.nonlinear.iter().all(|&v| v >= 0.0));
        assert!(m.nonlinear.amax() > 0.0, "active row without multiplier");
        let r = kkt_residual(&problem, &sol.z, m);
        assert!(r <= 1e-8, "KKT residual {r:e}");
        // Warm start from the solution: the same local optimum, to the polish's accuracy.
        let warm = s.solve(&problem, Some(&sol.z)).expect("warm");
        assert_eq!(warm.status, Status::Solved);
        let rel = (warm.objective - sol.objective).abs() / sol.objective.abs();
        assert!(
            rel <= 1e-9,
            "warm {} vs cold {}",
            warm.objective,
            sol.objective
        );
        assert!(warm.iterations <= sol.iterations);
        assert!(counts.outer <= 10 && counts.inner <= 200, "{counts:?}");
    }

    #[test]
    fn octahedron_at_its_symmetric_pose_matches_the_barrier_free_optimum() {
        // σ_crit has multiplicity 5 at the nominal pose, so the barrier has a cluster of rows;
        // it is inactive there, so the optimum is the equality-only one.
        let truss = octahedron_3d();
        let x = truss.nominal_pose().clone();
        let problem = step_problem(&truss, vec![2], &x, &[0.02, 0.01, 0.0]);
        assert!(problem.num_nonlinear() > 1);
        let sol = solver().solve(&problem, None).expect("solve");
        assert_eq!(sol.status, Status::Solved);
        let mut free = step_problem(&truss, vec![2], &x, &[0.02, 0.01, 0.0]);
        free.remove("barrier");
        free.set_state(&StepInput::new(x, vec(&[0.02, 0.01, 0.0])))
            .expect("assemble");
        let exact = KktOracle::new().solve(&free, None).expect("oracle");
        assert_eq!(exact.status, Status::Solved);
        assert!((&sol.z - &exact.z).amax() <= 1e-9);
    }

    #[test]
    fn five_broken_rollers_are_infeasible() {
        let truss = testbed_2d();
        let problem = step_problem(
            &truss,
            vec![0, 1, 2, 3, 4],
            truss.nominal_pose(),
            &[0.02, 0.01],
        );
        let sol = solver().solve(&problem, None).expect("solve");
        assert_eq!(sol.status, Status::Infeasible);
        assert_eq!(sol.iterations, 0);
    }

    #[test]
    fn a_violated_row_that_the_equalities_fix_is_infeasible() {
        // x1 = 1 fixes the only variable of the row x1 ≤ 0.
        let nlp = GenericNlp::new(2)
            .quadratic(DMatrix::identity(2, 2), DVector::zeros(2))
            .and_then(|p| p.equalities(DMatrix::from_row_slice(1, 2, &[1.0, 0.0]), vec(&[1.0])))
            .and_then(|p| p.bounds(&[f64::NEG_INFINITY; 2], &[0.0, f64::INFINITY]))
            .expect("nlp");
        let (raw, _) = solver()
            .solve_generic(&nlp, &DVector::zeros(2))
            .expect("solve");
        assert_eq!(raw.status, Status::Infeasible);
    }

    #[test]
    fn contradictory_inequalities_are_concluded_infeasible() {
        // x ≤ −1 and x ≥ 1: the penalty reaches its cap with the violation stuck at 1.
        let nlp = GenericNlp::new(1)
            .quadratic(DMatrix::identity(1, 1), DVector::zeros(1))
            .and_then(|p| {
                p.inequalities(
                    DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
                    vec(&[-1.0, -1.0]),
                )
            })
            .expect("nlp");
        let (raw, v) = solver()
            .solve_generic(&nlp, &DVector::zeros(1))
            .expect("solve");
        assert_eq!(raw.status, Status::Infeasible);
        assert!(v > 0.5);
    }

    fn hs21_problem() -> GenericNlp {
        GenericNlp::new(2)
            .quadratic(
                DMatrix::from_diagonal(&vec(&[0.02, 2.0])),
                DVector::zeros(2),
            )
            .and_then(|p| {
                p.inequalities(DMatrix::from_row_slice(1, 2, &[-10.0, 1.0]), vec(&[-10.0]))
            })
            .and_then(|p| p.bounds(&[2.0, -50.0], &[50.0, 50.0]))
            .expect("hs21")
    }

    #[test]
    fn hs21_reaches_its_optimum() {
        let nlp = hs21_problem();
        let (raw, v) = solver()
            .solve_generic(&nlp, &vec(&[-1.0, -1.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!(v <= 1e-7);
        // f = 0.01x1² + x2² − 100; the quadratic part alone is 0.04 at the optimum (2, 0).
        let f = nlp.total_objective(&raw.z).expect("f") - 100.0;
        assert!((f + 99.96).abs() <= 1e-9, "f = {f}");
        assert!(
            (&raw.z - vec(&[2.0, 0.0])).amax() <= 1e-8,
            "z = {:?}",
            raw.z.as_slice()
        );
    }

    #[test]
    fn invalid_options_are_refused_and_the_plain_al_still_solves() {
        let bad = AlOptions {
            rho_growth: 1.0,
            ..AlOptions::default()
        };
        assert!(solver().with_options(bad).is_err());
        // Without the polish the augmented Lagrangian alone reaches feas_tol; its objective is
        // then accurate to ~λ·feas_tol (HS21: λ = 0.04 on x₁ ≥ 2), not to rounding.
        let mut plain = solver()
            .with_options(AlOptions {
                polish: false,
                ..AlOptions::default()
            })
            .expect("valid options");
        let nlp = hs21_problem();
        let (raw, v) = plain
            .solve_generic(&nlp, &vec(&[-1.0, -1.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!(v <= 1e-7);
        assert_eq!(plain.last_counts().polish, 0);
        let f = nlp.total_objective(&raw.z).expect("f");
        assert!((f - 0.04).abs() <= 1e-7, "f = {f}");
    }

    #[test]
    fn hs21_capped_at_one_outer_iteration_reports_the_iteration_limit() {
        let mut s = ArgminAugmentedLagrangian::new(SolverSettings {
            max_iter: 1,
            ..SolverSettings::default()
        });
        let (raw, _) = s
            .solve_generic(&hs21_problem(), &vec(&[-1.0, -1.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::IterationLimit);
        assert_eq!(raw.iterations, 1);
        assert!(raw.multipliers.is_none());
    }

    #[test]
    fn hs35_with_its_multiplier() {
        let p = DMatrix::from_row_slice(3, 3, &[4.0, 2.0, 2.0, 2.0, 4.0, 0.0, 2.0, 0.0, 2.0]);
        let nlp = GenericNlp::new(3)
            .quadratic(p, vec(&[-8.0, -6.0, -4.0]))
            .and_then(|p| {
                p.inequalities(DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]), vec(&[3.0]))
            })
            .and_then(|p| p.bounds(&[0.0; 3], &[f64::INFINITY; 3]))
            .expect("hs35");
        let (raw, v) = solver()
            .solve_generic(&nlp, &vec(&[0.5, 0.5, 0.5]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved);
        assert!(v <= 1e-7);
        let f = nlp.total_objective(&raw.z).expect("f") + 9.0;
        assert!((f - 1.0 / 9.0).abs() <= 1e-9, "f = {f}");
        let z_star = vec(&[4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0]);
        assert!((&raw.z - z_star).amax() <= 1e-8);
        // ∇f(z*) = −(2/9)(1, 1, 2): the coupling row carries y = 2/9, the bounds none.
        let m = raw.multipliers.expect("multipliers");
        assert!(
            (m.ineq[0] - 2.0 / 9.0).abs() <= 1e-8,
            "{:?}",
            m.ineq.as_slice()
        );
        assert!(m.ineq.rows(1, 3).amax() <= 1e-8);
    }

    fn hs71_problem() -> GenericNlp {
        GenericNlp::new(4)
            .bounds(&[1.0; 4], &[5.0; 4])
            .expect("bounds")
            .nonlinear_objective_fn(Box::new(|x, g| {
                let s = x[0] + x[1] + x[2];
                g[0] = x[3] * (s + x[0]);
                g[1] = x[0] * x[3];
                g[2] = x[0] * x[3] + 1.0;
                g[3] = x[0] * s;
                x[0] * x[3] * s + x[2]
            }))
            .nonlinear_inequalities(
                1,
                Box::new(|x, g, j| {
                    g[0] = x[0] * x[1] * x[2] * x[3] - 25.0;
                    j[(0, 0)] = x[1] * x[2] * x[3];
                    j[(0, 1)] = x[0] * x[2] * x[3];
                    j[(0, 2)] = x[0] * x[1] * x[3];
                    j[(0, 3)] = x[0] * x[1] * x[2];
                }),
            )
            .nonlinear_equalities(
                1,
                Box::new(|x, h, j| {
                    h[0] = x.norm_squared() - 40.0;
                    for i in 0..4 {
                        j[(0, i)] = 2.0 * x[i];
                    }
                }),
            )
    }

    #[test]
    fn hs71_reaches_its_optimum() {
        let nlp = hs71_problem();
        let mut s = solver();
        let (raw, v) = s
            .solve_generic(&nlp, &vec(&[1.0, 5.0, 5.0, 1.0]))
            .expect("solve");
        assert_eq!(raw.status, Status::Solved, "{:?}", s.last_counts());
        assert!(v <= 1e-7);
        let f = nlp.total_objective(&raw.z).expect("f");
        // The reference value is given to 9 digits.
        assert!((f - 17.0140173).abs() <= 1e-6, "f = {f}");
        let z_star = vec(&[1.0, 4.7429994, 3.8211503, 1.3794082]);
        assert!(
            (&raw.z - z_star).amax() <= 1e-6,
            "z = {:?}",
            raw.z.as_slice()
        );
    }

    #[test]
    fn a_nan_from_a_callback_is_a_numerical_failure() {
        let nlp = GenericNlp::new(2)
            .quadratic(DMatrix::identity(2, 2), vec(&[-1.0, -1.0]))
            .expect("nlp")
            .nonlinear_inequalities(
                1,
                Box::new(|x, g, j| {
                    g[0] = if x[0] > 0.25 { f64::NAN } else { 1.0 };
                    j[(0, 0)] = 0.0;
                }),
            );
        let (raw, _) = solver()
            .solve_generic(&nlp, &DVector::zeros(2))
            .expect("solve");
        assert_eq!(raw.status, Status::NumericalFailure);
        assert!(raw.z.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn the_elimination_is_reused_while_the_equalities_are_unchanged() {
        let truss = testbed_2d();
        let problem = step_problem(&truss, vec![0], truss.nominal_pose(), &[0.02, 0.01]);
        let mut s = solver();
        let first = s.solve(&problem, None).expect("first");
        let key = s.nullspace.as_ref().map(|ns| ns.z_p.clone());
        let second = s.solve(&problem, Some(&first.z)).expect("second");
        assert_eq!(key, s.nullspace.as_ref().map(|ns| ns.z_p.clone()));
        assert_eq!(first.status, Status::Solved);
        assert_eq!(second.status, Status::Solved);
        assert!((first.objective - second.objective).abs() <= 1e-12 * first.objective.abs());
    }

    /// xorshift64: a reproducible stream in [−1, 1) without a dependency.
    struct Stream(u64);
    impl Stream {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    #[test]
    fn random_convex_qps_end_at_verified_kkt_points() {
        // Convex QPs (some LPs, some nearly flat) with equalities, inequalities and a box, all
        // feasible by construction: every one must be Solved at a point meeting the KKT
        // conditions — for a convex problem that is the global optimum.
        let mut rng = Stream(0x9e37_79b9_7f4a_7c15);
        let mut s = solver();
        for trial in 0..400 {
            let n = 2 + trial % 7;
            let (m_eq, m_in) = (trial / 7 % n.min(4), trial / 3 % 6);
            let r = DMatrix::from_fn(n, n, |_, _| rng.next());
            let weight = match trial % 10 {
                0 => 0.0,
                5 => 1e-3,
                _ => 1.0,
            };
            let q = DVector::from_fn(n, |_, _| 3.0 * rng.next());
            let x_feas = DVector::from_fn(n, |_, _| rng.next());
            let a_eq = DMatrix::from_fn(m_eq, n, |_, _| rng.next());
            let a_in = DMatrix::from_fn(m_in, n, |_, _| rng.next());
            let b_eq = &a_eq * &x_feas;
            let b_in = &a_in * &x_feas + DVector::from_fn(m_in, |_, _| 0.5 * rng.next().abs());
            let nlp = GenericNlp::new(n)
                .quadratic(r.transpose() * &r * weight, q)
                .and_then(|p| p.equalities(a_eq, b_eq))
                .and_then(|p| p.inequalities(a_in, b_in))
                .and_then(|p| p.bounds(&vec![-2.0; n], &vec![2.0; n]))
                .expect("qp");
            let start = DVector::from_fn(n, |_, _| 3.0 * rng.next());
            let (raw, v) = s.solve_generic(&nlp, &start).expect("solve");
            assert_eq!(
                raw.status,
                Status::Solved,
                "trial {trial}: {:?}",
                s.last_counts()
            );
            assert!(v <= 1e-7, "trial {trial}: violation {v:e}");
            let m = raw.multipliers.as_ref().expect("multipliers");
            // Stationarity relative to the gradient scale (opt_tol is absolute on the reduced,
            // preconditioned gradient, so allow one order for the change of norm).
            let scale = nlp.total_gradient(&raw.z).expect("grad").amax().max(1.0);
            let res = kkt_residual(&nlp, &raw.z, m);
            assert!(res <= 1e-6 * scale, "trial {trial}: stationarity {res:e}");
            let slack = nlp.b_ineq() - nlp.a_ineq() * &raw.z;
            for (sl, y) in slack.iter().zip(m.ineq.iter()) {
                assert!(
                    *y >= 0.0 && (sl * y).abs() <= 1e-6 * scale,
                    "trial {trial}: {sl:e} {y:e}"
                );
            }
        }
    }
}
