//! The SQP subproblem solved directly by a few dense KKT solves over a working set of
//! active rows, accepted only when its answer is proven to be the QP's minimiser; otherwise
//! Clarabel solves the QP as before.
//!
//! The QP, in Clarabel's row order (module `qp`), is
//!
//! min ½xᵀHx + cᵀx  s.t.  a_i x = b_i (i < m₀),  a_i x ≤ b_i (i ≥ m₀).
//!
//! **The working set.** W is a set of inequality rows taken as equalities. For a given W the
//! equality-constrained QP over the m₀ equality rows and W is solved by the fast path's
//! Schur-complement solve ([`super::fast::kkt_point`]: M_W = M_eq + ρΣ_{i∈W} a_iᵀa_i and
//! A_W M_W⁻¹A_Wᵀ both factorised by Cholesky; it declines when A_W is rank deficient). That gives x and
//! multipliers y with Hx + c + A_Wᵀy = 0. Then, in this order:
//!
//! - a row of W with a negative multiplier (below −τ_d) leaves W (the most negative one);
//! - otherwise an inequality row outside W violated by more than τ_p joins W (the most
//!   violated one, relative to its scale);
//! - otherwise x is accepted.
//!
//! At most [`MAX_ROUNDS`] solves are made; then, or when a solve declines, Clarabel runs.
//! W starts each SQP run empty and is carried from one QP to the next, so on the iterations
//! of a barrier-active step, where the active set settles after the first QP, one solve
//! usually suffices.
//!
//! **Why an accepted x is the minimiser.** Before any solve, M_eq − ε·s·I is factorised by
//! Cholesky (M_eq = ½(H + Hᵀ) + ρA_eqᵀA_eq, s = max(1, ‖H‖_max), ρ = s / max(1, ‖A‖²_max) over
//! all rows, ε = 1e-10, the margin of the fast path), which
//! proves vᵀHv > 0 for every v ≠ 0 with A_eq v = 0: the QP is strictly convex on its feasible
//! set (every feasible direction lies in that null space). The accepted point satisfies the
//! KKT conditions of the QP with multipliers y on the equality rows, λ = max(y, 0) on W and 0
//! elsewhere: stationarity (checked below), primal feasibility (equality rows and W by the
//! solve, the other rows by the test above), dual feasibility (λ ≥ 0) and complementarity
//! (λ is nonzero only on rows of W, which hold with equality). For a convex QP a KKT point is
//! a global minimiser, and strict convexity makes it the unique one: it is the point Clarabel
//! approximates. The tolerances are rounding-level, far below Clarabel's own (residuals
//! 1e-10, gaps 1e-11, `qp::clarabel_settings`):
//!
//! - τ_p = 1e-12·(1 + |b_i| + Σ_j |a_ij x_j|) for the rows outside W;
//! - τ_d = 1e-12·(1 + max|y|) for the multipliers of W (one above −τ_d is clamped to 0);
//! - the stationarity residual ‖Hx + c + A_Wᵀλ‖∞ must be at most
//!   1e-10·max(1, ‖c‖∞, ‖Hx‖∞, ‖A_Wᵀλ‖∞), and the rows of the equalities and W must hold to
//!   1e-10·(1 + |b_i| + Σ_j |a_ij x_j|); a solve that misses either (an ill-conditioned KKT
//!   system) is declined.
//!
//! **What changes.** The answer is the exact minimiser to rounding instead of Clarabel's
//! interior-point approximation of it, so the SQP's iterates differ from the Clarabel-only
//! method by about Clarabel's tolerance, and its final answers by up to the SQP's own
//! tolerances (docs/solvers/sqp-clarabel.md gives the measured differences). The elastic QP,
//! the relaxation and the projection are still solved by Clarabel.

use nalgebra::{Cholesky, DMatrix, DVector};

use super::fast::{kkt_point, KktScratch, PD_MARGIN};
use super::qp::QpData;

/// KKT solves per QP before Clarabel takes over.
pub(super) const MAX_ROUNDS: usize = 8;
/// Primal and dual activity tolerances, relative to the rows' and multipliers' scale.
const ACTIVITY_TOL: f64 = 1e-12;
/// Residual tolerance of an accepted solve, relative to the terms' scale.
const RESIDUAL_TOL: f64 = 1e-10;

/// The working set and the last accepted answer.
#[derive(Debug, Default)]
pub(super) struct ActiveSetQp {
    /// Inequality rows (0-based among the ≤ rows) taken as equalities.
    working: Vec<usize>,
    /// The accepted x (n) and the multipliers in Clarabel's layout (m: y on the equality
    /// rows, λ on W, 0 elsewhere).
    x: Vec<f64>,
    z: Vec<f64>,
    /// QPs answered here, and QPs handed to Clarabel.
    solved: usize,
    declined: usize,
    /// The Schur-complement solve's buffers.
    kkt: KktScratch,
}

impl ActiveSetQp {
    /// Forget the working set (at the start of an SQP run, so that a run does not depend on
    /// earlier solves).
    pub(super) fn reset(&mut self) {
        self.working.clear();
    }

    /// QPs answered by the direct solve so far, and QPs it handed to Clarabel.
    pub(super) fn counts(&self) -> (usize, usize) {
        (self.solved, self.declined)
    }

    /// The accepted minimiser.
    pub(super) fn x(&self) -> &[f64] {
        &self.x
    }

    /// Its multipliers in Clarabel's layout (Hx + c + Aᵀz = 0, z ≥ 0 on the ≤ rows).
    pub(super) fn z(&self) -> &[f64] {
        &self.z
    }

    /// Try to solve `data` (module documentation); true when the answer is in `x` / `z`.
    pub(super) fn solve(&mut self, data: QpData<'_>) -> bool {
        let ok = self.try_solve(data);
        if ok {
            self.solved += 1;
        } else {
            self.declined += 1;
            self.working.clear();
        }
        ok
    }

    fn try_solve(&mut self, data: QpData<'_>) -> bool {
        let QpData { h, c, a, b, m_zero } = data;
        let (n, m) = (h.ncols(), a.nrows());
        if n == 0 || a.ncols() != n || b.len() != m || c.len() != n || m_zero > m {
            return false;
        }
        // One ρ for every working set: M_W = M_eq + ρ Σ_{i∈W} a_iᵀa_i.
        let h_scale = h.amax().max(1.0);
        let rho = if m == 0 {
            0.0
        } else {
            h_scale / a.amax().powi(2).max(1.0)
        };
        let mut m_eq = DMatrix::from_fn(n, n, |i, j| 0.5 * (h[(i, j)] + h[(j, i)]));
        add_gram(&mut m_eq, a, 0..m_zero, rho);
        if !strictly_convex(&m_eq, h_scale) {
            return false;
        }
        let m_in = m - m_zero;
        self.working.retain(|&k| k < m_in);
        for _ in 0..MAX_ROUNDS {
            let rows: Vec<usize> = (0..m_zero)
                .chain(self.working.iter().map(|&k| m_zero + k))
                .collect();
            let a_w = DMatrix::from_fn(rows.len(), n, |i, j| a[(rows[i], j)]);
            let b_w = DVector::from_fn(rows.len(), |i, _| b[rows[i]]);
            let sym = &mut self.kkt.sym;
            if sym.shape() == m_eq.shape() {
                sym.copy_from(&m_eq);
            } else {
                *sym = m_eq.clone();
            }
            add_gram(sym, a, self.working.iter().map(|&k| m_zero + k), rho);
            if !kkt_point(&mut self.kkt, rho, c, &a_w, &b_w) {
                return false;
            }
            let (x, y) = (&self.kkt.z, &self.kkt.y);
            // A row of W whose multiplier is negative leaves W.
            let y_scale = if y.is_empty() { 0.0 } else { y.amax() };
            let dual_tol = ACTIVITY_TOL * (1.0 + y_scale);
            let leaving = (0..self.working.len())
                .map(|w| (w, y[m_zero + w]))
                .filter(|&(_, v)| v < -dual_tol)
                .min_by(|p, q| p.1.total_cmp(&q.1));
            if let Some((w, _)) = leaving {
                self.working.remove(w);
                continue;
            }
            // Otherwise the most violated row outside W joins it.
            let entering = (0..m_in)
                .filter(|k| !self.working.contains(k))
                .filter_map(|k| {
                    let (r, scale) = residual(a, b, m_zero + k, x);
                    let excess = r / (1.0 + scale);
                    (excess > ACTIVITY_TOL).then_some((k, excess))
                })
                .max_by(|p, q| p.1.total_cmp(&q.1));
            if let Some((k, _)) = entering {
                self.working.push(k);
                continue;
            }
            let x = std::mem::replace(&mut self.kkt.z, DVector::zeros(0));
            let y = std::mem::replace(&mut self.kkt.y, DVector::zeros(0));
            let accepted = self.accept(data, &rows, &x, &y, dual_tol);
            (self.kkt.z, self.kkt.y) = (x, y);
            return accepted;
        }
        false
    }

    /// Check the residuals of the solve for `rows` and store the answer.
    fn accept(
        &mut self,
        data: QpData<'_>,
        rows: &[usize],
        x: &DVector<f64>,
        y: &DVector<f64>,
        dual_tol: f64,
    ) -> bool {
        let QpData { h, c, a, b, m_zero } = data;
        let mut z = vec![0.0; a.nrows()];
        for (i, &row) in rows.iter().enumerate() {
            z[row] = if row < m_zero {
                y[i]
            } else {
                // Above −τ_d (tested by the caller): clamped to the orthant.
                debug_assert!(y[i] >= -dual_tol);
                y[i].max(0.0)
            };
        }
        // Stationarity Hx + c + Aᵀz, with the scale of its terms.
        let hx = h * x;
        let zv = DVector::from_column_slice(&z);
        let atz = a.tr_mul(&zv);
        let stat = (&hx + c + &atz).amax();
        let scale = 1f64.max(c.amax()).max(hx.amax()).max(atz.amax());
        if !(stat <= RESIDUAL_TOL * scale) {
            return false;
        }
        let held = rows.iter().all(|&row| {
            let (r, scale) = residual(a, b, row, x);
            r.abs() <= RESIDUAL_TOL * (1.0 + scale)
        });
        if !held || !x.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.x.clear();
        self.x.extend_from_slice(x.as_slice());
        self.z = z;
        true
    }
}

/// a_i x − b_i of row `i`, and the row's scale |b_i| + Σ_j |a_ij x_j|.
fn residual(a: &DMatrix<f64>, b: &DVector<f64>, i: usize, x: &DVector<f64>) -> (f64, f64) {
    let (mut r, mut scale) = (-b[i], b[i].abs());
    for j in 0..x.len() {
        let t = a[(i, j)] * x[j];
        r += t;
        scale += t.abs();
    }
    (r, scale)
}

/// m += ρ Σ_{i ∈ rows} a_iᵀa_i (a_i the rows of `a`), kept exactly symmetric.
fn add_gram(m: &mut DMatrix<f64>, a: &DMatrix<f64>, rows: impl Iterator<Item = usize>, rho: f64) {
    let n = m.ncols();
    let rows: Vec<usize> = rows.collect();
    if rows.is_empty() {
        return;
    }
    for j in 0..n {
        for i in 0..=j {
            let mut v = 0.0;
            for &r in &rows {
                v += a[(r, i)] * a[(r, j)];
            }
            m[(i, j)] += rho * v;
            if i != j {
                m[(j, i)] += rho * v;
            }
        }
    }
}

/// Whether M_eq − ε·s·I is positive definite (Cholesky; M_eq = ½(H + Hᵀ) + ρA_eqᵀA_eq,
/// s = `scale` = max(1, ‖H‖_max), ε the fast path's margin): then vᵀHv > ε·s·‖v‖² > 0 for
/// every v ≠ 0 in the null space of A_eq.
fn strictly_convex(m_eq: &DMatrix<f64>, scale: f64) -> bool {
    let mut m = m_eq.clone();
    for i in 0..m.ncols() {
        m[(i, i)] -= PD_MARGIN * scale;
    }
    m.iter().all(|v| v.is_finite()) && Cholesky::new(m).is_some()
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::super::qp::{clarabel_settings, CachedQp, QpStatus};
    use super::*;

    fn qp<'a>(
        h: &'a DMatrix<f64>,
        c: &'a DVector<f64>,
        a: &'a DMatrix<f64>,
        b: &'a DVector<f64>,
        m_zero: usize,
    ) -> QpData<'a> {
        QpData { h, c, a, b, m_zero }
    }

    /// min ½‖x − p‖² s.t. x ≥ 0 (rows −x_i ≤ 0): the answer is max(p, 0), with multiplier
    /// max(−p, 0) on each row, from any working set.
    #[test]
    fn projection_onto_the_orthant_finds_its_active_set() {
        let p = DVector::from_vec(vec![1.0, -2.0, 0.5, -0.25]);
        let h = DMatrix::identity(4, 4);
        let c = -&p;
        let a = -DMatrix::identity(4, 4);
        let b = DVector::zeros(4);
        let mut s = ActiveSetQp::default();
        for start in [vec![], vec![0, 2], vec![1, 3], vec![0, 1, 2, 3]] {
            s.working = start;
            assert!(s.solve(qp(&h, &c, &a, &b, 0)));
            for i in 0..4 {
                assert!((s.x()[i] - p[i].max(0.0)).abs() < 1e-15);
                assert!((s.z()[i] - (-p[i]).max(0.0)).abs() < 1e-15);
            }
            let mut w = s.working.clone();
            w.sort_unstable();
            assert_eq!(w, vec![1, 3]);
        }
    }

    /// An equality and an inequality: min x² + y² s.t. x + y = 1, x ≤ 0.2. Unconstrained by
    /// the inequality the answer is (½, ½); with it, (0.2, 0.8) and λ from stationarity.
    #[test]
    fn equality_and_binding_inequality_satisfy_kkt() {
        let h = DMatrix::from_diagonal_element(2, 2, 2.0);
        let c = DVector::zeros(2);
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 0.0]);
        let b = DVector::from_vec(vec![1.0, 0.2]);
        let mut s = ActiveSetQp::default();
        assert!(s.solve(qp(&h, &c, &a, &b, 1)));
        let (x, z) = (s.x().to_vec(), s.z().to_vec());
        assert!((x[0] - 0.2).abs() < 1e-14 && (x[1] - 0.8).abs() < 1e-14);
        // 2x + y_eq + λ = 0, 2y + y_eq = 0: y_eq = −1.6, λ = 1.2.
        assert!((z[0] + 1.6).abs() < 1e-13 && (z[1] - 1.2).abs() < 1e-13);
        // Loosened, the bound is inactive: (½, ½) and λ = 0.
        let b = DVector::from_vec(vec![1.0, 0.7]);
        assert!(s.solve(qp(&h, &c, &a, &b, 1)));
        assert!((s.x()[0] - 0.5).abs() < 1e-14 && s.z()[1] == 0.0);
    }

    /// Declined: a Hessian that is not convex on the equalities' null space, and an
    /// infeasible pair of rows (the working set cannot settle).
    #[test]
    fn nonconvex_and_infeasible_qps_are_declined() {
        let h = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let c = DVector::zeros(2);
        let a = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let b = DVector::from_vec(vec![0.0]);
        let mut s = ActiveSetQp::default();
        assert!(!s.solve(qp(&h, &c, &a, &b, 1)));
        // x ≤ −1 and −x ≤ −1 (x ≥ 1).
        let h = DMatrix::identity(1, 1);
        let c = DVector::zeros(1);
        let a = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        let b = DVector::from_vec(vec![-1.0, -1.0]);
        assert!(!s.solve(qp(&h, &c, &a, &b, 0)));
        assert_eq!(s.counts(), (0, 2));
    }

    /// A strictly convex QP with a known feasible point: H = LLᵀ + 0.1·I, equality rows
    /// through x₀, inequality rows a_i x₀ + slack_i (slack ≥ 0, a quarter of them 0, so that
    /// some rows are active at x₀).
    fn random_qp(
        n: usize,
        m_zero: usize,
        m_in: usize,
        entries: &[f64],
    ) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>) {
        let mut it = entries.iter().copied().cycle();
        let l = DMatrix::from_fn(n, n, |_, _| it.next().unwrap_or(0.0));
        let h = &l * l.transpose() + DMatrix::identity(n, n) * 0.1;
        let c = DVector::from_fn(n, |_, _| it.next().unwrap_or(0.0));
        let x0 = DVector::from_fn(n, |_, _| it.next().unwrap_or(0.0));
        let m = m_zero + m_in;
        let a = DMatrix::from_fn(m, n, |_, _| it.next().unwrap_or(0.0));
        let ax0 = &a * &x0;
        let b = DVector::from_fn(m, |i, _| {
            let slack = it.next().unwrap_or(0.0).abs();
            if i < m_zero || i % 4 == 0 {
                ax0[i]
            } else {
                ax0[i] + slack
            }
        });
        (h, c, a, b)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Where the direct solve accepts, its x is Clarabel's to Clarabel's accuracy, and it
        /// satisfies the QP's KKT conditions measured here afresh; on these well-posed QPs
        /// it accepts nearly always.
        #[test]
        fn direct_answers_are_clarabels_and_satisfy_kkt(
            n in 2usize..8,
            m_zero in 0usize..3,
            m_in in 0usize..8,
            entries in proptest::collection::vec(-1.0f64..1.0, 64),
        ) {
            let m_zero = m_zero.min(n - 1);
            let (h, c, a, b) = random_qp(n, m_zero, m_in, &entries);
            let data = qp(&h, &c, &a, &b, m_zero);
            let mut direct = ActiveSetQp::default();
            let mut clarabel = CachedQp::new(clarabel_settings());
            prop_assert_eq!(clarabel.solve(data, true, &[]), QpStatus::Solved);
            if !direct.solve(data) {
                // Declined: rank-deficient working sets of random rows can occur.
                return Ok(());
            }
            let x = DVector::from_column_slice(direct.x());
            let z = DVector::from_column_slice(direct.z());
            let xc = DVector::from_column_slice(clarabel.x());
            let scale = 1.0 + xc.amax();
            prop_assert!((&x - &xc).amax() <= 1e-6 * scale, "x {x} against Clarabel's {xc}");
            // KKT: stationarity, feasibility, signs, complementarity.
            let stat = (&h * &x + &c + a.tr_mul(&z)).amax();
            prop_assert!(stat <= 1e-9 * (1.0 + c.amax() + h.amax() * x.amax()));
            let r = &a * &x - &b;
            for i in 0..a.nrows() {
                let tol = 1e-9 * (1.0 + b[i].abs() + a.row(i).abs().sum() * x.amax());
                if i < m_zero {
                    prop_assert!(r[i].abs() <= tol);
                } else {
                    prop_assert!(r[i] <= tol && z[i] >= 0.0);
                    prop_assert!(z[i] == 0.0 || r[i].abs() <= tol);
                }
            }
        }
    }

    /// The property above is not vacuous: on 200 QPs of the same family (seeded), the direct
    /// solve accepts most of them.
    #[test]
    fn the_direct_solve_accepts_most_well_posed_qps() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let (mut accepted, total) = (0, 200);
        for k in 0..total {
            let (n, m_zero, m_in) = (2 + k % 6, k % 3 % (1 + k % 6), k % 8);
            let entries: Vec<f64> = (0..64).map(|_| next()).collect();
            let (h, c, a, b) = random_qp(n, m_zero, m_in, &entries);
            let mut direct = ActiveSetQp::default();
            if direct.solve(qp(&h, &c, &a, &b, m_zero)) {
                accepted += 1;
            }
        }
        println!("accepted {accepted} of {total}");
        assert!(accepted * 10 >= total * 8, "accepted {accepted} of {total}");
    }
}
