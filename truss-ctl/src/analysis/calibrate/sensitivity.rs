//! The sensitivity of the simulated cells to the plant's parameters: which parameters a set
//! of cells can identify, and which cells no parameter moves.
//!
//! For parameters p_k scaled to z_k ∈ [0, 1] by their bounds ([`Param::bounds`]) and the
//! simulated RMSE mean r̄_c of cell c over fixed seeds, the entry
//!
//! S_ck = (r̄_c(z + h e_k) − r̄_c(z)) / (h · r̄_c(z))
//!
//! is the relative change of the cell per unit of scaled parameter (a forward difference, a
//! backward one when z_k + h leaves the bounds). With the seeds fixed, r̄ is a deterministic
//! function of z, so S is a finite difference of a function and not of noise. A fit of the
//! parameters to a set of cells minimises the relative residuals of those cells; near the
//! solution a residual δr moves the parameters by δz = S⁺ δr, so ‖δz‖ ≤ ‖δr‖ / σ_min, where
//! σ_min is the smallest singular value of the rows of S of the fitted cells. The condition
//! number σ_max / σ_min says how unevenly the parameters are determined.

use nalgebra::DMatrix;
use serde::Serialize;
use truss_model::Truss;

use super::fit::evaluate_cells;
use super::{CalibrationError, Param, PlantProfile};
use crate::control::tracking::TrackConfig;

/// The finite-difference sensitivity of some cells to some parameters at one plant.
#[derive(Debug, Clone, Serialize)]
pub struct Sensitivity {
    /// Parameter names ([`Param::name`]), the columns.
    pub params: Vec<String>,
    /// Cells (indices into the Table I scenarios), the rows.
    pub cells: Vec<usize>,
    /// Step h in scaled parameter units.
    pub step: f64,
    /// Simulated RMSE mean of each cell at the plant (mm).
    pub base_mm: Vec<f64>,
    /// S_ck: relative change of cell c per unit of scaled parameter k; `None` where the
    /// stepped plant could not simulate the cell (no realisation, or the first corner never
    /// reached).
    pub jacobian: Vec<Vec<Option<f64>>>,
}

/// Compute [`Sensitivity`] of `cells` to `params` at `profile` (seeds `first_seed` ..
/// `first_seed + seeds`, step `step` in scaled units, in (0, 0.5]). One evaluation of every
/// cell at the profile and one per parameter. Every cell must be simulable at the profile
/// itself.
#[allow(clippy::too_many_arguments)]
pub fn sensitivity(
    truss: &Truss,
    profile: &PlantProfile,
    params: &[Param],
    cells: &[usize],
    seeds: u64,
    first_seed: u64,
    base: &TrackConfig,
    solver: &str,
    step: f64,
) -> Result<Sensitivity, CalibrationError> {
    if !(step.is_finite() && step > 0.0 && step <= 0.5) {
        return Err(CalibrationError::config(
            "sensitivity step",
            format!("{step} must be in (0, 0.5]"),
        ));
    }
    if seeds == 0 {
        return Err(CalibrationError::config("seeds", "must be at least 1"));
    }
    let at = evaluate_cells(truss, profile, cells, seeds, first_seed, base, solver)?;
    let base_mm = at
        .iter()
        .zip(cells)
        .map(|(s, &c)| {
            s.rmse_mean_mm.ok_or_else(|| {
                CalibrationError::config(
                    "sensitivity",
                    format!("cell {c} cannot be simulated at the given plant"),
                )
            })
        })
        .collect::<Result<Vec<f64>, _>>()?;
    let mut columns = Vec::with_capacity(params.len());
    for &p in params {
        let (lo, hi) = p.bounds();
        let z = ((p.get(profile) - lo) / (hi - lo)).clamp(0.0, 1.0);
        let h = if z + step <= 1.0 { step } else { -step };
        let mut stepped = profile.clone();
        p.set(&mut stepped, truss, lo + (z + h) * (hi - lo));
        let moved = evaluate_cells(truss, &stepped, cells, seeds, first_seed, base, solver)?;
        columns.push(
            moved
                .iter()
                .zip(&base_mm)
                .map(|(s, &b)| s.rmse_mean_mm.map(|m| (m - b) / (h * b)))
                .collect::<Vec<_>>(),
        );
    }
    let jacobian = (0..cells.len())
        .map(|r| columns.iter().map(|col| col[r]).collect())
        .collect();
    Ok(Sensitivity {
        params: params.iter().map(|p| p.name().to_string()).collect(),
        cells: cells.to_vec(),
        step,
        base_mm,
        jacobian,
    })
}

impl Sensitivity {
    /// The rows of the cells `rows` (indices into [`Sensitivity::cells`]) as a matrix, or
    /// `None` if an entry is missing or an index is out of range.
    pub fn matrix(&self, rows: &[usize]) -> Option<DMatrix<f64>> {
        let n = self.params.len();
        let mut m = DMatrix::zeros(rows.len(), n);
        for (i, &r) in rows.iter().enumerate() {
            let row = self.jacobian.get(r)?;
            for k in 0..n {
                m[(i, k)] = (*row.get(k)?)?;
            }
        }
        Some(m)
    }

    /// Singular values (descending) of the rows `rows`, or `None` as for
    /// [`Sensitivity::matrix`].
    pub fn singular_values(&self, rows: &[usize]) -> Option<Vec<f64>> {
        let m = self.matrix(rows)?;
        let mut s: Vec<f64> = m.singular_values().iter().copied().collect();
        s.sort_by(|a, b| b.total_cmp(a));
        Some(s)
    }

    /// Condition number σ_max / σ_min of the rows `rows` (+∞ when σ_min = 0 or there are
    /// fewer rows than parameters), or `None` as for [`Sensitivity::matrix`].
    pub fn condition(&self, rows: &[usize]) -> Option<f64> {
        let s = self.singular_values(rows)?;
        if rows.len() < self.params.len() {
            return Some(f64::INFINITY);
        }
        let (first, last) = (s.first()?, s.last()?);
        Some(if *last > 0.0 {
            first / last
        } else {
            f64::INFINITY
        })
    }

    /// Euclidean norm of row `r` (how much the cell moves per unit of scaled parameters, in
    /// the worst direction bounded by it), or `None` if an entry is missing.
    pub fn row_norm(&self, r: usize) -> Option<f64> {
        let row = self.jacobian.get(r)?;
        let v: Option<Vec<f64>> = row.iter().copied().collect();
        v.map(|v| v.iter().map(|x| x * x).sum::<f64>().sqrt())
    }
}
