//! The sparse rigidity spectrum (block inverse iteration on the deflated RᵀR + s·I) against
//! the dense SVD, on every preset and generator, at random poses and at the symmetric nominal
//! poses where σ_crit is repeated (multiplicity 2 on testbed-2d, 5 on octahedron-3d).
//!
//! What must agree (1e-9 relative):
//! - σ_crit;
//! - the cluster size at σ_crit, for the default [`CLUSTER_TOL`] and the barrier's 1e-3;
//! - the barrier gradient. Inside a group of equal values the individual singular vectors are
//!   an arbitrary basis of the group's singular subspaces, so each method may return a
//!   different rotation of them; what is basis independent, and therefore compared, is the sum
//!   of the gradients over each group of equal values (the trace of U_gᵀ (∂R/∂x) V_g) and the
//!   one-sided directional derivative λ_min(sym(U_cᵀ Ṙ[δ] V_c)). For a simple value the group
//!   is the value alone and this is its gradient.
//!
//! The sparse gradient is also checked against central differences of the sparse σ_crit.

mod common;

use common::{central_difference_scalar, random_unit, seeded, unit};
use nalgebra::DVector;
use proptest::prelude::*;
use rand::Rng;
use truss_model::{
    generators, octahedron_3d, testbed_2d, RigiditySpectrum, SpectrumMethod, SpectrumOptions,
    Truss, CLUSTER_TOL,
};

/// Agreement asked of the two methods.
const REL: f64 = 1e-9;

/// Values closer than this (relative) form one group of equal values for the gradient
/// comparison. The random poses' values are separated by far more; the symmetric ones agree
/// to rounding (≈ 1e-15).
const GROUP_TOL: f64 = 1e-8;

/// Every preset and a range of generator sizes, small enough for the dense SVD in a test.
fn trusses() -> Vec<Truss> {
    vec![
        testbed_2d(),
        octahedron_3d(),
        generators::strip(3).expect("strip(3)"),
        generators::strip(11).expect("strip(11)"),
        generators::strip(31).expect("strip(31)"),
        generators::lattice(3).expect("lattice(3)"),
        generators::lattice(5).expect("lattice(5)"),
        generators::octahedron_chain(2).expect("chain(2)"),
        generators::octahedron_chain(6).expect("chain(6)"),
    ]
}

fn spectrum(truss: &Truss, x: &DVector<f64>, method: SpectrumMethod) -> RigiditySpectrum {
    let options = SpectrumOptions {
        method: Some(method),
        ..SpectrumOptions::default()
    };
    RigiditySpectrum::with_options(truss, x, &options).expect("spectrum")
}

/// Sum of the value gradients over each group of equal values inside the cluster at width
/// `tol`: one basis-independent vector per group, with the group's first index.
fn group_gradients(
    truss: &Truss,
    s: &RigiditySpectrum,
    tol: f64,
) -> Vec<(usize, usize, DVector<f64>)> {
    let k = s.cluster(tol);
    let mut out = Vec::new();
    let mut j = 0;
    while j < k {
        let mut end = j + 1;
        while end < s.sigma.len() && s.sigma[end] - s.sigma[j] <= GROUP_TOL * s.sigma[j].max(1.0) {
            end += 1;
        }
        let mut g = DVector::zeros(truss.num_coords());
        for i in j..end {
            g += s.value_gradient(truss, i);
        }
        out.push((j, end - j, g));
        j = end;
    }
    out
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// An independent dense reference: faer's thin SVD of R(x) (the non-structural values
/// ascending with their vectors). nalgebra's SVD, the dense method, is itself only accurate to
/// ≈1e-7 relative in the smallest values of the larger strips at some poses (measured:
/// strip-31, σ_crit 0.0282004501 against 0.0282004447 from faer, from eig(RᵀR) and from the
/// sparse method), so it is the reference only where `Auto` uses it.
struct Reference {
    sigma: Vec<f64>,
    u: Vec<DVector<f64>>,
    v: Vec<DVector<f64>>,
}

fn reference(truss: &Truss, x: &DVector<f64>) -> Reference {
    let r = truss.rigidity_matrix(x).expect("R");
    let (m, n) = (r.nrows(), r.ncols());
    let svd = faer::MatRef::from_column_major_slice(r.as_slice(), m, n)
        .thin_svd()
        .expect("faer svd");
    let k = m.min(n);
    let skip = truss.num_rigid_modes().saturating_sub(n - k);
    // faer sorts descending.
    let idx: Vec<usize> = (0..k).rev().skip(skip).collect();
    Reference {
        sigma: idx.iter().map(|&j| svd.S().column_vector()[j]).collect(),
        u: idx
            .iter()
            .map(|&j| DVector::from_fn(m, |i, _| svd.U()[(i, j)]))
            .collect(),
        v: idx
            .iter()
            .map(|&j| DVector::from_fn(n, |i, _| svd.V()[(i, j)]))
            .collect(),
    }
}

impl Reference {
    fn cluster(&self, tol: f64) -> usize {
        let s0 = self.sigma[0];
        self.sigma
            .iter()
            .take_while(|&&s| s - s0 <= tol * s0.max(1.0))
            .count()
    }
    /// Σ_{j in group} u_jᵀ Ṙ[e_k] v_j for every coordinate k.
    fn group_gradient(
        &self,
        truss: &Truss,
        x: &DVector<f64>,
        j: usize,
        size: usize,
    ) -> DVector<f64> {
        let n = truss.num_coords();
        DVector::from_fn(n, |k, _| {
            let rdot = truss.rigidity_matrix_derivative(x, &unit(n, k)).expect("Ṙ");
            (j..j + size)
                .map(|i| self.u[i].dot(&(&rdot * &self.v[i])))
                .sum()
        })
    }
    fn directional_derivative(&self, truss: &Truss, x: &DVector<f64>, dir: &DVector<f64>) -> f64 {
        let k = self.cluster(CLUSTER_TOL);
        let rdot = truss.rigidity_matrix_derivative(x, dir).expect("Ṙ");
        let m = nalgebra::DMatrix::from_fn(k, k, |a, b| self.u[a].dot(&(&rdot * &self.v[b])));
        let sym = (&m + m.transpose()) * 0.5;
        nalgebra::SymmetricEigen::new(sym).eigenvalues.min()
    }
}

/// The full comparison at one pose.
fn compare(truss: &Truss, x: &DVector<f64>, seed: u64) -> Result<(), TestCaseError> {
    let reference = reference(truss, x);
    let sparse = spectrum(truss, x, SpectrumMethod::Sparse);
    prop_assert_eq!(sparse.method(), SpectrumMethod::Sparse, "{}", truss.name());
    let name = truss.name();
    prop_assert!(
        relative(sparse.sigma_crit(), reference.sigma[0]) <= REL,
        "{name}: σ_crit sparse {} reference {}",
        sparse.sigma_crit(),
        reference.sigma[0]
    );
    if truss.num_coords() < truss_model::SPARSE_MIN_COORDS {
        // Where Auto picks the dense method, the two methods agree with each other.
        let dense = spectrum(truss, x, SpectrumMethod::Dense);
        prop_assert_eq!(dense.method(), SpectrumMethod::Dense);
        prop_assert!(
            relative(sparse.sigma_crit(), dense.sigma_crit()) <= REL,
            "{name}: σ_crit sparse {} dense {}",
            sparse.sigma_crit(),
            dense.sigma_crit()
        );
        prop_assert_eq!(sparse.cluster(1e-3), dense.cluster(1e-3));
        let gd = group_gradients(truss, &dense, 1e-3);
        let gs = group_gradients(truss, &sparse, 1e-3);
        for ((_, _, a), (_, _, b)) in gd.iter().zip(&gs) {
            prop_assert!(
                (a - b).norm() <= REL * a.norm().max(1.0),
                "{name}: dense gradient"
            );
        }
    }
    for tol in [CLUSTER_TOL, 1e-3] {
        prop_assert!(sparse.is_complete_for(tol));
        prop_assert_eq!(
            sparse.cluster(tol),
            reference.cluster(tol),
            "{} tol {}",
            name,
            tol
        );
        for j in 0..sparse.cluster(tol) {
            prop_assert!(
                relative(sparse.sigma[j], reference.sigma[j]) <= REL,
                "{name} σ_{j}"
            );
        }
    }
    // The first value past the cluster is returned and converged too.
    let k = reference.cluster(1e-3);
    if k < reference.sigma.len() {
        prop_assert!(sparse.sigma.len() > k);
        prop_assert!(
            relative(sparse.sigma[k], reference.sigma[k]) <= REL,
            "{name} guard σ_{k}"
        );
    }
    let gs = group_gradients(truss, &sparse, 1e-3);
    for (j, size, b) in &gs {
        let a = reference.group_gradient(truss, x, *j, *size);
        let err = (&a - b).norm();
        prop_assert!(
            err <= REL * a.norm().max(1.0),
            "{name}: gradient of group σ_{j}..+{size}: |Δ| = {err:e}, |g| = {}",
            a.norm()
        );
    }
    let mut rng = seeded(seed);
    for _ in 0..3 {
        let dir = random_unit(truss.num_coords(), &mut rng);
        let dd = reference.directional_derivative(truss, x, &dir);
        let ds = sparse
            .directional_derivative(truss, &dir, CLUSTER_TOL)
            .expect("sparse derivative");
        prop_assert!(
            (dd - ds).abs() <= REL * dd.abs().max(1.0),
            "{name}: directional derivative {ds} vs {dd}"
        );
    }
    Ok(())
}

/// The symmetric nominal poses, including the repeated σ_crit of the presets: the sparse
/// cluster has the multiplicity the conventions state.
#[test]
fn sparse_matches_dense_at_nominal_poses() {
    for truss in trusses() {
        compare(&truss, truss.nominal_pose(), 1).expect("nominal pose");
    }
    let s = spectrum(
        &testbed_2d(),
        testbed_2d().nominal_pose(),
        SpectrumMethod::Sparse,
    );
    assert_eq!(s.cluster(CLUSTER_TOL), 2);
    let o = octahedron_3d();
    let s = spectrum(&o, o.nominal_pose(), SpectrumMethod::Sparse);
    assert_eq!(s.cluster(CLUSTER_TOL), 5);
}

fn case_count() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(12)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: case_count(),
        ..common::proptest_config(file!())
    })]

    /// Random poses of every truss (each coordinate moved by up to `amplitude`).
    #[test]
    fn sparse_matches_dense_at_random_poses(
        which in 0usize..9,
        amplitude in 0.001f64..0.08,
        seed in 0u64..1_000_000,
    ) {
        let truss = &trusses()[which];
        let mut rng = seeded(seed);
        let x = truss.nominal_pose()
            + DVector::from_fn(truss.num_coords(), |_, _| rng.gen_range(-amplitude..=amplitude));
        compare(truss, &x, seed)?;
    }
}

/// A warm start from a nearby pose gives the same spectrum as a cold start (to the residual
/// tolerance), so the result does not depend on the history.
#[test]
fn warm_start_gives_the_cold_result() {
    for truss in trusses() {
        let mut rng = seeded(7);
        let x0 = truss.nominal_pose()
            + DVector::from_fn(truss.num_coords(), |_, _| rng.gen_range(-0.03..=0.03));
        let x1 = &x0 + DVector::from_fn(truss.num_coords(), |_, _| rng.gen_range(-1e-3..=1e-3));
        let s0 = spectrum(&truss, &x0, SpectrumMethod::Sparse);
        let cold = spectrum(&truss, &x1, SpectrumMethod::Sparse);
        let warm = RigiditySpectrum::with_options(
            &truss,
            &x1,
            &SpectrumOptions {
                method: Some(SpectrumMethod::Sparse),
                warm_start: Some(&s0),
                ..SpectrumOptions::default()
            },
        )
        .expect("warm");
        assert_eq!(warm.method(), SpectrumMethod::Sparse);
        assert!(
            relative(warm.sigma_crit(), cold.sigma_crit()) <= REL,
            "{}",
            truss.name()
        );
        assert_eq!(warm.cluster(1e-3), cold.cluster(1e-3), "{}", truss.name());
    }
}

/// ∂σ_crit/∂x of the sparse spectrum against central differences of the sparse σ_crit, at
/// generic poses (σ_crit simple, gap ≥ 0.01 relative to its neighbour). Truncation error of a
/// central difference with step h is h²/6·|σ'''|, |σ'''| ≲ 6‖Ṙ‖³/g² ≈ 6·64/g²; with h = 1e-5
/// and g ≥ 0.01·σ that is ≤ 1e-10·64/(g²) — scaled below by the gap actually found. Rounding:
/// the sparse σ is accurate to ≈ RESIDUAL_TOL²/g + 10ε, i.e. ≈ 1e-15/h = 1e-10 after division.
#[test]
fn sparse_gradient_matches_finite_differences() {
    const H: f64 = 1e-5;
    for (t, truss) in trusses().iter().enumerate() {
        let mut rng = seeded(40 + t as u64);
        let (x, s) = (0..100)
            .find_map(|_| {
                let x = truss.nominal_pose()
                    + DVector::from_fn(truss.num_coords(), |_, _| rng.gen_range(-0.05..=0.05));
                let s = spectrum(truss, &x, SpectrumMethod::Sparse);
                (s.sigma.len() > 1 && s.sigma[1] - s.sigma[0] > 0.01 * s.sigma[0]).then_some((x, s))
            })
            .expect("a generic pose");
        let gap = s.sigma[1] - s.sigma[0];
        let g = s.gradient(truss);
        let sigma = |y: &DVector<f64>| spectrum(truss, y, SpectrumMethod::Sparse).sigma_crit();
        let tol = 1e-9 + H * H * 64.0 / (gap * gap);
        let coords: Vec<usize> = (0..truss.num_coords())
            .step_by(1 + truss.num_coords() / 12)
            .collect();
        for k in coords {
            let fd = central_difference_scalar(sigma, &x, &unit(truss.num_coords(), k), H);
            assert!(
                (g[k] - fd).abs() <= tol,
                "{} coordinate {k}: gradient {} vs difference {fd} (tol {tol:e})",
                truss.name(),
                g[k]
            );
        }
    }
}

/// Auto follows the size threshold; a truss-level choice is followed by `RigiditySpectrum::new`.
#[test]
fn method_selection() {
    let small = testbed_2d();
    assert_eq!(
        RigiditySpectrum::new(&small, small.nominal_pose())
            .expect("s")
            .method(),
        SpectrumMethod::Dense
    );
    let forced = testbed_2d().with_spectrum_method(SpectrumMethod::Sparse);
    assert_eq!(
        RigiditySpectrum::new(&forced, forced.nominal_pose())
            .expect("s")
            .method(),
        SpectrumMethod::Sparse
    );
    let big = generators::strip(101).expect("strip(101)");
    assert!(big.num_coords() >= truss_model::SPARSE_MIN_COORDS);
    assert_eq!(
        RigiditySpectrum::new(&big, big.nominal_pose())
            .expect("s")
            .method(),
        SpectrumMethod::Sparse
    );
    let dense = big.clone().with_spectrum_method(SpectrumMethod::Dense);
    assert_eq!(
        RigiditySpectrum::new(&dense, dense.nominal_pose())
            .expect("s")
            .method(),
        SpectrumMethod::Dense
    );
    assert!("bogus".parse::<SpectrumMethod>().is_err());
    for m in SpectrumMethod::ALL {
        assert_eq!(m.name().parse::<SpectrumMethod>().expect("round trip"), m);
    }
}

/// The sparse LU of [R; A_fixed] (forward kinematics, Newton realisation, the kinematic
/// prediction's gradient) against the dense LU, both orientations, on the minimally rigid
/// generators where it applies; and the realisation on the sparse path reproduces the lengths.
#[test]
fn sparse_constraint_solve_matches_dense() {
    for truss in [
        generators::strip(21).expect("strip"),
        generators::octahedron_chain(6).expect("chain"),
    ] {
        let n = truss.num_coords();
        let mut rng = seeded(3);
        let x = truss.nominal_pose() + DVector::from_fn(n, |_, _| rng.gen_range(-0.02..=0.02));
        let k = truss.constraint_matrix(&truss.rigidity_matrix(&x).expect("R"));
        let b = nalgebra::DMatrix::from_fn(n, 3, |i, j| ((i * 3 + j) as f64 * 0.7).sin());
        for transpose in [false, true] {
            let mut y = b.clone();
            assert!(
                truss
                    .solve_constraint_sparse(&x, &mut y, transpose)
                    .expect("solve"),
                "{}: the sparse path applies (square [R; A_fixed])",
                truss.name()
            );
            let back = if transpose {
                k.transpose() * &y
            } else {
                &k * &y
            };
            assert!(
                (back - &b).amax() <= 1e-10 * b.amax(),
                "{} transpose {transpose}",
                truss.name()
            );
        }
        // Newton on the sparse path (Auto selects it past the size threshold, or forced).
        let sparse = truss.clone().with_spectrum_method(SpectrumMethod::Sparse);
        let goal = sparse.edge_lengths(&x).expect("L");
        let y = sparse
            .realise(&goal, sparse.nominal_pose())
            .expect("realise");
        assert!(
            (sparse.edge_lengths(&y).expect("L") - &goal).amax() < 1e-9,
            "{}",
            truss.name()
        );
    }
}

/// A large strip, where the block iteration stops at its rounding floor (the strict residual
/// tolerance is out of reach there, and a residual within `STALL_FACTOR` of it that has stopped
/// falling is accepted): the values still agree with faer's dense SVD to [`REL`], the cluster
/// has the same size, and every returned pair's residual, measured here with the dense R, is
/// within the accepted bound.
#[test]
fn large_strip_at_its_rounding_floor_agrees_with_the_dense_svd() {
    let truss = generators::strip(501).expect("strip(501)");
    let n = truss.num_coords();
    let strict = truss_model::RESIDUAL_TOL * (n as f64 / 36.0).sqrt();
    let mut rng = seeded(11);
    for k in 0..2 {
        let x = truss.nominal_pose()
            + DVector::from_fn(n, |_, _| 0.01 * k as f64 * rng.gen_range(-1.0..=1.0));
        let reference = reference(&truss, &x);
        let sparse = spectrum(&truss, &x, SpectrumMethod::Sparse);
        assert_eq!(sparse.method(), SpectrumMethod::Sparse);
        let r = truss.rigidity_matrix(&x).expect("R");
        for j in 0..sparse.sigma.len() {
            let rel = relative(sparse.sigma[j], reference.sigma[j]);
            assert!(
                rel <= REL,
                "pose {k} σ_{j}: {} vs {} ({rel:.1e})",
                sparse.sigma[j],
                reference.sigma[j]
            );
            let residual = (r.tr_mul(&sparse.u[j]) - &sparse.v[j] * sparse.sigma[j]).norm();
            assert!(
                residual <= truss_model::STALL_FACTOR * strict,
                "pose {k} pair {j}: residual {residual:.1e}"
            );
        }
        let tol = truss_model::SPARSE_CLUSTER_TOL;
        assert_eq!(sparse.cluster(tol), reference.cluster(tol), "pose {k}");
    }
}
