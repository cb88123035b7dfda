//! The sparse rigidity spectrum: σ_crit and its cluster without a dense SVD.
//!
//! R(x) has 2D nonzeros per row, so RᵀR is sparse with the pattern of the vertex adjacency
//! graph (a D×D block per vertex pair joined by an edge), and the pattern depends on the
//! topology only. The smallest non-structural singular values of R are found by block
//! inverse (subspace) iteration on K = RᵀR + s·I:
//!
//! 1. **Deflation.** The D(D+1)/2 rigid-body motions (translations and infinitesimal
//!    rotations about the centroid) span the structural null space of R in closed form:
//!    R q = 0 for every rigid motion q. An orthonormal basis Q of them is built from the joint
//!    positions and projected out of every iterate (W ← W − Q QᵀW). Since Q is an invariant
//!    subspace of K, the iteration then runs on K restricted to the complement of Q, whose
//!    eigenvalues are σ_j² + s for exactly the non-structural σ_j, and nothing is pinned (pinning
//!    coordinates would change the quantity).
//! 2. **Factorisation.** K is factored by a sparse Cholesky LLᵀ; its symbolic analysis
//!    (fill-reducing ordering, elimination tree) is done once per truss and cached in it
//!    ([`crate::Truss`] keeps it, cloned with it); each pose only refactors the values. The shift s
//!    (10⁻⁸ × the mean diagonal of RᵀR) makes K positive definite on Q without changing the
//!    vectors the iteration converges to.
//! 3. **Block iteration.** A block of b vectors, b larger than the cluster plus one guard
//!    vector, is multiplied by K⁻¹, deflated and orthonormalised; a Rayleigh–Ritz step (a thin
//!    dense SVD of the m×b matrix R W) gives the approximate singular triplets of R itself, so
//!    the values are as accurate as R's own rounding allows (no squaring of the condition).
//!    When the cluster at σ_crit (width `cluster_tol · max(σ_crit, 1)`) fills the block, the block
//!    doubles. A repeated σ_crit (multiplicity 2 on testbed-2d and 5 on the octahedron at their
//!    nominal poses) therefore always comes out whole.
//! 4. **Convergence.** Iteration stops when every returned pair has residual
//!    ‖Rᵀu_j − σ_j v_j‖ ≤ [`RESIDUAL_TOL`]·max(1, √(D·N/36)) (and R v_j = σ_j u_j holds by
//!    construction); or ≤ [`STALL_FACTOR`] times that once the residual has stopped falling
//!    (its best not halved over [`STAGNATION_WINDOW`] iterations: the rounding floor of a large
//!    truss, 2–4e-11 at D·N = 3006, where the strict 9.1e-12 is out of reach); or ≤
//!    [`STAGNATION_TOL`] after half of [`MAX_ITERATIONS`]. The first
//!    value outside the cluster is always converged and returned too, so the cluster is known to
//!    end there.
//! 5. **Warm start.** Passing the spectrum at a nearby pose (the barrier evaluates x⁺ near
//!    x_k) starts the block from its vectors: its converged pairs and then the rest of its
//!    final block (kept in the spectrum for this only), so that no column starts random (this
//!    cut the block iterations of octahedron-chain-64 by 40–50 % and of lattice-20 by 10–20 %);
//!    the result does not depend on the warm start beyond the residual tolerance.
//!
//! When the sparse method does not apply (a topology with fewer than D·N − D(D+1)/2 edges, a
//! degenerate pose whose rigid motions are linearly dependent, a failed factorisation, or no
//! convergence within [`MAX_ITERATIONS`]), the dense SVD is used instead and
//! [`crate::RigiditySpectrum::method`] says so.

use std::sync::{Arc, OnceLock};

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, Lu, SymbolicLlt, SymbolicLu};
use faer::sparse::{SparseColMat, SparseColMatRef, SymbolicSparseColMatRef};
use nalgebra::{DMatrix, DVector};

use crate::{ModelError, Result, Truss};

pub(crate) mod hessian;
pub(crate) mod rank;

/// Largest residual ‖Rᵀu_j − σ_j v_j‖ accepted for a returned singular pair (R's entries are
/// unit-vector components, so this is relative to ‖R‖ = O(1)).
/// Scaled by √(D·N/36) on trusses with more than 36 coordinates.
pub const RESIDUAL_TOL: f64 = 1e-12;

/// Residual accepted after half of [`MAX_ITERATIONS`] (the iteration has stagnated at its
/// rounding floor above the strict tolerance).
pub const STAGNATION_TOL: f64 = 1e-9;

/// Iterations over which a best residual within [`STALL_FACTOR`] × the strict tolerance that
/// has not halved counts as stalled at its rounding floor (accepted before half of
/// [`MAX_ITERATIONS`]).
pub const STAGNATION_WINDOW: usize = 4;

/// How far above the strict tolerance ([`RESIDUAL_TOL`] scaled by size) a stalled residual is
/// accepted: 10 (strip-1001's floor is 2–4e-11 against a strict 9.1e-12).
pub const STALL_FACTOR: f64 = 10.0;

/// Iterations of the block method before giving up (and falling back to the dense SVD).
pub const MAX_ITERATIONS: usize = 200;

/// Trusses with at least this many coordinates (D·N) take the sparse paths under
/// [`SpectrumMethod::Auto`]; smaller ones the dense ones, which are faster there. Measured on
/// the whole control step (`step_phases`, docs/performance.md, "Sixth round"): the sparse step
/// is faster from 24 coordinates on in 2D (strip-7) and from 45 in 3D (octahedron-chain-4), the
/// dense one below (the presets, strip-5, lattice-3, octahedron-chain-2 at 27). It was 60 when
/// only the spectrum was compared, before the later sparse rounds.
pub const SPARSE_MIN_COORDS: usize = 30;

/// Default relative cluster width the sparse spectrum is complete for: the barrier's default
/// cluster tolerance ([`crate::CLUSTER_TOL`] is narrower).
pub const SPARSE_CLUSTER_TOL: f64 = 1e-3;

/// How the rigidity spectrum is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpectrumMethod {
    /// Dense below [`SPARSE_MIN_COORDS`] coordinates, sparse from there on.
    #[default]
    Auto,
    /// The full dense SVD of R(x) (every singular value and vector).
    Dense,
    /// Block inverse iteration on the deflated RᵀR + s·I (the cluster at σ_crit and one more
    /// value); falls back to dense where it does not apply (module docs).
    Sparse,
}

impl SpectrumMethod {
    /// Every method, the default first.
    pub const ALL: [SpectrumMethod; 3] = [
        SpectrumMethod::Auto,
        SpectrumMethod::Dense,
        SpectrumMethod::Sparse,
    ];

    /// The name used on the command line: `auto`, `dense` or `sparse`.
    pub fn name(self) -> &'static str {
        match self {
            SpectrumMethod::Auto => "auto",
            SpectrumMethod::Dense => "dense",
            SpectrumMethod::Sparse => "sparse",
        }
    }

    /// Dense or sparse for a truss with `coords` coordinates (Auto resolved by size).
    pub fn resolve(self, coords: usize) -> SpectrumMethod {
        match self {
            SpectrumMethod::Auto if coords >= SPARSE_MIN_COORDS => SpectrumMethod::Sparse,
            SpectrumMethod::Auto => SpectrumMethod::Dense,
            other => other,
        }
    }
}

impl std::fmt::Display for SpectrumMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for SpectrumMethod {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self> {
        SpectrumMethod::ALL
            .into_iter()
            .find(|m| m.name() == s.trim())
            .ok_or_else(|| ModelError::UnknownSpectrumMethod {
                name: s.to_string(),
            })
    }
}

/// The per-truss cache of the sparsity pattern of RᵀR and its symbolic Cholesky analysis,
/// the pattern of [R; A_fixed] and its symbolic LU, built on first use, and the last few
/// numeric LUs of [R(x); A_fixed] keyed bitwise on x. Ignored by `PartialEq` (a function of the
/// topology and of the poses asked for).
#[derive(Clone, Default)]
pub(crate) struct PatternCache(
    OnceLock<Option<Arc<NormalPattern>>>,
    OnceLock<Option<SymbolicLu<usize>>>,
    OnceLock<Option<Arc<ConstraintPattern>>>,
    LuCache,
    OnceLock<Arc<Vec<Vec<(usize, f64)>>>>,
    pub(crate) hessian::HessianCache,
);

/// How many numeric LUs of [R(x); A_fixed] a truss keeps ([`LuCache`]).
const LU_CACHE_ENTRIES: usize = 4;

/// The last [`LU_CACHE_ENTRIES`] numeric LUs of [R(x); A_fixed], most recently used last, each
/// keyed on the bits of its pose x. A hit returns the factorisation a fresh one would compute
/// (the same matrix, the same deterministic code), so results do not depend on what is cached;
/// only the time does. Within one barrier evaluation the Newton realisation starts at x_k
/// every time, and in a closed loop the next step's pose is often the last prediction, so the
/// same poses recur. A clone of the truss starts with an empty cache.
#[derive(Default)]
pub(crate) struct LuCache(std::sync::Mutex<Vec<(Vec<u64>, Arc<Lu<usize, f64>>)>>);

impl Clone for LuCache {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl LuCache {
    fn key(x: &DVector<f64>) -> Vec<u64> {
        x.iter().map(|v| v.to_bits()).collect()
    }

    fn get(&self, key: &[u64]) -> Option<Arc<Lu<usize, f64>>> {
        // A poisoned or contended lock only costs the cache.
        let mut entries = self.0.try_lock().ok()?;
        let at = entries.iter().position(|(k, _)| k.as_slice() == key)?;
        let entry = entries.remove(at);
        let lu = Arc::clone(&entry.1);
        entries.push(entry);
        Some(lu)
    }

    fn put(&self, key: Vec<u64>, lu: Arc<Lu<usize, f64>>) {
        if let Ok(mut entries) = self.0.try_lock() {
            if entries.len() >= LU_CACHE_ENTRIES {
                entries.remove(0);
            }
            entries.push((key, lu));
        }
    }

    #[cfg(test)]
    fn len(&self) -> usize {
        self.0.lock().map_or(0, |e| e.len())
    }
}

/// The CSC pattern of the square [R; A_fixed] (rows sorted in every column) and where each
/// stored value comes from: `source[k] = Some((e, c))` for D·e + c into the unit edge vectors
/// with the sign `signs[k]`, `None` for a fixed-coordinate row (value 1).
pub(crate) struct ConstraintPattern {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    source: Vec<Option<usize>>,
    signs: Vec<f64>,
}

impl ConstraintPattern {
    fn build(truss: &Truss) -> Option<Self> {
        let (m, n, dim) = (truss.num_edges(), truss.num_coords(), truss.dim());
        if m + truss.fixed().len() != n {
            return None;
        }
        // (column, row, source, sign) for every stored entry, then sorted by column and row.
        let mut entries: Vec<(usize, usize, Option<usize>, f64)> =
            Vec::with_capacity(2 * dim * m + truss.fixed().len());
        for (e, edge) in truss.edges().iter().enumerate() {
            for k in 0..dim {
                entries.push((dim * edge.a + k, e, Some(dim * e + k), 1.0));
                entries.push((dim * edge.b + k, e, Some(dim * e + k), -1.0));
            }
        }
        for (r, f) in truss.fixed().iter().enumerate() {
            entries.push((truss.coord(f.vertex, f.axis), m + r, None, 1.0));
        }
        entries.sort_unstable_by_key(|&(c, r, _, _)| (c, r));
        if entries
            .windows(2)
            .any(|w| (w[0].0, w[0].1) == (w[1].0, w[1].1))
        {
            return None;
        }
        let mut col_ptr = vec![0; n + 1];
        for &(c, _, _, _) in &entries {
            col_ptr[c + 1] += 1;
        }
        for j in 0..n {
            col_ptr[j + 1] += col_ptr[j];
        }
        Some(Self {
            n,
            col_ptr,
            row_idx: entries.iter().map(|e| e.1).collect(),
            source: entries.iter().map(|e| e.2).collect(),
            signs: entries.iter().map(|e| e.3).collect(),
        })
    }

    /// The matrix at the unit edge vectors `units`.
    fn matrix(&self, units: &[f64]) -> SparseColMat<usize, f64> {
        let values: Vec<f64> = self
            .source
            .iter()
            .zip(&self.signs)
            .map(|(s, sign)| s.map_or(1.0, |k| sign * units[k]))
            .collect();
        let symbolic = faer::sparse::SymbolicSparseColMat::new_checked(
            self.n,
            self.n,
            self.col_ptr.clone(),
            None,
            self.row_idx.clone(),
        );
        SparseColMat::new(symbolic, values)
    }
}

impl std::fmt::Debug for PatternCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let state = match self.0.get() {
            None => "not built",
            Some(None) => "unavailable",
            Some(Some(_)) => "built",
        };
        write!(f, "PatternCache({state})")
    }
}

impl PartialEq for PatternCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Upper-triangular CSC pattern of RᵀR + s·I and where each edge's outer product lands.
pub(crate) struct NormalPattern {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    diag: Vec<usize>,
    /// Per edge, (2D)² slots (row-major over the local pair p, q), `usize::MAX` where the
    /// global pair is below the diagonal.
    edge_slots: Vec<usize>,
    symbolic: SymbolicLlt<usize>,
}

impl NormalPattern {
    fn build(truss: &Truss) -> Option<Self> {
        let n = truss.num_coords();
        let dim = truss.dim();
        let w = 2 * dim;
        let mut cols: Vec<Vec<usize>> = (0..n).map(|j| vec![j]).collect();
        let globals = |e: usize| -> Vec<usize> {
            let edge = truss.edges()[e];
            (0..w)
                .map(|p| {
                    if p < dim {
                        dim * edge.a + p
                    } else {
                        dim * edge.b + p - dim
                    }
                })
                .collect()
        };
        for e in 0..truss.num_edges() {
            let g = globals(e);
            for &gp in &g {
                for &gq in &g {
                    if gp <= gq {
                        cols[gq].push(gp);
                    }
                }
            }
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for c in cols.iter_mut() {
            c.sort_unstable();
            c.dedup();
            row_idx.extend_from_slice(c);
            col_ptr.push(row_idx.len());
        }
        let slot = |row: usize, col: usize| -> Option<usize> {
            let range = col_ptr[col]..col_ptr[col + 1];
            row_idx[range.clone()]
                .binary_search(&row)
                .ok()
                .map(|k| range.start + k)
        };
        let diag = (0..n).map(|j| slot(j, j)).collect::<Option<Vec<_>>>()?;
        let mut edge_slots = Vec::with_capacity(truss.num_edges() * w * w);
        for e in 0..truss.num_edges() {
            let g = globals(e);
            for &gp in &g {
                for &gq in &g {
                    edge_slots.push(if gp <= gq { slot(gp, gq)? } else { usize::MAX });
                }
            }
        }
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let symbolic = SymbolicLlt::try_new(sym, faer::Side::Upper).ok()?;
        Some(Self {
            n,
            col_ptr,
            row_idx,
            diag,
            edge_slots,
            symbolic,
        })
    }

    /// Numeric Cholesky of RᵀR + shift·I + Σ_{c ∈ fixed} e_c e_cᵀ for the unit edge vectors
    /// `units` (D per edge): `fixed` empty for the spectrum's matrix, the fixed coordinates for
    /// the normal matrix KᵀK of K = [R; A_fixed] (whose rows of A_fixed are unit rows).
    ///
    /// With `curvature`, its per-edge blocks S are added as well: the Hessian KᵀK + S of the
    /// least-squares realisation ([`hessian`]).
    fn factor(
        &self,
        dim: usize,
        units: &[f64],
        shift: f64,
        fixed: &[usize],
        curvature: Option<&hessian::Curvature>,
    ) -> Option<Llt<usize, f64>> {
        let w = 2 * dim;
        let mut values = vec![0.0; self.row_idx.len()];
        for &d in &self.diag {
            values[d] = shift;
        }
        for &c in fixed {
            values[self.diag[c]] += 1.0;
        }
        let mut local = [0.0; 6];
        for (e, slots) in self.edge_slots.chunks_exact(w * w).enumerate() {
            for k in 0..dim {
                local[k] = units[dim * e + k];
                local[dim + k] = -units[dim * e + k];
            }
            for p in 0..w {
                for q in 0..w {
                    let s = slots[p * w + q];
                    if s != usize::MAX {
                        values[s] += match curvature {
                            None => local[p] * local[q],
                            Some(c) => local[p] * local[q] + c.local(dim, e, p, q),
                        };
                    }
                }
            }
        }
        let sym = SymbolicSparseColMatRef::new_checked(
            self.n,
            self.n,
            &self.col_ptr,
            None,
            &self.row_idx,
        );
        let mat = SparseColMatRef::new(sym, &values);
        Llt::try_new_with_symbolic(self.symbolic.clone(), mat, faer::Side::Upper).ok()
    }

    /// Number of stored entries of the upper triangle of RᵀR + s·I.
    pub(crate) fn nnz(&self) -> usize {
        self.row_idx.len()
    }
}

impl Truss {
    /// True when this truss takes the large-truss (sparse) paths: its
    /// [`Truss::spectrum_method`] resolved by size ([`SpectrumMethod::resolve`] with
    /// [`Truss::num_coords`]) is [`SpectrumMethod::Sparse`], i.e. `Sparse` was set explicitly, or
    /// `Auto` with at least [`SPARSE_MIN_COORDS`] coordinates. The spectrum, the realisation's
    /// Newton step, the forward kinematics and the barrier's kinematic gradient all follow this one
    /// decision; below the threshold under `Auto` (the presets) every one of them is dense.
    pub fn uses_sparse(&self) -> bool {
        self.spectrum_method().resolve(self.num_coords()) == SpectrumMethod::Sparse
    }

    /// R(x) w without forming R: O(N_L·D), for the large-truss paths (the dense product
    /// `truss.rigidity_matrix(x)? * w` is O(N_L·D·N) and equal to rounding).
    ///
    /// ```
    /// let t = truss_model::named("strip-21")?;
    /// let x = t.nominal_pose();
    /// let w = truss_model::nalgebra::DVector::from_fn(t.num_coords(), |i, _| (i as f64).sin());
    /// let dense = t.rigidity_matrix(x)? * &w;
    /// assert!((t.rigidity_times(x, &w)? - dense).amax() < 1e-14);
    /// # Ok::<(), truss_model::ModelError>(())
    /// ```
    pub fn rigidity_times(&self, x: &DVector<f64>, w: &DVector<f64>) -> Result<DVector<f64>> {
        self.check_pose(x)?;
        if w.len() != self.num_coords() {
            return Err(ModelError::SizeMismatch {
                what: "vector multiplied by R".into(),
                expected: self.num_coords(),
                got: w.len(),
            });
        }
        let units = unit_edge_vectors(self, x)?;
        let mut y = DVector::zeros(self.num_edges());
        apply_r(self, &units, w.as_slice(), y.as_mut_slice());
        Ok(y)
    }

    /// R(x)ᵀ u without forming R: O(N_L·D) ([`Truss::rigidity_times`]'s transpose).
    pub fn rigidity_transpose_times(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
    ) -> Result<DVector<f64>> {
        self.check_pose(x)?;
        if u.len() != self.num_edges() {
            return Err(ModelError::SizeMismatch {
                what: "vector multiplied by Rᵀ".into(),
                expected: self.num_edges(),
                got: u.len(),
            });
        }
        let units = unit_edge_vectors(self, x)?;
        let mut y = DVector::zeros(self.num_coords());
        apply_rt(self, &units, u.as_slice(), y.as_mut_slice());
        Ok(y)
    }

    /// The cached sparsity pattern of RᵀR (None when its symbolic analysis failed).
    pub(crate) fn normal_pattern(&self) -> Option<&NormalPattern> {
        self.pattern_cache
            .0
            .get_or_init(|| NormalPattern::build(self).map(Arc::new))
            .as_deref()
    }

    /// Stored entries of the upper triangle of RᵀR + s·I (the sparse spectrum's matrix), or
    /// None when its symbolic analysis is unavailable.
    pub fn normal_matrix_nnz(&self) -> Option<usize> {
        self.normal_pattern().map(NormalPattern::nnz)
    }
}

/// Unit edge vectors n_e (D per edge, flattened), or the zero-length-edge error.
pub(crate) fn unit_edge_vectors(truss: &Truss, x: &DVector<f64>) -> Result<Vec<f64>> {
    let mut units = Vec::new();
    unit_edge_vectors_into(truss, x, &mut units)?;
    Ok(units)
}

/// [`unit_edge_vectors`] into `units` (cleared and refilled: no allocation once its capacity
/// is D·N_L). Each edge's length is the norm [`Truss::edge_lengths`] computes, and the zero-length
/// check is its check (the first zero-length edge, in edge order, is reported), so the values and the error are
/// the same bit for bit.
pub(crate) fn unit_edge_vectors_into(
    truss: &Truss,
    x: &DVector<f64>,
    units: &mut Vec<f64>,
) -> Result<()> {
    let dim = truss.dim();
    truss.check_pose(x)?;
    units.clear();
    units.resize(dim * truss.num_edges(), 0.0);
    for (e, edge) in truss.edges().iter().enumerate() {
        let d = truss.edge_vector(x, e);
        let len = d.norm();
        if len <= f64::EPSILON * 16.0 {
            return Err(ModelError::ZeroLengthEdge {
                a: truss.labels[edge.a].clone(),
                b: truss.labels[edge.b].clone(),
            });
        }
        for k in 0..dim {
            units[dim * e + k] = d[k] / len;
        }
    }
    Ok(())
}

/// y = R w for the unit edge vectors `units`.
fn apply_r(truss: &Truss, units: &[f64], w: &[f64], y: &mut [f64]) {
    let dim = truss.dim();
    for (e, edge) in truss.edges().iter().enumerate() {
        let mut s = 0.0;
        for k in 0..dim {
            s += units[dim * e + k] * (w[dim * edge.a + k] - w[dim * edge.b + k]);
        }
        y[e] = s;
    }
}

/// y = Rᵀ u for the unit edge vectors `units`.
fn apply_rt(truss: &Truss, units: &[f64], u: &[f64], y: &mut [f64]) {
    let dim = truss.dim();
    y.iter_mut().for_each(|v| *v = 0.0);
    for (e, edge) in truss.edges().iter().enumerate() {
        for k in 0..dim {
            let t = units[dim * e + k] * u[e];
            y[dim * edge.a + k] += t;
            y[dim * edge.b + k] -= t;
        }
    }
}

/// Orthonormal basis (D·N × D(D+1)/2) of the rigid-body motions at `x`, or None when they
/// are linearly dependent there (all joints collinear).
pub(crate) fn rigid_basis(truss: &Truss, x: &DVector<f64>) -> Option<DMatrix<f64>> {
    let dim = truss.dim();
    let nv = truss.num_vertices();
    let n = truss.num_coords();
    let r = truss.num_rigid_modes();
    let mut c = [0.0; 3];
    for v in 0..nv {
        for k in 0..dim {
            c[k] += x[dim * v + k] / nv as f64;
        }
    }
    let mut q = DMatrix::zeros(n, r);
    for k in 0..dim {
        for v in 0..nv {
            q[(dim * v + k, k)] = 1.0;
        }
    }
    for v in 0..nv {
        let p: Vec<f64> = (0..dim).map(|k| x[dim * v + k] - c[k]).collect();
        if dim == 2 {
            q[(2 * v, 2)] = -p[1];
            q[(2 * v + 1, 2)] = p[0];
        } else {
            // ω × p for ω = e_x, e_y, e_z.
            q[(3 * v + 1, 3)] = -p[2];
            q[(3 * v + 2, 3)] = p[1];
            q[(3 * v, 4)] = p[2];
            q[(3 * v + 2, 4)] = -p[0];
            q[(3 * v, 5)] = -p[1];
            q[(3 * v + 1, 5)] = p[0];
        }
    }
    for j in 0..r {
        let before = q.column(j).norm();
        for _ in 0..2 {
            for i in 0..j {
                let d = q.column(i).dot(&q.column(j));
                let qi = q.column(i).into_owned();
                q.column_mut(j).axpy(-d, &qi, 1.0);
            }
        }
        let norm = q.column(j).norm();
        if !(norm > 1e-8 * before.max(f64::MIN_POSITIVE)) {
            return None;
        }
        q.column_mut(j).unscale_mut(norm);
    }
    Some(q)
}

/// W ← W − Q QᵀW.
fn deflate(q: &DMatrix<f64>, w: &mut DMatrix<f64>) {
    let c = q.tr_mul(w);
    w.gemm(-1.0, q, &c, 1.0);
}

/// Deterministic pseudo-random fill (a fixed linear congruential sequence), so that a cold
/// start gives the same result on every call.
fn fill_start(w: &mut DMatrix<f64>, from_col: usize) {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    for j in from_col..w.ncols() {
        for i in 0..w.nrows() {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            w[(i, j)] = ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5;
        }
    }
}

/// The sparse result: ascending σ (the cluster at σ_crit and the first value past it), with
/// their singular vectors.
pub(crate) struct SparseTriplets {
    pub sigma: Vec<f64>,
    pub u: Vec<DVector<f64>>,
    pub v: Vec<DVector<f64>>,
    /// The rest of the block's Ritz vectors (not converged, not returned as pairs): with `v`,
    /// the start of the next warm iteration.
    pub rest: Vec<DVector<f64>>,
}

/// Block inverse iteration (module docs). `Ok(None)` means "does not apply here, use dense".
pub(crate) fn sparse_triplets(
    truss: &Truss,
    x: &DVector<f64>,
    cluster_tol: f64,
    min_count: usize,
    warm: Option<(&[DVector<f64>], &[DVector<f64>])>,
) -> Result<Option<SparseTriplets>> {
    let units = unit_edge_vectors(truss, x)?;
    let (m, n, dim) = (truss.num_edges(), truss.num_coords(), truss.dim());
    let modes = truss.num_rigid_modes();
    if m + modes < n || n <= modes + 1 {
        return Ok(None);
    }
    let Some(pattern) = truss.normal_pattern() else {
        return Ok(None);
    };
    let Some(q) = rigid_basis(truss, x) else {
        return Ok(None);
    };
    let shift = 1e-8 * (2.0 * m as f64 / n as f64);
    let Some(llt) = pattern.factor(dim, &units, shift, &[], None) else {
        return Ok(None);
    };
    let complement = n - modes;
    let warm_cols = warm.map_or(0, |w| w.0.iter().filter(|v| v.len() == n).count());
    let min_count = min_count.min(complement);
    let mut b = (warm_cols + 3).max(min_count + 3).max(6).min(complement);
    let mut v = DMatrix::zeros(n, b);
    let mut filled = 0;
    if let Some((pairs, rest)) = warm {
        for vec in pairs
            .iter()
            .chain(rest)
            .filter(|vec| vec.len() == n)
            .take(b)
        {
            v.set_column(filled, vec);
            filled += 1;
        }
    }
    fill_start(&mut v, filled);
    let mut rw = DMatrix::zeros(m, b);
    let mut resid = vec![0.0; n];
    // The attainable residual grows with the size (rounding in n-term sums): scale the
    // tolerance by √(n/36) past 36 coordinates; after half the iteration budget accept the
    // looser [`STAGNATION_TOL`].
    let strict = RESIDUAL_TOL * (n as f64 / 36.0).sqrt().max(1.0);
    deflate(&q, &mut v);
    // The best (smallest) worst-pair residual so far, per iteration with the current block
    // (reset when the block grows).
    let mut history: Vec<f64> = Vec::new();
    for iteration in 0..MAX_ITERATIONS {
        let tol = if iteration < MAX_ITERATIONS / 2 {
            strict
        } else {
            STAGNATION_TOL
        };
        // One step of inverse iteration on the deflated K. The iterate is in the complement of
        // the rigid motions already (deflated before the loop and after every solve, and then
        // only orthonormalised and rotated within its span), so the solve amplifies their
        // rounding-level remainder by at most (σ_crit² + s)/s and the deflation after it removes
        // that again.
        llt.solve_in_place(faer::MatMut::from_column_major_slice_mut(
            v.as_mut_slice(),
            n,
            b,
        ));
        deflate(&q, &mut v);
        v = v.qr().q();
        if v.ncols() < b {
            return Ok(None);
        }
        // Rayleigh–Ritz on R itself.
        if rw.ncols() != b {
            rw = DMatrix::zeros(m, b);
        }
        for j in 0..b {
            apply_r(
                truss,
                &units,
                v.column(j).as_slice(),
                rw.column_mut(j).as_mut_slice(),
            );
        }
        // Thin SVD of R W through its QR factor: R W = Q_r T, T = U_t Σ V_sᵀ (b×b, faer's SVD;
        // nalgebra's leaves ≈1e-9 residuals in the small-σ vectors here).
        let qr = rw.clone().qr();
        let (q_r, t_r) = (qr.q(), qr.r());
        let t_ref = faer::MatRef::from_column_major_slice(t_r.as_slice(), b, b);
        let Ok(svd) = t_ref.svd() else {
            return Ok(None);
        };
        let (ut, sv, vsv) = (svd.U(), svd.S().column_vector(), svd.V());
        // faer sorts descending; reverse into ascending order.
        let sigma: Vec<f64> = (0..b).map(|j| sv[b - 1 - j]).collect();
        let vs = DMatrix::from_fn(b, b, |i, j| vsv[(i, b - 1 - j)]);
        let ut = DMatrix::from_fn(b, b, |i, j| ut[(i, b - 1 - j)]);
        let u = q_r * ut;
        v = &v * vs;
        let s0 = sigma[0];
        let width = cluster_tol * s0.max(1.0);
        let cluster = sigma.iter().take_while(|&&s| s - s0 <= width).count();
        let need = (cluster + 1).max(min_count);
        if need >= b {
            if b == complement {
                // The block is the whole complement of the rigid motions: Rayleigh–Ritz is
                // exact, and every non-structural value is returned.
                return Ok(Some(collect(&sigma, &u, &v, b)));
            }
            let grown = (2 * b).min(complement);
            let mut bigger = DMatrix::zeros(n, grown);
            bigger.columns_mut(0, b).copy_from(&v);
            fill_start(&mut bigger, b);
            deflate(&q, &mut bigger);
            v = bigger;
            b = grown;
            history.clear();
            continue;
        }
        let mut worst: f64 = 0.0;
        for j in 0..need {
            apply_rt(truss, &units, u.column(j).as_slice(), &mut resid);
            let r2: f64 = resid
                .iter()
                .zip(v.column(j).iter())
                .map(|(a, c)| (a - sigma[j] * c).powi(2))
                .sum();
            worst = worst.max(r2.sqrt());
        }
        // Converged; or at the rounding floor: within STALL_FACTOR of the strict tolerance,
        // with the best residual so far not halved over the last STAGNATION_WINDOW iterations
        // (the strict tolerance is out of reach there, and more iterations would only repeat
        // the same residual until half the budget). A plateau further out (7e-10 for a few
        // iterations on lattice-20, where two Ritz values converge together) goes on.
        let best = history.last().map_or(worst, |&b: &f64| b.min(worst));
        let stalled = worst <= STALL_FACTOR * strict
            && history.len() >= STAGNATION_WINDOW
            && best >= 0.5 * history[history.len() - STAGNATION_WINDOW];
        if worst.is_finite() && (worst <= tol || stalled) {
            return Ok(Some(collect(&sigma, &u, &v, need)));
        }
        history.push(best);
    }
    Ok(None)
}

fn collect(sigma: &[f64], u: &DMatrix<f64>, v: &DMatrix<f64>, count: usize) -> SparseTriplets {
    SparseTriplets {
        sigma: sigma[..count].to_vec(),
        u: (0..count).map(|j| u.column(j).into_owned()).collect(),
        v: (0..count).map(|j| v.column(j).into_owned()).collect(),
        rest: (count..v.ncols())
            .map(|j| v.column(j).into_owned())
            .collect(),
    }
}

/// [R(x); A_fixed] as a sparse square matrix on the pattern cached in the truss (None when it
/// is not square: over-braced or flexible topologies keep the least-squares paths).
fn constraint_matrix_sparse(
    truss: &Truss,
    x: &DVector<f64>,
) -> Result<Option<SparseColMat<usize, f64>>> {
    let Some(pattern) = truss
        .pattern_cache
        .2
        .get_or_init(|| ConstraintPattern::build(truss).map(Arc::new))
        .as_deref()
    else {
        return Ok(None);
    };
    let units = unit_edge_vectors(truss, x)?;
    Ok(Some(pattern.matrix(&units)))
}

/// The sparse LU of [R(x); A_fixed], its symbolic analysis cached in the truss (the pattern
/// depends on the topology only) and the numeric factorisation taken from the truss's
/// [`LuCache`] when x was factored recently. `Ok(None)`: not square, or singular at x.
pub(crate) fn constraint_lu(
    truss: &Truss,
    x: &DVector<f64>,
) -> Result<Option<Arc<Lu<usize, f64>>>> {
    let key = LuCache::key(x);
    if let Some(lu) = truss.pattern_cache.3.get(&key) {
        return Ok(Some(lu));
    }
    let Some(k) = constraint_matrix_sparse(truss, x)? else {
        return Ok(None);
    };
    let symbolic = truss
        .pattern_cache
        .1
        .get_or_init(|| SymbolicLu::try_new(k.symbolic()).ok());
    let Some(symbolic) = symbolic.clone() else {
        return Ok(None);
    };
    let Ok(lu) = Lu::try_new_with_symbolic(symbolic, k.as_ref()) else {
        return Ok(None);
    };
    let lu = Arc::new(lu);
    truss.pattern_cache.3.put(key, Arc::clone(&lu));
    Ok(Some(lu))
}

impl Truss {
    /// Solve [R(x); A_fixed] y = b (`transpose`: its transpose) with a sparse LU, for each
    /// column of `b` in place. `Ok(false)` when the sparse path does not apply (the matrix is
    /// not square, or it is singular at x); `b` is then unchanged.
    pub fn solve_constraint_sparse(
        &self,
        x: &DVector<f64>,
        b: &mut DMatrix<f64>,
        transpose: bool,
    ) -> Result<bool> {
        let n = self.num_coords();
        if b.nrows() != n {
            return Err(ModelError::SizeMismatch {
                what: "right-hand side".into(),
                expected: n,
                got: b.nrows(),
            });
        }
        let Some(lu) = constraint_lu(self, x)? else {
            return Ok(false);
        };
        let cols = b.ncols();
        let mut work = b.clone();
        let view = faer::MatMut::from_column_major_slice_mut(work.as_mut_slice(), n, cols);
        if transpose {
            lu.solve_transpose_in_place(view);
        } else {
            lu.solve_in_place(view);
        }
        if !work.iter().all(|v| v.is_finite()) {
            return Ok(false);
        }
        b.copy_from(&work);
        Ok(true)
    }
}

impl Truss {
    /// Per edge e, the rollers i whose row of (Bᵀ)⁺ is nonzero in column e, with the weight
    /// (Bᵀ)⁺[i, e], rollers ascending; computed once per truss and cached. (Bᵀ)⁺R's row i is
    /// Σ_e (Bᵀ)⁺[i, e] R_e, so these and the unit edge vectors give it edge by edge.
    pub fn roller_pinv_edge_weights(&self) -> &[Vec<(usize, f64)>] {
        self.pattern_cache.4.get_or_init(|| {
            let pinv = self.roller_matrix_pinv();
            Arc::new(
                (0..self.num_edges())
                    .map(|e| {
                        (0..pinv.nrows())
                            .filter(|&i| pinv[(i, e)] != 0.0)
                            .map(|i| (i, pinv[(i, e)]))
                            .collect()
                    })
                    .collect(),
            )
        })
    }

    /// The unit edge vectors n_e = (p_a − p_b)/L_e at x, D per edge, flattened: the entries of
    /// R(x) (row e is +n_e in the columns of vertex a and −n_e in those of vertex b), computed
    /// as [`Truss::rigidity_matrix`] computes them, bit for bit. Errors on a zero-length edge.
    pub fn unit_edge_vectors(&self, x: &DVector<f64>) -> Result<Vec<f64>> {
        unit_edge_vectors(self, x)
    }

    /// [`Truss::unit_edge_vectors`] written into `units`, which is cleared and refilled with
    /// D·N_L entries: the same values bit for bit, and no allocation once `units` has capacity
    /// for D·N_L entries. On an error `units`' contents are unspecified.
    pub fn unit_edge_vectors_into(&self, x: &DVector<f64>, units: &mut Vec<f64>) -> Result<()> {
        unit_edge_vectors_into(self, x, units)
    }

    /// (Bᵀ)⁺ R for a rigidity matrix `r` = R(x) of this truss (N_L × D·N), edge by edge: row
    /// e of R(x) is nonzero only in the 2D columns of its two vertices, so only those are
    /// read (any other entry of `r` is ignored). Each output entry sums the same nonzero
    /// products in the same order (edges ascending) as [`Truss::roller_pinv_times`], so the
    /// result is the same bit for bit, at O(N_L·D) instead of a pass over all of R.
    pub fn roller_pinv_times_rigidity(&self, r: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        let mut out = DMatrix::zeros(self.num_rollers(), self.num_coords());
        self.roller_pinv_times_rigidity_into(r, &mut out)?;
        Ok(out)
    }

    /// [`Truss::roller_pinv_times_rigidity`] written into `out` (active rollers × D·N): the
    /// same entries bit for bit. `out` is resized only when its shape differs, then zeroed and
    /// accumulated into, so once it has that shape (and the edge weights are cached, after the
    /// first call) nothing is allocated. A wrong shape of `r` is [`ModelError::SizeMismatch`].
    pub fn roller_pinv_times_rigidity_into(
        &self,
        r: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) -> Result<()> {
        let (m, n, dim) = (self.num_edges(), self.num_coords(), self.dim());
        if r.nrows() != m || r.ncols() != n {
            return Err(ModelError::SizeMismatch {
                what: "rigidity matrix".into(),
                expected: m * n,
                got: r.nrows() * r.ncols(),
            });
        }
        let weights = self.roller_pinv_edge_weights();
        if out.nrows() != self.num_rollers() || out.ncols() != n {
            *out = DMatrix::zeros(self.num_rollers(), n);
        } else {
            out.fill(0.0);
        }
        for (e, edge) in self.edges().iter().enumerate() {
            for vertex in [edge.a, edge.b] {
                for k in 0..dim {
                    let c = dim * vertex + k;
                    let v = r[(e, c)];
                    if v == 0.0 {
                        continue;
                    }
                    for &(i, w) in &weights[e] {
                        out[(i, c)] += w * v;
                    }
                }
            }
        }
        Ok(())
    }
}

/// Largest relative size of the iterative-refinement correction accepted by the sparse
/// least-squares solves ([`Truss::solve_constraint_least_squares_sparse`]), relative to the
/// larger of the solution's and the right-hand side's norms: the correction estimates the error
/// of the first normal-equations solve, which grows as ε·cond(K)², so a larger one means K is
/// too ill-conditioned (or rank-deficient) for the normal equations and the caller's dense path
/// is used instead. After one refinement step the remaining error is of the order of this bound
/// squared (≈ 10⁻¹²) relative.
pub const LSTSQ_REFINEMENT_TOL: f64 = 1e-6;

/// The sparse Cholesky factorisation of KᵀK = RᵀR + A_fixedᵀA_fixed at one pose, for
/// least-squares solves with K = [R(x); A_fixed] on over-braced trusses. Its symbolic analysis
/// is the spectrum's (the same pattern, cached in the truss).
pub(crate) struct NormalSolver<'a> {
    truss: &'a Truss,
    units: Vec<f64>,
    llt: Llt<usize, f64>,
}

impl<'a> NormalSolver<'a> {
    /// Factor KᵀK at x. `Ok(None)`: K has fewer rows than columns, the pattern is unavailable,
    /// or KᵀK is not numerically positive definite (K rank-deficient at x).
    pub(crate) fn new(truss: &'a Truss, x: &DVector<f64>) -> Result<Option<Self>> {
        let units = unit_edge_vectors(truss, x)?;
        if truss.num_edges() + truss.fixed().len() < truss.num_coords() {
            return Ok(None);
        }
        let Some(pattern) = truss.normal_pattern() else {
            return Ok(None);
        };
        let fixed: Vec<usize> = truss
            .fixed()
            .iter()
            .map(|f| truss.coord(f.vertex, f.axis))
            .collect();
        Ok(pattern
            .factor(truss.dim(), &units, 0.0, &fixed, None)
            .map(|llt| Self { truss, units, llt }))
    }

    fn rows(&self) -> usize {
        self.truss.num_edges() + self.truss.fixed().len()
    }

    /// out = K y (N_L + F entries).
    fn apply_k(&self, y: &[f64], out: &mut [f64]) {
        let m = self.truss.num_edges();
        apply_r(self.truss, &self.units, y, &mut out[..m]);
        for (r, f) in self.truss.fixed().iter().enumerate() {
            out[m + r] = y[self.truss.coord(f.vertex, f.axis)];
        }
    }

    /// out = Kᵀ u (D·N entries).
    fn apply_kt(&self, u: &[f64], out: &mut [f64]) {
        let m = self.truss.num_edges();
        apply_rt(self.truss, &self.units, &u[..m], out);
        for (r, f) in self.truss.fixed().iter().enumerate() {
            out[self.truss.coord(f.vertex, f.axis)] += u[m + r];
        }
    }

    /// z ← (KᵀK)⁻¹ z for every column.
    fn solve_normal(&self, z: &mut DMatrix<f64>) {
        let (n, k) = z.shape();
        self.llt
            .solve_in_place(faer::MatMut::from_column_major_slice_mut(
                z.as_mut_slice(),
                n,
                k,
            ));
    }

    /// True when the refinement correction `delta` is small against the larger of the refined
    /// `value` and the right-hand side `b`, per column ([`LSTSQ_REFINEMENT_TOL`]), and
    /// everything is finite. (‖K‖ = O(1): R's entries are unit-vector components and A_fixed's
    /// ones, so ‖b‖ is the scale of the solution; against ‖value‖ alone a nearly stationary
    /// Gauss–Newton step, K⁺b ≈ 0 with a nonzero residual b, would always be rejected.)
    fn accepted(delta: &DMatrix<f64>, value: &DMatrix<f64>, b: &DMatrix<f64>) -> bool {
        value.iter().all(|v| v.is_finite())
            && delta.iter().all(|v| v.is_finite())
            && (0..value.ncols()).all(|j| {
                let scale = value.column(j).norm().max(b.column(j).norm());
                delta.column(j).norm() <= LSTSQ_REFINEMENT_TOL * scale
            })
    }

    /// argmin_y ‖K y − b‖ per column of b ((N_L + F) × k) by the semi-normal equations with one
    /// step of iterative refinement; `None` when the refinement guard rejects it.
    pub(crate) fn least_squares(&self, b: &DMatrix<f64>) -> Option<DMatrix<f64>> {
        let (n, rows, k) = (self.truss.num_coords(), self.rows(), b.ncols());
        let mut y = DMatrix::zeros(n, k);
        for j in 0..k {
            self.apply_kt(b.column(j).as_slice(), y.column_mut(j).as_mut_slice());
        }
        self.solve_normal(&mut y);
        // Refinement: the residual r = b − K y, then y += (KᵀK)⁻¹ Kᵀ r.
        let mut delta = DMatrix::zeros(n, k);
        let mut r = vec![0.0; rows];
        for j in 0..k {
            self.apply_k(y.column(j).as_slice(), &mut r);
            for (ri, bi) in r.iter_mut().zip(b.column(j).iter()) {
                *ri = bi - *ri;
            }
            self.apply_kt(&r, delta.column_mut(j).as_mut_slice());
        }
        self.solve_normal(&mut delta);
        y += &delta;
        Self::accepted(&delta, &y, b).then_some(y)
    }

    /// The minimum-norm solution y ((N_L + F) × k) of Kᵀ y = b per column of b (D·N × k):
    /// y = K (KᵀK)⁻¹ b, with one step of iterative refinement on (KᵀK)⁻¹ b; `None` when the
    /// refinement guard rejects it.
    pub(crate) fn min_norm_transpose(&self, b: &DMatrix<f64>) -> Option<DMatrix<f64>> {
        let (n, rows, k) = (self.truss.num_coords(), self.rows(), b.ncols());
        let mut z = b.clone();
        self.solve_normal(&mut z);
        // Refinement: the residual b − KᵀK z, then z += (KᵀK)⁻¹ (that residual).
        let mut delta = DMatrix::zeros(n, k);
        let mut kz = vec![0.0; rows];
        for j in 0..k {
            self.apply_k(z.column(j).as_slice(), &mut kz);
            let mut col = delta.column_mut(j);
            self.apply_kt(&kz, col.as_mut_slice());
            for (d, bi) in col.iter_mut().zip(b.column(j).iter()) {
                *d = bi - *d;
            }
        }
        self.solve_normal(&mut delta);
        z += &delta;
        if !Self::accepted(&delta, &z, b) {
            return None;
        }
        let mut y = DMatrix::zeros(rows, k);
        for j in 0..k {
            self.apply_k(z.column(j).as_slice(), y.column_mut(j).as_mut_slice());
        }
        Some(y)
    }
}

impl Truss {
    /// Least-squares solves with K = [R(x); A_fixed] ((N_L + F) × D·N) on trusses with at least
    /// as many constraint rows as coordinates (over-braced ones such as the lattices), through a
    /// sparse Cholesky factorisation of KᵀK whose symbolic analysis is cached in the truss, and
    /// one step of iterative refinement:
    ///
    /// - `transpose = false`: `b` has N_L + F rows; returns argmin_y ‖K y − b‖ per column
    ///   (D·N rows), the dense path's K⁺ b;
    /// - `transpose = true`: `b` has D·N rows; returns the minimum-norm solution of Kᵀ y = b per
    ///   column (N_L + F rows), i.e. (K⁺)ᵀ b.
    ///
    /// `Ok(None)` when the sparse path does not apply: K has fewer rows than columns, the
    /// symbolic analysis is unavailable, KᵀK is not numerically positive definite (K has lost
    /// rank at x), or the refinement correction exceeds [`LSTSQ_REFINEMENT_TOL`] relative (K
    /// too ill-conditioned for the normal equations); the caller then takes its dense path.
    pub fn solve_constraint_least_squares_sparse(
        &self,
        x: &DVector<f64>,
        b: &DMatrix<f64>,
        transpose: bool,
    ) -> Result<Option<DMatrix<f64>>> {
        let (n, rows) = (self.num_coords(), self.num_edges() + self.fixed().len());
        let expected = if transpose { n } else { rows };
        if b.nrows() != expected {
            return Err(ModelError::SizeMismatch {
                what: "right-hand side".into(),
                expected,
                got: b.nrows(),
            });
        }
        let Some(solver) = NormalSolver::new(self, x)? else {
            return Ok(None);
        };
        Ok(if transpose {
            solver.min_norm_transpose(b)
        } else {
            solver.least_squares(b)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::Triplet;

    fn perturbed(t: &Truss, scale: f64) -> DVector<f64> {
        t.nominal_pose()
            + DVector::from_fn(t.num_coords(), |i, _| scale * ((i * 7 + 3) as f64).sin())
    }

    /// The cached-pattern matrix is the one built from triplets (what the previous code
    /// factored), entry for entry and bit for bit, so the LU and every solve are unchanged.
    #[test]
    fn cached_pattern_matrix_equals_the_triplet_matrix() -> Result<()> {
        for t in [
            crate::generators::strip(21)?,
            crate::generators::octahedron_chain(4)?,
        ] {
            let x = perturbed(&t, 0.02);
            let (m, n, dim) = (t.num_edges(), t.num_coords(), t.dim());
            let units = unit_edge_vectors(&t, &x)?;
            let mut triplets = Vec::new();
            for (e, edge) in t.edges().iter().enumerate() {
                for k in 0..dim {
                    triplets.push(Triplet::new(e, dim * edge.a + k, units[dim * e + k]));
                    triplets.push(Triplet::new(e, dim * edge.b + k, -units[dim * e + k]));
                }
            }
            for (r, f) in t.fixed().iter().enumerate() {
                triplets.push(Triplet::new(m + r, t.coord(f.vertex, f.axis), 1.0));
            }
            let reference = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets)
                .expect("triplets");
            let cached = constraint_matrix_sparse(&t, &x)?.expect("square");
            let (rs, rv) = reference.parts();
            let (cs, cv) = cached.parts();
            assert_eq!(rs.col_ptr(), cs.col_ptr(), "{}", t.name());
            assert_eq!(rs.row_idx(), cs.row_idx(), "{}", t.name());
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(rv), bits(cv), "{}", t.name());
        }
        Ok(())
    }

    /// The edge-by-edge (Bᵀ)⁺ R equals the block product bit for bit, on small and large
    /// trusses, at nominal and generic poses.
    #[test]
    fn roller_pinv_times_rigidity_equals_the_block_product() -> Result<()> {
        for t in [
            crate::testbed_2d(),
            crate::octahedron_3d(),
            crate::generators::strip(21)?,
            crate::generators::octahedron_chain(4)?,
        ] {
            for scale in [0.0, 0.02] {
                let r = t.rigidity_matrix(&perturbed(&t, scale))?;
                let a = t.roller_pinv_times(&r)?;
                let b = t.roller_pinv_times_rigidity(&r)?;
                let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a), bits(&b), "{} at scale {scale}", t.name());
                assert!(a.amax() > 0.0);
            }
        }
        Ok(())
    }

    /// The numeric LU cache is keyed on the pose: after factoring at x, a solve at another pose
    /// x' gives what a truss with an empty cache gives at x' (bit for bit), not x's solution;
    /// and a solve at x again (a hit) repeats x's solution bit for bit.
    #[test]
    fn lu_cache_is_keyed_on_the_pose() -> Result<()> {
        let t = crate::generators::strip(21)?;
        let n = t.num_coords();
        let (x, x2) = (perturbed(&t, 0.02), perturbed(&t, 0.021));
        let rhs = DMatrix::from_fn(n, 2, |i, j| ((i + 3 * j) as f64 * 0.3).cos());
        let solve = |truss: &Truss, at: &DVector<f64>| -> Result<Vec<u64>> {
            let mut b = rhs.clone();
            assert!(truss.solve_constraint_sparse(at, &mut b, true)?);
            Ok(b.iter().map(|v| v.to_bits()).collect())
        };
        let first = solve(&t, &x)?;
        assert_eq!(t.pattern_cache.3.len(), 1);
        let second = solve(&t, &x2)?;
        assert_eq!(t.pattern_cache.3.len(), 2);
        let fresh = t.clone();
        assert_eq!(fresh.pattern_cache.3.len(), 0, "a clone starts empty");
        assert_eq!(second, solve(&fresh, &x2)?);
        assert_ne!(first, second, "the two poses must give different solutions");
        // One changed bit of one coordinate is another key.
        let mut x3 = x.clone();
        x3[4] = f64::from_bits(x3[4].to_bits() + 1);
        let third = solve(&t, &x3)?;
        assert_eq!(third, solve(&t.clone(), &x3)?);
        assert_eq!(first, solve(&t, &x)?, "a hit repeats the factorisation");
        // The cache holds at most LU_CACHE_ENTRIES poses.
        for k in 0..2 * LU_CACHE_ENTRIES {
            solve(&t, &perturbed(&t, 0.01 + 1e-3 * k as f64))?;
        }
        assert_eq!(t.pattern_cache.3.len(), LU_CACHE_ENTRIES);
        Ok(())
    }
}
