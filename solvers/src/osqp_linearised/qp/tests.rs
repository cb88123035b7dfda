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

/// `d` (dense staging) restaged sparse: H's upper triangle by its nonzeros and diagonal, the
/// linear rows of A by their nonzeros, the nonlinear rows dense, as the backend's sparse path
/// writes them.
fn restaged_sparse(d: &QpData) -> QpData {
    let s = d.shape;
    let mut out = QpData::default();
    out.resize_sparse(s);
    let lin = truss_opt::CscMatrix::from_dense(&d.a.rows(0, s.linear_rows()).into_owned(), 0.0);
    let mut stage = SparseStage::with_linear(&lin, s.nonlinear_rows());
    for (j, &k) in stage.nl_start.iter().enumerate() {
        for r in 0..s.nonlinear_rows() {
            stage.a.nzval[k + r] = d.a[(s.linear_rows() + r, j)];
        }
    }
    let mut h = d.h.clone();
    for i in 0..s.n {
        // Keep every diagonal entry stored (a structural zero where H has none).
        if h[(i, i)] == 0.0 {
            h[(i, i)] = f64::MIN_POSITIVE;
        }
    }
    stage.h = truss_opt::CscMatrix::upper_triangle(&h, 0.0);
    for j in 0..s.n {
        let (rows, _) = stage.h.column(j);
        let k = stage.h.colptr[j] + rows.iter().position(|&i| i == j).expect("diagonal");
        stage.h.nzval[k] = d.h[(j, j)];
    }
    out.sparse = Some(stage);
    out.c = d.c.clone();
    out.lower = d.lower.clone();
    out.upper = d.upper.clone();
    out
}

#[test]
fn sparse_staging_of_a_qp_gives_the_dense_answer_and_the_same_check() {
    let options = OsqpLinearisedOptions::default();
    let mut dense = small_qp();
    let mut sparse = restaged_sparse(&dense);
    for (d, pattern) in [
        (&mut dense, HessianPattern::Nonzeros),
        (&mut sparse, HessianPattern::NonzerosAndDiagonal),
    ] {
        let mut ws = QpWorkspace::default();
        assert!(ws
            .load(d, pattern, &DVector::zeros(2), &options)
            .expect("load"));
        assert_eq!(ws.solve(d, &options), QpOutcome::Solved { accurate: true });
    }
    for k in 0..2 {
        assert!((dense.x[k] - sparse.x[k]).abs() < 1e-12);
        assert!((dense.y[k] - sparse.y[k]).abs() < 1e-12);
    }
    // The independent check reads the CSC data: the same value on the same (x, y), and a
    // perturbed x is seen.
    sparse.x.clone_from(&dense.x);
    sparse.y.clone_from(&dense.y);
    assert!((dense.error() - sparse.error()).abs() < 1e-15);
    sparse.x[0] += 1e-6;
    assert!(sparse.error() > 1e-7);
}

#[test]
fn the_sparse_elastic_qp_is_the_dense_one() {
    let shape = Shape {
        n: 2,
        m_eq: 1,
        m_in: 1,
        m_g: 1,
        m_h: 0,
    };
    let base = small_qp();
    let mut d = base.clone();
    d.resize(shape);
    d.h = base.h.clone();
    d.c = base.c.clone();
    d.a = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, 1.0, 0.0, 1.0, 0.0]);
    d.lower = vec![1.0, -OSQP_INFTY, 2.0];
    d.upper = vec![1.0, 0.4, OSQP_INFTY];
    let s = restaged_sparse(&d);
    let (mut ed, mut es) = (QpData::default(), QpData::default());
    d.elastic_into(1e3, &mut ed);
    s.elastic_into(1e3, &mut es);
    assert_eq!(ed.shape, es.shape);
    let stage = es.sparse.as_ref().expect("sparse");
    // The same matrices entry by entry (H's upper triangle; A whole).
    let h = stage.h.to_dense();
    for j in 0..ed.shape.n {
        for i in 0..=j {
            assert_eq!(h[(i, j)], ed.h[(i, j)], "H ({i}, {j})");
        }
    }
    assert_eq!(stage.a.to_dense(), ed.a);
    assert_eq!(
        (es.c.clone(), es.lower.clone(), es.upper.clone()),
        (ed.c.clone(), ed.lower.clone(), ed.upper.clone())
    );
    let options = OsqpLinearisedOptions::default();
    let mut ws = QpWorkspace::default();
    assert!(ws
        .load(
            &es,
            HessianPattern::NonzerosAndDiagonal,
            &DVector::zeros(3),
            &options
        )
        .expect("load"));
    assert!(matches!(
        ws.solve(&mut es, &options),
        QpOutcome::Solved { .. }
    ));
    assert!(
        (es.x[0] - 0.4).abs() < 1e-7 && (es.x[2] - 1.6).abs() < 1e-7,
        "{:?}",
        es.x
    );
}

#[test]
fn patterns_test_cover_and_grow_by_union_as_the_masks_did() {
    use super::pattern::Pattern;
    // 3 × 2, column-major masks.
    let a = Pattern::from_mask(3, 2, &[true, false, true, false, true, false]);
    let b = Pattern::from_mask(3, 2, &[true, false, false, false, true, true]);
    let sub = Pattern::from_mask(3, 2, &[false, false, true, false, true, false]);
    assert!(a.covers(&sub) && a.covers(&a));
    assert!(!a.covers(&b) && !b.covers(&a));
    let u = a.union(&b);
    assert_eq!(
        u,
        Pattern::from_mask(3, 2, &[true, false, true, false, true, true])
    );
    assert!(u.covers(&a) && u.covers(&b));
    // From CSC, the same pattern as from the mask.
    assert_eq!(Pattern::from_csc(3, 2, &[0, 2, 4], &[0, 2, 1, 2]), u);
    // Gathering a sparse column into a larger pattern fills the gaps with zeros.
    let (rows, vals) = (vec![2usize], vec![5.0]);
    let mut out = Vec::new();
    u.gather_columns(
        |j| {
            if j == 0 {
                (&rows[..], &vals[..])
            } else {
                (&[][..], &[][..])
            }
        },
        &mut out,
    );
    assert_eq!(out, vec![0.0, 5.0, 0.0, 0.0]);
    // A different shape is never covered.
    assert!(!u.covers(&Pattern::from_mask(2, 2, &[false; 4])));
}
