//! The measures at one pose (manipulability, condition number, ellipse), their series along
//! the trajectory, and correlations.

use nalgebra::DMatrix;
use serde::Serialize;
use truss_model::{condition_number, manipulability, ModelError, Truss};

/// Manipulability and condition number of one task Jacobian.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Measures {
    /// M = √det(J_t J_tᵀ) (m^D/s^D per (m/s)^D of roller speed; dimensionless ratio).
    pub manipulability: f64,
    /// κ = σ_max/σ_min of J_t (≥ 1; ∞ when J_t has lost rank).
    pub condition_number: f64,
}

impl Measures {
    /// The measures of `task_jacobian` (D × m).
    pub fn of(task_jacobian: &DMatrix<f64>) -> Self {
        Self {
            manipulability: manipulability(task_jacobian),
            condition_number: condition_number(task_jacobian),
        }
    }
}

/// The task Jacobian with roller `roller` (0-based) failed: J_t with column `roller` zeroed
/// (D × m).
pub fn degraded_task_jacobian(
    truss: &Truss,
    jacobian: &DMatrix<f64>,
    roller: usize,
) -> Result<DMatrix<f64>, ModelError> {
    Ok(truss.task_jacobian(&truss.degraded_jacobian(jacobian, &[roller])?))
}

/// The measures at one pose: the full robot and each single failure.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseMeasures {
    /// J_t(x) of the full robot (D × m).
    pub task_jacobian: DMatrix<f64>,
    /// Measures of J_t.
    pub full: Measures,
    /// Measures with roller i failed, i = 0 … m−1.
    pub failed: Vec<Measures>,
}

/// [`PoseMeasures`] at pose `x` (D·N, m). Errors: a pose where J does not exist
/// ([`ModelError::SingularPose`]) or of the wrong size.
pub fn pose_measures(
    truss: &Truss,
    x: &nalgebra::DVector<f64>,
) -> Result<PoseMeasures, ModelError> {
    let jacobian = truss.jacobian(x)?.matrix;
    let task_jacobian = truss.task_jacobian(&jacobian);
    let failed = (0..truss.num_rollers())
        .map(|i| Ok(Measures::of(&degraded_task_jacobian(truss, &jacobian, i)?)))
        .collect::<Result<Vec<_>, ModelError>>()?;
    Ok(PoseMeasures {
        full: Measures::of(&task_jacobian),
        failed,
        task_jacobian,
    })
}

/// The ellipse matrix E = (P J_t J_tᵀ Pᵀ)^{1/2} (2 × 2, symmetric positive semidefinite,
/// row-major) of a task Jacobian (D × m), P the x–y rows (the identity in 2D): the image of
/// the unit ball under P J_t is {E v : ‖v‖ ≤ 1}. Closed form for a 2 × 2 PSD G:
/// √G = (G + s I)/t with s = √det G, t = √(tr G + 2s).
pub fn ellipse_matrix(task_jacobian: &DMatrix<f64>) -> [[f64; 2]; 2] {
    if task_jacobian.nrows() < 2 {
        return [[0.0; 2]; 2];
    }
    let p = task_jacobian.rows(0, 2);
    let g = p * p.transpose();
    let (a, b, d) = (g[(0, 0)], 0.5 * (g[(0, 1)] + g[(1, 0)]), g[(1, 1)]);
    let s = (a * d - b * b).max(0.0).sqrt();
    let t = (a + d + 2.0 * s).sqrt();
    if t <= 0.0 {
        return [[0.0; 2]; 2];
    }
    [[(a + s) / t, b / t], [b / t, (d + s) / t]]
}

/// Summary of one series over the trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Retention {
    /// Mean over the samples of M/M_max.
    pub mean: f64,
    /// Smallest M/M_max.
    pub min: f64,
    /// Mean over the samples of M/M_full at the same pose (1 for the full robot).
    pub mean_ratio_to_full: f64,
    /// Mean condition number (∞ if J_t lost rank at any sample).
    pub mean_condition_number: f64,
    /// Largest condition number.
    pub max_condition_number: f64,
}

/// The full robot's, or one failed roller's, measures along the trajectory.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeasureSeries {
    /// "all rollers" or the failed roller's label ("R1" …).
    pub label: String,
    /// Failed roller, 0-based (none for the full robot).
    pub roller: Option<usize>,
    /// M at every sample.
    pub manipulability: Vec<f64>,
    /// M/M_max at every sample.
    pub normalised: Vec<f64>,
    /// κ at every sample.
    pub condition_number: Vec<f64>,
    /// Summary over the trajectory.
    pub retention: Retention,
}

/// Pearson correlation of two equally long series (NaN if either is constant or empty).
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    if n == 0 {
        return f64::NAN;
    }
    let (a, b) = (&a[..n], &b[..n]);
    let ma = a.iter().sum::<f64>() / n as f64;
    let mb = b.iter().sum::<f64>() / n as f64;
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    let denom = (va * vb).sqrt();
    if denom > 0.0 {
        cov / denom
    } else {
        f64::NAN
    }
}

/// A series and its summary from per-sample measures, the full robot's M at the same
/// samples and M_max.
pub(super) fn measure_series(
    label: String,
    roller: Option<usize>,
    measures: &[Measures],
    full_m: &[f64],
    m_max: f64,
) -> MeasureSeries {
    let manipulability: Vec<f64> = measures.iter().map(|m| m.manipulability).collect();
    let normalised: Vec<f64> = manipulability.iter().map(|m| m / m_max).collect();
    let condition: Vec<f64> = measures.iter().map(|m| m.condition_number).collect();
    let ratios: Vec<f64> = manipulability
        .iter()
        .zip(full_m)
        .filter(|(_, &f)| f > 0.0)
        .map(|(m, f)| m / f)
        .collect();
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let retention = Retention {
        mean: mean(&normalised),
        min: normalised.iter().copied().fold(f64::INFINITY, f64::min),
        mean_ratio_to_full: mean(&ratios),
        mean_condition_number: mean(&condition),
        max_condition_number: condition.iter().copied().fold(1.0, f64::max),
    };
    MeasureSeries {
        label,
        roller,
        manipulability,
        normalised,
        condition_number: condition,
        retention,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_matrix_squares_to_the_gram_matrix() {
        let jt = DMatrix::from_row_slice(2, 3, &[0.3, -1.2, 0.5, 0.7, 0.4, -0.1]);
        let e = ellipse_matrix(&jt);
        let e = DMatrix::from_row_slice(2, 2, &[e[0][0], e[0][1], e[1][0], e[1][1]]);
        let g = &jt * jt.transpose();
        assert!((&e * &e - g).norm() < 1e-14);
        assert!(e.symmetric_eigenvalues().iter().all(|&l| l >= 0.0));
    }

    #[test]
    fn pearson_of_lines_and_constants() {
        let a = [0.0, 1.0, 2.0, 3.0];
        assert!((pearson(&a, &[1.0, 3.0, 5.0, 7.0]) - 1.0).abs() < 1e-15);
        assert!((pearson(&a, &[3.0, 2.0, 1.0, 0.0]) + 1.0).abs() < 1e-15);
        assert!(pearson(&a, &[2.0; 4]).is_nan());
    }

    #[test]
    fn rank_one_ellipse_is_a_segment() {
        let jt = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 1.0, 0.0]);
        let e = ellipse_matrix(&jt);
        let e = DMatrix::from_row_slice(2, 2, &[e[0][0], e[0][1], e[1][0], e[1][1]]);
        let sv = e.singular_values();
        assert!((sv.max() - 2f64.sqrt()).abs() < 1e-14 && sv.min().abs() < 1e-14);
    }
}
