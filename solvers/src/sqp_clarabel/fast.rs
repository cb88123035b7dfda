//! The fast path: the equality-constrained QP solved directly, accepted without Clarabel
//! when it leaves every inequality inactive.
//!
//! Without a nonlinear objective term or nonlinear equalities, the problem is
//!
//! min φ(z) = ½zᵀPz + qᵀz  s.t.  A_eq z = b_eq,  A_in z ≤ b_in,  g(z) ≥ 0.
//!
//! Let E = {z : A_eq z = b_eq} and z* the KKT point of min φ over E: P z* + q + A_eqᵀ y = 0,
//! A_eq z* = b_eq. The fast path accepts z* when, checked at z* itself,
//!
//! 1. P + ρ A_eqᵀA_eq − ε·s·I is positive definite (a Cholesky factorisation succeeds;
//!    s = max(1, ‖P‖_max), ε = 1e-10, the same margin as the SQP's reduced-Hessian test),
//! 2. every linear inequality holds with a margin: (A_in z*)_i ≤ b_in,i − μ(1 + |b_in,i|),
//! 3. every nonlinear inequality (the barrier) holds with a margin: g_j(z*) ≥ μ,
//! 4. and the KKT test of the whole problem passes with y_in = 0, y_g = 0 (the same
//!    verdict as every other answer of the backend),
//!
//! μ = 10·`feas_tol`.
//!
//! **The barrier's certificate.** Condition 3 is read from
//! [`NlpProblem::nonlinear_lower_bound`] when the problem proves g_j(z*) ≥ μ without
//! evaluating the rows (the barrier's Weyl bound on small trusses, `truss_opt::Barrier`, module
//! docs, "Inactivity certificate"): the spectrum of R(x⁺) and the rows' gradients are then not
//! computed. With y_g = 0 the gradients enter neither stationarity nor complementarity, so
//! condition 4 and the answer (z*, y) are the same bit for bit; without a proof the rows are
//! evaluated as before.
//!
//! **Order.** The fast path is tried before the start point is evaluated (phase 0): its
//! answer does not depend on the start, so when it answers, the start's evaluation (the
//! barrier's rows at ẋ = 0 included) is not needed.
//!
//! **Why z* is then optimal.** (1) gives, for every v ≠ 0 with A_eq v = 0,
//! vᵀPv = vᵀ(P + ρA_eqᵀA_eq)v > ε·s·‖v‖² > 0: P is positive definite on the null space of
//! A_eq. For any z ∈ E, v = z − z* lies in that null space, and
//! φ(z) − φ(z*) = (Pz* + q)ᵀv + ½vᵀPv = −yᵀA_eq v + ½vᵀPv = ½vᵀPv > 0 for z ≠ z*: z* is the
//! unique global minimiser of φ over E. The feasible set F of the whole problem is a subset
//! of E, and by (2)–(3) z* ∈ F, so z* is the unique global minimiser over F too, whatever the
//! shape of g; it is the minimiser of phase 0a's relaxation (E with the linear inequalities)
//! as well, which the full method would return from Clarabel. The multipliers (y, 0, 0)
//! satisfy the problem's KKT conditions exactly in exact arithmetic (complementarity holds
//! with every inequality inactive), and (4) confirms it in floating point. The margins in
//! (2)–(3) are not needed for the argument; they keep a row that is active up to rounding
//! (where the direct solve and the conic solver could disagree about activity) on the full
//! method.
//!
//! **The solve.** With M = P + ρA_eqᵀA_eq (ρ = s / max(1, ‖A_eq‖²_max)) and
//! r = −q + ρA_eqᵀb_eq, the KKT system is M z + A_eqᵀy = r, A_eq z = b_eq (the added term
//! ρA_eqᵀ(A_eq z − b_eq) vanishes on E), so y solves (A_eq M⁻¹A_eqᵀ) y = A_eq M⁻¹ r − b_eq and
//! z* = M⁻¹(r − A_eqᵀ y): two dense Cholesky factorisations, of M (n × n) and of the Schur
//! complement (m_eq × m_eq; it fails, and the full method runs, when A_eq is rank deficient).
//!
//! **Sparse problems** (`NlpProblem::is_sparse`, the large-truss storage): the same test from
//! the problem's CSC data, at any size. M = P + ρA_eqᵀA_eq is assembled sparse (one outer
//! product per row of A_eq) and condition 1 is a sparse Cholesky of M − ε·s·I (faer); z* and y
//! come from one sparse LU of the KKT matrix [M A_eqᵀ; A_eq 0] (n + m_eq square; singular
//! when A_eq is rank deficient, and then the full method runs), which avoids the dense
//! m_eq × m_eq Schur complement. Conditions 2–4 are checked as on the dense path. The
//! symbolic analyses are kept while the two patterns hold. It is tried from
//! [`SPARSE_FAST_MIN_VARS`] = 2000 variables on: measured with `step_phases … closed-loop`
//! (sqp-clarabel, one core, whole step), it is slower than the full method below that (strip-101
//! 3.0 against 1.6 ms, strip-201 4.0 against 2.5 ms, octahedron-chain-85 10.1 against 3.8 ms:
//! the sparse LU of the indefinite KKT matrix fills in), about even at strip-501 (n = 1506:
//! 9.3 against 9.9 ms) and faster at strip-1001 (n = 3006: 34 against 53 ms), where Clarabel's
//! interior-point iterations over the 4000 roller-limit rows dominate the full method.
//!
//! **Size.** On dense problems the path is tried below [`FAST_MAX_VARS`] variables only. Dense, its cost grows
//! as n²·m_eq (forming A_eqᵀA_eq, the solves with A_eqᵀ), while Clarabel factorises the
//! relaxation sparse. Measured with the limit lifted (medians of 21 interleaved solves, one
//! thread, nominal pose): strip-101 (n = 306, m_eq = 106) 31.7 ms against 18.5 ms for the
//! full method, forming A_eqᵀA_eq alone 3–6 ms; the testbed 0.135 ms against 0.139 ms. So
//! large problems run the full method; a sparse assembly of M would be needed to gain there. A sparse assembly of M would lift the limit.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, Lu, SymbolicLlt, SymbolicLu};
use faer::sparse::{SparseColMat, SymbolicSparseColMatRef, Triplet};
use nalgebra::{Cholesky, DMatrix, DVector};
use truss_opt::{CscMatrix, NlpProblem, Status};

use super::SqpClarabel;

/// Positive-definiteness margin of M, relative to max(1, ‖P‖_max).
pub(super) const PD_MARGIN: f64 = 1e-10;
/// Inactivity margin, in units of `feas_tol`.
const MARGIN_FEAS_TOLS: f64 = 10.0;
/// Largest problem (variables) the fast path is tried on (module documentation, **Size**).
pub(super) const FAST_MAX_VARS: usize = 100;
/// Smallest sparse problem (variables) the sparse fast path is tried on (module
/// documentation, **Sparse problems**).
pub const SPARSE_FAST_MIN_VARS: usize = 2000;

impl SqpClarabel {
    /// Try the fast path (module documentation). On success the answer is in `ws.cur` with
    /// its multipliers in `ws.yqp`, and true is returned; otherwise nothing the full method
    /// reads has changed (`ws.trial` and `ws.yqp` are overwritten before use there).
    pub(super) fn fast_path(&mut self, problem: &dyn NlpProblem) -> bool {
        let lay = self.ws.lay;
        if !self.fast_path
            || problem.has_nonlinear_objective()
            || lay.m_h > 0
            || lay.n == 0
            || (lay.n >= FAST_MAX_VARS && !(problem.is_sparse() && lay.n >= SPARSE_FAST_MIN_VARS))
        {
            return false;
        }
        let solved = if problem.is_sparse() {
            match equality_qp_sparse(
                &problem.p_csc(),
                problem.q(),
                &problem.a_eq_csc(),
                problem.b_eq(),
                &mut self.fast_symbolic,
            ) {
                Some((z, y)) => {
                    self.kkt.z = z;
                    self.kkt.y = y;
                    true
                }
                None => false,
            }
        } else {
            equality_qp(
                problem.p(),
                problem.q(),
                problem.a_eq(),
                problem.b_eq(),
                &mut self.kkt,
            )
        };
        if !solved {
            return false;
        }
        let margin = MARGIN_FEAS_TOLS * self.settings.feas_tol;
        let ws = &mut self.ws;
        ws.trial.z.copy_from(&self.kkt.z);
        // The rows' own proof of inactivity, where the problem has one, stands for condition
        // 3 (module docs, "The barrier's certificate").
        if !ws.trial.evaluate_inactive(problem, margin) {
            return false;
        }
        let b_in = problem.b_ineq();
        // Rows with b_in = +∞ have r_in = −∞ and pass.
        let linear_inactive = ws
            .trial
            .r_in
            .iter()
            .zip(b_in.iter())
            .all(|(r, b)| *r <= -margin * (1.0 + b.abs()) || *b == f64::INFINITY);
        let barrier_inactive = ws.trial.g.iter().all(|&g| g >= margin);
        if !(linear_inactive && barrier_inactive) {
            return false;
        }
        ws.yqp.eq.copy_from(&self.kkt.y);
        ws.yqp.ineq.fill(0.0);
        ws.yqp.g.fill(0.0);
        ws.yqp.h.fill(0.0);
        let (stat, comp) = ws.trial.kkt_residuals(problem, &ws.yqp, &mut ws.hs);
        let feas = ws.trial.viol_max;
        if self.verdict(feas, stat, comp, Status::NumericalFailure) != Status::Solved {
            return false;
        }
        let ws = &mut self.ws;
        std::mem::swap(&mut ws.cur, &mut ws.trial);
        self.fast_path_taken += 1;
        true
    }
}

/// Buffers of the dense equality-QP solve ([`equality_qp`], [`kkt_point`]), kept across
/// calls: once they have the problem's sizes, a solve allocates nothing. The answer is left
/// in `z` and `y`.
#[derive(Debug)]
pub(super) struct KktScratch {
    /// P + ρAᵀA, then its shifted copy for the margin test.
    m: DMatrix<f64>,
    /// M = ½(P + Pᵀ) + ρAᵀA, factorised in place by [`kkt_point`] (the caller fills it
    /// before calling [`kkt_point`] directly).
    pub(super) sym: DMatrix<f64>,
    r: DVector<f64>,
    minv_r: DVector<f64>,
    minv_at: DMatrix<f64>,
    schur: DMatrix<f64>,
    tmp: DVector<f64>,
    /// The KKT point: z* (n) and the equality multipliers y (m_eq).
    pub(super) z: DVector<f64>,
    pub(super) y: DVector<f64>,
    /// Whether the Schur product is computed by [`product_into`] (no allocation, about
    /// 1 µs slower on the testbed than matrixmultiply's kernels, which allocate per call):
    /// on for the fast path, the routine step; off for the active-set solves of the
    /// barrier-binding steps, which allocate elsewhere anyway.
    in_place_product: bool,
}

impl KktScratch {
    /// Empty buffers, the Schur product computed without allocating (the fast path's).
    pub(super) fn allocation_free() -> Self {
        Self {
            in_place_product: true,
            ..Self::default()
        }
    }
}

impl Default for KktScratch {
    fn default() -> Self {
        let empty = || DMatrix::zeros(0, 0);
        Self {
            m: empty(),
            sym: empty(),
            r: DVector::zeros(0),
            minv_r: DVector::zeros(0),
            minv_at: empty(),
            schur: empty(),
            tmp: DVector::zeros(0),
            z: DVector::zeros(0),
            y: DVector::zeros(0),
            in_place_product: false,
        }
    }
}

/// `v` with `n` entries, reallocated only when its length differs (the entries are then
/// overwritten by the caller).
pub(super) fn sized_vector(v: &mut DVector<f64>, n: usize) {
    if v.len() != n {
        *v = DVector::zeros(n);
    }
}

/// `m` with shape `r` × `c`, reallocated only when the shape differs.
pub(super) fn sized_matrix(m: &mut DMatrix<f64>, r: usize, c: usize) {
    if m.shape() != (r, c) {
        *m = DMatrix::zeros(r, c);
    }
}

/// nalgebra's `DMatrix` product `a * b` into `out` (sized by the caller), bit for bit,
/// without allocating.
///
/// nalgebra hands a product whose four dimensions all exceed 5 to matrixmultiply, which
/// allocates a packing buffer on every call. Its x86-64 FMA kernels (AVX2 + FMA, and
/// AVX-512) compute each entry as one fused multiply-add chain over k in order, from +0,
/// when k is at most its depth block (256) and the output is not scaled (α = 1, β = 0):
/// `acc = a[i,k].mul_add(b[k,j], acc)`, which is what is done here on such a machine (the
/// same run-time detection as matrixmultiply). Anywhere else (another architecture, no FMA,
/// deeper products) nalgebra's own product runs, allocation included. Tested bit for bit
/// against `a * b` (`tests::product_into_is_nalgebras_product_bit_for_bit`).
pub(super) fn product_into(a: &DMatrix<f64>, b: &DMatrix<f64>, out: &mut DMatrix<f64>) {
    let (m, k, p) = (a.nrows(), a.ncols(), b.ncols());
    let packed = m > 5 && k > 5 && p > 5;
    if packed && k <= 256 && fma_kernels() && b.nrows() == k && out.shape() == (m, p) {
        // Column j of the output accumulates a's columns in k order, so each entry's chain
        // runs over k in order as in the kernel. A zero a[i, l] against a finite b[l, j]
        // adds ±0 to an accumulator that is never −0 (it starts at +0, and a sum that
        // rounds to zero is +0), which leaves it unchanged: that term is skipped (A holds
        // the equality rows, mostly zeros).
        let (a, b, out) = (a.as_slice(), b.as_slice(), out.as_mut_slice());
        for j in 0..p {
            let acc = &mut out[j * m..(j + 1) * m];
            acc.fill(0.0);
            for (l, &blj) in b[j * k..(j + 1) * k].iter().enumerate() {
                let column = &a[l * m..(l + 1) * m];
                let finite = blj.is_finite();
                for (x, &ail) in acc.iter_mut().zip(column) {
                    if ail != 0.0 || !finite {
                        *x = ail.mul_add(blj, *x);
                    }
                }
            }
        }
    } else {
        out.gemm(1.0, a, b, 0.0);
    }
}

/// Whether matrixmultiply's f64 kernels on this machine are its fused ones (module
/// documentation of [`product_into`]).
fn fma_kernels() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
            || (std::arch::is_x86_feature_detected!("fma")
                && std::arch::is_x86_feature_detected!("avx2"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The KKT point (z*, y) of min ½zᵀPz + qᵀz s.t. A z = b, when P + ρAᵀA is positive
/// definite with margin and A has full row rank (module documentation): true with the
/// answer in `sc.z`, `sc.y`; false otherwise.
pub(super) fn equality_qp(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    sc: &mut KktScratch,
) -> bool {
    let n = p.ncols();
    let s = p.amax().max(1.0);
    let rho = if a.nrows() == 0 {
        0.0
    } else {
        s / a.amax().powi(2).max(1.0)
    };
    sized_matrix(&mut sc.m, n, n);
    sc.m.copy_from(p);
    if a.nrows() > 0 {
        sc.m.gemm_tr(rho, a, a, 1.0);
    }
    // sym = ½(M + Mᵀ), entry by entry (the same operations as `(&m + m.transpose()) * 0.5`).
    sized_matrix(&mut sc.sym, n, n);
    for j in 0..n {
        for i in 0..n {
            sc.sym[(i, j)] = (sc.m[(i, j)] + sc.m[(j, i)]) * 0.5;
        }
    }
    sc.m.copy_from(&sc.sym);
    for i in 0..n {
        sc.m[(i, i)] -= PD_MARGIN * s;
    }
    let Some(chol) = Cholesky::new(std::mem::replace(&mut sc.m, DMatrix::zeros(0, 0))) else {
        return false;
    };
    sc.m = chol.unpack_dirty();
    kkt_point(sc, rho, q, a, b)
}

/// The KKT point of min ½zᵀPz + qᵀz s.t. A z = b from M = ½(P + Pᵀ) + ρAᵀA (`sc.sym`, module
/// documentation, **The solve**), without the margin test of [`equality_qp`]: false when M
/// or the Schur complement is not positive definite (A rank deficient) or the answer is not
/// finite; true with the answer in `sc.z`, `sc.y`. `sc.sym` is overwritten by its factor.
pub(super) fn kkt_point(
    sc: &mut KktScratch,
    rho: f64,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> bool {
    let (n, m) = (sc.sym.nrows(), a.nrows());
    let Some(chol) = Cholesky::new(std::mem::replace(&mut sc.sym, DMatrix::zeros(0, 0))) else {
        return false;
    };
    sized_vector(&mut sc.r, n);
    sc.r.copy_from(q);
    sc.r.neg_mut();
    if m > 0 {
        sc.r.gemv_tr(rho, a, b, 1.0);
    }
    sized_vector(&mut sc.minv_r, n);
    sc.minv_r.copy_from(&sc.r);
    chol.solve_mut(&mut sc.minv_r);
    if m == 0 {
        sc.sym = chol.unpack_dirty();
        sized_vector(&mut sc.z, n);
        sc.z.copy_from(&sc.minv_r);
        sized_vector(&mut sc.y, 0);
        return sc.z.iter().all(|v| v.is_finite());
    }
    sized_matrix(&mut sc.minv_at, n, m);
    a.transpose_to(&mut sc.minv_at);
    chol.solve_mut(&mut sc.minv_at);
    sc.sym = chol.unpack_dirty();
    // The Schur complement A M⁻¹Aᵀ, symmetrised entry by entry (as `(&s + s.transpose()) * 0.5`).
    sized_matrix(&mut sc.schur, m, m);
    if sc.in_place_product {
        product_into(a, &sc.minv_at, &mut sc.schur);
    } else {
        sc.schur.gemm(1.0, a, &sc.minv_at, 0.0);
    }
    for j in 0..m {
        for i in 0..j {
            let v = (sc.schur[(i, j)] + sc.schur[(j, i)]) * 0.5;
            sc.schur[(i, j)] = v;
            sc.schur[(j, i)] = v;
        }
    }
    // y = (A M⁻¹Aᵀ)⁻¹ (A M⁻¹ r − b).
    sized_vector(&mut sc.y, m);
    sc.y.gemm(1.0, a, &sc.minv_r, 0.0);
    sc.y -= b;
    let Some(schur) = Cholesky::new(std::mem::replace(&mut sc.schur, DMatrix::zeros(0, 0))) else {
        return false;
    };
    schur.solve_mut(&mut sc.y);
    sc.schur = schur.unpack_dirty();
    // z = M⁻¹r − M⁻¹Aᵀ y.
    sized_vector(&mut sc.tmp, n);
    sc.tmp.gemm(1.0, &sc.minv_at, &sc.y, 0.0);
    sized_vector(&mut sc.z, n);
    sc.z.copy_from(&sc.minv_r);
    sc.z -= &sc.tmp;
    sc.z.iter().all(|v| v.is_finite()) && sc.y.iter().all(|v| v.is_finite())
}

/// [`equality_qp`] from CSC data (module documentation, **Sparse problems**): the KKT point
/// (z*, y) when P + ρAᵀA is positive definite with margin and the KKT matrix is nonsingular.
pub(super) fn equality_qp_sparse(
    p: &CscMatrix,
    q: &DVector<f64>,
    a: &CscMatrix,
    b: &DVector<f64>,
    cache: &mut Option<FastSymbolic>,
) -> Option<(DVector<f64>, DVector<f64>)> {
    let (n, m) = (p.ncols, a.nrows);
    if p.nrows != n || a.ncols != n || q.len() != n || b.len() != m {
        return None;
    }
    let amax = |v: &[f64]| v.iter().fold(0.0_f64, |x, y| x.max(y.abs()));
    let s = amax(&p.nzval).max(1.0);
    let rho = if m == 0 {
        0.0
    } else {
        s / amax(&a.nzval).powi(2).max(1.0)
    };
    // The rows of A (from its columns), for ρAᵀA = ρ Σ_rows a_rowᵀ a_row.
    let mut rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); m];
    for j in 0..n {
        for k in a.colptr[j]..a.colptr[j + 1] {
            rows[a.rowval[k]].push((j, a.nzval[k]));
        }
    }
    // M's lower triangle, and the KKT matrix [M Aᵀ; A 0] in full.
    let mut m_lower: Vec<Triplet<usize, usize, f64>> = Vec::new();
    let mut kkt: Vec<Triplet<usize, usize, f64>> = Vec::new();
    let mut push_m = |i: usize, j: usize, v: f64| {
        kkt.push(Triplet::new(i, j, v));
        if i >= j {
            m_lower.push(Triplet::new(i, j, v));
        }
    };
    for j in 0..n {
        for k in p.colptr[j]..p.colptr[j + 1] {
            // Symmetrised: ½(P + Pᵀ), both triangles stored.
            let (i, v) = (p.rowval[k], 0.5 * p.nzval[k]);
            push_m(i, j, v);
            push_m(j, i, v);
        }
    }
    for row in &rows {
        for &(i, vi) in row {
            for &(j, vj) in row {
                push_m(i, j, rho * vi * vj);
            }
        }
    }
    let mut shifted = m_lower.clone();
    for i in 0..n {
        shifted.push(Triplet::new(i, i, -PD_MARGIN * s));
    }
    let shifted = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &shifted).ok()?;
    for (i, row) in rows.iter().enumerate() {
        for &(j, v) in row {
            kkt.push(Triplet::new(n + i, j, v));
            kkt.push(Triplet::new(j, n + i, v));
        }
    }
    let kkt = SparseColMat::<usize, f64>::try_new_from_triplets(n + m, n + m, &kkt).ok()?;
    // The symbolic analyses depend on the two patterns only (the same at every step of a
    // truss): kept and reused while both patterns are unchanged.
    let same = cache
        .as_ref()
        .is_some_and(|c| c.matches(shifted.symbolic(), kkt.symbolic()));
    if !same {
        *cache = Some(FastSymbolic::new(shifted.symbolic(), kkt.symbolic())?);
    }
    let sym = cache.as_ref()?;
    // Condition 1: M − ε·s·I positive definite.
    Llt::try_new_with_symbolic(sym.llt.clone(), shifted.as_ref(), faer::Side::Lower).ok()?;
    // r = −q + ρAᵀb, then [M Aᵀ; A 0] [z; y] = [r; b].
    let mut rhs = vec![0.0; n + m];
    for i in 0..n {
        rhs[i] = -q[i];
    }
    for (r, row) in rows.iter().enumerate() {
        for &(j, v) in row {
            rhs[j] += rho * v * b[r];
        }
        rhs[n + r] = b[r];
    }
    let lu = Lu::try_new_with_symbolic(sym.lu.clone(), kkt.as_ref()).ok()?;
    lu.solve_in_place(faer::MatMut::from_column_major_slice_mut(
        &mut rhs,
        n + m,
        1,
    ));
    let z = DVector::from_column_slice(&rhs[..n]);
    let y = DVector::from_column_slice(&rhs[n..]);
    (z.iter().all(|v| v.is_finite()) && y.iter().all(|v| v.is_finite())).then_some((z, y))
}

/// The sparse fast path's symbolic Cholesky of M and symbolic LU of the KKT matrix, with the
/// patterns they were computed for.
pub(super) struct FastSymbolic {
    m_pattern: (Vec<usize>, Vec<usize>),
    k_pattern: (Vec<usize>, Vec<usize>),
    llt: SymbolicLlt<usize>,
    lu: SymbolicLu<usize>,
}

impl std::fmt::Debug for FastSymbolic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FastSymbolic")
            .field("m_nnz", &self.m_pattern.1.len())
            .field("kkt_nnz", &self.k_pattern.1.len())
            .finish_non_exhaustive()
    }
}

fn pattern(s: SymbolicSparseColMatRef<'_, usize>) -> (Vec<usize>, Vec<usize>) {
    (s.col_ptr().to_vec(), s.row_idx().to_vec())
}

impl FastSymbolic {
    fn new(
        m: SymbolicSparseColMatRef<'_, usize>,
        k: SymbolicSparseColMatRef<'_, usize>,
    ) -> Option<Self> {
        Some(Self {
            m_pattern: pattern(m),
            k_pattern: pattern(k),
            llt: SymbolicLlt::try_new(m, faer::Side::Lower).ok()?,
            lu: SymbolicLu::try_new(k).ok()?,
        })
    }

    fn matches(
        &self,
        m: SymbolicSparseColMatRef<'_, usize>,
        k: SymbolicSparseColMatRef<'_, usize>,
    ) -> bool {
        let same = |p: &(Vec<usize>, Vec<usize>), s: SymbolicSparseColMatRef<'_, usize>| {
            p.0.as_slice() == s.col_ptr() && p.1.as_slice() == s.row_idx()
        };
        same(&self.m_pattern, m) && same(&self.k_pattern, k)
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    /// The allocating implementation of [`equality_qp`] before its buffers were kept (session
    /// 14), verbatim: the buffered solve must reproduce it bit for bit.
    fn reference(
        p: &DMatrix<f64>,
        q: &DVector<f64>,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
    ) -> Option<(DVector<f64>, DVector<f64>)> {
        let n = p.ncols();
        let s = p.amax().max(1.0);
        let rho = if a.nrows() == 0 {
            0.0
        } else {
            s / a.amax().powi(2).max(1.0)
        };
        let mut m = p.clone();
        if a.nrows() > 0 {
            m.gemm_tr(rho, a, a, 1.0);
        }
        let sym = (&m + m.transpose()) * 0.5;
        let mut shifted = sym.clone();
        for i in 0..n {
            shifted[(i, i)] -= PD_MARGIN * s;
        }
        Cholesky::new(shifted)?;
        let chol = Cholesky::new(sym)?;
        let mut r = -q;
        if a.nrows() > 0 {
            r.gemv_tr(rho, a, b, 1.0);
        }
        let minv_r = chol.solve(&r);
        if a.nrows() == 0 {
            return minv_r
                .iter()
                .all(|v| v.is_finite())
                .then(|| (minv_r, DVector::zeros(0)));
        }
        let minv_at = chol.solve(&a.transpose());
        let schur = a * &minv_at;
        let schur = (&schur + schur.transpose()) * 0.5;
        let rhs = a * &minv_r - b;
        let y = Cholesky::new(schur)?.solve(&rhs);
        let z = minv_r - minv_at * &y;
        (z.iter().all(|v| v.is_finite()) && y.iter().all(|v| v.is_finite())).then_some((z, y))
    }

    fn bits(v: &DVector<f64>) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Random QPs: P = LLᵀ + shift·I (shift < 0 makes some indefinite, declined), A with
    /// `m` rows (a repeated row makes it rank deficient, declined).
    fn qp_data() -> impl Strategy<Value = (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>)>
    {
        (1usize..14, 0usize..10, -0.5f64..2.0, any::<bool>()).prop_flat_map(
            |(n, m, shift, repeat)| {
                let m = m.min(n);
                (
                    proptest::collection::vec(-1.0f64..1.0, n * n),
                    proptest::collection::vec(-3.0f64..3.0, n),
                    proptest::collection::vec(-2.0f64..2.0, m * n),
                    proptest::collection::vec(-1.0f64..1.0, m),
                )
                    .prop_map(move |(l, q, a, b)| {
                        let l = DMatrix::from_vec(n, n, l);
                        let p = &l * l.transpose() + DMatrix::identity(n, n) * shift;
                        let mut a = DMatrix::from_vec(m, n, a);
                        if repeat && m > 1 {
                            let row = a.row(0).into_owned();
                            a.set_row(m - 1, &row);
                        }
                        (p, DVector::from_vec(q), a, DVector::from_vec(b))
                    })
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        /// The buffered solve equals the allocating one bit for bit, accepts and declines
        /// the same QPs, and gives the same bits again when its buffers are reused at other
        /// sizes (one scratch for every case of a run, and each case solved twice).
        #[test]
        fn buffered_equality_qp_is_the_allocating_one_bit_for_bit(
            cases in proptest::collection::vec(qp_data(), 1..4)
        ) {
            // Both products: nalgebra's (the active-set solves) and the in-place one (the
            // fast path).
            for mut sc in [KktScratch::default(), KktScratch::allocation_free()] {
                for (p, q, a, b) in &cases {
                    let want = reference(p, q, a, b);
                    for _ in 0..2 {
                        let got = equality_qp(p, q, a, b, &mut sc);
                        prop_assert_eq!(got, want.is_some());
                        if let Some((z, y)) = &want {
                            prop_assert_eq!(bits(&sc.z), bits(z));
                            prop_assert_eq!(bits(&sc.y), bits(y));
                        }
                    }
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        /// [`product_into`] is nalgebra's `a * b` bit for bit, on both sides of nalgebra's
        /// matrixmultiply threshold (dimensions 1..40) and with entries of mixed scales.
        #[test]
        fn product_into_is_nalgebras_product_bit_for_bit(
            (m, k, p) in (1usize..40, 1usize..40, 1usize..40),
            seed in any::<u64>(),
        ) {
            let entry = |i: usize, j: usize, salt: u64| {
                let h = (i as u64 * 0x9E37_79B9 + j as u64 * 0x85EB_CA6B + salt + seed)
                    .wrapping_mul(0xC2B2_AE35);
                let unit = (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                unit * 10f64.powi(((h >> 3) % 7) as i32 - 3)
            };
            // About half of a's entries zero (as in the equality rows it multiplies).
            let a = DMatrix::from_fn(m, k, |i, j| {
                if entry(i, j, 3) > 0.0 { entry(i, j, 1) } else { 0.0 }
            });
            let b = DMatrix::from_fn(k, p, |i, j| entry(i, j, 2));
            let want = &a * &b;
            let mut got = DMatrix::from_element(m, p, f64::NAN);
            product_into(&a, &b, &mut got);
            prop_assert_eq!(
                got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                want.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
        }
    }

    /// On this machine the fused path is the one taken (else the property above would only
    /// compare nalgebra with itself): matrixmultiply's f64 kernels are its FMA ones.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_fused_path_is_exercised_where_the_machine_has_fma() {
        if std::arch::is_x86_feature_detected!("fma") {
            assert!(fma_kernels());
        }
    }

    /// The property above is not vacuous: the strategy's QPs are both accepted and declined.
    #[test]
    fn the_strategy_draws_accepted_and_declined_qps() {
        use proptest::strategy::ValueTree;
        use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
        let mut runner = TestRunner::new_with_rng(
            Config::default(),
            TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
        );
        let strategy = qp_data();
        let (mut accepted, mut declined) = (0, 0);
        for _ in 0..200 {
            let Ok(tree) = strategy.new_tree(&mut runner) else {
                continue;
            };
            let (p, q, a, b) = tree.current();
            if reference(&p, &q, &a, &b).is_some() {
                accepted += 1;
            } else {
                declined += 1;
            }
        }
        assert!(
            accepted >= 40 && declined >= 20,
            "{accepted} accepted, {declined} declined"
        );
    }
}
