//! The construction's two rank checks without a dense SVD, for large trusses.
//!
//! [`crate::TrussBuilder::build`] requires R(x_nominal) to have rank D·N − D(D+1)/2 (infinitesimal
//! rigidity) and [R; A_fixed] to have full column rank D·N (the fixed coordinates pin the
//! rigid-body motions), both with singular values below `RANK_TOL · max(σ_max, 1)` counted as zero.
//! Below the sparse threshold this is two dense SVDs (singular values only). At D·N = 3006 (a
//! 1001-triangle strip) those take about 45 s together, far more than anything else the truss ever
//! does, so on the sparse path ([`crate::Truss::uses_sparse`]) the same two decisions are taken
//! from the structure instead:
//!
//! 1. The D(D+1)/2 rigid-body motions always lie in R's null space, so rank R = D·N − D(D+1)/2
//!    exactly when the smallest singular value of R on their orthogonal complement, σ_crit, is
//!    nonzero. That is the sparse spectrum's σ_crit (block inverse iteration on the deflated
//!    RᵀR, `sparse_triplets`); σ_max comes from power iteration on RᵀR. When σ_crit is at or
//!    below the tolerance, the number of computed values there is the rank deficiency.
//! 2. When R has that rank, its null space is exactly the span of the rigid-body basis Q
//!    (D·N × D(D+1)/2, orthonormal), and [R; A_fixed] has full column rank exactly when the
//!    small matrix A_fixed Q (F × D(D+1)/2) has full column rank. Its rank (a dense SVD of at most
//!    F × 6) is added to R's.
//!
//! Both are exact in exact arithmetic; numerically, decision 2 measures the pinning on Q's span
//! rather than through the smallest singular value of the stacked matrix, which differs from the
//! dense check only for a truss whose fixed coordinates pin a rigid motion to within 1e-9 of not
//! pinning it. Whenever the structure does not give an answer (collinear joints, a block
//! iteration that does not converge, a deficiency larger than the block), the dense checks run
//! instead.

use nalgebra::{DMatrix, DVector};

use super::{apply_r, apply_rt, rigid_basis, sparse_triplets, unit_edge_vectors};
use crate::builder::RANK_TOL;
use crate::{ModelError, Result, Truss};

/// Power-iteration steps for σ_max(R) (it converges to within a few per cent in far fewer; the
/// estimate only scales a 1e-9 tolerance).
const POWER_STEPS: usize = 60;

/// The rank checks of the nominal pose on the sparse path: `Some(Ok(()))` when both pass,
/// `Some(Err(..))` with the dense checks' error when one fails, `None` when the structure gives
/// no answer and the dense checks must run.
pub(crate) fn sparse_rank_checks(truss: &Truss) -> Option<Result<()>> {
    let x = truss.nominal_pose();
    let (n, modes) = (truss.num_coords(), truss.num_rigid_modes());
    let needed = n - modes;
    let units = unit_edge_vectors(truss, x).ok()?;
    let q = rigid_basis(truss, x)?;
    let tol = RANK_TOL * sigma_max(truss, &units).max(1.0);
    // The cluster width is the tolerance itself, so that every value at or below it is in the
    // cluster (and the first value past it is computed too).
    let triplets = sparse_triplets(truss, x, tol, 1, None).ok()??;
    let below = triplets.sigma.iter().filter(|&&s| s <= tol).count();
    if below == triplets.sigma.len() {
        // Every value the block holds is below the tolerance: the deficiency may be larger.
        return None;
    }
    if below > 0 {
        return Some(Err(ModelError::NotRigid {
            rank: needed - below,
            needed,
        }));
    }
    let mut pinned = DMatrix::zeros(truss.fixed().len(), modes);
    for (r, f) in truss.fixed().iter().enumerate() {
        pinned
            .row_mut(r)
            .copy_from(&q.row(truss.coord(f.vertex, f.axis)));
    }
    let rank = if pinned.nrows() == 0 {
        0
    } else {
        crate::builder::numerical_rank(&pinned)
    };
    if rank < modes {
        return Some(Err(ModelError::FixedDoNotPin {
            rank: needed + rank,
            needed: n,
        }));
    }
    Some(Ok(()))
}

/// σ_max(R) by power iteration on RᵀR (a lower bound that converges from below).
fn sigma_max(truss: &Truss, units: &[f64]) -> f64 {
    let n = truss.num_coords();
    let mut w: DVector<f64> = DVector::from_fn(n, |i, _| 1.0 + ((i * 7919) % 13) as f64 / 13.0);
    let mut rw = vec![0.0; truss.num_edges()];
    let mut estimate = 0.0;
    for _ in 0..POWER_STEPS {
        let norm = w.norm();
        if !(norm > 0.0) {
            return estimate;
        }
        w.unscale_mut(norm);
        apply_r(truss, units, w.as_slice(), &mut rw);
        estimate = rw.iter().map(|v| v * v).sum::<f64>().sqrt();
        apply_rt(truss, units, &rw, w.as_mut_slice());
    }
    estimate
}
