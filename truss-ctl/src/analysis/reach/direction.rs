//! The reachability program along one direction from given starts: three stages per start,
//! each result certified (see [`crate::analysis::reach`]).

use nalgebra::DVector;
use solvers::truss_opt::{SolverSettings, Status};
use truss_model::Truss;

use super::certify::certify;
use super::program::Setup;
use super::types::{Certified, DirectionReach, ReachConfig, ReachRun, ReachSource, ReachStart};
use crate::analysis::error::AnalysisError;

/// The program along direction `u` (unit, planar) with angle `angle_deg`, for failure set
/// `failed` (0-based), from each start. Deterministic. `Err` only for a setup failure.
pub fn reach_direction(
    truss: &Truss,
    config: &ReachConfig,
    failed: &[usize],
    angle_deg: f64,
    u: (f64, f64),
    starts: &[ReachStart],
) -> Result<DirectionReach, AnalysisError> {
    let setup = Setup::new(truss, config, failed, u);
    let settings = SolverSettings {
        max_iter: config.max_iter,
        ..SolverSettings::default()
    };
    let mut solver = solvers::backend_with(&config.solver, settings)?;
    let mut runs = Vec::with_capacity(starts.len());
    let mut best: Option<(Certified, ReachSource)> = None;
    let n = truss.num_coords();
    for start in starts {
        // Stage 0: the feasible point nearest the start; stage 1: maximise t from the start;
        // stage 2: the feasible point nearest the stage-1 result.
        let mut from = start.pose.clone();
        for (stage, polish) in [(0, true), (1, false), (2, true)] {
            if stage == 1 {
                from = start.pose.clone();
            }
            let program = setup.program(&from, polish)?;
            let z0 = DVector::zeros(n + 1);
            let (status, iterations, x) = match solver.solve_generic(&program, &z0) {
                Ok((raw, _)) => (raw.status, raw.iterations, &from + raw.z.rows(0, n)),
                Err(e) => {
                    runs.push(ReachRun {
                        source: start.source.clone(),
                        polish,
                        status: Status::NumericalFailure.to_string(),
                        iterations: 0,
                        reach: None,
                        rejected: Some(e.to_string()),
                    });
                    break;
                }
            };
            let certified = certify(&setup, start, &x);
            runs.push(ReachRun {
                source: start.source.clone(),
                polish,
                status: status.to_string(),
                iterations,
                reach: certified.as_ref().ok().map(|c| c.reach),
                rejected: certified.as_ref().err().cloned(),
            });
            if let Ok(c) = certified {
                if !best.as_ref().is_some_and(|(b, _)| c.reach <= b.reach) {
                    best = Some((c, start.source.clone()));
                }
            }
            from = x;
        }
    }
    let p0 = truss.target_position(truss.nominal_pose());
    Ok(match best {
        Some((c, source)) if c.reach > 0.0 => DirectionReach {
            angle_deg,
            reach: c.reach,
            end: c.end,
            source,
            sigma: c.sigma,
            segment_feasible: c.segment_feasible,
            runs,
            best: Some(c),
        },
        _ => DirectionReach {
            angle_deg,
            reach: 0.0,
            end: (p0[0], p0[1]),
            source: ReachSource::None,
            sigma: truss.sigma_crit(truss.nominal_pose())?,
            segment_feasible: true,
            runs,
            best: None,
        },
    })
}
