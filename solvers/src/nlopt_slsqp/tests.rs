//! Tests of the nlopt-slsqp backend: truss steps against the KKT oracle, classical problems, statuses and reuse.

use nalgebra::{DMatrix, DVector};
use truss_opt::truss_model::{testbed_2d, Truss};
use truss_opt::{
    Barrier, GenericNlp, KktOracle, NlpProblem, NlpSolver, Problem, Result, SolverSettings, Status,
    StepInput,
};

use super::NloptSlsqp;

fn solver() -> NloptSlsqp {
    NloptSlsqp::new(SolverSettings::default())
}

/// The zero-first start order (`StartPolicy::ZeroFirst`), which the start-order tests pin.
fn zero_first() -> NloptSlsqp {
    NloptSlsqp::new(SolverSettings {
        start: truss_opt::StartPolicy::ZeroFirst,
        ..SolverSettings::default()
    })
}

fn vector(v: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(v)
}

/// The paper's step on testbed-2d at pose `x` with target velocity `v`.
fn step<'a>(
    truss: &'a Truss,
    x: &DVector<f64>,
    v: &[f64],
    failed: Vec<usize>,
) -> Result<Problem<'a>> {
    let mut problem = Problem::paper(truss, failed);
    problem.set_state(&StepInput::new(x.clone(), vector(v)))?;
    Ok(problem)
}

/// Testbed-2d with V6 lowered to `d` m above the line V5–V4: triangle T3 nearly flat,
/// σ_crit = 0.0759 for d = 0.03 (about 1.5 σ_min).
fn flattened_pose(truss: &Truss, d: f64) -> DVector<f64> {
    let mut x = truss.nominal_pose().clone();
    x[truss.coord(truss.target(), 1)] = 3f64.sqrt() / 2.0 + d;
    x
}

#[test]
fn equality_only_step_matches_kkt_oracle() -> Result<()> {
    let truss = testbed_2d();
    let mut problem = step(&truss, truss.nominal_pose(), &[0.02, 0.01], vec![0])?;
    assert_eq!(problem.remove("barrier"), 1);
    problem.set_state(&StepInput::new(
        truss.nominal_pose().clone(),
        vector(&[0.02, 0.01]),
    ))?;
    let ours = solver().solve(&problem, None)?;
    let exact = KktOracle::new().solve(&problem, None)?;
    assert_eq!(exact.status, Status::Solved);
    assert_eq!(ours.status, Status::Solved, "{ours:?}");
    // z to 1e-6 (m/s), as asked of every backend; SLSQP's final steps are superlinear, so the
    // stop on |Δf| < 1e-14 leaves an error far below it.
    let dz = (&ours.z - &exact.z).amax();
    assert!(dz <= 1e-6, "|Δz| = {dz:e}");
    // Objective ~1e-3 here; agreement to 1e-8 relative (the cross-backend bound is 1e-6).
    let rel = (ours.objective - exact.objective).abs() / exact.objective.abs().max(1e-12);
    assert!(
        rel <= 1e-8,
        "objective {} vs {}",
        ours.objective,
        exact.objective
    );
    assert!(ours.max_violation <= 1e-9, "{}", ours.max_violation);
    assert!(
        ours.iterations >= 1 && ours.iterations <= 20,
        "{}",
        ours.iterations
    );
    Ok(())
}

#[test]
fn barrier_holds_at_a_near_boundary_pose() -> Result<()> {
    let truss = testbed_2d();
    let x = flattened_pose(&truss, 0.03);
    let h_now = truss.sigma_crit(&x)? - 0.05;
    assert!(
        h_now > 0.0 && h_now < 0.05,
        "pose not near the boundary: h = {h_now}"
    );
    // Pushing V6 down flattens T3 further: without the barrier σ_crit(x⁺) ≈ 0.025.
    let v = [0.0, -0.05];
    let mut problem = step(&truss, &x, &v, vec![])?;
    let sol = solver().solve(&problem, None)?;
    assert_eq!(sol.status, Status::Solved, "{sol:?}");
    assert!(
        sol.violation_of("barrier").is_some_and(|w| w <= 1e-6),
        "{sol:?}"
    );
    let alpha = Barrier::default().alpha();
    let h_next = truss.sigma_crit(&(&x + &sol.xdot * 0.5))? - 0.05;
    assert!(
        h_next >= (1.0 - alpha) * h_now - 1e-6,
        "h⁺ = {h_next}, h = {h_now}"
    );
    // The barrier is active: the constraint is tight, and the unconstrained step breaks it.
    assert!(
        h_next - (1.0 - alpha) * h_now <= 1e-7,
        "barrier not active: h⁺ = {h_next}"
    );
    problem.remove("barrier");
    problem.set_state(&StepInput::new(x.clone(), vector(&v)))?;
    let free = solver().solve(&problem, None)?;
    let h_free = truss.sigma_crit(&(&x + &free.xdot * 0.5))? - 0.05;
    assert!(
        h_free < (1.0 - alpha) * h_now - 1e-3,
        "h⁺ without barrier = {h_free}"
    );
    assert!(sol.objective > free.objective);
    Ok(())
}

/// First-order optimality of the barrier solution, independently of NLopt: the objective
/// gradient lies in the span of the equality rows and the active barrier rows, with a
/// non-negative barrier multiplier (∇f + A_eqᵀ y − ∇gᵀ μ = 0, μ ≥ 0).
#[test]
fn barrier_solution_is_a_kkt_point_and_warm_start_agrees() -> Result<()> {
    let truss = testbed_2d();
    let x = flattened_pose(&truss, 0.03);
    let problem = step(&truss, &x, &[0.0, -0.05], vec![])?;
    let mut slsqp = solver();
    let cold = slsqp.solve(&problem, None)?;
    let n = problem.num_vars();
    let m = problem.num_nonlinear();
    let mut g = DVector::zeros(m);
    let mut jac = DMatrix::zeros(m, n);
    problem.nonlinear(&cold.z, &mut g, &mut jac)?;
    let active: Vec<usize> = (0..m).filter(|&j| g[j] <= 1e-7).collect();
    assert!(!active.is_empty(), "no active barrier row: {g}");
    let m_eq = problem.num_eq();
    let mut basis = DMatrix::zeros(n, m_eq + active.len());
    basis
        .columns_mut(0, m_eq)
        .copy_from(&problem.a_eq().transpose());
    for (k, &j) in active.iter().enumerate() {
        basis.set_column(m_eq + k, &(-jac.row(j).transpose()));
    }
    let grad = problem.objective_gradient(&cold.z);
    let y = basis
        .clone()
        .svd(true, true)
        .solve(&(-&grad), 1e-12)
        .map_err(|e| truss_opt::OptError::Backend {
            backend: "test".into(),
            message: e.into(),
        })?;
    let stationarity = (&grad + &basis * &y).amax();
    // ‖∇f‖ ~ 1e-2 here; 1e-7 is the default opt_tol.
    assert!(stationarity <= 1e-7, "KKT residual {stationarity:e}");
    for k in 0..active.len() {
        assert!(
            y[m_eq + k] >= -1e-9,
            "negative barrier multiplier {}",
            y[m_eq + k]
        );
    }
    // Warm start from the solution itself and from a perturbed point: same optimum.
    for shift in [0.0, 1e-3] {
        let warm = slsqp.solve(&problem, Some(&cold.z.add_scalar(shift)))?;
        assert_eq!(warm.status, Status::Solved);
        let rel = (warm.objective - cold.objective).abs() / cold.objective.abs();
        assert!(
            rel <= 1e-6,
            "warm {} vs cold {}",
            warm.objective,
            cold.objective
        );
    }
    Ok(())
}

#[test]
fn five_broken_rollers_are_infeasible() -> Result<()> {
    let truss = testbed_2d();
    let problem = step(
        &truss,
        truss.nominal_pose(),
        &[0.02, 0.01],
        vec![0, 1, 2, 3, 4],
    )?;
    let sol = solver().solve(&problem, None)?;
    assert_eq!(sol.status, Status::Infeasible, "{sol:?}");
    assert_eq!(sol.iterations, 0, "detected before any iteration");
    Ok(())
}

fn hs21() -> Result<GenericNlp> {
    GenericNlp::new(2)
        .quadratic(
            DMatrix::from_diagonal(&vector(&[0.02, 2.0])),
            DVector::zeros(2),
        )?
        .nonlinear_objective_fn(Box::new(|_, _| -100.0))
        .inequalities(
            DMatrix::from_row_slice(1, 2, &[-10.0, 1.0]),
            vector(&[-10.0]),
        )?
        .bounds(&[2.0, -50.0], &[50.0, 50.0])
}

fn hs35() -> Result<GenericNlp> {
    let p = DMatrix::from_row_slice(3, 3, &[4.0, 2.0, 2.0, 2.0, 4.0, 0.0, 2.0, 0.0, 2.0]);
    GenericNlp::new(3)
        .quadratic(p, vector(&[-8.0, -6.0, -4.0]))?
        .nonlinear_objective_fn(Box::new(|_, _| 9.0))
        .inequalities(
            DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]),
            vector(&[3.0]),
        )?
        .bounds(&[0.0; 3], &[f64::INFINITY; 3])
}

fn hs71() -> Result<GenericNlp> {
    GenericNlp::new(4)
        .nonlinear_objective_fn(Box::new(|z, grad| {
            let s = z[0] + z[1] + z[2];
            grad[0] = z[3] * (s + z[0]);
            grad[1] = z[0] * z[3];
            grad[2] = z[0] * z[3] + 1.0;
            grad[3] = z[0] * s;
            z[0] * z[3] * s + z[2]
        }))
        .nonlinear_inequalities(
            1,
            Box::new(|z, g, jac| {
                g[0] = z[0] * z[1] * z[2] * z[3] - 25.0;
                for i in 0..4 {
                    jac[(0, i)] = (0..4).filter(|&k| k != i).map(|k| z[k]).product();
                }
            }),
        )
        .nonlinear_equalities(
            1,
            Box::new(|z, h, jac| {
                h[0] = z.norm_squared() - 40.0;
                for i in 0..4 {
                    jac[(0, i)] = 2.0 * z[i];
                }
            }),
        )
        .bounds(&[1.0; 4], &[5.0; 4])
}

/// Solve a classical problem and check its optimum (objective to 1e-6 relative, z to 1e-5:
/// the optima are isolated and well conditioned).
fn check_classical(
    problem: &GenericNlp,
    start: &[f64],
    f_star: f64,
    z_star: &[f64],
) -> Result<usize> {
    let (raw, violation) = solver().solve_generic(problem, &vector(start))?;
    assert_eq!(raw.status, Status::Solved, "{raw:?}");
    assert!(violation <= 1e-7, "violation {violation:e}");
    let f = problem.total_objective(&raw.z)?;
    assert!(
        (f - f_star).abs() <= 1e-6 * f_star.abs().max(1.0),
        "f = {f}, f* = {f_star}"
    );
    assert!((&raw.z - vector(z_star)).amax() <= 1e-5, "z = {}", raw.z);
    assert!(raw.multipliers.is_none());
    Ok(raw.iterations)
}

#[test]
fn hock_schittkowski_21() -> Result<()> {
    check_classical(&hs21()?, &[-1.0, -1.0], -99.96, &[2.0, 0.0]).map(|_| ())
}

#[test]
fn hock_schittkowski_35() -> Result<()> {
    let z = [4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0];
    check_classical(&hs35()?, &[0.5, 0.5, 0.5], 1.0 / 9.0, &z).map(|_| ())
}

#[test]
fn hock_schittkowski_71() -> Result<()> {
    let z = [1.0, 4.742_999_4, 3.821_150_3, 1.379_408_2];
    check_classical(&hs71()?, &[1.0, 5.0, 5.0, 1.0], 17.014_017_3, &z).map(|_| ())
}

#[test]
fn iteration_cap_is_iteration_limit() -> Result<()> {
    let mut capped = NloptSlsqp::new(SolverSettings {
        max_iter: 2,
        ..SolverSettings::default()
    });
    let (raw, _) = capped.solve_generic(&hs71()?, &vector(&[1.0, 5.0, 5.0, 1.0]))?;
    assert_eq!(raw.status, Status::IterationLimit);
    assert_eq!(raw.iterations, 2);
    assert!(raw.z.iter().all(|v| v.is_finite()));
    Ok(())
}

#[test]
fn nan_from_a_callback_is_numerical_failure() -> Result<()> {
    // g is NaN on z1 < 0.5, where min ‖z‖² pulls the iterates: from the start (1, 1) the
    // first step crosses into it; from zero the very first evaluation is NaN.
    let problem = GenericNlp::new(2)
        .quadratic(DMatrix::identity(2, 2), DVector::zeros(2))?
        .nonlinear_inequalities(
            1,
            Box::new(|z, g, jac| {
                g[0] = if z[0] < 0.5 { f64::NAN } else { 2.0 - z[0] };
                jac[(0, 0)] = -1.0;
            }),
        );
    for start in [[1.0, 1.0], [0.0, 0.0]] {
        let mut slsqp = NloptSlsqp::new(SolverSettings {
            start: truss_opt::StartPolicy::ZeroFirst,
            ..SolverSettings::default()
        })
        .with_hessian_scaling(false);
        let (raw, _) = slsqp.solve_generic(&problem, &vector(&start))?;
        assert_eq!(raw.status, Status::NumericalFailure, "from {start:?}");
        assert!(raw.iterations <= 1, "halted at once: {}", raw.iterations);
        assert!(raw.z.iter().all(|v| v.is_finite()));
        let (raw, _) = zero_first().solve_generic(&problem, &vector(&start))?;
        assert_eq!(
            raw.status,
            Status::NumericalFailure,
            "scaled, from {start:?}"
        );
    }
    Ok(())
}

#[test]
fn redundant_equalities_are_solved() -> Result<()> {
    // min ‖z − (1, 2, 3)‖² s.t. z1 + z2 = 1 stated three times (rank 1): z = (0, 1, 3).
    let a = DMatrix::from_row_slice(3, 3, &[1.0, 1.0, 0.0, 2.0, 2.0, 0.0, 1.0, 1.0, 0.0]);
    let problem = GenericNlp::new(3)
        .quadratic(DMatrix::identity(3, 3) * 2.0, vector(&[-2.0, -4.0, -6.0]))?
        .equalities(a, vector(&[1.0, 2.0, 1.0]))?;
    let (raw, violation) = solver().solve_generic(&problem, &DVector::zeros(3))?;
    assert_eq!(raw.status, Status::Solved, "{raw:?}");
    assert!(violation <= 1e-9);
    assert!(
        (&raw.z - vector(&[0.0, 1.0, 3.0])).amax() <= 1e-7,
        "{}",
        raw.z
    );
    Ok(())
}

#[test]
fn jointly_infeasible_inequalities_are_infeasible() -> Result<()> {
    // z1 + z2 = 1 with z1 − z2 ≤ −2 and z1 + 3 z2 ≤ 0: the two rows force z2 ≥ 1.5 and
    // z2 ≤ −0.5 along the equality. Consistent equalities, so only phase 1 can tell.
    let general = GenericNlp::new(2)
        .quadratic(DMatrix::identity(2, 2), DVector::zeros(2))?
        .equalities(DMatrix::from_row_slice(1, 2, &[1.0, 1.0]), vector(&[1.0]))?
        .inequalities(
            DMatrix::from_row_slice(2, 2, &[1.0, -1.0, 1.0, 3.0]),
            vector(&[-2.0, 0.0]),
        )?;
    // Bounds against the equality: z1, z2 ≤ 0.2 but z1 + z2 = 1.
    let bounds = GenericNlp::new(2)
        .quadratic(DMatrix::identity(2, 2), DVector::zeros(2))?
        .equalities(DMatrix::from_row_slice(1, 2, &[1.0, 1.0]), vector(&[1.0]))?
        .bounds(&[f64::NEG_INFINITY; 2], &[0.2; 2])?;
    // A nonlinear row against the equality: ‖z‖² ≤ 0.1 but z1 + z2 = 1 needs ‖z‖² ≥ 0.5.
    let ball = GenericNlp::new(2)
        .quadratic(DMatrix::identity(2, 2), DVector::zeros(2))?
        .equalities(DMatrix::from_row_slice(1, 2, &[1.0, 1.0]), vector(&[1.0]))?
        .nonlinear_inequalities(
            1,
            Box::new(|z, g, jac| {
                g[0] = 0.1 - z.norm_squared();
                jac[(0, 0)] = -2.0 * z[0];
                jac[(0, 1)] = -2.0 * z[1];
            }),
        );
    for (name, problem) in [("general", &general), ("bounds", &bounds), ("ball", &ball)] {
        let (raw, violation) = solver().solve_generic(problem, &DVector::zeros(2))?;
        assert_eq!(raw.status, Status::Infeasible, "{name}: {raw:?}");
        assert!(violation > 1e-3, "{name}: violation {violation}");
    }
    Ok(())
}

#[test]
fn workspace_reuse_across_shapes_gives_identical_results() -> Result<()> {
    let truss = testbed_2d();
    let x = flattened_pose(&truss, 0.03);
    let problem = step(&truss, &x, &[0.0, -0.05], vec![])?;
    let hs = hs71()?;
    let start = vector(&[1.0, 5.0, 5.0, 1.0]);
    let fresh_truss = solver().solve(&problem, None)?;
    let fresh_hs = solver().solve_generic(&hs, &start)?.0;
    let mut shared = solver();
    for _ in 0..2 {
        let a = shared.solve(&problem, None)?;
        let b = shared.solve_generic(&hs, &start)?.0;
        assert_eq!(a.z, fresh_truss.z);
        assert_eq!(a.iterations, fresh_truss.iterations);
        assert_eq!(b, fresh_hs);
    }
    Ok(())
}

/// Regression: a pose reached by 145 Euler steps of the target at (0.05, 0) m/s from the
/// nominal pose, with the previous step's z as warm start. From that start alone SLSQP's
/// iterates stay infeasible and a phase 1 from there ends in a basin whose optimum is 125×
/// worse (11.9 against 0.0949); the warm-started solve must return the zero-start optimum.
#[test]
fn warm_start_into_a_bad_basin_still_solves() -> Result<()> {
    let truss = testbed_2d();
    let x = vector(&[
        -9.499688000337634e-18,
        -6.632009531000383e-17,
        1.2138335696077605,
        0.6708316108497298,
        2.963322419971526,
        2.098774981701602e-17,
        3.455701826099595,
        1.51030203242874,
        2.411382601466813,
        0.8966197965003646,
        4.599999999999998,
        1.7320508075688772,
    ]);
    let warm = vector(&[
        6.938892365879924e-18,
        1.7347231398427442e-18,
        0.009216899441518184,
        -0.08780028822020086,
        0.1028917028241732,
        -6.071532843177363e-18,
        0.14977421882642228,
        -0.17137267692641667,
        0.03807055567223533,
        -0.07883132323854938,
        0.05,
        -1.3781171815556228e-23,
    ]);
    let problem = step(&truss, &x, &[0.05, 0.0], vec![])?;
    let cold = zero_first().solve(&problem, None)?;
    let warmed = zero_first().solve(&problem, Some(&warm))?;
    assert_eq!(cold.status, Status::Solved, "{cold:?}");
    assert_eq!(warmed.status, Status::Solved, "{warmed:?}");
    // Same optimum (a worse local one from the warm start's basin is 125× higher).
    let rel = (warmed.objective - cold.objective).abs() / cold.objective.abs();
    assert!(
        rel <= 1e-6,
        "warm {} vs cold {}",
        warmed.objective,
        cold.objective
    );
    Ok(())
}
/// Regression: an equality-only step (octahedron-chain-2, rollers 4 and 5 broken) where
/// nalgebra's SVD of the 45 × 45 KKT matrix fails to recompose it (error 1.3e-3,
/// dimforge/nalgebra#1172): a plain SVD solve of it misjudged it infeasible (the unrefined
/// [`KktOracle`] did, in the conformance suite). The KKT matrix is
/// nonsingular (A_eq has full row rank, the reduced Hessian's smallest eigenvalue is
/// 0.26): the reference here is an LU solve of it, and `checked_svd` must refuse the bad
/// factors.
#[test]
fn agrees_with_an_lu_kkt_solve_where_the_svd_fails() -> Result<()> {
    let truss = truss_opt::truss_model::named("octahedron-chain-2")?;
    let x = vector(&[
        0.0,
        0.0,
        0.1,
        1.000658046352271,
        0.0,
        0.1,
        0.501046919186243,
        0.8654201203889209,
        0.1,
        0.5009864204180486,
        -0.2905163268160048,
        0.915237922578462,
        -0.0010373549260674355,
        0.5767724417980399,
        0.9160659627396501,
        0.9974040134185088,
        0.5769279646914013,
        0.9182249946014465,
        -0.0007004470732347433,
        -0.005219204802203048,
        1.7315033624282137,
        1.001576751002224,
        -0.006312630833232401,
        1.730536388274094,
        0.497981226897864,
        0.8577524901208519,
        1.7376214311487188,
    ]);
    let mut problem = Problem::paper(&truss, vec![3, 4]);
    problem.remove("barrier");
    problem.set_state(&StepInput::new(x, vector(&[0.0, 0.0, -0.005])))?;
    let (n, m) = (problem.num_vars(), problem.num_eq());
    let mut kkt = DMatrix::zeros(n + m, n + m);
    kkt.view_mut((0, 0), (n, n)).copy_from(problem.p());
    kkt.view_mut((n, 0), (m, n)).copy_from(problem.a_eq());
    kkt.view_mut((0, n), (n, m))
        .copy_from(&problem.a_eq().transpose());
    let mut rhs = DVector::zeros(n + m);
    rhs.rows_mut(0, n).copy_from(&(-problem.q()));
    rhs.rows_mut(n, m).copy_from(problem.b_eq());
    if let Some((u, sigma, v_t)) = super::layout::checked_svd(&kkt) {
        let error = (u * DMatrix::from_diagonal(&sigma) * v_t - &kkt).amax();
        assert!(
            error <= 1e-9,
            "accepted an SVD with recomposition error {error:e}"
        );
    }
    let exact = kkt
        .clone()
        .lu()
        .solve(&rhs)
        .ok_or(truss_opt::OptError::NoState)?;
    assert!((&kkt * &exact - &rhs).amax() <= 1e-12);
    for scaling in [true, false] {
        let mut slsqp = NloptSlsqp::new(SolverSettings::default()).with_hessian_scaling(scaling);
        let sol = slsqp.solve(&problem, None)?;
        assert_eq!(sol.status, Status::Solved, "scaling {scaling}");
        // Same bounds as the equality-only oracle test above.
        let dz = (&sol.z - exact.rows(0, n)).amax();
        assert!(dz <= 1e-6, "scaling {scaling}: |Δz| = {dz:e}");
        let f = problem.objective_value(&exact.rows(0, n).into_owned());
        assert!(
            (sol.objective - f).abs() <= 1e-8 * f.abs(),
            "{} vs {f}",
            sol.objective
        );
    }
    Ok(())
}

#[test]
fn infinite_right_hand_sides() -> Result<()> {
    // z1 + z2 ≤ +∞ is vacuous; z1 + z2 ≤ −∞ cannot hold.
    let make = |b: f64| -> Result<GenericNlp> {
        GenericNlp::new(2)
            .quadratic(DMatrix::identity(2, 2), vector(&[-1.0, -1.0]))?
            .inequalities(DMatrix::from_row_slice(1, 2, &[1.0, 1.0]), vector(&[b]))
    };
    let (raw, _) = solver().solve_generic(&make(f64::INFINITY)?, &DVector::zeros(2))?;
    assert_eq!(raw.status, Status::Solved);
    assert!((&raw.z - vector(&[1.0, 1.0])).amax() <= 1e-8, "{}", raw.z);
    let (raw, _) = solver().solve_generic(&make(f64::NEG_INFINITY)?, &DVector::zeros(2))?;
    assert_eq!(raw.status, Status::Infeasible);
    Ok(())
}

/// Regression: octahedron-chain-2 near the rigidity boundary (rollers 1 and 3 broken,
/// (0, 0, 0.005) m/s). From zero, SLSQP on the whole problem stops at a local optimum on
/// the barrier (objective −0.0392, multiplier 0.10), because the straight path towards
/// the barrier-free minimiser crosses the barrier's infeasible region; that minimiser
/// (−0.0508) satisfies the barrier, so it is the global one. The relaxation-first step
/// must return it, as sqp-clarabel does.
#[test]
fn feasible_relaxation_minimiser_is_returned() -> Result<()> {
    let truss = truss_opt::truss_model::named("octahedron-chain-2")?;
    let x = vector(&[
        0.0,
        0.0,
        0.1,
        0.9029490063055093,
        0.0,
        0.1,
        -0.16152000597315544,
        0.6995176521973093,
        0.1,
        0.3387766202463923,
        -0.7785499871658066,
        0.6282899952285242,
        -0.35561215212794817,
        -0.17382286830507857,
        1.0183276145870406,
        0.499338077190773,
        0.20771952126423412,
        0.6669225629022293,
        -0.16373384363169907,
        -1.0567270034324716,
        1.4468868320868824,
        0.8348827727687939,
        -1.0076564883388515,
        1.4657796348958265,
        0.5902288324883175,
        -0.4690563342442031,
        1.1533166231051415,
    ]);
    let v = vector(&[0.0, 0.0, 0.005]);
    let mut problem = Problem::paper(&truss, vec![0, 2]);
    problem.set_state(&StepInput::new(x.clone(), v.clone()))?;
    let sol = solver().solve(&problem, None)?;
    problem.remove("barrier");
    problem.set_state(&StepInput::new(x, v))?;
    let free = solver().solve(&problem, None)?;
    assert_eq!(sol.status, Status::Solved, "{sol:?}");
    assert_eq!(free.status, Status::Solved, "{free:?}");
    // Same minimiser: to the z bound of the equality-only test.
    assert!(
        (&sol.z - &free.z).amax() <= 1e-6,
        "{} vs {}",
        sol.objective,
        free.objective
    );
    assert!(sol.objective < -0.05, "{}", sol.objective);
    Ok(())
}
