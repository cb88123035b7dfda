//! Tests of the large-problem path: sparse staging against dense staging on large truss
//! steps, and the sparse equality pre-check against the dense SVD on constructed matrices.

use super::consistency::{SparseEqualityCheck, Verdict};
use super::model::CurvatureMetric;
use super::*;
use truss_model::generators::strip;
use truss_model::Truss;
use truss_opt::CscMatrix;
use truss_opt::{
    Barrier, BrokenRollers, GenericNlp, KktOracle, LengthRateObjective, LoopClosure, Motion,
    Problem, RigidBody, StepInput,
};

fn with_staging(staging: Staging) -> OsqpLinearised {
    OsqpLinearised::with_options(
        SolverSettings::default(),
        OsqpLinearisedOptions {
            staging,
            ..OsqpLinearisedOptions::default()
        },
    )
}

/// The controller's step (as in `examples/step_phases.rs`): σ_min = `fraction`·σ_crit at the
/// nominal pose, α = 0.2, Euler prediction, target velocity `v`, at pose `x`.
fn step<'a>(
    t: &'a Truss,
    fraction: f64,
    x: &DVector<f64>,
    v: &[f64],
    barrier: bool,
) -> Problem<'a> {
    let mut p = Problem::new(t)
        .with_objective(LengthRateObjective::default())
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(vec![]));
    if barrier {
        let b = Barrier::relative(t, fraction, 0.2)
            .expect("barrier")
            .with_prediction(truss_opt::Prediction::Euler);
        p = p.with(b);
    }
    p.set_state(&StepInput::new(x.clone(), DVector::from_column_slice(v)))
        .expect("state");
    p
}

/// Smallest eigenvalue of P restricted to the null space of A_eq (dense, test-only), and the
/// smallest nonzero singular value of A_eq: the constants of the error bound below.
fn conditioning(problem: &dyn NlpProblem) -> (f64, f64) {
    let a = problem.a_eq();
    let svd = a.clone().svd(false, false);
    let smax = svd.singular_values.max();
    let rank = svd
        .singular_values
        .iter()
        .filter(|&&s| s > 1e-12 * smax)
        .count();
    let sigma_a = svd
        .singular_values
        .iter()
        .copied()
        .filter(|&s| s > 1e-12 * smax)
        .fold(f64::INFINITY, f64::min);
    // Complement of the row space of A_eq: the last n − rank right singular vectors of the
    // full SVD of [A_eq; 0] (pad to square so that V is complete).
    let n = problem.num_vars();
    let mut padded = DMatrix::zeros(n.max(a.nrows()), n);
    padded.rows_mut(0, a.nrows()).copy_from(a);
    let full = padded.svd(false, true);
    let v_full = full.v_t.expect("V").transpose();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| full.singular_values[j].total_cmp(&full.singular_values[i]));
    let null: Vec<_> = order[rank..]
        .iter()
        .map(|&k| v_full.column(k).into_owned())
        .collect();
    let z = DMatrix::from_columns(&null);
    let reduced = z.transpose() * problem.p() * &z;
    let mu = reduced.symmetric_eigenvalues().min();
    (mu, sigma_a)
}

#[test]
fn sparse_and_dense_staging_agree_on_a_large_step_without_an_active_barrier() {
    let t = strip(31).expect("strip");
    assert!(t.num_coords() >= SPARSE_MIN_VARS);
    let p = step(&t, 0.5, t.nominal_pose(), &[0.02, 0.01], true);
    let (mut dense, mut sparse) = (with_staging(Staging::Dense), with_staging(Staging::Sparse));
    let d = dense.solve(&p, None).expect("dense");
    let s = sparse.solve(&p, None).expect("sparse");
    for sol in [&d, &s] {
        assert_eq!(sol.status, Status::Solved);
        assert_eq!(sol.iterations, 1, "the relaxation is feasible: one QP");
    }
    // The exact reference: the barrier-free problem by the KKT oracle (the relaxation's QP).
    let free = step(&t, 0.5, t.nominal_pose(), &[0.02, 0.01], false);
    let exact = KktOracle::new().solve(&free, None).expect("oracle");
    // Error bound of an approximate solution z of this equality-constrained, strongly convex
    // QP from its residuals, measured here from the problem data (not from OSQP's y):
    // r_p = A_eq z − b_eq, r_d = P z + q + A_eqᵀ y with y the least-squares multiplier. With
    // z = z* + e_R + e_N (row space of A_eq, null space): ‖e_R‖ ≤ ‖r_p‖/σ_min(A_eq), and
    // ‖e_N‖ ≤ (‖r_d‖ + ‖P‖‖e_R‖)/μ, μ the smallest eigenvalue of P on the null space, so
    // ‖z − z*‖₂ ≤ ‖r_p‖/σ_min(A_eq)·(1 + ‖P‖/μ) + ‖r_d‖/μ.
    let (mu, sigma_a) = conditioning(&p);
    assert!(mu > 0.0 && sigma_a > 0.0);
    let p_norm = p.p().symmetric_eigenvalues().amax();
    let qp_tol = OsqpLinearisedOptions::default().qp_tol;
    let (n, m) = (p.num_vars() as f64, p.a_eq().nrows() as f64);
    let at = p.a_eq().transpose();
    let bound = |z: &DVector<f64>| {
        let r_p = p.a_eq() * z - p.b_eq();
        let g = p.p() * z + p.q();
        let y = at
            .clone()
            .svd(true, true)
            .solve(&(-&g), 1e-12)
            .expect("lsq");
        let r_d = &g + &at * y;
        // The independent check OSQP's answer passed bounds both (∞-norms, there with OSQP's
        // y; the least-squares y can only do better in the 2-norm).
        assert!(r_p.amax() <= qp_tol, "primal {:e}", r_p.amax());
        assert!(
            r_d.norm() <= n.sqrt() * qp_tol * p.q().amax().max(1.0),
            "dual {:e}",
            r_d.norm()
        );
        let _ = m;
        r_p.norm() / sigma_a * (1.0 + p_norm / mu) + r_d.norm() / mu
    };
    let (bd, bs) = (bound(&d.z), bound(&s.z));
    for (sol, b) in [(&d, bd), (&s, bs)] {
        let e = (&sol.z - &exact.z).norm();
        assert!(e <= b, "{e:e} > {b:e}");
    }
    assert!((&d.z - &s.z).norm() <= bd + bs);
    // The bound is tight enough to mean something: far below the size of the step.
    assert!(bd + bs < 1e-6 * exact.z.norm(), "{bd:e} {bs:e}");
    // And the sparse workspace really is sparse: H holds the nonzeros of P and the
    // diagonal, a small fraction of the dense upper triangle.
    let (h_sparse, _) = sparse.qp.stored_entries().expect("cached");
    let (h_dense, _) = dense.qp.stored_entries().expect("cached");
    let nn = p.num_vars();
    assert_eq!(h_dense, nn * (nn + 1) / 2);
    let p_upper = (0..nn)
        .flat_map(|j| (0..=j).map(move |i| (i, j)))
        .filter(|&(i, j)| i == j || p.p()[(i, j)] != 0.0)
        .count();
    assert_eq!(h_sparse, p_upper);
    assert!(4 * h_sparse < h_dense, "{h_sparse} of {h_dense}");
}

#[test]
fn sparse_and_dense_staging_agree_on_a_large_step_with_an_active_barrier() {
    // σ_min = 0.999 σ_crit(nominal): moving at (0.05, 0) would cut σ_crit by more than α·h,
    // so the barrier binds and the iteration runs past the relaxation.
    let t = strip(31).expect("strip");
    let p = step(&t, 0.999, t.nominal_pose(), &[0.05, 0.0], true);
    let (mut dense, mut sparse) = (with_staging(Staging::Dense), with_staging(Staging::Sparse));
    let d = dense.solve(&p, None).expect("dense");
    let s = sparse.solve(&p, None).expect("sparse");
    let settings = SolverSettings::default();
    for sol in [&d, &s] {
        // `solve` verifies from the problem data: every row within feas_tol.
        assert_eq!(sol.status, Status::Solved);
        assert!(sol.max_violation <= settings.feas_tol);
        assert!(
            sol.iterations > 1,
            "the barrier binds: more than the relaxation"
        );
    }
    // The barrier binds at both answers (g = 0 to feas_tol), measured from the problem.
    for z in [&d.z, &s.z] {
        let (mut g, mut j) = (DVector::zeros(1), DMatrix::zeros(1, p.num_vars()));
        p.nonlinear(z, &mut g, &mut j).expect("g");
        assert!(g[0].abs() <= 1e-6, "g = {:e}", g[0]);
    }
    // Same local optimum: both runs stop at a KKT residual ≤ opt_tol = 1e-7 with every row
    // within feas_tol, from the same start; the staging changes only OSQP's rounding. The
    // backends' agreement contract (conformance suite): 1e-6, relative objective and z.
    let rel = (d.objective - s.objective).abs() / d.objective.abs().max(1e-12);
    assert!(rel <= 1e-6, "objectives {} {}", d.objective, s.objective);
    assert!((&d.z - &s.z).amax() <= 1e-6 * d.z.amax().max(1.0));
    // The dense workspace is set up once; the sparse one again when W filled H.
    assert_eq!(dense.setups(), 1);
    assert!(sparse.setups() >= 2, "{}", sparse.setups());
}

/// A deterministic generator of values in [−1, 1) (no rand dependency here).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// A sparse m × n matrix, about `per_row` nonzeros per row, rows scaled by 10^[-2, 2].
fn sparse_matrix(rng: &mut Lcg, m: usize, n: usize, per_row: usize) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(m, n);
    for i in 0..m {
        let scale = 10f64.powf(2.0 * rng.next());
        for _ in 0..per_row {
            let j = ((rng.next() + 1.0) * 0.5 * n as f64) as usize % n;
            a[(i, j)] = scale * rng.next();
        }
        // A banded entry so that rows overlap (AAᵀ is not diagonal).
        a[(i, (i * n) / m)] += scale;
    }
    a
}

/// Left null vector of A of unit ∞-norm (dense SVD, test-only): exists when rank < m.
fn left_null_vector(a: &DMatrix<f64>) -> DVector<f64> {
    let svd = a.clone().svd(true, false);
    let u = svd.u.expect("U");
    let k = (0..svd.singular_values.len())
        .min_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]))
        .expect("nonempty");
    let smax = svd.singular_values.max();
    assert!(svd.singular_values[k] < 1e-12 * smax, "rank-deficient");
    let w = u.column(k).into_owned();
    &w / w.amax()
}

/// The sparse check's verdict and the dense SVD's answer on (a, b).
fn both(a: &DMatrix<f64>, b: &DVector<f64>, tol: f64) -> (Verdict, bool) {
    let mut check = SparseEqualityCheck::default();
    (
        check.check(a, b, tol),
        model::dense_equalities_consistent(a, b, tol),
    )
}

#[test]
fn the_sparse_consistency_check_agrees_with_the_dense_svd() {
    let tol = SolverSettings::default().feas_tol;
    let mut rng = Lcg(14);
    let (m, n) = (40, 90);
    // Full row rank: every b is consistent.
    let a = sparse_matrix(&mut rng, m, n, 4);
    let b = DVector::from_fn(m, |_, _| 10.0 * rng.next());
    assert_eq!(both(&a, &b, tol), (Verdict::Consistent, true));

    // Rank-deficient by 3 (three rows are combinations of others, one is zero).
    let mut r = a.clone();
    let r0 = r.row(0) * 2.0 - r.row(5) * 0.5;
    r.row_mut(7).copy_from(&r0);
    let r1 = r.row(1) + r.row(2) + r.row(3);
    r.row_mut(11).copy_from(&r1);
    r.row_mut(20).fill(0.0);
    let z0 = DVector::from_fn(n, |_, _| rng.next());
    let consistent = &r * &z0;
    assert_eq!(both(&r, &consistent, tol), (Verdict::Consistent, true));

    // Inconsistent along a left null vector, far above the tolerance ...
    let w = left_null_vector(&r);
    let scale = consistent.amax().max(1.0);
    for size in [1e-3, 1.0, 1e3] {
        let b = &consistent + &w * (size * scale);
        assert_eq!(
            both(&r, &b, tol),
            (Verdict::Inconsistent, false),
            "size {size}"
        );
    }
    // ... and below it (a rounding-size inconsistency is tolerated by both).
    let b = &consistent + &w * (1e-3 * tol * scale);
    assert_eq!(both(&r, &b, tol), (Verdict::Consistent, true));

    // The zero row alone: b_20 = 0 is consistent, b_20 = 1 is not.
    let mut b = consistent.clone();
    b[20] = 0.0;
    assert_eq!(both(&r, &b, tol), (Verdict::Consistent, true));
    b[20] = 1.0;
    assert_eq!(both(&r, &b, tol), (Verdict::Inconsistent, false));

    // A zero matrix: only b = 0.
    let zero = DMatrix::zeros(5, n);
    assert_eq!(
        both(&zero, &DVector::zeros(5), tol),
        (Verdict::Consistent, true)
    );
    assert_eq!(
        both(&zero, &DVector::from_element(5, 1.0), tol),
        (Verdict::Inconsistent, false)
    );
}

#[test]
fn the_symbolic_analysis_is_reused_while_the_pattern_is_unchanged() {
    let mut rng = Lcg(7);
    let a = sparse_matrix(&mut rng, 30, 70, 3);
    let mut check = SparseEqualityCheck::default();
    let b = &a * DVector::from_fn(70, |_, _| rng.next());
    for k in 0..3 {
        let scaled = &a * (1.0 + k as f64);
        assert_eq!(check.check(&scaled, &b, 1e-7), Verdict::Consistent);
    }
    assert_eq!(check.analyses, 1);
    let mut other = a.clone();
    other[(0, 69)] = 1.0;
    other[(29, 69)] = 1.0;
    check.check(&other, &b, 1e-7);
    assert_eq!(check.analyses, 2);
}

#[test]
fn a_large_inconsistent_problem_is_infeasible_before_any_qp_on_both_paths() {
    let mut rng = Lcg(3);
    let (m, n) = (30, 80);
    let mut a = sparse_matrix(&mut rng, m, n, 4);
    let dup = a.row(4) * 3.0;
    a.row_mut(9).copy_from(&dup);
    let mut b = &a * DVector::from_fn(n, |_, _| rng.next());
    b[9] += 0.5;
    let nlp = GenericNlp::new(n)
        .quadratic(DMatrix::identity(n, n), DVector::zeros(n))
        .expect("P")
        .equalities(a.clone(), b)
        .expect("A");
    for staging in [Staging::Dense, Staging::Sparse, Staging::Auto] {
        let sol = with_staging(staging)
            .solve_raw(&nlp, &DVector::zeros(n))
            .expect("solve");
        assert_eq!(sol.status, Status::Infeasible, "{staging:?}");
        assert_eq!(sol.iterations, 0, "{staging:?}");
    }
}

#[test]
fn forced_sparse_staging_agrees_with_the_dense_path_on_the_testbed() {
    use super::tests::{near_boundary_pose, paper_at, v2};
    let t = truss_model::testbed_2d();
    let x = near_boundary_pose(&t);
    let settings = SolverSettings::default();
    // Barrier active (several QPs, W filled), barrier-free nominal step, broken R1.
    let cases = [
        paper_at(&t, &x, vec![], v2(0.05, 0.0), true),
        paper_at(&t, t.nominal_pose(), vec![], v2(0.02, 0.01), true),
        paper_at(&t, t.nominal_pose(), vec![0], v2(0.02, 0.01), true),
    ];
    for (k, p) in cases.iter().enumerate() {
        let d = with_staging(Staging::Dense).solve(p, None).expect("dense");
        let s = with_staging(Staging::Sparse)
            .solve(p, None)
            .expect("sparse");
        assert_eq!(d.status, Status::Solved, "case {k}");
        assert_eq!(s.status, Status::Solved, "case {k}");
        assert!(s.max_violation <= settings.feas_tol, "case {k}");
        // The backends' agreement contract (conformance suite): 1e-6.
        let rel = (d.objective - s.objective).abs() / d.objective.abs().max(1e-12);
        assert!(rel <= 1e-6, "case {k}: {} {}", d.objective, s.objective);
        assert!((&d.z - &s.z).amax() <= 1e-6, "case {k}");
    }
    // Five broken rollers: the sparse pre-check finds the inconsistency itself (A_eq has more
    // rows than its rank, so the verdict is not the SVD's fallback) and no QP is solved.
    let p = paper_at(
        &t,
        t.nominal_pose(),
        vec![0, 1, 2, 3, 4],
        v2(0.02, 0.01),
        true,
    );
    let verdict = SparseEqualityCheck::default().check(p.a_eq(), p.b_eq(), settings.feas_tol);
    assert_eq!(verdict, Verdict::Inconsistent);
    let s = with_staging(Staging::Sparse)
        .solve(&p, None)
        .expect("sparse");
    assert_eq!(s.status, Status::Infeasible);
    assert_eq!(s.iterations, 0);
}

/// The controller's step on a large truss with the given storage (as in the sqp-clarabel
/// tests): σ_min = `fraction`·σ_crit at the nominal pose, α = 0.2, Euler prediction.
fn large_step<'a>(
    t: &'a Truss,
    storage: truss_opt::Storage,
    fraction: f64,
    v: &[f64],
    barrier: bool,
) -> Problem<'a> {
    let mut p = Problem::new(t)
        .with_storage(storage)
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(vec![1]));
    if barrier {
        p = p.with(
            Barrier::relative(t, fraction, 0.2)
                .expect("barrier")
                .with_prediction(truss_opt::Prediction::Euler),
        );
    }
    let input = StepInput::new(t.nominal_pose().clone(), DVector::from_column_slice(v));
    p.set_state(&input).expect("state");
    p
}

/// Whether the barrier binds: the barrier-free optimum (the KKT oracle's) violates it.
fn barrier_binds(t: &Truss, fraction: f64, v: &[f64]) -> bool {
    let free = large_step(t, truss_opt::Storage::Dense, fraction, v, false);
    let z = KktOracle::new().solve(&free, None).expect("oracle").z;
    let with = large_step(t, truss_opt::Storage::Dense, fraction, v, true);
    let worst = with.verify(&z).expect("verify");
    worst.iter().any(|w| w.piece == "barrier" && w.worst > 1e-9)
}

/// Dense and sparse storage of the same step give the same solution with osqp-linearised:
/// strip-101 and octahedron-chain-16, barrier binding and not (the cases and the contract of
/// the sqp-clarabel test of the same name: identical data, products in another order,
/// objective to 1e-6 relative and z to 1e-6).
#[test]
fn dense_and_sparse_storage_give_the_same_solution() {
    let strip = truss_model::generators::strip(101).expect("strip");
    let chain = truss_model::generators::octahedron_chain(16).expect("chain");
    let cases: [(&Truss, f64, &[f64], bool); 4] = [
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
        let sd = with_staging(Staging::Auto).solve(&d, None).expect("dense");
        let ss = with_staging(Staging::Auto).solve(&s, None).expect("sparse");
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
            assert!((&sd.z - &ss.z).amax() <= 1e-6, "{}", t.name());
        }
    }
    // The strip cases at least are solved (the chain's may stop short on either storage).
    assert!(solved >= 2, "{solved} solved");
}

/// The barrier-free step on a sparse-stored strip-101 leaves no dense n × n (or rows × n)
/// matrix in the backend: H holds the nonzeros of P's upper triangle and the diagonal, A the
/// nonzeros of A_eq and the barrier rows, W was never allocated.
#[test]
fn the_barrier_free_sparse_call_holds_no_dense_matrix() {
    let t = strip(101).expect("strip");
    let p = large_step(&t, truss_opt::Storage::Sparse, 0.5, &[0.02, 0.01], true);
    assert!(p.is_sparse());
    let mut s = with_staging(Staging::Auto);
    let raw = s
        .solve_raw(&p, &DVector::zeros(p.num_vars()))
        .expect("solve");
    assert_eq!(raw.status, Status::Solved);
    assert_eq!(raw.iterations, 1);
    assert_eq!(s.data.h.len(), 0);
    assert_eq!(s.data.a.len(), 0);
    assert_eq!(s.p_sym.len(), 0);
    assert_eq!(s.metric.w.len(), 0);
    assert!(s.metric.dense_w().is_none());
    let stage = s.data.sparse.as_ref().expect("sparse stage");
    let n = p.num_vars();
    let pc = p.p_csc();
    let upper_off_diagonal = (0..n)
        .map(|j| {
            let (rows, vals) = pc.column(j);
            rows.iter()
                .zip(vals)
                .filter(|(&i, &v)| i < j && v != 0.0)
                .count()
        })
        .sum::<usize>();
    assert_eq!(stage.h.nnz(), upper_off_diagonal + n);
    let a_nonzeros = p.a_eq_csc().nzval.iter().filter(|&&v| v != 0.0).count();
    assert_eq!(stage.a.nnz(), a_nonzeros + p.num_nonlinear() * n);
    let (h_stored, a_stored) = s.qp.stored_entries().expect("cached");
    assert_eq!((h_stored, a_stored), (stage.h.nnz(), stage.a.nnz()));
}

/// A random symmetric positive semidefinite n × n matrix with about `per_col` nonzeros per
/// column (B Bᵀ of a sparse B) plus a diagonal.
fn sparse_psd(rng: &mut Lcg, n: usize, per_col: usize) -> DMatrix<f64> {
    let b = sparse_matrix(rng, n, n, per_col);
    &b * b.transpose() * 1e-2 + DMatrix::identity(n, n)
}

/// The sparse path's P (the upper triangle of ½(P + Pᵀ) in CSC, every diagonal entry
/// stored) is the dense path's p_sym entry for entry, for a P that is not symmetric.
#[test]
fn the_sparse_symmetrised_p_is_the_dense_one() {
    let mut rng = Lcg(11);
    let n = 40;
    let mut p = sparse_psd(&mut rng, n, 2);
    p[(3, 17)] += 0.25; // not symmetric
    p[(5, 5)] = 0.0; // a missing diagonal entry is still stored
    let (upper, diag) = model::symmetric_upper(&CscMatrix::from_dense(&p, 0.0));
    let p_sym = (&p + p.transpose()) * 0.5;
    let dense = upper.to_dense();
    for j in 0..n {
        for i in 0..n {
            let expect = if i <= j { p_sym[(i, j)] } else { 0.0 };
            assert_eq!(dense[(i, j)], expect, "({i}, {j})");
        }
        assert_eq!(upper.rowval[diag[j]], j);
    }
    // Symmetric products from the upper triangle.
    let x = DVector::from_fn(n, |_, _| rng.next());
    assert!((qp::sym_upper_mul(&upper, &x) - &p_sym * &x).amax() < 1e-12);
}

/// The damped BFGS update of the sparse path (P in CSC, W implicit while 0) is the dense
/// path's update: two successive steps, from W = 0 and from the filled W, agree to rounding;
/// a skipped update (s = 0) leaves W implicit.
#[test]
fn the_sparse_curvature_update_is_the_dense_one() {
    let mut rng = Lcg(5);
    let n = 30;
    let p = sparse_psd(&mut rng, n, 2);
    let (upper, _) = model::symmetric_upper(&CscMatrix::from_dense(&p, 0.0));
    let (mut dense, mut sparse) = (CurvatureMetric::default(), CurvatureMetric::default());
    dense.reset(n);
    sparse.reset_sparse(n);
    sparse.update_sparse(&upper, &DVector::zeros(n), &DVector::zeros(n), 1e6);
    assert!(sparse.dense_w().is_none(), "s = 0 is skipped");
    for k in 0..2 {
        let s = DVector::from_fn(n, |_, _| rng.next());
        // Negative curvature along s on the second step, so that the damping acts.
        let y_l = &p * &s + DVector::from_fn(n, |_, _| rng.next()) * (1.0 - 3.0 * k as f64);
        dense.update(&p, &s, &y_l, 1e6);
        sparse.update_sparse(&upper, &s, &y_l, 1e6);
        let w = sparse.dense_w().expect("filled");
        let scale = dense.w.amax().max(1.0);
        assert!((w - &dense.w).amax() <= 1e-12 * scale, "step {k}");
        assert_eq!(w, &w.transpose(), "step {k}: symmetric");
        let d = DVector::from_fn(n, |_, _| rng.next());
        assert!((sparse.times(&d) - dense.times(&d)).amax() <= 1e-12 * scale);
    }
    sparse.reset_sparse(n);
    assert!(sparse.dense_w().is_none());
    assert_eq!(
        sparse.times(&DVector::from_element(n, 1.0)),
        DVector::zeros(n)
    );
}
