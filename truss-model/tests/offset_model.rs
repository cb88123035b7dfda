//! The offset model (docs/conventions.md §1): tube corners inset by r along each corner's interior bisector.
//! ℓ = f(L; r) maps joint-to-joint side lengths to tube side lengths, triangle by triangle;
//! J_r = [R; A_fixed]⁻¹ [(∂f/∂L)⁻¹ Bᵀ; 0]. Checked here: r = 0 is the simplified model, ∂f/∂L
//! and J_r against differences, f⁻¹ ∘ f = id, and infeasible insets are typed errors.

mod common;

use common::{random_pose, random_unit, seeded, unit, POSE_PERTURBATION};
use nalgebra::DVector;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use truss_model::{generators, octahedron_3d, testbed_2d, ModelError, Truss};

/// Minimally rigid trusses (J_r exact; the over-braced lattice's J is least squares, see
/// identities.rs).
fn trusses() -> Vec<Truss> {
    vec![
        testbed_2d(),
        octahedron_3d(),
        generators::strip(7).expect("strip(7)"),
        generators::octahedron_chain(2).expect("octahedron_chain(2)"),
    ]
}

/// Joint side lengths of random triangles: every side uniform in [0.7, 1.3] m, so the
/// triangle inequality holds with a margin of at least 0.1 m and every corner angle lies in
/// [31°, 136°] (the half-angle functions of f stay smooth).
fn random_triangle_lengths(truss: &Truss, rng: &mut ChaCha8Rng) -> DVector<f64> {
    DVector::from_fn(truss.num_edges(), |_, _| rng.gen_range(0.7..=1.3))
}

fn random_inset(rng: &mut ChaCha8Rng) -> f64 {
    rng.gen_range(0.01..=0.08)
}

/// r = 0: the tube is the joint triangle and J_r = J (to 1e-12, rounding only).
#[test]
fn zero_inset_is_the_simplified_model() {
    for (t, truss) in trusses().iter().enumerate() {
        let mut rng = seeded(500 + t as u64);
        for _ in 0..3 {
            let x = random_pose(truss, &mut rng, POSE_PERTURBATION);
            let lengths = truss.edge_lengths(&x).expect("L");
            let (tubes, dfdl) = truss
                .tube_lengths_and_jacobian(&lengths, 0.0)
                .expect("f(L; 0)");
            assert!((&tubes - &lengths).amax() < 1e-12, "{}", truss.name());
            let identity = nalgebra::DMatrix::identity(truss.num_edges(), truss.num_edges());
            assert!((dfdl - identity).amax() < 1e-12, "{}", truss.name());
            let j = truss.jacobian(&x).expect("J").matrix;
            let jr = truss.offset_jacobian(&x, 0.0).expect("J_r").matrix;
            assert!((jr - j).amax() < 1e-12, "{}", truss.name());
        }
    }
}

/// The equilateral unit triangle has a closed form: every tube side is 1 − √3 r.
#[test]
fn equilateral_tube_sides_have_the_closed_form() {
    let truss = testbed_2d();
    for r in [0.01, 0.05, 0.2, 0.5] {
        let tubes = truss.tube_lengths(truss.nominal_lengths(), r).expect("f");
        let expected = 1.0 - 3f64.sqrt() * r;
        assert!(
            tubes.iter().all(|l| (l - expected).abs() < 1e-12),
            "r = {r}: {tubes}"
        );
    }
}

/// ∂f/∂L against central differences at random triangles and r ∈ [0.01, 0.08]. f is built
/// from half-angle cosines and sines of corners in [31°, 136°]; its third derivatives are
/// O(r/L²) ≲ 1, so the truncation is ≤ h²/6 ≈ 2e-13 and the rounding ε ℓ/h ≈ 2e-10 at
/// h = 1e-6. Tolerance 1e-7. The differences also confirm the block-diagonal structure.
#[test]
fn tube_length_jacobian_matches_central_differences() {
    let h = 1e-6;
    for (t, truss) in trusses().iter().enumerate() {
        let mut rng = seeded(600 + t as u64);
        for _ in 0..8 {
            let lengths = random_triangle_lengths(truss, &mut rng);
            let r = random_inset(&mut rng);
            let (_, dfdl) = truss.tube_lengths_and_jacobian(&lengths, r).expect("f");
            let f = |l: &DVector<f64>| truss.tube_lengths(l, r).expect("f");
            for k in 0..truss.num_edges() {
                let e = unit(truss.num_edges(), k);
                let fd = common::central_difference_vector(f, &lengths, &e, h);
                let err = (dfdl.column(k) - &fd).amax();
                assert!(
                    err < 1e-7,
                    "{} r = {r}: column {k} of ∂f/∂L off by {err:.3e}",
                    truss.name()
                );
            }
            // With r > 0 the tube sides do depend on the other two sides (not a tautology).
            assert!(dfdl[(0, 1)].abs() > 1e-4, "{}: no coupling", truss.name());
        }
    }
}

/// joint_lengths_from_tubes inverts tube_lengths both ways. Newton stops at a residual below
/// 1e-13 m and ∂f/∂L ≈ I (‖(∂f/∂L)⁻¹‖ ≤ 2 here), so the round trip is exact to ≈ 2e-13;
/// tolerance 1e-10.
#[test]
fn joint_lengths_from_tubes_inverts_tube_lengths() {
    for (t, truss) in trusses().iter().enumerate() {
        let mut rng = seeded(700 + t as u64);
        for _ in 0..16 {
            let lengths = random_triangle_lengths(truss, &mut rng);
            let r = random_inset(&mut rng);
            let tubes = truss.tube_lengths(&lengths, r).expect("f");
            let back = truss.joint_lengths_from_tubes(&tubes, r).expect("f⁻¹");
            assert!(
                (&back - &lengths).amax() < 1e-10,
                "{} r = {r}",
                truss.name()
            );
            // Tube triangles as the input: f(f⁻¹(ℓ)) = ℓ.
            let tubes = random_triangle_lengths(truss, &mut rng);
            let joints = truss.joint_lengths_from_tubes(&tubes, r).expect("f⁻¹");
            let again = truss.tube_lengths(&joints, r).expect("f");
            assert!((&again - &tubes).amax() < 1e-10, "{} r = {r}", truss.name());
            // An inset makes the joint triangle strictly larger than the tube triangle.
            assert!(joints.iter().zip(tubes.iter()).all(|(l, ell)| l > ell));
        }
    }
}

/// J_r against the model it claims to linearise: rollers move by ±h δd, the tube lengths by
/// ±h Bᵀ δd, joint lengths follow from f⁻¹, and their central difference must equal R J_r δd
/// (and J_r must move no fixed coordinate). Step: the inversion carries Newton's stopping
/// error τ ≈ 1e-13 m, which a difference amplifies by 1/h, and the truncation is
/// h²/6 · |(f⁻¹)'''| with |(f⁻¹)'''| ≲ 1 (measured ≈ 0.2); h = 1e-4 gives ≈ 1e-9 + 2e-9.
/// Tolerance 1e-7.
#[test]
fn offset_jacobian_matches_differences_through_the_inverse_map() {
    let h = 1e-4;
    for (t, truss) in trusses().iter().enumerate() {
        let mut rng = seeded(800 + t as u64);
        for pose in 0..3 {
            let x = if pose == 0 {
                truss.nominal_pose().clone()
            } else {
                random_pose(truss, &mut rng, POSE_PERTURBATION)
            };
            let r = random_inset(&mut rng);
            let jr = truss.offset_jacobian(&x, r).expect("J_r").matrix;
            let rm = truss.rigidity_matrix(&x).expect("R");
            assert!(
                (truss.fixed_matrix() * &jr).amax() < 1e-12,
                "{}",
                truss.name()
            );
            let tubes = truss
                .tube_lengths(&truss.edge_lengths(&x).expect("L"), r)
                .expect("ℓ");
            for _ in 0..4 {
                let dd = random_unit(truss.num_rollers(), &mut rng);
                let dl = truss.roller_matrix() * &dd;
                let plus = truss
                    .joint_lengths_from_tubes(&(&tubes + &dl * h), r)
                    .expect("f⁻¹(ℓ + h Bᵀδd)");
                let minus = truss
                    .joint_lengths_from_tubes(&(&tubes - &dl * h), r)
                    .expect("f⁻¹(ℓ − h Bᵀδd)");
                let fd = (plus - minus) / (2.0 * h);
                let predicted = &rm * (&jr * &dd);
                let err = (&predicted - &fd).amax();
                assert!(
                    err < 1e-7,
                    "{} r = {r}: R J_r δd differs from the inverse map by {err:.3e}",
                    truss.name()
                );
                // The offset matters: the simplified model would predict Bᵀδd (measured ≈ 0.3 r away).
                assert!((&dl - &fd).amax() > 0.02 * r, "{}", truss.name());
            }
        }
    }
}

/// An inset larger than a triangle allows is a typed error naming the triangle, not a panic;
/// the boundary for a unit equilateral triangle is r = 1/√3 (the inset corners meet).
#[test]
fn infeasible_inset_is_a_typed_error() {
    let truss = testbed_2d();
    let x = truss.nominal_pose();
    let lengths = truss.nominal_lengths();
    let boundary = 1.0 / 3f64.sqrt();
    assert!(truss.tube_lengths(lengths, boundary - 1e-3).is_ok());
    let r = boundary + 1e-3;
    let expected = ModelError::OffsetInfeasible { triangle: 1, r };
    assert_eq!(truss.tube_lengths(lengths, r), Err(expected.clone()));
    assert_eq!(
        truss.tube_lengths_and_jacobian(lengths, r).map(|_| ()),
        Err(expected.clone())
    );
    assert_eq!(truss.offset_jacobian(x, r).map(|_| ()), Err(expected));

    // Only triangle T2 is small (side 0.3 m, boundary 0.3/√3 ≈ 0.173 m): the error names it.
    let mut small = lengths.clone();
    small.rows_mut(3, 3).fill(0.3);
    assert_eq!(
        truss.tube_lengths(&small, 0.2),
        Err(ModelError::OffsetInfeasible {
            triangle: 2,
            r: 0.2
        })
    );
    assert!(truss.tube_lengths(&small, 0.15).is_ok());

    // A flat joint triangle has no inset at all.
    let mut flat = lengths.clone();
    flat.rows_mut(6, 3)
        .copy_from(&DVector::from_vec(vec![1.0, 1.0, 2.0]));
    assert!(matches!(
        truss.tube_lengths(&flat, 0.01),
        Err(ModelError::OffsetInfeasible { triangle: 3, .. })
    ));

    // Tube lengths violating the triangle inequality have no joint triangle.
    let mut impossible = truss.tube_lengths(lengths, 0.05).expect("ℓ");
    impossible
        .rows_mut(0, 3)
        .copy_from(&DVector::from_vec(vec![0.5, 0.5, 1.5]));
    match truss.joint_lengths_from_tubes(&impossible, 0.05) {
        Err(ModelError::OffsetInfeasible { triangle: 1, .. }) => {}
        other => panic!("impossible tube triangle gave {other:?}"),
    }

    // A negative or non-finite inset is a bad parameter.
    for r in [-0.01, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            truss.tube_lengths(lengths, r),
            Err(ModelError::BadLimit { .. })
        ));
        assert!(matches!(
            truss.joint_lengths_from_tubes(lengths, r),
            Err(ModelError::BadLimit { .. })
        ));
    }
}
