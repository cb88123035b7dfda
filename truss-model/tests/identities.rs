//! Algebraic identities of the kinematic model (docs/conventions.md §1), one generic property suite run on
//! every preset and generator at random poses near nominal (each coordinate within ±0.05 m):
//!
//! - R J = Bᵀ, A_fixed J = 0, A_loop J = 0 (J solves [R; A_fixed] J = [Bᵀ; 0]);
//! - (Bᵀ)⁺ R J ḋ = ḋ (inverse kinematics inverts forward kinematics);
//! - moving along J ḋ keeps every tube's perimeter (checked by differences of edge lengths);
//! - degraded_jacobian zeroes exactly the failed columns;
//! - manipulability = √det(J_t J_tᵀ) = Π σ_i(J_t); condition_number = σ_max/σ_min ≥ 1;
//! - RigiditySpectrum is a partial SVD of R: R v_j = σ_j u_j, Rᵀ u_j = σ_j v_j, orthonormal
//!   vectors, σ ascending and equal to the square roots of the nonzero eigenvalues of R Rᵀ.
//!
//! For the over-braced lattice(3), [R; A_fixed] has one more row than rank, and the system is
//! consistent only for roller velocities compatible with the self-stress ω (ωᵀ Bᵀ ḋ = 0): the
//! least-squares J satisfies R J = (I − ω ωᵀ) Bᵀ instead (see
//! `over_braced_lattice_jacobian_drops_the_self_stress_component`).
//!
//! Tolerances. J comes from a backward-stable solve of K J = [Bᵀ; 0] with K = [R; A_fixed], so
//! the residual is bounded by c · n ε ‖K‖ ‖J‖ (n = D·N ≤ 27; c = 100 covers pivot growth).

mod common;

use common::{all_trusses, is_over_braced, pose_strategy, proptest_config};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use proptest::test_runner::{TestCaseError, TestRunner};
use truss_model::{
    condition_number, generators, manipulability, Jacobian, RigiditySpectrum, Truss,
};

/// Residual bound of the linear solve behind J (see the module docs).
fn solve_tolerance(truss: &Truss, k: &DMatrix<f64>, j: &DMatrix<f64>) -> f64 {
    100.0 * truss.num_coords() as f64 * f64::EPSILON * k.norm() * j.norm().max(1.0)
}

/// Left null vector ω of R (unit norm): the self-stress of an over-braced truss, as the
/// eigenvector of R Rᵀ for its zero eigenvalue (independent of the SVD used by the code).
fn self_stress(r: &DMatrix<f64>) -> DVector<f64> {
    let eig = (r * r.transpose()).symmetric_eigen();
    let k = eig.eigenvalues.imin();
    assert!(
        eig.eigenvalues[k].abs() < 1e-12,
        "R has no left null vector: smallest eigenvalue of R Rᵀ = {}",
        eig.eigenvalues[k]
    );
    eig.eigenvectors.column(k).into_owned()
}

/// The identities at one pose, for a roller velocity `ddot` and failure mask `failed`.
fn check_identities(
    truss: &Truss,
    x: &DVector<f64>,
    ddot: &DVector<f64>,
    failed: &[bool],
) -> Result<(), TestCaseError> {
    let Ok(Jacobian {
        matrix: j,
        least_squares,
        ..
    }) = truss.jacobian(x)
    else {
        return Err(TestCaseError::reject("J does not exist at this pose"));
    };
    let r = truss.rigidity_matrix(x).expect("R");
    let k = truss.constraint_matrix(&r);
    let tol = solve_tolerance(truss, &k, &j);
    let bt = truss.roller_matrix();
    prop_assert_eq!(least_squares, is_over_braced(truss));

    // R J = Bᵀ: for an over-braced truss only up to the self-stress component.
    let expected_rj = if least_squares {
        let w = self_stress(&r);
        bt - &w * (w.transpose() * bt)
    } else {
        bt.clone()
    };
    let rj_err = (&r * &j - &expected_rj).amax();
    prop_assert!(rj_err <= tol, "R J − Bᵀ = {:.3e} > {:.3e}", rj_err, tol);

    // Rigid-body rows: J moves no fixed coordinate.
    let fixed_err = (truss.fixed_matrix() * &j).amax();
    prop_assert!(fixed_err <= tol, "A_fixed J = {:.3e}", fixed_err);

    // The rest of the identities hold for compatible roller velocities: all of them for a
    // minimally rigid truss, those with ωᵀBᵀḋ = 0 for an over-braced one.
    let ddot = if least_squares {
        let c = bt.transpose() * self_stress(&r);
        ddot - &c * (c.dot(ddot) / c.norm_squared())
    } else {
        ddot.clone()
    };

    // Loop closure: A_loop J = 0 (minimally rigid) and every perimeter rate A_loop J ḋ = 0.
    let a_loop = truss.loop_matrix(x).expect("A_loop");
    let xdot = &j * &ddot;
    let rates = &a_loop * &xdot;
    prop_assert!(
        rates.amax() <= 3.0 * tol * ddot.amax(),
        "A_loop J ḋ = {}",
        rates
    );
    if !least_squares {
        let loop_err = (&a_loop * &j).amax();
        prop_assert!(loop_err <= 3.0 * tol, "A_loop J = {:.3e}", loop_err);
    }
    // The same independently of A_loop: perimeters at x ± h·J ḋ agree to O(h²)·|P'''|, with
    // |P'''| ≲ 3 · 3/L² · |ẋ|³ per tube (three edges, see finite_differences.rs); with h = 1e-6
    // that is ≲ 1e-10, plus rounding ≈ 3 ε P/h ≈ 2e-9.
    let h = 1e-6 / xdot.amax().max(1e-3);
    let plus = truss.edge_lengths(&(x + &xdot * h)).expect("L(x + h ẋ)");
    let minus = truss.edge_lengths(&(x - &xdot * h)).expect("L(x − h ẋ)");
    for t in 0..truss.num_triangles() {
        let dp: f64 = (0..3).map(|e| plus[3 * t + e] - minus[3 * t + e]).sum();
        let rate = dp / (2.0 * h);
        prop_assert!(
            rate.abs() <= 1e-7 * xdot.amax().max(1.0),
            "perimeter of T{} changes at {:e} m/s",
            t + 1,
            rate
        );
    }

    // Inverse kinematics inverts forward kinematics: (Bᵀ)⁺ R J ḋ = ḋ (Bᵀ has full column rank).
    let ik = truss.inverse_kinematics(x, &xdot).expect("IK");
    let ik_err = (&ik - &ddot).amax();
    let pinv_norm = truss.roller_matrix_pinv().norm();
    prop_assert!(
        ik_err <= tol * pinv_norm * ddot.amax().max(1.0) * 10.0,
        "IK(J ḋ) − ḋ = {:.3e}",
        ik_err
    );
    let ik_matrix = truss.inverse_kinematics_matrix(x).expect("IK matrix");
    prop_assert!((&ik_matrix * &xdot - &ik).amax() <= 1e-12 * ik.amax().max(1.0));

    // Degraded Jacobian: exactly the failed columns are zero, the others untouched.
    let failed_list: Vec<usize> = (0..truss.num_rollers()).filter(|&i| failed[i]).collect();
    let degraded = truss
        .degraded_jacobian(&j, &failed_list)
        .expect("degraded J");
    for (i, &is_failed) in failed.iter().enumerate() {
        if is_failed {
            prop_assert!(
                degraded.column(i).iter().all(|&v| v == 0.0),
                "column {} kept",
                i
            );
        } else {
            prop_assert_eq!(degraded.column(i), j.column(i), "column {} changed", i);
            prop_assert!(j.column(i).amax() > 0.0, "roller {} moves nothing", i);
        }
    }

    check_spectrum(truss, x, &r)?;

    // Task-space measures of the full and degraded Jacobians.
    let jt = truss.task_jacobian(&j);
    let d = truss.dim();
    prop_assert_eq!(jt.shape(), (d, truss.num_rollers()));
    prop_assert_eq!(&jt, &j.rows(d * truss.target(), d).into_owned());
    for jt in [jt.clone(), truss.task_jacobian(&degraded)] {
        check_task_measures(&jt)?;
    }
    // Cauchy–Binet: det(J_t J_tᵀ) is a sum of squared D×D minors, so failing rollers can only
    // lower the manipulability.
    let full = manipulability(&jt);
    let reduced = manipulability(&truss.task_jacobian(&degraded));
    prop_assert!(reduced <= full * (1.0 + 1e-12), "{} > {}", reduced, full);
    Ok(())
}

/// Tolerance on the singular-pair residuals ‖R v_j − σ_j u_j‖, ‖Rᵀu_j − σ_j v_j‖. A backward
/// stable SVD gives ≈ ε‖R‖ ≈ 1e-15; nalgebra's SVD loses accuracy on matrices with a (near)
/// zero singular value (dimforge/nalgebra#1172): up to 2e-10 on the over-braced lattice(3),
/// whose R has the self-stress as a zero singular value, and 3e-12 on octahedron_chain(2)
/// (measured over 5000 random poses each). The values themselves stay accurate to 1e-14.
const PAIR_TOL: f64 = 1e-9;

/// RigiditySpectrum against the definition of the SVD and against eig(R Rᵀ) (a different
/// algorithm): the structural zeros are skipped, leaving D·N − D(D+1)/2 values. Eigenvalues
/// of R Rᵀ are accurate to ε‖R‖², so √λ to ε‖R‖²/(2σ) ≲ 1e-14 for σ ≥ 0.1; tolerance 1e-12
/// on the values and on orthonormality, [`PAIR_TOL`] on the pairs.
fn check_spectrum(truss: &Truss, x: &DVector<f64>, r: &DMatrix<f64>) -> Result<(), TestCaseError> {
    let spectrum = RigiditySpectrum::new(truss, x).expect("spectrum");
    let count = truss.num_coords() - truss.num_rigid_modes();
    prop_assert_eq!(spectrum.sigma.len(), count);
    prop_assert!(
        spectrum.sigma_crit() > 0.1,
        "σ_crit = {}",
        spectrum.sigma_crit()
    );
    let mut eig: Vec<f64> = (r * r.transpose())
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .map(|l| l.max(0.0).sqrt())
        .collect();
    eig.sort_by(f64::total_cmp);
    let nonzero = &eig[eig.len() - count..];
    for (j, &root) in nonzero.iter().enumerate() {
        let (s, u, v) = (spectrum.sigma[j], &spectrum.u[j], &spectrum.v[j]);
        if j > 0 {
            prop_assert!(spectrum.sigma[j - 1] <= s, "σ not ascending at {}", j);
        }
        prop_assert!(
            (s - root).abs() <= 1e-12,
            "σ_{} = {} vs √λ = {}",
            j,
            s,
            root
        );
        prop_assert!(
            (r * v - u * s).amax() <= PAIR_TOL,
            "R v_{} ≠ σ u: {:.3e}",
            j,
            (r * v - u * s).amax()
        );
        prop_assert!(
            (r.transpose() * u - v * s).amax() <= PAIR_TOL,
            "Rᵀ u_{} ≠ σ v: {:.3e}",
            j,
            (r.transpose() * u - v * s).amax()
        );
        prop_assert!((u.norm() - 1.0).abs() <= 1e-12 && (v.norm() - 1.0).abs() <= 1e-12);
        for i in 0..j {
            prop_assert!(u.dot(&spectrum.u[i]).abs() <= 1e-12, "u_{} · u_{}", i, j);
            prop_assert!(v.dot(&spectrum.v[i]).abs() <= 1e-12, "v_{} · v_{}", i, j);
        }
    }
    Ok(())
}

/// manipulability = √det(J_t J_tᵀ) = Π σ_i(J_t) and condition_number = σ_max/σ_min ≥ 1.
/// The determinant of the D×D Gram matrix G = J_t J_tᵀ carries a relative error of about
/// D ε cond(G) = D ε cond(J_t)²; √ halves it; the SVD gives each σ_i to ε σ_max, i.e.
/// relative ε cond(J_t). Tolerance 100 ε cond(J_t)² (relative).
fn check_task_measures(jt: &DMatrix<f64>) -> Result<(), TestCaseError> {
    let sv = jt.clone().singular_values();
    let (smax, smin) = (sv.max(), sv.min());
    let m = manipulability(jt);
    let c = condition_number(jt);
    if smin <= 1e-9 * smax {
        // Rank lost (e.g. too many failures): M = 0 to rounding, cond = ∞.
        prop_assert!(
            m <= 1e-6 * smax.powi(sv.len() as i32),
            "M = {} at lost rank",
            m
        );
        prop_assert!(c == f64::INFINITY, "cond = {} at lost rank", c);
        return Ok(());
    }
    let cond = smax / smin;
    let rel_tol = 100.0 * f64::EPSILON * cond * cond;
    let product: f64 = sv.iter().product();
    prop_assert!(
        (m - product).abs() <= rel_tol * product,
        "manipulability {} vs Π σ = {}",
        m,
        product
    );
    let gram = jt * jt.transpose();
    let explicit = gram.determinant().sqrt();
    prop_assert!((m - explicit).abs() <= rel_tol * explicit);
    prop_assert!(c >= 1.0, "condition number {} < 1", c);
    // Independent of the SVD: cond(J_t) = √(λ_max/λ_min) of the Gram matrix.
    let eig = gram.symmetric_eigen().eigenvalues;
    let from_gram = (eig.max() / eig.min()).sqrt();
    prop_assert!(
        (c - from_gram).abs() <= rel_tol * from_gram,
        "cond {} vs √(λmax/λmin) {}",
        c,
        from_gram
    );
    Ok(())
}

/// Run the identity suite on one truss with `PROPTEST_CASES` random cases.
fn identity_suite(truss: Truss) {
    let m = truss.num_rollers();
    let strategy = (
        pose_strategy(&truss),
        proptest::collection::vec(-0.1..=0.1f64, m).prop_map(DVector::from_vec),
        proptest::collection::vec(any::<bool>(), m),
    );
    let mut runner = TestRunner::new(proptest_config(file!()));
    if let Err(e) = runner.run(&strategy, |(x, ddot, failed)| {
        check_identities(&truss, &x, &ddot, &failed)
    }) {
        panic!("{}: {e}", truss.name());
    }
}

#[test]
fn identities_hold_on_testbed_2d() {
    identity_suite(truss_model::testbed_2d());
}

#[test]
fn identities_hold_on_octahedron_3d() {
    identity_suite(truss_model::octahedron_3d());
}

#[test]
fn identities_hold_on_strip_3() {
    identity_suite(generators::strip(3).expect("strip(3)"));
}

#[test]
fn identities_hold_on_strip_7() {
    identity_suite(generators::strip(7).expect("strip(7)"));
}

#[test]
fn identities_hold_on_lattice_3() {
    identity_suite(generators::lattice(3).expect("lattice(3)"));
}

#[test]
fn identities_hold_on_octahedron_chain_2() {
    identity_suite(generators::octahedron_chain(2).expect("octahedron_chain(2)"));
}

/// Bᵀ is constant: each column is +1 at the edge leaving the roller's vertex and −1 at the
/// edge arriving there (sign convention of docs/conventions.md §1), so each triangle's three rows sum to zero.
#[test]
fn roller_matrix_rows_sum_to_zero_per_triangle() {
    for truss in all_trusses() {
        let bt = truss.roller_matrix();
        assert_eq!(bt.shape(), (truss.num_edges(), truss.num_rollers()));
        for t in 0..truss.num_triangles() {
            let sum = bt.row(3 * t) + bt.row(3 * t + 1) + bt.row(3 * t + 2);
            assert!(
                sum.iter().all(|&v| v == 0.0),
                "{} T{}: {sum}",
                truss.name(),
                t + 1
            );
        }
        for (i, roller) in truss.rollers().iter().enumerate() {
            let tri = truss.triangles()[roller.triangle];
            let v = tri.vertices[roller.corner];
            for (e, edge) in truss.edges().iter().enumerate() {
                let expected = if edge.triangle != roller.triangle {
                    0.0
                } else if edge.a == v {
                    1.0 // v → next: lengthens with positive ḋ
                } else if edge.b == v {
                    -1.0 // prev → v: shortens
                } else {
                    0.0
                };
                assert_eq!(bt[(e, i)], expected, "{} R{} edge {e}", truss.name(), i + 1);
            }
        }
    }
}

/// Finding (over-braced lattice): [R; A_fixed] J = [Bᵀ; 0] is inconsistent for generic ḋ,
/// because every L̇ = R ẋ is orthogonal to the self-stress ω while Bᵀ's columns are not. The
/// least-squares J drops the ω component: R J = (I − ωωᵀ) Bᵀ, so for an incompatible ḋ the
/// predicted length rates differ from Bᵀ ḋ and the tubes' perimeters are not kept. This test
/// pins that down at the nominal pose and shows the gap is not a rounding artefact.
#[test]
fn over_braced_lattice_jacobian_drops_the_self_stress_component() {
    let truss = generators::lattice(3).expect("lattice(3)");
    let x = truss.nominal_pose();
    let jac = truss.jacobian(x).expect("J");
    assert!(jac.least_squares);
    assert_eq!(jac.rank, truss.num_coords());
    let r = truss.rigidity_matrix(x).expect("R");
    let w = self_stress(&r);
    let bt = truss.roller_matrix();
    let incompatibility = bt.transpose() * &w;
    assert!(
        incompatibility.norm() > 0.5,
        "Bᵀ is compatible with the self-stress: {incompatibility}"
    );
    let residual = &r * &jac.matrix - bt;
    assert!(
        residual.amax() > 0.1,
        "R J = Bᵀ holds: {:.3e}",
        residual.amax()
    );
    let predicted = -&w * incompatibility.transpose();
    assert!((&residual - predicted).amax() < 1e-12);
    // Perimeter rates are not zero for an incompatible roller velocity.
    let a_loop = truss.loop_matrix(x).expect("A_loop");
    assert!((a_loop * &jac.matrix).amax() > 0.1);
}

/// Out-of-range failed rollers are an error, not a panic.
#[test]
fn degraded_jacobian_rejects_unknown_rollers() {
    let truss = truss_model::testbed_2d();
    let j = truss.jacobian(truss.nominal_pose()).expect("J").matrix;
    let err = truss
        .degraded_jacobian(&j, &[6])
        .expect_err("R7 does not exist");
    assert_eq!(
        err,
        truss_model::ModelError::UnknownRoller { label: 7, count: 6 }
    );
}

/// `rigidity_difference_norm(x, y)` is ‖R(y) − R(x)‖_F of the dense matrices (to the rounding
/// of a sum of N_L·D squares), `rigidity_difference_bound` lies between the spectral and the
/// Frobenius norm, and it bounds the move of every singular value between the two poses (Weyl's inequality; the SVDs' own errors, c·n·ε·‖R‖, are added to the bound), at
/// random pose pairs of every truss, from nearby (1 mm) to far apart (5 cm).
#[test]
fn rigidity_difference_norm_is_the_frobenius_norm_and_bounds_every_singular_value() {
    use rand::Rng;
    let mut rng = common::seeded(0x5eed_0014);
    let mut tighter = 0;
    for truss in all_trusses() {
        for (case, amplitude) in [0.001, 0.01, 0.05].into_iter().cycle().take(12).enumerate() {
            let x = common::random_pose(&truss, &mut rng, 0.05);
            let n = truss.num_coords();
            let y = &x + DVector::from_fn(n, |_, _| rng.gen_range(-amplitude..=amplitude));
            let (rx, ry) = (
                truss.rigidity_matrix(&x).expect("R(x)"),
                truss.rigidity_matrix(&y).expect("R(y)"),
            );
            let dense = (&ry - &rx).norm();
            let edgewise = truss
                .rigidity_difference_norm(&x, &y)
                .expect("edgewise norm");
            let rounding = 4.0 * (rx.len() as f64) * f64::EPSILON * dense.max(f64::MIN_POSITIVE);
            assert!(
                (edgewise - dense).abs() <= rounding,
                "{} case {case}: edgewise {edgewise:e} against dense {dense:e}",
                truss.name()
            );
            // The tighter bound: at least the spectral norm (up to rounding), at most the
            // Frobenius norm.
            let spectral = (&ry - &rx).singular_values().max();
            let bound = truss.rigidity_difference_bound(&x, &y).expect("bound");
            assert!(
                bound >= spectral * (1.0 - 1e-12) && bound <= edgewise,
                "{} case {case}: bound {bound:e}, spectral {spectral:e}, Frobenius {edgewise:e}",
                truss.name()
            );
            tighter += usize::from(bound < edgewise);
            let mut sx: Vec<f64> = rx.singular_values().iter().copied().collect();
            let mut sy: Vec<f64> = ry.singular_values().iter().copied().collect();
            sx.sort_by(f64::total_cmp);
            sy.sort_by(f64::total_cmp);
            let svd_error = 100.0 * n as f64 * f64::EPSILON * (rx.norm() + ry.norm());
            for (i, (a, b)) in sx.iter().zip(&sy).enumerate() {
                assert!(
                    (a - b).abs() <= bound + svd_error,
                    "{} case {case}: σ_{i} moved {:e} > bound {edgewise:e}",
                    truss.name(),
                    (a - b).abs()
                );
            }
        }
    }
    // Not vacuous: the second bound is the tighter one on some pairs.
    assert!(tighter > 0, "√(‖E‖₁‖E‖∞) never below the Frobenius norm");
    let t = truss_model::testbed_2d();
    let x = t.nominal_pose().clone();
    assert_eq!(t.rigidity_difference_norm(&x, &x).expect("same pose"), 0.0);
    assert_eq!(t.rigidity_difference_bound(&x, &x).expect("same pose"), 0.0);
    assert!(t.rigidity_difference_norm(&x, &DVector::zeros(3)).is_err());
}

/// `RigiditySpectrum::dense_values` (the SVD without vectors) agrees with the dense
/// spectrum's `sigma` to a few ulps, not bit for bit: nalgebra's QR sweeps differ in rounding
/// when the vectors are not accumulated (measured here: the larger values move by a few ulps,
/// σ_crit rarely). The bound is 8 n ε ‖R‖₂, at nominal (repeated σ) and random poses of every
/// truss.
#[test]
fn dense_values_agree_with_the_dense_spectrum_to_rounding() {
    let mut rng = common::seeded(0x5eed_0015);
    let (mut same_crit, mut poses) = (0, 0);
    for mut truss in all_trusses() {
        truss.set_spectrum_method(truss_model::SpectrumMethod::Dense);
        for k in 0..24 {
            let x = if k == 0 {
                truss.nominal_pose().clone()
            } else {
                common::random_pose(&truss, &mut rng, 0.05)
            };
            let r = truss.rigidity_matrix(&x).expect("R");
            let norm = r.norm();
            let values = RigiditySpectrum::dense_values(&truss, r).expect("values");
            let full = RigiditySpectrum::new(&truss, &x).expect("spectrum");
            assert_eq!(values.len(), full.sigma.len());
            let bound = 8.0 * truss.num_coords() as f64 * f64::EPSILON * norm;
            let worst = (&values - &full.sigma).amax();
            assert!(
                worst <= bound,
                "{} pose {k}: {worst:e} > {bound:e}",
                truss.name()
            );
            poses += 1;
            same_crit += usize::from(values[0].to_bits() == full.sigma[0].to_bits());
        }
    }
    println!("σ_crit bit for bit at {same_crit} of {poses} poses");
}
