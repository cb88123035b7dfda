//! `DenseSvd` against nalgebra 0.34's `SVD::new(m.clone(), true, true)`, bit for bit: random
//! matrices of every shape from 1 × 1 to 20 × 30 (tall, wide, square), rank-deficient ones
//! (low-rank products, repeated rows and columns, zero rows and columns, all zeros), matrices
//! with repeated singular values (orthogonal × equal diagonal × orthogonal), small-integer
//! matrices (exact ties and cancellations), extreme scales, and rigidity matrices of the
//! presets and generators at random poses near nominal. One workspace is reused across all of
//! them, so reuse at changing shapes is exercised.

mod common;

use nalgebra::{DMatrix, SVD};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use truss_model::{named, DenseSvd, DenseSvdError};

fn bits(m: &DMatrix<f64>) -> Vec<u64> {
    m.iter().map(|v| v.to_bits()).collect()
}

fn check(svd: &mut DenseSvd, m: &DMatrix<f64>, what: &str) {
    let reference = SVD::new(m.clone(), true, true);
    svd.compute(m).expect("dense svd");
    let sv_ref: Vec<u64> = reference
        .singular_values
        .iter()
        .map(|v| v.to_bits())
        .collect();
    let sv: Vec<u64> = svd.singular_values().iter().map(|v| v.to_bits()).collect();
    assert_eq!(sv, sv_ref, "{what}: singular values of {m}");
    let u = reference.u.expect("u");
    let v_t = reference.v_t.expect("v_t");
    assert_eq!(svd.u().shape(), u.shape(), "{what}: U shape");
    assert_eq!(svd.v_t().shape(), v_t.shape(), "{what}: V_t shape");
    assert_eq!(bits(svd.u()), bits(&u), "{what}: U of {m}");
    assert_eq!(bits(svd.v_t()), bits(&v_t), "{what}: V_t of {m}");
}

fn random_matrix(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| rng.gen_range(-1.0..=1.0))
}

/// A random orthogonal n × n matrix (Q of a random matrix's QR).
fn random_orthogonal(rng: &mut ChaCha8Rng, n: usize) -> DMatrix<f64> {
    random_matrix(rng, n, n).qr().q()
}

fn random_shape(rng: &mut ChaCha8Rng) -> (usize, usize) {
    (rng.gen_range(1..=20), rng.gen_range(1..=30))
}

#[test]
fn dense_svd_matches_nalgebra_bit_for_bit() {
    let mut rng = common::seeded(0x5bd_2026);
    let mut svd = DenseSvd::default();
    let mut count = 0;

    // Every shape once, plain random.
    for r in 1..=20 {
        for c in 1..=30 {
            let m = random_matrix(&mut rng, r, c);
            check(&mut svd, &m, "random (all shapes)");
            count += 1;
        }
    }

    for case in 0..1200 {
        let (r, c) = random_shape(&mut rng);
        let kind = case % 8;
        let m = match kind {
            // Plain random, random scale.
            0 => random_matrix(&mut rng, r, c) * 10f64.powi(rng.gen_range(-8..=8)),
            // Low rank: (r × k)(k × c).
            1 => {
                let k = rng.gen_range(1..=r.min(c));
                random_matrix(&mut rng, r, k) * random_matrix(&mut rng, k, c)
            }
            // Repeated rows and columns.
            2 => {
                let mut m = random_matrix(&mut rng, r, c);
                for _ in 0..rng.gen_range(1..=3) {
                    let (a, b) = (rng.gen_range(0..r), rng.gen_range(0..r));
                    let row = m.row(a).clone_owned();
                    m.set_row(b, &row);
                    let (a, b) = (rng.gen_range(0..c), rng.gen_range(0..c));
                    let col = m.column(a).clone_owned();
                    m.set_column(b, &col);
                }
                m
            }
            // Zero rows and columns.
            3 => {
                let mut m = random_matrix(&mut rng, r, c);
                for _ in 0..rng.gen_range(1..=3) {
                    let i = rng.gen_range(0..r);
                    m.row_mut(i).fill(0.0);
                    if rng.gen_bool(0.5) {
                        let j = rng.gen_range(0..c);
                        m.column_mut(j).fill(0.0);
                    }
                }
                m
            }
            // Repeated singular values: Q1 · diag(equal blocks) · Q2ᵀ.
            4 => {
                let d = r.min(c);
                let q1 = random_orthogonal(&mut rng, r);
                let q2 = random_orthogonal(&mut rng, c);
                let levels = [1.0, 0.5, 2.0, 0.0];
                let mut s = DMatrix::zeros(r, c);
                let mut level = levels[rng.gen_range(0..levels.len())];
                for i in 0..d {
                    if rng.gen_bool(0.3) {
                        level = levels[rng.gen_range(0..levels.len())];
                    }
                    s[(i, i)] = level;
                }
                q1 * s * q2.transpose()
            }
            // Small integers: exact zeros, ties, cancellations.
            5 => DMatrix::from_fn(r, c, |_, _| rng.gen_range(-2i32..=2) as f64),
            // Identity-like and diagonal (already bidiagonal; zero axes).
            6 => {
                let mut m = DMatrix::zeros(r, c);
                for i in 0..r.min(c) {
                    m[(i, i)] = if rng.gen_bool(0.5) { 1.0 } else { -(i as f64) };
                }
                if rng.gen_bool(0.3) {
                    m.fill(0.0);
                }
                m
            }
            // Sparse random (most entries zero).
            _ => DMatrix::from_fn(r, c, |_, _| {
                if rng.gen_bool(0.2) {
                    rng.gen_range(-1.0..=1.0)
                } else {
                    0.0
                }
            }),
        };
        check(&mut svd, &m, &format!("kind {kind}"));
        count += 1;
    }

    // Rigidity matrices at random poses near nominal (and at nominal: repeated σ).
    for name in ["testbed-2d", "octahedron-3d", "lattice-3", "strip-7"] {
        let t = named(name).expect("truss");
        let r0 = t.rigidity_matrix(t.nominal_pose()).expect("R");
        check(&mut svd, &r0, name);
        check(&mut svd, &r0.transpose(), name);
        count += 2;
        for _ in 0..60 {
            let x = common::random_pose(&t, &mut rng, common::POSE_PERTURBATION);
            let r = t.rigidity_matrix(&x).expect("R");
            check(&mut svd, &r, name);
            count += 1;
        }
    }
    assert!(count >= 2000, "{count} matrices");
    println!("{count} matrices bit for bit");
}

#[test]
fn dense_svd_fails_where_nalgebra_panics() {
    let mut svd = DenseSvd::default();
    assert_eq!(
        svd.compute(&DMatrix::zeros(0, 3)),
        Err(DenseSvdError::Empty)
    );
    assert_eq!(
        svd.compute(&DMatrix::zeros(3, 0)),
        Err(DenseSvdError::Empty)
    );
    // Non-finite entries: with one singular value nalgebra returns a NaN (matched bit for
    // bit); with two or more it hangs or panics, and DenseSvd returns an error.
    for &bad in &[f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for &(r, c) in &[(1usize, 1usize), (1, 5), (5, 1)] {
            for pos in 0..r * c {
                let mut m = DMatrix::from_fn(r, c, |i, j| (i + 2 * j) as f64 - 1.5);
                m.as_mut_slice()[pos] = bad;
                check(&mut svd, &m, "non-finite, one value");
            }
        }
        for &(r, c) in &[(2usize, 2usize), (3, 3), (9, 12), (12, 9)] {
            let mut m = DMatrix::from_fn(r, c, |i, j| (i + 2 * j) as f64 - 1.5);
            m[(r - 1, 0)] = bad;
            assert_eq!(
                svd.compute(&m),
                Err(DenseSvdError::NonFinite),
                "{r}x{c} {bad}"
            );
        }
    }
    // Still usable afterwards.
    let m = DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    check(&mut svd, &m, "after an error");
}
