//! The block-diagonal roller pseudoinverse (truss_model::RollerBlocks) against the dense
//! Moore–Penrose pseudoinverse of Bᵀ computed independently (nalgebra's SVD of the whole
//! matrix), on every preset and generator: the matrix itself, its action on vectors and on
//! R(x), and inverse kinematics. The tolerance is 1e-12 relative: both sides are exact up to
//! the rounding of an SVD of a ±1 matrix whose nonzero singular values are O(1) (√2 … 3), so
//! the agreement is a few ulps times the block size.

mod common;

use common::{all_trusses, random_pose, seeded};
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use truss_model::{generators, Truss};

type TestResult = Result<(), Box<dyn std::error::Error>>;

const REL: f64 = 1e-12;

fn trusses() -> Result<Vec<Truss>, Box<dyn std::error::Error>> {
    let mut all = all_trusses();
    // The larger members of each family too (the sparse-path sizes).
    all.push(generators::strip(101)?);
    all.push(generators::lattice(6)?);
    all.push(generators::octahedron_chain(8)?);
    Ok(all)
}

fn dense_pinv(t: &Truss) -> Result<DMatrix<f64>, Box<dyn std::error::Error>> {
    Ok(t.roller_matrix().clone().pseudo_inverse(1e-12)?)
}

fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).norm() / b.norm().max(f64::MIN_POSITIVE)
}

#[test]
fn blocks_equal_the_dense_pseudoinverse() -> TestResult {
    let mut worst: f64 = 0.0;
    for t in trusses()? {
        let dense = dense_pinv(&t)?;
        let blocks = t.roller_blocks().to_dense();
        let e = rel(&blocks, &dense);
        worst = worst.max(e);
        assert!(e <= REL, "{}: relative difference {e:.2e}", t.name());
        assert_eq!(t.roller_matrix_pinv(), &blocks, "{}", t.name());
        // One block per tube with a roller, each no larger than a tube.
        let (edges, rollers) = t.roller_blocks().largest_block();
        assert!(
            edges <= 3 && rollers <= 3,
            "{}: block {edges}×{rollers}",
            t.name()
        );
        assert!(t.roller_blocks().num_blocks() <= t.num_triangles());
        // Moore–Penrose: Bᵀ (Bᵀ)⁺ Bᵀ = Bᵀ, measured on the block form itself.
        let bt = t.roller_matrix();
        let e = rel(&(bt * &blocks * bt), bt);
        assert!(e <= REL, "{}: Bᵀ(Bᵀ)⁺Bᵀ off by {e:.2e}", t.name());
    }
    println!("worst relative difference from the dense pseudoinverse: {worst:.2e}");
    Ok(())
}

#[test]
fn block_products_equal_dense_products() -> TestResult {
    let mut rng = seeded(14);
    for t in trusses()? {
        let dense = dense_pinv(&t)?;
        for _ in 0..3 {
            let v = DVector::from_fn(t.num_edges(), |_, _| rng.gen_range(-1.0..1.0));
            let want = &dense * &v;
            let got = t.roller_pinv_apply(&v)?;
            let e = (&got - &want).norm() / want.norm().max(f64::MIN_POSITIVE);
            assert!(e <= REL, "{}: (Bᵀ)⁺v off by {e:.2e}", t.name());

            let x = random_pose(&t, &mut rng, 0.02);
            let r = t.rigidity_matrix(&x)?;
            let e = rel(&t.roller_pinv_times(&r)?, &(&dense * &r));
            assert!(e <= REL, "{}: (Bᵀ)⁺R off by {e:.2e}", t.name());
            let e = rel(&t.inverse_kinematics_matrix(&x)?, &(&dense * &r));
            assert!(e <= REL, "{}: IK matrix off by {e:.2e}", t.name());

            let xdot = DVector::from_fn(t.num_coords(), |_, _| rng.gen_range(-0.1..0.1));
            let want = &dense * (&r * &xdot);
            let got = t.inverse_kinematics(&x, &xdot)?;
            let e = (&got - &want).norm() / want.norm().max(f64::MIN_POSITIVE);
            assert!(e <= REL, "{}: ḋ off by {e:.2e}", t.name());
        }
    }
    Ok(())
}

#[test]
fn wrong_sizes_are_typed_errors() -> TestResult {
    let t = truss_model::testbed_2d();
    let e = t
        .roller_pinv_apply(&DVector::zeros(t.num_edges() + 1))
        .err()
        .ok_or("accepted")?;
    assert!(e.to_string().contains("expected"), "{e}");
    let e = t
        .roller_pinv_times(&DMatrix::zeros(t.num_edges() - 1, 2))
        .err()
        .ok_or("accepted")?;
    assert!(!e.to_string().contains('\n'), "{e}");
    Ok(())
}
