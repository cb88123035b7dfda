//! The DTCBF piece: values against a fresh SVD, Jacobians against finite differences at
//! generic poses and near the repeated σ_crit of the testbed's nominal pose, and both
//! predictions.

use nalgebra::{DMatrix, DVector};
use truss_model::{testbed_2d, Truss};
use truss_opt::{Barrier, NlpProblem, Prediction, Problem, StepInput};

fn problem_at<'a>(t: &'a Truss, x: DVector<f64>, barrier: Barrier) -> Problem<'a> {
    let mut p = Problem::new(t).with(barrier);
    p.set_state(&StepInput::new(x, DVector::from_vec(vec![0.0, 0.0])))
        .unwrap();
    p
}

fn eval(p: &Problem, z: &DVector<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let m = NlpProblem::num_nonlinear(p);
    let mut g = DVector::zeros(m);
    let mut j = DMatrix::zeros(m, p.num_vars());
    p.nonlinear(z, &mut g, &mut j).unwrap();
    (g, j)
}

/// Central differences of row 0 (σ_crit − c). With h = 1e-6 the truncation error is
/// O(h²·|σ'''|) ≈ 1e-12 and the rounding error O(ε/h) ≈ 1e-10, so 1e-7 absolute is safe
/// wherever σ_crit is simple with a gap ≫ h·‖direction‖.
fn fd_row0(p: &Problem, z: &DVector<f64>) -> DVector<f64> {
    let h = 1e-6;
    DVector::from_fn(z.len(), |i, _| {
        let mut zp = z.clone();
        let mut zm = z.clone();
        zp[i] += h;
        zm[i] -= h;
        (eval(p, &zp).0[0] - eval(p, &zm).0[0]) / (2.0 * h)
    })
}

fn generic_pose(t: &Truss) -> DVector<f64> {
    let mut x = t.nominal_pose().clone();
    for (i, b) in [
        0.0, 0.0, 0.03, -0.02, 0.0, 0.0, -0.04, 0.05, 0.02, 0.01, 0.06, -0.03,
    ]
    .iter()
    .enumerate()
    {
        x[i] += b;
    }
    x
}

#[test]
fn barrier_value_matches_a_fresh_svd() {
    let t = testbed_2d();
    let x = generic_pose(&t);
    let b = Barrier::new(0.05, 0.2)
        .unwrap()
        .with_prediction(Prediction::Euler);
    let p = problem_at(&t, x.clone(), b);
    let z = DVector::from_fn(12, |i, _| 0.01 * ((i as f64) * 0.7).sin());
    let (g, _) = eval(&p, &z);
    let h_now = t.sigma_crit(&x).unwrap() - 0.05;
    let expected = t.sigma_crit(&(&x + &z * 0.5)).unwrap() - (0.05 + 0.8 * h_now);
    assert!((g[0] - expected).abs() < 1e-12);
}

#[test]
fn euler_barrier_jacobian_matches_finite_differences_at_a_generic_pose() {
    let t = testbed_2d();
    let p = problem_at(&t, generic_pose(&t), euler());
    let z = DVector::from_fn(12, |i, _| 0.01 * ((i as f64) * 1.3).cos());
    let (_, j) = eval(&p, &z);
    let fd = fd_row0(&p, &z);
    assert!((j.row(0).transpose() - fd).amax() < 1e-7);
}

#[test]
fn kinematic_barrier_jacobian_matches_finite_differences() {
    let t = testbed_2d();
    let b = Barrier::default().with_prediction(Prediction::Kinematic);
    let p = problem_at(&t, generic_pose(&t), b);
    // A velocity satisfying loop closure is not needed: the prediction realises any lengths.
    let z = DVector::from_fn(12, |i, _| 0.01 * ((i as f64) * 0.9).sin());
    let (_, j) = eval(&p, &z);
    let fd = fd_row0(&p, &z);
    // Realisation converges to 1e-11 m, so FD noise is ~1e-11/1e-6 = 1e-5 relative to Δt·σ':
    // allow 1e-5.
    assert!(
        (j.row(0).transpose() - &fd).amax() < 1e-5,
        "{}",
        (j.row(0).transpose() - fd).amax()
    );
}

#[test]
fn kinematic_prediction_preserves_lengths_exactly() {
    let t = testbed_2d();
    let x = generic_pose(&t);
    let b = Barrier::default().with_prediction(Prediction::Kinematic);
    let p = problem_at(&t, x.clone(), b);
    let xdot = DVector::from_fn(12, |i, _| 0.02 * ((i as f64) * 0.4).cos());
    let xp = b.predict(p.context().unwrap(), &xdot).unwrap();
    let r = t.rigidity_matrix(&x).unwrap();
    let want = t.edge_lengths(&x).unwrap() + r * &xdot * 0.5;
    assert!((t.edge_lengths(&xp).unwrap() - want).amax() < 1e-10);
}

#[test]
fn near_the_repeated_nominal_sigma_every_cluster_row_is_present_and_correct() {
    let t = testbed_2d();
    let x0 = t.nominal_pose().clone();
    let spectrum = truss_model::RigiditySpectrum::new(&t, &x0).unwrap();
    assert!(
        spectrum.cluster(1e-9) >= 2,
        "testbed nominal σ_crit is repeated (docs/conventions.md §1)"
    );
    // At the repeated pose the barrier constrains the whole cluster.
    let p = problem_at(&t, x0.clone(), euler());
    assert_eq!(NlpProblem::num_nonlinear(&p), spectrum.cluster(1e-3));
    // Candidate ẋ that separates the pair at x⁺ by ~1e-3: each row is then smooth and its
    // Jacobian must match FD of the sorted singular value it represents.
    let z = DVector::from_fn(12, |i, _| 0.004 * ((i as f64) * 2.1).sin());
    let (g, j) = eval(&p, &z);
    let xp = &x0 + &z * 0.5;
    let sp = truss_model::RigiditySpectrum::new(&t, &xp).unwrap();
    assert!(
        sp.sigma[1] - sp.sigma[0] > 1e-4,
        "candidate must split the pair"
    );
    let c = 0.05 + 0.8 * (spectrum.sigma_crit() - 0.05);
    let h = 1e-7;
    for row in 0..g.len() {
        assert!((g[row] - (sp.sigma[row] - c)).abs() < 1e-12);
        let fd = DVector::from_fn(12, |i, _| {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[i] += h;
            zm[i] -= h;
            (eval(&p, &zp).0[row] - eval(&p, &zm).0[row]) / (2.0 * h)
        });
        assert!((j.row(row).transpose() - fd).amax() < 1e-6, "row {row}");
    }
}

#[test]
fn at_the_repeated_pose_linearisation_never_overestimates_the_cluster_drop() {
    // At ẋ = 0 the predicted pose is the symmetric nominal pose. For any direction δ the true
    // one-sided derivative of σ_crit is λ_min of the compressed cluster matrix; every row's
    // gradient is one diagonal entry of it, so the smallest row derivative bounds it from above
    // and rows together are at least as strict as σ_crit's own linearisation along ±δ.
    let t = testbed_2d();
    let x0 = t.nominal_pose().clone();
    let p = problem_at(&t, x0.clone(), euler());
    let z = DVector::zeros(12);
    let (_, j) = eval(&p, &z);
    let spectrum = truss_model::RigiditySpectrum::new(&t, &x0).unwrap();
    for k in 0..8 {
        let delta = DVector::from_fn(12, |i, _| ((i * 31 + k * 17) as f64).sin());
        let exact = spectrum.directional_derivative(&t, &delta, 1e-6).unwrap() * 0.5;
        let rows: Vec<f64> = (0..j.nrows())
            .map(|r| j.row(r).dot(&delta.transpose()))
            .collect();
        let smallest = rows.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(
            smallest >= exact - 1e-9,
            "row slope {smallest} below exact {exact}"
        );
    }
}

#[test]
fn invalid_parameters_are_typed_errors() {
    assert!(Barrier::new(0.0, 0.2).is_err());
    assert!(Barrier::new(0.05, 0.0).is_err());
    assert!(Barrier::new(0.05, 1.5).is_err());
    assert!(Barrier::new(f64::NAN, 0.2).is_err());
}

/// The barrier with default σ_min and α and the paper's Euler prediction x⁺ = x_k + Δt ẋ, which
/// the closed-form expectations of these tests assume.
fn euler() -> Barrier {
    Barrier::default().with_prediction(Prediction::Euler)
}

#[test]
fn prediction_names_round_trip_and_the_default_is_kinematic() {
    assert_eq!(Prediction::default(), Prediction::Kinematic);
    assert_eq!(Barrier::default().prediction(), Prediction::Kinematic);
    for p in Prediction::ALL {
        assert_eq!(p.name().parse::<Prediction>(), Ok(p));
        assert_eq!(p.to_string(), p.name());
    }
    let e = "rk4".parse::<Prediction>().err().map(|e| e.to_string());
    assert_eq!(
        e.as_deref(),
        Some("unknown prediction \"rk4\"; valid predictions: kinematic, euler")
    );
}

/// The problem answers a repeated evaluation at the same z from its last evaluation: the
/// answer must equal a fresh evaluation, never outlive the state it was computed at, and
/// never be served for a different z.
#[test]
fn repeated_evaluations_equal_fresh_ones_and_follow_the_state() {
    let t = testbed_2d();
    let b = || {
        Barrier::new(0.05, 0.2)
            .unwrap()
            .with_prediction(Prediction::Kinematic)
    };
    let x1 = generic_pose(&t);
    let mut x2 = x1.clone();
    x2[4] += 0.02;
    let z1 = DVector::from_fn(12, |i, _| 0.01 * ((i as f64) * 0.7).sin());
    let z2 = DVector::from_fn(12, |i, _| 0.01 * ((i as f64) * 1.3).cos());
    let fresh = |x: &DVector<f64>, z: &DVector<f64>| eval(&problem_at(&t, x.clone(), b()), z);
    let mut p = problem_at(&t, x1.clone(), b());
    assert_eq!(eval(&p, &z1), fresh(&x1, &z1));
    assert_eq!(eval(&p, &z1), fresh(&x1, &z1));
    assert_eq!(eval(&p, &z2), fresh(&x1, &z2));
    assert_eq!(eval(&p, &z1), fresh(&x1, &z1));
    // A new state at the same z: the values are the new state's (they differ).
    p.set_state(&StepInput::new(
        x2.clone(),
        DVector::from_vec(vec![0.0, 0.0]),
    ))
    .unwrap();
    let at_x2 = eval(&p, &z1);
    assert_eq!(at_x2, fresh(&x2, &z1));
    assert_ne!(at_x2.0, fresh(&x1, &z1).0);
}

/// Kinds of candidate ẋ whose predicted lengths L + Δt R ẋ have no realisation.
#[derive(Debug, PartialEq)]
enum NoPose {
    /// Some tube breaks the triangle inequality; the fold deficit (m).
    Fold(f64),
    /// Every tube satisfies it, but Newton finds no pose.
    Newton,
}

fn no_pose_kind(t: &Truss, x: &DVector<f64>, xdot: &DVector<f64>) -> Option<NoPose> {
    let r = t.rigidity_matrix(x).unwrap();
    let l = t.edge_lengths(x).unwrap() + r * xdot * 0.5;
    if t.realise(&l, x).is_ok() {
        return None;
    }
    let deficit: f64 = (0..l.len() / 3)
        .map(|k| {
            let e = [l[3 * k], l[3 * k + 1], l[3 * k + 2]];
            (0..3)
                .map(|i| e[i] - e[(i + 1) % 3] - e[(i + 2) % 3])
                .fold(0.0_f64, f64::max)
        })
        .sum();
    Some(if deficit > 0.0 {
        NoPose::Fold(deficit)
    } else {
        NoPose::Newton
    })
}

#[test]
fn without_a_realisable_prediction_the_row_is_violated_with_an_exact_gradient() {
    // Along several directions, grow ẋ until the predicted lengths have no pose; there the
    // row must lie below −c (as if σ = 0) and its Jacobian must match central differences,
    // so that a line search sees the violation change (a constant value would stall it).
    // Dense path, and the sparse path's edge-by-edge gradient (the same truss forced sparse).
    for t in [
        testbed_2d(),
        testbed_2d().with_spectrum_method(truss_model::SpectrumMethod::Sparse),
    ] {
        no_pose_rows_on(&t);
    }
}

fn no_pose_rows_on(t: &Truss) {
    let t = t.clone();
    let n = t.num_coords();
    let x = generic_pose(&t);
    let b = Barrier::default();
    let p = problem_at(&t, x.clone(), b);
    let c = b.bound(p.context().unwrap()).unwrap();
    let (mut folds, mut newtons) = (0, 0);
    for k in 0..8 {
        let dir = DVector::from_fn(n, |i, _| ((i * 7 + k * 13) as f64 * 0.77).sin());
        let Some((z, kind)) = (1..400).find_map(|s| {
            let z = &dir * (0.01 * s as f64);
            no_pose_kind(&t, &x, &z).map(|kind| (z, kind))
        }) else {
            continue;
        };
        let (g, j) = eval(&p, &z);
        match kind {
            NoPose::Fold(d) => {
                folds += 1;
                // The fold deficit is measured here, independently of the piece.
                let want = -c - c * d / 0.01;
                assert!(
                    (g[0] - want).abs() < 1e-12 * want.abs().max(1.0),
                    "{} vs {want}",
                    g[0]
                );
            }
            NoPose::Newton => {
                newtons += 1;
                assert!(g[0] < -c, "{} ≥ −c = {}", g[0], -c);
            }
        }
        // Piecewise smooth: the difference step must stay on one piece (both ends without a
        // pose, same kind), which holds a step of 1e-6 away from the first failing scale.
        let fd = fd_row0(&p, &z);
        let err = (j.row(0).transpose() - &fd).amax();
        assert!(
            err < 1e-6 * fd.amax().max(1.0),
            "direction {k}: |J − FD| = {err}"
        );
    }
    eprintln!("no pose: {folds} folds, {newtons} Newton failures");
    assert!(
        folds > 0 && newtons > 0,
        "both kinds must be met (folds {folds}, Newton {newtons}, sparse {})",
        t.uses_sparse()
    );
}

/// The inactivity certificate (module docs of `pieces::barrier`): wherever it is given it is at
/// or below every barrier row (computed with their own spectrum, in a fresh problem), it proves
/// small steps inactive at the nominal pose, and the verification of a certified ẋ reports the
/// violation a fresh measurement does. Both predictions, the testbed and the octahedron
/// (repeated σ at nominal), steps from 1 mm/s to 1 m/s.
#[test]
fn the_certificate_bounds_every_row_and_verification_is_unchanged() {
    for t in [testbed_2d(), truss_model::octahedron_3d()] {
        let n = t.num_coords();
        for prediction in [Prediction::Kinematic, Prediction::Euler] {
            let (mut given, mut proven) = (0, 0);
            for (k, speed) in [1e-3, 1e-2, 0.1, 1.0]
                .into_iter()
                .cycle()
                .take(16)
                .enumerate()
            {
                let x = if k < 4 {
                    t.nominal_pose().clone()
                } else {
                    generic_pose_of(&t, k)
                };
                let z = DVector::from_fn(n, |i, _| speed * ((i * 5 + k) as f64 * 0.9).sin());
                let barrier = || Barrier::new(0.05, 0.2).unwrap().with_prediction(prediction);
                let p = problem_at_rest(&t, x.clone(), barrier());
                let Some(bound) = p.nonlinear_lower_bound(&z).unwrap() else {
                    continue;
                };
                given += 1;
                let fresh = problem_at_rest(&t, x.clone(), barrier());
                let (g, _) = eval(&fresh, &z);
                assert!(
                    g.iter().all(|&gj| gj >= bound),
                    "{} {prediction} case {k}: bound {bound} above rows {g}",
                    t.name()
                );
                if bound > 0.0 {
                    proven += 1;
                }
                // Verification reads the certificate in `p`, measures afresh in `fresh2`.
                let fresh2 = problem_at_rest(&t, x, barrier());
                let a = p.verify(&z).unwrap();
                let b = fresh2.verify(&z).unwrap();
                assert_eq!(a, b, "{} {prediction} case {k}", t.name());
            }
            assert!(
                given >= 12,
                "{} {prediction}: certificate given {given} times",
                t.name()
            );
            assert!(
                proven >= 4,
                "{} {prediction}: proven inactive {proven} times",
                t.name()
            );
        }
    }
}

/// At a pose of any dimension with ẋ-independent zero target velocity.
fn problem_at_rest<'a>(t: &'a Truss, x: DVector<f64>, barrier: Barrier) -> Problem<'a> {
    let mut p = Problem::new(t).with(barrier);
    p.set_state(&StepInput::new(x, DVector::zeros(t.dim())))
        .unwrap();
    p
}

/// A generic (no repeated σ) pose near nominal, different for each k.
fn generic_pose_of(t: &Truss, k: usize) -> DVector<f64> {
    t.nominal_pose()
        + DVector::from_fn(t.num_coords(), |i, _| 0.03 * ((i * 3 + 7 * k) as f64).cos())
}

/// No certificate on the sparse path (its spectrum has a residual tolerance, not a
/// backward-error bound).
#[test]
fn no_certificate_on_the_sparse_path() {
    let t = truss_model::named("strip-101").unwrap();
    assert!(t.uses_sparse());
    let b = Barrier::relative(&t, 0.5, 0.2).unwrap();
    let p = problem_at_rest(&t, t.nominal_pose().clone(), b);
    let z = DVector::zeros(p.num_vars());
    assert_eq!(p.nonlinear_lower_bound(&z).unwrap(), None);
}

/// The context's spectrum accessors (σ_crit, the values, the cluster sizes) give a fresh
/// spectrum's numbers bit for bit, at nominal (repeated σ) and generic poses of the testbed,
/// the octahedron (dense) and strip-11 (sparse: the cluster only up to the width the sparse
/// spectrum is complete for), and they are typed errors without the spectrum.
#[test]
fn the_context_spectrum_accessors_equal_a_fresh_spectrum() {
    for t in [
        testbed_2d(),
        truss_model::octahedron_3d(),
        truss_model::named("strip-11").unwrap(),
    ] {
        for k in 0..4 {
            let x = if k == 0 {
                t.nominal_pose().clone()
            } else {
                generic_pose_of(&t, k)
            };
            let input = StepInput::new(x, DVector::zeros(t.dim()));
            let ctx = truss_opt::StepContext::new(&t, &input, true).unwrap();
            let fresh = truss_model::RigiditySpectrum::new(&t, &input.x).unwrap();
            let bits = |v: &DVector<f64>| v.iter().map(|s| s.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(ctx.spectrum_values().unwrap()),
                bits(&fresh.sigma),
                "{} pose {k}",
                t.name()
            );
            assert_eq!(
                ctx.sigma_crit().unwrap().to_bits(),
                fresh.sigma_crit().to_bits()
            );
            for tol in [1e-9, 1e-6, 1e-3, 0.5] {
                let expected = fresh.is_complete_for(tol).then(|| fresh.cluster(tol));
                assert_eq!(
                    ctx.spectrum_cluster(tol).unwrap(),
                    expected,
                    "{} tol {tol}",
                    t.name()
                );
            }
            assert!(ctx.spectrum_if_computed().is_some());
        }
        let input = StepInput::new(t.nominal_pose().clone(), DVector::zeros(t.dim()));
        let without = truss_opt::StepContext::new(&t, &input, false).unwrap();
        assert!(without.spectrum_values().is_err() && without.spectrum().is_err());
        assert!(without.sigma_crit().is_err() && without.spectrum_cluster(1e-6).is_err());
        assert!(without.spectrum_if_computed().is_none());
    }
}
