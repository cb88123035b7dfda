//! Dense against sparse storage of the same assembled problem ([`Storage`], issue 14): the
//! same truss, pieces and state, assembled once into dense matrices and once into CSC.
//!
//! What must agree, and how closely:
//! - A_eq, b_eq, A_in, b_in exactly (bit for bit up to the sign of zero): every built-in
//!   piece's sparse rows sum the same products in the same order as its dense rows, and the
//!   triplets are summed in the order they were pushed; the custom dense-only piece goes
//!   through the default fallback, which copies its dense block's nonzeros.
//! - P and q exactly on the large-truss path (`truss.uses_sparse()`), where the dense
//!   objective is the same edge-by-edge sum; on small trusses the dense objective forms
//!   2RᵀR by a matrix product and the sparse one edge by edge, so there they agree to
//!   rounding: 1e-14 relative to the largest entry (each entry sums at most 2D·degree
//!   products of unit-normal components, a few ulps).
//! - The dense accessors of the sparse storage are the CSC densified; the CSC accessors of
//!   the dense storage are the dense matrices' nonzeros; verification, objective and its
//!   gradient agree (to 1e-15 relative where only the order of a matrix-vector product
//!   differs).

use nalgebra::{DMatrix, DVector, DVectorViewMut};
use proptest::prelude::*;
use truss_model::{generators, SpectrumMethod, Truss};
use truss_opt::{
    Barrier, BrokenRollers, Clearance, ConstraintSet, EdgeLengthBounds, LengthRateObjective,
    LinearRowsMut, LoopClosure, Motion, NlpProblem, OptError, Problem, RigidBody, RollerSpeedLimit,
    RowCounts, SoftMotion, SparseRowsMut, StepContext, StepInput, Storage, VarLayout,
};

/// A user's piece written only against the dense API: one equality (the mean of ẋ over the
/// target's coordinates is its commanded value), one inequality per vertex pair (0, last)
/// coordinate, one extra variable with an objective weight and a cross term.
#[derive(Debug)]
struct DenseOnly;

impl ConstraintSet for DenseOnly {
    fn name(&self) -> &str {
        "dense-only"
    }
    fn extra_variables(&self, _: &StepContext) -> Result<usize, OptError> {
        Ok(1)
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts, OptError> {
        Ok(RowCounts {
            eq: 1,
            ineq: ctx.truss.dim(),
            nonlinear: 0,
        })
    }
    fn linear(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        mut eq: LinearRowsMut<'_>,
        mut ineq: LinearRowsMut<'_>,
    ) -> Result<(), OptError> {
        let t = ctx.truss;
        let dim = t.dim();
        for a in 0..dim {
            eq.a[(0, vars.xdot.start + t.coord(t.target(), a))] += 1.0 / dim as f64;
            ineq.a[(a, vars.xdot.start + t.coord(0, a))] = 0.3;
            ineq.a[(a, vars.xdot.start + t.coord(t.num_vertices() - 1, a))] -= 0.7;
            ineq.a[(a, vars.own.start)] = -1.0;
            ineq.b[a] = 0.01 * (a as f64 + 1.0);
        }
        eq.a[(0, vars.own.start)] = 0.5;
        eq.b[0] = ctx.target_velocity.sum() / dim as f64;
        Ok(())
    }
    fn objective(
        &self,
        _: &StepContext,
        vars: &VarLayout,
        p: &mut DMatrix<f64>,
        q: &mut DVector<f64>,
    ) {
        let s = vars.own.start;
        p[(s, s)] += 3.0;
        p[(s, 0)] += 0.25;
        p[(0, s)] += 0.25;
        q[s] += -0.1;
    }
}

fn pose(t: &Truss, seed: u64, amp: f64) -> DVector<f64> {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(1);
    t.nominal_pose()
        + DVector::from_fn(t.num_coords(), |_, _| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            amp * (((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5)
        })
}

fn problem(t: &Truss, storage: Storage, soft: bool, clearance: bool, sigma: f64) -> Problem<'_> {
    let p = Problem::new(t)
        .with_objective(LengthRateObjective::with_k_f(0.7).expect("k_f"))
        .with_storage(storage);
    let p = if soft {
        p.with(SoftMotion::default())
    } else {
        p.with(Motion::all_axes())
    };
    let p = p
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(vec![0, 2]))
        .with(RollerSpeedLimit::default())
        .with(EdgeLengthBounds::with_bounds(0.15, 3.0).expect("bounds"))
        .with(DenseOnly)
        .with(Barrier::new(sigma, 0.2).expect("barrier"));
    if clearance {
        p.with(Clearance::new(0.01, 0.2).expect("clearance"))
    } else {
        p
    }
}

fn same(what: &str, a: &DMatrix<f64>, b: &DMatrix<f64>) {
    assert_eq!(a.shape(), b.shape(), "{what}: shapes");
    if let Some(k) = (0..a.len()).find(|&k| a.as_slice()[k] != b.as_slice()[k]) {
        panic!(
            "{what}: entry {k} differs: {} vs {}",
            a.as_slice()[k],
            b.as_slice()[k]
        );
    }
}

fn close(what: &str, a: &[f64], b: &[f64], rel: f64) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = a
        .iter()
        .chain(b)
        .fold(f64::MIN_POSITIVE, |m, v| m.max(v.abs()));
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(
        diff <= rel * scale,
        "{what}: differ by {diff:e} (scale {scale:e})"
    );
}

/// The trusses: every generator below and above the threshold, and both presets.
fn truss(index: usize) -> Truss {
    let built = match index {
        0 => Ok(truss_model::testbed_2d()),
        1 => Ok(truss_model::octahedron_3d()),
        2 => generators::strip(5),
        3 => generators::strip(21),
        4 => generators::lattice(3),
        5 => generators::lattice(7),
        6 => generators::octahedron_chain(2),
        7 => generators::octahedron_chain(8),
        _ => generators::strip(21).map(|t| t.with_spectrum_method(SpectrumMethod::Dense)),
    };
    built.expect("truss")
}
const TRUSSES: usize = 9;

fn compare(t: &Truss, seed: u64, soft: bool) {
    let x = pose(t, seed, 0.02);
    let sigma = 0.5 * t.sigma_crit(&x).expect("σ_crit");
    let mut v = vec![0.02, -0.01, 0.005];
    v.truncate(t.dim());
    let input = StepInput::new(x, DVector::from_vec(v));
    // Clearance has one row per pair of edges: only on the small ones.
    let clearance = t.num_edges() <= 70;
    let mut pd = problem(t, Storage::Dense, soft, clearance, sigma);
    let mut ps = problem(t, Storage::Sparse, soft, clearance, sigma);
    pd.set_state(&input).expect("dense state");
    ps.set_state(&input).expect("sparse state");
    let name = format!("{} seed {seed} soft {soft}", t.name());
    assert!(!NlpProblem::is_sparse(&pd) && NlpProblem::is_sparse(&ps));
    assert_eq!(pd.num_vars(), ps.num_vars());
    // Linear rows: exact.
    same(&format!("{name} A_eq"), pd.a_eq(), ps.a_eq());
    same(&format!("{name} A_in"), pd.a_ineq(), ps.a_ineq());
    assert_eq!(pd.b_eq(), ps.b_eq(), "{name} b_eq");
    assert_eq!(pd.b_ineq(), ps.b_ineq(), "{name} b_in");
    // P and q: exact on the large-truss path, to rounding below it.
    if t.uses_sparse() {
        same(&format!("{name} P"), pd.p(), ps.p());
        assert_eq!(pd.q(), ps.q(), "{name} q");
    } else {
        close(
            &format!("{name} P"),
            pd.p().as_slice(),
            ps.p().as_slice(),
            1e-14,
        );
        close(
            &format!("{name} q"),
            pd.q().as_slice(),
            ps.q().as_slice(),
            1e-14,
        );
    }
    // The sparse storage's dense view is its CSC densified, and P is symmetric there.
    same(&format!("{name} P csc"), &ps.p_csc().to_dense(), ps.p());
    same(
        &format!("{name} A_eq csc"),
        &ps.a_eq_csc().to_dense(),
        ps.a_eq(),
    );
    same(
        &format!("{name} A_in csc"),
        &ps.a_ineq_csc().to_dense(),
        ps.a_ineq(),
    );
    // The dense storage's CSC view holds exactly its nonzeros.
    let c = pd.a_ineq_csc();
    assert_eq!(c.nnz(), pd.a_ineq().iter().filter(|v| **v != 0.0).count());
    same(
        &format!("{name} dense A_in csc"),
        &c.to_dense(),
        pd.a_ineq(),
    );
    // The sparse R and (Bᵀ)⁺R rows hold every nonzero of the dense ones.
    let ctx = ps.context().expect("ctx");
    same(
        &format!("{name} R rows"),
        &ctx.rigidity_rows().to_dense(),
        ctx.rigidity(),
    );
    same(
        &format!("{name} IK rows"),
        &ctx.inverse_kinematics_rows().to_dense(),
        ctx.inverse_kinematics(),
    );
    // Objective, gradient, violations at a candidate.
    let z = DVector::from_fn(ps.num_vars(), |i, _| {
        1e-3 * ((i as f64) * 0.61 + seed as f64).sin()
    });
    close(
        &format!("{name} objective"),
        &[pd.objective_value(&z)],
        &[ps.objective_value(&z)],
        1e-13,
    );
    close(
        &format!("{name} gradient"),
        pd.objective_gradient(&z).as_slice(),
        ps.objective_gradient(&z).as_slice(),
        1e-13,
    );
    let vd = pd.verify(&z).expect("dense verify");
    let vs = ps.verify(&z).expect("sparse verify");
    for (a, b) in vd.iter().zip(&vs) {
        assert_eq!(a.piece, b.piece);
        close(
            &format!("{name} verify {}", a.piece),
            &[a.worst],
            &[b.worst],
            1e-13,
        );
    }
    close(
        &format!("{name} linear violation"),
        &[pd.linear_violation(&z).max],
        &[ps.linear_violation(&z).max],
        1e-13,
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
    #[test]
    fn dense_and_sparse_storage_assemble_the_same_problem(
        index in 0..TRUSSES, seed in 0u64..1000, soft in any::<bool>()
    ) {
        compare(&truss(index), seed, soft);
    }
}

/// Every truss at least once (the proptest draws a few at random).
#[test]
fn every_truss_once() {
    for index in 0..TRUSSES {
        compare(&truss(index), 7, index % 2 == 0);
    }
}

#[test]
fn auto_storage_follows_the_truss_size() {
    let small = truss_model::testbed_2d();
    // strip-21 (66 coordinates) takes the large-truss path but stays dense; strip-41 (126)
    // is stored sparse.
    let middle = generators::strip(21).expect("strip");
    let large = generators::strip(41).expect("strip");
    assert!(middle.uses_sparse() && middle.num_coords() < truss_opt::SPARSE_STORAGE_MIN_COORDS);
    assert!(large.num_coords() >= truss_opt::SPARSE_STORAGE_MIN_COORDS);
    assert!(!Problem::new(&small).is_sparse());
    assert!(!Problem::new(&middle).is_sparse());
    assert!(Problem::new(&large).is_sparse());
    assert!(!Problem::new(&large)
        .with_storage(Storage::Dense)
        .is_sparse());
    assert!(Problem::new(&small)
        .with_storage(Storage::Sparse)
        .is_sparse());
}

/// A sparse piece that writes outside its block is an error naming it, not a panic.
#[derive(Debug)]
struct OutOfRange(bool);

impl ConstraintSet for OutOfRange {
    fn name(&self) -> &str {
        "out-of-range"
    }
    fn counts(&self, _: &StepContext) -> Result<RowCounts, OptError> {
        Ok(RowCounts {
            eq: 1,
            ..Default::default()
        })
    }
    fn linear_sparse(
        &self,
        _: &StepContext,
        vars: &VarLayout,
        mut eq: SparseRowsMut<'_>,
        _: SparseRowsMut<'_>,
    ) -> Result<(), OptError> {
        if self.0 {
            eq.add(1, 0, 1.0);
        } else {
            eq.add(0, vars.n, 1.0);
        }
        Ok(())
    }
}

/// A dense-only piece that writes a NaN: the finiteness check over the CSC values catches it.
#[derive(Debug)]
struct NanPiece;

impl ConstraintSet for NanPiece {
    fn name(&self) -> &str {
        "nan"
    }
    fn counts(&self, _: &StepContext) -> Result<RowCounts, OptError> {
        Ok(RowCounts {
            ineq: 1,
            ..Default::default()
        })
    }
    fn linear(
        &self,
        _: &StepContext,
        _: &VarLayout,
        _: LinearRowsMut<'_>,
        ineq: LinearRowsMut<'_>,
    ) -> Result<(), OptError> {
        let mut a = ineq.a;
        a[(0, 0)] = f64::NAN;
        let _: DVectorViewMut<'_, f64> = ineq.b;
        Ok(())
    }
}

#[test]
fn bad_sparse_entries_are_typed_errors() {
    let t = generators::strip(21).expect("strip");
    let input = StepInput::new(t.nominal_pose().clone(), DVector::from_vec(vec![0.01, 0.0]));
    for below in [true, false] {
        let mut p = Problem::new(&t)
            .with_storage(Storage::Sparse)
            .with(RigidBody)
            .with(OutOfRange(below));
        match p.set_state(&input) {
            Err(OptError::InconsistentPiece { piece, .. }) => assert_eq!(piece, "out-of-range"),
            other => panic!("expected an inconsistent piece, got {other:?}"),
        }
    }
    for storage in [Storage::Dense, Storage::Sparse] {
        let mut p = Problem::new(&t).with_storage(storage).with(NanPiece);
        assert!(matches!(
            p.set_state(&input),
            Err(OptError::NonFinite { .. })
        ));
    }
}
