//! The Hessian of the least-squares realisation on the sparse path (over-braced trusses).
//!
//! The least-squares realisation x⁺ of target lengths L* (crate::Truss::realise_least_squares)
//! is stationary for ½‖F(x)‖², F = [L(x) − L*; A_fixed (x − x_start)], so Kᵀ F = 0 with
//! K = [R(x); A_fixed]. Its derivative with respect to L* needs the Hessian
//!
//! H = KᵀK + S,  S = Σ_e r_e ∇²L_e(x),  r = L(x) − L*,
//!
//! where ∇²L_e = (I − u_e u_eᵀ)/L_e in the (a, a) and (b, b) blocks of edge e = (a, b) and its
//! negative in the (a, b) and (b, a) blocks. S has the pattern of RᵀR, so H is factored on the
//! spectrum's cached symbolic analysis, like KᵀK.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::Llt;
use nalgebra::{DMatrix, DVector};

use super::{apply_r, apply_rt, unit_edge_vectors, LSTSQ_REFINEMENT_TOL};
use crate::{ModelError, Result, Truss};

/// The per-edge data of S at one pose: unit edge vectors (D per edge) and curvature weights
/// w_e = r_e / L_e.
pub(crate) struct Curvature {
    pub(crate) units: Vec<f64>,
    pub(crate) weights: Vec<f64>,
}

impl Curvature {
    /// S at `x` for the length residual `residual` = L(x) − L* (N_L entries).
    pub(crate) fn new(truss: &Truss, x: &DVector<f64>, residual: &DVector<f64>) -> Result<Self> {
        if residual.len() != truss.num_edges() {
            return Err(ModelError::SizeMismatch {
                what: "length residual".into(),
                expected: truss.num_edges(),
                got: residual.len(),
            });
        }
        let units = unit_edge_vectors(truss, x)?;
        let lengths = truss.edge_lengths(x)?;
        let weights = residual
            .iter()
            .zip(lengths.iter())
            .map(|(r, l)| r / l)
            .collect();
        Ok(Self { units, weights })
    }

    /// out += S y.
    pub(crate) fn apply_add(&self, truss: &Truss, y: &[f64], out: &mut [f64]) {
        let dim = truss.dim();
        for (e, edge) in truss.edges().iter().enumerate() {
            let w = self.weights[e];
            let u = &self.units[dim * e..dim * (e + 1)];
            // d = y_a − y_b; (I − u uᵀ) d, scaled by w, added to a and subtracted from b.
            let mut d = [0.0; 3];
            for (k, dk) in d.iter_mut().enumerate().take(dim) {
                *dk = y[dim * edge.a + k] - y[dim * edge.b + k];
            }
            let ud: f64 = (0..dim).map(|k| u[k] * d[k]).sum();
            for k in 0..dim {
                let t = w * (d[k] - u[k] * ud);
                out[dim * edge.a + k] += t;
                out[dim * edge.b + k] -= t;
            }
        }
    }

    /// The (p, q) entry of edge e's local 2D × 2D block of S (local index p < D: vertex a's
    /// coordinate p, p ≥ D: vertex b's coordinate p − D).
    pub(crate) fn local(&self, dim: usize, e: usize, p: usize, q: usize) -> f64 {
        let (kp, kq) = (p % dim, q % dim);
        let sign = if (p < dim) == (q < dim) { 1.0 } else { -1.0 };
        let u = &self.units[dim * e..dim * (e + 1)];
        let delta = if kp == kq { 1.0 } else { 0.0 };
        sign * self.weights[e] * (delta - u[kp] * u[kq])
    }
}

impl Truss {
    /// H⁻¹ b per column of `b` (D·N rows) on the sparse path, H = KᵀK + S of the least-squares
    /// realisation at `x` with length residual `residual` (module doc), with one step of
    /// iterative refinement. `Ok(None)` when it does not apply (fewer constraint rows than
    /// coordinates, no symbolic analysis, H not numerically positive definite, or the
    /// refinement correction above [`LSTSQ_REFINEMENT_TOL`] relative); the caller then takes
    /// the dense path.
    pub(crate) fn solve_realisation_hessian_sparse(
        &self,
        x: &DVector<f64>,
        residual: &DVector<f64>,
        b: &DMatrix<f64>,
    ) -> Result<Option<DMatrix<f64>>> {
        let n = self.num_coords();
        if self.num_edges() + self.fixed().len() < n {
            return Ok(None);
        }
        let Some(pattern) = self.normal_pattern() else {
            return Ok(None);
        };
        let s = Curvature::new(self, x, residual)?;
        let fixed: Vec<usize> = self
            .fixed()
            .iter()
            .map(|f| self.coord(f.vertex, f.axis))
            .collect();
        // The Newton realisation's last step is computed at the point it returns, with the
        // same target, and the barrier's gradient then asks for the same H there: one
        // factorisation, kept under the bits of (x, residual).
        let key: Vec<u64> = x
            .iter()
            .chain(residual.iter())
            .map(|v| v.to_bits())
            .collect();
        let llt = match self.pattern_cache.5.get(&key) {
            Some(llt) => llt,
            None => {
                let Some(llt) = pattern.factor(self.dim(), &s.units, 0.0, &fixed, Some(&s)) else {
                    return Ok(None);
                };
                let llt = std::sync::Arc::new(llt);
                self.pattern_cache.5.put(key, std::sync::Arc::clone(&llt));
                llt
            }
        };
        let k = b.ncols();
        let solve = |z: &mut DMatrix<f64>| {
            let cols = z.ncols();
            llt.solve_in_place(faer::MatMut::from_column_major_slice_mut(
                z.as_mut_slice(),
                n,
                cols,
            ));
        };
        let mut y = b.clone();
        solve(&mut y);
        // Refinement: y += H⁻¹ (b − H y), H y = Rᵀ R y + (fixed rows) + S y.
        let mut delta = DMatrix::zeros(n, k);
        let mut ry = vec![0.0; self.num_edges()];
        let mut hy = vec![0.0; n];
        for j in 0..k {
            let col = y.column(j);
            apply_r(self, &s.units, col.as_slice(), &mut ry);
            apply_rt(self, &s.units, &ry, &mut hy);
            for &c in &fixed {
                hy[c] += col[c];
            }
            s.apply_add(self, col.as_slice(), &mut hy);
            for (i, d) in delta.column_mut(j).iter_mut().enumerate() {
                *d = b[(i, j)] - hy[i];
            }
        }
        solve(&mut delta);
        y += &delta;
        let accepted = y.iter().chain(delta.iter()).all(|v| v.is_finite())
            && (0..k).all(|j| {
                let scale = y.column(j).norm().max(b.column(j).norm());
                delta.column(j).norm() <= LSTSQ_REFINEMENT_TOL * scale
            });
        Ok(accepted.then_some(y))
    }
}

/// The last numeric Cholesky factor of the realisation Hessian H, keyed on the bits of
/// (x, residual). A hit is the factorisation a fresh one computes (the same matrix, the same
/// deterministic code), so results do not depend on it; a clone of the truss starts empty.
#[derive(Default)]
pub(crate) struct HessianCache(
    std::sync::Mutex<Option<(Vec<u64>, std::sync::Arc<Llt<usize, f64>>)>>,
);

impl Clone for HessianCache {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl HessianCache {
    fn get(&self, key: &[u64]) -> Option<std::sync::Arc<Llt<usize, f64>>> {
        // A poisoned or contended lock only costs the cache.
        let entry = self.0.try_lock().ok()?;
        entry
            .as_ref()
            .filter(|(k, _)| k.as_slice() == key)
            .map(|(_, llt)| std::sync::Arc::clone(llt))
    }

    fn put(&self, key: Vec<u64>, llt: std::sync::Arc<Llt<usize, f64>>) {
        if let Ok(mut entry) = self.0.try_lock() {
            *entry = Some((key, llt));
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DVector};

    /// The cached factor is keyed on the residual as well as the pose: solving at one pose with
    /// two targets in turn, and then the first again, gives bit for bit what a fresh truss (a
    /// clone, whose cache starts empty) gives for each.
    #[test]
    fn hessian_cache_is_keyed_on_pose_and_residual() {
        let t = crate::named("lattice-7").expect("lattice-7");
        assert!(t.uses_sparse() && t.is_over_braced());
        let x = t.nominal_pose() + DVector::from_fn(t.num_coords(), |i, _| 0.01 * (i as f64).sin());
        let l = t.edge_lengths(&x).expect("lengths");
        let r1 = DVector::from_fn(l.len(), |e, _| 1e-3 * ((3 * e) as f64).cos());
        let r2 = &r1 * 2.0;
        let b = DMatrix::from_fn(t.num_coords(), 2, |i, j| ((i + 5 * j) as f64).sin());
        let solve = |truss: &crate::Truss, r: &DVector<f64>| {
            truss
                .solve_realisation_hessian_sparse(&x, r, &b)
                .expect("solve")
                .expect("sparse path")
        };
        let (a1, a2, a1_again) = (solve(&t, &r1), solve(&t, &r2), solve(&t, &r1));
        let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a1), bits(&solve(&t.clone(), &r1)));
        assert_eq!(bits(&a2), bits(&solve(&t.clone(), &r2)));
        assert_eq!(bits(&a1), bits(&a1_again));
        assert_ne!(bits(&a1), bits(&a2), "the two residuals give different H");
    }
}
