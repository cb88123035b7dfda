//! The conformance suite: properties every backend must satisfy, generic over
//! [`NlpSolver`], with the proptest strategies that generate its cases. Enabled by the
//! `conformance` cargo feature so that a third-party backend or piece can be checked in its
//! own crate:
//!
//! ```ignore
//! solvers::conformance_suite!(my_backend, || Box::new(MyBackend::default()));
//! ```
//!
//! expands to one `#[test]` per property. Every property is measured by truss-model and
//! truss-opt (a fresh SVD, the inverse kinematics, the verifier), never by the backend.
//! Case counts: `PROPTEST_CASES` (default 16 per property).

use nalgebra::DVector;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use truss_model::Truss;
use truss_opt::{
    defaults, GenericNlp, KktOracle, NlpSolver, Problem, RollerSpeedLimit, ScalarFn, Solution,
    Status, StepInput, VectorFn,
};

/// Constructor of a fresh backend.
pub type MakeSolver<'a> = &'a dyn Fn() -> Box<dyn NlpSolver>;

/// Tolerance on every measured property: the framework's verification tolerance.
pub const TOL: f64 = defaults::VERIFY_TOL;

/// The trusses the suite draws from: both presets and small members of each generator
/// family (kept small so the suite runs in CI).
pub const TRUSSES: [&str; 5] = [
    "testbed-2d",
    "octahedron-3d",
    "strip-5",
    "lattice-3",
    "octahedron-chain-2",
];

/// One generated control step.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Truss name (see [`TRUSSES`]).
    pub truss_name: String,
    /// The truss.
    pub truss: Truss,
    /// Pose x_k (exact realisation of nominal lengths plus roller motion).
    pub x: DVector<f64>,
    /// Target velocity b_move (m/s).
    pub velocity: DVector<f64>,
    /// Failure set (0-based).
    pub failed: Vec<usize>,
    /// Whether the pose was pushed to the rigidity boundary (σ_crit ≈ 1–1.6 σ_min).
    pub near_boundary: bool,
}

impl Scenario {
    /// The paper's problem for this scenario.
    pub fn problem(&self) -> Result<Problem<'_>, truss_opt::OptError> {
        let mut p = Problem::paper(&self.truss, self.failed.clone());
        p.set_state(&StepInput::new(self.x.clone(), self.velocity.clone()))?;
        Ok(p)
    }
}

/// Raw parameters from which a [`Scenario`] is built deterministically.
#[derive(Debug, Clone)]
pub struct ScenarioParams {
    /// Index into [`TRUSSES`].
    pub truss: usize,
    /// Roller displacement direction, entries in [−1, 1] (truncated to the roller count).
    pub displacement: Vec<f64>,
    /// Magnitude of the displacement (m) for interior poses.
    pub magnitude: f64,
    /// Push the pose to the rigidity boundary.
    pub near_boundary: bool,
    /// Velocity direction (entries in [−1, 1]) and speed (m/s).
    pub direction: Vec<f64>,
    /// Speed, at most the default target speed.
    pub speed: f64,
    /// Failure mask bits (at most `max_failures` are used).
    pub failure_bits: u32,
    /// Largest failure set drawn.
    pub max_failures: usize,
}

/// Build the scenario; `None` when the drawn pose has no realisation (the strategy filters it).
pub fn build_scenario(p: &ScenarioParams) -> Option<Scenario> {
    let name = TRUSSES[p.truss % TRUSSES.len()];
    let truss = truss_model::named(name).ok()?;
    let m = truss.num_rollers();
    let mut dir = DVector::from_fn(m, |i, _| p.displacement[i % p.displacement.len()]);
    let norm = dir.norm();
    if norm < 1e-3 {
        return None;
    }
    dir /= norm;
    let x = if p.near_boundary {
        // Bisection on the displacement scale s for σ_crit(s) ∈ [1.0, 1.6]·σ_min.
        let (x, _) = truss.pose_at_margin(&dir, defaults::SIGMA_MIN * 1.3, 0.05)?;
        let s = truss.sigma_crit(&x).ok()?;
        if !(s >= defaults::SIGMA_MIN && s <= 1.6 * defaults::SIGMA_MIN) {
            return None;
        }
        x
    } else {
        truss.pose_at_rollers(&(&dir * p.magnitude)).ok()?
    };
    if truss.sigma_crit(&x).ok()? < defaults::SIGMA_MIN {
        return None;
    }
    let d = truss.dim();
    let mut v = DVector::from_fn(d, |i, _| p.direction[i % p.direction.len()]);
    let vn = v.norm();
    if vn < 1e-3 {
        return None;
    }
    v *= p.speed / vn;
    let failed: Vec<usize> = (0..m)
        .filter(|i| p.failure_bits & (1 << i) != 0)
        .take(p.max_failures)
        .collect();
    Some(Scenario {
        truss_name: name.to_string(),
        truss,
        x,
        velocity: v,
        failed,
        near_boundary: p.near_boundary,
    })
}

/// Scenarios: random truss, random pose (interior or near the rigidity boundary), random
/// velocity with speed ≤ 0.05 m/s, random failure set of at most `max_failures` rollers.
pub fn scenarios(max_failures: usize) -> impl Strategy<Value = Scenario> {
    (
        0..TRUSSES.len(),
        prop::collection::vec(-1.0f64..1.0, 16),
        0.0f64..0.15,
        prop::bool::weighted(0.4),
        prop::collection::vec(-1.0f64..1.0, 3),
        0.005f64..defaults::TARGET_SPEED_MAX,
        any::<u32>(),
    )
        .prop_filter_map(
            "pose without realisation",
            move |(truss, displacement, magnitude, near, direction, speed, bits)| {
                build_scenario(&ScenarioParams {
                    truss,
                    displacement,
                    magnitude,
                    near_boundary: near,
                    direction,
                    speed,
                    failure_bits: bits,
                    max_failures,
                })
            },
        )
}

fn config() -> Config {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(16);
    Config {
        cases,
        failure_persistence: None,
        max_global_rejects: 10_000,
        ..Config::default()
    }
}

fn run(
    name: &str,
    strategy: impl Strategy<Value = Scenario>,
    body: impl Fn(&Scenario) -> Result<(), TestCaseError>,
) {
    let mut runner = TestRunner::new(config());
    if let Err(e) = runner.run(&strategy, |s| body(&s)) {
        panic!("conformance property {name} failed: {e}");
    }
}

fn solve(
    make: MakeSolver,
    p: &Problem,
    warm: Option<&DVector<f64>>,
) -> Result<Solution, TestCaseError> {
    make()
        .solve(p, warm)
        .map_err(|e| TestCaseError::fail(format!("solve returned an error: {e}")))
}

fn problem(s: &Scenario) -> Result<Problem<'_>, TestCaseError> {
    s.problem()
        .map_err(|e| TestCaseError::fail(format!("assembly failed: {e}")))
}

/// Barrier invariance: whenever the status is solved,
/// h(x_k + Δt ẋ*) ≥ (1 − α) h(x_k) − tol, with σ_crit recomputed by a fresh SVD.
pub fn check_barrier_invariance(make: MakeSolver) {
    run("barrier invariance", scenarios(2), |s| {
        let p = problem(s)?;
        let sol = solve(make, &p, None)?;
        if sol.status.is_solved() {
            let (smin, alpha) = (defaults::SIGMA_MIN, defaults::ALPHA);
            let h0 = s
                .truss
                .sigma_crit(&s.x)
                .map_err(|e| TestCaseError::fail(e.to_string()))?
                - smin;
            let xp = &s.x + &sol.xdot * defaults::DT;
            let h1 = s
                .truss
                .sigma_crit(&xp)
                .map_err(|e| TestCaseError::fail(e.to_string()))?
                - smin;
            prop_assert!(
                h1 >= (1.0 - alpha) * h0 - TOL,
                "{}: h(x+) = {h1:.3e} < (1-α)h(x) = {:.3e}",
                s.truss_name,
                (1.0 - alpha) * h0
            );
        }
        Ok(())
    });
}

/// Broken rollers do not move: |ḋ_i| ≤ tol for every i ∈ F, ḋ from the inverse kinematics at
/// x_k, whenever the status is solved.
pub fn check_broken_rollers_still(make: MakeSolver) {
    run("broken rollers still", scenarios(3), |s| {
        let p = problem(s)?;
        let sol = solve(make, &p, None)?;
        if sol.status.is_solved() {
            let ddot = s
                .truss
                .inverse_kinematics(&s.x, &sol.xdot)
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            for &i in &s.failed {
                prop_assert!(
                    ddot[i].abs() <= TOL,
                    "{}: broken R{} moves at {:.3e} m/s",
                    s.truss_name,
                    i + 1,
                    ddot[i]
                );
            }
        }
        Ok(())
    });
}

/// Every equality (motion, fixed, loop, broken) and inequality piece holds within tol when
/// solved, each recomputed from the truss model: target velocity, fixed coordinates,
/// perimeter rates, roller speed limit.
pub fn check_constraints_hold(make: MakeSolver) {
    run("constraints hold", scenarios(2), |s| {
        let mut p = Problem::paper(&s.truss, s.failed.clone()).with(RollerSpeedLimit::default());
        p.set_state(&StepInput::new(s.x.clone(), s.velocity.clone()))
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let sol = solve(make, &p, None)?;
        if sol.status.is_solved() {
            let t = &s.truss;
            let target = &sol.xdot.as_slice()[t.dim() * t.target()..t.dim() * (t.target() + 1)];
            for k in 0..t.dim() {
                prop_assert!((target[k] - s.velocity[k]).abs() <= TOL, "motion axis {k}");
            }
            for f in t.fixed() {
                prop_assert!(
                    sol.xdot[t.coord(f.vertex, f.axis)].abs() <= TOL,
                    "fixed coordinate moves"
                );
            }
            let perimeter_rates = t
                .loop_matrix(&s.x)
                .map_err(|e| TestCaseError::fail(e.to_string()))?
                * &sol.xdot;
            prop_assert!(
                perimeter_rates.amax() <= TOL,
                "perimeter rate {:.3e}",
                perimeter_rates.amax()
            );
            let ddot = t
                .inverse_kinematics(&s.x, &sol.xdot)
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(
                ddot.amax() <= t.limits().roller_speed_max + TOL,
                "roller speed {:.3e}",
                ddot.amax()
            );
            prop_assert!(sol.max_violation <= TOL);
        }
        Ok(())
    });
}

/// Equality-only problems (the paper's problem without the barrier) agree with the exact KKT
/// oracle: z within 1e-6 (the verification tolerance; the KKT matrix of these problems is well
/// conditioned, so a KKT-accurate solution is that close) and objective within
/// 1e-6·(1 + |f*|).
pub fn check_agrees_with_oracle(make: MakeSolver) {
    run("agrees with the KKT oracle", scenarios(2), |s| {
        let mut p = Problem::paper(&s.truss, s.failed.clone());
        p.remove("barrier");
        p.set_state(&StepInput::new(s.x.clone(), s.velocity.clone()))
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let exact = KktOracle::new()
            .solve(&p, None)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let sol = solve(make, &p, None)?;
        if exact.status == Status::Infeasible {
            prop_assert!(
                !sol.status.is_solved(),
                "{}: oracle says infeasible, backend says {}",
                s.truss_name,
                sol.status
            );
            return Ok(());
        }
        prop_assert!(
            sol.status.is_solved(),
            "{}: convex feasible problem not solved: {}",
            s.truss_name,
            sol.status
        );
        let dz = (&sol.z - &exact.z).amax();
        prop_assert!(dz <= 1e-6, "{}: |z − z*| = {dz:.3e}", s.truss_name);
        let df = (sol.objective - exact.objective).abs();
        prop_assert!(
            df <= 1e-6 * (1.0 + exact.objective.abs()),
            "{}: objective differs by {df:.3e}",
            s.truss_name
        );
        Ok(())
    });
}

/// A problem made infeasible on purpose — every roller but one broken while the target must
/// move in all D axes — is reported `Infeasible`, never solved.
pub fn check_infeasible_reported(make: MakeSolver) {
    run("infeasible reported", scenarios(0), |s| {
        let m = s.truss.num_rollers();
        let failed: Vec<usize> = (0..m - 1).collect();
        let mut p = Problem::paper(&s.truss, failed);
        p.set_state(&StepInput::new(s.x.clone(), s.velocity.clone()))
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let sol = solve(make, &p, None)?;
        prop_assert_eq!(sol.status, Status::Infeasible, "{}", s.truss_name);
        Ok(())
    });
}

/// Warm-started and cold solves agree: the next step (pose advanced by the first solution,
/// realised exactly) solved cold and warm-started from the first solution reach the same
/// status and objectives within 1e-6·(1 + |f|) when both solve.
pub fn check_warm_equals_cold(make: MakeSolver) {
    run("warm equals cold", scenarios(1), |s| {
        let p = problem(s)?;
        let first = solve(make, &p, None)?;
        if !first.status.is_solved() {
            return Ok(());
        }
        let lengths = s
            .truss
            .edge_lengths(&s.x)
            .map_err(|e| TestCaseError::fail(e.to_string()))?
            + s.truss.roller_matrix() * &first.roller_velocities * defaults::DT;
        let Ok(x1) = s.truss.realise(&lengths, &s.x) else {
            return Ok(());
        };
        let mut next = Problem::paper(&s.truss, s.failed.clone());
        if next
            .set_state(&StepInput::new(x1, s.velocity.clone()))
            .is_err()
        {
            return Ok(());
        }
        let cold = solve(make, &next, None)?;
        let warm = solve(make, &next, Some(&first.z))?;
        if cold.status.is_solved() && warm.status.is_solved() {
            let df = (cold.objective - warm.objective).abs();
            prop_assert!(
                df <= 1e-6 * (1.0 + cold.objective.abs()),
                "{}: cold {} warm {}",
                s.truss_name,
                cold.objective,
                warm.objective
            );
        }
        Ok(())
    });
}

/// Two backends on the same scenarios: where both solve, objectives agree within
/// `rel`·(1 + |f|) whenever the barrier is inactive at both solutions (slack > 1e-6).
///
/// Justification: with the barrier inactive at both points, each is a local minimiser of the
/// remaining problem, a convex QP whose reduced Hessian is positive definite (RᵀR on the
/// null space of the rigid-body rows), so both equal its unique minimiser and the objectives
/// differ only by the backends' KKT accuracy: below 1e-6·(1 + |f|) for every backend here.
/// With the barrier active the step is nonconvex (docs/conventions.md §6: local optima up to 30× apart) and
/// backends legitimately stop at different local optima; there the property checked is that
/// both solutions satisfy every constraint, and the number of disagreements is returned.
pub fn check_backends_agree(a: MakeSolver, b: MakeSolver, rel: f64) -> usize {
    let disagreements = std::sync::atomic::AtomicUsize::new(0);
    run("backends agree", scenarios(2), |s| {
        let p = problem(s)?;
        let sa = solve(a, &p, None)?;
        let sb = solve(b, &p, None)?;
        if !(sa.status.is_solved() && sb.status.is_solved()) {
            return Ok(());
        }
        let ctx = p
            .context()
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let barrier = truss_opt::Barrier::default().with_prediction(truss_opt::Prediction::Euler);
        let bound = barrier
            .bound(ctx)
            .map_err(|e| TestCaseError::fail(e.to_string()))?
            - defaults::SIGMA_MIN;
        let slack = |sol: &Solution| {
            barrier
                .h_next(ctx, &sol.xdot)
                .map(|h| h - bound)
                .unwrap_or(0.0)
        };
        let df = (sa.objective - sb.objective).abs();
        let agree = df <= rel * (1.0 + sa.objective.abs().max(sb.objective.abs()));
        if slack(&sa) > 1e-6 && slack(&sb) > 1e-6 {
            prop_assert!(
                agree,
                "{} (barrier inactive): {} = {:.9e}, {} = {:.9e}",
                s.truss_name,
                sa.backend,
                sa.objective,
                sb.backend,
                sb.objective
            );
        } else {
            prop_assert!(sa.max_violation <= TOL && sb.max_violation <= TOL);
            if !agree {
                disagreements.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
        }
        Ok(())
    });
    disagreements.into_inner()
}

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
    let p = nalgebra::DMatrix::from_diagonal(&DVector::from_vec(vec![0.02, 2.0]));
    let nlp = GenericNlp::new(2)
        .quadratic(p, DVector::zeros(2))
        .and_then(|n| {
            n.inequalities(
                nalgebra::DMatrix::from_row_slice(1, 2, &[-10.0, 1.0]),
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
    let p = nalgebra::DMatrix::from_row_slice(3, 3, &[4.0, 2.0, 2.0, 2.0, 4.0, 0.0, 2.0, 0.0, 2.0]);
    let nlp = GenericNlp::new(3)
        .quadratic(p, DVector::from_vec(vec![-8.0, -6.0, -4.0]))
        .and_then(|n| {
            n.inequalities(
                nalgebra::DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]),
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

/// Solve a classical problem and check the known optimum: objective within 1e-5·(1 + |f*|)
/// (the published optima carry 7–8 significant digits) and the minimiser within 1e-3.
/// Returns `false` (skipped) when the backend refuses the problem's form.
pub fn check_classical(make: MakeSolver, cp: &ClassicalProblem) -> bool {
    use truss_opt::NlpProblem;
    let mut solver = make();
    let (raw, violation) = match solver.solve_generic(&cp.nlp, &cp.start) {
        Ok(r) => r,
        Err(truss_opt::OptError::Unsupported { .. }) => return false,
        Err(e) => panic!("{} on {}: {e}", solver.name(), cp.name),
    };
    assert!(
        raw.status.is_solved(),
        "{} on {}: status {}",
        solver.name(),
        cp.name,
        raw.status
    );
    assert!(
        violation <= TOL,
        "{} on {}: violation {violation:.3e}",
        solver.name(),
        cp.name
    );
    let f = cp.nlp.total_objective(&raw.z).unwrap_or(f64::NAN);
    assert!(
        (f - cp.optimum).abs() <= 1e-5 * (1.0 + cp.optimum.abs()),
        "{} on {}: f = {f}, f* = {}",
        solver.name(),
        cp.name,
        cp.optimum
    );
    assert!(
        (&raw.z - &cp.minimiser).amax() <= 1e-3,
        "{} on {}: x = {}",
        solver.name(),
        cp.name,
        raw.z.transpose()
    );
    true
}

/// Instantiate the whole suite for one backend: one `#[test]` per property, plus the
/// classical problems the backend accepts.
#[macro_export]
macro_rules! conformance_suite {
    ($name:ident, $make:expr) => {
        mod $name {
            use $crate::conformance as c;
            fn make() -> Box<dyn $crate::truss_opt::NlpSolver> {
                ($make)()
            }
            #[test]
            fn barrier_invariance() {
                c::check_barrier_invariance(&make);
            }
            #[test]
            fn broken_rollers_still() {
                c::check_broken_rollers_still(&make);
            }
            #[test]
            fn constraints_hold() {
                c::check_constraints_hold(&make);
            }
            #[test]
            fn agrees_with_oracle() {
                c::check_agrees_with_oracle(&make);
            }
            #[test]
            fn infeasible_reported() {
                c::check_infeasible_reported(&make);
            }
            #[test]
            fn warm_equals_cold() {
                c::check_warm_equals_cold(&make);
            }
            #[test]
            fn classical_problems() {
                let solved = [c::hs21(), c::hs35(), c::hs71()]
                    .iter()
                    .filter(|p| c::check_classical(&make, p))
                    .count();
                assert!(
                    solved >= 2,
                    "the backend accepted only {solved} of HS21, HS35, HS71"
                );
            }
        }
    };
}
