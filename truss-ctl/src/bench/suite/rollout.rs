//! Closed-loop rollouts, "failure in series": every backend drives the simulated plant
//! along the square path and along radial pushes while rollers fail mid-run.
//!
//! - **Square path**: closed loop (forward-kinematics estimate from the encoders), the
//!   controller not told of the failures: the online detector finds them and enters them
//!   into A_broken (`truss track --detect`). Scenarios: no failure, R1 failing at 10 s, R1
//!   at 10 s then R4 at 40 s.
//! - **Radial pushes**: towards a goal 1 m away in evenly spaced x–y directions for 20
//!   periods, R1 failing at 2.5 s; the controller knows the failure (failure-aware, as
//!   `truss track --broken`).
//!
//! Per backend: completed square runs, halted periods, RMSE of the completed runs, and
//! barrier violations on the plant (true σ_crit below σ_min: square runs whose minimum
//! fell below, radial periods that ended below).

use nalgebra::DVector;
use serde::Serialize;

use super::SuiteError;
use crate::control::detector::DetectorConfig;
use crate::control::plant::{SimulatedPlantConfig, TimedFailure};
use crate::control::tracking::{run_radial, run_track, TrackConfig};

/// What the rollouts run.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutOptions {
    /// Trusses. Default testbed-2d and octahedron-3d.
    pub trusses: Vec<String>,
    /// Square-path scenarios: the failures (0-based roller, time s) of each.
    pub square_failures: Vec<Vec<(usize, f64)>>,
    /// Radial push directions per truss. Default 4.
    pub radial_directions: usize,
    /// Periods of each radial push. Default 20.
    pub radial_steps: usize,
    /// Failures of the radial pushes (0-based roller, time s).
    pub radial_failures: Vec<(usize, f64)>,
    /// Period cap of a square-path run. Default 600.
    pub max_steps: usize,
}

impl Default for RolloutOptions {
    fn default() -> Self {
        Self {
            trusses: vec!["testbed-2d".into(), "octahedron-3d".into()],
            square_failures: vec![Vec::new(), vec![(0, 10.0)], vec![(0, 10.0), (3, 40.0)]],
            radial_directions: 4,
            radial_steps: 20,
            radial_failures: vec![(0, 2.5)],
            max_steps: 600,
        }
    }
}

/// One backend's rollouts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RolloutSummary {
    /// Backend.
    pub solver: String,
    /// Square-path runs.
    pub square_runs: usize,
    /// Of them, completed.
    pub completed_runs: usize,
    /// Halted periods over the square runs.
    pub square_halted_steps: usize,
    /// Mean RMSE over the completed square runs (mm).
    pub rmse_mm: Option<f64>,
    /// Square runs whose true σ_crit fell below σ_min.
    pub square_barrier_violations: usize,
    /// Radial pushes.
    pub radial_runs: usize,
    /// Halted periods over the radial pushes.
    pub radial_halted_steps: usize,
    /// Radial periods that ended with true σ_crit below σ_min.
    pub radial_barrier_violations: usize,
    /// Smallest true σ_crit over every rollout.
    pub sigma_min_seen: f64,
}

fn timed(failures: &[(usize, f64)]) -> Vec<TimedFailure> {
    failures
        .iter()
        .map(|&(roller, time)| TimedFailure { roller, time })
        .collect()
}

/// Run the rollouts of every backend in `solvers`.
pub fn run_rollouts(
    solvers: &[String],
    options: &RolloutOptions,
) -> Result<Vec<RolloutSummary>, SuiteError> {
    let mut out = Vec::with_capacity(solvers.len());
    let trusses = options
        .trusses
        .iter()
        .map(|n| truss_model::named(n))
        .collect::<Result<Vec<_>, _>>()?;
    for solver in solvers {
        let mut s = RolloutSummary {
            solver: solver.clone(),
            square_runs: 0,
            completed_runs: 0,
            square_halted_steps: 0,
            rmse_mm: None,
            square_barrier_violations: 0,
            radial_runs: 0,
            radial_halted_steps: 0,
            radial_barrier_violations: 0,
            sigma_min_seen: f64::INFINITY,
        };
        let mut rmse = Vec::new();
        for truss in &trusses {
            let valid = |f: &[(usize, f64)]| f.iter().all(|&(r, _)| r < truss.num_rollers());
            for failures in options.square_failures.iter().filter(|f| valid(f)) {
                let config = TrackConfig {
                    failure_aware: false,
                    detector: Some(DetectorConfig::default()),
                    plant: SimulatedPlantConfig {
                        failures_at: timed(failures),
                        ..SimulatedPlantConfig::default()
                    },
                    max_steps: options.max_steps,
                    ..TrackConfig::default()
                };
                let r = run_track(truss, &config, solver)?;
                s.square_runs += 1;
                s.square_halted_steps += r.halted_steps;
                if r.completed {
                    s.completed_runs += 1;
                    if r.rmse_mm.is_finite() {
                        rmse.push(r.rmse_mm);
                    }
                }
                if r.barrier_min < config.controller.sigma_min {
                    s.square_barrier_violations += 1;
                }
                s.sigma_min_seen = s.sigma_min_seen.min(r.barrier_min);
            }
            if !valid(&options.radial_failures) {
                continue;
            }
            for j in 0..options.radial_directions {
                let angle =
                    std::f64::consts::TAU * (j as f64 + 0.5) / options.radial_directions as f64;
                let mut dir = DVector::zeros(truss.dim());
                dir[0] = angle.cos();
                dir[1] = angle.sin();
                let config = TrackConfig {
                    failure_aware: true,
                    plant: SimulatedPlantConfig {
                        failures_at: timed(&options.radial_failures),
                        ..SimulatedPlantConfig::default()
                    },
                    ..TrackConfig::default()
                };
                let r = run_radial(truss, &config, solver, &dir, 1.0, options.radial_steps)?;
                s.radial_runs += 1;
                s.radial_halted_steps += r.halted_steps;
                s.radial_barrier_violations += r
                    .sigma
                    .iter()
                    .filter(|&&v| v < config.controller.sigma_min)
                    .count();
                s.sigma_min_seen = s.sigma_min_seen.min(r.barrier_min);
            }
        }
        s.rmse_mm = (!rmse.is_empty()).then(|| rmse.iter().sum::<f64>() / rmse.len() as f64);
        out.push(s);
    }
    Ok(out)
}
