//! Assembly: objective + pieces → one backend-neutral problem per step.
//!
//! Variables z = [ẋ; extra variables of each piece]. The problem is
//!
//! min ½ zᵀ P z + qᵀ z   s.t.   A_eq z = b_eq,   A_in z ≤ b_in,   g(z) ≥ 0,
//!
//! with the rows of each piece stacked in the order the pieces were added. Buffers are
//! allocated once and refilled by [`Problem::set_state`] while the row counts are unchanged.

use std::borrow::Cow;
use std::ops::Range;
use std::sync::{Mutex, OnceLock};

use nalgebra::{DMatrix, DVector};
use truss_model::Truss;

use crate::piece::{LinearRowsMut, RowCounts, SparseObjectiveMut, SparseRowsMut, VarLayout};
use crate::sparse::{CscMatrix, Triplets};
use crate::{
    ConstraintSet, LengthRateObjective, Objective, OptError, Result, StepContext, StepInput,
};

/// True when every entry is finite (its exponent bits are not all ones), by a branch-free
/// integer reduction that the compiler vectorises.
pub(crate) fn all_finite(values: &[f64]) -> bool {
    const EXP: u64 = 0x7ff0_0000_0000_0000;
    values
        .iter()
        .fold(0u64, |acc, &v| acc | u64::from(v.to_bits() & EXP == EXP))
        == 0
}

/// True when every entry is exactly zero (either sign), by the same kind of reduction.
pub(crate) fn all_zero(values: &[f64]) -> bool {
    values.iter().fold(0u64, |acc, &v| acc | (v.to_bits() << 1)) == 0
}

/// Which rows of the stacked problem belong to one piece.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PieceRows {
    /// Rows of A_eq.
    pub eq: Range<usize>,
    /// Rows of A_in.
    pub ineq: Range<usize>,
    /// Rows of g.
    pub nonlinear: Range<usize>,
    /// The piece's variable layout.
    pub vars: VarLayout,
}

/// From this many coordinates (D·N) on, [`Storage::Auto`] stores the problem sparse (on the
/// large-truss path only). Measured with sqp-clarabel, whole step, medians (docs/performance.md,
/// "Sparse problem data"): sparse is slower below about 100 coordinates, where the triplet
/// assembly costs more than filling small dense matrices (strip-21, 66 coordinates: 428 µs
/// sparse against 420 µs dense; octahedron-chain-8, 81: 852 against 808; strip-31, 96: 730
/// against 714), and faster from about 120 on (strip-41, 126: 433 against 489;
/// octahedron-chain-16, 153: 1 197 against 1 232; octahedron-chain-24, 225: 1 496 against
/// 1 679).
pub const SPARSE_STORAGE_MIN_COORDS: usize = 120;

/// How [`Problem`] stores the assembled matrices P, A_eq and A_in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Storage {
    /// [`Storage::Sparse`] on the large-truss path ([`truss_model::Truss::uses_sparse`]:
    /// D·N ≥ [`truss_model::SPARSE_MIN_COORDS`] under the truss's `Auto` spectrum method) from
    /// [`SPARSE_STORAGE_MIN_COORDS`] coordinates on, [`Storage::Dense`] otherwise.
    #[default]
    Auto,
    /// Dense n × n and m × n matrices, filled by [`ConstraintSet::linear`] and
    /// [`ConstraintSet::objective`]: the storage of every earlier release, bit for bit.
    Dense,
    /// Compressed sparse columns, filled by [`ConstraintSet::linear_sparse`],
    /// [`ConstraintSet::objective_sparse`] and [`Objective::quadratic_sparse`]; the dense
    /// accessors densify on first use.
    Sparse,
}

impl Storage {
    /// Whether this setting stores `truss`'s problems sparse.
    pub fn is_sparse_for(self, truss: &Truss) -> bool {
        match self {
            Storage::Auto => truss.uses_sparse() && truss.num_coords() >= SPARSE_STORAGE_MIN_COORDS,
            Storage::Dense => false,
            Storage::Sparse => true,
        }
    }
}

/// A dense copy of a sparse matrix made on first use, with its buffer kept for the next step.
#[derive(Debug, Default)]
struct LazyDense {
    cell: OnceLock<DMatrix<f64>>,
    spare: Mutex<Option<DMatrix<f64>>>,
}

impl LazyDense {
    /// Forget the copy (the data changed); its buffer is kept.
    fn reset(&mut self) {
        if let Some(m) = self.cell.take() {
            match self.spare.get_mut() {
                Ok(s) => *s = Some(m),
                Err(poisoned) => *poisoned.into_inner() = Some(m),
            }
        }
    }
    fn get(&self, csc: &CscMatrix) -> &DMatrix<f64> {
        self.cell.get_or_init(|| {
            let spare = self.spare.lock().ok().and_then(|mut g| g.take());
            let mut m = match spare {
                Some(mut m) if m.shape() == (csc.nrows, csc.ncols) => {
                    m.fill(0.0);
                    m
                }
                _ => DMatrix::zeros(csc.nrows, csc.ncols),
            };
            csc.write_dense(&mut m);
            m
        })
    }
}

/// The sparse storage: CSC matrices, the triplets they are built from, lazy dense copies.
#[derive(Debug, Default)]
struct SparseData {
    p: CscMatrix,
    a_eq: CscMatrix,
    a_in: CscMatrix,
    p_entries: Triplets,
    eq_entries: Triplets,
    in_entries: Triplets,
    /// Scratch n × n of the dense objective fallback (allocated only if some piece uses it).
    scratch: Option<DMatrix<f64>>,
    dense_p: LazyDense,
    dense_eq: LazyDense,
    dense_in: LazyDense,
}

#[derive(Debug)]
enum Matrices {
    Dense {
        p: DMatrix<f64>,
        a_eq: DMatrix<f64>,
        a_in: DMatrix<f64>,
    },
    Sparse(Box<SparseData>),
}

#[derive(Debug)]
struct Assembled<'a> {
    ctx: StepContext<'a>,
    n: usize,
    m_eq: usize,
    m_in: usize,
    rows: Vec<PieceRows>,
    mats: Matrices,
    q: DVector<f64>,
    b_eq: DVector<f64>,
    b_in: DVector<f64>,
    n_nonlinear: usize,
    /// The last evaluation of the nonlinear rows at this state, (z, g, ∂g/∂z): the rows are
    /// pure functions of the state and z, so a second call at a bit-identical z (the
    /// verification's stationarity measure at the point a backend evaluated last) is
    /// answered from here instead of a second spectrum of R(x⁺).
    last_nonlinear: std::sync::Mutex<Option<NonlinearEval>>,
}

impl Assembled<'_> {
    fn p(&self) -> &DMatrix<f64> {
        match &self.mats {
            Matrices::Dense { p, .. } => p,
            Matrices::Sparse(sp) => sp.dense_p.get(&sp.p),
        }
    }
    fn a_eq(&self) -> &DMatrix<f64> {
        match &self.mats {
            Matrices::Dense { a_eq, .. } => a_eq,
            Matrices::Sparse(sp) => sp.dense_eq.get(&sp.a_eq),
        }
    }
    fn a_in(&self) -> &DMatrix<f64> {
        match &self.mats {
            Matrices::Dense { a_in, .. } => a_in,
            Matrices::Sparse(sp) => sp.dense_in.get(&sp.a_in),
        }
    }
    fn sparse(&self) -> Option<&SparseData> {
        match &self.mats {
            Matrices::Sparse(sp) => Some(sp),
            Matrices::Dense { .. } => None,
        }
    }
    /// A z − b for the equalities and inequalities, from whichever storage is held.
    fn residuals(&self, z: &DVector<f64>) -> (DVector<f64>, DVector<f64>) {
        let (mut eq, mut ineq) = (DVector::zeros(0), DVector::zeros(0));
        self.residuals_into(z, &mut eq, &mut ineq);
        (eq, ineq)
    }
    /// [`Assembled::residuals`] into reused buffers (resized when their lengths differ): the
    /// same operations, so the same numbers bit for bit (`A z` by nalgebra's `gemm`, which is
    /// what `&A * z` calls, or the CSC `mul_add` onto zeros, which is what `mul_vec` does;
    /// then `− b` element by element).
    fn residuals_into(&self, z: &DVector<f64>, eq: &mut DVector<f64>, ineq: &mut DVector<f64>) {
        crate::solution::ensure_len(eq, self.m_eq);
        crate::solution::ensure_len(ineq, self.m_in);
        match &self.mats {
            Matrices::Dense { a_eq, a_in, .. } => {
                a_eq.mul_to(z, eq);
                a_in.mul_to(z, ineq);
            }
            Matrices::Sparse(sp) => {
                eq.fill(0.0);
                sp.a_eq.mul_add(z, eq);
                ineq.fill(0.0);
                sp.a_in.mul_add(z, ineq);
            }
        }
        *eq -= &self.b_eq;
        *ineq -= &self.b_in;
    }
    /// P z into a reused buffer (resized when its length differs), from whichever storage is
    /// held: `&P * z` is nalgebra's `gemm` (here `mul_to`), the CSC `mul_vec` is `mul_add`
    /// onto zeros, so the numbers are the ones the allocating forms give.
    fn p_times_into(&self, z: &DVector<f64>, out: &mut DVector<f64>) {
        crate::solution::ensure_len(out, self.n);
        match &self.mats {
            Matrices::Dense { p, .. } => p.mul_to(z, out),
            Matrices::Sparse(sp) => {
                out.fill(0.0);
                sp.p.mul_add(z, out);
            }
        }
    }
}

#[derive(Debug)]
struct NonlinearEval {
    z: DVector<f64>,
    g: DVector<f64>,
    jac: DMatrix<f64>,
}

/// The per-step problem: an objective and a list of pieces, assembled at a state.
///
/// ```
/// use truss_opt::{Problem, Motion, RigidBody, LoopClosure, BrokenRollers, StepInput};
/// use truss_model::{testbed_2d, nalgebra::DVector};
/// let truss = testbed_2d();
/// let mut problem = Problem::new(&truss)
///     .with(Motion::all_axes())
///     .with(RigidBody)
///     .with(LoopClosure)
///     .with(BrokenRollers::new(vec![0]));
/// problem.set_state(&StepInput::new(truss.nominal_pose().clone(), DVector::from_vec(vec![0.02, 0.01])))?;
/// assert_eq!(problem.num_eq(), 2 + 3 + 3 + 1);
/// # Ok::<(), truss_opt::OptError>(())
/// ```
#[derive(Debug)]
pub struct Problem<'a> {
    truss: &'a Truss,
    objective: Box<dyn Objective>,
    pieces: Vec<Box<dyn ConstraintSet>>,
    storage: Storage,
    /// The truss's (Bᵀ)⁺R row pattern for the sparse rows, computed once.
    ik_pattern: OnceLock<std::sync::Arc<Vec<Vec<usize>>>>,
    state: Option<Assembled<'a>>,
}

impl<'a> Problem<'a> {
    /// A problem on `truss` with the paper's objective and no pieces.
    pub fn new(truss: &'a Truss) -> Self {
        Self {
            truss,
            objective: Box::new(LengthRateObjective::default()),
            pieces: Vec::new(),
            storage: Storage::Auto,
            ik_pattern: OnceLock::new(),
            state: None,
        }
    }

    /// Choose how the assembled matrices are stored ([`Storage`]; default
    /// [`Storage::Auto`]). Both storages give the same problem: the same entries bit for bit
    /// where the summation order is the same (every built-in piece on the large-truss path),
    /// otherwise to rounding (docs/problem.md).
    pub fn with_storage(mut self, storage: Storage) -> Self {
        self.storage = storage;
        self.state = None;
        self
    }

    /// The storage setting.
    pub fn storage(&self) -> Storage {
        self.storage
    }

    /// Whether the matrices are (or will be) stored sparse: [`Storage::is_sparse_for`].
    pub fn is_sparse(&self) -> bool {
        self.storage.is_sparse_for(self.truss)
    }

    /// The paper's problem as it states it (Eq. 11): motion, rigid body, loop closure, broken
    /// rollers `failed` (0-based) and the DTCBF with default σ_min and α and the paper's Euler
    /// prediction x⁺ = x_k + Δt ẋ. The controller and the command line default to the
    /// kinematic prediction instead ([`crate::Prediction`]).
    pub fn paper(truss: &'a Truss, failed: Vec<usize>) -> Self {
        Self::new(truss)
            .with(crate::Motion::all_axes())
            .with(crate::RigidBody)
            .with(crate::LoopClosure)
            .with(crate::BrokenRollers::new(failed))
            .with(crate::Barrier::default().with_prediction(crate::Prediction::Euler))
    }

    /// Replace the objective.
    pub fn with_objective(mut self, objective: impl Objective + 'static) -> Self {
        self.objective = Box::new(objective);
        self.state = None;
        self
    }

    /// Add a piece.
    pub fn with(mut self, piece: impl ConstraintSet + 'static) -> Self {
        self.pieces.push(Box::new(piece));
        self.state = None;
        self
    }

    /// Add a boxed piece.
    pub fn push(&mut self, piece: Box<dyn ConstraintSet>) {
        self.pieces.push(piece);
        self.state = None;
    }

    /// Remove every piece whose name is `name`; returns how many were removed.
    pub fn remove(&mut self, name: &str) -> usize {
        let before = self.pieces.len();
        self.pieces.retain(|p| p.name() != name);
        self.state = None;
        before - self.pieces.len()
    }

    /// The truss.
    pub fn truss(&self) -> &'a Truss {
        self.truss
    }

    /// The pieces in order.
    pub fn pieces(&self) -> &[Box<dyn ConstraintSet>] {
        &self.pieces
    }

    /// The objective.
    pub fn objective(&self) -> &dyn Objective {
        self.objective.as_ref()
    }

    /// Assemble at a new state. Reuses every buffer when the dimensions are unchanged; on
    /// small trusses the step context too ([`StepContext::refresh`]: bit for bit the context
    /// [`StepContext::new`] builds, without allocating but inside the SVD of R(x_k)). An
    /// input that fails the context's checks (pose, period, target velocity) is rejected with
    /// the previous state kept; when moving the previous context to an accepted input fails
    /// later (a degenerate pose: an edge of zero length, an SVD that does not converge), the
    /// error is returned and the problem is left without a state.
    pub fn set_state(&mut self, input: &StepInput) -> Result<()> {
        let needs_spectrum = self.pieces.iter().any(|p| p.needs_spectrum());
        if !self.is_sparse() && !self.truss.uses_sparse() && self.state.is_some() {
            // A rejected input leaves the previous state, as on the path below.
            StepContext::check_input(self.truss, input)?;
            if let Some(mut st) = self.state.take() {
                st.ctx.refresh_checked(input, needs_spectrum)?;
                let mut rows = std::mem::take(&mut st.rows);
                let (n, eq, ineq, nl) = self.layout(&st.ctx, &mut rows)?;
                if st.n == n
                    && st.m_eq == eq
                    && st.m_in == ineq
                    && matches!(st.mats, Matrices::Dense { .. })
                {
                    st.rows = rows;
                    st.n_nonlinear = nl;
                    st.last_nonlinear = std::sync::Mutex::new(None);
                    return self.fill(st);
                }
                // Other dimensions: assembled afresh below (the dense context ignores the
                // previous state).
            }
        }
        // The previous step's spectrum warm-starts this one on the sparse path (the poses of
        // consecutive steps are close); the dense SVD ignores it.
        // The barrier's last x⁺ (on exact kinematics the pose of this step) and the previous
        // step's x_k are candidates too.
        let memo = self
            .state
            .as_ref()
            .and_then(|s| s.ctx.prediction_memo.last());
        let mut warm = Vec::with_capacity(2);
        if let Some((xp, spectrum)) = &memo {
            warm.push((&**xp, &**spectrum));
        }
        if let Some(s) = self.state.as_ref() {
            if let Some(spectrum) = s.ctx.spectrum_if_computed() {
                warm.push((&s.ctx.x, spectrum));
            }
        }
        let mut ctx = StepContext::with_warm_start(self.truss, input, needs_spectrum, &warm)?;
        if self.is_sparse() {
            let truss = self.truss;
            let pattern = self.ik_pattern.get_or_init(|| {
                std::sync::Arc::new(crate::context::inverse_kinematics_pattern(truss))
            });
            ctx.ik_pattern = Some(pattern.clone());
        }
        let mut rows = Vec::with_capacity(self.pieces.len());
        let (n, eq, ineq, nl) = self.layout(&ctx, &mut rows)?;
        let sparse = self.is_sparse();
        let reuse = matches!(&self.state, Some(s) if s.n == n && s.m_eq == eq && s.m_in == ineq
            && matches!(s.mats, Matrices::Sparse(_)) == sparse);
        let st = match self.state.take() {
            Some(s) if reuse => Assembled {
                ctx,
                rows,
                n_nonlinear: nl,
                last_nonlinear: std::sync::Mutex::new(None),
                ..s
            },
            _ => Assembled {
                ctx,
                n,
                m_eq: eq,
                m_in: ineq,
                rows,
                mats: if sparse {
                    Matrices::Sparse(Box::default())
                } else {
                    Matrices::Dense {
                        p: DMatrix::zeros(n, n),
                        a_eq: DMatrix::zeros(eq, n),
                        a_in: DMatrix::zeros(ineq, n),
                    }
                },
                q: DVector::zeros(n),
                b_eq: DVector::zeros(eq),
                b_in: DVector::zeros(ineq),
                n_nonlinear: nl,
                last_nonlinear: std::sync::Mutex::new(None),
            },
        };
        self.fill(st)
    }

    /// The pieces' rows and variables at `ctx`, into `rows` (cleared first): returns the
    /// variable count and the equality, inequality and nonlinear row counts.
    fn layout(
        &self,
        ctx: &StepContext<'a>,
        rows: &mut Vec<PieceRows>,
    ) -> Result<(usize, usize, usize, usize)> {
        rows.clear();
        let nx = self.truss.num_coords();
        let (mut n, mut eq, mut ineq, mut nl) = (nx, 0, 0, 0);
        for piece in &self.pieces {
            let extra = piece.extra_variables(ctx)?;
            let RowCounts {
                eq: e,
                ineq: i,
                nonlinear: g,
            } = piece.counts(ctx)?;
            rows.push(PieceRows {
                eq: eq..eq + e,
                ineq: ineq..ineq + i,
                nonlinear: nl..nl + g,
                vars: VarLayout {
                    n: 0,
                    xdot: 0..nx,
                    own: n..n + extra,
                },
            });
            n += extra;
            eq += e;
            ineq += i;
            nl += g;
        }
        for r in rows.iter_mut() {
            r.vars.n = n;
        }
        Ok((n, eq, ineq, nl))
    }

    /// Fill the problem data of `st` (its context, layout and buffers set) and make it the
    /// state.
    fn fill(&mut self, mut st: Assembled<'a>) -> Result<()> {
        let (n, nx) = (st.n, self.truss.num_coords());
        let (eq, ineq) = (st.m_eq, st.m_in);
        st.q.fill(0.0);
        st.b_eq.fill(0.0);
        st.b_in.fill(0.0);
        let base = VarLayout {
            n,
            xdot: 0..nx,
            own: nx..nx,
        };
        let finite = match &mut st.mats {
            Matrices::Dense { p, a_eq, a_in } => {
                p.fill(0.0);
                a_eq.fill(0.0);
                a_in.fill(0.0);
                self.objective.quadratic(&st.ctx, &base, p, &mut st.q)?;
                for (piece, r) in self.pieces.iter().zip(&st.rows) {
                    let eq_rows = LinearRowsMut {
                        a: a_eq.rows_mut(r.eq.start, r.eq.len()),
                        b: st.b_eq.rows_mut(r.eq.start, r.eq.len()),
                    };
                    let in_rows = LinearRowsMut {
                        a: a_in.rows_mut(r.ineq.start, r.ineq.len()),
                        b: st.b_in.rows_mut(r.ineq.start, r.ineq.len()),
                    };
                    piece.linear(&st.ctx, &r.vars, eq_rows, in_rows)?;
                    piece.objective(&st.ctx, &r.vars, p, &mut st.q);
                }
                // One pass per buffer over its contiguous storage (a chained iterator does
                // not vectorise; on large trusses P alone has (D·N)² entries).
                [
                    p.as_slice(),
                    st.q.as_slice(),
                    a_eq.as_slice(),
                    st.b_eq.as_slice(),
                    a_in.as_slice(),
                    st.b_in.as_slice(),
                ]
                .iter()
                .all(|buf| all_finite(buf))
            }
            Matrices::Sparse(sp) => {
                let sp = &mut **sp;
                sp.p_entries.reset(n, n);
                sp.eq_entries.reset(eq, n);
                sp.in_entries.reset(ineq, n);
                {
                    let mut out =
                        SparseObjectiveMut::new(&mut sp.p_entries, &mut st.q, &mut sp.scratch);
                    self.objective.quadratic_sparse(&st.ctx, &base, &mut out)?;
                }
                check_entries(self.objective.name(), &sp.p_entries, "objective")?;
                for (piece, r) in self.pieces.iter().zip(&st.rows) {
                    let eq_rows = SparseRowsMut::new(
                        &mut sp.eq_entries,
                        r.eq.start,
                        r.eq.len(),
                        st.b_eq.rows_mut(r.eq.start, r.eq.len()),
                    );
                    let in_rows = SparseRowsMut::new(
                        &mut sp.in_entries,
                        r.ineq.start,
                        r.ineq.len(),
                        st.b_in.rows_mut(r.ineq.start, r.ineq.len()),
                    );
                    piece.linear_sparse(&st.ctx, &r.vars, eq_rows, in_rows)?;
                    check_entries(piece.name(), &sp.eq_entries, "equality rows")?;
                    check_entries(piece.name(), &sp.in_entries, "inequality rows")?;
                    let mut out =
                        SparseObjectiveMut::new(&mut sp.p_entries, &mut st.q, &mut sp.scratch);
                    piece.objective_sparse(&st.ctx, &r.vars, &mut out);
                    check_entries(piece.name(), &sp.p_entries, "objective")?;
                }
                sp.p_entries.build_csc(&mut sp.p);
                sp.eq_entries.build_csc(&mut sp.a_eq);
                sp.in_entries.build_csc(&mut sp.a_in);
                sp.dense_p.reset();
                sp.dense_eq.reset();
                sp.dense_in.reset();
                [
                    sp.p.nzval.as_slice(),
                    st.q.as_slice(),
                    sp.a_eq.nzval.as_slice(),
                    st.b_eq.as_slice(),
                    sp.a_in.nzval.as_slice(),
                    st.b_in.as_slice(),
                ]
                .iter()
                .all(|buf| all_finite(buf))
            }
        };
        if !finite {
            return Err(OptError::NonFinite {
                what: "assembled problem data".into(),
            });
        }
        self.state = Some(st);
        Ok(())
    }

    fn st(&self) -> Result<&Assembled<'a>> {
        self.state.as_ref().ok_or(OptError::NoState)
    }

    fn st_or_panic(&self) -> &Assembled<'a> {
        match &self.state {
            Some(s) => s,
            None => panic!("Problem accessor used before set_state (a programming error)"),
        }
    }

    /// Whether [`Problem::set_state`] has succeeded.
    pub fn is_assembled(&self) -> bool {
        self.state.is_some()
    }

    /// The step context (pose, R, IK matrix, …). Errors before `set_state`.
    pub fn context(&self) -> Result<&StepContext<'a>> {
        Ok(&self.st()?.ctx)
    }

    /// Number of variables n (≥ D·N).
    ///
    /// # Panics
    /// This and the other shape/data accessors panic when called before a successful
    /// [`Problem::set_state`]: that is a programming error, not a user input.
    pub fn num_vars(&self) -> usize {
        self.st_or_panic().n
    }
    /// Number of ẋ variables, D·N.
    pub fn num_xdot(&self) -> usize {
        self.truss.num_coords()
    }
    /// Number of linear equality rows.
    pub fn num_eq(&self) -> usize {
        self.st_or_panic().m_eq
    }
    /// Number of linear inequality rows.
    pub fn num_ineq(&self) -> usize {
        self.st_or_panic().m_in
    }
    /// Number of nonlinear inequality rows.
    pub fn num_nonlinear(&self) -> usize {
        self.st_or_panic().n_nonlinear
    }
    /// P (n × n, symmetric positive semidefinite). On the sparse path a dense copy is made
    /// on the first call after each [`Problem::set_state`] (O(n²)); backends that take CSC use
    /// [`Problem::p_csc`] instead.
    pub fn p(&self) -> &DMatrix<f64> {
        self.st_or_panic().p()
    }
    /// P in CSC, both triangles (borrowed on the sparse path, converted from the dense
    /// matrix otherwise); [`CscMatrix::upper_triangle_part`] gives Clarabel's and OSQP's form.
    pub fn p_csc(&self) -> Cow<'_, CscMatrix> {
        let s = self.st_or_panic();
        match s.sparse() {
            Some(sp) => Cow::Borrowed(&sp.p),
            None => Cow::Owned(CscMatrix::from_dense(s.p(), 0.0)),
        }
    }
    /// A_eq in CSC (borrowed on the sparse path, converted otherwise).
    pub fn a_eq_csc(&self) -> Cow<'_, CscMatrix> {
        let s = self.st_or_panic();
        match s.sparse() {
            Some(sp) => Cow::Borrowed(&sp.a_eq),
            None => Cow::Owned(CscMatrix::from_dense(s.a_eq(), 0.0)),
        }
    }
    /// A_in in CSC (borrowed on the sparse path, converted otherwise).
    pub fn a_ineq_csc(&self) -> Cow<'_, CscMatrix> {
        let s = self.st_or_panic();
        match s.sparse() {
            Some(sp) => Cow::Borrowed(&sp.a_in),
            None => Cow::Owned(CscMatrix::from_dense(s.a_in(), 0.0)),
        }
    }
    /// q (n).
    pub fn q(&self) -> &DVector<f64> {
        &self.st_or_panic().q
    }
    /// A_eq (eq × n).
    pub fn a_eq(&self) -> &DMatrix<f64> {
        self.st_or_panic().a_eq()
    }
    /// b_eq.
    pub fn b_eq(&self) -> &DVector<f64> {
        &self.st_or_panic().b_eq
    }
    /// A_in (ineq × n), rows A z ≤ b.
    pub fn a_ineq(&self) -> &DMatrix<f64> {
        self.st_or_panic().a_in()
    }
    /// b_in.
    pub fn b_ineq(&self) -> &DVector<f64> {
        &self.st_or_panic().b_in
    }
    /// Row ranges of piece `i`.
    pub fn piece_rows(&self, i: usize) -> Option<&PieceRows> {
        self.state.as_ref().and_then(|s| s.rows.get(i))
    }

    /// Objective ½ zᵀPz + qᵀz.
    pub fn objective_value(&self, z: &DVector<f64>) -> f64 {
        self.objective_value_with(z, &mut DVector::zeros(0))
    }
    /// [`Problem::objective_value`] with P z formed in `pz` (a reused buffer, resized when
    /// its length differs): the same number bit for bit.
    pub(crate) fn objective_value_with(&self, z: &DVector<f64>, pz: &mut DVector<f64>) -> f64 {
        let s = self.st_or_panic();
        s.p_times_into(z, pz);
        0.5 * z.dot(pz) + s.q.dot(z)
    }
    /// Objective gradient P z + q.
    pub fn objective_gradient(&self, z: &DVector<f64>) -> DVector<f64> {
        let mut out = DVector::zeros(0);
        self.objective_gradient_into(z, &mut out);
        out
    }
    /// [`Problem::objective_gradient`] into a reused buffer (resized when its length
    /// differs): the same numbers bit for bit.
    fn objective_gradient_into(&self, z: &DVector<f64>, out: &mut DVector<f64>) {
        let s = self.st_or_panic();
        s.p_times_into(z, out);
        *out += &s.q;
    }

    /// A lower bound on every nonlinear row at `z` proven by the pieces without evaluating
    /// the rows ([`crate::NlpProblem::nonlinear_lower_bound`]): the smallest of the pieces'
    /// bounds, `None` when some piece with nonlinear rows has none (or there are no rows).
    /// Where the rows were last evaluated at this very z, their smallest value.
    pub fn nonlinear_lower_bound(&self, z: &DVector<f64>) -> Result<Option<f64>> {
        let s = self.st()?;
        if z.len() != s.n || s.n_nonlinear == 0 {
            return Ok(None);
        }
        // Rows already evaluated at this z (a backend's last evaluation): their smallest value,
        // exact, and cheaper than any bound.
        if let Ok(cache) = s.last_nonlinear.lock() {
            if let Some(c) = cache.as_ref().filter(|c| c.z == *z) {
                return Ok(c.g.iter().copied().reduce(f64::min).filter(|v| !v.is_nan()));
            }
        }
        let mut lower = f64::INFINITY;
        for (piece, r) in self.pieces.iter().zip(&s.rows) {
            if r.nonlinear.is_empty() {
                continue;
            }
            match piece.nonlinear_lower_bound(&s.ctx, &r.vars, z)? {
                Some(b) if b.is_finite() => lower = lower.min(b),
                _ => return Ok(None),
            }
        }
        Ok(Some(lower))
    }

    /// Evaluate the nonlinear rows g(z) ≥ 0 into `g` (num_nonlinear) and their Jacobian into
    /// `jac` (num_nonlinear × n).
    pub fn nonlinear(
        &self,
        z: &DVector<f64>,
        g: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<()> {
        let s = self.st()?;
        if z.len() != s.n {
            return Err(OptError::SizeMismatch {
                what: "candidate z".into(),
                expected: s.n,
                got: z.len(),
            });
        }
        if g.len() != s.n_nonlinear || jac.nrows() != s.n_nonlinear || jac.ncols() != s.n {
            return Err(OptError::SizeMismatch {
                what: "nonlinear buffers".into(),
                expected: s.n_nonlinear,
                got: g.len(),
            });
        }
        // A poisoned lock only means another thread panicked mid-evaluation: evaluate afresh.
        if let Ok(cache) = s.last_nonlinear.lock() {
            if let Some(c) = cache.as_ref().filter(|c| c.z == *z) {
                g.copy_from(&c.g);
                jac.copy_from(&c.jac);
                return Ok(());
            }
        }
        jac.fill(0.0);
        for (piece, r) in self.pieces.iter().zip(&s.rows) {
            if r.nonlinear.is_empty() {
                continue;
            }
            let k = r.nonlinear.len();
            piece.nonlinear(
                &s.ctx,
                &r.vars,
                z,
                g.rows_mut(r.nonlinear.start, k),
                jac.rows_mut(r.nonlinear.start, k),
            )?;
        }
        if let Ok(mut cache) = s.last_nonlinear.lock() {
            match cache.as_mut() {
                Some(c) => {
                    c.z.copy_from(z);
                    c.g.copy_from(g);
                    c.jac.copy_from(jac);
                }
                None => {
                    *cache = Some(NonlinearEval {
                        z: z.clone(),
                        g: g.clone(),
                        jac: jac.clone(),
                    })
                }
            }
        }
        Ok(())
    }

    /// ẋ part of z.
    pub fn xdot_of(&self, z: &DVector<f64>) -> DVector<f64> {
        z.rows(0, self.num_xdot()).into_owned()
    }
    /// [`Problem::xdot_of`] into a reused buffer (resized when its length differs).
    pub(crate) fn xdot_into(&self, z: &DVector<f64>, out: &mut DVector<f64>) {
        let k = self.num_xdot();
        crate::solution::ensure_len(out, k);
        out.copy_from(&z.rows(0, k));
    }

    /// Roller velocities ḋ = (Bᵀ)⁺ R(x_k) ẋ of a candidate z (m/s).
    pub fn roller_velocities(&self, z: &DVector<f64>) -> Result<DVector<f64>> {
        let mut out = DVector::zeros(0);
        self.roller_velocities_into(z, &mut out)?;
        Ok(out)
    }
    /// [`Problem::roller_velocities`] into a reused buffer (resized when its length differs):
    /// `(Bᵀ)⁺R · ẋ` by nalgebra's `gemm` (what `&M * ẋ` calls) or the same sparse row sums,
    /// so the numbers are identical bit for bit.
    pub(crate) fn roller_velocities_into(
        &self,
        z: &DVector<f64>,
        out: &mut DVector<f64>,
    ) -> Result<()> {
        let s = self.st()?;
        let xdot = z.rows(0, self.num_xdot());
        if !s.ctx.is_sparse() {
            let ik = s.ctx.inverse_kinematics();
            crate::solution::ensure_len(out, ik.nrows());
            ik.mul_to(&xdot, out);
            return Ok(());
        }
        // Large trusses: by the sparse rows of (Bᵀ)⁺R, without the dense matrix.
        let rows = s.ctx.inverse_kinematics_rows();
        crate::solution::ensure_len(out, rows.nrows);
        for (i, o) in out.iter_mut().enumerate() {
            let (cols, vals) = rows.row(i);
            *o = cols.iter().zip(vals).map(|(&c, &v)| v * xdot[c]).sum();
        }
        Ok(())
    }

    /// Worst violation of every piece at z, measured here and not taken from any backend:
    /// |A z − b| for equalities, (A z − b)⁺ for inequalities, (−g)⁺ for nonlinear rows, or the
    /// piece's own independent measure when it has one (the barrier recomputes σ_crit at x⁺).
    pub fn verify(&self, z: &DVector<f64>) -> Result<Vec<crate::PieceViolation>> {
        let mut out = Vec::new();
        self.verify_into(z, &mut out, &mut VerifyBuffers::default())?;
        Ok(out)
    }

    /// [`Problem::verify`] into `out`, reusing its entries (a piece name is rewritten only
    /// when it differs, into the same `String`) and the buffers in `buf`: once `out` and `buf`
    /// have held a verification of a problem of this shape, this allocates nothing itself
    /// (a piece's own [`crate::ConstraintSet::independent_violation`] may). The numbers are
    /// [`Problem::verify`]'s bit for bit. On `Err`, `out` is left partly updated.
    pub(crate) fn verify_into(
        &self,
        z: &DVector<f64>,
        out: &mut Vec<crate::PieceViolation>,
        buf: &mut VerifyBuffers,
    ) -> Result<()> {
        let s = self.st()?;
        if z.len() != s.n {
            return Err(OptError::SizeMismatch {
                what: "candidate z".into(),
                expected: s.n,
                got: z.len(),
            });
        }
        out.truncate(self.pieces.len());
        if z.iter().any(|v| !v.is_finite()) {
            for (k, p) in self.pieces.iter().enumerate() {
                crate::solution::put_violation(out, k, p.name(), f64::INFINITY);
            }
            return Ok(());
        }
        s.residuals_into(z, &mut buf.eq_res, &mut buf.in_res);
        buf.independent.clear();
        for (piece, r) in self.pieces.iter().zip(&s.rows) {
            let v = piece.independent_violation(&s.ctx, &r.vars, z)?;
            buf.independent.push(v);
        }
        // The nonlinear rows are evaluated only when some piece that has them measures its
        // violation from them (the barrier has its own measure, a fresh SVD at x⁺, so for the
        // paper's problem this saves one evaluation, i.e. one SVD of R(x⁺), per solve).
        let rows_needed = s
            .rows
            .iter()
            .zip(&buf.independent)
            .any(|(r, v)| v.is_none() && !r.nonlinear.is_empty());
        crate::solution::ensure_len(&mut buf.g, if rows_needed { s.n_nonlinear } else { 0 });
        if rows_needed {
            buf.g.fill(0.0);
            if buf.jac.shape() != (s.n_nonlinear, s.n) {
                buf.jac = DMatrix::zeros(s.n_nonlinear, s.n);
            }
            // `nonlinear` zeroes the Jacobian itself before the pieces write their rows.
            self.nonlinear(z, &mut buf.g, &mut buf.jac)?;
        }
        let (eq_res, in_res, g) = (&buf.eq_res, &buf.in_res, &buf.g);
        for (k, ((piece, r), measured)) in self
            .pieces
            .iter()
            .zip(&s.rows)
            .zip(buf.independent.iter().copied())
            .enumerate()
        {
            let worst = match measured {
                Some(v) => v,
                None => {
                    crate::Violation::new()
                        .equalities(r.eq.clone().map(|i| &eq_res[i]))
                        .at_most_zero(r.ineq.clone().map(|i| &in_res[i]))
                        .nonlinear_at_least_zero(r.nonlinear.clone().map(|i| &g[i]))
                        .max
                }
            };
            crate::solution::put_violation(out, k, piece.name(), worst);
        }
        Ok(())
    }
}

/// The buffers [`Problem::verify_into`] reuses between calls (residuals, the pieces'
/// independent measures, nonlinear rows and P z for the objective value).
#[derive(Debug, Default, Clone)]
pub(crate) struct VerifyBuffers {
    eq_res: DVector<f64>,
    in_res: DVector<f64>,
    independent: Vec<Option<f64>>,
    g: DVector<f64>,
    jac: DMatrix<f64>,
    /// P z for [`Problem::objective_value_with`].
    pub(crate) pz: DVector<f64>,
}

impl crate::NlpProblem for Problem<'_> {
    fn num_vars(&self) -> usize {
        Problem::num_vars(self)
    }
    fn p(&self) -> &DMatrix<f64> {
        Problem::p(self)
    }
    fn q(&self) -> &DVector<f64> {
        Problem::q(self)
    }
    fn a_eq(&self) -> &DMatrix<f64> {
        Problem::a_eq(self)
    }
    fn b_eq(&self) -> &DVector<f64> {
        Problem::b_eq(self)
    }
    fn a_ineq(&self) -> &DMatrix<f64> {
        Problem::a_ineq(self)
    }
    fn b_ineq(&self) -> &DVector<f64> {
        Problem::b_ineq(self)
    }
    fn num_nonlinear(&self) -> usize {
        Problem::num_nonlinear(self)
    }
    fn num_eq(&self) -> usize {
        Problem::num_eq(self)
    }
    fn num_ineq(&self) -> usize {
        Problem::num_ineq(self)
    }
    fn is_sparse(&self) -> bool {
        self.st_or_panic().sparse().is_some()
    }
    fn p_csc(&self) -> Cow<'_, CscMatrix> {
        Problem::p_csc(self)
    }
    fn a_eq_csc(&self) -> Cow<'_, CscMatrix> {
        Problem::a_eq_csc(self)
    }
    fn a_ineq_csc(&self) -> Cow<'_, CscMatrix> {
        Problem::a_ineq_csc(self)
    }
    fn total_objective(&self, z: &DVector<f64>) -> Result<f64> {
        let s = self.st_or_panic();
        match s.sparse() {
            Some(_) => Ok(self.objective_value(z)),
            // The trait's default formula, as before.
            None => Ok(0.5 * z.dot(&(s.p() * z)) + s.q.dot(z) + 0.0),
        }
    }
    fn total_gradient(&self, z: &DVector<f64>) -> Result<DVector<f64>> {
        let mut out = DVector::zeros(0);
        self.total_gradient_into(z, &mut out)?;
        Ok(out)
    }
    fn total_gradient_into(&self, z: &DVector<f64>, out: &mut DVector<f64>) -> Result<()> {
        let s = self.st_or_panic();
        match s.sparse() {
            Some(_) => self.objective_gradient_into(z, out),
            None => {
                // P z + q + 0 (the trait's default formula with no nonlinear objective: the
                // added zero turns a −0 into +0, so it is kept).
                s.p_times_into(z, out);
                *out += &s.q;
                out.add_scalar_mut(0.0);
            }
        }
        Ok(())
    }
    fn linear_violation(&self, z: &DVector<f64>) -> crate::Violation {
        let s = self.st_or_panic();
        if s.sparse().is_none() {
            // The trait's own measure, as before.
            return crate::nlp::linear_violation_dense(self, z);
        }
        let (eq, ineq) = s.residuals(z);
        let mut v = crate::Violation::new();
        if s.m_eq > 0 {
            v = v.equalities(&eq);
        }
        if s.m_in > 0 {
            v = v.at_most_zero(&ineq);
        }
        v
    }
    fn nonlinear(
        &self,
        z: &DVector<f64>,
        g: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<()> {
        Problem::nonlinear(self, z, g, jac)
    }
    fn nonlinear_lower_bound(&self, z: &DVector<f64>) -> Result<Option<f64>> {
        Problem::nonlinear_lower_bound(self, z)
    }
}

/// The assembly's error for an entry a piece (or the objective) put outside its block.
fn check_entries(piece: &str, entries: &Triplets, what: &str) -> Result<()> {
    match entries.out_of_range {
        None => Ok(()),
        Some((i, j)) => Err(OptError::InconsistentPiece {
            piece: piece.into(),
            reason: if i == usize::MAX {
                format!("an entry of its {what} in column {j} lies below its block")
            } else {
                format!("an entry of its {what} at ({i}, {j}) lies outside the matrix")
            },
        }),
    }
}
