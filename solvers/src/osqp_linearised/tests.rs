//! Tests of the osqp-linearised backend: truss steps against the KKT oracle, classical problems, statuses and reuse.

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

pub(super) fn v2(x: f64, y: f64) -> DVector<f64> {
    DVector::from_vec(vec![x, y])
}

pub(super) fn paper_at<'a>(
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
pub(super) fn near_boundary_pose(t: &Truss) -> DVector<f64> {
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
    // The start order the agreement rests on (`StartPolicy::ZeroFirst`).
    let mut b = OsqpLinearised::new(SolverSettings {
        start: truss_opt::StartPolicy::ZeroFirst,
        ..SolverSettings::default()
    });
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

#[test]
fn an_unbounded_lp_is_not_solved() {
    // min x s.t. x ≤ 1, no nonlinear rows: unbounded below; the proximal retry that bounds the
    // QPs of a nonlinear iteration must not turn it into a "solution".
    let lp = GenericNlp::new(1)
        .quadratic(DMatrix::zeros(1, 1), DVector::from_vec(vec![1.0]))
        .and_then(|g| {
            g.inequalities(
                DMatrix::from_row_slice(1, 1, &[1.0]),
                DVector::from_vec(vec![1.0]),
            )
        })
        .expect("lp");
    let (raw, _) = backend()
        .solve_generic(&lp, &DVector::zeros(1))
        .expect("solve");
    assert_eq!(raw.status, Status::NumericalFailure);
}

#[test]
fn hs39_is_solved_from_its_standard_start() {
    // min −x₁ s.t. x₂ − x₁³ − x₃² = 0, x₁² − x₂ − x₄² = 0 (P = 0: every unweighted QP is an
    // LP, unbounded along the null space of the linearised equalities).
    let hs = truss_opt::hs::hs_problem("HS39")
        .expect("HS39 is in the collection")
        .expect("HS39 builds");
    let (raw, _) = backend().solve_generic(&hs.nlp, &hs.start).expect("solve");
    assert!(raw.status.is_solved(), "{:?}", raw.status);
    let z = &raw.z;
    // The constraints measured here, independently of the backend (feas_tol 1e-7).
    let c1 = z[1] - z[0].powi(3) - z[2] * z[2];
    let c2 = z[0] * z[0] - z[1] - z[3] * z[3];
    assert!(c1.abs() <= 1e-7 && c2.abs() <= 1e-7, "{c1:e} {c2:e}");
    // The published optimum −1 at (1, 1, 0, 0); the objective is −x₁. Near the minimiser
    // x₃, x₄ enter the constraints quadratically, so a 1e-7 residual allows ~3e-4 there.
    assert!((z[0] - 1.0).abs() <= 1e-6, "{z}");
    assert!((z[1] - 1.0).abs() <= 1e-6, "{z}");
    assert!(z[2].abs() <= 1e-3 && z[3].abs() <= 1e-3, "{z}");
}
