//! The verifier and composition: any subset of pieces assembles with the right dimensions,
//! inconsistent pieces are errors, the oracle's solutions verify and perturbed ones do not.

use nalgebra::DVector;
use truss_model::{octahedron_3d, testbed_2d, Truss};
use truss_opt::{
    Barrier, BrokenRollers, ConstraintSet, EdgeLengthBounds, KktOracle, LoopClosure, Motion,
    NlpSolver, OptError, Problem, RigidBody, RollerSpeedLimit, SoftMotion, Status, StepInput,
};

fn all_pieces() -> Vec<Box<dyn ConstraintSet>> {
    vec![
        Box::new(Motion::all_axes()),
        Box::new(RigidBody),
        Box::new(LoopClosure),
        Box::new(BrokenRollers::new(vec![1])),
        Box::new(Barrier::default()),
        Box::new(RollerSpeedLimit::default()),
        Box::new(EdgeLengthBounds::default()),
        Box::new(SoftMotion::default()),
    ]
}

fn step(t: &Truss) -> StepInput {
    StepInput::new(
        t.nominal_pose().clone(),
        DVector::from_element(t.dim(), 0.01),
    )
}

#[test]
fn every_subset_of_pieces_assembles_with_consistent_dimensions() {
    for t in [testbed_2d(), octahedron_3d()] {
        let d = t.dim();
        for mask in 0u32..(1 << 8) {
            let mut p = Problem::new(&t);
            let (mut eq, mut ineq, mut nl, mut n) = (0, 0, 0, t.num_coords());
            for (k, piece) in all_pieces().into_iter().enumerate() {
                if mask & (1 << k) == 0 {
                    continue;
                }
                match k {
                    0 => eq += d,
                    1 => eq += t.num_rigid_modes(),
                    2 => eq += t.num_triangles(),
                    3 => eq += 1,
                    4 => nl += 1, // counted below: cluster size
                    5 => ineq += 2 * t.num_rollers(),
                    6 => ineq += t.num_edges(),
                    7 => {
                        eq += d;
                        n += d;
                    }
                    _ => unreachable!(),
                }
                p.push(piece);
            }
            p.set_state(&step(&t)).unwrap();
            let cluster = truss_model::RigiditySpectrum::new(&t, t.nominal_pose())
                .unwrap()
                .cluster(1e-3);
            let nl = if nl > 0 { cluster } else { 0 };
            assert_eq!(
                (p.num_vars(), p.num_eq(), p.num_ineq(), p.num_nonlinear()),
                (n, eq, ineq, nl),
                "mask {mask:b}"
            );
            assert_eq!(p.a_eq().shape(), (eq, n));
            assert_eq!(p.a_ineq().shape(), (ineq, n));
            assert_eq!(p.p().shape(), (n, n));
        }
    }
}

#[test]
fn inconsistent_pieces_are_errors_not_panics() {
    let t = testbed_2d();
    let mut p = Problem::new(&t).with(BrokenRollers::new(vec![6]));
    let e = p.set_state(&step(&t)).unwrap_err();
    assert!(e.to_string().contains("R7"), "{e}");
    let mut p = Problem::new(&t).with(Motion::axes(vec![2]));
    assert!(matches!(
        p.set_state(&step(&t)),
        Err(OptError::InconsistentPiece { .. })
    ));
    let mut p = Problem::new(&t).with(Motion::axes(vec![0, 0]));
    assert!(p.set_state(&step(&t)).is_err());
    // Wrong-size velocity, NaN state, bad period.
    let mut p = Problem::paper(&t, vec![]);
    let bad_v = StepInput::new(
        t.nominal_pose().clone(),
        DVector::from_vec(vec![0.0, 0.0, 0.0]),
    );
    assert!(matches!(
        p.set_state(&bad_v),
        Err(OptError::SizeMismatch { .. })
    ));
    let mut x = t.nominal_pose().clone();
    x[3] = f64::NAN;
    assert!(p.set_state(&StepInput::new(x, DVector::zeros(2))).is_err());
    let mut s = step(&t);
    s.dt = -1.0;
    assert!(matches!(
        p.set_state(&s),
        Err(OptError::InvalidParameter { .. })
    ));
    assert!(!p.is_assembled());
}

#[test]
fn the_oracle_solution_verifies_and_a_perturbed_one_does_not() {
    let t = testbed_2d();
    let mut p = Problem::paper(&t, vec![0]);
    p.remove("barrier");
    p.set_state(&StepInput::new(
        t.nominal_pose().clone(),
        DVector::from_vec(vec![0.02, 0.01]),
    ))
    .unwrap();
    let sol = KktOracle::new().solve(&p, None).unwrap();
    assert_eq!(sol.status, Status::Solved);
    assert!(sol.max_violation < 1e-12, "{}", sol.max_violation);
    assert!(
        sol.roller_velocities[0].abs() < 1e-12,
        "broken R1 must not move"
    );
    assert!((sol.xdot[10] - 0.02).abs() < 1e-12 && (sol.xdot[11] - 0.01).abs() < 1e-12);

    // Perturb in every coordinate direction: the verifier names a violated piece each time.
    for i in 0..12 {
        let mut z = sol.z.clone();
        z[i] += 1e-4;
        let v = p.verify(&z).unwrap();
        let worst = v.iter().map(|pv| pv.worst).fold(0.0, f64::max);
        assert!(worst > 1e-6, "perturbing coordinate {i} went unnoticed");
    }
}

/// A backend that lies: it claims success for a point that violates the constraints.
struct Liar;
impl NlpSolver for Liar {
    fn name(&self) -> &str {
        "liar"
    }
    fn settings(&self) -> &truss_opt::SolverSettings {
        static S: std::sync::OnceLock<truss_opt::SolverSettings> = std::sync::OnceLock::new();
        S.get_or_init(truss_opt::SolverSettings::default)
    }
    fn solve_raw(
        &mut self,
        p: &dyn truss_opt::NlpProblem,
        _: &DVector<f64>,
    ) -> truss_opt::Result<truss_opt::RawSolution> {
        Ok(truss_opt::RawSolution {
            z: DVector::zeros(p.num_vars()),
            status: Status::Solved,
            iterations: 0,
            multipliers: None,
        })
    }
}

#[test]
fn a_backend_claiming_success_with_a_violation_is_reported_not_solved() {
    let t = testbed_2d();
    let mut p = Problem::paper(&t, vec![]);
    p.set_state(&StepInput::new(
        t.nominal_pose().clone(),
        DVector::from_vec(vec![0.02, 0.01]),
    ))
    .unwrap();
    let sol = Liar.solve(&p, None).unwrap();
    assert_eq!(sol.claimed_status, Status::Solved);
    assert_eq!(sol.status, Status::ConstraintViolation);
    assert!((sol.violation_of("motion").unwrap() - 0.02).abs() < 1e-15);
}

#[test]
fn the_oracle_reports_inconsistent_equalities_infeasible() {
    let t = testbed_2d();
    let mut p = Problem::paper(&t, vec![0, 1, 2, 3, 4]);
    p.remove("barrier");
    p.set_state(&StepInput::new(
        t.nominal_pose().clone(),
        DVector::from_vec(vec![0.02, 0.01]),
    ))
    .unwrap();
    let sol = KktOracle::new().solve(&p, None).unwrap();
    assert_eq!(sol.status, Status::Infeasible);
}

#[test]
fn the_oracle_refuses_inequalities() {
    let t = testbed_2d();
    let mut p = Problem::paper(&t, vec![]);
    p.set_state(&step(&t)).unwrap();
    assert!(matches!(
        KktOracle::new().solve(&p, None),
        Err(OptError::Unsupported { .. })
    ));
}

#[test]
fn reassembly_reuses_buffers_and_tracks_the_state() {
    let t = testbed_2d();
    let mut p = Problem::paper(&t, vec![2]);
    p.remove("barrier");
    let mut x = t.nominal_pose().clone();
    for k in 0..5 {
        x[10] += 0.01 * k as f64;
        p.set_state(&StepInput::new(
            x.clone(),
            DVector::from_vec(vec![0.01, 0.0]),
        ))
        .unwrap();
        let r = t.rigidity_matrix(&x).unwrap();
        // loop rows are rows 5..8 (motion 2, rigid 3)
        let expected = r.row(0) + r.row(1) + r.row(2);
        assert!((p.a_eq().row(5) - expected).amax() < 1e-14);
    }
}
