//! Hock–Schittkowski test problems in [`GenericNlp`] form, with their standard starting
//! points and published optimal objectives (Hock and Schittkowski, *Test Examples for
//! Nonlinear Programming Codes*, 1981, numbering as there).
//!
//! Quadratic objectives are given as ½zᵀPz + qᵀz (so that backends restricted to quadratic
//! objectives, osqp-linearised, can express them) and the constant term of the published
//! objective is kept apart in [`HsProblem::constant`]: the objective compared with
//! [`HsProblem::optimum`] is `total_objective(z) + constant`.

use nalgebra::{DMatrix, DVector};
use solvers::truss_opt::{GenericNlp, OptError, ScalarFn, VectorFn};

/// One Hock–Schittkowski problem.
pub struct HsProblem {
    /// Name as in the collection, "HS21".
    pub name: &'static str,
    /// The problem.
    pub nlp: GenericNlp,
    /// The standard starting point.
    pub start: DVector<f64>,
    /// Constant added to `nlp`'s objective to give the collection's objective.
    pub constant: f64,
    /// The published optimal objective (constant included).
    pub optimum: f64,
}

impl std::fmt::Debug for HsProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HsProblem")
            .field("name", &self.name)
            .field("optimum", &self.optimum)
            .finish_non_exhaustive()
    }
}

/// Names of the problems [`hs_problem`] builds, in collection order.
pub const HS_NAMES: [&str; 24] = [
    "HS1", "HS3", "HS4", "HS5", "HS6", "HS7", "HS10", "HS11", "HS12", "HS14", "HS18", "HS21",
    "HS22", "HS23", "HS28", "HS35", "HS39", "HS40", "HS43", "HS48", "HS51", "HS65", "HS71", "HS76",
];

fn v(x: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(x)
}

fn m(rows: usize, cols: usize, x: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, x)
}

const INF: f64 = f64::INFINITY;

/// The problem called `name` (one of [`HS_NAMES`]), or `None` for another name.
pub fn hs_problem(name: &str) -> Option<Result<HsProblem, OptError>> {
    let built = match name {
        "HS1" => hs1(),
        "HS3" => hs3(),
        "HS4" => hs4(),
        "HS5" => hs5(),
        "HS6" => hs6(),
        "HS7" => hs7(),
        "HS10" => hs10(),
        "HS11" => hs11(),
        "HS12" => hs12(),
        "HS14" => hs14(),
        "HS18" => hs18(),
        "HS21" => hs21(),
        "HS22" => hs22(),
        "HS23" => hs23(),
        "HS28" => hs28(),
        "HS35" => hs35(),
        "HS39" => hs39(),
        "HS40" => hs40(),
        "HS43" => hs43(),
        "HS48" => hs48(),
        "HS51" => hs51(),
        "HS65" => hs65(),
        "HS71" => hs71(),
        "HS76" => hs76(),
        _ => return None,
    };
    Some(built)
}

fn problem(
    name: &'static str,
    nlp: GenericNlp,
    start: &[f64],
    constant: f64,
    optimum: f64,
) -> Result<HsProblem, OptError> {
    Ok(HsProblem {
        name,
        nlp,
        start: v(start),
        constant,
        optimum,
    })
}

/// Rosenbrock's function with x₂ ≥ −1.5.
fn hs1() -> Result<HsProblem, OptError> {
    let f: ScalarFn = Box::new(|x, g| {
        let a = x[1] - x[0] * x[0];
        g[0] = -400.0 * x[0] * a - 2.0 * (1.0 - x[0]);
        g[1] = 200.0 * a;
        100.0 * a * a + (1.0 - x[0]).powi(2)
    });
    let nlp = GenericNlp::new(2)
        .nonlinear_objective_fn(f)
        .bounds(&[-INF, -1.5], &[INF, INF])?;
    problem("HS1", nlp, &[-2.0, 1.0], 0.0, 0.0)
}

/// x₂ + 10⁻⁵(x₂ − x₁)², x₂ ≥ 0.
fn hs3() -> Result<HsProblem, OptError> {
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[2e-5, -2e-5, -2e-5, 2e-5]), v(&[0.0, 1.0]))?
        .bounds(&[-INF, 0.0], &[INF, INF])?;
    problem("HS3", nlp, &[10.0, 1.0], 0.0, 0.0)
}

/// (x₁ + 1)³/3 + x₂, x₁ ≥ 1, x₂ ≥ 0.
fn hs4() -> Result<HsProblem, OptError> {
    let f: ScalarFn = Box::new(|x, g| {
        g[0] = (x[0] + 1.0).powi(2);
        g[1] = 1.0;
        (x[0] + 1.0).powi(3) / 3.0 + x[1]
    });
    let nlp = GenericNlp::new(2)
        .nonlinear_objective_fn(f)
        .bounds(&[1.0, 0.0], &[INF, INF])?;
    problem("HS4", nlp, &[1.125, 0.125], 0.0, 8.0 / 3.0)
}

/// sin(x₁ + x₂) + (x₁ − x₂)² − 1.5x₁ + 2.5x₂ + 1 on a box.
fn hs5() -> Result<HsProblem, OptError> {
    let f: ScalarFn = Box::new(|x, g| {
        let c = (x[0] + x[1]).cos();
        let d = x[0] - x[1];
        g[0] = c + 2.0 * d - 1.5;
        g[1] = c - 2.0 * d + 2.5;
        (x[0] + x[1]).sin() + d * d - 1.5 * x[0] + 2.5 * x[1] + 1.0
    });
    let nlp = GenericNlp::new(2)
        .nonlinear_objective_fn(f)
        .bounds(&[-1.5, -3.0], &[4.0, 3.0])?;
    let optimum = -(3f64.sqrt()) / 2.0 - std::f64::consts::PI / 3.0;
    problem("HS5", nlp, &[0.0, 0.0], 0.0, optimum)
}

/// (1 − x₁)² s.t. 10(x₂ − x₁²) = 0.
fn hs6() -> Result<HsProblem, OptError> {
    let h: VectorFn = Box::new(|x, h, j| {
        h[0] = 10.0 * (x[1] - x[0] * x[0]);
        j[(0, 0)] = -20.0 * x[0];
        j[(0, 1)] = 10.0;
    });
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[2.0, 0.0, 0.0, 0.0]), v(&[-2.0, 0.0]))?
        .nonlinear_equalities(1, h);
    problem("HS6", nlp, &[-1.2, 1.0], 1.0, 0.0)
}

/// ln(1 + x₁²) − x₂ s.t. (1 + x₁²)² + x₂² = 4.
fn hs7() -> Result<HsProblem, OptError> {
    let f: ScalarFn = Box::new(|x, g| {
        let a = 1.0 + x[0] * x[0];
        g[0] = 2.0 * x[0] / a;
        g[1] = -1.0;
        a.ln() - x[1]
    });
    let h: VectorFn = Box::new(|x, h, j| {
        let a = 1.0 + x[0] * x[0];
        h[0] = a * a + x[1] * x[1] - 4.0;
        j[(0, 0)] = 4.0 * x[0] * a;
        j[(0, 1)] = 2.0 * x[1];
    });
    let nlp = GenericNlp::new(2)
        .nonlinear_objective_fn(f)
        .nonlinear_equalities(1, h);
    problem("HS7", nlp, &[2.0, 2.0], 0.0, -(3f64.sqrt()))
}

/// x₁ − x₂ s.t. −3x₁² + 2x₁x₂ − x₂² + 1 ≥ 0.
fn hs10() -> Result<HsProblem, OptError> {
    let g: VectorFn = Box::new(|x, g, j| {
        g[0] = -3.0 * x[0] * x[0] + 2.0 * x[0] * x[1] - x[1] * x[1] + 1.0;
        j[(0, 0)] = -6.0 * x[0] + 2.0 * x[1];
        j[(0, 1)] = 2.0 * x[0] - 2.0 * x[1];
    });
    let nlp = GenericNlp::new(2)
        .quadratic(DMatrix::zeros(2, 2), v(&[1.0, -1.0]))?
        .nonlinear_inequalities(1, g);
    problem("HS10", nlp, &[-10.0, 10.0], 0.0, -1.0)
}

/// (x₁ − 5)² + x₂² − 25 s.t. −x₁² + x₂ ≥ 0.
fn hs11() -> Result<HsProblem, OptError> {
    let g: VectorFn = Box::new(|x, g, j| {
        g[0] = -x[0] * x[0] + x[1];
        j[(0, 0)] = -2.0 * x[0];
        j[(0, 1)] = 1.0;
    });
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[2.0, 0.0, 0.0, 2.0]), v(&[-10.0, 0.0]))?
        .nonlinear_inequalities(1, g);
    problem("HS11", nlp, &[4.9, 0.1], 0.0, -8.498_464_223)
}

/// 0.5x₁² + x₂² − x₁x₂ − 7x₁ − 7x₂ s.t. 25 − 4x₁² − x₂² ≥ 0.
fn hs12() -> Result<HsProblem, OptError> {
    let g: VectorFn = Box::new(|x, g, j| {
        g[0] = 25.0 - 4.0 * x[0] * x[0] - x[1] * x[1];
        j[(0, 0)] = -8.0 * x[0];
        j[(0, 1)] = -2.0 * x[1];
    });
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[1.0, -1.0, -1.0, 2.0]), v(&[-7.0, -7.0]))?
        .nonlinear_inequalities(1, g);
    problem("HS12", nlp, &[0.0, 0.0], 0.0, -30.0)
}

/// (x₁ − 2)² + (x₂ − 1)² s.t. x₁ − 2x₂ + 1 = 0, −x₁²/4 − x₂² + 1 ≥ 0.
fn hs14() -> Result<HsProblem, OptError> {
    let g: VectorFn = Box::new(|x, g, j| {
        g[0] = -0.25 * x[0] * x[0] - x[1] * x[1] + 1.0;
        j[(0, 0)] = -0.5 * x[0];
        j[(0, 1)] = -2.0 * x[1];
    });
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[2.0, 0.0, 0.0, 2.0]), v(&[-4.0, -2.0]))?
        .equalities(m(1, 2, &[1.0, -2.0]), v(&[-1.0]))?
        .nonlinear_inequalities(1, g);
    problem("HS14", nlp, &[2.0, 2.0], 5.0, 9.0 - 2.875 * 7f64.sqrt())
}

/// 0.01x₁² + x₂² s.t. x₁x₂ ≥ 25, x₁² + x₂² ≥ 25, 2 ≤ x₁ ≤ 50, 0 ≤ x₂ ≤ 50.
fn hs18() -> Result<HsProblem, OptError> {
    let g: VectorFn = Box::new(|x, g, j| {
        g[0] = x[0] * x[1] - 25.0;
        j[(0, 0)] = x[1];
        j[(0, 1)] = x[0];
        g[1] = x[0] * x[0] + x[1] * x[1] - 25.0;
        j[(1, 0)] = 2.0 * x[0];
        j[(1, 1)] = 2.0 * x[1];
    });
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[0.02, 0.0, 0.0, 2.0]), v(&[0.0, 0.0]))?
        .bounds(&[2.0, 0.0], &[50.0, 50.0])?
        .nonlinear_inequalities(2, g);
    problem("HS18", nlp, &[2.0, 2.0], 0.0, 5.0)
}

/// 0.01x₁² + x₂² − 100 s.t. 10x₁ − x₂ ≥ 10, 2 ≤ x₁ ≤ 50, −50 ≤ x₂ ≤ 50.
fn hs21() -> Result<HsProblem, OptError> {
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[0.02, 0.0, 0.0, 2.0]), v(&[0.0, 0.0]))?
        .inequalities(m(1, 2, &[-10.0, 1.0]), v(&[-10.0]))?
        .bounds(&[2.0, -50.0], &[50.0, 50.0])?;
    problem("HS21", nlp, &[-1.0, -1.0], -100.0, -99.96)
}

/// (x₁ − 2)² + (x₂ − 1)² s.t. x₁ + x₂ ≤ 2, x₂ − x₁² ≥ 0.
fn hs22() -> Result<HsProblem, OptError> {
    let g: VectorFn = Box::new(|x, g, j| {
        g[0] = -x[0] * x[0] + x[1];
        j[(0, 0)] = -2.0 * x[0];
        j[(0, 1)] = 1.0;
    });
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[2.0, 0.0, 0.0, 2.0]), v(&[-4.0, -2.0]))?
        .inequalities(m(1, 2, &[1.0, 1.0]), v(&[2.0]))?
        .nonlinear_inequalities(1, g);
    problem("HS22", nlp, &[2.0, 2.0], 5.0, 1.0)
}

/// x₁² + x₂² s.t. x₁ + x₂ ≥ 1 and four quadratic inequalities, −50 ≤ xᵢ ≤ 50.
fn hs23() -> Result<HsProblem, OptError> {
    let g: VectorFn = Box::new(|x, g, j| {
        g[0] = x[0] * x[0] + x[1] * x[1] - 1.0;
        j[(0, 0)] = 2.0 * x[0];
        j[(0, 1)] = 2.0 * x[1];
        g[1] = 9.0 * x[0] * x[0] + x[1] * x[1] - 9.0;
        j[(1, 0)] = 18.0 * x[0];
        j[(1, 1)] = 2.0 * x[1];
        g[2] = x[0] * x[0] - x[1];
        j[(2, 0)] = 2.0 * x[0];
        j[(2, 1)] = -1.0;
        g[3] = x[1] * x[1] - x[0];
        j[(3, 0)] = -1.0;
        j[(3, 1)] = 2.0 * x[1];
    });
    let nlp = GenericNlp::new(2)
        .quadratic(m(2, 2, &[2.0, 0.0, 0.0, 2.0]), v(&[0.0, 0.0]))?
        .inequalities(m(1, 2, &[-1.0, -1.0]), v(&[-1.0]))?
        .bounds(&[-50.0; 2], &[50.0; 2])?
        .nonlinear_inequalities(4, g);
    problem("HS23", nlp, &[3.0, 1.0], 0.0, 2.0)
}

/// (x₁ + x₂)² + (x₂ + x₃)² s.t. x₁ + 2x₂ + 3x₃ = 1.
fn hs28() -> Result<HsProblem, OptError> {
    let nlp = GenericNlp::new(3)
        .quadratic(
            m(3, 3, &[2.0, 2.0, 0.0, 2.0, 4.0, 2.0, 0.0, 2.0, 2.0]),
            v(&[0.0; 3]),
        )?
        .equalities(m(1, 3, &[1.0, 2.0, 3.0]), v(&[1.0]))?;
    problem("HS28", nlp, &[-4.0, 1.0, 1.0], 0.0, 0.0)
}

/// 9 − 8x₁ − 6x₂ − 4x₃ + 2x₁² + 2x₂² + x₃² + 2x₁x₂ + 2x₁x₃ s.t. x₁ + x₂ + 2x₃ ≤ 3, x ≥ 0.
fn hs35() -> Result<HsProblem, OptError> {
    let nlp = GenericNlp::new(3)
        .quadratic(
            m(3, 3, &[4.0, 2.0, 2.0, 2.0, 4.0, 0.0, 2.0, 0.0, 2.0]),
            v(&[-8.0, -6.0, -4.0]),
        )?
        .inequalities(m(1, 3, &[1.0, 1.0, 2.0]), v(&[3.0]))?
        .bounds(&[0.0; 3], &[INF; 3])?;
    problem("HS35", nlp, &[0.5, 0.5, 0.5], 9.0, 1.0 / 9.0)
}

/// −x₁ s.t. x₂ − x₁³ − x₃² = 0, x₁² − x₂ − x₄² = 0.
fn hs39() -> Result<HsProblem, OptError> {
    let h: VectorFn = Box::new(|x, h, j| {
        h[0] = x[1] - x[0].powi(3) - x[2] * x[2];
        j[(0, 0)] = -3.0 * x[0] * x[0];
        j[(0, 1)] = 1.0;
        j[(0, 2)] = -2.0 * x[2];
        h[1] = x[0] * x[0] - x[1] - x[3] * x[3];
        j[(1, 0)] = 2.0 * x[0];
        j[(1, 1)] = -1.0;
        j[(1, 3)] = -2.0 * x[3];
    });
    let nlp = GenericNlp::new(4)
        .quadratic(DMatrix::zeros(4, 4), v(&[-1.0, 0.0, 0.0, 0.0]))?
        .nonlinear_equalities(2, h);
    problem("HS39", nlp, &[2.0; 4], 0.0, -1.0)
}

/// −x₁x₂x₃x₄ s.t. x₁³ + x₂² = 1, x₁²x₄ − x₃ = 0, x₄² − x₂ = 0.
fn hs40() -> Result<HsProblem, OptError> {
    let f: ScalarFn = Box::new(|x, g| {
        g[0] = -x[1] * x[2] * x[3];
        g[1] = -x[0] * x[2] * x[3];
        g[2] = -x[0] * x[1] * x[3];
        g[3] = -x[0] * x[1] * x[2];
        -x[0] * x[1] * x[2] * x[3]
    });
    let h: VectorFn = Box::new(|x, h, j| {
        h[0] = x[0].powi(3) + x[1] * x[1] - 1.0;
        j[(0, 0)] = 3.0 * x[0] * x[0];
        j[(0, 1)] = 2.0 * x[1];
        h[1] = x[0] * x[0] * x[3] - x[2];
        j[(1, 0)] = 2.0 * x[0] * x[3];
        j[(1, 2)] = -1.0;
        j[(1, 3)] = x[0] * x[0];
        h[2] = x[3] * x[3] - x[1];
        j[(2, 1)] = -1.0;
        j[(2, 3)] = 2.0 * x[3];
    });
    let nlp = GenericNlp::new(4)
        .nonlinear_objective_fn(f)
        .nonlinear_equalities(3, h);
    problem("HS40", nlp, &[0.8; 4], 0.0, -0.25)
}

/// Rosen–Suzuki: a convex quadratic under three convex quadratic inequalities.
fn hs43() -> Result<HsProblem, OptError> {
    let g: VectorFn = Box::new(|x, g, j| {
        let s: f64 = x.iter().map(|v| v * v).sum();
        g[0] = 8.0 - s - x[0] + x[1] - x[2] + x[3];
        j[(0, 0)] = -2.0 * x[0] - 1.0;
        j[(0, 1)] = -2.0 * x[1] + 1.0;
        j[(0, 2)] = -2.0 * x[2] - 1.0;
        j[(0, 3)] = -2.0 * x[3] + 1.0;
        g[1] =
            10.0 - x[0] * x[0] - 2.0 * x[1] * x[1] - x[2] * x[2] - 2.0 * x[3] * x[3] + x[0] + x[3];
        j[(1, 0)] = -2.0 * x[0] + 1.0;
        j[(1, 1)] = -4.0 * x[1];
        j[(1, 2)] = -2.0 * x[2];
        j[(1, 3)] = -4.0 * x[3] + 1.0;
        g[2] = 5.0 - 2.0 * x[0] * x[0] - x[1] * x[1] - x[2] * x[2] - 2.0 * x[0] + x[1] + x[3];
        j[(2, 0)] = -4.0 * x[0] - 2.0;
        j[(2, 1)] = -2.0 * x[1] + 1.0;
        j[(2, 2)] = -2.0 * x[2];
        j[(2, 3)] = 1.0;
    });
    let nlp = GenericNlp::new(4)
        .quadratic(
            DMatrix::from_diagonal(&v(&[2.0, 2.0, 4.0, 2.0])),
            v(&[-5.0, -5.0, -21.0, 7.0]),
        )?
        .nonlinear_inequalities(3, g);
    problem("HS43", nlp, &[0.0; 4], 0.0, -44.0)
}

/// (x₁ − 1)² + (x₂ − x₃)² + (x₄ − x₅)² under two linear equalities.
fn hs48() -> Result<HsProblem, OptError> {
    let mut p = DMatrix::zeros(5, 5);
    p[(0, 0)] = 2.0;
    for (a, b) in [(1, 2), (3, 4)] {
        p[(a, a)] = 2.0;
        p[(b, b)] = 2.0;
        p[(a, b)] = -2.0;
        p[(b, a)] = -2.0;
    }
    let nlp = GenericNlp::new(5)
        .quadratic(p, v(&[-2.0, 0.0, 0.0, 0.0, 0.0]))?
        .equalities(
            m(2, 5, &[1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, -2.0, -2.0]),
            v(&[5.0, -3.0]),
        )?;
    problem("HS48", nlp, &[3.0, 5.0, -3.0, 2.0, -2.0], 1.0, 0.0)
}

/// (x₁ − x₂)² + (x₂ + x₃ − 2)² + (x₄ − 1)² + (x₅ − 1)² under three linear equalities.
fn hs51() -> Result<HsProblem, OptError> {
    #[rustfmt::skip]
    let p = m(5, 5, &[
        2.0, -2.0, 0.0, 0.0, 0.0,
        -2.0, 4.0, 2.0, 0.0, 0.0,
        0.0, 2.0, 2.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 2.0, 0.0,
        0.0, 0.0, 0.0, 0.0, 2.0,
    ]);
    #[rustfmt::skip]
    let a = m(3, 5, &[
        1.0, 3.0, 0.0, 0.0, 0.0,
        0.0, 0.0, 1.0, 1.0, -2.0,
        0.0, 1.0, 0.0, 0.0, -1.0,
    ]);
    let nlp = GenericNlp::new(5)
        .quadratic(p, v(&[0.0, -4.0, -4.0, -2.0, -2.0]))?
        .equalities(a, v(&[4.0, 0.0, 0.0]))?;
    problem("HS51", nlp, &[2.5, 0.5, 2.0, -1.0, 0.5], 6.0, 0.0)
}

/// (x₁ − x₂)² + (x₁ + x₂ − 10)²/9 + (x₃ − 5)² s.t. 48 − ‖x‖² ≥ 0 on a box.
fn hs65() -> Result<HsProblem, OptError> {
    let (a, b) = (2.0 + 2.0 / 9.0, -2.0 + 2.0 / 9.0);
    let g: VectorFn = Box::new(|x, g, j| {
        g[0] = 48.0 - x.norm_squared();
        for i in 0..3 {
            j[(0, i)] = -2.0 * x[i];
        }
    });
    let nlp = GenericNlp::new(3)
        .quadratic(
            m(3, 3, &[a, b, 0.0, b, a, 0.0, 0.0, 0.0, 2.0]),
            v(&[-20.0 / 9.0, -20.0 / 9.0, -10.0]),
        )?
        .bounds(&[-4.5, -4.5, -5.0], &[4.5, 4.5, 5.0])?
        .nonlinear_inequalities(1, g);
    problem(
        "HS65",
        nlp,
        &[-5.0, 5.0, 0.0],
        100.0 / 9.0 + 25.0,
        0.953_528_856_7,
    )
}

/// x₁x₄(x₁ + x₂ + x₃) + x₃ s.t. x₁x₂x₃x₄ ≥ 25, ‖x‖² = 40, 1 ≤ xᵢ ≤ 5.
fn hs71() -> Result<HsProblem, OptError> {
    let f: ScalarFn = Box::new(|x, g| {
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
        .nonlinear_objective_fn(f)
        .nonlinear_inequalities(1, ineq)
        .nonlinear_equalities(1, eq)
        .bounds(&[1.0; 4], &[5.0; 4])?;
    problem("HS71", nlp, &[1.0, 5.0, 5.0, 1.0], 0.0, 17.014_017_3)
}

/// A convex quadratic under three linear inequalities, x ≥ 0.
fn hs76() -> Result<HsProblem, OptError> {
    #[rustfmt::skip]
    let p = m(4, 4, &[
        2.0, 0.0, -1.0, 0.0,
        0.0, 1.0, 0.0, 0.0,
        -1.0, 0.0, 2.0, 1.0,
        0.0, 0.0, 1.0, 1.0,
    ]);
    #[rustfmt::skip]
    let a = m(3, 4, &[
        1.0, 2.0, 1.0, 1.0,
        3.0, 1.0, 2.0, -1.0,
        0.0, -1.0, -4.0, 0.0,
    ]);
    let nlp = GenericNlp::new(4)
        .quadratic(p, v(&[-1.0, -3.0, 1.0, -1.0]))?
        .inequalities(a, v(&[5.0, 4.0, -1.5]))?
        .bounds(&[0.0; 4], &[INF; 4])?;
    problem("HS76", nlp, &[0.5; 4], 0.0, -4.681_818_181)
}

#[cfg(test)]
mod tests {
    use super::*;
    use solvers::truss_opt::NlpProblem;

    /// Every analytic gradient and Jacobian against central differences at the start and
    /// at a shifted point (step 1e-6; the error of a central difference is O(h²) times the
    /// third derivative, so 1e-5 relative is ample for these polynomial/trigonometric terms).
    #[test]
    fn derivatives_match_finite_differences() {
        for name in HS_NAMES {
            let p = hs_problem(name).expect("known").expect("builds");
            let n = p.nlp.num_vars();
            for shift in [0.0, 0.37] {
                let z = p.start.map(|s| s + shift);
                let grad = p.nlp.total_gradient(&z).expect("gradient");
                let (mg, mh) = (p.nlp.num_nonlinear(), p.nlp.num_nonlinear_eq());
                let (mut g, mut jg) = (DVector::zeros(mg), DMatrix::zeros(mg, n));
                let (mut h, mut jh) = (DVector::zeros(mh), DMatrix::zeros(mh, n));
                p.nlp.nonlinear(&z, &mut g, &mut jg).expect("g");
                p.nlp.nonlinear_eq(&z, &mut h, &mut jh).expect("h");
                let step = 1e-6;
                for i in 0..n {
                    let mut a = z.clone();
                    let mut b = z.clone();
                    a[i] += step;
                    b[i] -= step;
                    let fd = (p.nlp.total_objective(&a).expect("f")
                        - p.nlp.total_objective(&b).expect("f"))
                        / (2.0 * step);
                    let tol = 1e-5 * (1.0 + grad[i].abs());
                    assert!(
                        (fd - grad[i]).abs() <= tol,
                        "{name} ∂f/∂x{i}: {fd} vs {}",
                        grad[i]
                    );
                    let (mut ga, mut gb) = (DVector::zeros(mg), DVector::zeros(mg));
                    let mut tmp = DMatrix::zeros(mg, n);
                    p.nlp.nonlinear(&a, &mut ga, &mut tmp).expect("g");
                    p.nlp.nonlinear(&b, &mut gb, &mut tmp).expect("g");
                    for r in 0..mg {
                        let fd = (ga[r] - gb[r]) / (2.0 * step);
                        let tol = 1e-5 * (1.0 + jg[(r, i)].abs());
                        assert!((fd - jg[(r, i)]).abs() <= tol, "{name} ∂g{r}/∂x{i}");
                    }
                    let (mut ha, mut hb) = (DVector::zeros(mh), DVector::zeros(mh));
                    let mut tmp = DMatrix::zeros(mh, n);
                    p.nlp.nonlinear_eq(&a, &mut ha, &mut tmp).expect("h");
                    p.nlp.nonlinear_eq(&b, &mut hb, &mut tmp).expect("h");
                    for r in 0..mh {
                        let fd = (ha[r] - hb[r]) / (2.0 * step);
                        let tol = 1e-5 * (1.0 + jh[(r, i)].abs());
                        assert!((fd - jh[(r, i)]).abs() <= tol, "{name} ∂h{r}/∂x{i}");
                    }
                }
            }
        }
    }

    /// The published minimisers where they have a closed form: feasible, and the objective
    /// there (constant included) equals the published optimum.
    #[test]
    fn published_minimisers_attain_the_published_optima() {
        let s7 = 7f64.sqrt();
        let known: [(&str, Vec<f64>); 12] = [
            ("HS1", vec![1.0, 1.0]),
            ("HS4", vec![1.0, 0.0]),
            ("HS6", vec![1.0, 1.0]),
            ("HS7", vec![0.0, 3f64.sqrt()]),
            ("HS10", vec![0.0, 1.0]),
            ("HS12", vec![2.0, 3.0]),
            ("HS14", vec![0.5 * (s7 - 1.0), 0.25 * (s7 + 1.0)]),
            ("HS18", vec![250f64.sqrt(), 2.5f64.sqrt()]),
            ("HS22", vec![1.0, 1.0]),
            ("HS28", vec![0.5, -0.5, 0.5]),
            ("HS43", vec![0.0, 1.0, 2.0, -1.0]),
            (
                "HS40",
                vec![
                    2f64.powf(-1.0 / 3.0),
                    2f64.powf(-0.5),
                    2f64.powf(-11.0 / 12.0),
                    2f64.powf(-0.25),
                ],
            ),
        ];
        for (name, x) in known {
            let p = hs_problem(name).expect("known").expect("builds");
            let z = DVector::from_vec(x);
            let f = p.nlp.total_objective(&z).expect("f") + p.constant;
            assert!(
                (f - p.optimum).abs() <= 1e-9 * (1.0 + p.optimum.abs()),
                "{name}: {f}"
            );
            assert!(
                p.nlp.max_violation(&z).expect("v") <= 1e-9,
                "{name} infeasible"
            );
        }
    }
}
