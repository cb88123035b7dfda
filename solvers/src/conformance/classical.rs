//! Classical problems with known optima (Hock–Schittkowski) and problems with bad data.

use nalgebra::{DMatrix, DVector};
use truss_opt::{GenericNlp, NlpProblem, OptError, ScalarFn, VectorFn};

use super::{Failure, MakeSolver, Outcome, Report, Suite, KKT_TOL, TOL};

/// A Hock–Schittkowski problem with its known solution.
pub struct ClassicalProblem {
    /// Name ("HS21", …).
    pub name: &'static str,
    /// The problem.
    pub nlp: GenericNlp,
    /// Standard starting point.
    pub start: DVector<f64>,
    /// Known optimal objective.
    pub optimum: f64,
    /// Known minimiser.
    pub minimiser: DVector<f64>,
}

/// HS21: min 0.01x₁² + x₂² − 100 s.t. 10x₁ − x₂ ≥ 10, 2 ≤ x₁ ≤ 50, −50 ≤ x₂ ≤ 50.
/// Optimum −99.96 at (2, 0). Quadratic objective, linear constraints.
pub fn hs21() -> ClassicalProblem {
    let p = DMatrix::from_diagonal(&DVector::from_vec(vec![0.02, 2.0]));
    let nlp = GenericNlp::new(2)
        .quadratic(p, DVector::zeros(2))
        .and_then(|n| {
            n.inequalities(
                DMatrix::from_row_slice(1, 2, &[-10.0, 1.0]),
                DVector::from_vec(vec![-10.0]),
            )
        })
        .and_then(|n| n.bounds(&[2.0, -50.0], &[50.0, 50.0]));
    ClassicalProblem {
        name: "HS21",
        nlp: nlp.unwrap_or_else(|_| GenericNlp::new(2)),
        start: DVector::from_vec(vec![-1.0, -1.0]),
        optimum: -99.96 + 100.0,
        minimiser: DVector::from_vec(vec![2.0, 0.0]),
    }
}

/// HS35: min 9 − 8x₁ − 6x₂ − 4x₃ + 2x₁² + 2x₂² + x₃² + 2x₁x₂ + 2x₁x₃ s.t. x₁ + x₂ + 2x₃ ≤ 3,
/// x ≥ 0. Optimum 1/9 at (4/3, 7/9, 4/9). (The constant 9 is left out of the quadratic form:
/// the reported optimum is 1/9 − 9.)
pub fn hs35() -> ClassicalProblem {
    let p = DMatrix::from_row_slice(3, 3, &[4.0, 2.0, 2.0, 2.0, 4.0, 0.0, 2.0, 0.0, 2.0]);
    let nlp = GenericNlp::new(3)
        .quadratic(p, DVector::from_vec(vec![-8.0, -6.0, -4.0]))
        .and_then(|n| {
            n.inequalities(
                DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]),
                DVector::from_vec(vec![3.0]),
            )
        })
        .and_then(|n| n.bounds(&[0.0; 3], &[f64::INFINITY; 3]));
    ClassicalProblem {
        name: "HS35",
        nlp: nlp.unwrap_or_else(|_| GenericNlp::new(3)),
        start: DVector::from_vec(vec![0.5, 0.5, 0.5]),
        optimum: 1.0 / 9.0 - 9.0,
        minimiser: DVector::from_vec(vec![4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0]),
    }
}

/// HS71: min x₁x₄(x₁ + x₂ + x₃) + x₃ s.t. x₁x₂x₃x₄ ≥ 25, Σxᵢ² = 40, 1 ≤ xᵢ ≤ 5, from
/// (1, 5, 5, 1). Optimum 17.0140173 at (1, 4.7429994, 3.8211503, 1.3794082). Nonlinear
/// objective and constraints.
pub fn hs71() -> ClassicalProblem {
    let objective: ScalarFn = Box::new(|x, g| {
        let s = x[0] + x[1] + x[2];
        g[0] = x[3] * s + x[0] * x[3];
        g[1] = x[0] * x[3];
        g[2] = x[0] * x[3] + 1.0;
        g[3] = x[0] * s;
        x[0] * x[3] * s + x[2]
    });
    let ineq: VectorFn = Box::new(|x, g, j| {
        g[0] = x[0] * x[1] * x[2] * x[3] - 25.0;
        j[(0, 0)] = x[1] * x[2] * x[3];
        j[(0, 1)] = x[0] * x[2] * x[3];
        j[(0, 2)] = x[0] * x[1] * x[3];
        j[(0, 3)] = x[0] * x[1] * x[2];
    });
    let eq: VectorFn = Box::new(|x, h, j| {
        h[0] = x.norm_squared() - 40.0;
        for i in 0..4 {
            j[(0, i)] = 2.0 * x[i];
        }
    });
    let nlp = GenericNlp::new(4)
        .nonlinear_objective_fn(objective)
        .nonlinear_inequalities(1, ineq)
        .nonlinear_equalities(1, eq)
        .bounds(&[1.0; 4], &[5.0; 4]);
    ClassicalProblem {
        name: "HS71",
        nlp: nlp.unwrap_or_else(|_| GenericNlp::new(4)),
        start: DVector::from_vec(vec![1.0, 5.0, 5.0, 1.0]),
        optimum: 17.014_017_3,
        minimiser: DVector::from_vec(vec![1.0, 4.742_999_4, 3.821_150_3, 1.379_408_2]),
    }
}

/// HS39: min −x₁ s.t. x₂ − x₁³ − x₃² = 0, x₁² − x₂ − x₄² = 0, from (2, 2, 2, 2). Optimum −1 at
/// (1, 1, 0, 0). z = 0 is feasible but not a KKT point (∇f = (−1, 0, 0, 0) is not spanned by
/// the constraint gradients there): a backend that stops there must not claim success.
pub fn hs39() -> ClassicalProblem {
    let eq: VectorFn = Box::new(|x, h, j| {
        h[0] = x[1] - x[0].powi(3) - x[2] * x[2];
        h[1] = x[0] * x[0] - x[1] - x[3] * x[3];
        j[(0, 0)] = -3.0 * x[0] * x[0];
        j[(0, 1)] = 1.0;
        j[(0, 2)] = -2.0 * x[2];
        j[(1, 0)] = 2.0 * x[0];
        j[(1, 1)] = -1.0;
        j[(1, 3)] = -2.0 * x[3];
    });
    let nlp = GenericNlp::new(4)
        .quadratic(
            DMatrix::zeros(4, 4),
            DVector::from_vec(vec![-1.0, 0.0, 0.0, 0.0]),
        )
        .map(|n| n.nonlinear_equalities(2, eq));
    ClassicalProblem {
        name: "HS39",
        nlp: nlp.unwrap_or_else(|_| GenericNlp::new(4)),
        start: DVector::from_vec(vec![2.0; 4]),
        optimum: -1.0,
        minimiser: DVector::from_vec(vec![1.0, 1.0, 0.0, 0.0]),
    }
}

/// Every classical problem of the suite.
pub fn classical_problems() -> Vec<ClassicalProblem> {
    vec![hs21(), hs35(), hs39(), hs71()]
}

/// Solve a classical problem from its standard start with `solve_raw` and measure the
/// answer: a claimed success must be feasible within [`TOL`], a KKT point within [`KKT_TOL`]
/// ([`truss_opt::stationarity`]), reach the published optimum within 1e-5·(1 + |f*|) (they
/// carry 7–8 significant digits) and the minimiser within 1e-3. `Ok(false)` when the backend
/// refuses the problem's form, `Err` with the measurement otherwise.
pub fn measure_classical(make: MakeSolver, cp: &ClassicalProblem) -> Result<bool, String> {
    let mut solver = make();
    let raw = match solver.solve_raw(&cp.nlp, &cp.start) {
        Ok(r) => r,
        Err(OptError::Unsupported { .. }) => return Ok(false),
        Err(e) => return Err(format!("{} on {}: {e}", solver.name(), cp.name)),
    };
    let who = format!("{} on {}", solver.name(), cp.name);
    if !raw.status.is_solved() {
        return Err(format!("{who}: status {}", raw.status));
    }
    if raw.z.len() != cp.nlp.num_vars() {
        return Err(format!("{who}: {} variables returned", raw.z.len()));
    }
    let violation = cp
        .nlp
        .max_violation(&raw.z)
        .map_err(|e| format!("{who}: {e}"))?;
    if !(violation <= TOL) {
        return Err(format!(
            "{who}: claimed {} with violation {violation:.3e}",
            raw.status
        ));
    }
    let kkt =
        truss_opt::stationarity(&cp.nlp, &raw.z, 10.0 * TOL).map_err(|e| format!("{who}: {e}"))?;
    if !(kkt.residual <= KKT_TOL) {
        return Err(format!(
            "{who}: claimed {} at a non-stationary point (KKT residual {:.3e}, z = {})",
            raw.status,
            kkt.residual,
            raw.z.transpose()
        ));
    }
    let f = cp.nlp.total_objective(&raw.z).unwrap_or(f64::NAN);
    if !((f - cp.optimum).abs() <= 1e-5 * (1.0 + cp.optimum.abs())) {
        return Err(format!("{who}: f = {f}, f* = {}", cp.optimum));
    }
    if !((&raw.z - &cp.minimiser).amax() <= 1e-3) {
        return Err(format!("{who}: x = {}", raw.z.transpose()));
    }
    Ok(true)
}

/// [`measure_classical`], panicking on a failed measurement. Returns `false` (skipped) when
/// the backend refuses the problem's form.
pub fn check_classical(make: MakeSolver, cp: &ClassicalProblem) -> bool {
    match measure_classical(make, cp) {
        Ok(b) => b,
        Err(e) => panic!("{e}"),
    }
}

/// **Classical problems.** Every problem of [`classical_problems`] the backend accepts is
/// solved to its published optimum at a KKT point, and it accepts at least three of the four.
pub fn classical_optima(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "classical problems";
    let mut accepted = 0;
    for cp in classical_problems() {
        match measure_classical(make, &cp) {
            Ok(true) => accepted += 1,
            Ok(false) => {}
            Err(message) => {
                return Err(Failure {
                    property: P,
                    seed: suite.seed,
                    message,
                })
            }
        }
    }
    if accepted < 3 {
        return Err(Failure {
            property: P,
            seed: suite.seed,
            message: format!("the backend accepted only {accepted} of HS21, HS35, HS39, HS71"),
        });
    }
    Ok(Report {
        cases: 4,
        solved: accepted,
        notes: vec![],
    })
}

/// A problem whose data are not finite.
pub struct BadProblem {
    /// What is wrong.
    pub what: &'static str,
    /// The problem.
    pub nlp: GenericNlp,
}

/// HS21's feasible set with one datum replaced by NaN (in P, q, A_in, b_in, A_eq), or with a
/// nonlinear row or objective term whose callback returns NaN.
pub fn bad_data_problems() -> Vec<BadProblem> {
    let base = || {
        GenericNlp::new(2)
            .bounds(&[2.0, -50.0], &[50.0, 50.0])
            .unwrap_or_else(|_| GenericNlp::new(2))
    };
    let p = DMatrix::from_diagonal(&DVector::from_vec(vec![0.02, 2.0]));
    let mut nan_p = p.clone();
    nan_p[(1, 1)] = f64::NAN;
    let a = DMatrix::from_row_slice(1, 2, &[-10.0, 1.0]);
    let mut nan_a = a.clone();
    nan_a[(0, 0)] = f64::NAN;
    let q = DVector::zeros(2);
    let nan_q = DVector::from_vec(vec![0.0, f64::NAN]);
    let b = DVector::from_vec(vec![-10.0]);
    let nan_g: VectorFn = Box::new(|x, g, j| {
        g[0] = f64::NAN;
        j[(0, 0)] = x[0];
    });
    let nan_f: ScalarFn = Box::new(|_, g| {
        g[0] = f64::NAN;
        f64::NAN
    });
    let list: Vec<(&'static str, Result<GenericNlp, OptError>)> = vec![
        ("NaN in P", base().quadratic(nan_p, q.clone())),
        ("NaN in q", base().quadratic(p.clone(), nan_q)),
        (
            "NaN in A_in",
            base()
                .quadratic(p.clone(), q.clone())
                .and_then(|n| n.inequalities(nan_a.clone(), b.clone())),
        ),
        (
            "NaN in A_eq",
            base()
                .quadratic(p.clone(), q.clone())
                .and_then(|n| n.equalities(nan_a, DVector::from_vec(vec![1.0]))),
        ),
        (
            "NaN from g",
            base()
                .quadratic(p.clone(), q.clone())
                .map(|n| n.nonlinear_inequalities(1, nan_g)),
        ),
        (
            "NaN from f",
            base()
                .quadratic(p, q)
                .map(|n| n.nonlinear_objective_fn(nan_f)),
        ),
    ];
    list.into_iter()
        .filter_map(|(what, nlp)| nlp.ok().map(|nlp| BadProblem { what, nlp }))
        .collect()
}

/// **Bad data.** Problems with NaN data or a NaN-returning callback give `Err(NonFinite)`
/// (or `Unsupported` for a form the backend refuses) or a status that is not solved, never a
/// claimed success.
pub fn check_bad_data(make: MakeSolver, suite: &Suite) -> Outcome {
    const P: &str = "bad data";
    let problems = bad_data_problems();
    for bp in &problems {
        let start = DVector::from_vec(vec![3.0, 0.5]);
        let mut solver = make();
        match solver.solve_raw(&bp.nlp, &start) {
            Err(OptError::NonFinite { .. }) | Err(OptError::Unsupported { .. }) => {}
            Err(e) => {
                return Err(Failure {
                    property: P,
                    seed: suite.seed,
                    message: format!(
                        "{} ({}): error {e}, expected NonFinite",
                        solver.name(),
                        bp.what
                    ),
                })
            }
            Ok(raw) if raw.status.is_solved() => {
                return Err(Failure {
                    property: P,
                    seed: suite.seed,
                    message: format!("{} ({}): claimed {}", solver.name(), bp.what, raw.status),
                })
            }
            Ok(_) => {}
        }
    }
    Ok(Report {
        cases: problems.len(),
        solved: 0,
        notes: vec![],
    })
}
