//! Validation of what a backend is handed: the start vector and the problem's shape and data.

use nalgebra::{DMatrix, DVector};
use truss_opt::{NlpProblem, OptError, Result};

/// What a backend accepts beyond the rules every backend applies.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Accepts {
    /// A problem without variables (n = 0).
    pub no_variables: bool,
    /// Infinite right-hand sides b_in (+∞: a row that always holds; −∞: one that never does).
    pub infinite_b_ineq: bool,
}

/// Check the start and the problem at the top of `solve_raw`: n > 0 unless
/// [`Accepts::no_variables`], the start of length n, every matrix and vector of the problem
/// of consistent shape, the data finite (b_in may be ±∞ with [`Accepts::infinite_b_ineq`],
/// never NaN) and the start finite. `Err` names the first rule broken.
pub(crate) fn check(
    backend: &str,
    problem: &dyn NlpProblem,
    start: &DVector<f64>,
    accepts: Accepts,
) -> Result<()> {
    let n = problem.num_vars();
    if n == 0 && !accepts.no_variables {
        return Err(OptError::Unsupported {
            backend: backend.into(),
            reason: "a problem without variables".into(),
        });
    }
    if start.len() != n {
        return Err(OptError::SizeMismatch {
            what: "start".into(),
            expected: n,
            got: start.len(),
        });
    }
    let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
    let finite_v = |v: &DVector<f64>| v.iter().all(|x| x.is_finite());
    let b_in_ok = if accepts.infinite_b_ineq {
        problem.b_ineq().iter().all(|v| !v.is_nan())
    } else {
        finite_v(problem.b_ineq())
    };
    // A problem stored sparse is checked on its CSC matrices, O(nonzeros), without the
    // dense copies its dense accessors would make.
    let (shapes, matrices_ok) = if problem.is_sparse() {
        let (p, a_eq, a_in) = (problem.p_csc(), problem.a_eq_csc(), problem.a_ineq_csc());
        (
            [
                ("P", p.nrows == n && p.ncols == n),
                ("q", problem.q().len() == n),
                ("A_eq", a_eq.ncols == n),
                ("b_eq", problem.b_eq().len() == a_eq.nrows),
                ("A_in", a_in.ncols == n),
                ("b_in", problem.b_ineq().len() == a_in.nrows),
            ],
            p.is_finite() && a_eq.is_finite() && a_in.is_finite(),
        )
    } else {
        (
            [
                ("P", problem.p().nrows() == n && problem.p().ncols() == n),
                ("q", problem.q().len() == n),
                ("A_eq", problem.a_eq().ncols() == n),
                ("b_eq", problem.b_eq().len() == problem.a_eq().nrows()),
                ("A_in", problem.a_ineq().ncols() == n),
                ("b_in", problem.b_ineq().len() == problem.a_ineq().nrows()),
            ],
            true,
        )
    };
    if let Some((what, _)) = shapes.iter().find(|(_, ok)| !ok) {
        return Err(OptError::SizeMismatch {
            what: format!("{what} of the problem"),
            expected: n,
            got: 0,
        });
    }
    let data_ok = if problem.is_sparse() {
        matrices_ok && finite_v(problem.q()) && finite_v(problem.b_eq()) && b_in_ok
    } else {
        finite(problem.p())
            && finite_v(problem.q())
            && finite(problem.a_eq())
            && finite_v(problem.b_eq())
            && finite(problem.a_ineq())
            && b_in_ok
    };
    if !data_ok {
        return Err(OptError::NonFinite {
            what: "problem data".into(),
        });
    }
    if !finite_v(start) {
        return Err(OptError::NonFinite {
            what: "start".into(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use truss_opt::GenericNlp;

    const STRICT: Accepts = Accepts {
        no_variables: false,
        infinite_b_ineq: false,
    };
    const LENIENT: Accepts = Accepts {
        no_variables: true,
        infinite_b_ineq: true,
    };

    #[test]
    fn each_rule_names_what_broke_it() {
        let one = GenericNlp::new(1)
            .inequalities(
                DMatrix::identity(1, 1),
                DVector::from_element(1, f64::INFINITY),
            )
            .expect("nlp");
        let z = DVector::zeros(1);
        assert!(check("b", &one, &z, LENIENT).is_ok());
        assert!(matches!(
            check("b", &one, &z, STRICT),
            Err(OptError::NonFinite { what }) if what == "problem data"
        ));
        assert!(matches!(
            check("b", &one, &DVector::zeros(2), LENIENT),
            Err(OptError::SizeMismatch { .. })
        ));
        assert!(matches!(
            check("b", &one, &DVector::from_element(1, f64::NAN), LENIENT),
            Err(OptError::NonFinite { what }) if what == "start"
        ));
        let empty = GenericNlp::new(0);
        assert!(check("b", &empty, &DVector::zeros(0), LENIENT).is_ok());
        assert!(matches!(
            check("b", &empty, &DVector::zeros(0), STRICT),
            Err(OptError::Unsupported { .. })
        ));
    }
}
