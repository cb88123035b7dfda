//! The reachability program's data for one truss, direction and failure set: the rows of
//! the NLP of [`crate::analysis::reach`] (ray, tube lengths, failed rollers, σ block, length bounds,
//! triangle margins, branch row) and the measurements its certification reuses.

use nalgebra::{DMatrix, DVector};
use solvers::truss_opt::{edge_distance, non_adjacent_pairs, GenericNlp, VectorFn};
use truss_model::{RigiditySpectrum, Truss};

use super::types::ReachConfig;
use crate::analysis::error::AnalysisError;
use crate::analysis::sweep::VerticalMotion;

/// Margin added to σ_min (and to the length and triangle bounds, in m) by the polish
/// program, so that its point certifies at the tolerance with room to spare.
const POLISH_MARGIN: f64 = 1e-5;

/// Fixed data of the program for one truss, direction and failure set.
pub(super) struct Setup<'a> {
    pub(super) truss: &'a Truss,
    pub(super) config: &'a ReachConfig,
    pub(super) failed: Vec<usize>,
    pub(super) u: (f64, f64),
    pub(super) p0: DVector<f64>,
    /// Rows spanning the complement of range Bᵀ (count × N_L).
    pub(super) complement: DMatrix<f64>,
}

impl<'a> Setup<'a> {
    pub(super) fn new(
        truss: &'a Truss,
        config: &'a ReachConfig,
        failed: &[usize],
        u: (f64, f64),
    ) -> Self {
        Self {
            truss,
            config,
            failed: failed.to_vec(),
            u,
            p0: truss.target_position(truss.nominal_pose()),
            complement: range_complement(truss.roller_matrix()),
        }
    }

    /// Axes of the target held by the ray equation: x, y and, in 3D with z held, z.
    pub(super) fn target_axes(&self) -> usize {
        match (self.truss.dim(), self.config.vertical) {
            (3, VerticalMotion::Held) => 3,
            _ => 2,
        }
    }

    pub(super) fn radial(&self, p: &DVector<f64>) -> f64 {
        (p[0] - self.p0[0]) * self.u.0 + (p[1] - self.p0[1]) * self.u.1
    }

    /// Distance of the target from the ray (and from z₀ when held), m.
    pub(super) fn off_ray(&self, p: &DVector<f64>) -> f64 {
        let t = self.radial(p);
        let ex = p[0] - self.p0[0] - t * self.u.0;
        let ey = p[1] - self.p0[1] - t * self.u.1;
        let ez = if self.target_axes() == 3 {
            p[2] - self.p0[2]
        } else {
            0.0
        };
        (ex * ex + ey * ey + ez * ez).sqrt()
    }

    /// The program from pose `xs`, in z = [x − x_s; t − t_s]: maximise t (`polish` false), or
    /// (`polish` true) find the feasible point nearest to x_s, min ½‖z‖², with σ_min raised
    /// by the polish margin so that the result certifies with room to spare.
    pub(super) fn program(
        &self,
        xs: &DVector<f64>,
        polish: bool,
    ) -> Result<GenericNlp, AnalysisError> {
        let truss = self.truss;
        let n = truss.num_coords();
        let nz = n + 1;
        let ps = truss.target_position(xs);
        let ts = self.radial(&ps);
        let t_max = self.config.max_distance_for(truss);
        // Linear equalities: fixed coordinates, and the ray.
        let axes = self.target_axes();
        let nf = truss.fixed().len();
        let mut a = DMatrix::zeros(nf + axes, nz);
        let mut b = DVector::zeros(nf + axes);
        let x0 = truss.nominal_pose();
        for (r, f) in truss.fixed().iter().enumerate() {
            let i = truss.coord(f.vertex, f.axis);
            a[(r, i)] = 1.0;
            b[r] = x0[i] - xs[i];
        }
        let dir = [self.u.0, self.u.1, 0.0];
        for k in 0..axes {
            let r = nf + k;
            a[(r, truss.coord(truss.target(), k))] = 1.0;
            a[(r, n)] = -dir[k];
            b[r] = self.p0[k] + ts * dir[k] - ps[k];
        }
        let mut q = DVector::zeros(nz);
        let mut p = DMatrix::zeros(nz, nz);
        if polish {
            p.fill_with_identity();
        } else {
            q[n] = -1.0;
        }
        let box_width = 2.0 * t_max;
        let mut lo = vec![-box_width; nz];
        let mut hi = vec![box_width; nz];
        lo[n] = -ts;
        hi[n] = t_max - ts;
        let nlp = GenericNlp::new(nz)
            .quadratic(p, q)?
            .equalities(a, b)?
            .bounds(&lo, &hi)?;
        let (m_eq, eq) = self.equality_rows(xs);
        let extra = if polish { POLISH_MARGIN } else { 0.0 };
        let (m_in, ineq) = self.inequality_rows(xs, extra);
        Ok(nlp
            .nonlinear_equalities(m_eq, eq)
            .nonlinear_inequalities(m_in, ineq))
    }

    /// h(z) = [N; P_F] (L(x) − L₀) with Jacobian [N; P_F] R(x).
    pub(super) fn equality_rows(&self, xs: &DVector<f64>) -> (usize, VectorFn) {
        let truss = self.truss.clone();
        let pinv = self.truss.roller_matrix_pinv();
        let mut list: Vec<_> = self.complement.row_iter().map(|r| r.into_owned()).collect();
        list.extend(self.failed.iter().map(|&i| pinv.row(i).into_owned()));
        let m = list.len();
        let rows = if m == 0 {
            DMatrix::zeros(0, self.truss.num_edges())
        } else {
            DMatrix::from_rows(&list)
        };
        let xs = xs.clone();
        let f: VectorFn = Box::new(move |z, h, jac| {
            let n = truss.num_coords();
            let x = &xs + z.rows(0, n);
            match (truss.edge_lengths(&x), truss.rigidity_matrix(&x)) {
                (Ok(l), Ok(r)) => {
                    h.copy_from(&(&rows * (l - truss.nominal_lengths())));
                    jac.view_mut((0, 0), (m, n)).copy_from(&(&rows * r));
                }
                _ => h.fill(f64::NAN),
            }
        });
        (m, f)
    }

    /// g(z) = [σ_j − σ_min; L − L_min; L_a + L_b − L_c − margin; branch; d_ef − c] ≥ 0 with
    /// Jacobians, the last block (the distance of every pair of edges sharing no joint) when
    /// a clearance c is set. `extra` raises every bound (σ_min, L_min, the margin, c) by that
    /// much.
    pub(super) fn inequality_rows(&self, xs: &DVector<f64>, extra: f64) -> (usize, VectorFn) {
        let truss = self.truss.clone();
        let count = truss.num_edges().min(truss.num_coords()) - truss.num_rigid_modes();
        let k = self.config.singular_values.min(count.max(1));
        let n_len = if self.config.length_bounds {
            truss.num_edges()
        } else {
            0
        };
        let n_tri = 3 * truss.num_triangles();
        // The branch row: sign(det K(x)) = sign(det K(x₀)), K = [R; A_fixed] (square trusses).
        let branch = branch_reference(&truss);
        let pairs = match self.config.clearance {
            Some(_) => non_adjacent_pairs(&truss),
            None => Vec::new(),
        };
        let clearance = self.config.clearance.unwrap_or(0.0) + extra;
        let first_pair = k + n_len + n_tri + usize::from(branch.is_some());
        let m = first_pair + pairs.len();
        let sigma_min = self.config.sigma_min + extra;
        let l_min = truss.limits().length_min + extra;
        let margin = self.config.triangle_margin + extra;
        let xs = xs.clone();
        let f: VectorFn = Box::new(move |z, g, jac| {
            let n = truss.num_coords();
            let x = &xs + z.rows(0, n);
            let (l, r) = match (truss.edge_lengths(&x), truss.rigidity_matrix(&x)) {
                (Ok(l), Ok(r)) => (l, r),
                _ => {
                    g.fill(f64::NAN);
                    return;
                }
            };
            let spectrum = match RigiditySpectrum::from_matrix(&truss, &x, r.clone()) {
                Ok(s) => s,
                Err(_) => {
                    g.fill(f64::NAN);
                    return;
                }
            };
            for j in 0..k {
                let jj = j.min(spectrum.sigma.len() - 1);
                g[j] = spectrum.sigma[jj] - sigma_min;
                let grad = spectrum.value_gradient(&truss, jj);
                jac.view_mut((j, 0), (1, n)).copy_from(&grad.transpose());
            }
            for e in 0..n_len {
                g[k + e] = l[e] - l_min;
                jac.view_mut((k + e, 0), (1, n)).copy_from(&r.row(e));
            }
            for t in 0..n_tri / 3 {
                for c in 0..3 {
                    let row = k + n_len + 3 * t + c;
                    let (e1, e2, e3) = (3 * t + c, 3 * t + (c + 1) % 3, 3 * t + (c + 2) % 3);
                    g[row] = l[e1] + l[e2] - l[e3] - margin;
                    let grad = r.row(e1) + r.row(e2) - r.row(e3);
                    jac.view_mut((row, 0), (1, n)).copy_from(&grad);
                }
            }
            if let Some(scale) = branch {
                let row = k + n_len + n_tri;
                match scaled_determinant(&truss, &x, &r, scale) {
                    Some((value, grad)) => {
                        g[row] = value;
                        jac.view_mut((row, 0), (1, n)).copy_from(&grad.transpose());
                    }
                    None => g[row] = f64::NAN,
                }
            }
            // ∂d/∂a = (1 − s) n, ∂d/∂b = s n, ∂d/∂p = −(1 − t) n, ∂d/∂q = −t n (the piece's
            // gradient, truss_opt::Clearance).
            let dim = truss.dim();
            for (row, &(i, j)) in (first_pair..).zip(&pairs) {
                let (d, s, t, nrm) = edge_distance(&truss, &x, i, j);
                g[row] = d - clearance;
                jac.view_mut((row, 0), (1, n)).fill(0.0);
                let (e, f) = (truss.edges()[i], truss.edges()[j]);
                for (v, w) in [(e.a, 1.0 - s), (e.b, s), (f.a, -(1.0 - t)), (f.b, -t)] {
                    for c in 0..dim {
                        jac[(row, v * dim + c)] += w * nrm[c];
                    }
                }
            }
        });
        (m, f)
    }

    /// The smallest distance between two edges sharing no joint at `x` (m), when a
    /// clearance is set.
    pub(super) fn closest_pair(&self, x: &DVector<f64>) -> Option<f64> {
        self.config.clearance?;
        non_adjacent_pairs(self.truss)
            .into_iter()
            .map(|(i, j)| edge_distance(self.truss, x, i, j).0)
            .reduce(f64::min)
    }

    /// Roller displacements of pose `x`, d = (Bᵀ)⁺(L(x) − L₀), with d_F set to exactly 0.
    pub(super) fn rollers_of(&self, x: &DVector<f64>) -> Result<DVector<f64>, String> {
        let lengths = self.truss.edge_lengths(x).map_err(|e| e.to_string())?;
        let mut d = self.truss.roller_matrix_pinv() * (lengths - self.truss.nominal_lengths());
        for &i in &self.failed {
            d[i] = 0.0;
        }
        Ok(d)
    }

    /// Realise roller displacements `d` continuing from pose `from`.
    pub(super) fn realise(
        &self,
        d: &DVector<f64>,
        from: &DVector<f64>,
    ) -> Result<DVector<f64>, String> {
        let lengths = self.truss.nominal_lengths() + self.truss.roller_matrix() * d;
        self.truss
            .realise(&lengths, from)
            .map_err(|e| e.to_string())
    }

    /// Whether pose `x` satisfies σ_crit ≥ σ_min, the length bounds, the triangle margins and
    /// the clearance (when set) within tolerance; with σ_crit.
    pub(super) fn holds(&self, x: &DVector<f64>) -> Result<(bool, f64), String> {
        let tol = self.config.tolerance;
        let sigma = self.truss.sigma_crit(x).map_err(|e| e.to_string())?;
        let l = self.truss.edge_lengths(x).map_err(|e| e.to_string())?;
        let short = self.config.length_bounds && l.min() < self.truss.limits().length_min - tol;
        let flat = (0..self.truss.num_triangles()).any(|t| {
            (0..3).any(|c| {
                let (a, b, o) = (l[3 * t + c], l[3 * t + (c + 1) % 3], l[3 * t + (c + 2) % 3]);
                a + b - o < self.config.triangle_margin - tol
            })
        });
        let close = match (self.config.clearance, self.closest_pair(x)) {
            (Some(c), Some(d)) => d < c - tol,
            _ => false,
        };
        Ok((
            sigma >= self.config.sigma_min - tol && !short && !flat && !close,
            sigma,
        ))
    }
}

/// det K(x₀) of K = [R; A_fixed] at the nominal pose when K is square (minimally rigid
/// trusses), the scale of the branch row; `None` otherwise.
pub(super) fn branch_reference(truss: &Truss) -> Option<f64> {
    let r = truss.rigidity_matrix(truss.nominal_pose()).ok()?;
    let k = truss.constraint_matrix(&r);
    let det = (k.nrows() == k.ncols()).then(|| k.determinant())?;
    (det.is_finite() && det != 0.0).then_some(det)
}

/// det K(x)/det K(x₀) and its gradient, ∂det/∂x_k = det · tr(K⁻¹ ∂R/∂x_k) (Jacobi's formula;
/// ∂K/∂x_k is ∂R/∂x_k above the constant A_fixed rows). Positive on the nominal branch.
fn scaled_determinant(
    truss: &Truss,
    x: &DVector<f64>,
    r: &DMatrix<f64>,
    scale: f64,
) -> Option<(f64, DVector<f64>)> {
    let k = truss.constraint_matrix(r);
    let lu = k.lu();
    let det = lu.determinant();
    let value = det / scale;
    let n = truss.num_coords();
    let mut grad = DVector::zeros(n);
    if let Some(inv) = lu.try_inverse() {
        for c in 0..n {
            let mut e = DVector::zeros(n);
            e[c] = 1.0;
            let dr = truss.rigidity_matrix_derivative(x, &e).ok()?;
            // tr(K⁻¹ [dR; 0]) = Σ_ij (K⁻¹)_ji dR_ij over the rows of R.
            let mut tr = 0.0;
            for i in 0..dr.nrows() {
                for j in 0..n {
                    tr += inv[(j, i)] * dr[(i, j)];
                }
            }
            grad[c] = value * tr;
        }
    }
    value.is_finite().then_some((value, grad))
}

/// Rows spanning the orthogonal complement of the column space of `bt` (N_L × m), from its
/// SVD: the left singular vectors of (numerically) zero singular values.
fn range_complement(bt: &DMatrix<f64>) -> DMatrix<f64> {
    let rows = bt.nrows();
    // Pad to a square matrix so that the SVD returns a full set of left singular vectors.
    let mut padded = DMatrix::zeros(rows, rows);
    padded.columns_mut(0, bt.ncols()).copy_from(bt);
    let svd = padded.svd(true, false);
    let smax = svd.singular_values.max().max(1.0);
    let list: Vec<_> = match &svd.u {
        Some(u) => svd
            .singular_values
            .iter()
            .enumerate()
            .filter(|(_, s)| **s <= 1e-9 * smax)
            .map(|(j, _)| u.column(j).transpose())
            .collect(),
        None => Vec::new(),
    };
    if list.is_empty() {
        DMatrix::zeros(0, rows)
    } else {
        DMatrix::from_rows(&list)
    }
}
