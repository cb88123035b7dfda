//! `Truss::realise_into` (the allocation-free realisation) against a reference Newton written
//! here with the allocating public API and nalgebra's LU, i.e. the realisation as it was before
//! `realise_into` existed: the poses must be equal bit for bit, with a fresh scratch and with
//! one reused across targets and trusses. Also the other `_into` variants against their
//! allocating counterparts.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use truss_model::{named, ModelError, RealiseOptions, RealiseScratch, RigiditySpectrum, Truss};

mod common;
use common::seeded;

/// The reference: realise_with as written with nalgebra's LU and freshly allocated vectors.
fn reference_realise(
    t: &Truss,
    lengths: &DVector<f64>,
    start: &DVector<f64>,
    opts: &RealiseOptions,
) -> Option<DVector<f64>> {
    let l_start = t.edge_lengths(start).ok()?;
    let mut x = start.clone();
    let (mut s, mut step, mut halvings) = (0.0f64, 1.0f64, 0);
    while s < 1.0 {
        let next = (s + step).min(1.0);
        let goal = &l_start + (lengths - &l_start) * next;
        match reference_newton(t, &goal, &x, start, opts) {
            Some(y) => {
                x = y;
                s = next;
                step = (step * 2.0).min(1.0 - s).max(f64::EPSILON);
            }
            None => {
                halvings += 1;
                if halvings > opts.max_halvings {
                    return None;
                }
                step *= 0.5;
            }
        }
    }
    Some(x)
}

fn reference_newton(
    t: &Truss,
    goal: &DVector<f64>,
    x0: &DVector<f64>,
    anchor: &DVector<f64>,
    opts: &RealiseOptions,
) -> Option<DVector<f64>> {
    assert!(
        !t.uses_sparse(),
        "the reference covers the dense paths only"
    );
    let n = t.num_coords();
    let m = t.num_edges();
    let mut x = x0.clone();
    let mut branch: Option<f64> = None;
    for _ in 0..=opts.max_iter {
        let l = t.edge_lengths(&x).ok()?;
        let mut f = DVector::zeros(m + t.fixed().len());
        f.rows_mut(0, m).copy_from(&(&l - goal));
        for (k, fc) in t.fixed().iter().enumerate() {
            let i = t.coord(fc.vertex, fc.axis);
            f[m + k] = x[i] - anchor[i];
        }
        if f.amax() < opts.tol {
            if let Some(s0) = branch {
                let r = t.rigidity_matrix(&x).ok()?;
                if t.constraint_matrix(&r).lu().determinant().signum() != s0 {
                    return None;
                }
            }
            return Some(x);
        }
        let r = t.rigidity_matrix(&x).ok()?;
        let k = t.constraint_matrix(&r);
        let dx = if k.nrows() == n {
            let lu = k.lu();
            let sign = lu.determinant().signum();
            if *branch.get_or_insert(sign) != sign {
                return None;
            }
            lu.solve(&f)?
        } else {
            k.svd(true, true).solve(&f, 1e-12).ok()?
        };
        if !dx.iter().all(|v| v.is_finite()) {
            return None;
        }
        x -= dx;
    }
    None
}

fn bits(v: &DVector<f64>) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Target lengths L₀ + Bᵀ d for random roller displacements d within ±`amp` (m).
fn target(t: &Truss, rng: &mut impl Rng, amp: f64) -> DVector<f64> {
    let d = DVector::from_fn(t.num_rollers(), |_, _| rng.gen_range(-amp..=amp));
    t.nominal_lengths() + t.roller_matrix() * d
}

#[test]
fn realise_into_equals_the_reference_bit_for_bit() {
    let mut rng = seeded(1415);
    let mut shared = RealiseScratch::default();
    let mut shared_out = DVector::zeros(0);
    let opts = RealiseOptions::default();
    let mut converged = 0;
    let mut failed = 0;
    // strip-11 takes the sparse paths (unchanged; the reference covers the dense ones): there
    // realise_into is compared with realise_with and a reused scratch with a fresh one only.
    for name in ["testbed-2d", "octahedron-3d", "strip-7", "strip-11"] {
        let t = named(name).expect("preset");
        let dense = !t.uses_sparse();
        for case in 0..40 {
            // Starts near and away from the nominal pose; small, medium and large targets
            // (the large ones exercise the continuation's halvings and its failures).
            let start = common::random_pose(&t, &mut rng, if case % 2 == 0 { 0.0 } else { 0.01 });
            let amp = [0.005, 0.03, 0.1, 0.3][case % 4];
            let lengths = target(&t, &mut rng, amp);
            let wrapper = t.realise_with(&lengths, &start, &opts);
            let reference = if dense {
                reference_realise(&t, &lengths, &start, &opts)
            } else {
                wrapper.as_ref().ok().cloned()
            };
            let mut fresh = DVector::zeros(0);
            let got = t.realise_into(
                &lengths,
                &start,
                &opts,
                &mut fresh,
                &mut RealiseScratch::default(),
            );
            let got_shared = t.realise_into(&lengths, &start, &opts, &mut shared_out, &mut shared);
            match (reference, got, got_shared, wrapper) {
                (Some(x), Ok(()), Ok(()), Ok(w)) => {
                    assert_eq!(bits(&x), bits(&fresh), "{name} case {case}: fresh scratch");
                    assert_eq!(bits(&x), bits(&shared_out), "{name} case {case}: reused");
                    assert_eq!(bits(&x), bits(&w), "{name} case {case}: realise_with");
                    converged += 1;
                }
                (None, Err(a), Err(b), Err(c)) => {
                    let check_target_error = t.check_pose(&start).is_err()
                        || matches!(a, ModelError::NoRealisation { .. });
                    assert!(check_target_error, "{name} case {case}: {a}");
                    assert_eq!(a.to_string(), b.to_string());
                    assert_eq!(a.to_string(), c.to_string());
                    failed += 1;
                }
                (r, a, b, c) => panic!(
                    "{name} case {case}: reference {:?}, into {:?}, reused {:?}, wrapper {:?}",
                    r.is_some(),
                    a,
                    b,
                    c.map(|_| ())
                ),
            }
        }
    }
    assert!(converged >= 60, "converged {converged}, failed {failed}");
}

#[test]
fn realise_least_squares_into_equals_realise_least_squares() {
    let mut rng = seeded(77);
    let mut scratch = RealiseScratch::default();
    let mut out = DVector::zeros(0);
    for name in ["testbed-2d", "octahedron-3d", "lattice-3"] {
        let t = named(name).expect("preset");
        for _ in 0..6 {
            let lengths = target(&t, &mut rng, 0.01);
            let start = t.nominal_pose().clone();
            let a = t.realise_least_squares(&lengths, &start).expect("realised");
            t.realise_least_squares_into(&lengths, &start, &mut out, &mut scratch)
                .expect("realised");
            assert_eq!(bits(&a), bits(&out), "{name}");
        }
    }
}

#[test]
fn into_variants_equal_their_allocating_counterparts() {
    let mut rng = seeded(3);
    for name in ["testbed-2d", "octahedron-3d", "strip-11", "lattice-3"] {
        let t = named(name).expect("preset");
        let (mut l, mut r, mut k, mut p) = (
            DVector::zeros(0),
            DMatrix::zeros(t.num_edges(), t.num_coords()),
            DMatrix::zeros(0, 0),
            DVector::zeros(0),
        );
        let (mut units, mut cols, mut pr, mut prr) = (
            Vec::new(),
            Vec::new(),
            DMatrix::zeros(0, 0),
            DMatrix::zeros(1, 1),
        );
        let mut spectrum = RigiditySpectrum::new(&t, t.nominal_pose()).expect("spectrum");
        for _ in 0..5 {
            let x = common::random_pose(&t, &mut rng, 0.02);
            let y = common::random_pose(&t, &mut rng, 0.02);
            t.edge_lengths_into(&x, &mut l).expect("lengths");
            assert_eq!(bits(&l), bits(&t.edge_lengths(&x).expect("lengths")));
            t.rigidity_matrix_into(&x, &mut r).expect("R");
            let r0 = t.rigidity_matrix(&x).expect("R");
            t.constraint_matrix_into(&r, &mut k).expect("K");
            assert_eq!(k, t.constraint_matrix(&r0));
            t.target_position_into(&x, &mut p).expect("target");
            assert_eq!(p, t.target_position(&x));
            t.unit_edge_vectors_into(&x, &mut units).expect("units");
            assert_eq!(units, t.unit_edge_vectors(&x).expect("units"));
            let b = t
                .rigidity_difference_bound_with(&x, &y, &mut cols)
                .expect("bound");
            assert_eq!(
                b.to_bits(),
                t.rigidity_difference_bound(&x, &y)
                    .expect("bound")
                    .to_bits()
            );
            t.roller_pinv_times_into(&r, &mut pr).expect("pinv");
            assert_eq!(pr, t.roller_pinv_times(&r0).expect("pinv"));
            t.roller_pinv_times_rigidity_into(&r, &mut prr)
                .expect("pinv");
            assert_eq!(prr, t.roller_pinv_times_rigidity(&r0).expect("pinv"));
            spectrum
                .recompute_from_matrix(&t, &x, &r)
                .expect("spectrum");
            let fresh = RigiditySpectrum::from_matrix(&t, &x, r0).expect("spectrum");
            assert_eq!(bits(&spectrum.sigma), bits(&fresh.sigma), "{name}");
            assert_eq!(spectrum.u, fresh.u);
            assert_eq!(spectrum.v, fresh.v);
            assert_eq!(bits(&spectrum.gradient(&t)), bits(&fresh.gradient(&t)));
        }
        assert!(t
            .constraint_matrix_into(&DMatrix::zeros(2, 1), &mut k)
            .is_err());
        assert!(t.target_position_into(&DVector::zeros(1), &mut p).is_err());
    }
}
