//! The Armijo sufficient-decrease test of the backtracking merit line searches
//! (sqp-clarabel, osqp-linearised).

/// Armijo constant c₁ of every merit line search.
pub(crate) const ARMIJO: f64 = 1e-4;

/// Armijo's test at step length α: φ(α) ≤ φ(0) + c₁·α·φ'(0) + `slack`, with `slope` = φ'(0)
/// (the directional derivative of the merit, ≤ 0 along a descent direction) and `slack` a
/// round-off allowance, so that changes of φ at its noise level are not decisions. False for
/// a NaN φ(α).
pub(crate) fn sufficient_decrease(phi0: f64, phi: f64, alpha: f64, slope: f64, slack: f64) -> bool {
    phi <= phi0 + ARMIJO * alpha * slope + slack
}
