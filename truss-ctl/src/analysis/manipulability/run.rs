//! The study: follow the square path in the controller's model, measure every sample,
//! normalise, pick the ellipse instants and correlate with the robot's extension.

use nalgebra::DVector;
use truss_model::Truss;

use super::config::{ManipulabilityConfig, ManipulabilityError};
use super::measures::{
    degraded_task_jacobian, ellipse_matrix, measure_series, pearson, pose_measures, MeasureSeries,
    Measures, PoseMeasures,
};
use super::result::{EllipseInstant, EllipseRecord, ManipulabilityResult, Trends};
use crate::control::controller::{Controller, HaltRecord};
use crate::control::path::SquarePath;

/// Follow the square path in the controller's model with backend `solver` and measure the
/// manipulability of the full robot and of each single failure at every sample.
///
/// Phases: check the settings, follow the path (`follow_square`), normalise by the full
/// robot's largest manipulability (`normalised_series`), the ellipses at four instants
/// (`ellipse_instants`), the distances the trends correlate with (`distances`).
///
/// Errors: bad settings, unknown backend, a pose where J does not exist, predicted lengths
/// with no realisation, or a full robot with zero manipulability all along.
pub fn run_manipulability(
    truss: &Truss,
    config: &ManipulabilityConfig,
    solver: &str,
) -> Result<ManipulabilityResult, ManipulabilityError> {
    validate(config)?;
    let path = follow_square(truss, config, solver)?;
    let series = normalised_series(truss, &path.samples)?;
    let instants = ellipse_instants(truss, &path, &series, config.controller.dt)?;
    let distances = distances(truss, &path.poses)?;
    let full = &series.full;
    let trends = Trends {
        manipulability_vs_extension: pearson(&full.manipulability, &distances.extension),
        condition_vs_extension: pearson(&full.condition_number, &distances.extension),
        condition_vs_displacement: pearson(&full.condition_number, &distances.displacement),
        condition_vs_length_deviation: pearson(&full.condition_number, &distances.length_deviation),
    };
    let dt = config.controller.dt;
    let poses = &path.poses;
    Ok(ManipulabilityResult {
        truss: truss.name().to_string(),
        dim: truss.dim(),
        dt,
        time: (0..path.samples.len()).map(|k| k as f64 * dt).collect(),
        target: poses
            .iter()
            .map(|p| truss.position(p, truss.target()).to_vec())
            .collect(),
        poses: poses.iter().map(|p| p.iter().copied().collect()).collect(),
        extension: distances.extension,
        displacement: distances.displacement,
        length_deviation: distances.length_deviation,
        trends,
        m_max: series.m_max,
        m_max_sample: series.m_max_sample,
        full: series.full,
        failures: series.failures,
        instants,
        ellipses_projected: truss.dim() == 3,
        steps: path.steps,
        halted_steps: path.halts.len(),
        corners_reached: path.corners_reached,
        completed: path.completed,
        halts: path.halts,
    })
}

fn validate(config: &ManipulabilityConfig) -> Result<(), ManipulabilityError> {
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
    Ok(())
}

/// The trajectory along the square and the measures at every sample.
struct SquareRun {
    /// The start pose, then the pose after every period.
    poses: Vec<DVector<f64>>,
    /// The measures at every pose.
    samples: Vec<PoseMeasures>,
    /// Sample of the first arrival at each corner reached.
    corner_samples: Vec<usize>,
    corners_reached: usize,
    completed: bool,
    steps: usize,
    halts: Vec<HaltRecord>,
}

/// Follow the square (corners in turn, each within the tolerance) in the controller's model:
/// x ← realise(L(x) + Δt R(x) ẋ*) every period the controller does not halt, until the
/// square is closed, the step cap, or too many consecutive halts.
fn follow_square(
    truss: &Truss,
    config: &ManipulabilityConfig,
    solver: &str,
) -> Result<SquareRun, ManipulabilityError> {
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
    Ok(SquareRun {
        poses,
        samples,
        corner_samples,
        corners_reached: corner,
        completed: corner == square.corners.len(),
        steps,
        halts: controller.halts().to_vec(),
    })
}

/// The series of the full robot and of each failed roller, normalised by M_max.
struct NormalisedSeries {
    m_max: f64,
    m_max_sample: usize,
    full: MeasureSeries,
    failures: Vec<MeasureSeries>,
}

/// M_max, the full robot's largest manipulability over the samples (the first sample
/// attaining it), and every series divided by it. Error: M_max zero or not finite.
fn normalised_series(
    truss: &Truss,
    samples: &[PoseMeasures],
) -> Result<NormalisedSeries, ManipulabilityError> {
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
    Ok(NormalisedSeries {
        m_max,
        m_max_sample,
        full: series("all rollers".into(), None, &|s| s.full),
        failures: (0..truss.num_rollers())
            .map(|i| series(Truss::roller_label(i), Some(i), &|s| s.failed[i]))
            .collect(),
    })
}

const CORNER_NAMES: [&str; 4] = ["lower left", "lower right", "upper right", "upper left"];

/// The ellipses of the full robot and of each failed roller at four instants: the first
/// arrival at each of the square's four corners, or four evenly spaced samples if the path
/// did not reach them.
fn ellipse_instants(
    truss: &Truss,
    path: &SquareRun,
    series: &NormalisedSeries,
    dt: f64,
) -> Result<Vec<EllipseInstant>, ManipulabilityError> {
    let chosen: Vec<(usize, String)> = if path.corner_samples.len() >= 4 {
        path.corner_samples
            .iter()
            .take(4)
            .enumerate()
            .map(|(k, &s)| (s, format!("corner {} ({})", k + 1, CORNER_NAMES[k])))
            .collect()
    } else {
        let last = path.samples.len() - 1;
        (0..4)
            .map(|k| {
                let s = (k * last + 1) / 3;
                (s, format!("sample {s}"))
            })
            .collect()
    };
    let mut instants = Vec::with_capacity(chosen.len());
    for (sample, label) in chosen {
        let pose = &path.poses[sample];
        let jacobian = truss.jacobian(pose)?.matrix;
        let jt = truss.task_jacobian(&jacobian);
        let mut ellipses = vec![EllipseRecord {
            label: series.full.label.clone(),
            matrix: ellipse_matrix(&jt),
        }];
        for f in &series.failures {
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
            target: truss.target_position(pose).iter().copied().collect(),
            task_jacobian: jt.row_iter().map(|r| r.iter().copied().collect()).collect(),
            ellipses,
        });
    }
    Ok(instants)
}

/// How far the robot is from home at every sample.
struct Distances {
    extension: Vec<f64>,
    displacement: Vec<f64>,
    length_deviation: Vec<f64>,
}

/// At every pose: the target's distance from the centroid of the fixed vertices
/// (extension), from its start (displacement), and ‖L(x) − L₀‖ (length deviation).
fn distances(truss: &Truss, poses: &[DVector<f64>]) -> Result<Distances, ManipulabilityError> {
    let base = base_centroid(truss);
    let start = truss.target_position(truss.nominal_pose());
    let mut d = Distances {
        extension: Vec::with_capacity(poses.len()),
        displacement: Vec::with_capacity(poses.len()),
        length_deviation: Vec::with_capacity(poses.len()),
    };
    for p in poses {
        let target = truss.target_position(p);
        d.extension.push((&target - &base).norm());
        d.displacement.push((&target - &start).norm());
        d.length_deviation
            .push((truss.edge_lengths(p)? - truss.nominal_lengths()).norm());
    }
    Ok(d)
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
