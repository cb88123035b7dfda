//! Finite-difference checks of every analytic derivative of the model: R(x) = ∂L/∂x, the
//! directional derivative Ṙ[δ] and the gradient of σ_crit at generic poses.
//!
//! Tolerances. A central difference with step h has truncation error h²/6 · |f'''| and a
//! rounding error of about ε_f/h, where ε_f is the absolute error of one evaluation of f.
//! With h = 1e-6 and O(1) quantities (unit edges, |f'''| = O(1)) both are below 1e-9, so a
//! tolerance of 1e-7 leaves two orders of margin while any real error (a wrong sign, index or
//! projector) changes an O(1) entry. Each test states the bound it relies on.

mod common;

use common::{
    all_trusses, central_difference_matrix, central_difference_scalar, central_difference_vector,
    max_abs_diff, random_pose, random_unit, seeded, unit, POSE_PERTURBATION,
};
use nalgebra::DVector;
use truss_model::{RigiditySpectrum, Truss, CLUSTER_TOL};

/// Step of the central differences.
const FD_STEP: f64 = 1e-6;
/// Tolerance on each entry of a central-difference derivative (see the module docs).
const FD_TOL: f64 = 1e-7;
/// Random poses per truss.
const POSES: u64 = 3;
/// Shortest edge the error bounds below assume, m (unit edges moved by at most 2 · 0.05 m per
/// coordinate stay above 0.8 m).
const MIN_EDGE: f64 = 0.5;

fn shortest_edge(truss: &Truss, x: &DVector<f64>) -> f64 {
    truss.edge_lengths(x).expect("edge lengths").min()
}

/// Columns of R(x) against central differences of L(x). For L_e = ‖p_a − p_b‖ the third
/// derivative is bounded by 3/L_e², so the truncation error is ≤ h²/(2 L_e²) ≈ 2e-12 for
/// L_e ≥ 0.5; the rounding error is ε·L/h ≈ 2e-10. Tolerance 1e-7.
#[test]
fn rigidity_matrix_is_the_derivative_of_edge_lengths() {
    for (t, truss) in all_trusses().iter().enumerate() {
        let mut rng = seeded(100 + t as u64);
        for _ in 0..POSES {
            let x = random_pose(truss, &mut rng, POSE_PERTURBATION);
            assert!(shortest_edge(truss, &x) >= MIN_EDGE);
            let r = truss.rigidity_matrix(&x).expect("R");
            let lengths = |y: &DVector<f64>| truss.edge_lengths(y).expect("L");
            for k in 0..truss.num_coords() {
                let e = unit(truss.num_coords(), k);
                let fd = central_difference_vector(lengths, &x, &e, FD_STEP);
                let err = (r.column(k) - &fd).amax();
                assert!(
                    err < FD_TOL,
                    "{}: column {k} of R differs from ∂L/∂x_{k} by {err:.3e}",
                    truss.name()
                );
            }
        }
    }
}

/// Ṙ[δ] against central differences of R along δ, for coordinate and random unit directions.
/// The entries of R are unit edge directions n_e, whose third derivative along a unit δ is
/// bounded by about 15 |δ_a − δ_b|³ / L³ ≤ 45/L³; truncation ≤ h² · 45/(6 L³) ≈ 6e-11 for
/// L ≥ 0.5, rounding ≈ ε/h ≈ 2e-10. Tolerance 1e-7.
#[test]
fn rigidity_matrix_derivative_matches_differences_of_r() {
    for (t, truss) in all_trusses().iter().enumerate() {
        let mut rng = seeded(200 + t as u64);
        let n = truss.num_coords();
        for _ in 0..POSES {
            let x = random_pose(truss, &mut rng, POSE_PERTURBATION);
            assert!(shortest_edge(truss, &x) >= MIN_EDGE);
            let rigidity = |y: &DVector<f64>| truss.rigidity_matrix(y).expect("R");
            let directions = (0..n)
                .map(|k| unit(n, k))
                .chain((0..4).map(|_| random_unit(n, &mut rng)));
            for (d, dir) in directions.enumerate() {
                let analytic = truss.rigidity_matrix_derivative(&x, &dir).expect("Ṙ");
                let fd = central_difference_matrix(rigidity, &x, &dir, FD_STEP);
                let err = max_abs_diff(&analytic, &fd);
                assert!(
                    err < FD_TOL,
                    "{}: Ṙ along direction {d} differs from differences of R by {err:.3e}",
                    truss.name()
                );
            }
        }
    }
}

/// Smallest relative gap σ_1 − σ_0 accepted for the gradient check, so that σ_crit is simple
/// and smooth across the finite-difference stencil.
const MIN_GAP: f64 = 0.05;

/// Find a random pose near nominal whose σ_crit is separated from σ_1 by at least
/// [`MIN_GAP`]; nominal poses of the presets are symmetric (σ_crit repeated), random ones are
/// generic.
fn generic_pose(truss: &Truss, seed: u64) -> (DVector<f64>, RigiditySpectrum) {
    let mut rng = seeded(seed);
    for _ in 0..200 {
        let x = random_pose(truss, &mut rng, POSE_PERTURBATION);
        let spectrum = RigiditySpectrum::new(truss, &x).expect("spectrum");
        if spectrum.sigma[1] - spectrum.sigma[0] >= MIN_GAP {
            return (x, spectrum);
        }
    }
    panic!(
        "{}: no pose with a σ_crit gap ≥ {MIN_GAP} found",
        truss.name()
    );
}

/// ∂σ_crit/∂x against central differences of σ_crit at generic poses (cluster size 1).
/// Perturbation theory of a simple singular value with gap g to its neighbours gives
/// |σ'''| ≲ 6‖Ṙ‖³/g² + O(‖Ṙ‖ ‖R̈‖/g); with ‖Ṙ[e_k]‖ ≤ √(2·deg)/L ≈ 4 and g ≥ 0.05 the
/// truncation error is ≤ h²/6 · 6·64/0.0025 ≈ 2.6e-8. The SVD returns σ to ≈ 10 ε ‖R‖ ≈ 5e-15,
/// i.e. ≈ 5e-9 after division by 2h. Tolerance 1e-7.
#[test]
fn sigma_crit_gradient_matches_differences_at_generic_poses() {
    for (t, truss) in all_trusses().iter().enumerate() {
        for p in 0..POSES {
            let (x, spectrum) = generic_pose(truss, 300 + 10 * t as u64 + p);
            assert_eq!(spectrum.cluster(CLUSTER_TOL), 1, "{}", truss.name());
            assert!(spectrum.sigma[1] - spectrum.sigma[0] >= MIN_GAP);
            let gradient = spectrum.gradient(truss);
            let sigma = |y: &DVector<f64>| truss.sigma_crit(y).expect("σ_crit");
            let mut worst: f64 = 0.0;
            for k in 0..truss.num_coords() {
                let e = unit(truss.num_coords(), k);
                let fd = central_difference_scalar(sigma, &x, &e, FD_STEP);
                worst = worst.max((gradient[k] - fd).abs());
            }
            assert!(
                worst < FD_TOL,
                "{}: ∂σ_crit/∂x differs from central differences by {worst:.3e}",
                truss.name()
            );
            // The gradient is not trivially zero: σ_crit moves with the pose.
            assert!(gradient.amax() > 1e-3, "{}: zero gradient", truss.name());
        }
    }
}

/// Every simple singular value's gradient u_jᵀ(∂R/∂x)v_j, not only σ_crit's: checked on the
/// testbed at a generic pose for each value whose gaps to both neighbours are ≥ [`MIN_GAP`]
/// (same bound as above).
#[test]
fn every_simple_value_gradient_matches_differences() {
    let truss = truss_model::testbed_2d();
    let (x, spectrum) = generic_pose(&truss, 400);
    let count = spectrum.sigma.len();
    let mut checked = 0;
    for j in 0..count {
        let below = if j == 0 {
            f64::INFINITY
        } else {
            spectrum.sigma[j] - spectrum.sigma[j - 1]
        };
        let above = if j + 1 == count {
            f64::INFINITY
        } else {
            spectrum.sigma[j + 1] - spectrum.sigma[j]
        };
        if below.min(above) < MIN_GAP {
            continue;
        }
        checked += 1;
        let gradient = spectrum.value_gradient(&truss, j);
        let sigma_j =
            |y: &DVector<f64>| RigiditySpectrum::new(&truss, y).expect("spectrum").sigma[j];
        for k in 0..truss.num_coords() {
            let e = unit(truss.num_coords(), k);
            let fd = central_difference_scalar(sigma_j, &x, &e, FD_STEP);
            assert!(
                (gradient[k] - fd).abs() < FD_TOL,
                "∂σ_{j}/∂x_{k}: analytic {} vs differences {fd}",
                gradient[k]
            );
        }
    }
    assert!(
        checked >= 3,
        "only {checked} well-separated values at the test pose"
    );
}
