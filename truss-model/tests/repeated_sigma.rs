//! σ_crit at and near repeated values (docs/conventions.md §1 WARNING): the nominal poses of `testbed-2d`
//! (σ_4 = σ_5, multiplicity 2) and `octahedron-3d` (multiplicity 5) are symmetric, and σ_crit
//! is not differentiable there. These tests pin down what the code does:
//!
//! - the multiplicity the code reports with `cluster(CLUSTER_TOL)`;
//! - `directional_derivative(δ)` = λ_min(sym(U_cᵀ Ṙ[δ] V_c)) is the one-sided derivative,
//!   checked against one-sided differences along ±δ, and the kink is concave:
//!   d(δ) + d(−δ) = λ_min − λ_max < 0;
//! - `gradient` (and every `value_gradient(j)` of the cluster) is an element of the Clarke
//!   generalised gradient: d(δ) ≤ g_jᵀδ ≤ −d(−δ), because g_jᵀδ = u_jᵀṘ[δ]v_j is a diagonal
//!   entry of sym(U_cᵀṘ[δ]V_c), which lies between its extreme eigenvalues; the naive
//!   gradient (and even the smallest of the cluster's gradients) overestimates the true
//!   one-sided derivative in some directions;
//! - near (not at) the repeated pose the cluster is split by O(ε); `cluster(1e-2)` still sees
//!   it and each value's gradient is exact (checked by differences with a step well below the
//!   splitting).

mod common;

use common::{central_difference_scalar, random_pose, random_unit, seeded, unit};
use nalgebra::DVector;
use truss_model::{octahedron_3d, testbed_2d, RigiditySpectrum, Truss, CLUSTER_TOL};

/// The symmetric presets with the multiplicity of σ_crit at their nominal pose: 2 for the
/// testbed (σ_crit = 0.7569…, next value 1.0) and 5 for the octahedron (σ_crit = 1, next √2),
/// as docs/conventions.md §1 states.
fn repeated_cases() -> [(Truss, usize); 2] {
    [(testbed_2d(), 2), (octahedron_3d(), 5)]
}

/// Random directions per case.
const DIRECTIONS: usize = 16;

/// Absolute accuracy of one singular value from the SVD: backward stability gives
/// |σ̂ − σ| ≤ p(n) ε ‖R‖₂ with a modest p(n); ‖R‖₂ ≤ 2.2 at these poses, so 16 ε ‖R‖ ≈ 8e-15.
const SIGMA_ACCURACY: f64 = 8e-15;

fn sigma_crit(truss: &Truss, x: &DVector<f64>) -> f64 {
    truss.sigma_crit(x).expect("σ_crit")
}

#[test]
fn nominal_multiplicity_is_as_specified() {
    for (truss, multiplicity) in repeated_cases() {
        let spectrum = RigiditySpectrum::new(&truss, truss.nominal_pose()).expect("spectrum");
        assert_eq!(
            spectrum.cluster(CLUSTER_TOL),
            multiplicity,
            "{}: σ = {:?}",
            truss.name(),
            spectrum.sigma.as_slice()
        );
        // The repeated values agree to rounding, and the cluster is well separated from the
        // rest, so the multiplicity does not depend on the cluster width.
        let s = &spectrum.sigma;
        assert!(s[multiplicity - 1] - s[0] < 1e-12, "{}", truss.name());
        assert!(s[multiplicity] - s[0] > 0.2, "{}", truss.name());
        assert_eq!(spectrum.cluster(1e-2), multiplicity, "{}", truss.name());
    }
}

/// Richardson-extrapolated one-sided difference along `dir` from `x`:
/// D(h) = (σ(x + hδ) − σ(x))/h = d + νh + O(h²), so 2D(h/2) − D(h) = d + O(h²).
fn one_sided_derivative(truss: &Truss, x: &DVector<f64>, dir: &DVector<f64>, h: f64) -> f64 {
    let s0 = sigma_crit(truss, x);
    let d = |step: f64| (sigma_crit(truss, &(x + dir * step)) - s0) / step;
    2.0 * d(h / 2.0) - d(h)
}

/// Step of the one-sided differences at the repeated pose.
const ONE_SIDED_STEP: f64 = 1e-5;
/// Tolerance of the extrapolated one-sided difference: the O(h²) remainder has a coefficient
/// of order ‖Ṙ‖³/(split · gap) with first-order split and outer gap both ≥ 0.1 for random δ
/// (measured ≈ 0.1), i.e. ≈ 1e-9 at h = 1e-5; rounding is 3 · SIGMA_ACCURACY / (h/2) ≈ 5e-9.
const ONE_SIDED_TOL: f64 = 1e-7;

/// (a) `directional_derivative` is the one-sided derivative along both +δ and −δ, and the two
/// do not cancel: σ_crit has a concave kink at the repeated pose.
#[test]
fn directional_derivative_matches_one_sided_differences() {
    for (case, (truss, _)) in repeated_cases().into_iter().enumerate() {
        let x0 = truss.nominal_pose().clone();
        let spectrum = RigiditySpectrum::new(&truss, &x0).expect("spectrum");
        let mut rng = seeded(10 + case as u64);
        for k in 0..DIRECTIONS {
            let dir = random_unit(truss.num_coords(), &mut rng);
            let mut sides = [0.0; 2];
            for (side, sign) in [1.0, -1.0].into_iter().enumerate() {
                let d = &dir * sign;
                let analytic = spectrum
                    .directional_derivative(&truss, &d, CLUSTER_TOL)
                    .expect("directional derivative");
                let fd = one_sided_derivative(&truss, &x0, &d, ONE_SIDED_STEP);
                assert!(
                    (analytic - fd).abs() < ONE_SIDED_TOL,
                    "{} direction {k} sign {sign}: directional derivative {analytic} vs \
                     one-sided difference {fd}",
                    truss.name()
                );
                sides[side] = fd;
            }
            // Measured independently of the code: d(δ) + d(−δ) = λ_min − λ_max < 0.
            assert!(
                sides[0] + sides[1] < -1e-3,
                "{} direction {k}: no kink, d(δ) + d(−δ) = {}",
                truss.name(),
                sides[0] + sides[1]
            );
        }
    }
}

/// (b) Every gradient of the cluster, and so `gradient`, lies in the generalised gradient:
/// d(δ) ≤ g_jᵀδ ≤ −d(−δ) for all δ. Both sides are computed from the same singular vectors, so
/// the only error is rounding in two evaluations of u_jᵀṘ[δ]v_j: tolerance 1e-12.
/// The upper bound is not slack: for some δ the naive gradient overestimates the one-sided
/// derivative by more than 0.1, and even the smallest of the cluster's gradients does.
#[test]
fn gradients_are_elements_of_the_generalised_gradient() {
    for (case, (truss, multiplicity)) in repeated_cases().into_iter().enumerate() {
        let n = truss.num_coords();
        let x0 = truss.nominal_pose().clone();
        let spectrum = RigiditySpectrum::new(&truss, &x0).expect("spectrum");
        let gradients: Vec<_> = (0..multiplicity)
            .map(|j| spectrum.value_gradient(&truss, j))
            .collect();
        assert_eq!(gradients[0], spectrum.gradient(&truss));
        let mut rng = seeded(20 + case as u64);
        let mut naive_excess: f64 = 0.0;
        let mut bundle_excess: f64 = 0.0;
        let directions = (0..n)
            .map(|k| unit(n, k))
            .chain((0..4 * DIRECTIONS).map(|_| random_unit(n, &mut rng)));
        for (k, dir) in directions.enumerate() {
            let lower = spectrum
                .directional_derivative(&truss, &dir, CLUSTER_TOL)
                .expect("d(δ)");
            let upper = -spectrum
                .directional_derivative(&truss, &(-&dir), CLUSTER_TOL)
                .expect("d(−δ)");
            for (j, g) in gradients.iter().enumerate() {
                let slope = g.dot(&dir);
                assert!(
                    lower - 1e-12 <= slope && slope <= upper + 1e-12,
                    "{} direction {k}: g_{j}ᵀδ = {slope} outside [{lower}, {upper}]",
                    truss.name()
                );
            }
            let smallest = gradients
                .iter()
                .map(|g| g.dot(&dir))
                .fold(f64::INFINITY, f64::min);
            naive_excess = naive_excess.max(gradients[0].dot(&dir) - lower);
            bundle_excess = bundle_excess.max(smallest - lower);
        }
        assert!(naive_excess > 0.1, "{}: {naive_excess}", truss.name());
        assert!(bundle_excess > 0.05, "{}: {bundle_excess}", truss.name());
    }
}

/// The sum of the cluster's values is smooth even where they are repeated (it is the trace of
/// the cluster's block), so its gradient Σ_j g_j must match central differences. The cluster is
/// isolated by an outer gap G ≥ 0.24, so the third derivative is ≲ 12 m ‖Ṙ‖³/G² ≈ 1e4 for
/// ‖Ṙ‖ ≤ 2 and m ≤ 5: truncation ≤ h²/6 · 1e4 ≈ 2e-9 at h = 1e-6; rounding
/// m · SIGMA_ACCURACY / h ≈ 4e-8. Tolerance 1e-7.
#[test]
fn cluster_sum_gradient_matches_central_differences() {
    for (truss, multiplicity) in repeated_cases() {
        let x0 = truss.nominal_pose().clone();
        let spectrum = RigiditySpectrum::new(&truss, &x0).expect("spectrum");
        let sum_gradient = (0..multiplicity)
            .map(|j| spectrum.value_gradient(&truss, j))
            .fold(DVector::zeros(truss.num_coords()), |a, g| a + g);
        let cluster_sum = |y: &DVector<f64>| {
            let s = RigiditySpectrum::new(&truss, y).expect("spectrum");
            s.sigma.rows(0, multiplicity).sum()
        };
        for k in 0..truss.num_coords() {
            let e = unit(truss.num_coords(), k);
            let fd = central_difference_scalar(cluster_sum, &x0, &e, 1e-6);
            assert!(
                (sum_gradient[k] - fd).abs() < 1e-7,
                "{} coordinate {k}: Σ g_j = {} vs differences {fd}",
                truss.name(),
                sum_gradient[k]
            );
        }
    }
}

/// Size of the random perturbation away from the repeated pose, m per coordinate.
const NEAR_EPSILON: f64 = 1e-4;

/// (c) Near the repeated pose (x0 + ε·random, ε = 1e-4) the cluster is split by O(ε): the
/// default `CLUSTER_TOL` sees a simple σ_crit, `cluster(1e-2)` still reports the whole
/// near-degenerate cluster, and every value's gradient matches central differences of σ_j.
///
/// Step and tolerance. Within the cluster, σ_j and its nearest neighbour behave like the
/// two-level model c + at ± √((g/2 + a't)² + b²t²) with |a'|, |b| ≤ ‖Ṙ‖ and g the local gap,
/// whose third derivative is at most 12‖Ṙ‖³/g². With h = f · g/‖Ṙ‖ the central-difference
/// truncation is ≤ 2 f² ‖Ṙ‖ and the rounding SIGMA_ACCURACY/h; f = (SIGMA_ACCURACY/(4g))^{1/3}
/// balances them (f ≈ 4e-4 for g ≈ 4e-5). The tolerance is twice their sum (≈ 1e-6 here): far
/// below the gradients' size (≈ 0.3–0.9) and their change across the cluster.
#[test]
fn near_repeated_pose_cluster_gradients_match_differences() {
    for (case, (truss, multiplicity)) in repeated_cases().into_iter().enumerate() {
        let n = truss.num_coords();
        let mut rng = seeded(30 + case as u64);
        let x = random_pose(&truss, &mut rng, NEAR_EPSILON);
        let spectrum = RigiditySpectrum::new(&truss, &x).expect("spectrum");
        let s = &spectrum.sigma;
        assert_eq!(
            spectrum.cluster(1e-2),
            multiplicity,
            "{}: {s:?}",
            truss.name()
        );
        assert_eq!(spectrum.cluster(CLUSTER_TOL), 1, "{}: {s:?}", truss.name());
        for j in 0..multiplicity {
            let below = if j == 0 {
                f64::INFINITY
            } else {
                s[j] - s[j - 1]
            };
            let gap = below.min(s[j + 1] - s[j]);
            assert!(
                gap > 1e-6,
                "{} σ_{j}: split {gap:e} too small",
                truss.name()
            );
            let gradient = spectrum.value_gradient(&truss, j);
            let sigma_j =
                |y: &DVector<f64>| RigiditySpectrum::new(&truss, y).expect("spectrum").sigma[j];
            let f = (SIGMA_ACCURACY / (4.0 * gap)).cbrt();
            for k in 0..n {
                let e = unit(n, k);
                let rdot = truss.rigidity_matrix_derivative(&x, &e).expect("Ṙ");
                let rdot_norm = rdot.singular_values().max();
                let h = f * gap / rdot_norm;
                let tol = 2.0 * (2.0 * f * f * rdot_norm + SIGMA_ACCURACY / h);
                let fd = central_difference_scalar(sigma_j, &x, &e, h);
                assert!(
                    (gradient[k] - fd).abs() < tol,
                    "{} ∂σ_{j}/∂x_{k}: analytic {} vs differences {fd} (tol {tol:.1e})",
                    truss.name(),
                    gradient[k]
                );
            }
        }
    }
}

/// Near the repeated pose, for steps t larger than the O(ε) splitting and much smaller than
/// the outer gap, σ_crit(x + tδ) follows the cluster's directional derivative d_c(δ)
/// (`directional_derivative` with width 1e-2), not the simple value's gradient, which is exact
/// only for t below the splitting. In the cluster's singular bases R restricts to
/// diag(σ_0 … σ_{m−1}), which lies between σ_0·I and σ_{m−1}·I, so by Weyl's inequality
/// σ_crit(x + tδ) − σ_0 − t·d_c(δ) ∈ [−νt², w + νt²] with w = σ_{m−1} − σ_0 the cluster width
/// and ν the second-order coefficient (measured 0.03–0.3 by the one-sided checks above; 1 is
/// used). The naive prediction t·gᵀδ leaves that bracket in some direction.
#[test]
fn near_repeated_pose_cluster_derivative_predicts_finite_steps() {
    let t = 3e-3;
    let nu = 1.0;
    for (case, (truss, multiplicity)) in repeated_cases().into_iter().enumerate() {
        let mut rng = seeded(40 + case as u64);
        let x = random_pose(&truss, &mut rng, NEAR_EPSILON);
        let spectrum = RigiditySpectrum::new(&truss, &x).expect("spectrum");
        assert_eq!(spectrum.cluster(1e-2), multiplicity);
        let s0 = spectrum.sigma_crit();
        let width = spectrum.sigma[multiplicity - 1] - s0;
        let (low, high) = (-nu * t * t, width + nu * t * t);
        let gradient = spectrum.gradient(&truss);
        let mut naive_outside = false;
        for k in 0..DIRECTIONS {
            let dir = random_unit(truss.num_coords(), &mut rng);
            let change = sigma_crit(&truss, &(&x + &dir * t)) - s0;
            let cluster_slope = spectrum
                .directional_derivative(&truss, &dir, 1e-2)
                .expect("directional derivative");
            let deviation = change - t * cluster_slope;
            assert!(
                (low..=high).contains(&deviation),
                "{} direction {k}: σ change {change:e} deviates from the cluster prediction by \
                 {deviation:e}, outside [{low:e}, {high:e}]",
                truss.name()
            );
            let naive = change - t * gradient.dot(&dir);
            naive_outside |= naive < low - width || naive > high + width;
        }
        assert!(
            naive_outside,
            "{}: the simple gradient predicted every step",
            truss.name()
        );
    }
}
