//! Sweep regions: every direction of one failure set, many sets in parallel.

use rayon::prelude::*;
use serde::Serialize;
use truss_model::Truss;

use super::config::{BarrierMode, SweepConfig};
use super::direction::{sweep_direction, DirectionSweep};
use crate::analysis::error::AnalysisError;
use crate::analysis::polygon::area;
use crate::analysis::regions::{labels, region_like};

/// A sweep region: one failure set, one barrier, every direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepRegion {
    /// Failed rollers, 1-based labels.
    pub rollers: Vec<usize>,
    /// The rigidity guard.
    pub barrier: BarrierMode,
    /// Area (m²).
    pub area_m2: f64,
    /// Per direction, in direction order.
    pub directions: Vec<DirectionSweep>,
}

region_like!(SweepRegion);

/// Sweep every (set, direction) job in parallel and collect them in order, one region per
/// set (0-based indices); `progress` is called once per finished job.
pub(crate) fn sweep_sets(
    truss: &Truss,
    config: &SweepConfig,
    sets: &[Vec<usize>],
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<SweepRegion>, AnalysisError> {
    let n = config.directions;
    let jobs: Vec<(usize, usize)> = (0..sets.len())
        .flat_map(|s| (0..n).map(move |k| (s, k)))
        .collect();
    let results: Vec<Result<DirectionSweep, AnalysisError>> = jobs
        .par_iter()
        .map(|&(s, k)| {
            let r = sweep_direction(truss, config, &sets[s], k);
            progress();
            r
        })
        .collect();
    let mut results = results.into_iter();
    let mut regions = Vec::with_capacity(sets.len());
    for set in sets {
        let directions = results.by_ref().take(n).collect::<Result<Vec<_>, _>>()?;
        let boundary: Vec<(f64, f64)> = directions.iter().map(|d| d.end).collect();
        regions.push(SweepRegion {
            rollers: labels(set),
            barrier: config.barrier,
            area_m2: area(&boundary),
            directions,
        });
    }
    Ok(regions)
}
