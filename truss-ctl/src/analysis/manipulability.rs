//! Manipulability along the square path, each roller failed in turn (docs/conventions.md §4; paper §IV-A,
//! Eq. 9 and the figure "Manipulability analysis").
//!
//! # Trajectory
//!
//! The target vertex follows the docs/conventions.md §3 square (side 0.45 m, centred on its nominal
//! position, corners in turn, each reached within 5 mm) in the controller's model with all
//! rollers on: at every period Δt the [`Controller`] solves for ẋ* at the current pose x, and
//! the pose advances by realising the lengths the step predicts,
//!
//! ```text
//! x ← realise(L(x) + Δt R(x) ẋ*)            (perimeters exact: A_loop ẋ* = 0)
//! ```
//!
//! as the paper does (a model trajectory, no plant, estimator or disturbance).
//!
//! # Measures, at the start pose and after every period
//!
//! - task Jacobian J_t(x): the target vertex's D rows of J(x) (D × m, m/s per m/s of roller);
//! - manipulability M = √det(J_t J_tᵀ) (Yoshikawa), condition number κ = σ_max/σ_min of J_t
//!   (∞ when J_t has lost rank);
//! - failure of roller i: J_t with column i zeroed (the instantaneous effect of that roller
//!   failing at that pose), M_i and κ_i;
//! - normalisation: every M series is divided by M_max = max_k M(x_k) of the full robot along
//!   this trajectory, so the full series peaks at exactly 1.
//!
//! By Cauchy–Binet, det(J_t J_tᵀ) = Σ_S det(J_t[:, S])² over the D-column subsets S; zeroing
//! column i deletes the terms with i ∈ S, so M_i ≤ M at every pose.
//!
//! # Ellipses
//!
//! The manipulability ellipse is the image of the unit ball of roller velocities,
//! {J_t u : ‖u‖ ≤ 1} = {E v : ‖v‖ ≤ 1} with E = (J_t J_tᵀ)^{1/2} (symmetric, its semi-axes the
//! singular values of J_t). For a 3D truss the ellipsoid is shown by its horizontal shadow,
//! the image of the unit ball under P J_t with P the x–y rows: E = (P J_t J_tᵀ Pᵀ)^{1/2}
//! (a projection, not a section: its semi-axes are the singular values of P J_t).

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use solvers::truss_opt::OptError;
use solvers::UnknownSolver;
use thiserror::Error;
use truss_model::{condition_number, manipulability, ModelError, Truss};

use crate::control::controller::{Controller, ControllerConfig, HaltRecord};
use crate::control::path::SquarePath;

/// Settings of [`run_manipulability`]; defaults are docs/conventions.md §2–3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ManipulabilityConfig {
    /// Controller settings (all rollers on). Default [`ControllerConfig::default`].
    pub controller: ControllerConfig,
    /// Side of the square (m). Default 0.45.
    pub side: f64,
    /// Corner tolerance (m). Default 0.005.
    pub corner_tolerance: f64,
    /// Give up after this many periods. Default 600.
    pub max_steps: usize,
    /// Give up after this many consecutive halted periods. Default 20.
    pub max_consecutive_halts: usize,
}

impl Default for ManipulabilityConfig {
    fn default() -> Self {
        Self {
            controller: ControllerConfig::default(),
            side: 0.45,
            corner_tolerance: 0.005,
            max_steps: 600,
            max_consecutive_halts: 20,
        }
    }
}

/// Why the analysis could not be carried out (a halted or incomplete path is not an error:
/// it is reported in [`ManipulabilityResult`]).
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ManipulabilityError {
    /// A setting is out of range.
    #[error("invalid setting {name} = {value}: {reason}")]
    InvalidParameter {
        /// Setting name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// A kinematic quantity or the realisation of the predicted lengths failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The controller could not be built.
    #[error(transparent)]
    Opt(#[from] OptError),
    /// Unknown backend.
    #[error(transparent)]
    Solver(#[from] UnknownSolver),
    /// The full robot's manipulability is zero (or not finite) all along the path.
    #[error("the full robot's largest manipulability along the path is {m_max}: nothing to normalise by")]
    Degenerate {
        /// Largest full-robot manipulability found.
        m_max: f64,
    },
}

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

/// One ellipse of an [`EllipseInstant`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EllipseRecord {
    /// "all rollers" or the failed roller's label.
    pub label: String,
    /// E (2 × 2, row-major), see [`ellipse_matrix`].
    pub matrix: [[f64; 2]; 2],
}

/// The ellipses at one chosen instant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EllipseInstant {
    /// What the instant is, e.g. "corner 2 (lower right)".
    pub label: String,
    /// Sample index into the series.
    pub sample: usize,
    /// Time (s).
    pub time: f64,
    /// Target position (D, m).
    pub target: Vec<f64>,
    /// J_t of the full robot (D rows of m entries).
    pub task_jacobian: Vec<Vec<f64>>,
    /// The full robot's ellipse first, then one per failed roller.
    pub ellipses: Vec<EllipseRecord>,
}

/// The outcome of [`run_manipulability`]. Samples are the start pose (t = 0) and the pose
/// after every period (t = k Δt).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ManipulabilityResult {
    /// Truss name.
    pub truss: String,
    /// Dimension D.
    pub dim: usize,
    /// Control period Δt (s).
    pub dt: f64,
    /// Sample times (s).
    pub time: Vec<f64>,
    /// Target position at every sample (D, m).
    pub target: Vec<Vec<f64>>,
    /// Pose at every sample (D·N, m).
    #[serde(skip)]
    pub poses: Vec<Vec<f64>>,
    /// How far the robot extends at every sample: the target's distance from the centroid
    /// of the vertices with a fixed coordinate (m).
    pub extension: Vec<f64>,
    /// The target's distance from its start (nominal) position at every sample (m).
    pub displacement: Vec<f64>,
    /// Distance from the neutral configuration at every sample: ‖L(x) − L_0‖ (m).
    pub length_deviation: Vec<f64>,
    /// Correlations of the full robot's measures with those distances.
    pub trends: Trends,
    /// M_max: the full robot's largest manipulability along the trajectory.
    pub m_max: f64,
    /// Sample where M_max is attained (the first, if several).
    pub m_max_sample: usize,
    /// The full robot.
    pub full: MeasureSeries,
    /// One series per failed roller, R1 first.
    pub failures: Vec<MeasureSeries>,
    /// Ellipses at four instants: the first arrival at each of the square's four corners, or
    /// four evenly spaced samples if the path was not completed.
    pub instants: Vec<EllipseInstant>,
    /// Whether the ellipses of a 3D truss are its horizontal (x–y) shadow.
    pub ellipses_projected: bool,
    /// Periods run.
    pub steps: usize,
    /// Periods in which the controller halted.
    pub halted_steps: usize,
    /// Corners reached, of 5 (the square is closed).
    pub corners_reached: usize,
    /// Whether the square was completed.
    pub completed: bool,
    /// Halted periods with their reason.
    pub halts: Vec<HaltRecord>,
}

impl ManipulabilityResult {
    /// Failed rollers (0-based) from most to least severe: by mean M/M_max, ascending
    /// (ties by label).
    pub fn ranking(&self) -> Vec<usize> {
        let mut order: Vec<&MeasureSeries> = self.failures.iter().collect();
        order.sort_by(|a, b| a.retention.mean.total_cmp(&b.retention.mean));
        order.iter().filter_map(|s| s.roller).collect()
    }
}

/// Pearson correlation coefficients r ∈ [−1, 1] over the samples, full robot (NaN when a
/// series is constant): the paper's trends, "the index grows as the robot extends outward"
/// (r > 0 for M against extension) and "anisotropy worsens away from the neutral
/// configuration" (r > 0 for κ against displacement and length deviation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Trends {
    /// r(M, extension).
    pub manipulability_vs_extension: f64,
    /// r(κ, extension).
    pub condition_vs_extension: f64,
    /// r(κ, displacement).
    pub condition_vs_displacement: f64,
    /// r(κ, length deviation).
    pub condition_vs_length_deviation: f64,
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

/// Centroid of the vertices with at least one fixed coordinate, at the nominal pose (D, m).
fn base_centroid(truss: &Truss) -> nalgebra::DVector<f64> {
    let mut vertices: Vec<usize> = truss.fixed().iter().map(|f| f.vertex).collect();
    vertices.sort_unstable();
    vertices.dedup();
    let mut c = nalgebra::DVector::zeros(truss.dim());
    for &v in &vertices {
        c += nalgebra::DVector::from_column_slice(truss.position(truss.nominal_pose(), v));
    }
    if !vertices.is_empty() {
        c /= vertices.len() as f64;
    }
    c
}

const CORNER_NAMES: [&str; 4] = ["lower left", "lower right", "upper right", "upper left"];

/// Follow the square path in the controller's model with backend `solver` and measure the
/// manipulability of the full robot and of each single failure at every sample.
///
/// Errors: bad settings, unknown backend, a pose where J does not exist, predicted lengths
/// with no realisation, or a full robot with zero manipulability all along.
pub fn run_manipulability(
    truss: &Truss,
    config: &ManipulabilityConfig,
    solver: &str,
) -> Result<ManipulabilityResult, ManipulabilityError> {
    for (name, value) in [
        ("side", config.side),
        ("corner_tolerance", config.corner_tolerance),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(ManipulabilityError::InvalidParameter {
                name,
                value,
                reason: "must be positive",
            });
        }
    }
    let backend = solvers::backend(solver)?;
    let dt = config.controller.dt;
    let mut controller = Controller::new(truss, config.controller.clone(), backend, Vec::new())?;
    let mut x = truss.nominal_pose().clone();
    let mut square = SquarePath::centred(&truss.target_position(&x), config.side);
    square.tolerance = config.corner_tolerance;

    let mut poses = vec![x.clone()];
    let mut samples = vec![pose_measures(truss, &x)?];
    let mut corner_samples = Vec::new();
    let mut corner = 0;
    let mut steps = 0;
    let mut consecutive_halts = 0;
    loop {
        while corner < square.corners.len()
            && (truss.target_position(&x) - &square.corners[corner]).norm() <= square.tolerance
        {
            corner_samples.push(samples.len() - 1);
            corner += 1;
        }
        if corner == square.corners.len()
            || steps >= config.max_steps
            || consecutive_halts >= config.max_consecutive_halts
        {
            break;
        }
        let out = controller.step(&x, &square.corners[corner]);
        steps += 1;
        if out.halted {
            consecutive_halts += 1;
        } else {
            consecutive_halts = 0;
            // x⁺ = realise(L(x) + Δt R(x) ẋ*).
            let lengths = truss.edge_lengths(&x)? + truss.rigidity_matrix(&x)? * &out.xdot * dt;
            x = truss.realise(&lengths, &x)?;
        }
        samples.push(pose_measures(truss, &x)?);
        poses.push(x.clone());
    }

    let (m_max_sample, m_max) = samples
        .iter()
        .map(|s| s.full.manipulability)
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |best, (k, m)| {
            if m > best.1 {
                (k, m)
            } else {
                best
            }
        });
    if !(m_max.is_finite() && m_max > 0.0) {
        return Err(ManipulabilityError::Degenerate { m_max });
    }
    let full_m: Vec<f64> = samples.iter().map(|s| s.full.manipulability).collect();
    let series =
        |label: String, roller: Option<usize>, pick: &dyn Fn(&PoseMeasures) -> Measures| {
            let measures: Vec<Measures> = samples.iter().map(pick).collect();
            measure_series(label, roller, &measures, &full_m, m_max)
        };
    let full = series("all rollers".into(), None, &|s| s.full);
    let failures: Vec<MeasureSeries> = (0..truss.num_rollers())
        .map(|i| series(Truss::roller_label(i), Some(i), &|s| s.failed[i]))
        .collect();

    let completed = corner == square.corners.len();
    let chosen: Vec<(usize, String)> = if corner_samples.len() >= 4 {
        corner_samples
            .iter()
            .take(4)
            .enumerate()
            .map(|(k, &s)| (s, format!("corner {} ({})", k + 1, CORNER_NAMES[k])))
            .collect()
    } else {
        let last = samples.len() - 1;
        (0..4)
            .map(|k| {
                let s = (k * last + 1) / 3;
                (s, format!("sample {s}"))
            })
            .collect()
    };
    let mut instants = Vec::with_capacity(chosen.len());
    for (sample, label) in chosen {
        let pose = poses[sample].clone();
        let jacobian = truss.jacobian(&pose)?.matrix;
        let jt = truss.task_jacobian(&jacobian);
        let mut ellipses = vec![EllipseRecord {
            label: full.label.clone(),
            matrix: ellipse_matrix(&jt),
        }];
        for f in &failures {
            if let Some(i) = f.roller {
                ellipses.push(EllipseRecord {
                    label: f.label.clone(),
                    matrix: ellipse_matrix(&degraded_task_jacobian(truss, &jacobian, i)?),
                });
            }
        }
        instants.push(EllipseInstant {
            label,
            sample,
            time: sample as f64 * dt,
            target: truss.target_position(&pose).iter().copied().collect(),
            task_jacobian: jt.row_iter().map(|r| r.iter().copied().collect()).collect(),
            ellipses,
        });
    }

    let base = base_centroid(truss);
    let start = truss.target_position(truss.nominal_pose());
    let mut extension = Vec::with_capacity(poses.len());
    let mut displacement = Vec::with_capacity(poses.len());
    let mut length_deviation = Vec::with_capacity(poses.len());
    for p in &poses {
        let target = truss.target_position(p);
        extension.push((&target - &base).norm());
        displacement.push((&target - &start).norm());
        length_deviation.push((truss.edge_lengths(p)? - truss.nominal_lengths()).norm());
    }
    let trends = Trends {
        manipulability_vs_extension: pearson(&full.manipulability, &extension),
        condition_vs_extension: pearson(&full.condition_number, &extension),
        condition_vs_displacement: pearson(&full.condition_number, &displacement),
        condition_vs_length_deviation: pearson(&full.condition_number, &length_deviation),
    };

    Ok(ManipulabilityResult {
        truss: truss.name().to_string(),
        dim: truss.dim(),
        dt,
        time: (0..samples.len()).map(|k| k as f64 * dt).collect(),
        target: poses
            .iter()
            .map(|p| truss.position(p, truss.target()).to_vec())
            .collect(),
        poses: poses.iter().map(|p| p.iter().copied().collect()).collect(),
        extension,
        displacement,
        length_deviation,
        trends,
        m_max,
        m_max_sample,
        full,
        failures,
        instants,
        ellipses_projected: truss.dim() == 3,
        steps,
        halted_steps: controller.halts().len(),
        corners_reached: corner,
        completed,
        halts: controller.halts().to_vec(),
    })
}

/// A series and its summary from per-sample measures, the full robot's M at the same
/// samples and M_max.
fn measure_series(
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
