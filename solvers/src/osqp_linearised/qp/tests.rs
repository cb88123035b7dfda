//! Tests of the QP layer: the independent check and the in-place updates of the workspace.

use super::data::OSQP_INFTY;
use super::*;
use crate::osqp_linearised::OsqpLinearisedOptions;
use nalgebra::{DMatrix, DVector};

/// min ½‖x‖² − x₁ s.t. x₁ + x₂ = 1, x₁ ≤ 0.4: solution (0.4, 0.6); stationarity
/// x + c + Aᵀy = 0 gives y_eq = −0.6 (second component) and y_in = 1.2 (first).
fn small_qp() -> QpData {
    let shape = Shape {
        n: 2,
        m_eq: 1,
        m_in: 1,
        m_g: 0,
        m_h: 0,
    };
    let mut d = QpData::default();
    d.resize(shape);
    d.h = DMatrix::identity(2, 2);
    d.c = DVector::from_vec(vec![-1.0, 0.0]);
    d.a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 0.0]);
    d.lower = vec![1.0, -OSQP_INFTY];
    d.upper = vec![1.0, 0.4];
    d
}

#[test]
fn the_polished_solution_passes_the_independent_check_and_a_wrong_one_fails() {
    let options = OsqpLinearisedOptions::default();
    let mut data = small_qp();
    let mut ws = QpWorkspace::default();
    assert!(ws
        .load(
            &data,
            HessianPattern::Nonzeros,
            &DVector::zeros(2),
            &options
        )
        .expect("load"));
    assert_eq!(
        ws.solve(&mut data, &options),
        QpOutcome::Solved { accurate: true }
    );
    // Exact answer by hand; the check's own tolerance is 1e-9.
    assert!((data.x[0] - 0.4).abs() < 1e-9 && (data.x[1] - 0.6).abs() < 1e-9);
    assert!((data.y[0] + 0.6).abs() < 1e-9 && (data.y[1] - 1.2).abs() < 1e-9);
    assert!(data.error() < 1e-9);
    let exact = data.clone();
    data.x[0] += 1e-6;
    assert!(data.error() > 1e-7, "a primal error of 1e-6 is seen");
    let mut wrong_sign = exact.clone();
    wrong_sign.y[1] = -1.2;
    assert!(
        wrong_sign.error() > 0.1,
        "a multiplier of the wrong sign is seen"
    );
}

#[test]
fn the_workspace_is_updated_in_place_until_the_pattern_grows() {
    let options = OsqpLinearisedOptions::default();
    let mut data = small_qp();
    let mut ws = QpWorkspace::default();
    let start = DVector::zeros(2);
    assert!(ws
        .load(&data, HessianPattern::Nonzeros, &start, &options)
        .expect("load"));
    // New values on the same pattern: in place.
    data.c[0] = -2.0;
    assert!(ws
        .load(&data, HessianPattern::Nonzeros, &start, &options)
        .expect("load"));
    assert_eq!(ws.setups, 1);
    assert_eq!(
        ws.solve(&mut data, &options),
        QpOutcome::Solved { accurate: true }
    );
    // A new nonzero (H off-diagonal): set up again with the union pattern ...
    data.h[(0, 1)] = 0.5;
    data.h[(1, 0)] = 0.5;
    assert!(ws
        .load(&data, HessianPattern::Nonzeros, &start, &options)
        .expect("load"));
    assert_eq!(ws.setups, 2);
    assert_eq!(
        ws.solve(&mut data, &options),
        QpOutcome::Solved { accurate: true }
    );
    assert!(data.error() < 1e-9);
    // ... which then also covers the old, sparser data.
    data.h[(0, 1)] = 0.0;
    data.h[(1, 0)] = 0.0;
    assert!(ws
        .load(&data, HessianPattern::Nonzeros, &start, &options)
        .expect("load"));
    assert_eq!(ws.setups, 2);
    assert_eq!(
        ws.solve(&mut data, &options),
        QpOutcome::Solved { accurate: true }
    );
    assert!(data.error() < 1e-9);
}

#[test]
fn the_elastic_qp_is_feasible_where_the_linearisation_is_not() {
    // One g row x₁ ≥ 2 against x₁ ≤ 0.4: inconsistent; elastic: slack 1.6.
    let shape = Shape {
        n: 2,
        m_eq: 1,
        m_in: 1,
        m_g: 1,
        m_h: 0,
    };
    let mut d = small_qp();
    let base = d.clone();
    d.resize(shape);
    d.h = base.h;
    d.c = base.c;
    d.a = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, 1.0, 0.0, 1.0, 0.0]);
    d.lower = vec![1.0, -OSQP_INFTY, 2.0];
    d.upper = vec![1.0, 0.4, OSQP_INFTY];
    let options = OsqpLinearisedOptions::default();
    let mut ws = QpWorkspace::default();
    assert!(ws
        .load(&d, HessianPattern::Dense, &DVector::zeros(2), &options)
        .expect("load"));
    assert_eq!(ws.solve(&mut d, &options), QpOutcome::Infeasible);
    let mut e = QpData::default();
    d.elastic_into(1e3, &mut e);
    let mut ews = QpWorkspace::default();
    assert!(ews
        .load(&e, HessianPattern::Dense, &DVector::zeros(3), &options)
        .expect("load"));
    assert!(matches!(
        ews.solve(&mut e, &options),
        QpOutcome::Solved { .. }
    ));
    assert!(
        (e.x[0] - 0.4).abs() < 1e-7 && (e.x[2] - 1.6).abs() < 1e-7,
        "{:?}",
        e.x
    );
    d.take_elastic_solution(&e);
    assert!((d.x[0] - 0.4).abs() < 1e-7);
}
