//! Kinematics at a pose x: edge lengths, the rigidity matrix R(x), inverse kinematics,
//! loop-closure rows, the forward-kinematics Jacobian J(x) and task-space measures.
//!
//! Equations (docs/conventions.md §1, paper Eqs. 1–3 and 8):
//! - L̇ = R(x) ẋ, row e = (i, j): n_e = (p_i − p_j)/‖p_i − p_j‖ at columns of i, −n_e at j;
//! - L̇ = Bᵀ ḋ, inverse kinematics ḋ = (Bᵀ)⁺ R ẋ;
//! - ẋ = [R; A_fixed]⁻¹ [Bᵀ; 0] ḋ = J(x) ḋ.

use nalgebra::{DMatrix, DVector};

use crate::builder::{numerical_rank, RANK_TOL};
use crate::{ModelError, Result, Truss};

/// The forward-kinematics Jacobian at a pose, with its rank diagnosis.
#[derive(Debug, Clone, PartialEq)]
pub struct Jacobian {
    /// J(x): D·N rows × active rollers, metres of joint motion per metre of roller motion.
    pub matrix: DMatrix<f64>,
    /// Rank of [R; A_fixed] (D·N when the truss is rigid at x).
    pub rank: usize,
    /// True when [R; A_fixed] had more rows than columns and J was obtained by least squares
    /// (over-braced trusses such as the triangular lattice).
    pub least_squares: bool,
}

impl Truss {
    /// Edge lengths L(x) (N_L, m).
    pub fn edge_lengths(&self, x: &DVector<f64>) -> Result<DVector<f64>> {
        let mut l = DVector::zeros(self.edges.len());
        self.edge_lengths_into(x, &mut l)?;
        Ok(l)
    }

    /// Edge lengths L(x) written into `l`: [`Self::edge_lengths`] without allocating. `l` is
    /// resized to N_L only when its length differs (so once it has N_L entries nothing is
    /// allocated); every entry is overwritten. On an error (wrong or non-finite pose, a
    /// zero-length edge) `l`'s contents are unspecified.
    pub fn edge_lengths_into(&self, x: &DVector<f64>, l: &mut DVector<f64>) -> Result<()> {
        self.check_pose(x)?;
        if l.len() != self.edges.len() {
            *l = DVector::zeros(self.edges.len());
        }
        for (e, edge) in self.edges.iter().enumerate() {
            let d = self.edge_vector(x, e);
            let len = d.norm();
            if len <= f64::EPSILON * 16.0 {
                return Err(ModelError::ZeroLengthEdge {
                    a: self.labels[edge.a].clone(),
                    b: self.labels[edge.b].clone(),
                });
            }
            l[e] = len;
        }
        Ok(())
    }

    /// p_a − p_b of edge `e` as a length-D vector.
    pub(crate) fn edge_vector(&self, x: &DVector<f64>, e: usize) -> nalgebra::Vector3<f64> {
        let edge = self.edges[e];
        let mut d = nalgebra::Vector3::zeros();
        for k in 0..self.dim {
            d[k] = x[self.dim * edge.a + k] - x[self.dim * edge.b + k];
        }
        d
    }

    /// Rigidity matrix R(x) (N_L × D·N) such that L̇ = R ẋ (paper Eq. 2).
    pub fn rigidity_matrix(&self, x: &DVector<f64>) -> Result<DMatrix<f64>> {
        let mut r = DMatrix::zeros(self.edges.len(), self.num_coords());
        self.rigidity_matrix_into(x, &mut r)?;
        Ok(r)
    }

    /// Write R(x) into a preallocated N_L × D·N matrix (no allocation; every entry overwritten).
    pub fn rigidity_matrix_into(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) -> Result<()> {
        self.check_pose(x)?;
        if r.nrows() != self.edges.len() || r.ncols() != self.num_coords() {
            return Err(ModelError::SizeMismatch {
                what: "rigidity matrix buffer".into(),
                expected: self.edges.len() * self.num_coords(),
                got: r.nrows() * r.ncols(),
            });
        }
        r.fill(0.0);
        for (e, edge) in self.edges.iter().enumerate() {
            let d = self.edge_vector(x, e);
            let len = d.norm();
            if len <= f64::EPSILON * 16.0 {
                return Err(ModelError::ZeroLengthEdge {
                    a: self.labels[edge.a].clone(),
                    b: self.labels[edge.b].clone(),
                });
            }
            for k in 0..self.dim {
                let n = d[k] / len;
                r[(e, self.dim * edge.a + k)] = n;
                r[(e, self.dim * edge.b + k)] = -n;
            }
        }
        Ok(())
    }

    /// ‖R(y) − R(x)‖_F, edge by edge without forming either matrix (O(N_L·D), no
    /// allocation): row e of R(y) − R(x) is (n_e(y) − n_e(x)) at the columns of joint a and its
    /// negative at those of b, so the square of the norm is Σ_e 2‖n_e(y) − n_e(x)‖², with the
    /// unit edge vectors n_e computed as [`Self::rigidity_matrix`] computes its entries. By
    /// Weyl's inequality every singular value moves by at most this much between x and y:
    /// |σ_i(R(y)) − σ_i(R(x))| ≤ ‖R(y) − R(x)‖₂ ≤ ‖R(y) − R(x)‖_F.
    pub fn rigidity_difference_norm(&self, x: &DVector<f64>, y: &DVector<f64>) -> Result<f64> {
        self.check_pose(x)?;
        self.check_pose(y)?;
        let mut sum = 0.0;
        for (e, edge) in self.edges.iter().enumerate() {
            let (dx, dy) = (self.edge_vector(x, e), self.edge_vector(y, e));
            let (lx, ly) = (dx.norm(), dy.norm());
            if lx <= f64::EPSILON * 16.0 || ly <= f64::EPSILON * 16.0 {
                return Err(ModelError::ZeroLengthEdge {
                    a: self.labels[edge.a].clone(),
                    b: self.labels[edge.b].clone(),
                });
            }
            for k in 0..self.dim {
                let w = dy[k] / ly - dx[k] / lx;
                sum += 2.0 * w * w;
            }
        }
        Ok(sum.sqrt())
    }

    /// An upper bound on the spectral norm ‖R(y) − R(x)‖₂, the smaller of the Frobenius norm
    /// ([`Self::rigidity_difference_norm`]) and √(‖E‖₁‖E‖∞) for E = R(y) − R(x) (largest
    /// column and row sums of |E|; ‖E‖₂² ≤ ‖E‖₁‖E‖∞ holds for every matrix). Edge by edge,
    /// O(N_L·D); the second one is the tighter when the edges' changes are spread evenly.
    pub fn rigidity_difference_bound(&self, x: &DVector<f64>, y: &DVector<f64>) -> Result<f64> {
        self.rigidity_difference_bound_with(x, y, &mut Vec::new())
    }

    /// [`Self::rigidity_difference_bound`] with a caller-provided work vector for the column
    /// sums (D·N entries; cleared and refilled here, so it allocates only while its capacity
    /// is below D·N). The same value bit for bit, and no allocation once `columns` has held
    /// D·N entries.
    pub fn rigidity_difference_bound_with(
        &self,
        x: &DVector<f64>,
        y: &DVector<f64>,
        columns: &mut Vec<f64>,
    ) -> Result<f64> {
        let frobenius = self.rigidity_difference_norm(x, y)?;
        columns.clear();
        columns.resize(self.num_coords(), 0.0);
        let mut row_max: f64 = 0.0;
        for (e, edge) in self.edges.iter().enumerate() {
            let (dx, dy) = (self.edge_vector(x, e), self.edge_vector(y, e));
            let (lx, ly) = (dx.norm(), dy.norm());
            let mut row = 0.0;
            for k in 0..self.dim {
                let w = (dy[k] / ly - dx[k] / lx).abs();
                row += 2.0 * w;
                columns[self.dim * edge.a + k] += w;
                columns[self.dim * edge.b + k] += w;
            }
            row_max = row_max.max(row);
        }
        let col_max = columns.iter().copied().fold(0.0, f64::max);
        Ok(frobenius.min((col_max * row_max).sqrt()))
    }

    /// Directional derivative Ṙ(δ) = Σ_k δ_k ∂R/∂x_k (N_L × D·N): row e carries
    /// ṅ_e = (I − n nᵀ)(δ_a − δ_b)/L_e at the columns of a and −ṅ_e at those of b.
    pub fn rigidity_matrix_derivative(
        &self,
        x: &DVector<f64>,
        direction: &DVector<f64>,
    ) -> Result<DMatrix<f64>> {
        self.check_pose(x)?;
        if direction.len() != self.num_coords() {
            return Err(ModelError::SizeMismatch {
                what: "direction".into(),
                expected: self.num_coords(),
                got: direction.len(),
            });
        }
        let lengths = self.edge_lengths(x)?;
        let mut out = DMatrix::zeros(self.edges.len(), self.num_coords());
        for (e, edge) in self.edges.iter().enumerate() {
            let d = self.edge_vector(x, e);
            let len = lengths[e];
            let n = d / len;
            let mut dd = nalgebra::Vector3::zeros();
            for k in 0..self.dim {
                dd[k] = direction[self.dim * edge.a + k] - direction[self.dim * edge.b + k];
            }
            let ndot = (dd - n * n.dot(&dd)) / len;
            for k in 0..self.dim {
                out[(e, self.dim * edge.a + k)] = ndot[k];
                out[(e, self.dim * edge.b + k)] = -ndot[k];
            }
        }
        Ok(out)
    }

    /// Inverse kinematics ḋ = (Bᵀ)⁺ R(x) ẋ (paper Eq. 4): roller velocities (m/s) for a joint
    /// velocity ẋ (m/s).
    pub fn inverse_kinematics(
        &self,
        x: &DVector<f64>,
        xdot: &DVector<f64>,
    ) -> Result<DVector<f64>> {
        self.check_velocity(xdot)?;
        let r = self.rigidity_matrix(x)?;
        Ok(self.roller_blocks.apply(&(r * xdot)))
    }

    /// The matrix (Bᵀ)⁺ R(x) (active rollers × D·N) mapping ẋ to ḋ.
    pub fn inverse_kinematics_matrix(&self, x: &DVector<f64>) -> Result<DMatrix<f64>> {
        Ok(self.roller_blocks.apply_matrix(&self.rigidity_matrix(x)?))
    }

    /// Loop-closure matrix A_loop (triangles × D·N): row t is the sum of triangle t's rows of R,
    /// so A_loop ẋ is the rate of change of each tube's perimeter.
    pub fn loop_matrix(&self, x: &DVector<f64>) -> Result<DMatrix<f64>> {
        let r = self.rigidity_matrix(x)?;
        Ok(self.loop_matrix_from(&r))
    }

    /// A_loop from an already computed R.
    pub fn loop_matrix_from(&self, r: &DMatrix<f64>) -> DMatrix<f64> {
        let mut a = DMatrix::zeros(self.triangles.len(), self.num_coords());
        for (e, edge) in self.edges.iter().enumerate() {
            let mut row = a.row_mut(edge.triangle);
            row += r.row(e);
        }
        a
    }

    /// [R; A_fixed] stacked ((N_L + D(D+1)/2) × D·N).
    ///
    /// # Panics
    /// When `r` does not have D·N columns (as before [`Self::constraint_matrix_into`] existed;
    /// that function reports it as [`ModelError::SizeMismatch`] instead).
    pub fn constraint_matrix(&self, r: &DMatrix<f64>) -> DMatrix<f64> {
        let mut k = DMatrix::zeros(r.nrows() + self.fixed.len(), self.num_coords());
        if let Err(e) = self.constraint_matrix_into(r, &mut k) {
            panic!("constraint_matrix: {e}");
        }
        k
    }

    /// [R; A_fixed] written into `k`: [`Self::constraint_matrix`] without allocating. `r` is
    /// any matrix with D·N columns (normally R(x), N_L × D·N); `k` is resized to
    /// (rows of `r` + D(D+1)/2) × D·N only when its shape differs, so once it has that shape
    /// nothing is allocated. Every entry of `k` is overwritten. A wrong column count of `r` is
    /// [`ModelError::SizeMismatch`].
    pub fn constraint_matrix_into(&self, r: &DMatrix<f64>, k: &mut DMatrix<f64>) -> Result<()> {
        let n = self.num_coords();
        if r.ncols() != n {
            return Err(ModelError::SizeMismatch {
                what: "columns of the rigidity matrix".into(),
                expected: n,
                got: r.ncols(),
            });
        }
        let rows = r.nrows() + self.fixed.len();
        if k.nrows() != rows || k.ncols() != n {
            *k = DMatrix::zeros(rows, n);
        }
        k.rows_mut(0, r.nrows()).copy_from(r);
        k.rows_mut(r.nrows(), self.fixed.len())
            .copy_from(&self.fixed_matrix);
        Ok(())
    }

    /// Forward-kinematics Jacobian J(x) = [R; A_fixed]⁻¹ [Bᵀ; 0] (paper Eq. 8), D·N × active
    /// rollers. For minimally rigid trusses the system is square and solved by LU; over-braced
    /// trusses are solved in the least-squares sense (flagged in [`Jacobian::least_squares`]).
    /// A singular system (lost rigidity) is [`ModelError::SingularPose`].
    ///
    /// On the sparse paths ([`Truss::uses_sparse`]) J is computed without a dense
    /// factorisation, by the sparse normal equations of [R; A_fixed] with one refinement step
    /// ([`Truss::solve_constraint_least_squares_sparse`]; the least-squares solution, which is
    /// the exact solve when the system is square). Where that does not apply, or its refinement
    /// guard finds the system too ill-conditioned for the normal equations (near the dense rank
    /// test's threshold their error is of order one, far above the guard), the dense
    /// computation, with its rank test, decides.
    pub fn jacobian(&self, x: &DVector<f64>) -> Result<Jacobian> {
        if self.uses_sparse() {
            if let Some(j) = self.jacobian_sparse(x)? {
                return Ok(j);
            }
        }
        let r = self.rigidity_matrix(x)?;
        self.jacobian_with(&r, &self.roller_matrix)
    }

    /// J by the sparse normal equations (see [`Truss::jacobian`]); `None` to use the dense path.
    fn jacobian_sparse(&self, x: &DVector<f64>) -> Result<Option<Jacobian>> {
        let rows = self.edges.len() + self.fixed.len();
        let mut rhs = DMatrix::zeros(rows, self.roller_matrix.ncols());
        rhs.rows_mut(0, self.edges.len())
            .copy_from(&self.roller_matrix);
        Ok(self
            .solve_constraint_least_squares_sparse(x, &rhs, false)?
            .map(|matrix| Jacobian {
                matrix,
                rank: self.num_coords(),
                least_squares: rows > self.num_coords(),
            }))
    }

    /// J with a replaced roller-to-length map (used by the offset model: rhs = ∂L/∂ℓ · Bᵀ).
    pub fn jacobian_with(&self, r: &DMatrix<f64>, rhs_top: &DMatrix<f64>) -> Result<Jacobian> {
        let k = self.constraint_matrix(r);
        let mut rhs = DMatrix::zeros(k.nrows(), rhs_top.ncols());
        rhs.rows_mut(0, rhs_top.nrows()).copy_from(rhs_top);
        let n = self.num_coords();
        if k.nrows() == n {
            let sv = k.clone().singular_values();
            let smax = sv.max();
            let smin = sv.min();
            if smin <= RANK_TOL * smax.max(1.0) {
                return Err(ModelError::SingularPose { sigma: smin });
            }
            let lu = k.lu();
            let matrix = lu
                .solve(&rhs)
                .ok_or(ModelError::SingularPose { sigma: smin })?;
            Ok(Jacobian {
                matrix,
                rank: n,
                least_squares: false,
            })
        } else {
            let rank = numerical_rank(&k);
            if rank < n {
                let sv = k.clone().singular_values();
                return Err(ModelError::SingularPose { sigma: sv.min() });
            }
            // Full column rank: Householder QR is backward stable for least squares
            // (nalgebra's SVD solve loses up to ~1e-10 here, dimforge/nalgebra#1172).
            let qr = k.qr();
            let matrix = qr
                .r()
                .solve_upper_triangular(&(qr.q().transpose() * &rhs))
                .ok_or(ModelError::SingularPose { sigma: 0.0 })?;
            Ok(Jacobian {
                matrix,
                rank,
                least_squares: true,
            })
        }
    }

    /// Task Jacobian J_t: the D rows of J belonging to the target vertex (D × active rollers).
    pub fn task_jacobian(&self, jacobian: &DMatrix<f64>) -> DMatrix<f64> {
        jacobian.rows(self.dim * self.target, self.dim).into_owned()
    }

    /// Degraded Jacobian: J with the columns of the failed rollers (0-based) set to zero.
    pub fn degraded_jacobian(
        &self,
        jacobian: &DMatrix<f64>,
        failed: &[usize],
    ) -> Result<DMatrix<f64>> {
        let mut j = jacobian.clone();
        for &i in failed {
            if i >= j.ncols() {
                return Err(ModelError::UnknownRoller {
                    label: i + 1,
                    count: j.ncols(),
                });
            }
            j.column_mut(i).fill(0.0);
        }
        Ok(j)
    }

    fn check_velocity(&self, xdot: &DVector<f64>) -> Result<()> {
        if xdot.len() != self.num_coords() {
            return Err(ModelError::SizeMismatch {
                what: "velocity ẋ".into(),
                expected: self.num_coords(),
                got: xdot.len(),
            });
        }
        Ok(())
    }
}

/// Yoshikawa manipulability M = sqrt(det(J_t J_tᵀ)) of a task Jacobian (D × m).
pub fn manipulability(task_jacobian: &DMatrix<f64>) -> f64 {
    let g = task_jacobian * task_jacobian.transpose();
    g.determinant().max(0.0).sqrt()
}

/// Condition number σ_max/σ_min of a task Jacobian (∞ when it has lost rank).
pub fn condition_number(task_jacobian: &DMatrix<f64>) -> f64 {
    let sv = task_jacobian.clone().singular_values();
    let smax = sv.max();
    let smin = sv.min();
    if smin <= 0.0 || smin <= RANK_TOL * smax {
        f64::INFINITY
    } else {
        smax / smin
    }
}
