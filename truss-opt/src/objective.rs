//! Objectives: quadratic in ẋ, ½ ẋᵀ P ẋ + qᵀ ẋ.

use nalgebra::{DMatrix, DVector};

use crate::{OptError, Result, SparseObjectiveMut, StepContext, VarLayout};

/// A quadratic objective on ẋ. Implementations add their P and q blocks.
pub trait Objective: Send + Sync + std::fmt::Debug {
    /// Short name.
    fn name(&self) -> &str;
    /// Add ½ ẋᵀ P ẋ + qᵀ ẋ to the (zeroed) `p` (n × n) and `q` (n).
    fn quadratic(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        p: &mut DMatrix<f64>,
        q: &mut DVector<f64>,
    ) -> Result<()>;
    /// [`Objective::quadratic`] on the sparse path ([`crate::Storage::Sparse`]): add the
    /// entries of P (both triangles) and q. The default runs `quadratic` on a zeroed dense
    /// scratch and adds its nonzeros ([`SparseObjectiveMut::add_dense`], one pass over n²
    /// entries), so an objective that implements only `quadratic` works on both paths.
    fn quadratic_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        out: &mut SparseObjectiveMut<'_>,
    ) -> Result<()> {
        out.add_dense(|p, q| self.quadratic(ctx, vars, p, q))
    }
}

/// The paper's objective (Eq. 5): ‖R ẋ‖² + k_f ΔLᵀ R ẋ, the squared edge-length rate plus a
/// formation-preserving pull towards the nominal lengths. P = 2 RᵀR, q = k_f RᵀΔL.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LengthRateObjective {
    k_f: f64,
}

impl Default for LengthRateObjective {
    fn default() -> Self {
        Self {
            k_f: crate::defaults::K_F,
        }
    }
}

impl LengthRateObjective {
    /// With formation gain `k_f` (≥ 0, default 1).
    pub fn with_k_f(k_f: f64) -> Result<Self> {
        if !(k_f.is_finite() && k_f >= 0.0) {
            return Err(OptError::InvalidParameter {
                name: "k_f".into(),
                value: k_f,
                reason: "must be finite and non-negative".into(),
            });
        }
        Ok(Self { k_f })
    }
    /// The gain k_f.
    pub fn k_f(&self) -> f64 {
        self.k_f
    }
}

impl Objective for LengthRateObjective {
    fn name(&self) -> &str {
        "length-rate"
    }
    fn quadratic(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        p: &mut DMatrix<f64>,
        q: &mut DVector<f64>,
    ) -> Result<()> {
        let n = vars.xdot.len();
        if ctx.is_sparse() {
            add_sparse_normal(ctx, vars.xdot.start, 2.0, self.k_f, p, q);
            return Ok(());
        }
        let r = ctx.rigidity();
        // In place, without temporaries: entry by entry the same operations as
        // `block += r.tr_mul(r) * 2.0` and `qx += r.tr_mul(ΔL) * k_f` (each entry one `dot` of
        // two columns, scaled, then added), so the same bits.
        let mut block = p.view_mut((vars.xdot.start, vars.xdot.start), (n, n));
        block.gemm_tr(2.0, r, r, 1.0);
        let mut qx = q.rows_mut(vars.xdot.start, n);
        qx.gemv_tr(self.k_f, r, &ctx.delta_lengths, 1.0);
        Ok(())
    }
    fn quadratic_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        out: &mut SparseObjectiveMut<'_>,
    ) -> Result<()> {
        push_sparse_normal(ctx, vars.xdot.start, 2.0, self.k_f, out);
        Ok(())
    }
}

/// The terms of `scale`·RᵀR (`term(i, Some(j), v)`) and `k_f`·RᵀΔL (`term(i, None, v)`) on the ẋ
/// block starting at `offset`, edge by edge: row e of R has 2D nonzeros (±n_e in the columns of
/// its two vertices), so RᵀR is the sum of one (2D)×(2D) outer product per edge, O(N_L·D²)
/// instead of the dense O(N_L·(D·N)²) product. R's entries come from the unit edge vectors
/// ([`StepContext::rigidity_entry`]), without the dense matrix. Both sinks below receive the
/// same products in the same order, so the dense and sparse storages agree bit for bit.
fn for_each_normal_term(
    ctx: &StepContext,
    offset: usize,
    scale: f64,
    k_f: f64,
    mut term: impl FnMut(usize, Option<usize>, f64),
) {
    let truss = ctx.truss;
    let dim = truss.dim();
    let mut cols = [0usize; 6];
    let mut vals = [0.0; 6];
    for (e, edge) in truss.edges().iter().enumerate() {
        for k in 0..dim {
            cols[k] = offset + dim * edge.a + k;
            cols[dim + k] = offset + dim * edge.b + k;
            vals[k] = ctx.rigidity_entry(e, true, k);
            vals[dim + k] = ctx.rigidity_entry(e, false, k);
        }
        let w = 2 * dim;
        for a in 0..w {
            for b in 0..w {
                term(cols[a], Some(cols[b]), scale * vals[a] * vals[b]);
            }
            term(cols[a], None, k_f * vals[a] * ctx.delta_lengths[e]);
        }
    }
}

/// [`for_each_normal_term`] into a sparse sink.
pub(crate) fn push_sparse_normal(
    ctx: &StepContext,
    offset: usize,
    scale: f64,
    k_f: f64,
    out: &mut SparseObjectiveMut<'_>,
) {
    for_each_normal_term(ctx, offset, scale, k_f, |i, j, v| match j {
        Some(j) => out.add(i, j, v),
        None => out.q[i] += v,
    });
}

/// [`for_each_normal_term`] into dense P and q: the large-truss path on dense storage
/// ([`StepContext::is_sparse`]); it equals the dense product up to the order of the rounding
/// in each sum.
fn add_sparse_normal(
    ctx: &StepContext,
    offset: usize,
    scale: f64,
    k_f: f64,
    p: &mut DMatrix<f64>,
    q: &mut DVector<f64>,
) {
    for_each_normal_term(ctx, offset, scale, k_f, |i, j, v| match j {
        Some(j) => p[(i, j)] += v,
        None => q[i] += v,
    });
}
