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
//! feas_tol. On a problem with nonlinear rows (and a quadratic objective) the last is a local
//! conclusion, so it is checked: the same method runs on the convex relaxation (the linear
//! rows only, [`truss_opt::WithoutNonlinearRows`]). If that is infeasible too, so is the
//! problem, and Infeasible stands; if it solves, the whole problem is run once more from the
//! relaxation's answer, whose result is kept if solved, and otherwise the answer is a
//! NumericalFailure (a local failure, never a claim of infeasibility). NumericalFailure also:
//! a callback returned NaN/∞ (z is then the last finite iterate). Iterations = outer AL iterations.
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
    WithoutNonlinearRows,
};

use crate::catalogue::ARGMIN;
use crate::common::{self, input::Accepts};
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
    /// problem (docs/solvers/argmin.md has the conformance runs behind the value).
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
        let first = self.solve_once(problem, start)?;
        let nonlinear_rows = problem.num_nonlinear() + problem.num_nonlinear_eq() > 0;
        if first.status != Status::Infeasible
            || !nonlinear_rows
            || problem.has_nonlinear_objective()
        {
            return Ok(first);
        }
        // A conclusion of infeasibility on a problem with nonlinear rows is local (module
        // docs, status): check it on the convex relaxation, and from the relaxation's answer
        // try the whole problem once more.
        let relaxed = self.solve_once(&WithoutNonlinearRows(problem), start)?;
        let mut iterations = first.iterations + relaxed.iterations;
        if relaxed.status == Status::Infeasible {
            return Ok(RawSolution {
                iterations,
                ..first
            });
        }
        if relaxed.status.is_solved() {
            let retry = self.solve_once(problem, &relaxed.z)?;
            iterations += retry.iterations;
            if retry.status.is_solved() {
                return Ok(RawSolution {
                    iterations,
                    ..retry
                });
            }
        }
        Ok(RawSolution {
            iterations,
            status: Status::NumericalFailure,
            multipliers: None,
            ..first
        })
    }
}

impl ArgminAugmentedLagrangian {
    /// One run: the elimination, then the augmented Lagrangian (module docs).
    fn solve_once(
        &mut self,
        problem: &dyn NlpProblem,
        start: &DVector<f64>,
    ) -> Result<RawSolution> {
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
mod tests;
