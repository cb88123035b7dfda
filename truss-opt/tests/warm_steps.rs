//! Reuse across and within steps on the sparse path (issue 14, fifth round): the spectrum at
//! x_k warm-started from earlier spectra or taken from the barrier's x⁺, the barrier's memo of
//! its last (ẋ → x⁺, spectrum) used by the verification, and the ẋ = 0 reuse of the spectrum
//! at x_k. Each is compared with a cold computation (a fresh `Problem` per pose) and with the
//! dense SVD; the memo gets a test that fails if its key were ignored.

use nalgebra::{DMatrix, DVector};
use truss_model::{generators, SpectrumMethod, Truss};
use truss_opt::{Barrier, NlpProblem, Prediction, Problem, RigidBody, StepInput};

fn problem<'a>(t: &'a Truss, b: Barrier) -> Problem<'a> {
    Problem::new(t).with(RigidBody).with(b)
}

fn state(p: &mut Problem, x: &DVector<f64>) {
    let v = DVector::from_fn(p.truss().dim(), |i, _| if i == 0 { 0.02 } else { 0.01 });
    p.set_state(&StepInput::new(x.clone(), v)).expect("state");
}

fn rows(p: &Problem, z: &DVector<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let m = NlpProblem::num_nonlinear(p);
    let mut g = DVector::zeros(m);
    let mut j = DMatrix::zeros(m, p.num_vars());
    p.nonlinear(z, &mut g, &mut j).expect("nonlinear");
    (g, j)
}

/// A small step ẋ along a fixed smooth pattern, zero on the fixed coordinates' axes is not
/// needed (the rigid-body rows are not solved here, only evaluated).
fn xdot(n: usize, k: usize, scale: f64) -> DVector<f64> {
    DVector::from_fn(n, |i, _| scale * ((i * 5 + 3 * k + 1) as f64 * 0.37).cos())
}

/// Along a path of poses (x_{k+1} = the barrier's kinematic prediction at a step ẋ_k, exactly,
/// and the same with a 1 µm roller error), a `Problem` reused across steps (warm starts, the
/// barrier's x⁺ spectrum taken as the next pose's) gives the σ_crit, cluster size and barrier
/// rows of a fresh `Problem` at each pose (cold start) and of the dense SVD, to 1e-9 relative
/// (the path starts at a generic pose, where σ_crit is simple and the rows basis independent)
/// (the spectrum's residual tolerance, ≈ 3e-12, bounds the value error far below that).
#[test]
fn warm_started_steps_match_cold_and_dense() {
    for t in [generators::strip(21), generators::octahedron_chain(4)] {
        let t = t
            .expect("generator")
            .with_spectrum_method(SpectrumMethod::Sparse);
        assert!(t.uses_sparse(), "{} must take the sparse path", t.name());
        let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
        let n = t.num_coords();
        let sigma0 = t.sigma_crit(t.nominal_pose()).expect("σ");
        let b = Barrier::new(0.5 * sigma0, 0.2)
            .expect("barrier")
            .with_prediction(Prediction::Kinematic);
        for drift in [false, true] {
            let mut reused = problem(&t, b);
            // A generic pose (σ_crit simple, so the Jacobian rows are basis independent).
            let mut x =
                t.nominal_pose() + DVector::from_fn(n, |i, _| 0.02 * ((i * 7 + 3) as f64).sin());
            for k in 0..6 {
                state(&mut reused, &x);
                let mut cold = problem(&t, b);
                state(&mut cold, &x);
                let mut exact = problem(&dense, b);
                state(&mut exact, &x);
                let s_r = reused.context().expect("ctx").spectrum().expect("spectrum");
                let s_c = cold.context().expect("ctx").spectrum().expect("spectrum");
                let s_d = exact.context().expect("ctx").spectrum().expect("spectrum");
                let tol = 1e-9 * s_d.sigma_crit();
                for other in [s_c, s_d] {
                    assert!(
                        (s_r.sigma_crit() - other.sigma_crit()).abs() <= tol,
                        "{} drift {drift} step {k}: σ_crit {} vs {}",
                        t.name(),
                        s_r.sigma_crit(),
                        other.sigma_crit()
                    );
                }
                assert_eq!(
                    s_r.cluster(1e-3),
                    s_d.cluster(1e-3),
                    "{} step {k}",
                    t.name()
                );
                assert_eq!(
                    s_d.cluster(1e-3),
                    1,
                    "{} step {k}: a simple σ_crit",
                    t.name()
                );
                assert_eq!(reused.num_nonlinear(), exact.num_nonlinear());
                // The barrier rows at ẋ = 0 (reuse of the spectrum at x_k) and at the step.
                let z = xdot(n, k, 0.004);
                for zz in [DVector::zeros(n), z.clone()] {
                    let (g_r, j_r) = rows(&reused, &zz);
                    let (g_d, j_d) = rows(&exact, &zz);
                    assert!(
                        (&g_r - &g_d).amax() <= tol,
                        "{} step {k}: rows differ by {:e}",
                        t.name(),
                        (&g_r - &g_d).amax()
                    );
                    let scale = j_d.amax().max(1.0);
                    assert!(
                        (&j_r - &j_d).amax() <= 1e-9 * scale,
                        "{} step {k}: Jacobians differ by {:e}",
                        t.name(),
                        (&j_r - &j_d).amax()
                    );
                }
                // The verification measured at the evaluated step (memo) equals the cold one.
                let v_r = reused.verify(&z).expect("verify");
                let v_c = cold.verify(&z).expect("verify");
                for (a, c) in v_r.iter().zip(&v_c) {
                    assert!(
                        (a.worst - c.worst).abs() <= tol,
                        "{}: {a:?} vs {c:?}",
                        t.name()
                    );
                }
                // The next pose: the barrier's own prediction at z, exactly (the memo's x⁺ is
                // then the new pose) or with a roller error.
                let ctx = reused.context().expect("ctx");
                let mut lengths = &ctx.lengths + (ctx.rigidity() * &z) * ctx.dt;
                if drift {
                    let e = DVector::from_fn(t.num_rollers(), |i, _| {
                        1e-6 * ((i * 7 + k * 13) as f64).sin()
                    });
                    lengths += t.roller_matrix() * e;
                }
                x = t.realise(&lengths, &x).expect("realise");
            }
        }
    }
}

/// The verification's memo is keyed on ẋ: after the barrier rows were evaluated at a harmless
/// ẋ = 0, verifying a ẋ that breaks the barrier must report the violation (measured here by a
/// fresh problem that never evaluated anything); with the key ignored it would return the
/// memo's σ_crit at x_k and report no violation. At the evaluated ẋ itself the memo's answer is
/// the recomputed one bit for bit.
#[test]
fn verification_memo_is_keyed_on_the_step() {
    let t = generators::strip(21).expect("strip");
    let n = t.num_coords();
    let x = t.nominal_pose() + DVector::from_fn(n, |i, _| 0.01 * ((i * 3 + 1) as f64).sin());
    let spectrum = truss_model::RigiditySpectrum::new(&t, &x).expect("spectrum");
    let sigma = spectrum.sigma_crit();
    let b = Barrier::new(0.5 * sigma, 0.2)
        .expect("barrier")
        .with_prediction(Prediction::Euler);
    // Euler: σ(x + Δt ẋ) ≈ σ − Δt κ |∇σ|² for ẋ = −κ ∇σ; a first-order drop of 0.4 σ is
    // well past the allowed 0.1 σ (c = σ_min + 0.8 (σ − σ_min) = 0.9 σ).
    let grad = spectrum.gradient(&t);
    let kappa = 0.4 * sigma / (0.5 * grad.norm_squared());
    let bad = &grad * -kappa;
    let mut p = problem(&t, b);
    state(&mut p, &x);
    let zero = DVector::zeros(n);
    let _ = rows(&p, &zero);
    let mut fresh = problem(&t, b);
    state(&mut fresh, &x);
    let barrier = |v: &[truss_opt::PieceViolation]| {
        v.iter()
            .find(|v| v.piece == "barrier")
            .map(|v| v.worst)
            .expect("barrier row")
    };
    let after_memo = barrier(&p.verify(&bad).expect("verify"));
    let measured = barrier(&fresh.verify(&bad).expect("verify"));
    assert!(
        measured > 0.01 * sigma,
        "the test step must break the barrier: {measured:e}"
    );
    assert_eq!(after_memo.to_bits(), measured.to_bits());
    // At the evaluated ẋ: memo hit, the same number as a recomputation.
    let _ = rows(&p, &bad);
    let hit = barrier(&p.verify(&bad).expect("verify"));
    assert_eq!(hit.to_bits(), measured.to_bits());
    // A memo entry of another prediction does not answer for this one.
    let mut kin = problem(&t, b.with_prediction(Prediction::Kinematic));
    state(&mut kin, &x);
    let _ = rows(&kin, &zero);
    let k_after = barrier(&kin.verify(&bad).expect("verify"));
    let mut kin_fresh = problem(&t, b.with_prediction(Prediction::Kinematic));
    state(&mut kin_fresh, &x);
    assert_eq!(
        k_after.to_bits(),
        barrier(&kin_fresh.verify(&bad).expect("verify")).to_bits()
    );
}

/// The barrier Jacobian at ẋ = 0 on the sparse path (where the spectrum at x_k is reused, not
/// recomputed) against central differences of the rows, h = 1e-6, along three directions:
/// truncation h²|g'''| and rounding ε/h ≈ 1e-10 give 1e-6 relative to the row scale.
#[test]
fn barrier_jacobian_at_zero_matches_differences() {
    for t in [generators::strip(21), generators::octahedron_chain(4)] {
        let t = t
            .expect("generator")
            .with_spectrum_method(SpectrumMethod::Sparse);
        let n = t.num_coords();
        let x = t.nominal_pose() + DVector::from_fn(n, |i, _| 0.02 * ((i * 7 + 3) as f64).sin());
        let sigma = t.sigma_crit(&x).expect("σ");
        for prediction in Prediction::ALL {
            let b = Barrier::new(0.5 * sigma, 0.2)
                .expect("barrier")
                .with_prediction(prediction);
            let mut p = problem(&t, b);
            state(&mut p, &x);
            let (_, j) = rows(&p, &DVector::zeros(n));
            let h = 1e-6;
            for k in 0..3 {
                let d = xdot(n, k, 1.0).normalize();
                let (gp, _) = rows(&p, &(&d * h));
                let (gm, _) = rows(&p, &(&d * -h));
                let fd = (gp - gm) / (2.0 * h);
                let an = &j * &d;
                let scale = an.amax().max(1e-3);
                assert!(
                    (&fd - &an).amax() <= 1e-6 * scale,
                    "{} {prediction} dir {k}: {:e} (scale {scale:e})",
                    t.name(),
                    (&fd - &an).amax()
                );
            }
        }
    }
}

/// Below the sparse threshold nothing is reused: a `Problem` stepped along poses gives the
/// spectrum and rows of a fresh one bit for bit (the dense SVD ignores warm starts).
#[test]
fn small_trusses_are_unchanged_bit_for_bit() {
    for t in [truss_model::testbed_2d(), truss_model::octahedron_3d()] {
        assert!(!t.uses_sparse());
        let n = t.num_coords();
        let b = Barrier::new(0.05, 0.2).expect("barrier");
        let mut reused = problem(&t, b);
        for k in 0..4 {
            let x = t.nominal_pose() + xdot(n, k, 0.003 * k as f64);
            state(&mut reused, &x);
            let z = xdot(n, k + 1, 0.003);
            let (g1, j1) = rows(&reused, &z);
            let v1 = reused.verify(&z).expect("verify");
            let mut cold = problem(&t, b);
            state(&mut cold, &x);
            let (g2, j2) = rows(&cold, &z);
            let v2 = cold.verify(&z).expect("verify");
            let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            let vbits = |m: &DVector<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(vbits(&g1), vbits(&g2), "{} step {k}", t.name());
            assert_eq!(bits(&j1), bits(&j2), "{} step {k}", t.name());
            for (a, c) in v1.iter().zip(&v2) {
                assert_eq!(a.worst.to_bits(), c.worst.to_bits(), "{}", t.name());
            }
        }
    }
}
