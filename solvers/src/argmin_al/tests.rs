//! Tests of the argmin backend: truss steps against the KKT oracle, classical problems, statuses and reuse.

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
    // cond(NᵀPN) ≲ 1e3) separates the two, far below the 1e-6 asked of every backend.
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

#[test]
fn contradictory_linear_rows_stay_infeasible_beside_a_nonlinear_row() {
    // x ≤ −1 and x ≥ 1 with a nonlinear row 4 − x² ≥ 0: the stall's conclusion is checked on
    // the relaxation without the nonlinear row, which is infeasible too.
    let nlp = GenericNlp::new(1)
        .quadratic(DMatrix::identity(1, 1), DVector::zeros(1))
        .and_then(|p| {
            p.inequalities(
                DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
                vec(&[-1.0, -1.0]),
            )
        })
        .expect("nlp")
        .nonlinear_inequalities(
            1,
            Box::new(|x, g, j| {
                g[0] = 4.0 - x[0] * x[0];
                j[(0, 0)] = -2.0 * x[0];
            }),
        );
    let (raw, v) = solver()
        .solve_generic(&nlp, &DVector::zeros(1))
        .expect("solve");
    assert_eq!(raw.status, Status::Infeasible);
    assert!(v > 0.5);
}

#[test]
fn a_stall_on_a_feasible_barrier_step_is_not_called_infeasible() {
    // A barrier-active octahedron step (R2 and R8 failed) from the conformance suite, which
    // nlopt-slsqp solves. The first run stalls with the penalty at its cap and concludes
    // Infeasible; that conclusion is local, and the rerun from the relaxation's answer solves.
    let truss = octahedron_3d();
    let x = vec(&[
        -1.656781945436372e-16,
        2.4318093300779156e-16,
        0.09999999999999973,
        0.49949639391581213,
        -3.189650536924175e-16,
        0.09999999999999995,
        -0.09196894564649462,
        1.0599426017486784,
        0.0999999999999998,
        0.5365461850915689,
        -0.460520075269039,
        1.1998662464151795,
        -0.3117997696666852,
        0.1537401812696195,
        0.7923064827263924,
        0.5949570941626945,
        -0.1496939074526418,
        0.41345897963455686,
    ]);
    let mut problem = Problem::new(&truss)
        .with(truss_opt::Motion::all_axes())
        .with(truss_opt::RigidBody)
        .with(truss_opt::LoopClosure)
        .with(truss_opt::BrokenRollers::new(vec![1, 7]))
        .with(truss_opt::Barrier::default().with_prediction(truss_opt::Prediction::Kinematic));
    problem
        .set_state(&StepInput::new(
            x,
            vec(&[
                -0.02931916131266044,
                -0.0386809929263663,
                -0.012006979893070344,
            ]),
        ))
        .expect("assemble");
    let start = DVector::zeros(problem.num_vars());
    let mut s = solver();
    let first = s.solve_once(&problem, &start).expect("first run");
    assert_eq!(first.status, Status::Infeasible, "the mechanism under test");
    // The verified answer: every constraint within tolerance and a KKT point.
    let sol = solver().solve(&problem, None).expect("solve");
    assert!(sol.status.is_solved(), "{:?}", sol.status);
    assert!(sol.max_violation <= SolverSettings::default().feas_tol);
}

fn hs21_problem() -> GenericNlp {
    GenericNlp::new(2)
        .quadratic(
            DMatrix::from_diagonal(&vec(&[0.02, 2.0])),
            DVector::zeros(2),
        )
        .and_then(|p| p.inequalities(DMatrix::from_row_slice(1, 2, &[-10.0, 1.0]), vec(&[-10.0])))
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
        .and_then(|p| p.inequalities(DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]), vec(&[3.0])))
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
