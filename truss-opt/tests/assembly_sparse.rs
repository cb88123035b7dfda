//! The large-truss (sparse) assembly against the dense one (issue 14). The same problem is
//! assembled on two copies of a truss, one forced dense ([`SpectrumMethod::Dense`]) and one
//! sparse ([`SpectrumMethod::Sparse`], what `Auto` picks from
//! [`truss_model::SPARSE_MIN_COORDS`] coordinates on), at seeded random poses of strips,
//! lattices (over-braced) and octahedron chains above the threshold. Every matrix and vector
//! of the QP data must agree to 1e-12 relative to the largest entry: the sparse path sums the
//! same products (one (2D)×(2D) outer product per edge for P = 2RᵀR, the block (Bᵀ)⁺ for the
//! inverse-kinematics rows) in another order, so they differ by rounding only, a few ulps of
//! sums of at most 2D·(vertex degree) terms. The verification (which on the sparse path
//! measures the barrier with the sparse spectrum) must agree to 1e-9 relative, the accuracy
//! the sparse spectrum is tested to (truss-model/tests/sparse_spectrum.rs).

use nalgebra::{DMatrix, DVector};
use truss_model::{generators, SpectrumMethod, Truss};
use truss_opt::{
    Barrier, BrokenRollers, LengthRateObjective, LoopClosure, Motion, Problem, RigidBody,
    RollerSpeedLimit, SoftMotion, StepContext, StepInput,
};

/// A seeded pose: the nominal one plus a perturbation of `amp` metres per coordinate from a
/// fixed linear congruential sequence.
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

fn problem(t: &Truss, sigma_min: f64, soft: bool) -> Problem<'_> {
    let p = Problem::new(t).with_objective(LengthRateObjective::with_k_f(0.7).expect("k_f"));
    let p = if soft {
        p.with(SoftMotion::default())
    } else {
        p.with(Motion::all_axes())
    };
    p.with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(vec![0, 4]))
        .with(RollerSpeedLimit::default())
        .with(Barrier::new(sigma_min, 0.2).expect("barrier"))
}

fn close(what: &str, a: &DMatrix<f64>, b: &DMatrix<f64>, rel: f64) {
    assert_eq!(a.shape(), b.shape(), "{what}: shapes");
    let scale = a.amax().max(b.amax()).max(f64::MIN_POSITIVE);
    let diff = (a - b).amax();
    assert!(
        diff <= rel * scale,
        "{what}: differ by {diff:e} (scale {scale:e})"
    );
}

fn closev(what: &str, a: &DVector<f64>, b: &DVector<f64>, rel: f64) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    if a.is_empty() {
        return;
    }
    let scale = a.amax().max(b.amax()).max(f64::MIN_POSITIVE);
    let diff = (a - b).amax();
    assert!(
        diff <= rel * scale,
        "{what}: differ by {diff:e} (scale {scale:e})"
    );
}

/// The trusses and how many seeded poses each (fewer on the largest, whose dense reference
/// SVDs dominate the test's time).
fn trusses() -> Vec<(Truss, u64)> {
    [
        (generators::strip(21), 3),
        (generators::strip(101), 1),
        (generators::lattice(7), 2),
        (generators::lattice(10), 1),
        (generators::octahedron_chain(8), 2),
    ]
    .into_iter()
    .map(|(t, k)| (t.expect("generator"), k))
    .collect()
}

#[test]
fn sparse_assembly_equals_the_dense_one_on_large_trusses() {
    for (t, seeds) in trusses() {
        assert!(
            t.num_coords() >= truss_model::SPARSE_MIN_COORDS,
            "{} is below the threshold",
            t.name()
        );
        let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
        let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
        for seed in 0..seeds {
            let x = pose(&t, seed, 0.02);
            let sigma = dense.sigma_crit(&x).expect("σ_crit");
            let mut v = vec![0.02, -0.01, 0.005];
            v.truncate(t.dim());
            let input = StepInput::new(x.clone(), DVector::from_vec(v));
            for soft in [false, true] {
                let name = format!("{} seed {seed} soft {soft}", t.name());
                let mut pd = problem(&dense, 0.5 * sigma, soft);
                let mut ps = problem(&sparse, 0.5 * sigma, soft);
                pd.set_state(&input).expect("dense state");
                ps.set_state(&input).expect("sparse state");
                assert!(!pd.context().expect("ctx").is_sparse());
                assert!(ps.context().expect("ctx").is_sparse());
                close(&format!("{name} P"), pd.p(), ps.p(), 1e-12);
                closev(&format!("{name} q"), pd.q(), ps.q(), 1e-12);
                close(&format!("{name} A_eq"), pd.a_eq(), ps.a_eq(), 1e-12);
                closev(&format!("{name} b_eq"), pd.b_eq(), ps.b_eq(), 1e-12);
                close(&format!("{name} A_in"), pd.a_ineq(), ps.a_ineq(), 1e-12);
                closev(&format!("{name} b_in"), pd.b_ineq(), ps.b_ineq(), 1e-12);
                // The P block against 2RᵀR formed here, densely and independently.
                let r = t.rigidity_matrix(&x).expect("R");
                let n = t.num_coords();
                close(
                    &format!("{name} P vs 2RᵀR"),
                    &ps.p().view((0, 0), (n, n)).into_owned(),
                    &(r.tr_mul(&r) * 2.0),
                    1e-12,
                );
                // Verification at a small candidate: every piece's measure agrees.
                let z = DVector::from_fn(ps.num_vars(), |i, _| 1e-3 * ((i as f64) * 0.61).sin());
                let vd = pd.verify(&z).expect("dense verify");
                let vs = ps.verify(&z).expect("sparse verify");
                assert_eq!(vd.len(), vs.len());
                for (a, b) in vd.iter().zip(&vs) {
                    assert_eq!(a.piece, b.piece);
                    assert!(
                        (a.worst - b.worst).abs() <= 1e-9 * a.worst.abs().max(sigma),
                        "{name} {}: {} vs {}",
                        a.piece,
                        a.worst,
                        b.worst
                    );
                }
            }
        }
    }
}

/// The dense path is what small trusses keep: below the threshold `Auto` resolves dense.
#[test]
fn small_trusses_stay_on_the_dense_path() {
    for t in [truss_model::testbed_2d(), truss_model::octahedron_3d()] {
        let input = StepInput::new(t.nominal_pose().clone(), DVector::zeros(t.dim()));
        let ctx = StepContext::new(&t, &input, false).expect("ctx");
        assert!(!ctx.is_sparse(), "{}", t.name());
    }
    let big = generators::strip(21).expect("strip");
    let input = StepInput::new(big.nominal_pose().clone(), DVector::zeros(2));
    assert!(StepContext::new(&big, &input, false)
        .expect("ctx")
        .is_sparse());
}
