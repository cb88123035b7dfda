//! Shared helpers of the truss-model integration tests: the trusses under test, seeded random
//! poses and directions, central differences and the proptest configuration.

// Each test binary compiles this module and uses a subset of it.
#![allow(dead_code)]

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, FileFailurePersistence};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use truss_model::{generators, octahedron_3d, testbed_2d, Truss};

/// Largest perturbation of each coordinate of a random pose from the nominal pose, m.
pub const POSE_PERTURBATION: f64 = 0.05;

/// Every preset and generator instance the suite runs on: the two presets, the minimally rigid
/// strips strip(3) and strip(7), the over-braced lattice(3) and the octahedron chain of two.
pub fn all_trusses() -> Vec<Truss> {
    vec![
        testbed_2d(),
        octahedron_3d(),
        generators::strip(3).expect("strip(3) builds"),
        generators::strip(7).expect("strip(7) builds"),
        generators::lattice(3).expect("lattice(3) builds"),
        generators::octahedron_chain(2).expect("octahedron_chain(2) builds"),
    ]
}

/// True for trusses with more edges than D·N − D(D+1)/2 (J comes from least squares).
pub fn is_over_braced(truss: &Truss) -> bool {
    truss.num_edges() > truss.num_coords() - truss.num_rigid_modes()
}

/// A deterministic random generator.
pub fn seeded(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// The nominal pose with every coordinate moved uniformly within ±`amplitude` (m).
pub fn random_pose(truss: &Truss, rng: &mut ChaCha8Rng, amplitude: f64) -> DVector<f64> {
    let n = truss.num_coords();
    truss.nominal_pose() + DVector::from_fn(n, |_, _| rng.gen_range(-amplitude..=amplitude))
}

/// A uniformly random direction of unit Euclidean norm in R^n.
pub fn random_unit(n: usize, rng: &mut ChaCha8Rng) -> DVector<f64> {
    loop {
        let v = DVector::from_fn(n, |_, _| rng.gen_range(-1.0..=1.0));
        let norm = v.norm();
        if norm > 1e-3 {
            return v / norm;
        }
    }
}

/// Unit vector e_k in R^n.
pub fn unit(n: usize, k: usize) -> DVector<f64> {
    let mut e = DVector::zeros(n);
    e[k] = 1.0;
    e
}

/// Proptest strategy: poses within ±[`POSE_PERTURBATION`] of the nominal pose, per coordinate.
pub fn pose_strategy(truss: &Truss) -> impl Strategy<Value = DVector<f64>> {
    let nominal = truss.nominal_pose().clone();
    proptest::collection::vec(-POSE_PERTURBATION..=POSE_PERTURBATION, nominal.len())
        .prop_map(move |d| &nominal + DVector::from_vec(d))
}

/// Proptest configuration: `PROPTEST_CASES` cases (default 64), regressions persisted next to
/// the calling test file (`tests/NAME.proptest-regressions`).
pub fn proptest_config(source_file: &'static str) -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(64);
    ProptestConfig {
        cases,
        source_file: Some(source_file),
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(
            "proptest-regressions",
        ))),
        ..ProptestConfig::default()
    }
}

/// Central difference (f(x + hδ) − f(x − hδ)) / 2h of a vector-valued function.
pub fn central_difference_vector(
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
    x: &DVector<f64>,
    direction: &DVector<f64>,
    h: f64,
) -> DVector<f64> {
    (f(&(x + direction * h)) - f(&(x - direction * h))) / (2.0 * h)
}

/// Central difference of a matrix-valued function.
pub fn central_difference_matrix(
    f: impl Fn(&DVector<f64>) -> DMatrix<f64>,
    x: &DVector<f64>,
    direction: &DVector<f64>,
    h: f64,
) -> DMatrix<f64> {
    (f(&(x + direction * h)) - f(&(x - direction * h))) / (2.0 * h)
}

/// Central difference of a scalar function.
pub fn central_difference_scalar(
    f: impl Fn(&DVector<f64>) -> f64,
    x: &DVector<f64>,
    direction: &DVector<f64>,
    h: f64,
) -> f64 {
    (f(&(x + direction * h)) - f(&(x - direction * h))) / (2.0 * h)
}

/// Largest entry of |a − b| (both the same shape).
pub fn max_abs_diff(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    assert_eq!(a.shape(), b.shape(), "shapes differ");
    (a - b).amax()
}
