//! The sparse least-squares paths of over-braced trusses against the dense ones.
//!
//! `Truss::solve_constraint_least_squares_sparse` (sparse normal equations of
//! K = [R; A_fixed] with one refinement step) against a dense Householder QR of K, the
//! forward-kinematics Jacobian and the Newton realisation on the sparse path
//! ([`SpectrumMethod::Sparse`]) against the forced-dense path ([`SpectrumMethod::Dense`]), on
//! lattice-7 and lattice-10 (over-braced, K taller than wide) and strip-21 (minimally rigid, K
//! square), at nominal and perturbed poses.
//!
//! Tolerances: a least-squares solution computed backward stably differs from the exact one by
//! about ε·cond(K)² relative (the residual term; ε·cond(K) without a residual), and the
//! refined normal equations are as accurate once ε·cond(K)² ≪ 1. Each comparison therefore
//! allows 100·ε·cond(K)² relative to max(‖y‖, ‖b‖), with cond(K) measured from K's dense
//! singular values, and checks that this bound is itself below 1e-9 (so the test can fail).

use nalgebra::{DMatrix, DVector};
use truss_model::{generators, SpectrumMethod, Truss};

fn trusses() -> Vec<Truss> {
    vec![
        generators::lattice(7).expect("lattice-7"),
        generators::lattice(10).expect("lattice-10"),
        generators::strip(21).expect("strip-21"),
    ]
}

/// Nominal and a smooth perturbation of it with the fixed coordinates kept.
fn poses(t: &Truss) -> Vec<DVector<f64>> {
    let n = t.num_coords();
    let mut x = t.nominal_pose() + DVector::from_fn(n, |i, _| 0.03 * ((i * 7 + 3) as f64).sin());
    for f in t.fixed() {
        let i = t.coord(f.vertex, f.axis);
        x[i] = t.nominal_pose()[i];
    }
    vec![t.nominal_pose().clone(), x]
}

fn constraint(t: &Truss, x: &DVector<f64>) -> DMatrix<f64> {
    t.constraint_matrix(&t.rigidity_matrix(x).expect("R"))
}

/// 100·ε·cond(K)², checked to be a meaningful (≤ 1e-9) tolerance.
fn tolerance(k: &DMatrix<f64>, what: &str) -> f64 {
    let sv = k.clone().singular_values();
    let cond = sv.max() / sv.min();
    let tol = 100.0 * f64::EPSILON * cond * cond;
    assert!(
        tol <= 1e-9,
        "{what}: cond(K) = {cond:e} leaves no meaningful tolerance"
    );
    tol
}

fn rhs(rows: usize, cols: usize, seed: usize) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |i, j| {
        ((i * 31 + j * 17 + seed) as f64 * 0.61).sin()
    })
}

fn rel_col_diff(a: &DMatrix<f64>, b: &DMatrix<f64>, scale: &DMatrix<f64>) -> f64 {
    (0..a.ncols())
        .map(|j| {
            (a.column(j) - b.column(j)).norm() / a.column(j).norm().max(scale.column(j).norm())
        })
        .fold(0.0, f64::max)
}

#[test]
fn least_squares_solves_match_a_dense_qr() {
    for t in trusses() {
        let (n, rows) = (t.num_coords(), t.num_edges() + t.fixed().len());
        for (p, x) in poses(&t).iter().enumerate() {
            let what = format!("{} pose {p}", t.name());
            let k = constraint(&t, x);
            let tol = tolerance(&k, &what);
            let qr = k.clone().qr();
            let (q, r) = (qr.q(), qr.r());

            // argmin ‖K y − b‖: the dense reference R⁻¹ Qᵀ b.
            let b = rhs(rows, 3, p);
            let dense = r
                .solve_upper_triangular(&(q.transpose() * &b))
                .expect("full rank");
            let sparse = t
                .solve_constraint_least_squares_sparse(x, &b, false)
                .expect("sizes")
                .expect("the sparse path applies");
            let d = rel_col_diff(&dense, &sparse, &b);
            assert!(d <= tol, "{what}: least squares differ by {d:e} > {tol:e}");
            // Optimality measured independently of both solvers: Kᵀ(b − K y) = 0.
            let normal = k.tr_mul(&(&b - &k * &sparse));
            assert!(
                normal.amax() <= 1e-12 * b.amax(),
                "{what}: normal-equation residual {:e}",
                normal.amax()
            );

            // Minimum-norm solution of Kᵀ y = c: the dense reference Q R⁻ᵀ c.
            let c = rhs(n, 3, 11 + p);
            let dense_t = &q * r.transpose().solve_lower_triangular(&c).expect("full rank");
            let sparse_t = t
                .solve_constraint_least_squares_sparse(x, &c, true)
                .expect("sizes")
                .expect("the sparse path applies");
            let d = rel_col_diff(&dense_t, &sparse_t, &c);
            assert!(
                d <= tol,
                "{what}: transposed solves differ by {d:e} > {tol:e}"
            );
            let consistency = k.tr_mul(&sparse_t) - &c;
            assert!(
                consistency.amax() <= 1e-12 * c.amax(),
                "{what}: Kᵀy − c = {:e}",
                consistency.amax()
            );
        }
        // A right-hand side of the wrong size is a typed error, not a panic.
        assert!(t
            .solve_constraint_least_squares_sparse(t.nominal_pose(), &DMatrix::zeros(2, 1), false)
            .is_err());
    }
}

#[test]
fn uses_sparse_follows_the_method_and_the_size() {
    for t in [
        truss_model::testbed_2d(),
        generators::lattice(10).expect("lattice-10"),
    ] {
        for m in SpectrumMethod::ALL {
            let u = t.clone().with_spectrum_method(m);
            assert_eq!(
                u.uses_sparse(),
                m.resolve(t.num_coords()) == SpectrumMethod::Sparse,
                "{} {m}",
                t.name()
            );
        }
    }
    // The presets are below the threshold under Auto: every path stays dense there.
    assert!(!truss_model::testbed_2d().uses_sparse());
    assert!(!truss_model::octahedron_3d().uses_sparse());
    assert!(generators::lattice(10).expect("lattice").uses_sparse());
}

#[test]
fn sparse_jacobian_matches_the_dense_one() {
    for t in trusses() {
        let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
        let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
        for (p, x) in poses(&t).iter().enumerate() {
            let what = format!("{} pose {p}", t.name());
            let tol = tolerance(&constraint(&t, x), &what);
            let jd = dense.jacobian(x).expect("dense J");
            let js = sparse.jacobian(x).expect("sparse J");
            assert_eq!(jd.least_squares, js.least_squares, "{what}");
            assert_eq!(jd.rank, js.rank, "{what}");
            let d = (&jd.matrix - &js.matrix).amax() / jd.matrix.amax().max(1.0);
            assert!(d <= tol, "{what}: J differ by {d:e} > {tol:e}");
            // J is a velocity map: R J = Bᵀ in the least-squares sense, i.e. every column
            // satisfies the normal equations of [R; A_fixed] y = [Bᵀ; 0].
            let k = constraint(&t, x);
            let mut top = DMatrix::zeros(k.nrows(), t.num_rollers());
            top.rows_mut(0, t.num_edges()).copy_from(t.roller_matrix());
            let normal = k.tr_mul(&(&top - &k * &js.matrix));
            assert!(
                normal.amax() <= 1e-11,
                "{what}: normal residual {:e}",
                normal.amax()
            );
        }
    }
}

/// Realisable targets L(x_true) from the nominal pose: both paths converge, to the same pose
/// (Newton stops at max |L − L*| < 1e-11, so the poses agree to about cond(K)·1e-11), with
/// the lengths and the fixed coordinates measured independently. Targets that the lattices
/// cannot realise (first-order length changes L(x) + R(x)δ of a large δ) fail on both paths.
#[test]
fn sparse_realisation_matches_the_dense_one() {
    for t in trusses() {
        let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
        let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
        let start = t.nominal_pose();
        let target_pose = &poses(&t)[1];
        let k = constraint(&t, target_pose);
        let sv = k.clone().singular_values();
        let cond = sv.max() / sv.min();
        let lengths = t.edge_lengths(target_pose).expect("lengths");
        let xd = dense.realise(&lengths, start).expect("dense realisation");
        let xs = sparse.realise(&lengths, start).expect("sparse realisation");
        for (path, x) in [("dense", &xd), ("sparse", &xs)] {
            let l = t.edge_lengths(x).expect("lengths");
            assert!(
                (l - &lengths).amax() < 1e-10,
                "{} {path}: lengths",
                t.name()
            );
            // The fixed rows are residuals like the lengths (least squares fits them
            // together), so they hold to the Newton tolerance, not bit for bit.
            for f in t.fixed() {
                let i = t.coord(f.vertex, f.axis);
                assert!(
                    (x[i] - start[i]).abs() < 1e-11,
                    "{} {path}: fixed coordinate moved by {:e}",
                    t.name(),
                    x[i] - start[i]
                );
            }
        }
        let d = (&xd - &xs).amax();
        assert!(
            d <= 10.0 * cond * 1e-11,
            "{}: poses differ by {d:e} (cond {cond:e})",
            t.name()
        );

        if t.num_edges() + t.fixed().len() > t.num_coords() {
            let r = t.rigidity_matrix(start).expect("R");
            let delta = DVector::from_fn(t.num_coords(), |i, _| 0.2 * ((i * 5 + 1) as f64).cos());
            let far = t.edge_lengths(start).expect("lengths") + r * delta;
            let a = dense.realise(&far, start);
            let b = sparse.realise(&far, start);
            assert_eq!(a.is_ok(), b.is_ok(), "{}: outcomes differ", t.name());
            if let (Ok(a), Ok(b)) = (a, b) {
                assert!((a - b).amax() <= 10.0 * cond * 1e-11, "{}", t.name());
            }
        }
    }
}

/// The rigidity spectrum of the lattices takes the sparse method (no dense fallback) and
/// agrees with the dense singular values: σ_crit to 1e-9 relative.
#[test]
fn lattice_spectra_stay_sparse() {
    for k in [7, 10, 20] {
        let t = generators::lattice(k).expect("lattice");
        let x = &poses(&t)[1];
        let s = truss_model::RigiditySpectrum::new(&t, x).expect("spectrum");
        assert_eq!(s.method(), SpectrumMethod::Sparse, "lattice-{k}");
        let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
        let sd = dense.sigma_crit(x).expect("dense σ");
        assert!(
            (s.sigma_crit() - sd).abs() <= 1e-9 * sd,
            "lattice-{k}: {} vs {sd}",
            s.sigma_crit()
        );
    }
}
