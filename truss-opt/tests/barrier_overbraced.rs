//! The barrier on over-braced lattices, where [R(x⁺); A_fixed] is taller than wide and the
//! kinematic prediction is the least-squares realisation of the predicted lengths, its gradient
//! through the realisation's Hessian (`Truss::solve_realisation_hessian`, docs/conventions.md
//! §6): sparse path against the forced-dense path, and the rows against central differences.
//!
//! At ẋ = 0 the predicted lengths are realisable and the rows are evaluated there and, for the
//! differences, at ±h with h = 1e-6 m/s; away from rest (the last test) they are not, and x⁺
//! is a genuine least-squares point. At a simple σ_crit the Jacobian row is basis independent,
//! so the two paths must agree there; the poses are checked to be simple.

use nalgebra::{DMatrix, DVector};
use truss_model::{generators, RigiditySpectrum, SpectrumMethod, Truss};
use truss_opt::{Barrier, NlpProblem, Prediction, Problem, StepInput};

fn eval(t: &Truss, x: &DVector<f64>, b: Barrier, z: &DVector<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let mut p = Problem::new(t).with(b);
    p.set_state(&StepInput::new(x.clone(), DVector::zeros(t.dim())))
        .expect("state");
    let m = NlpProblem::num_nonlinear(&p);
    let mut g = DVector::zeros(m);
    let mut j = DMatrix::zeros(m, p.num_vars());
    p.nonlinear(z, &mut g, &mut j).expect("nonlinear");
    (g, j)
}

/// lattice-7 and lattice-10 at a perturbed pose with a simple σ_crit (gap ≥ 1 % checked).
fn cases() -> Vec<(Truss, DVector<f64>)> {
    [7, 10]
        .into_iter()
        .map(|k| {
            let t = generators::lattice(k).expect("lattice");
            let n = t.num_coords();
            let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
            // The first of a fixed sequence of smooth perturbations whose σ_crit is simple.
            let x = (0..20)
                .map(|seed| {
                    t.nominal_pose()
                        + DVector::from_fn(n, |i, _| {
                            0.1 * ((i * (7 + seed) + 3 * seed + 1) as f64).sin()
                        })
                })
                .find(|x| {
                    let s = RigiditySpectrum::new(&dense, x).expect("spectrum");
                    s.sigma[1] - s.sigma[0] >= 0.01 * s.sigma[0]
                })
                .unwrap_or_else(|| panic!("lattice-{k}: no simple σ_crit in 20 poses"));
            (t, x)
        })
        .collect()
}

#[test]
fn overbraced_barrier_rows_match_the_dense_ones() {
    for (t, x) in cases() {
        let sigma = t.sigma_crit(&x).expect("σ");
        assert!(t.num_edges() + t.fixed().len() > t.num_coords());
        // The sparse rows below come from the sparse solve, not from its dense fallback.
        let probe = DMatrix::from_element(t.num_coords(), 1, 1.0);
        assert!(t
            .solve_constraint_least_squares_sparse(&x, &probe, true)
            .expect("sizes")
            .is_some());
        for prediction in Prediction::ALL {
            let b = Barrier::new(0.5 * sigma, 0.2)
                .expect("barrier")
                .with_prediction(prediction);
            let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
            let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
            let z = DVector::zeros(t.num_coords());
            let (gd, jd) = eval(&dense, &x, b, &z);
            let (gs, js) = eval(&sparse, &x, b, &z);
            assert_eq!(gd.len(), gs.len(), "{} rows", t.name());
            for r in 0..gd.len() {
                assert!(
                    (gd[r] - gs[r]).abs() <= 1e-9 * gd[r].abs().max(sigma),
                    "{} {prediction} row {r}: {} vs {}",
                    t.name(),
                    gd[r],
                    gs[r]
                );
            }
            let scale = jd.amax();
            assert!(scale > 0.0, "{} {prediction}: zero Jacobian", t.name());
            let d = (&jd - &js).amax();
            assert!(
                d <= 1e-9 * scale.max(1.0),
                "{} {prediction}: Jacobians differ by {d:e} (scale {scale:e})",
                t.name()
            );
        }
    }
}

/// Central differences (h = 1e-6: truncation h²|σ'''|, rounding ε/h ≈ 1e-10, and the
/// realisation's unrealisable part (Δt h)² far below its tolerance) of the sparse kinematic
/// rows at ẋ = 0: 1e-6 relative to the row scale.
#[test]
fn overbraced_kinematic_jacobian_matches_differences() {
    for (t, x) in cases() {
        let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
        let sigma = t.sigma_crit(&x).expect("σ");
        let b = Barrier::new(0.5 * sigma, 0.2)
            .expect("barrier")
            .with_prediction(Prediction::Kinematic);
        let n = t.num_coords();
        let z = DVector::zeros(n);
        let (g, j) = eval(&sparse, &x, b, &z);
        let h = 1e-6;
        for k in (0..n).step_by(1 + n / 12) {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[k] += h;
            zm[k] -= h;
            let fd = (eval(&sparse, &x, b, &zp).0 - eval(&sparse, &x, b, &zm).0) / (2.0 * h);
            for r in 0..g.len() {
                assert!(
                    (j[(r, k)] - fd[r]).abs() <= 1e-6 * j.amax().max(1e-3),
                    "{} row {r} coordinate {k}: {} vs {}",
                    t.name(),
                    j[(r, k)],
                    fd[r]
                );
            }
        }
    }
}

/// Away from ẋ = 0 the kinematic prediction's lengths are off the lattice's realisable set, and
/// x⁺ is their least-squares realisation (docs/conventions.md §6): the rows are finite, above
/// the no-pose fallback, and their Jacobian matches central differences (h = 1e-6, as above)
/// on the sparse path and the forced-dense one, which agree with each other.
#[test]
fn overbraced_kinematic_rows_away_from_rest_match_differences() {
    for (t, x) in cases() {
        let sigma = t.sigma_crit(&x).expect("σ");
        let b = Barrier::new(0.5 * sigma, 0.2)
            .expect("barrier")
            .with_prediction(Prediction::Kinematic);
        let n = t.num_coords();
        // A motion of 0.05 m/s per coordinate, fixed coordinates at rest.
        let mut z = DVector::from_fn(n, |i, _| 0.05 * ((3 * i + 1) as f64).sin());
        for fc in t.fixed() {
            z[t.coord(fc.vertex, fc.axis)] = 0.0;
        }
        let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
        let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
        let (g, j) = eval(&sparse, &x, b, &z);
        let (gd, jd) = eval(&dense, &x, b, &z);
        // Realised (not the fallback, which is below −c < 0 − σ_min): σ_crit(x⁺) − c > −c.
        let c = b.sigma_min() + 0.8 * (sigma - b.sigma_min());
        assert!(g[0] > -c, "{}: row {} at the fallback", t.name(), g[0]);
        assert!(
            (g[0] - gd[0]).abs() <= 1e-9 * sigma,
            "{}: {} vs {}",
            t.name(),
            g[0],
            gd[0]
        );
        let scale = j.amax().max(1e-3);
        assert!(
            (j.row(0) - jd.row(0)).amax() <= 1e-7 * scale,
            "{}: sparse and dense rows differ by {:e}",
            t.name(),
            (j.row(0) - jd.row(0)).amax()
        );
        let h = 1e-6;
        for k in (0..n).step_by(1 + n / 12) {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[k] += h;
            zm[k] -= h;
            let fd = (eval(&sparse, &x, b, &zp).0 - eval(&sparse, &x, b, &zm).0) / (2.0 * h);
            assert!(
                (j[(0, k)] - fd[0]).abs() <= 1e-6 * scale,
                "{} coordinate {k}: {} vs {}",
                t.name(),
                j[(0, k)],
                fd[0]
            );
        }
    }
}
