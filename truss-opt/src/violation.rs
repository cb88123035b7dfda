//! Constraint violation measured from residuals: the one definition that truss-opt's
//! verification and every backend use.
//!
//! A row's violation is |r| for an equality r = 0, r⁺ = max(r, 0) for an inequality r ≤ 0 and
//! (−g)⁺ for an inequality g ≥ 0. A NaN residual counts as infinitely violated (+∞), whatever
//! the row; so does a non-finite value of a nonlinear row (g or h from a callback, see
//! [`Violation::nonlinear_at_least_zero`]). Infinite residuals of linear rows are measured as
//! they are: a row A z ≤ +∞ has r = −∞ and holds.

use std::borrow::Borrow;

/// Sum (ℓ1 norm) and maximum (ℓ∞ norm) of the violations of the rows added so far, each
/// row's violation counted once. Rows are added in order, so sums are reproducible.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Violation {
    /// Sum of the row violations.
    pub sum: f64,
    /// Largest row violation (0 when every row holds, +∞ when one is NaN).
    pub max: f64,
}

/// Which rows [`crate::NlpProblem::violation`] measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rows {
    /// Every row: linear and nonlinear, equalities and inequalities.
    All,
    /// The equalities only: A_eq z = b_eq and h(z) = 0.
    Equalities,
}

impl Violation {
    /// No rows yet: sum and maximum 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Add one row per value, its violation `measure(value)` (NaN counts as +∞).
    fn rows<T: Borrow<f64>>(
        mut self,
        values: impl IntoIterator<Item = T>,
        measure: impl Fn(f64) -> f64,
    ) -> Self {
        for v in values {
            let v = measure(*v.borrow());
            let v = if v.is_nan() { f64::INFINITY } else { v };
            self.sum += v;
            self.max = self.max.max(v);
        }
        self
    }

    /// Add equality rows r = 0 by their residuals: |r| each.
    pub fn equalities<T: Borrow<f64>>(self, residuals: impl IntoIterator<Item = T>) -> Self {
        self.rows(residuals, f64::abs)
    }

    /// Add inequality rows r ≤ 0 by their residuals (e.g. r = A z − b): r⁺ each.
    pub fn at_most_zero<T: Borrow<f64>>(self, residuals: impl IntoIterator<Item = T>) -> Self {
        self.rows(residuals, |r| if r.is_nan() { r } else { r.max(0.0) })
    }

    /// Add inequality rows g ≥ 0 by their values: (−g)⁺ each.
    pub fn at_least_zero<T: Borrow<f64>>(self, values: impl IntoIterator<Item = T>) -> Self {
        self.rows(values, |g| if g.is_nan() { g } else { (-g).max(0.0) })
    }

    /// Add nonlinear inequality rows g ≥ 0 by the values a callback returned: (−g)⁺ each,
    /// and +∞ for a non-finite value (a callback that returns ±∞ has failed).
    pub fn nonlinear_at_least_zero<T: Borrow<f64>>(
        self,
        values: impl IntoIterator<Item = T>,
    ) -> Self {
        self.rows(values, |g| {
            if g.is_finite() {
                (-g).max(0.0)
            } else {
                f64::INFINITY
            }
        })
    }

    /// Add nonlinear equality rows h = 0 by the values a callback returned: |h| each, and +∞
    /// for a non-finite value.
    pub fn nonlinear_equalities<T: Borrow<f64>>(self, values: impl IntoIterator<Item = T>) -> Self {
        self.rows(values, |h| {
            if h.is_finite() {
                h.abs()
            } else {
                f64::INFINITY
            }
        })
    }

    /// Both sets of rows: sums added, maxima combined.
    pub fn and(self, other: Self) -> Self {
        Self {
            sum: self.sum + other.sum,
            max: self.max.max(other.max),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_of_row_is_measured_by_its_own_rule() {
        let v = Violation::new()
            .equalities([-2.0, 0.5])
            .at_most_zero([1.0, -3.0, f64::NEG_INFINITY])
            .at_least_zero([-0.25, 4.0, f64::INFINITY]);
        assert_eq!(v.sum, 2.0 + 0.5 + 1.0 + 0.25);
        assert_eq!(v.max, 2.0);
    }

    #[test]
    fn nan_counts_as_infinitely_violated_on_every_kind_of_row() {
        let nan = [f64::NAN];
        for v in [
            Violation::new().equalities(nan),
            Violation::new().at_most_zero(nan),
            Violation::new().at_least_zero(nan),
            Violation::new().nonlinear_at_least_zero(nan),
            Violation::new().nonlinear_equalities(nan),
        ] {
            assert_eq!(v.max, f64::INFINITY);
            assert_eq!(v.sum, f64::INFINITY);
        }
        // A NaN before or after finite rows is not dropped by the maximum.
        let v = Violation::new().equalities([1.0, f64::NAN, 2.0]);
        assert_eq!(v.max, f64::INFINITY);
    }

    #[test]
    fn a_non_finite_callback_value_is_violated() {
        let v = Violation::new().nonlinear_at_least_zero([f64::INFINITY]);
        assert_eq!(v.max, f64::INFINITY);
        let v = Violation::new().nonlinear_equalities([f64::NEG_INFINITY]);
        assert_eq!(v.max, f64::INFINITY);
    }
}
