//! Heap allocations of the allocation-free (`_into`) kinematics and of `Truss::realise_into`
//! after one warm-up call (issue 14, item 4), counted with `stats_alloc` around the system
//! allocator. One test function: the counter is global to the binary, and tests in one binary
//! run on parallel threads.

use std::alloc::System;

use nalgebra::{DMatrix, DVector, SVD};
use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use truss_model::{named, DenseSvd, RealiseOptions, RealiseScratch, RigiditySpectrum, Truss};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Allocation calls (allocations + reallocations) made by `f`.
fn count<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let region = Region::new(GLOBAL);
    let value = f();
    let stats = region.change();
    (stats.allocations + stats.reallocations, value)
}

/// Target lengths a small roller step from the nominal ones.
fn small_step(t: &Truss) -> DVector<f64> {
    let d = DVector::from_fn(t.num_rollers(), |i, _| 2e-3 * ((i + 1) as f64).sin());
    t.nominal_lengths() + t.roller_matrix() * d
}

#[test]
fn into_variants_do_not_allocate_after_warm_up() {
    let mut report = Vec::new();
    for name in ["testbed-2d", "octahedron-3d"] {
        let t = named(name).expect("preset");
        let x0 = t.nominal_pose().clone();
        let lengths = small_step(&t);
        let opts = RealiseOptions::default();

        // realise_into: warm-up, then a second call (and one from another start).
        let mut scratch = RealiseScratch::default();
        let mut out = DVector::zeros(0);
        t.realise_into(&lengths, &x0, &opts, &mut out, &mut scratch)
            .expect("warm-up realisation");
        let (n, res) = count(|| t.realise_into(&lengths, &x0, &opts, &mut out, &mut scratch));
        res.expect("realisation");
        assert_eq!(n, 0, "{name}: realise_into allocated {n} times");
        let x = out.clone();
        let lengths2 = small_step(&t) * 1.0005;
        let (n, res) = count(|| t.realise_into(&lengths2, &x, &opts, &mut out, &mut scratch));
        res.expect("realisation");
        assert_eq!(
            n, 0,
            "{name}: realise_into (second target) allocated {n} times"
        );
        let (wrapper, res) = count(|| t.realise_with(&lengths, &x0, &opts));
        res.expect("realisation");
        report.push(format!("{name}: realise_into 0, realise_with {wrapper}"));

        let (n, res) =
            count(|| t.realise_least_squares_into(&lengths, &x0, &mut out, &mut scratch));
        res.expect("realisation");
        assert_eq!(
            n, 0,
            "{name}: realise_least_squares_into allocated {n} times"
        );

        // The kinematics.
        let mut l = DVector::zeros(0);
        t.edge_lengths_into(&x, &mut l).expect("warm-up");
        let (n, res) = count(|| t.edge_lengths_into(&x, &mut l));
        res.expect("lengths");
        assert_eq!(n, 0, "{name}: edge_lengths_into");

        let mut r = DMatrix::zeros(t.num_edges(), t.num_coords());
        let (n, res) = count(|| t.rigidity_matrix_into(&x, &mut r));
        res.expect("R");
        assert_eq!(n, 0, "{name}: rigidity_matrix_into");

        let mut k = DMatrix::zeros(0, 0);
        t.constraint_matrix_into(&r, &mut k).expect("warm-up");
        let (n, res) = count(|| t.constraint_matrix_into(&r, &mut k));
        res.expect("K");
        assert_eq!(n, 0, "{name}: constraint_matrix_into");

        let mut pr = DMatrix::zeros(0, 0);
        t.roller_pinv_times_into(&r, &mut pr).expect("warm-up");
        let (n, res) = count(|| t.roller_pinv_times_into(&r, &mut pr));
        res.expect("pinv");
        assert_eq!(n, 0, "{name}: roller_pinv_times_into");

        let mut prr = DMatrix::zeros(0, 0);
        t.roller_pinv_times_rigidity_into(&r, &mut prr)
            .expect("warm-up");
        let (n, res) = count(|| t.roller_pinv_times_rigidity_into(&r, &mut prr));
        res.expect("pinv");
        assert_eq!(n, 0, "{name}: roller_pinv_times_rigidity_into");

        let mut p = DVector::zeros(0);
        t.target_position_into(&x, &mut p).expect("warm-up");
        let (n, res) = count(|| t.target_position_into(&x, &mut p));
        res.expect("target");
        assert_eq!(n, 0, "{name}: target_position_into");

        let mut units = Vec::new();
        t.unit_edge_vectors_into(&x, &mut units).expect("warm-up");
        let (n, res) = count(|| t.unit_edge_vectors_into(&x, &mut units));
        res.expect("units");
        assert_eq!(n, 0, "{name}: unit_edge_vectors_into");

        let mut columns = Vec::new();
        t.rigidity_difference_bound_with(&x0, &x, &mut columns)
            .expect("warm-up");
        let (n, res) = count(|| t.rigidity_difference_bound_with(&x0, &x, &mut columns));
        res.expect("bound");
        assert_eq!(n, 0, "{name}: rigidity_difference_bound_with");

        // The spectrum: recompute_from_matrix(&r) makes no allocation after warm-up (it was
        // nalgebra's SVD's 12 and the clone of R); the DenseSvd alone neither, at R's shape and
        // its transpose's (tall) and at a square one.
        let (svd_allocs, svd) = count(|| SVD::new(r.clone(), true, true));
        drop(svd);
        let mut spectrum = RigiditySpectrum::from_matrix(&t, &x0, r.clone()).expect("spectrum");
        spectrum
            .recompute_from_matrix(&t, &x0, &r)
            .expect("warm-up spectrum");
        let (n, res) = count(|| spectrum.recompute_from_matrix(&t, &x, &r));
        res.expect("spectrum");
        assert_eq!(n, 0, "{name}: recompute_from_matrix allocated {n} times");
        let fresh = RigiditySpectrum::from_matrix(&t, &x, r.clone()).expect("spectrum");
        assert_eq!(
            spectrum
                .sigma
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
            fresh.sigma.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            "{name}: recomputed spectrum"
        );
        let (fresh_allocs, res) = count(|| RigiditySpectrum::from_matrix(&t, &x, r.clone()));
        res.expect("spectrum");
        let mut dense = DenseSvd::default();
        let rt = r.transpose();
        let square = DMatrix::from_fn(r.nrows(), r.nrows(), |i, j| r[(i, j)]);
        for (shape, m) in [("R", &r), ("R^T", &rt), ("square", &square)] {
            dense.compute(m).expect("warm-up svd");
            let (n, res) = count(|| dense.compute(m));
            res.expect("svd");
            assert_eq!(
                n, 0,
                "{name}: DenseSvd::compute({shape}) allocated {n} times"
            );
        }
        report.push(format!(
            "{name}: SVD::new(r.clone()) {svd_allocs}, recompute_from_matrix(&r) {n}, \
             from_matrix(r.clone()) {fresh_allocs}"
        ));
    }
    println!("{}", report.join("\n"));
}
