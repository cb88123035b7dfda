//! The discrete-time control barrier function (paper Eqs. 9–10):
//! h(x⁺) ≥ (1 − α) h(x_k), h(x) = σ_crit(R(x)) − σ_min.
//!
//! **Rows.** With c = σ_min + (1 − α) h(x_k), the piece contributes K rows
//! g_j(ẋ) = σ_j(R(x⁺(ẋ))) − c ≥ 0, j = 0 … K−1, where σ_0 ≤ σ_1 ≤ … are the sorted
//! non-structural singular values and K is the size of the near-degenerate cluster at x_k
//! (values within `cluster_tol · max(σ_crit, 1)` of σ_crit). Row 0 alone is the constraint;
//! rows 1…K−1 are implied by it but carry the gradients of the other singular pairs of the
//! cluster, so that a linearisation at a repeated σ_crit (symmetric poses) constrains every
//! direction in which the cluster can fall, not one arbitrary one.
//!
//! **Prediction.** [`Prediction::Euler`] is the paper's x⁺ = x_k + Δt ẋ, with ∂x⁺/∂ẋ = Δt I.
//! [`Prediction::Kinematic`] realises the predicted lengths, x⁺ = realise(L(x_k) + Δt R(x_k) ẋ),
//! with ∂x⁺/∂ẋ = Δt [R(x⁺); A_fixed]⁻¹ [R(x_k); 0] (implicit function theorem); it is what the
//! exact plant does, so the guarantee then holds on the plant and not only in the model.
//!
//! **Verification.** [`ConstraintSet::independent_violation`] measures h(x⁺) at the returned ẋ
//! itself: it predicts x⁺ and computes σ_crit(R(x⁺)) in truss-opt, whatever the backend
//! reported. When the barrier rows were evaluated at that very ẋ during the step (bitwise
//! equal, same prediction and cluster width), the x⁺ and spectrum that evaluation computed are
//! reused instead of being computed a second time: they come from the same deterministic code
//! on the same inputs, so the number is the one a recomputation gives, bit for bit (on small
//! trusses the recomputation is the dense singular values alone, whose σ_crit equalled the
//! full SVD's bit for bit at every pose tested). What is verified is independent of the *solver* (a backend supplies only
//! ẋ, never σ values), not of truss-model's spectrum. At any other ẋ (a backend that returns a
//! point it never evaluated) the measure is computed afresh.
//!
//! **Inactivity certificate.** On small trusses (the dense spectrum) the barrier can also prove
//! its rows inactive at a candidate ẋ without a spectrum of R(x⁺)
//! ([`ConstraintSet::nonlinear_lower_bound`]). By Weyl's inequality every singular value of
//! R(x⁺) lies within ‖R(x⁺) − R(x_k)‖₂ of the same-index one of R(x_k), so with an upper
//! bound δ on that norm computed edge by edge (the smaller of the Frobenius norm and
//! √(‖E‖₁‖E‖∞), [`truss_model::Truss::rigidity_difference_bound`]) every row satisfies
//! g_j = σ_j(x⁺) − c ≥ σ_crit(x⁺) − c ≥ σ_crit(x_k) − δ − e − c, where e = 100·n·ε·2‖R‖_F
//! covers the two SVDs' rounding (σ computed by a backward-stable SVD is exact for a matrix
//! within a few n·ε‖R‖ of R). x⁺ is the same prediction the rows use; only the SVD of R(x⁺)
//! and the gradient are skipped. The bound is remembered with its ẋ (bitwise, like the
//! prediction memo), and the verification of that ẋ reads it: a bound at or above c proves a
//! violation of exactly 0, the number the fresh spectrum gives there. On the sparse path there
//! is no certificate (the sparse spectrum's values carry a residual tolerance, not a
//! backward-error bound).

use nalgebra::{DMatrix, DMatrixViewMut, DVector, DVectorViewMut};
use truss_model::{RigiditySpectrum, SpectrumOptions};

use crate::{ConstraintSet, OptError, Result, RowCounts, StepContext, VarLayout};

/// Length scale (m) of the barrier's value where the predicted lengths fold a tube
/// ([`Barrier::fold_fallback`]): a fold of this size doubles the violation.
const FOLD_SCALE: f64 = 0.01;

/// Speed scale (m/s) of the barrier's value where the predicted lengths have no pose near
/// the continuation path ([`Barrier::fold_fallback`]).
const FALLBACK_SPEED: f64 = 0.01;

/// Rounding allowance of the inactivity certificate, in units of n·ε·‖R‖_F per SVD (module
/// docs, "Inactivity certificate").
const SVD_ERROR_FACTOR: f64 = 100.0;

/// How the barrier predicts the next pose x⁺ from ẋ.
///
/// One setting for every caller (controller, analyses, command line), named `kinematic` and
/// `euler` in files and on the command line ([`Prediction::name`], [`std::str::FromStr`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// x⁺ = realise(L(x_k) + Δt R(x_k) ẋ): the perimeter-preserving kinematics. The default:
    /// under it the barrier holds on the exact kinematics, not only in the model.
    #[default]
    Kinematic,
    /// x⁺ = x_k + Δt ẋ (the paper's model).
    Euler,
}

impl Prediction {
    /// Every prediction, the default first.
    pub const ALL: [Prediction; 2] = [Prediction::Kinematic, Prediction::Euler];

    /// The name used in files and on the command line: `kinematic` or `euler`.
    pub fn name(self) -> &'static str {
        match self {
            Prediction::Kinematic => "kinematic",
            Prediction::Euler => "euler",
        }
    }
}

impl std::fmt::Display for Prediction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown prediction name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown prediction {0:?}; valid predictions: kinematic, euler")]
pub struct UnknownPrediction(pub String);

impl std::str::FromStr for Prediction {
    type Err = UnknownPrediction;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Prediction::ALL
            .into_iter()
            .find(|p| p.name() == s.trim())
            .ok_or_else(|| UnknownPrediction(s.to_string()))
    }
}

/// DTCBF rigidity barrier with margin σ_min > 0 and decay rate α ∈ (0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Barrier {
    sigma_min: f64,
    alpha: f64,
    prediction: Prediction,
    cluster_tol: f64,
}

impl Default for Barrier {
    fn default() -> Self {
        Self {
            sigma_min: crate::defaults::SIGMA_MIN,
            alpha: crate::defaults::ALPHA,
            prediction: Prediction::default(),
            cluster_tol: 1e-3,
        }
    }
}

impl Barrier {
    /// Barrier with margin σ_min > 0 and decay α ∈ (0, 1].
    pub fn new(sigma_min: f64, alpha: f64) -> Result<Self> {
        if !(sigma_min.is_finite() && sigma_min > 0.0) {
            return Err(OptError::InvalidParameter {
                name: "sigma_min".into(),
                value: sigma_min,
                reason: "must be positive".into(),
            });
        }
        if !(alpha > 0.0 && alpha <= 1.0) {
            return Err(OptError::InvalidParameter {
                name: "alpha".into(),
                value: alpha,
                reason: "must lie in (0, 1]".into(),
            });
        }
        Ok(Self {
            sigma_min,
            alpha,
            ..Self::default()
        })
    }
    /// Choose the pose prediction.
    pub fn with_prediction(mut self, prediction: Prediction) -> Self {
        self.prediction = prediction;
        self
    }
    /// Relative width of the singular-value cluster constrained together (default 1e-3).
    pub fn with_cluster_tol(mut self, tol: f64) -> Result<Self> {
        if !(tol.is_finite() && tol >= 0.0) {
            return Err(OptError::InvalidParameter {
                name: "cluster_tol".into(),
                value: tol,
                reason: "must be finite and non-negative".into(),
            });
        }
        self.cluster_tol = tol;
        Ok(self)
    }
    /// σ_min relative to the nominal pose: `fraction` · σ_crit(x_nominal), `fraction` in
    /// (0, 1). Large trusses have small σ_crit (0.003 on strip-101), below the default absolute
    /// σ_min, whose nominal pose would then lie in the forbidden set.
    pub fn relative_sigma_min(truss: &truss_model::Truss, fraction: f64) -> Result<f64> {
        if !(fraction.is_finite() && fraction > 0.0 && fraction < 1.0) {
            return Err(OptError::InvalidParameter {
                name: "sigma_min_rel".into(),
                value: fraction,
                reason: "must lie in (0, 1): σ_min = F · σ_crit(nominal) below the nominal margin"
                    .into(),
            });
        }
        Ok(fraction * truss.sigma_crit(truss.nominal_pose())?)
    }

    /// The barrier with σ_min = `fraction` · σ_crit(x_nominal) ([`Self::relative_sigma_min`]).
    pub fn relative(truss: &truss_model::Truss, fraction: f64, alpha: f64) -> Result<Self> {
        Self::new(Self::relative_sigma_min(truss, fraction)?, alpha)
    }

    /// σ_min.
    pub fn sigma_min(&self) -> f64 {
        self.sigma_min
    }
    /// α.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    /// The prediction in use.
    pub fn prediction(&self) -> Prediction {
        self.prediction
    }

    /// h(x_k) = σ_crit(x_k) − σ_min.
    pub fn h_now(&self, ctx: &StepContext) -> Result<f64> {
        Ok(ctx.sigma_crit()? - self.sigma_min)
    }

    /// The bound c = σ_min + (1 − α) h(x_k) that σ_crit(x⁺) must respect.
    pub fn bound(&self, ctx: &StepContext) -> Result<f64> {
        Ok(self.sigma_min + (1.0 - self.alpha) * self.h_now(ctx)?)
    }

    /// Predicted pose x⁺ for a candidate ẋ.
    pub fn predict(&self, ctx: &StepContext, xdot: &DVector<f64>) -> Result<DVector<f64>> {
        match self.prediction {
            Prediction::Euler => Ok(&ctx.x + xdot * ctx.dt),
            Prediction::Kinematic => {
                let lengths = &ctx.lengths + rate_at_xk(ctx, xdot)? * ctx.dt;
                Ok(ctx.truss.realise_least_squares(&lengths, &ctx.x)?)
            }
        }
    }

    /// [`Self::predict`] on a small truss into `sc.xp`, with ẋ given as a slice: the same
    /// operations entry by entry, so the same x⁺ bit for bit, without allocating once the
    /// buffers have the truss's sizes. On the large-truss path it calls [`Self::predict`].
    fn predict_into(
        &self,
        ctx: &StepContext,
        xdot: &[f64],
        sc: &mut crate::context::PredictScratch,
    ) -> Result<()> {
        if sc.xdot.len() != xdot.len() {
            sc.xdot = DVector::zeros(xdot.len());
        }
        sc.xdot.as_mut_slice().copy_from_slice(xdot);
        if ctx.truss.uses_sparse() {
            sc.xp = self.predict(ctx, &sc.xdot)?;
            return Ok(());
        }
        match self.prediction {
            Prediction::Euler => {
                // x + Δt ẋ, entry by entry as `&ctx.x + xdot * ctx.dt`.
                if sc.xp.len() != xdot.len() {
                    sc.xp = DVector::zeros(xdot.len());
                }
                sc.xp.copy_from(&sc.xdot);
                sc.xp *= ctx.dt;
                sc.xp += &ctx.x;
            }
            Prediction::Kinematic => {
                // L(x_k) + Δt R(x_k) ẋ, as `&ctx.lengths + (ctx.rigidity() * xdot) * ctx.dt`
                // (the product by the same gemm as `*`).
                let r = ctx.rigidity();
                if sc.lengths.len() != r.nrows() {
                    sc.lengths = DVector::zeros(r.nrows());
                }
                sc.lengths.gemm(1.0, r, &sc.xdot, 0.0);
                sc.lengths *= ctx.dt;
                sc.lengths += &ctx.lengths;
                ctx.truss.realise_least_squares_into(
                    &sc.lengths,
                    &ctx.x,
                    &mut sc.xp,
                    &mut sc.realise,
                )?;
            }
        }
        Ok(())
    }

    /// h(x⁺) for a candidate ẋ, by a fresh spectrum: the dense singular values alone on small
    /// trusses, the sparse spectrum warm-started from x_k's on large ones
    /// ([`truss_model::SpectrumMethod`]).
    pub fn h_next(&self, ctx: &StepContext, xdot: &DVector<f64>) -> Result<f64> {
        let xp = self.predict(ctx, xdot)?;
        if !ctx.truss.uses_sparse() {
            return Ok(sigma_crit_values_only(ctx.truss, &xp)? - self.sigma_min);
        }
        Ok(self.spectrum_at(ctx, &xp)?.sigma_crit() - self.sigma_min)
    }

    /// The spectrum at a predicted pose, complete for this barrier's cluster width and
    /// warm-started from the spectrum at x_k (the sparse method; the dense one ignores both).
    fn spectrum_at(&self, ctx: &StepContext, xp: &DVector<f64>) -> Result<RigiditySpectrum> {
        let rows = ctx
            .spectrum_cluster(self.cluster_tol)
            .ok()
            .flatten()
            .unwrap_or(0);
        if ctx.spectrum_values().is_ok() {
            // x⁺ = x_k bit for bit (ẋ = 0, a backend's usual first point: both predictions
            // return x_k itself there): on the sparse path the spectrum at x_k is already known,
            // complete for this width with every row's value; recomputing it from its own
            // vectors would only reproduce it to the residual tolerance.
            let same_pose = crate::context::bitwise_equal(xp, &ctx.x);
            // On small trusses the dense SVD of the same R(x_k) gives the context's spectrum
            // bit for bit (the dense method ignores the options).
            if same_pose && !ctx.truss.uses_sparse() {
                return Ok(ctx.spectrum()?.clone());
            }
            if ctx.truss.uses_sparse() && same_pose {
                let now = ctx.spectrum()?;
                if now.method() == truss_model::SpectrumMethod::Sparse
                    && now.is_complete_for(self.cluster_tol.max(truss_model::SPARSE_CLUSTER_TOL))
                    && now.sigma.len() > rows
                {
                    return Ok(now.clone());
                }
            }
        }
        let options = SpectrumOptions {
            method: None,
            cluster_tol: self.cluster_tol.max(truss_model::SPARSE_CLUSTER_TOL),
            warm_start: ctx.spectrum_if_computed(),
            min_count: rows,
        };
        Ok(RigiditySpectrum::with_options(ctx.truss, xp, &options)?)
    }

    /// ∂x⁺/∂ẋ = Δt [R(x⁺); A_fixed]⁻¹ [R(x_k); 0] (dense LU; minimally rigid trusses only, an
    /// error where the matrix is not square).
    fn prediction_jacobian(
        &self,
        ctx: &StepContext,
        xp: &DVector<f64>,
        n: usize,
    ) -> Result<DMatrix<f64>> {
        let r_next = ctx.truss.rigidity_matrix(xp)?;
        let kmat = ctx.truss.constraint_matrix(&r_next);
        let mut rhs = DMatrix::zeros(kmat.nrows(), n);
        rhs.rows_mut(0, ctx.rigidity().nrows())
            .copy_from(&(ctx.rigidity() * ctx.dt));
        // Over-braced trusses (K taller than wide) take `overbraced_prediction_rows` instead.
        let sol = (kmat.nrows() == n).then(|| kmat.lu().solve(&rhs)).flatten();
        sol.ok_or(OptError::Model(truss_model::ModelError::SingularPose {
            sigma: 0.0,
        }))
    }

    /// The key of this barrier's memo entries for an evaluation at `xdot`.
    fn memo_key(&self, xdot: DVector<f64>) -> crate::context::MemoKey {
        crate::context::MemoKey::new(self.prediction, self.cluster_tol, xdot)
    }

    /// The barrier row's value and gradient (w.r.t. ẋ) where the kinematic prediction's
    /// lengths L⁺ = L(x_k) + Δt R(x_k) ẋ have no realisation; both below −c, as if σ = 0.
    ///
    /// - Some tube breaks the triangle inequality (or an edge has no positive length): the
    ///   total fold deficit D = Σ_t max(0, max_k(l_k − l_i − l_j)) (m) is linear in ẋ piecewise,
    ///   g = −c − c·D/FOLD_SCALE with its exact gradient, which unfolds the tubes.
    /// - Otherwise (Newton found no pose near the continuation path; the lengths at ẋ = 0 are
    ///   realisable): g = −c·(1 + ‖ẋ‖²/ρ²), ρ = FALLBACK_SPEED, gradient −2cẋ/ρ², whose
    ///   linearisation asks to go back half-way towards ẋ = 0.
    ///
    /// A constant value (with any gradient) would stall every line search on this set.
    fn fold_fallback(
        &self,
        ctx: &StepContext,
        xdot: &DVector<f64>,
        c: f64,
    ) -> Result<(f64, DVector<f64>)> {
        let n = xdot.len();
        let rate = rate_at_xk(ctx, xdot)?;
        let lengths = &ctx.lengths + &rate * ctx.dt;
        let mut deficit = 0.0;
        let mut grad = DVector::zeros(n);
        // On the sparse path the gradient is Rᵀ w for the per-edge weights w (edge by edge, no
        // dense R); on small trusses the rows are added from the context's R as before.
        let sparse = ctx.truss.uses_sparse();
        let mut weights = DVector::zeros(if sparse { lengths.len() } else { 0 });
        for t in 0..lengths.len() / 3 {
            let l = [lengths[3 * t], lengths[3 * t + 1], lengths[3 * t + 2]];
            // The worst of the three inequalities l_k ≤ l_i + l_j of this tube.
            let (k, worst) = (0..3)
                .map(|k| (k, l[k] - l[(k + 1) % 3] - l[(k + 2) % 3]))
                .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
            if worst > 0.0 {
                deficit += worst;
                let rows = [3 * t + k, 3 * t + (k + 1) % 3, 3 * t + (k + 2) % 3];
                for (row, sign) in rows.into_iter().zip([1.0, -1.0, -1.0]) {
                    if sparse {
                        weights[row] += sign * ctx.dt;
                        continue;
                    }
                    // The row's 2D nonzeros only (the columns of the edge's two joints): adding
                    // its zeros changed nothing.
                    let edge = ctx.truss.edges()[row];
                    let dim = ctx.truss.dim();
                    for col in (0..dim).flat_map(|k| [dim * edge.a + k, dim * edge.b + k]) {
                        grad[col] += sign * ctx.dt * ctx.rigidity()[(row, col)];
                    }
                }
            }
        }
        if sparse && deficit > 0.0 {
            grad = rt_at_xk(ctx, &weights)?;
        }
        if deficit > 0.0 {
            let scale = c / FOLD_SCALE;
            return Ok((-c - scale * deficit, grad * -scale));
        }
        let rho2 = FALLBACK_SPEED * FALLBACK_SPEED;
        Ok((
            -c * (1.0 + xdot.norm_squared() / rho2),
            xdot * (-2.0 * c / rho2),
        ))
    }

    fn rows(&self, ctx: &StepContext) -> Result<usize> {
        if let Some(k) = ctx.spectrum_cluster(self.cluster_tol)? {
            return Ok(k);
        }
        // A sparse spectrum computed for a narrower width than this barrier's: recompute.
        Ok(self.spectrum_at(ctx, &ctx.x)?.cluster(self.cluster_tol))
    }
}

/// R(x_k) ẋ: the dense product on small trusses (bit for bit as before), the O(N_L·D) edge sum
/// on the sparse path, where the dense one is O(N_L·D·N) ([`truss_model::Truss::rigidity_times`]).
fn rate_at_xk(ctx: &StepContext, xdot: &DVector<f64>) -> Result<DVector<f64>> {
    if ctx.truss.uses_sparse() {
        Ok(ctx.truss.rigidity_times(&ctx.x, xdot)?)
    } else {
        Ok(ctx.rigidity() * xdot)
    }
}

/// R(x_k)ᵀ u, dense or edge by edge as [`rate_at_xk`].
fn rt_at_xk(ctx: &StepContext, u: &DVector<f64>) -> Result<DVector<f64>> {
    if ctx.truss.uses_sparse() {
        Ok(ctx.truss.rigidity_transpose_times(&ctx.x, u)?)
    } else {
        Ok(ctx.rigidity().tr_mul(u))
    }
}

/// The kinematic prediction's gradient rows (∂x⁺/∂ẋ)ᵀ g_j on the sparse path of a minimally
/// rigid truss, without the n×n matrix ∂x⁺/∂ẋ = Δt K⁻¹ [R(x_k); 0], K = [R(x⁺); A_fixed]
/// square: (∂x⁺/∂ẋ)ᵀ g = Δt [R(x_k); 0]ᵀ K⁻ᵀ g, one transposed sparse LU solve per row, what
/// the dense path's LU gives to rounding. `None` where it does not apply (K singular at x⁺, or
/// not square: over-braced trusses take `overbraced_prediction_rows`); the caller then takes
/// the dense path.
fn sparse_prediction_rows(
    ctx: &StepContext,
    xp: &DVector<f64>,
    grads: &[DVector<f64>],
) -> Result<Option<Vec<DVector<f64>>>> {
    let (n, k) = (ctx.truss.num_coords(), grads.len());
    let m = ctx.truss.num_edges();
    let mut y = DMatrix::from_fn(n, k, |i, j| grads[j][i]);
    let solved = if m + ctx.truss.fixed().len() == n {
        ctx.truss
            .solve_constraint_sparse(xp, &mut y, true)?
            .then_some(y)
    } else {
        None
    };
    let Some(y) = solved else {
        return Ok(None);
    };
    (0..k)
        .map(|j| Ok(rt_at_xk(ctx, &y.column(j).rows(0, m).into_owned())? * ctx.dt))
        .collect::<Result<Vec<_>>>()
        .map(Some)
}

/// The kinematic prediction's gradient rows (∂x⁺/∂ẋ)ᵀ g_j on an over-braced truss, where x⁺ is
/// the least-squares realisation of L* = L(x_k) + Δt R(x_k) ẋ
/// ([`truss_model::Truss::realise_least_squares`]). Stationarity of ½‖F‖² gives
/// ∂x⁺/∂L* = H⁻¹ R(x⁺)ᵀ with H = KᵀK + Σ_e r_e ∇²L_e(x⁺) symmetric
/// ([`truss_model::Truss::solve_realisation_hessian`]), so
/// (∂x⁺/∂ẋ)ᵀ g = Δt R(x_k)ᵀ R(x⁺) H⁻¹ g: one solve with H per row, sparse on large trusses.
fn overbraced_prediction_rows(
    ctx: &StepContext,
    xdot: &DVector<f64>,
    xp: &DVector<f64>,
    grads: &[DVector<f64>],
) -> Result<Vec<DVector<f64>>> {
    let n = ctx.truss.num_coords();
    let target = &ctx.lengths + rate_at_xk(ctx, xdot)? * ctx.dt;
    let g = DMatrix::from_fn(n, grads.len(), |i, j| grads[j][i]);
    let y = ctx.truss.solve_realisation_hessian(xp, &target, &g)?;
    if ctx.truss.uses_sparse() {
        // Edge by edge: no dense R(x⁺) (N_L × D·N) and no dense products with it.
        return (0..grads.len())
            .map(|j| {
                let ry = ctx.truss.rigidity_times(xp, &y.column(j).into_owned())?;
                Ok(rt_at_xk(ctx, &ry)? * ctx.dt)
            })
            .collect();
    }
    let r_next = ctx.truss.rigidity_matrix(xp)?;
    let ry = r_next * y;
    Ok((0..grads.len())
        .map(|j| ctx.rigidity().tr_mul(&ry.column(j)) * ctx.dt)
        .collect())
}

/// σ_crit(R(x)) from the singular values alone ([`RigiditySpectrum::dense_values`]), without
/// accumulating U and V, which is most of the cost of the SVD on large trusses. It equalled
/// [`truss_model::Truss::sigma_crit`] bit for bit at every pose tested (the larger values
/// differ in the last bits; `values_only_sigma_crit_equals_the_full_svd`).
fn sigma_crit_values_only(truss: &truss_model::Truss, x: &DVector<f64>) -> Result<f64> {
    let values = RigiditySpectrum::dense_values(truss, truss.rigidity_matrix(x)?)?;
    values
        .iter()
        .next()
        .copied()
        .ok_or(OptError::Model(truss_model::ModelError::SingularPose {
            sigma: 0.0,
        }))
}

impl ConstraintSet for Barrier {
    fn name(&self) -> &str {
        "barrier"
    }
    fn needs_spectrum(&self) -> bool {
        true
    }
    /// No linear rows (overrides the dense fallback's per-step blocks).
    fn linear_sparse(
        &self,
        _: &StepContext,
        _: &VarLayout,
        _: crate::SparseRowsMut<'_>,
        _: crate::SparseRowsMut<'_>,
    ) -> Result<()> {
        Ok(())
    }
    /// No objective terms (overrides the dense fallback, which would scan n² entries).
    fn objective_sparse(
        &self,
        _: &StepContext,
        _: &VarLayout,
        _: &mut crate::SparseObjectiveMut<'_>,
    ) {
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        Ok(RowCounts {
            nonlinear: self.rows(ctx)?,
            ..Default::default()
        })
    }
    /// The Weyl bound of the module docs ("Inactivity certificate"): dense spectrum only;
    /// `None` where x⁺ has no realisation or the truss uses the sparse path.
    fn nonlinear_lower_bound(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        z: &DVector<f64>,
    ) -> Result<Option<f64>> {
        // Small trusses only, where σ_crit(x_k) is the dense SVD's.
        let Ok(sigma_now) = ctx.sigma_crit() else {
            return Ok(None);
        };
        if ctx.truss.uses_sparse() {
            return Ok(None);
        }
        let xdot = &z.as_slice()[vars.xdot.clone()];
        // The same ẋ again this step (the backend's acceptance, then the verification's KKT
        // measure): the remembered bound, the same computation's result.
        if let Some(lower) = ctx.bound_memo.get(self.prediction, self.cluster_tol, xdot) {
            return Ok(Some(lower - self.bound(ctx)?));
        }
        // x⁺ into the context's buffers (no allocation in the steady state).
        let moved = ctx.predict_scratch.with(|sc| -> Result<Option<f64>> {
            if let Err(e) = self.predict_into(ctx, xdot, sc) {
                return match e {
                    OptError::Model(_) => Ok(None),
                    e => Err(e),
                };
            }
            Ok(ctx
                .truss
                .rigidity_difference_bound_with(&ctx.x, &sc.xp, &mut sc.columns)
                .ok())
        })?;
        let Some(moved) = moved else {
            return Ok(None);
        };
        // Unit rows: ‖R‖_F = √(2 N_L) at both poses.
        let r_norm = (2.0 * ctx.truss.num_edges() as f64).sqrt();
        let svd_error =
            SVD_ERROR_FACTOR * ctx.truss.num_coords() as f64 * f64::EPSILON * 2.0 * r_norm;
        let sigma_lower = sigma_now - moved * (1.0 + 1e-12) - svd_error;
        if !sigma_lower.is_finite() {
            return Ok(None);
        }
        ctx.bound_memo
            .put_from(self.prediction, self.cluster_tol, xdot, sigma_lower);
        Ok(Some(sigma_lower - self.bound(ctx)?))
    }
    fn nonlinear(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        z: &DVector<f64>,
        mut g: DVectorViewMut<'_, f64>,
        mut jac: DMatrixViewMut<'_, f64>,
    ) -> Result<()> {
        let c = self.bound(ctx)?;
        let n = vars.xdot.len();
        let xdot = z.rows(vars.xdot.start, n).into_owned();
        let k = g.len();
        let predicted = self.predict(ctx, &xdot).and_then(|xp| {
            let s = std::sync::Arc::new(self.spectrum_at(ctx, &xp)?);
            // Remembered for the verification's independent h(x⁺) at this same ẋ
            // (`independent_violation`), which would otherwise repeat both the prediction and
            // the spectrum (on small trusses too: there the dense SVD's σ_crit equalled the
            // values-only one bit for bit at every pose tested,
            // `values_only_sigma_crit_equals_the_full_svd`).
            ctx.prediction_memo.put(crate::context::MemoEntry {
                key: self.memo_key(xdot.clone()),
                xp: std::sync::Arc::new(xp.clone()),
                spectrum: std::sync::Arc::clone(&s),
            });
            Ok((xp, s))
        });
        let (xp, spectrum) = match predicted {
            Ok(v) => v,
            Err(OptError::Model(_)) if self.prediction == Prediction::Kinematic => {
                // The predicted lengths have no realisation: the row is violated by more than
                // c, by an amount with an exact gradient that leads back to realisable
                // lengths (fold_fallback), so that a line search sees the violation shrink.
                let (value, grad) = self.fold_fallback(ctx, &xdot, c)?;
                for j in 0..k {
                    g[j] = value;
                    for i in 0..n {
                        jac[(j, vars.xdot.start + i)] = grad[i];
                    }
                }
                return Ok(());
            }
            Err(OptError::Model(_)) => {
                // No valid next pose (zero-length edge): treat as σ = 0, which violates the
                // barrier, with a gradient pointing back towards ẋ = 0.
                for j in 0..k {
                    g[j] = -c;
                    for i in 0..n {
                        jac[(j, vars.xdot.start + i)] = -xdot[i];
                    }
                }
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        let grads: Vec<DVector<f64>> = (0..k)
            .map(|j| spectrum.value_gradient(ctx.truss, j.min(spectrum.sigma.len() - 1)))
            .collect();
        let sparse = ctx.truss.uses_sparse();
        let rows: Vec<DVector<f64>> = match self.prediction {
            Prediction::Euler => grads.iter().map(|g| g * ctx.dt).collect(),
            Prediction::Kinematic if ctx.truss.is_over_braced() => {
                overbraced_prediction_rows(ctx, &xdot, &xp, &grads)?
            }
            Prediction::Kinematic if sparse => match sparse_prediction_rows(ctx, &xp, &grads)? {
                Some(rows) => rows,
                None => {
                    let map = self.prediction_jacobian(ctx, &xp, n)?;
                    grads.iter().map(|g| map.tr_mul(g)).collect()
                }
            },
            Prediction::Kinematic => {
                let map = self.prediction_jacobian(ctx, &xp, n)?;
                grads.iter().map(|g| map.tr_mul(g)).collect()
            }
        };
        for (j, row) in rows.iter().enumerate() {
            let sigma = spectrum
                .sigma
                .get(j)
                .copied()
                .unwrap_or(spectrum.sigma[spectrum.sigma.len() - 1]);
            g[j] = sigma - c;
            for i in 0..n {
                jac[(j, vars.xdot.start + i)] = row[i];
            }
        }
        Ok(())
    }
    fn independent_violation(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        z: &DVector<f64>,
    ) -> Result<Option<f64>> {
        let c = self.bound(ctx)?;
        // This ẋ's inactivity certificate, if the barrier proved one this step (module docs,
        // "Inactivity certificate"): σ_crit(x⁺) ≥ bound ≥ c, so the violation is exactly 0.
        let xdot_slice = &z.as_slice()[vars.xdot.clone()];
        if let Some(lower) = ctx
            .bound_memo
            .get(self.prediction, self.cluster_tol, xdot_slice)
        {
            if lower >= c {
                return Ok(Some(0.0));
            }
        }
        let xdot = z.rows(vars.xdot.start, vars.xdot.len()).into_owned();
        // The barrier's own evaluation at this bit-identical ẋ, if it made one this step
        // (module docs, "Verification").
        if let Some(s) = ctx
            .prediction_memo
            .get(self.prediction, self.cluster_tol, &xdot)
        {
            if ctx.truss.uses_sparse() {
                return Ok(Some((c - s.sigma_crit()).max(0.0)));
            }
            // The dense path's arithmetic below, on the same σ_crit(x⁺) bits.
            let h = s.sigma_crit() - self.sigma_min;
            return Ok(Some((c - (h + self.sigma_min)).max(0.0)));
        }
        match self.h_next(ctx, &xdot) {
            Ok(h) => Ok(Some((c - (h + self.sigma_min)).max(0.0))),
            Err(OptError::Model(_)) => Ok(Some(c)),
            Err(e) => Err(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The values-only σ_crit used by `h_next` equals `Truss::sigma_crit` bit for bit, at
    /// nominal, generic and repeated-σ poses of 2D and 3D trusses.
    #[test]
    fn values_only_sigma_crit_equals_the_full_svd() -> Result<()> {
        for name in [
            "testbed-2d",
            "octahedron-3d",
            "strip-11",
            "lattice-4",
            "octahedron-chain-3",
        ] {
            // The dense path (values only is the dense path's shortcut): these sizes are above
            // the sparse threshold under Auto.
            let mut truss = truss_model::named(name)?;
            truss.set_spectrum_method(truss_model::SpectrumMethod::Dense);
            for k in 0..4 {
                // Nominal (repeated σ on the presets) and perturbed, generic poses.
                let x = truss.nominal_pose()
                    + DVector::from_fn(truss.num_coords(), |i, _| {
                        0.02 * k as f64 * ((i * 7 + k) as f64).sin()
                    });
                let full = truss.sigma_crit(&x)?;
                let fast = sigma_crit_values_only(&truss, &x)?;
                assert_eq!(
                    full.to_bits(),
                    fast.to_bits(),
                    "{name} pose {k}: {full} vs {fast}"
                );
            }
        }
        Ok(())
    }
}
