//! Rigidity margin: the singular values of R(x), σ_crit and its (sub)gradient.
//!
//! σ_crit is the (D(D+1)/2 + 1)-th smallest singular value of R counting the D(D+1)/2
//! structural zeros (docs/conventions.md §1). For a minimally rigid truss R has fewer rows than columns and
//! σ_crit is simply its smallest singular value.
//!
//! **Repeated values.** In symmetric poses σ_crit is repeated (testbed nominal: multiplicity 2;
//! octahedron nominal: 5). There it is not differentiable: only one-sided directional
//! derivatives exist, and for a cluster with orthonormal singular bases U_c, V_c they are the
//! eigenvalues of the symmetric part of U_cᵀ Ṙ(δ) V_c; σ_crit's derivative along δ is the
//! smallest of them ([`RigiditySpectrum::directional_derivative`]). The gradient
//! [`RigiditySpectrum::gradient`] returns uᵀ(∂R/∂x)v for the singular pair the SVD picked: at a
//! simple value the true gradient, at a repeated one an element of the Clarke generalised
//! gradient, which depends on the arbitrary basis. Code that needs correctness there (the
//! barrier) constrains every value of the cluster ([`RigiditySpectrum::cluster`],
//! [`RigiditySpectrum::value_gradient`]).

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use crate::dense_svd::DenseSvd;
use crate::sparse::{SpectrumMethod, SPARSE_CLUSTER_TOL};
use crate::{ModelError, Result, Truss};

/// Default relative width of a near-degenerate cluster: values within
/// `CLUSTER_TOL · max(σ_crit, 1)` of σ_crit belong to it.
pub const CLUSTER_TOL: f64 = 1e-6;

/// Options of a spectrum computation ([`RigiditySpectrum::with_options`]).
#[derive(Debug, Clone, Copy)]
pub struct SpectrumOptions<'a> {
    /// Method; `None` follows the truss ([`Truss::spectrum_method`]).
    pub method: Option<SpectrumMethod>,
    /// The widest relative cluster width the result must be complete for (the sparse method
    /// returns every value within `cluster_tol · max(σ_crit, 1)` of σ_crit and the first one
    /// past it). Default [`SPARSE_CLUSTER_TOL`].
    pub cluster_tol: f64,
    /// A spectrum at a nearby pose whose vectors start the sparse iteration.
    pub warm_start: Option<&'a RigiditySpectrum>,
    /// The sparse method returns at least this many values (when the truss has them), even
    /// past the cluster: the barrier asks for as many as it has rows. Default 0.
    pub min_count: usize,
}

impl Default for SpectrumOptions<'_> {
    fn default() -> Self {
        Self {
            method: None,
            cluster_tol: SPARSE_CLUSTER_TOL,
            warm_start: None,
            min_count: 0,
        }
    }
}

/// The smallest non-structural singular values of R(x), ascending, with their singular
/// vectors.
///
/// The dense method ([`SpectrumMethod::Dense`]) holds every non-structural value; the sparse
/// one ([`SpectrumMethod::Sparse`], [`crate::sparse`]) holds the cluster at σ_crit for the
/// requested width and the first value past it, so `sigma.len()` differs between them while
/// σ_crit, [`Self::cluster`] (up to the width asked for), the gradients and the directional
/// derivatives agree.
#[derive(Debug, Clone)]
pub struct RigiditySpectrum {
    /// Non-structural singular values, ascending: `sigma[0]` is σ_crit.
    pub sigma: DVector<f64>,
    /// Left singular vectors (N_L entries each), matching `sigma`.
    pub u: Vec<DVector<f64>>,
    /// Right singular vectors (D·N entries each), matching `sigma`.
    pub v: Vec<DVector<f64>>,
    /// The sparse method's other block vectors (warm starts only).
    rest: Vec<DVector<f64>>,
    x: DVector<f64>,
    method: SpectrumMethod,
    complete_tol: f64,
    /// Work space of the dense method's value ordering (reused by
    /// [`Self::recompute_from_matrix`]).
    order: Workspace<Vec<usize>>,
    /// Work space of [`Self::recompute_from_matrix`]'s SVD (nalgebra's, bit for bit, without
    /// its allocations).
    svd: Workspace<DenseSvd>,
}

/// Work space of a spectrum: a clone starts with an empty one (it holds nothing a later
/// computation reads before overwriting), so cloning a spectrum copies its values and
/// vectors only.
#[derive(Debug, Default)]
struct Workspace<T>(T);

impl<T: Default> Clone for Workspace<T> {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl RigiditySpectrum {
    /// Compute the spectrum of R(x) with the truss's method ([`Truss::spectrum_method`]).
    pub fn new(truss: &Truss, x: &DVector<f64>) -> Result<Self> {
        Self::with_options(truss, x, &SpectrumOptions::default())
    }

    /// Compute the spectrum of R(x) with explicit options.
    pub fn with_options(
        truss: &Truss,
        x: &DVector<f64>,
        options: &SpectrumOptions,
    ) -> Result<Self> {
        match Self::try_sparse(truss, x, options)? {
            Some(s) => Ok(s),
            None => {
                let r = truss.rigidity_matrix(x)?;
                Self::dense(truss, x, r)
            }
        }
    }

    /// Compute the spectrum from an already computed R(x) (used by the dense method; the
    /// sparse one, when the truss selects it, works from x and ignores `r`).
    pub fn from_matrix(truss: &Truss, x: &DVector<f64>, r: DMatrix<f64>) -> Result<Self> {
        match Self::try_sparse(truss, x, &SpectrumOptions::default())? {
            Some(s) => Ok(s),
            None => Self::dense(truss, x, r),
        }
    }

    /// [`Self::from_matrix`] in place: this spectrum becomes the one
    /// `from_matrix(truss, x, r.clone())` returns, bit for bit, reusing its storage. On the
    /// dense method the SVD runs in this spectrum's [`DenseSvd`] work space (nalgebra's
    /// `SVD::new(r.clone(), true, true)` bit for bit), and the value list, the singular-vector
    /// lists, each vector and the ordering work space are reused whenever their sizes fit:
    /// after one call with the same truss nothing allocates. The sparse method, when the truss
    /// selects it, computes a new spectrum and moves it in (allocating as
    /// [`Self::from_matrix`] does). On an error this spectrum's contents are unspecified (its
    /// fields keep their types and lengths match, but the values may be partly updated).
    pub fn recompute_from_matrix(
        &mut self,
        truss: &Truss,
        x: &DVector<f64>,
        r: &DMatrix<f64>,
    ) -> Result<()> {
        match Self::try_sparse(truss, x, &SpectrumOptions::default())? {
            Some(s) => {
                *self = s;
                Ok(())
            }
            None => {
                let mut svd = std::mem::take(&mut self.svd.0);
                let result = match svd.compute(r) {
                    Ok(()) => self.fill_dense_from(
                        truss,
                        x,
                        r.nrows(),
                        svd.singular_values(),
                        svd.u(),
                        svd.v_t(),
                    ),
                    // nalgebra's SVD fails there (an empty R: it panics; a non-finite
                    // entry: it hangs or panics).
                    Err(_) => Err(ModelError::SingularPose { sigma: f64::NAN }),
                };
                self.svd.0 = svd;
                result
            }
        }
    }

    fn try_sparse(
        truss: &Truss,
        x: &DVector<f64>,
        options: &SpectrumOptions,
    ) -> Result<Option<Self>> {
        let sparse = match options.method {
            Some(method) => method.resolve(truss.num_coords()) == SpectrumMethod::Sparse,
            None => truss.uses_sparse(),
        };
        if !sparse {
            return Ok(None);
        }
        truss.check_pose(x)?;
        let tol = if options.cluster_tol.is_finite() && options.cluster_tol >= 0.0 {
            options.cluster_tol
        } else {
            SPARSE_CLUSTER_TOL
        };
        let warm = options
            .warm_start
            .map(|w| (w.v.as_slice(), w.rest.as_slice()));
        Ok(
            crate::sparse::sparse_triplets(truss, x, tol, options.min_count, warm)?.map(|t| Self {
                sigma: DVector::from_vec(t.sigma),
                u: t.u,
                v: t.v,
                rest: t.rest,
                x: x.clone(),
                method: SpectrumMethod::Sparse,
                complete_tol: tol,
                order: Workspace::default(),
                svd: Workspace::default(),
            }),
        )
    }

    /// The non-structural singular values of R (the truss's R at some pose, N_L × D·N),
    /// ascending, by the dense SVD without its singular vectors, at about half the cost of the
    /// full one (9 × 12: 36 k against 69 k instructions). They agree with the `sigma` of the
    /// dense spectrum of the same R to rounding, not bit for bit: nalgebra's sweeps round
    /// differently without the vectors, and the larger values move by a few ulps (σ_crit was
    /// bit for bit at every pose tested; `identities.rs`,
    /// `dense_values_agree_with_the_dense_spectrum_to_rounding`). The barrier uses it for
    /// h(x⁺) where no vectors are needed.
    pub fn dense_values(truss: &Truss, r: DMatrix<f64>) -> Result<DVector<f64>> {
        let m = r.nrows();
        let svd = r.svd(false, false);
        let kept = Self::kept_order(truss, m, &svd.singular_values)?;
        Ok(DVector::from_iterator(
            kept.len(),
            kept.iter().map(|&k| svd.singular_values[k]),
        ))
    }

    /// The indices of the non-structural values among a dense SVD's `values`, ascending by
    /// value: the D(D+1)/2 structural zeros are skipped, less those implied by the shape
    /// (R has min(m, n) singular values; n − min are missing).
    fn kept_order(truss: &Truss, m: usize, values: &DVector<f64>) -> Result<Vec<usize>> {
        let mut kept = Vec::new();
        Self::kept_order_into(truss, m, values, &mut kept)?;
        Ok(kept)
    }

    /// [`Self::kept_order`] into `order` (cleared and refilled; no allocation once its
    /// capacity suffices, the stable sort working on the stack for up to several hundred
    /// values).
    fn kept_order_into(
        truss: &Truss,
        m: usize,
        values: &DVector<f64>,
        order: &mut Vec<usize>,
    ) -> Result<()> {
        let n = truss.num_coords();
        order.clear();
        order.extend(0..values.len());
        order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        let implied = n - m.min(n);
        let skip = truss.num_rigid_modes().saturating_sub(implied);
        order.drain(..skip.min(order.len()));
        if order.is_empty() {
            return Err(ModelError::SingularPose { sigma: 0.0 });
        }
        Ok(())
    }

    /// The full dense SVD of R.
    fn dense(truss: &Truss, x: &DVector<f64>, r: DMatrix<f64>) -> Result<Self> {
        let mut s = Self {
            sigma: DVector::zeros(0),
            u: Vec::new(),
            v: Vec::new(),
            rest: Vec::new(),
            x: DVector::zeros(0),
            method: SpectrumMethod::Dense,
            complete_tol: f64::INFINITY,
            order: Workspace::default(),
            svd: Workspace::default(),
        };
        s.fill_dense(truss, x, r)?;
        Ok(s)
    }

    /// The full dense SVD of R (nalgebra's), into this spectrum's storage.
    fn fill_dense(&mut self, truss: &Truss, x: &DVector<f64>, r: DMatrix<f64>) -> Result<()> {
        let m = r.nrows();
        let svd = r.svd(true, true);
        let (u, v_t) = match (svd.u, svd.v_t) {
            (Some(u), Some(v_t)) => (u, v_t),
            _ => return Err(ModelError::SingularPose { sigma: f64::NAN }),
        };
        self.fill_dense_from(truss, x, m, &svd.singular_values, &u, &v_t)
    }

    /// The dense spectrum from a full SVD of the m-row R (values in the SVD's order), into this
    /// spectrum's storage (reallocating a buffer only when its size is wrong).
    fn fill_dense_from(
        &mut self,
        truss: &Truss,
        x: &DVector<f64>,
        m: usize,
        values: &DVector<f64>,
        u: &DMatrix<f64>,
        v_t: &DMatrix<f64>,
    ) -> Result<()> {
        Self::kept_order_into(truss, m, values, &mut self.order.0)?;
        let kept = &self.order.0;
        if self.sigma.len() != kept.len() {
            self.sigma = DVector::zeros(kept.len());
        }
        for (j, &k) in kept.iter().enumerate() {
            self.sigma[j] = values[k];
        }
        self.u.truncate(kept.len());
        self.v.truncate(kept.len());
        for (j, &k) in kept.iter().enumerate() {
            let column = u.column(k);
            match self.u.get_mut(j) {
                Some(uj) if uj.len() == column.len() => uj.copy_from(&column),
                Some(uj) => *uj = column.into_owned(),
                None => self.u.push(column.into_owned()),
            }
            let row = v_t.row(k);
            match self.v.get_mut(j) {
                Some(vj) if vj.len() == row.len() => {
                    for (c, value) in row.iter().enumerate() {
                        vj[c] = *value;
                    }
                }
                Some(vj) => *vj = row.transpose(),
                None => self.v.push(row.transpose()),
            }
        }
        self.rest.clear();
        if self.x.len() != x.len() {
            self.x = DVector::zeros(x.len());
        }
        self.x.copy_from(x);
        self.method = SpectrumMethod::Dense;
        self.complete_tol = f64::INFINITY;
        Ok(())
    }

    /// The method that produced this spectrum: [`SpectrumMethod::Dense`] or
    /// [`SpectrumMethod::Sparse`] (never `Auto`; a sparse request that did not apply reports
    /// `Dense`).
    pub fn method(&self) -> SpectrumMethod {
        self.method
    }

    /// True when [`Self::cluster`] with this width counts the whole cluster (always for the
    /// dense method; up to the requested `cluster_tol` for the sparse one).
    pub fn is_complete_for(&self, rel_tol: f64) -> bool {
        rel_tol <= self.complete_tol
    }

    /// σ_crit (the rigidity margin).
    pub fn sigma_crit(&self) -> f64 {
        self.sigma[0]
    }

    /// Number of singular values in the cluster at σ_crit: those within
    /// `rel_tol · max(σ_crit, 1)` of it (at least 1).
    pub fn cluster(&self, rel_tol: f64) -> usize {
        Self::cluster_size(&self.sigma, rel_tol)
    }

    /// [`Self::cluster`] of ascending non-structural values `sigma` (e.g.
    /// [`Self::dense_values`]); 0 for no values.
    pub fn cluster_size(sigma: &DVector<f64>, rel_tol: f64) -> usize {
        let Some(&s0) = sigma.iter().next() else {
            return 0;
        };
        let width = rel_tol * s0.max(1.0);
        sigma
            .iter()
            .take_while(|&&s| s - s0 <= width)
            .count()
            .max(1)
    }

    /// ∂σ_j/∂x = u_jᵀ (∂R/∂x) v_j for the j-th non-structural value (j = 0 is σ_crit).
    /// Per vertex i: Σ over edges (i, b) of u_e (I − n nᵀ)(v_i − v_b)/L_e, negated for the
    /// second vertex of each edge. Exact for a simple value; see the module docs otherwise.
    pub fn value_gradient(&self, truss: &Truss, j: usize) -> DVector<f64> {
        let dim = truss.dim();
        let (u, v) = (&self.u[j], &self.v[j]);
        let mut g = DVector::zeros(truss.num_coords());
        for (e, edge) in truss.edges().iter().enumerate() {
            let d = truss.edge_vector(&self.x, e);
            let len = d.norm();
            let n = d / len;
            let mut dv = nalgebra::Vector3::zeros();
            for k in 0..dim {
                dv[k] = v[dim * edge.a + k] - v[dim * edge.b + k];
            }
            let w = (dv - n * n.dot(&dv)) * (u[e] / len);
            for k in 0..dim {
                g[dim * edge.a + k] += w[k];
                g[dim * edge.b + k] -= w[k];
            }
        }
        g
    }

    /// Gradient of σ_crit (see [`Self::value_gradient`]).
    pub fn gradient(&self, truss: &Truss) -> DVector<f64> {
        self.value_gradient(truss, 0)
    }

    /// One-sided directional derivative of σ_crit along `direction`, exact also at repeated
    /// values: the smallest eigenvalue of sym(U_cᵀ Ṙ(δ) V_c) over the cluster (width `rel_tol`).
    pub fn directional_derivative(
        &self,
        truss: &Truss,
        direction: &DVector<f64>,
        rel_tol: f64,
    ) -> Result<f64> {
        let k = self.cluster(rel_tol);
        let rdot = truss.rigidity_matrix_derivative(&self.x, direction)?;
        let mut m = DMatrix::zeros(k, k);
        for a in 0..k {
            let ra = rdot.transpose() * &self.u[a];
            for b in 0..k {
                m[(a, b)] = ra.dot(&self.v[b]);
            }
        }
        let sym = (&m + m.transpose()) * 0.5;
        Ok(SymmetricEigen::new(sym).eigenvalues.min())
    }
}

impl Truss {
    /// σ_crit(R(x)): the rigidity margin at pose x.
    pub fn sigma_crit(&self, x: &DVector<f64>) -> Result<f64> {
        Ok(RigiditySpectrum::new(self, x)?.sigma_crit())
    }
}
