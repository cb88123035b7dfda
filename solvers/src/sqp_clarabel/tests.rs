//! Tests of the sqp-clarabel backend: truss steps against the KKT oracle, classical problems, statuses and reuse.

use super::*;
use nalgebra::DMatrix;
use truss_opt::{GenericNlp, KktOracle, Problem, Status, StepInput};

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
    // 1e-6: Clarabel is asked for residuals of 1e-10 and P is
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
        .and_then(|g| g.inequalities(DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]), v(&[3.0])))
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

/// The controller's step on a large truss with the given storage: σ_min = `fraction`·σ_crit
/// at the nominal pose (α = 0.2, Euler prediction), target velocity `v`.
fn large_step<'a>(
    t: &'a truss_model::Truss,
    storage: truss_opt::Storage,
    fraction: f64,
    v: &[f64],
    barrier: bool,
) -> Problem<'a> {
    let mut p = Problem::new(t)
        .with_storage(storage)
        .with(truss_opt::Motion::all_axes())
        .with(truss_opt::RigidBody)
        .with(truss_opt::LoopClosure)
        .with(truss_opt::BrokenRollers::new(vec![1]));
    if barrier {
        p = p.with(
            truss_opt::Barrier::relative(t, fraction, 0.2)
                .expect("barrier")
                .with_prediction(truss_opt::Prediction::Euler),
        );
    }
    let input = StepInput::new(t.nominal_pose().clone(), DVector::from_column_slice(v));
    p.set_state(&input).expect("state");
    p
}

/// Whether the barrier binds: the barrier-free optimum (the KKT oracle's) violates it.
fn barrier_binds(t: &truss_model::Truss, fraction: f64, v: &[f64]) -> bool {
    let free = large_step(t, truss_opt::Storage::Dense, fraction, v, false);
    let z = KktOracle::new().solve(&free, None).expect("oracle").z;
    let with = large_step(t, truss_opt::Storage::Dense, fraction, v, true);
    let worst = with.verify(&z).expect("verify");
    worst.iter().any(|w| w.piece == "barrier" && w.worst > 1e-9)
}

/// The smallest eigenvalue λ of P on the null space of A_eq (dense): the projector onto that
/// null space, I − V_rV_rᵀ (V_r: A_eq's right singular vectors of nonzero value), has
/// eigenvalue 1 exactly there, and its eigenvectors there are a basis Z of it; λ = λ_min(ZᵀPZ).
fn reduced_min_eigenvalue(p: &Problem<'_>) -> f64 {
    let (pm, a) = (p.p(), p.a_eq());
    let n = pm.ncols();
    let svd = a.clone().svd(false, true);
    let Some(v_t) = svd.v_t else {
        return f64::NAN;
    };
    let smax = svd.singular_values.amax();
    let mut projector = DMatrix::<f64>::identity(n, n);
    for (i, sv) in svd.singular_values.iter().enumerate() {
        if *sv > 1e-10 * smax {
            let v = v_t.row(i).transpose();
            projector -= &v * v.transpose();
        }
    }
    let eig = nalgebra::SymmetricEigen::new(projector);
    let basis: Vec<_> = (0..n)
        .filter(|&c| eig.eigenvalues[c] > 0.5)
        .map(|c| eig.eigenvectors.column(c).into_owned())
        .collect();
    let z = DMatrix::from_columns(&basis);
    let reduced = z.transpose() * pm * &z;
    nalgebra::SymmetricEigen::new((&reduced + reduced.transpose()) * 0.5)
        .eigenvalues
        .min()
}

/// Dense and sparse storage of the same step give the same solution: strip-101 and
/// octahedron-chain-16, barrier binding and not. The data are identical bit for bit (both
/// storages on the large-truss path, truss-opt/tests/sparse_storage.rs).
///
/// - Barrier not binding: both answer from the relaxation, and what differs is the order of
///   the products (CSC against dense), rounding of relative size ~1e-16, so the two must meet
///   the backends' agreement contract of the conformance suite: objective to 1e-6 relative,
///   z to 1e-6.
/// - Barrier binding: the sparse storage keeps H = H₀ for its first iterations (module docs,
///   "Sparse problems") where the dense one runs BFGS, so they stop at different approximate
///   KKT points. The step minimises a quadratic that is strictly convex on the null space of
///   A_eq with smallest eigenvalue λ there; two feasible points with stationarity residuals
///   r₁, r₂ are then within (r₁ + r₂)/λ (strong convexity over the convex linearised set; a
///   factor 10 for the norms and the barrier's curvature). λ is small on these flat
///   objectives (1.4e-5 on strip-101), so that bound, not 1e-6, is the test for z; the
///   objective still agrees to 1e-6 relative. The sparse run must also end within the
///   curvature-free iterations on the strip.
#[test]
fn dense_and_sparse_storage_give_the_same_solution() {
    let strip = truss_model::generators::strip(101).expect("strip");
    let chain = truss_model::generators::octahedron_chain(16).expect("chain");
    let cases: [(&truss_model::Truss, f64, &[f64], bool); 4] = [
        (&strip, 0.5, &[0.02, 0.01], false),
        (&strip, 0.999, &[0.05, 0.0], true),
        (&chain, 0.5, &[0.02, 0.01, 0.0], false),
        (&chain, 0.999, &[0.0, 0.0, 0.05], true),
    ];
    let mut solved = 0;
    for (t, fraction, v, binds) in cases {
        assert_eq!(
            barrier_binds(t, fraction, v),
            binds,
            "{} {fraction}",
            t.name()
        );
        let d = large_step(t, truss_opt::Storage::Dense, fraction, v, true);
        let s = large_step(t, truss_opt::Storage::Sparse, fraction, v, true);
        let sd = solver().solve(&d, None).expect("dense");
        let ss = solver().solve(&s, None).expect("sparse");
        eprintln!(
            "{} binds {binds}: {:?} {:?}",
            t.name(),
            sd.status,
            ss.status
        );
        // The same verdict on both storages; the same solution where there is one.
        assert_eq!(sd.status, ss.status, "{}", t.name());
        if sd.status.is_solved() {
            solved += 1;
            let rel = (sd.objective - ss.objective).abs() / sd.objective.abs().max(1e-12);
            assert!(
                rel <= 1e-6,
                "{}: {} {}",
                t.name(),
                sd.objective,
                ss.objective
            );
            if binds {
                let lambda = reduced_min_eigenvalue(&d);
                assert!(lambda > 0.0, "{}: λ = {lambda:e}", t.name());
                let bound = 10.0 * (sd.kkt_residual + ss.kkt_residual) / lambda + 1e-9;
                let dz = (&sd.z - &ss.z).norm();
                assert!(
                    dz <= bound,
                    "{}: |Δz| {dz:e} > {bound:e} (KKT residuals {:e}, {:e}; λ = {lambda:e})",
                    t.name(),
                    sd.kkt_residual,
                    ss.kkt_residual
                );
                if t.name() == strip.name() {
                    assert!(
                        ss.iterations <= SPARSE_CURVATURE_FREE_ITERS + 1,
                        "{}",
                        ss.iterations
                    );
                }
            } else {
                assert!((&sd.z - &ss.z).amax() <= 1e-6, "{}", t.name());
            }
        }
    }
    // The strip cases at least are solved (the chain's may stop short on either storage).
    assert!(solved >= 2, "{solved} solved");
}

/// The sparse fast path (large sparse problems, fast.rs "Sparse problems") on strip-1001:
/// where the barrier does not bind it is taken, its answer is feasible and no worse than the
/// full method's (it is the global minimiser; the interior-point answer may stop short of it by
/// the solver's tolerances on this flat, ill-conditioned objective); where the barrier binds
/// (σ_min = 0.999 σ_crit(nominal) and a motion that lowers σ_crit) it is not taken, and the
/// full method's answer has the barrier row active.
#[test]
fn sparse_fast_path_on_a_large_strip() {
    let strip = truss_model::generators::strip(1001).expect("strip");
    let free = large_step(&strip, truss_opt::Storage::Sparse, 0.5, &[0.02, 0.01], true);
    assert!(free.is_sparse() && free.num_vars() >= SPARSE_FAST_MIN_VARS);
    let mut fast = SqpClarabel::new(SolverSettings::default());
    let mut full = SqpClarabel::new(SolverSettings::default()).with_fast_path(false);
    let a = fast.solve(&free, None).expect("fast");
    assert_eq!(fast.fast_path_solves(), 1, "the fast path is taken");
    let b = full.solve(&free, None).expect("full");
    assert_eq!(full.fast_path_solves(), 0);
    assert!(
        a.status.is_solved() && b.status.is_solved(),
        "{:?} {:?}",
        a.status,
        b.status
    );
    // The fast path's z* is the unique global minimiser over the equality set and feasible
    // for the whole problem (fast.rs), so no feasible point is better: the full method's
    // interior-point answer may stop short of it (measured: 6.6e-5 relative in the objective
    // at strip-1001, whose objective is ≈ 7e-7 and flat), never below it.
    let (va, vb) = (
        free.verify(&a.z).expect("va"),
        free.verify(&b.z).expect("vb"),
    );
    let worst = |v: &[truss_opt::PieceViolation]| v.iter().map(|p| p.worst).fold(0.0, f64::max);
    assert!(worst(&va) <= 1e-9 && worst(&vb) <= 1e-9, "{va:?} {vb:?}");
    assert!(
        a.objective <= b.objective * (1.0 + 1e-9),
        "fast {:.12e} above full {:.12e}",
        a.objective,
        b.objective
    );
    let df = (a.objective - b.objective).abs() / b.objective.abs().max(1e-12);
    assert!(df <= 1e-3, "objective {df:.1e}");

    let binding = large_step(
        &strip,
        truss_opt::Storage::Sparse,
        0.999,
        &[0.05, 0.0],
        true,
    );
    let before = fast.fast_path_solves();
    let c = fast.solve(&binding, None).expect("binding");
    assert_eq!(
        fast.fast_path_solves(),
        before,
        "not taken where the barrier binds"
    );
    let (mut g, mut jac) = (
        DVector::zeros(binding.num_nonlinear()),
        DMatrix::zeros(binding.num_nonlinear(), binding.num_vars()),
    );
    binding.nonlinear(&c.z, &mut g, &mut jac).expect("g");
    assert!(
        g.iter().any(|&v| v.abs() <= 1e-6),
        "{:?}: the barrier row is active at the answer, g = {g:?}",
        c.status
    );
}

/// AlmostSolved is never claimed above the verification's stationarity tolerance `kkt_tol`
/// (1e-5 by default, below 1e3·`opt_tol` = 1e-4): a residual between the two falls back.
#[test]
fn almost_solved_is_capped_at_the_verification_tolerance() {
    let s = solver();
    let (opt, kkt) = (s.settings.opt_tol, s.settings.kkt_tol);
    assert!(kkt < 1e3 * opt);
    let fb = Status::NumericalFailure;
    assert_eq!(s.verdict(0.0, 0.5 * opt, 0.0, fb), Status::Solved);
    assert_eq!(s.verdict(0.0, 0.5 * kkt, 0.0, fb), Status::AlmostSolved);
    assert_eq!(s.verdict(0.0, 0.5 * (kkt + 1e3 * opt), 0.0, fb), fb);
    assert_eq!(s.verdict(0.0, 0.0, 2.0 * kkt, fb), fb);
    // With a looser verification, the 1e3·opt_tol band applies.
    let mut loose = SolverSettings::default();
    loose.kkt_tol = 1.0;
    let s = SqpClarabel::new(loose);
    assert_eq!(s.verdict(0.0, 0.5e3 * opt, 0.0, fb), Status::AlmostSolved);
    assert_eq!(s.verdict(0.0, 2e3 * opt, 0.0, fb), fb);
}
