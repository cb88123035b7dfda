//! osqp-linearised on large trusses (docs/solvers/osqp-linearised.md, "Dense and sparse
//! staging"): the sparse staging, which reads P, A_eq and A_in only through the CSC accessors
//! and never forms an n × n matrix on a barrier-free step, against the dense staging of the
//! same problem. The constraints are checked here from the problem data, not taken from the
//! solver.

use std::borrow::Cow;

use nalgebra::{DMatrix, DVector};
use solvers::osqp_linearised::{OsqpLinearised, OsqpLinearisedOptions, Staging};
use solvers::truss_opt::truss_model::{self, Truss};
use solvers::truss_opt::{
    Barrier, BrokenRollers, CscMatrix, KktOracle, LengthRateObjective, LoopClosure, Motion,
    NlpProblem, NlpSolver, Prediction, Problem, RawSolution, RigidBody, SolverSettings, Status,
    StepInput, Storage, Violation,
};

/// The controller's step of `examples/step_phases.rs` at the nominal pose: length-rate
/// objective, motion, rigid body, loop closure, no broken roller, barrier σ_min =
/// `fraction`·σ_crit(nominal) with α = 0.2 and the kinematic prediction; target velocity `v`.
fn step<'a>(t: &'a Truss, storage: Storage, fraction: f64, v: &[f64]) -> Problem<'a> {
    let barrier = Barrier::relative(t, fraction, 0.2)
        .expect("barrier")
        .with_prediction(Prediction::Kinematic);
    let mut p = Problem::new(t)
        .with_storage(storage)
        .with_objective(LengthRateObjective::default())
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(vec![]))
        .with(barrier);
    let input = StepInput::new(t.nominal_pose().clone(), DVector::from_column_slice(v));
    p.set_state(&input).expect("state");
    p
}

fn solver(staging: Staging) -> OsqpLinearised {
    OsqpLinearised::with_options(
        SolverSettings::default(),
        OsqpLinearisedOptions {
            staging,
            ..OsqpLinearisedOptions::default()
        },
    )
}

/// A sparse problem whose dense accessors must not be used: P, A_eq and A_in only through
/// their CSC accessors. Everything else is the problem's own.
struct SparseOnly<'a>(&'a Problem<'a>);

impl NlpProblem for SparseOnly<'_> {
    fn num_vars(&self) -> usize {
        self.0.num_vars()
    }
    fn p(&self) -> &DMatrix<f64> {
        panic!("dense P read on the sparse path")
    }
    fn q(&self) -> &DVector<f64> {
        NlpProblem::q(self.0)
    }
    fn a_eq(&self) -> &DMatrix<f64> {
        panic!("dense A_eq read on the sparse path")
    }
    fn b_eq(&self) -> &DVector<f64> {
        NlpProblem::b_eq(self.0)
    }
    fn a_ineq(&self) -> &DMatrix<f64> {
        panic!("dense A_in read on the sparse path")
    }
    fn b_ineq(&self) -> &DVector<f64> {
        NlpProblem::b_ineq(self.0)
    }
    fn num_eq(&self) -> usize {
        NlpProblem::num_eq(self.0)
    }
    fn num_ineq(&self) -> usize {
        NlpProblem::num_ineq(self.0)
    }
    fn is_sparse(&self) -> bool {
        NlpProblem::is_sparse(self.0)
    }
    fn p_csc(&self) -> Cow<'_, CscMatrix> {
        NlpProblem::p_csc(self.0)
    }
    fn a_eq_csc(&self) -> Cow<'_, CscMatrix> {
        NlpProblem::a_eq_csc(self.0)
    }
    fn a_ineq_csc(&self) -> Cow<'_, CscMatrix> {
        NlpProblem::a_ineq_csc(self.0)
    }
    fn num_nonlinear(&self) -> usize {
        NlpProblem::num_nonlinear(self.0)
    }
    fn nonlinear(
        &self,
        z: &DVector<f64>,
        g: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> solvers::truss_opt::Result<()> {
        NlpProblem::nonlinear(self.0, z, g, jac)
    }
    fn linear_violation(&self, z: &DVector<f64>) -> Violation {
        NlpProblem::linear_violation(self.0, z)
    }
    fn total_objective(&self, z: &DVector<f64>) -> solvers::truss_opt::Result<f64> {
        NlpProblem::total_objective(self.0, z)
    }
    fn total_gradient(&self, z: &DVector<f64>) -> solvers::truss_opt::Result<DVector<f64>> {
        NlpProblem::total_gradient(self.0, z)
    }
}

/// Every constraint at z, measured here: the linear rows from the CSC data (|A_eq z − b_eq|,
/// (A_in z − b_in)⁺) and every piece by truss-opt's own verification (the barrier by a fresh
/// spectrum at x⁺). Returns the worst.
fn worst_violation(p: &Problem, z: &DVector<f64>) -> f64 {
    let eq = (p.a_eq_csc().mul_vec(z) - NlpProblem::b_eq(p)).amax();
    let ineq = if NlpProblem::num_ineq(p) > 0 {
        (p.a_ineq_csc().mul_vec(z) - NlpProblem::b_ineq(p))
            .max()
            .max(0.0)
    } else {
        0.0
    };
    let pieces = p
        .verify(z)
        .expect("verify")
        .iter()
        .map(|v| v.worst)
        .fold(0.0_f64, f64::max);
    eq.max(ineq).max(pieces)
}

/// ẋ of a solution (the first D·N variables).
fn xdot(t: &Truss, z: &DVector<f64>) -> DVector<f64> {
    z.rows(0, t.num_coords()).into_owned()
}

/// ‖a − b‖∞ / ‖b‖∞.
fn relative(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    (a - b).amax() / b.amax().max(f64::MIN_POSITIVE)
}

fn sparse_only_solve(p: &Problem, staging: Staging) -> (RawSolution, OsqpLinearised) {
    let mut s = solver(staging);
    let zero = DVector::zeros(p.num_vars());
    let raw = s.solve_raw(&SparseOnly(p), &zero).expect("sparse solve");
    (raw, s)
}

/// The barrier-free step (the relaxation answers, one QP) on strip-101 and
/// octahedron-chain-64, sparse storage: the sparse staging reads no dense matrix (the
/// wrapper's dense accessors panic), gives the same answer on the wrapper as on the problem
/// itself, and agrees with the dense staging of the same problem (same status, ẋ to 1e-7
/// relative); both satisfy every constraint by the independent measures above.
#[test]
fn sparse_staging_agrees_with_dense_staging_on_barrier_free_large_steps() {
    let tol = SolverSettings::default().feas_tol;
    let cases = [
        ("strip-101", vec![0.02, 0.01]),
        ("octahedron-chain-64", vec![0.02, 0.01, 0.0]),
    ];
    for (name, v) in cases {
        let t = truss_model::named(name).expect("truss");
        let p = step(&t, Storage::Sparse, 0.5, &v);
        assert!(p.is_sparse(), "{name}: stored sparse");
        let (sparse, s) = sparse_only_solve(&p, Staging::Auto);
        assert_eq!(sparse.iterations, 1, "{name}: the relaxation answers");
        assert_eq!(s.setups(), 1, "{name}");
        // The wrapper changes nothing: the same call on the problem itself, bit for bit.
        let direct = solver(Staging::Auto)
            .solve_raw(&p, &DVector::zeros(p.num_vars()))
            .expect("direct");
        assert_eq!(direct.status, sparse.status, "{name}");
        assert_eq!(direct.z, sparse.z, "{name}");
        let dense = solver(Staging::Dense)
            .solve_raw(&p, &DVector::zeros(p.num_vars()))
            .expect("dense staging");
        eprintln!(
            "{name}: {:?} {:?}, ẋ relative difference {:e}, violations {:e} {:e}",
            sparse.status,
            dense.status,
            relative(&xdot(&t, &sparse.z), &xdot(&t, &dense.z)),
            worst_violation(&p, &sparse.z),
            worst_violation(&p, &dense.z)
        );
        assert_eq!(sparse.status, Status::Solved, "{name}");
        assert_eq!(dense.status, sparse.status, "{name}");
        let rel = relative(&xdot(&t, &sparse.z), &xdot(&t, &dense.z));
        assert!(rel <= 1e-7, "{name}: ẋ differs by {rel:e} relative");
        for z in [&sparse.z, &dense.z] {
            let worst = worst_violation(&p, z);
            assert!(worst <= tol, "{name}: violation {worst:e}");
        }
    }
}

/// The same steps' barrier-free optimum, exactly (the KKT oracle's direct solve of the
/// relaxation, which is the whole answer here: the barrier does not bind): the sparse staging
/// reaches it on strip-101 and octahedron chains of 16 and 64 octahedra, ẋ to 1e-9 relative
/// and the objective to 1e-9 relative. (Until session 11 the polish left ẋ 8·10⁻⁸ from it on
/// strip-101 and 5·10⁻⁵ on octahedron-chain-64, with the independent check passing: the
/// data of these steps are small and ill-conditioned; `qp/workspace.rs`, the polishing
/// regularisation.)
#[test]
fn the_sparse_staging_reaches_the_exact_barrier_free_optimum() {
    let cases = [
        ("strip-101", vec![0.02, 0.01]),
        ("octahedron-chain-16", vec![0.02, 0.01, 0.0]),
        ("octahedron-chain-64", vec![0.02, 0.01, 0.0]),
    ];
    for (name, v) in cases {
        let t = truss_model::named(name).expect("truss");
        let p = step(&t, Storage::Sparse, 0.5, &v);
        // The same step without the barrier: the relaxation, solved exactly.
        let mut free = Problem::new(&t)
            .with_storage(Storage::Sparse)
            .with_objective(LengthRateObjective::default())
            .with(Motion::all_axes())
            .with(RigidBody)
            .with(LoopClosure)
            .with(BrokenRollers::new(vec![]));
        let input = StepInput::new(t.nominal_pose().clone(), DVector::from_column_slice(&v));
        free.set_state(&input).expect("state");
        let exact = KktOracle::new().solve(&free, None).expect("oracle");
        let (raw, _) = sparse_only_solve(&p, Staging::Auto);
        assert_eq!(raw.status, Status::Solved, "{name}");
        let rel = relative(&xdot(&t, &raw.z), &xdot(&t, &exact.z));
        let (f, g) = (p.objective_value(&raw.z), free.objective_value(&exact.z));
        eprintln!("{name}: ẋ {rel:e} from the exact optimum, objectives {f:e} {g:e}");
        assert!(rel <= 1e-9, "{name}: ẋ {rel:e} from the exact optimum");
        assert!(
            (f - g).abs() <= 1e-9 * g.abs(),
            "{name}: {f:e} against {g:e}"
        );
    }
}

/// The same step stored dense and stored sparse, both staged sparse: the CSC data of the
/// dense storage are converted from its dense matrices, so this compares the two storages
/// through the sparse staging (same status, ẋ to 1e-7 relative).
#[test]
fn sparse_staging_agrees_across_storages() {
    let t = truss_model::named("strip-101").expect("truss");
    let (d, s) = (
        step(&t, Storage::Dense, 0.5, &[0.02, 0.01]),
        step(&t, Storage::Sparse, 0.5, &[0.02, 0.01]),
    );
    let zero = DVector::zeros(d.num_vars());
    let rd = solver(Staging::Sparse).solve_raw(&d, &zero).expect("dense");
    let rs = solver(Staging::Sparse)
        .solve_raw(&s, &zero)
        .expect("sparse");
    assert_eq!(rd.status, Status::Solved);
    assert_eq!(rd.status, rs.status);
    let rel = relative(&xdot(&t, &rs.z), &xdot(&t, &rd.z));
    assert!(rel <= 1e-7, "{rel:e}");
}

/// Steps whose barrier binds on sparse-stored trusses (strip-41 and strip-51, σ_min =
/// 0.999 σ_crit, v = (0.05, 0)): the iteration past the relaxation, with its curvature
/// updates, also reads no dense problem matrix, and the sparse staging agrees with the dense
/// one (same status; ẋ to 1e-7 relative: both stop at a KKT residual ≤ opt_tol = 1e-7); both
/// answers satisfy every constraint and the barrier binds at them.
#[test]
fn sparse_staging_agrees_with_dense_staging_when_the_barrier_binds() {
    let tol = SolverSettings::default().feas_tol;
    for name in ["strip-41", "strip-51"] {
        let t = truss_model::named(name).expect("truss");
        let p = step(&t, Storage::Sparse, 0.999, &[0.05, 0.0]);
        assert!(p.is_sparse(), "{name}");
        let (sparse, s) = sparse_only_solve(&p, Staging::Auto);
        let dense = solver(Staging::Dense)
            .solve_raw(&p, &DVector::zeros(p.num_vars()))
            .expect("dense staging");
        let rel = relative(&xdot(&t, &sparse.z), &xdot(&t, &dense.z));
        eprintln!(
            "{name} binding: {:?} {} QPs / {:?} {} QPs, ẋ relative difference {rel:e}, violations {:e} {:e}",
            sparse.status,
            sparse.iterations,
            dense.status,
            dense.iterations,
            worst_violation(&p, &sparse.z),
            worst_violation(&p, &dense.z)
        );
        assert!(sparse.iterations > 1, "{name}: the barrier binds");
        assert!(s.setups() >= 2, "{name}: set up again once W filled H");
        assert_eq!(sparse.status, Status::Solved, "{name}");
        assert_eq!(dense.status, sparse.status, "{name}");
        assert!(rel <= 1e-7, "{name}: ẋ differs by {rel:e} relative");
        for z in [&sparse.z, &dense.z] {
            let worst = worst_violation(&p, z);
            assert!(worst <= tol, "{name}: violation {worst:e}");
            // The barrier binds: its row is zero to feas_tol at the answer.
            let (mut g, mut j) = (
                DVector::zeros(p.num_nonlinear()),
                DMatrix::zeros(p.num_nonlinear(), p.num_vars()),
            );
            NlpProblem::nonlinear(&p, z, &mut g, &mut j).expect("g");
            assert!(g.min().abs() <= 1e-6, "{name}: min g = {:e}", g.min());
        }
    }
}

/// strip-1001 (3006 variables), the size the sparse staging is for: the barrier-free call
/// reads only the CSC data, solves its one QP to the independent 1e-9 check (`Solved`, not
/// `AlmostSolved`: the polishing regularisation of the sparse path, item 8), satisfies every
/// constraint, and reaches the optimum of this convex step that sqp-clarabel's interior point
/// method reaches (objective to 1e-6 relative; z itself is poorly determined along the
/// step's flat directions).
#[test]
fn the_strip_1001_step_is_staged_from_the_sparse_data_only() {
    let tol = SolverSettings::default().feas_tol;
    let t = truss_model::named("strip-1001").expect("truss");
    let p = step(&t, Storage::Auto, 0.5, &[0.02, 0.01]);
    assert!(p.is_sparse());
    let (raw, _) = sparse_only_solve(&p, Staging::Auto);
    eprintln!(
        "strip-1001: {:?} {} QPs, violation {:e}",
        raw.status,
        raw.iterations,
        worst_violation(&p, &raw.z)
    );
    assert_eq!(raw.status, Status::Solved);
    assert_eq!(raw.iterations, 1);
    assert!(worst_violation(&p, &raw.z) <= tol);
    #[cfg(feature = "sqp-clarabel")]
    {
        let mut reference = solvers::backend("sqp-clarabel").expect("sqp-clarabel");
        let other = reference
            .solve_raw(&p, &DVector::zeros(p.num_vars()))
            .expect("sqp-clarabel");
        assert_eq!(other.status, Status::Solved);
        assert!(worst_violation(&p, &other.z) <= tol);
        let (f, g) = (p.objective_value(&raw.z), p.objective_value(&other.z));
        eprintln!("strip-1001 objectives: osqp-linearised {f:e}, sqp-clarabel {g:e}");
        assert!((f - g).abs() <= 1e-6 * g.abs(), "{f:e} against {g:e}");
    }
}
