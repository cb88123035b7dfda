//! The least-squares realisation (`Truss::realise_least_squares`) and the Hessian solve of its
//! derivative (`Truss::solve_realisation_hessian`), on over-braced lattices (lattice-3 on the
//! dense path, lattice-7 on the sparse one) and on minimally rigid trusses, where it must be the
//! exact realisation itself.
//!
//! Checks are independent of the code under test: stationarity Kᵀ F = 0 with a dense K built
//! here, local minimality of ‖F‖² against random perturbations, and central differences of the
//! realised pose for the derivative.

use nalgebra::{DMatrix, DVector};
use truss_model::{generators, preset, SpectrumMethod, Truss};

/// A smooth, deterministic perturbation of the nominal pose (amplitude `a` m).
fn perturbed(t: &Truss, a: f64, seed: usize) -> DVector<f64> {
    let n = t.num_coords();
    t.nominal_pose()
        + DVector::from_fn(n, |i, _| a * ((i * (5 + seed) + 2 * seed + 1) as f64).sin())
}

/// A length vector off the realisable set: L(x) plus a deterministic perturbation of size `a`.
fn unrealisable(t: &Truss, x: &DVector<f64>, a: f64) -> DVector<f64> {
    let l = t.edge_lengths(x).expect("lengths");
    let m = l.len();
    l + DVector::from_fn(m, |e, _| a * ((3 * e + 1) as f64).cos())
}

/// F(x) = [L(x) − L*; A_fixed (x − start)].
fn residual(
    t: &Truss,
    x: &DVector<f64>,
    target: &DVector<f64>,
    start: &DVector<f64>,
) -> DVector<f64> {
    let l = t.edge_lengths(x).expect("lengths");
    let m = l.len();
    let mut f = DVector::zeros(m + t.fixed().len());
    f.rows_mut(0, m).copy_from(&(l - target));
    for (k, fc) in t.fixed().iter().enumerate() {
        let i = t.coord(fc.vertex, fc.axis);
        f[m + k] = x[i] - start[i];
    }
    f
}

fn lattices() -> Vec<Truss> {
    let t3 = generators::lattice(3).expect("lattice-3");
    let t7 = generators::lattice(7).expect("lattice-7");
    assert!(!t3.uses_sparse() && t7.uses_sparse());
    assert!(t3.is_over_braced() && t7.is_over_braced());
    vec![t3, t7]
}

#[test]
fn on_minimally_rigid_trusses_it_is_the_exact_realisation() {
    for t in [
        preset("testbed-2d").expect("testbed"),
        preset("octahedron-3d").expect("octahedron"),
        generators::strip(21).expect("strip-21"),
    ] {
        assert!(!t.is_over_braced(), "{}", t.name());
        let x = perturbed(&t, 0.02, 1);
        let target = t.edge_lengths(&x).expect("lengths");
        let start = t.nominal_pose().clone();
        let exact = t.realise(&target, &start).expect("realise");
        let lsq = t.realise_least_squares(&target, &start).expect("lsq");
        assert_eq!(exact, lsq, "{}", t.name());
    }
}

#[test]
fn realisable_lengths_are_realised_exactly() {
    for t in lattices() {
        let start = t.nominal_pose().clone();
        // A pose reached from the start with its fixed coordinates held: realise its lengths.
        let mut truth = perturbed(&t, 0.03, 2);
        for fc in t.fixed() {
            let i = t.coord(fc.vertex, fc.axis);
            truth[i] = start[i];
        }
        let target = t.edge_lengths(&truth).expect("lengths");
        let x = t.realise_least_squares(&target, &start).expect("lsq");
        let err = (t.edge_lengths(&x).expect("lengths") - &target).amax();
        assert!(err <= 1e-11, "{}: max |L − L*| = {err:e}", t.name());
    }
}

#[test]
fn unrealisable_lengths_give_a_local_least_squares_minimum() {
    for t in lattices() {
        let start = perturbed(&t, 0.02, 3);
        let target = unrealisable(&t, &start, 1e-3);
        let x = t.realise_least_squares(&target, &start).expect("lsq");
        let f = residual(&t, &x, &target, &start);
        // The lengths are not realised (it is a genuine least-squares point) ...
        assert!(f.rows(0, t.num_edges()).amax() > 1e-5, "{}", t.name());
        // ... the fixed coordinates are held ...
        assert!(
            f.rows(t.num_edges(), t.fixed().len()).amax() <= 1e-12,
            "{}",
            t.name()
        );
        // ... it is stationary: Kᵀ F = 0, relative to ‖K‖‖F‖ (‖K‖ = O(1)) ...
        let k = t.constraint_matrix(&t.rigidity_matrix(&x).expect("R"));
        let grad = k.tr_mul(&f);
        assert!(
            grad.amax() <= 1e-10 * f.norm(),
            "{}: ‖KᵀF‖∞ = {:e}, ‖F‖ = {:e}",
            t.name(),
            grad.amax(),
            f.norm()
        );
        // ... and a local minimum: no perturbation of size 1e-4 m lowers ‖F‖².
        let phi = f.norm_squared();
        let n = t.num_coords();
        for seed in 0..40 {
            let p = DVector::from_fn(n, |i, _| 1e-4 * ((i * 13 + seed * 7 + 5) as f64).sin());
            let fp = residual(&t, &(&x + p), &target, &start);
            assert!(
                fp.norm_squared() >= phi,
                "{} seed {seed}: {:e} < {:e}",
                t.name(),
                fp.norm_squared(),
                phi
            );
        }
    }
}

#[test]
fn sparse_and_dense_least_squares_realisations_agree() {
    let t = generators::lattice(7).expect("lattice-7");
    let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
    let start = perturbed(&t, 0.02, 4);
    let target = unrealisable(&t, &start, 1e-3);
    let a = t.realise_least_squares(&target, &start).expect("sparse");
    let b = dense.realise_least_squares(&target, &start).expect("dense");
    assert!((&a - &b).amax() <= 1e-10, "{:e}", (&a - &b).amax());
}

/// ∂x/∂L* = H⁻¹ R(x)ᵀ against central differences of the realised pose (h = 1e-6 m: truncation
/// h²·|x'''| ≈ 1e-12, the realisation's stopping error ≈ 1e-14/h = 1e-8), to 1e-6 relative; and
/// the Gauss–Newton derivative K⁺[I; 0] (the curvature term left out) must miss by more, so the
/// test sees the term.
#[test]
fn the_hessian_solve_gives_the_derivative_of_the_realised_pose() {
    for t in lattices() {
        for method in [SpectrumMethod::Auto, SpectrumMethod::Dense] {
            let t = t.clone().with_spectrum_method(method);
            let start = perturbed(&t, 0.02, 5);
            let target = unrealisable(&t, &start, 2e-3);
            let x = t.realise_least_squares(&target, &start).expect("lsq");
            let r = t.rigidity_matrix(&x).expect("R");
            let deriv = t
                .solve_realisation_hessian(&x, &target, &r.transpose())
                .expect("hessian solve");
            let k = t.constraint_matrix(&r);
            let gn = k
                .clone()
                .svd(true, true)
                .solve(
                    &DMatrix::from_fn(k.nrows(), r.nrows(), |i, j| if i == j { 1.0 } else { 0.0 }),
                    1e-12,
                )
                .expect("K⁺");
            let h = 1e-6;
            let mut worst: f64 = 0.0;
            let mut worst_gn: f64 = 0.0;
            for e in (0..t.num_edges()).step_by(1 + t.num_edges() / 10) {
                let mut tp = target.clone();
                let mut tm = target.clone();
                tp[e] += h;
                tm[e] -= h;
                let xp = t.realise_least_squares(&tp, &start).expect("+h");
                let xm = t.realise_least_squares(&tm, &start).expect("−h");
                let fd = (xp - xm) / (2.0 * h);
                let scale = fd.amax().max(1e-3);
                worst = worst.max((deriv.column(e) - &fd).amax() / scale);
                worst_gn = worst_gn.max((gn.column(e) - &fd).amax() / scale);
            }
            assert!(
                worst <= 1e-6,
                "{} {method}: relative error {worst:e}",
                t.name()
            );
            assert!(
                worst_gn > 10.0 * worst.max(1e-7),
                "{} {method}: the Gauss–Newton derivative is as good ({worst_gn:e}): the curvature term is not tested",
                t.name()
            );
        }
    }
}

#[test]
fn bad_targets_are_typed_errors() {
    let t = generators::lattice(3).expect("lattice-3");
    let start = t.nominal_pose().clone();
    let mut l = t.edge_lengths(&start).expect("lengths");
    l[0] = f64::NAN;
    assert!(t.realise_least_squares(&l, &start).is_err());
    let short = DVector::from_element(2, 1.0);
    assert!(t.realise_least_squares(&short, &start).is_err());
    assert!(t
        .solve_realisation_hessian(&start, &short, &DMatrix::zeros(t.num_coords(), 1))
        .is_err());
    // A folded tube (triangle inequality broken) has no realisation in any sense.
    let mut folded = t.edge_lengths(&start).expect("lengths");
    folded[0] = folded[1] + folded[2] + 0.1;
    assert!(t.realise_least_squares(&folded, &start).is_err());
}
