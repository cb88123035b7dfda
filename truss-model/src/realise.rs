//! Realisation: joint positions whose edge lengths equal a given length vector, found by
//! Newton's method with continuation, the fixed coordinates held (docs/conventions.md §3, §6).
//!
//! Solves F(x) = [L(x) − L*; A_fixed (x − x_start)] = 0 with the Jacobian [R(x); A_fixed],
//! moving the length target from L(x_start) to L* in as few continuation steps as converge
//! (halving on failure). A half-converged pose is never returned.
//!
//! **Branch guard.** Lengths alone do not fix a pose: the same L* has several realisations
//! (branches), separated by singular configurations where det [R; A_fixed] = 0. A full Newton
//! step from far away can converge to another branch, and then everything evaluated at the
//! realised pose (the barrier's prediction above all) jumps. So on the dense square path
//! (minimally rigid trusses below the sparse threshold) a Newton run is rejected, and the
//! continuation step halved, when the sign of det [R; A_fixed] at any iterate or at the
//! converged point differs from its sign at the run's start: every accepted pose lies on the
//! start's branch. The sparse LU path and the least-squares path (over-braced trusses) carry no
//! such guard.
//!
//! **Linear solves.** Each Newton step solves [R; A_fixed] Δx = F. Where the truss takes the
//! dense paths ([`Truss::uses_sparse`] false) that is an LU when the matrix is square and the
//! SVD least-squares solution when it is taller (over-braced). On the sparse paths it is the
//! sparse LU ([`Truss::solve_constraint_sparse`]) or the sparse normal equations with one
//! refinement step ([`Truss::solve_constraint_least_squares_sparse`]), the same step to
//! rounding; where either does not apply (singular or too ill-conditioned at the iterate) the
//! dense solve is used for that step.

use nalgebra::{DMatrix, DVector};

use crate::{DenseLu, ModelError, Result, Truss};

/// Tolerances of [`Truss::realise_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealiseOptions {
    /// Convergence: max |L(x) − L*| below this (m). Default 1e-11.
    pub tol: f64,
    /// Newton iterations per continuation step. Default 20.
    pub max_iter: usize,
    /// Times a continuation step may be halved. Default 10.
    pub max_halvings: usize,
}

impl Default for RealiseOptions {
    fn default() -> Self {
        Self {
            tol: 1e-11,
            max_iter: 20,
            max_halvings: 10,
        }
    }
}

/// Every buffer [`Truss::realise_into`] needs: the Newton iterate, the residual, the edge
/// lengths, the continuation's start lengths and goal, R(x), K = [R(x); A_fixed], the step and
/// the LU factors of K with their pivots ([`DenseLu`]). Start from `RealiseScratch::default()`
/// and reuse it: the buffers take their sizes on the first call (for one truss), after which
/// the dense square path allocates nothing. One scratch may serve several trusses; the
/// buffers are resized when the sizes change.
#[derive(Debug, Clone, Default)]
pub struct RealiseScratch {
    x: DVector<f64>,
    f: DVector<f64>,
    l: DVector<f64>,
    l_start: DVector<f64>,
    goal: DVector<f64>,
    r: DMatrix<f64>,
    k: DMatrix<f64>,
    dx: DVector<f64>,
    lu: DenseLu,
}

/// Make `v` have `n` entries, allocating only when its length differs.
fn fit(v: &mut DVector<f64>, n: usize) {
    if v.len() != n {
        *v = DVector::zeros(n);
    }
}

/// Iterations of [`Truss::realise_least_squares`]'s run.
pub const LSQ_MAX_ITER: usize = 50;
/// [`Truss::realise_least_squares`] stops when its step is below this, relative to
/// 1 + max |x_i| (m).
pub const LSQ_STEP_TOL: f64 = 1e-14;
/// Steps of [`Truss::realise_least_squares`] below this (relative, as above) are taken without
/// the line search.
pub const LSQ_FULL_STEP: f64 = 1e-8;
/// ... or when its step is below this (relative, as above) and no longer halves from one
/// iteration to the next: rounding, not convergence, sets its size there.
pub const LSQ_NOISE_TOL: f64 = 1e-11;

impl Truss {
    /// Joint positions with edge lengths `lengths` (N_L, m), starting from pose `start`
    /// (whose fixed coordinates are kept). Default [`RealiseOptions`].
    pub fn realise(&self, lengths: &DVector<f64>, start: &DVector<f64>) -> Result<DVector<f64>> {
        self.realise_with(lengths, start, &RealiseOptions::default())
    }

    /// [`Truss::realise`] with explicit options.
    pub fn realise_with(
        &self,
        lengths: &DVector<f64>,
        start: &DVector<f64>,
        opts: &RealiseOptions,
    ) -> Result<DVector<f64>> {
        let mut out = DVector::zeros(self.num_coords());
        self.realise_into(
            lengths,
            start,
            opts,
            &mut out,
            &mut RealiseScratch::default(),
        )?;
        Ok(out)
    }

    /// [`Truss::realise_with`] writing the pose into `out` and working in `scratch`: the same
    /// pose bit for bit (the same floating-point operations in the same order; the LU is
    /// [`DenseLu`], which reproduces nalgebra's), or the same error.
    ///
    /// `out` is resized to D·N entries only when its length differs; `scratch`'s buffers take
    /// their sizes on the first call. After that, on the dense square path (a truss that is
    /// not over-braced and below the sparse threshold, [`Truss::uses_sparse`] false) nothing
    /// is allocated unless an error is returned. The sparse paths and the over-braced dense
    /// path (an SVD least-squares step) still allocate inside their solves. On an error
    /// `out`'s contents are unspecified.
    pub fn realise_into(
        &self,
        lengths: &DVector<f64>,
        start: &DVector<f64>,
        opts: &RealiseOptions,
        out: &mut DVector<f64>,
        scratch: &mut RealiseScratch,
    ) -> Result<()> {
        self.check_target(lengths, start)?;
        self.edge_lengths_into(start, &mut scratch.l_start)?;
        fit(out, start.len());
        out.copy_from(start);
        let mut s: f64 = 0.0;
        let mut step: f64 = 1.0;
        let mut halvings = 0;
        while s < 1.0 {
            let next = (s + step).min(1.0);
            fit(&mut scratch.goal, lengths.len());
            for e in 0..lengths.len() {
                let ls = scratch.l_start[e];
                scratch.goal[e] = ls + (lengths[e] - ls) * next;
            }
            if self.newton(out, start, opts, scratch) {
                out.copy_from(&scratch.x);
                s = next;
                step = (step * 2.0).min(1.0 - s).max(f64::EPSILON);
            } else {
                halvings += 1;
                if halvings > opts.max_halvings {
                    return Err(ModelError::NoRealisation {
                        reason: format!(
                            "Newton did not converge (continuation stalled at {:.0}%)",
                            100.0 * s
                        ),
                    });
                }
                step *= 0.5;
            }
        }
        Ok(())
    }

    /// The start pose is valid and every target length is positive, finite and obeys its
    /// tube's triangle inequality.
    fn check_target(&self, lengths: &DVector<f64>, start: &DVector<f64>) -> Result<()> {
        self.check_pose(start)?;
        if lengths.len() != self.num_edges() {
            return Err(ModelError::SizeMismatch {
                what: "lengths".into(),
                expected: self.num_edges(),
                got: lengths.len(),
            });
        }
        if let Some(e) = lengths.iter().position(|l| !l.is_finite() || *l <= 0.0) {
            return Err(ModelError::NoRealisation {
                reason: format!("edge {} has length {}", e + 1, lengths[e]),
            });
        }
        for t in 0..self.num_triangles() {
            let (a, b, c) = (lengths[3 * t], lengths[3 * t + 1], lengths[3 * t + 2]);
            if a + b <= c || b + c <= a || c + a <= b {
                return Err(ModelError::NoRealisation {
                    reason: format!(
                        "triangle T{} violates the triangle inequality ({a:.4}, {b:.4}, {c:.4} m)",
                        t + 1
                    ),
                });
            }
        }
        Ok(())
    }

    /// True when [R; A_fixed] has more rows than columns (more edges than a minimally rigid
    /// truss needs, as on the triangular lattices): not every length vector near L(x) is
    /// realisable, and the kinematic prediction realises in the least-squares sense.
    pub fn is_over_braced(&self) -> bool {
        self.num_edges() + self.fixed().len() > self.num_coords()
    }

    /// The least-squares realisation of `lengths` from `start`: a local minimiser x of
    /// ½‖L(x) − L*‖² with the fixed coordinates held at `start`'s (docs/conventions.md §6).
    ///
    /// - On a truss that is not over-braced ([`Truss::is_over_braced`] false) every length
    ///   vector near L(x) is realisable, and this is [`Truss::realise`] itself.
    /// - On an over-braced truss it minimises ½‖F(x)‖², F = [L(x) − L*; A_fixed (x − x_start)],
    ///   from `start` by Newton steps H⁻¹KᵀF (H the exact Hessian,
    ///   [`Truss::solve_realisation_hessian`]; the Gauss–Newton step K⁺F where Newton's is not a
    ///   descent direction; K = [R(x); A_fixed]), each halved until ‖F‖² decreases,
    ///   until the step is below [`LSQ_STEP_TOL`] relative to the pose, or stops shrinking
    ///   below [`LSQ_NOISE_TOL`]. Where the lengths are realisable this is the exact
    ///   realisation; where they are not (an over-braced truss realises only the length
    ///   changes its motions produce, so L(x_k) + Δt R(x_k) ẋ is off that set at second order
    ///   in ẋ) it is the pose of an elastic truss whose edges all have the same stiffness,
    ///   pulled towards those lengths.
    ///
    /// The same length checks as [`Truss::realise`] apply (positive, finite lengths obeying
    /// every tube's triangle inequality); no convergence within [`LSQ_MAX_ITER`] iterations
    /// is [`ModelError::NoRealisation`].
    pub fn realise_least_squares(
        &self,
        lengths: &DVector<f64>,
        start: &DVector<f64>,
    ) -> Result<DVector<f64>> {
        if !self.is_over_braced() {
            return self.realise(lengths, start);
        }
        self.realise_least_squares_over_braced(lengths, start)
    }

    /// [`Truss::realise_least_squares`] writing the pose into `out` (resized to D·N entries
    /// only when its length differs) and working in `scratch`: the same pose bit for bit. On a
    /// truss that is not over-braced this is [`Truss::realise_into`] with the default options,
    /// allocation-free after the first call on the dense square path; on an over-braced truss
    /// the least-squares iteration itself still allocates (only the copy into `out` is saved).
    pub fn realise_least_squares_into(
        &self,
        lengths: &DVector<f64>,
        start: &DVector<f64>,
        out: &mut DVector<f64>,
        scratch: &mut RealiseScratch,
    ) -> Result<()> {
        if !self.is_over_braced() {
            return self.realise_into(lengths, start, &RealiseOptions::default(), out, scratch);
        }
        let x = self.realise_least_squares_over_braced(lengths, start)?;
        fit(out, x.len());
        out.copy_from(&x);
        Ok(())
    }

    /// The over-braced case of [`Truss::realise_least_squares`].
    fn realise_least_squares_over_braced(
        &self,
        lengths: &DVector<f64>,
        start: &DVector<f64>,
    ) -> Result<DVector<f64>> {
        self.check_target(lengths, start)?;
        let m = self.num_edges();
        let residual = |x: &DVector<f64>| -> Result<DVector<f64>> {
            let l = self.edge_lengths(x)?;
            let mut f = DVector::zeros(m + self.fixed().len());
            f.rows_mut(0, m).copy_from(&(&l - lengths));
            for (k, fc) in self.fixed().iter().enumerate() {
                let i = self.coord(fc.vertex, fc.axis);
                f[m + k] = x[i] - start[i];
            }
            Ok(f)
        };
        let no = |reason: String| ModelError::NoRealisation { reason };
        let mut x = start.clone();
        let mut f = residual(&x)?;
        let mut phi = f.norm_squared();
        let mut last_step = f64::INFINITY;
        for _ in 0..LSQ_MAX_ITER {
            let dx = self.least_squares_step(&x, lengths, &f)?;
            let size = dx.amax();
            let scale = 1.0 + x.amax();
            if size <= LSQ_STEP_TOL * scale
                || (size <= LSQ_NOISE_TOL * scale && size >= 0.5 * last_step)
            {
                return Ok(x);
            }
            last_step = size;
            // Backtracking on ½‖F‖²: both steps are descent directions.
            let mut t = 1.0;
            loop {
                let mut y = &x - &dx * t;
                // The fixed coordinates are held exactly (the step moves them by rounding).
                for fc in self.fixed() {
                    let i = self.coord(fc.vertex, fc.axis);
                    y[i] = start[i];
                }
                if let Ok(fy) = residual(&y) {
                    let phi_y = fy.norm_squared();
                    // Near the minimum the decrease (≈ ½ ∇φᵀΔx) falls below φ's own rounding,
                    // so a small step is taken whole: that is where Newton converges
                    // quadratically.
                    if phi_y <= phi || size * t <= LSQ_FULL_STEP * scale {
                        x = y;
                        f = fy;
                        phi = phi_y;
                        break;
                    }
                }
                t *= 0.5;
                if t < 1e-6 {
                    return Err(no(
                        "least-squares realisation: no decrease along the Newton step".into(),
                    ));
                }
            }
        }
        Err(no(format!(
            "least-squares realisation did not converge in {LSQ_MAX_ITER} iterations"
        )))
    }

    /// The step at x towards the least-squares realisation of `target` (F = `f` there): the
    /// Newton step H⁻¹ Kᵀ F of ½‖F‖² ([`Truss::solve_realisation_hessian`]) where it is a
    /// descent direction, otherwise the Gauss–Newton step K⁺ F (K = [R(x); A_fixed] taller than
    /// wide). Gauss–Newton alone converges only linearly, at a rate near 1 when the residual is
    /// large against K's smallest singular value squared; Newton's is quadratic.
    fn least_squares_step(
        &self,
        x: &DVector<f64>,
        target: &DVector<f64>,
        f: &DVector<f64>,
    ) -> Result<DVector<f64>> {
        let m = self.num_edges();
        let grad = if self.uses_sparse() {
            // Kᵀ F edge by edge: no dense K (N_L + F) × D·N on large trusses.
            let mut g = self.rigidity_transpose_times(x, &f.rows(0, m).into_owned())?;
            for (k, fc) in self.fixed().iter().enumerate() {
                g[self.coord(fc.vertex, fc.axis)] += f[m + k];
            }
            g
        } else {
            self.constraint_matrix(&self.rigidity_matrix(x)?).tr_mul(f)
        };
        let b = DMatrix::from_column_slice(grad.len(), 1, grad.as_slice());
        if let Ok(newton) = self.solve_realisation_hessian(x, target, &b) {
            let dx = newton.column(0).into_owned();
            if dx.dot(&grad) > 0.0 {
                return Ok(dx);
            }
        }
        if self.uses_sparse() {
            let b = DMatrix::from_column_slice(f.len(), 1, f.as_slice());
            if let Some(step) = self.solve_constraint_least_squares_sparse(x, &b, false)? {
                return Ok(step.column(0).into_owned());
            }
        }
        self.constraint_matrix(&self.rigidity_matrix(x)?)
            .svd(true, true)
            .solve(f, 1e-12)
            .ok()
            .filter(|dx| dx.iter().all(|v| v.is_finite()))
            .ok_or(ModelError::SingularPose { sigma: 0.0 })
    }

    /// H⁻¹ b per column of `b` (D·N rows), H = KᵀK + Σ_e r_e ∇²L_e(x) the Hessian of
    /// ½‖F‖² at the least-squares realisation x of `target` ([`Truss::realise_least_squares`];
    /// r = L(x) − L*, K = [R(x); A_fixed]). Since Kᵀ F = 0 there, ∂x/∂L* = H⁻¹ R(x)ᵀ: the
    /// derivative the kinematic prediction's gradient needs on over-braced trusses. Where the
    /// lengths are realisable (r = 0) H = KᵀK, and H⁻¹ R(x)ᵀ = K⁺ [I; 0].
    ///
    /// Sparse Cholesky on the cached pattern of RᵀR with one refinement step on the sparse
    /// paths ([`Truss::uses_sparse`]), falling back to the dense solve, which is a Cholesky of
    /// the dense H (an LU where H is not positive definite). A singular H is
    /// [`ModelError::SingularPose`].
    pub fn solve_realisation_hessian(
        &self,
        x: &DVector<f64>,
        target: &DVector<f64>,
        b: &DMatrix<f64>,
    ) -> Result<DMatrix<f64>> {
        let n = self.num_coords();
        if b.nrows() != n {
            return Err(ModelError::SizeMismatch {
                what: "right-hand side".into(),
                expected: n,
                got: b.nrows(),
            });
        }
        if target.len() != self.num_edges() {
            return Err(ModelError::SizeMismatch {
                what: "target lengths".into(),
                expected: self.num_edges(),
                got: target.len(),
            });
        }
        let residual = self.edge_lengths(x)? - target;
        if self.uses_sparse() {
            if let Some(y) = self.solve_realisation_hessian_sparse(x, &residual, b)? {
                return Ok(y);
            }
        }
        let k = self.constraint_matrix(&self.rigidity_matrix(x)?);
        let mut h = k.tr_mul(&k);
        let s = crate::sparse::hessian::Curvature::new(self, x, &residual)?;
        let dim = self.dim();
        for (e, edge) in self.edges().iter().enumerate() {
            for p in 0..2 * dim {
                let gp = if p < dim {
                    dim * edge.a + p
                } else {
                    dim * edge.b + p - dim
                };
                for q in 0..2 * dim {
                    let gq = if q < dim {
                        dim * edge.a + q
                    } else {
                        dim * edge.b + q - dim
                    };
                    h[(gp, gq)] += s.local(dim, e, p, q);
                }
            }
        }
        let y = match h.clone().cholesky() {
            Some(c) => Some(c.solve(b)),
            None => h.lu().solve(b),
        };
        y.filter(|y| y.iter().all(|v| v.is_finite()))
            .ok_or(ModelError::SingularPose { sigma: 0.0 })
    }

    /// Newton iterations towards `scratch.goal` from `x0`, the iterate in `scratch.x`; false
    /// unless converged (then `scratch.x` is the converged point).
    fn newton(
        &self,
        x0: &DVector<f64>,
        anchor: &DVector<f64>,
        opts: &RealiseOptions,
        scratch: &mut RealiseScratch,
    ) -> bool {
        let n = self.num_coords();
        let m = self.num_edges();
        let RealiseScratch {
            x,
            f,
            l,
            goal,
            r,
            k,
            dx,
            lu,
            ..
        } = scratch;
        fit(x, x0.len());
        x.copy_from(x0);
        fit(f, m + self.fixed().len());
        if r.nrows() != m || r.ncols() != n {
            *r = DMatrix::zeros(m, n);
        }
        // Sign of det [R; A_fixed] at x0 on the dense square path (the branch guard).
        let mut branch: Option<f64> = None;
        for iteration in 0..=opts.max_iter {
            if self.edge_lengths_into(x, l).is_err() {
                return false;
            }
            for e in 0..m {
                f[e] = l[e] - goal[e];
            }
            for (j, fc) in self.fixed().iter().enumerate() {
                let i = self.coord(fc.vertex, fc.axis);
                f[m + j] = x[i] - anchor[i];
            }
            if f.amax() < opts.tol {
                if let Some(s0) = branch {
                    // The converged point must be on the start's branch too.
                    if self.rigidity_matrix_into(x, r).is_err()
                        || self.constraint_matrix_into(r, k).is_err()
                        || lu.factor(k).is_err()
                    {
                        return false;
                    }
                    if lu.determinant().signum() != s0 {
                        return false;
                    }
                }
                return true;
            }
            if self.uses_sparse() {
                // Large trusses: the sparse LU of [R; A_fixed] when it is square, the
                // least-squares step through the sparse Cholesky of its normal matrix when it
                // is taller (over-braced); symbolic analyses cached in the truss.
                let mut step = DMatrix::from_column_slice(f.len(), 1, f.as_slice());
                if f.len() == n {
                    match self.solve_constraint_sparse(x, &mut step, false) {
                        Err(_) => return false,
                        Ok(true) => {
                            *x -= step.column(0);
                            continue;
                        }
                        Ok(false) => {}
                    }
                } else {
                    match self.solve_constraint_least_squares_sparse(x, &step, false) {
                        Err(_) => return false,
                        Ok(Some(step)) => {
                            // Stationary at a nonzero residual (lengths this over-braced truss
                            // cannot realise): ‖K Δx‖∞ ≤ 2D ‖Δx‖∞, so when the steps left
                            // cannot close the gap to the tolerance even to first order,
                            // assuming none is larger than this one (near a stationary point of
                            // Gauss–Newton they shrink), the run is given up as the full
                            // iteration count would end it, without spending it.
                            let steps_left = (opts.max_iter - iteration + 1) as f64;
                            let reach = 2.0 * self.dim() as f64 * step.amax() * steps_left;
                            if reach < f.amax() - opts.tol {
                                return false;
                            }
                            *x -= step.column(0);
                            continue;
                        }
                        Ok(None) => {}
                    }
                }
            }
            if self.rigidity_matrix_into(x, r).is_err()
                || self.constraint_matrix_into(r, k).is_err()
            {
                return false;
            }
            if k.nrows() == n {
                if lu.factor(k).is_err() {
                    return false;
                }
                let sign = lu.determinant().signum();
                if *branch.get_or_insert(sign) != sign {
                    return false;
                }
                fit(dx, n);
                dx.copy_from(f);
                if !lu.solve_mut(dx) {
                    return false;
                }
            } else {
                match k.clone().svd(true, true).solve(&*f, 1e-12) {
                    Ok(step) => *dx = step,
                    Err(_) => return false,
                }
            }
            if !dx.iter().all(|v| v.is_finite()) {
                return false;
            }
            *x -= &*dx;
        }
        false
    }

    /// The pose at roller displacements `d` (m, one per active roller) from the nominal
    /// configuration: tube lengths L₀ + Bᵀ d, realised from the nominal pose.
    pub fn pose_at_rollers(&self, d: &DVector<f64>) -> Result<DVector<f64>> {
        if d.len() != self.num_rollers() {
            return Err(ModelError::SizeMismatch {
                what: "roller displacements".into(),
                expected: self.num_rollers(),
                got: d.len(),
            });
        }
        let lengths = self.nominal_lengths() + self.roller_matrix() * d;
        self.realise(&lengths, self.nominal_pose())
    }

    /// Along the roller direction `dir`, a scale s with σ_crit of
    /// [`Truss::pose_at_rollers`]`(s·dir)` just above `target`: the bracket grows from
    /// `first` by factors of 1.5 until σ_crit ≤ `target` (or no realisation) or s reaches
    /// 2, then 40 bisections. The pose and s; `None` when σ_crit stays above `target`
    /// (a pose at a chosen rigidity margin, e.g. for near-boundary test and benchmark cases).
    pub fn pose_at_margin(
        &self,
        dir: &DVector<f64>,
        target: f64,
        first: f64,
    ) -> Option<(DVector<f64>, f64)> {
        let above = |s: f64| {
            self.pose_at_rollers(&(dir * s))
                .and_then(|x| self.sigma_crit(&x))
                .is_ok_and(|v| v > target)
        };
        let (mut lo, mut hi) = (0.0, 0.0);
        let mut s = first;
        while s < 2.0 {
            if above(s) {
                lo = s;
            } else {
                hi = s;
                break;
            }
            s *= 1.5;
        }
        if hi == 0.0 {
            return None;
        }
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if above(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some((self.pose_at_rollers(&(dir * lo)).ok()?, lo))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn realises_the_nominal_lengths_from_a_perturbed_start() {
        let t = crate::testbed_2d();
        let mut start = t.nominal_pose().clone();
        start[10] += 0.05;
        start[11] -= 0.03;
        let x = t.realise(t.nominal_lengths(), &start).unwrap();
        let l = t.edge_lengths(&x).unwrap();
        assert!((l - t.nominal_lengths()).amax() < 1e-10);
        for f in t.fixed() {
            let i = t.coord(f.vertex, f.axis);
            assert_eq!(x[i], start[i]);
        }
    }

    #[test]
    fn triangle_inequality_violation_is_a_typed_error() {
        let t = crate::testbed_2d();
        let mut l = t.nominal_lengths().clone();
        l[0] = 2.5;
        let e = t.realise(&l, t.nominal_pose()).unwrap_err();
        assert!(matches!(e, ModelError::NoRealisation { .. }));
    }

    #[test]
    fn pose_at_rollers_keeps_perimeters_and_checks_sizes() {
        let t = crate::testbed_2d();
        let x0 = t.pose_at_rollers(&DVector::zeros(t.num_rollers())).unwrap();
        assert!((x0 - t.nominal_pose()).amax() < 1e-12);
        let d = DVector::from_fn(t.num_rollers(), |i, _| 0.02 * (i as f64 - 2.0));
        let x = t.pose_at_rollers(&d).unwrap();
        let l = t.edge_lengths(&x).unwrap();
        let expected = t.nominal_lengths() + t.roller_matrix() * &d;
        assert!((l - expected).amax() < 1e-10);
        assert!(matches!(
            t.pose_at_rollers(&DVector::zeros(2)),
            Err(ModelError::SizeMismatch { .. })
        ));
    }

    /// Sign of det [R; A_fixed] at x (the dense square path's branch).
    fn branch(t: &Truss, x: &DVector<f64>) -> f64 {
        let r = t.rigidity_matrix(x).unwrap();
        t.constraint_matrix(&r).lu().determinant().signum()
    }

    #[test]
    fn every_realisation_stays_on_the_branch_of_its_start() {
        // Large length steps from poses away from nominal: a full Newton step from such a
        // start can converge to a pose on the far side of a singular configuration. Whatever
        // the continuation does, an accepted pose must keep the start's sign of det K.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        for t in [crate::testbed_2d(), crate::octahedron_3d()] {
            let nr = t.num_rollers();
            let (mut realised, mut tried) = (0, 0);
            for _ in 0..300 {
                let d0 = DVector::from_fn(nr, |_, _| rng.gen_range(-0.25..0.25));
                let Ok(x0) = t.pose_at_rollers(&d0) else {
                    continue;
                };
                let step = DVector::from_fn(nr, |_, _| rng.gen_range(-0.2..0.2));
                let lengths = t.nominal_lengths() + t.roller_matrix() * (&d0 + step);
                tried += 1;
                if let Ok(x) = t.realise(&lengths, &x0) {
                    realised += 1;
                    let l = t.edge_lengths(&x).unwrap();
                    assert!((l - &lengths).amax() < 1e-10);
                    assert_eq!(
                        branch(&t, &x),
                        branch(&t, &x0),
                        "{}: jumped branch",
                        t.name()
                    );
                }
            }
            // The check ran on most draws.
            assert!(realised * 2 > tried, "{}: {realised} of {tried}", t.name());
        }
    }

    #[test]
    fn pose_at_margin_lands_just_above_the_target() {
        // σ_crit is continuous along the ray, so after 40 bisections the pose's margin is
        // within Lipschitz · bracket / 2⁴⁰ of the target, above it.
        for t in [crate::testbed_2d(), crate::octahedron_3d()] {
            let dir = DVector::from_fn(t.num_rollers(), |i, _| if i % 2 == 0 { 1.0 } else { -0.5 });
            let target = 0.065;
            let (x, s) = t.pose_at_margin(&dir, target, 0.02).unwrap();
            let sigma = t.sigma_crit(&x).unwrap();
            assert!(
                sigma > target && sigma - target < 1e-6,
                "{}: σ {sigma} at s {s}",
                t.name()
            );
            // Within 2 mm of roller travel the margin stays near its nominal value.
            assert!(t.pose_at_margin(&(&dir * 1e-3), target, 0.02).is_none());
        }
    }
}
