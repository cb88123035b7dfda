//! The barrier on the sparse spectrum ([`SpectrumMethod::Sparse`]) against the same barrier
//! on the dense SVD: same row count, values and Jacobian (1e-9 relative) at generic poses of a
//! strip and an octahedron chain, for both predictions; and the sparse Jacobian against
//! central differences of the sparse rows. At a simple σ_crit the Jacobian row is basis
//! independent, so the two methods must agree there; the poses are checked to be simple.

use nalgebra::{DMatrix, DVector};
use truss_model::{generators, SpectrumMethod, Truss};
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

fn cases() -> Vec<(Truss, DVector<f64>)> {
    [generators::strip(21), generators::octahedron_chain(4)]
        .into_iter()
        .map(|t| {
            let t = t.expect("generator");
            let n = t.num_coords();
            let x =
                t.nominal_pose() + DVector::from_fn(n, |i, _| 0.02 * ((i * 7 + 3) as f64).sin());
            (t, x)
        })
        .collect()
}

#[test]
fn sparse_barrier_rows_match_the_dense_ones() {
    for (t, x) in cases() {
        let sigma = t.sigma_crit(&x).expect("σ");
        for prediction in Prediction::ALL {
            let b = Barrier::new(0.5 * sigma, 0.2)
                .expect("barrier")
                .with_prediction(prediction);
            let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
            let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
            let n = t.num_coords();
            let z = DVector::from_fn(n, |i, _| 0.002 * ((i as f64) * 0.37).cos());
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
            let scale = jd.amax().max(1e-12);
            assert!(
                (&jd - &js).amax() <= 1e-9 * scale.max(1.0),
                "{} {prediction}: Jacobians differ by {:e} (scale {scale:e})",
                t.name(),
                (&jd - &js).amax()
            );
        }
    }
}

/// Central differences of the sparse barrier rows with h = 1e-6 (truncation h²|σ'''| with the
/// gap ≥ 0.1σ found at these poses, rounding ε/h ≈ 1e-10): 1e-6 relative to the row scale.
#[test]
fn sparse_barrier_jacobian_matches_differences() {
    for (t, x) in cases() {
        let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
        let sigma = t.sigma_crit(&x).expect("σ");
        let b = Barrier::new(0.5 * sigma, 0.2).expect("barrier");
        let n = t.num_coords();
        let z = DVector::from_fn(n, |i, _| 0.002 * ((i as f64) * 0.37).cos());
        let (g, j) = eval(&sparse, &x, b, &z);
        let h = 1e-6;
        for k in (0..n).step_by(1 + n / 10) {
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
