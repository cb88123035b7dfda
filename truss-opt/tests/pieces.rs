//! Each piece's rows against matrices built by hand from the definitions in docs/conventions.md on testbed-2d.

use nalgebra::{DMatrix, DVector};
use truss_model::{testbed_2d, Truss};
use truss_opt::{
    BrokenRollers, EdgeLengthBounds, LoopClosure, Motion, Problem, RigidBody, RollerSpeedLimit,
    SoftMotion, StepInput,
};

fn perturbed_pose(t: &Truss) -> DVector<f64> {
    // A generic, asymmetric pose (no repeated singular values, all triangles valid).
    let mut x = t.nominal_pose().clone();
    let bumps = [
        0.0, 0.0, 0.03, -0.02, 0.0, 0.0, -0.04, 0.05, 0.02, 0.01, 0.06, -0.03,
    ];
    for (i, b) in bumps.iter().enumerate() {
        x[i] += b;
    }
    x
}

fn input(t: &Truss) -> StepInput {
    StepInput::new(perturbed_pose(t), DVector::from_vec(vec![0.02, -0.01]))
}

/// R(x) built directly from docs/conventions.md §1: row e = (i, j) holds n_e at i and −n_e at j.
fn rigidity_by_hand(t: &Truss, x: &DVector<f64>) -> DMatrix<f64> {
    let mut r = DMatrix::zeros(t.num_edges(), t.num_coords());
    for (e, edge) in t.edges().iter().enumerate() {
        let (a, b) = (edge.a, edge.b);
        let d = nalgebra::Vector2::new(x[2 * a] - x[2 * b], x[2 * a + 1] - x[2 * b + 1]);
        let n = d / d.norm();
        r[(e, 2 * a)] = n[0];
        r[(e, 2 * a + 1)] = n[1];
        r[(e, 2 * b)] = -n[0];
        r[(e, 2 * b + 1)] = -n[1];
    }
    r
}

#[test]
fn motion_rows_select_the_target_coordinates() {
    let t = testbed_2d();
    let mut p = Problem::new(&t).with(Motion::all_axes());
    p.set_state(&input(&t)).unwrap();
    let mut a = DMatrix::zeros(2, 12);
    a[(0, 10)] = 1.0; // V6 x
    a[(1, 11)] = 1.0; // V6 y
    assert_eq!(p.a_eq(), &a);
    assert_eq!(p.b_eq().as_slice(), &[0.02, -0.01]);

    let mut p = Problem::new(&t).with(Motion::axes(vec![1]));
    p.set_state(&input(&t)).unwrap();
    assert_eq!(p.num_eq(), 1);
    assert_eq!(p.a_eq()[(0, 11)], 1.0);
    assert_eq!(p.b_eq()[0], -0.01);
}

#[test]
fn rigid_body_rows_pin_v1_xy_and_v3_y() {
    let t = testbed_2d();
    let mut p = Problem::new(&t).with(RigidBody);
    p.set_state(&input(&t)).unwrap();
    let mut a = DMatrix::zeros(3, 12);
    a[(0, 0)] = 1.0;
    a[(1, 1)] = 1.0;
    a[(2, 5)] = 1.0;
    assert_eq!(p.a_eq(), &a);
    assert!(p.b_eq().iter().all(|&b| b == 0.0));
}

#[test]
fn loop_rows_are_triangle_sums_of_rigidity_rows() {
    let t = testbed_2d();
    let inp = input(&t);
    let mut p = Problem::new(&t).with(LoopClosure);
    p.set_state(&inp).unwrap();
    let r = rigidity_by_hand(&t, &inp.x);
    for tri in 0..3 {
        let expected = r.row(3 * tri) + r.row(3 * tri + 1) + r.row(3 * tri + 2);
        assert!((p.a_eq().row(tri) - expected).amax() < 1e-15);
    }
}

#[test]
fn broken_rows_are_rows_of_the_ik_matrix() {
    let t = testbed_2d();
    let inp = input(&t);
    let mut p = Problem::new(&t).with(BrokenRollers::new(vec![3, 0, 3]));
    p.set_state(&inp).unwrap();
    // Bᵀ by hand for T1 = (V1, V2, V5): R1 at V1 lengthens V1→V2 (edge 0), shortens V5→V1 (edge 2).
    let pinv = t.roller_matrix().clone().pseudo_inverse(1e-12).unwrap();
    let ik = pinv * rigidity_by_hand(&t, &inp.x);
    assert_eq!(p.num_eq(), 2, "duplicates removed");
    assert!((p.a_eq().row(0) - ik.row(0)).amax() < 1e-12);
    assert!((p.a_eq().row(1) - ik.row(3)).amax() < 1e-12);
}

#[test]
fn speed_limit_rows_bound_both_signs() {
    let t = testbed_2d();
    let inp = input(&t);
    let mut p = Problem::new(&t).with(RollerSpeedLimit::with_max(0.07).unwrap());
    p.set_state(&inp).unwrap();
    let ik = t.inverse_kinematics_matrix(&inp.x).unwrap();
    assert_eq!(p.num_ineq(), 12);
    for i in 0..6 {
        assert!((p.a_ineq().row(2 * i) - ik.row(i)).amax() < 1e-12);
        assert!((p.a_ineq().row(2 * i + 1) + ik.row(i)).amax() < 1e-12);
        assert_eq!(p.b_ineq()[2 * i], 0.07);
    }
}

#[test]
fn length_bounds_predict_lengths_one_period_ahead() {
    let t = testbed_2d();
    let inp = input(&t);
    let mut p = Problem::new(&t).with(EdgeLengthBounds::with_bounds(0.2, 1.8).unwrap());
    p.set_state(&inp).unwrap();
    let r = rigidity_by_hand(&t, &inp.x);
    let l = t.edge_lengths(&inp.x).unwrap();
    assert_eq!(p.num_ineq(), 18);
    for e in 0..9 {
        assert!((p.a_ineq().row(2 * e) + r.row(e) * inp.dt).amax() < 1e-12);
        assert!((p.b_ineq()[2 * e] - (l[e] - 0.2)).abs() < 1e-12);
        assert!((p.a_ineq().row(2 * e + 1) - r.row(e) * inp.dt).amax() < 1e-12);
        assert!((p.b_ineq()[2 * e + 1] - (1.8 - l[e])).abs() < 1e-12);
    }
    // Unbounded above by default: only the lower rows.
    let mut p = Problem::new(&t).with(EdgeLengthBounds::default());
    p.set_state(&inp).unwrap();
    assert_eq!(p.num_ineq(), 9);
}

#[test]
fn soft_motion_adds_penalised_slacks() {
    let t = testbed_2d();
    let inp = input(&t);
    let mut p = Problem::new(&t).with(SoftMotion::default().with_weight(50.0).unwrap());
    p.set_state(&inp).unwrap();
    assert_eq!(p.num_vars(), 14);
    assert_eq!(p.a_eq()[(0, 10)], 1.0);
    assert_eq!(p.a_eq()[(0, 12)], -1.0);
    assert_eq!(p.a_eq()[(1, 13)], -1.0);
    assert_eq!(p.p()[(12, 12)], 100.0);
    assert_eq!(p.p()[(13, 13)], 100.0);
}

#[test]
fn objective_is_the_papers_length_rate_objective() {
    let t = testbed_2d();
    let inp = input(&t);
    let mut p = Problem::new(&t);
    p.set_state(&inp).unwrap();
    let r = rigidity_by_hand(&t, &inp.x);
    let dl = t.edge_lengths(&inp.x).unwrap() - t.nominal_lengths();
    let z = DVector::from_fn(12, |i, _| ((i * 7 % 5) as f64 - 2.0) * 0.01);
    let by_hand = (&r * &z).norm_squared() + 1.0 * dl.dot(&(&r * &z));
    assert!((p.objective_value(&z) - by_hand).abs() < 1e-14);
}
