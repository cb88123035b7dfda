//! The workspace analysis (docs/conventions.md §4, paper §IV-B/C): regions over all directions for the
//! nominal robot, every single roller failure and cumulative failure sets in impact order,
//! by the radial sweep and by the reachability program, and the DTCBF against the fixed
//! threshold.
//!
//! **Regions.** A region is the polygon of the end points of its directions, in direction
//! order; its area is the shoelace area (m²). The preserved percentage of a failure set is
//! 100 · area / nominal area, by the same method.
//!
//! **Ranking.** Rollers ordered by the area left when each fails alone, largest first: least
//! to most severe (the paper's order for its hardware is 4, 3, 1, 5, 6, 2). Ties keep label
//! order. Cumulative sets fail the rollers in that order, one more each time, up to m − D
//! failed (fewer than D working rollers cannot move the target along a direction).
//!
//! **Reach: starts, exchange, and a structurally monotone maximum.** The program
//! ([`super::reach`]) is local, so it is run from many certified starting configurations:
//!
//! 1. the nominal robot: pass 1 (every direction in parallel) from the nominal pose, the
//!    sweep's end pose and random configurations; then laps of continuation in the
//!    direction angle, each direction restarted from its neighbour's best configuration;
//! 2. each single failure {i}: the same, plus the nominal robot's best configuration of the
//!    same direction projected onto d_i = 0 (the healthy robot's answer, restricted);
//! 3. with cumulative sets, the same for them, with projections from every smaller set and
//!    restarts from every larger one;
//! 4. rounds of exchange until nothing improves: every (set, direction) restarts from the
//!    best configuration of every other set in the same direction (a larger set's directly,
//!    a smaller set's projected), then laps.
//!
//! Finally each direction of set F takes the best certified configuration over every computed
//! set G ⊇ F: such a configuration has d_G = 0, so it is one the robot with failures F can hold
//! too. A failure can therefore never enlarge a reach region (the true reachable set has that
//! property; taking the maximum keeps our lower bound honest and gives it the same).
//!
//! **Determinism.** Every (failure set, direction) job is independent within a stage and
//! deterministic; jobs run in parallel with rayon and are collected in order, so the results
//! are bitwise identical whatever the thread count.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use truss_model::Truss;

use super::polygon::area;
use super::reach::{DirectionReach, ReachConfig};
use super::sweep::{sweep_direction, BarrierMode, DirectionSweep, SweepConfig};
use super::AnalysisError;

/// Which failure sets to analyse besides the nominal robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum FailureScope {
    /// The nominal robot only.
    None,
    /// Every single roller failure (default).
    #[default]
    Single,
    /// Single failures (they give the ranking) and the cumulative sets in impact order.
    Cumulative,
    /// Every set the analysis defines: the same as cumulative.
    All,
}

impl FailureScope {
    pub(super) fn singles(self) -> bool {
        self != FailureScope::None
    }
    pub(super) fn cumulative(self) -> bool {
        matches!(self, FailureScope::Cumulative | FailureScope::All)
    }
}

/// Which workspace method(s) to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper's radial sweep.
    Sweep,
    /// The reachability program.
    Reach,
    /// Both, side by side (default).
    #[default]
    Both,
}

/// Which rigidity guard(s) the sweep uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum BarrierChoice {
    /// DTCBF for every region.
    Dtcbf,
    /// Fixed threshold for every region.
    Threshold,
    /// DTCBF for every region, plus the nominal robot with the threshold for the comparison
    /// (default).
    #[default]
    Both,
}

/// Settings of [`analyse`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkspaceConfig {
    /// Sweep settings; its `barrier` is overridden by `barriers`.
    pub sweep: SweepConfig,
    /// Reach settings (σ_min, vertical motion, length bounds and maximum distance are taken
    /// from `sweep`).
    pub reach: ReachConfig,
    /// Rigidity guard(s). Default both.
    pub barriers: BarrierChoice,
    /// Method(s). Default both.
    pub method: Method,
    /// Failure sets. Default single.
    pub failures: FailureScope,
    /// Direction index of the example σ_crit trajectory; `None`: the direction where the
    /// DTCBF sweep reaches farthest beyond the threshold sweep (or 0).
    pub example_direction: Option<usize>,
}

impl Default for WorkspaceConfig {
    fn default() -> Self {
        Self {
            sweep: SweepConfig::default(),
            reach: ReachConfig::default(),
            barriers: BarrierChoice::Both,
            method: Method::Both,
            failures: FailureScope::Single,
            example_direction: None,
        }
    }
}

impl WorkspaceConfig {
    /// The barrier of every region (the primary one).
    pub fn primary_barrier(&self) -> BarrierMode {
        match self.barriers {
            BarrierChoice::Threshold => BarrierMode::Threshold,
            _ => BarrierMode::Dtcbf,
        }
    }

    /// The sweep settings with barrier `barrier`.
    pub(super) fn sweep_with(&self, barrier: BarrierMode) -> SweepConfig {
        SweepConfig {
            barrier,
            ..self.sweep.clone()
        }
    }

    /// The reach settings in force (shared fields from the sweep).
    pub fn reach_config(&self) -> ReachConfig {
        ReachConfig {
            sigma_min: self.sweep.sigma_min,
            vertical: self.sweep.vertical,
            length_bounds: self.sweep.length_bounds,
            max_distance: self.sweep.max_distance,
            ..self.reach.clone()
        }
    }
}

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

/// A reach region: one failure set, every direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachRegion {
    /// Failed rollers, 1-based labels.
    pub rollers: Vec<usize>,
    /// Area (m²).
    pub area_m2: f64,
    /// Per direction, in direction order (after the monotone maximum).
    pub directions: Vec<DirectionReach>,
}

/// Something with end points per direction.
pub trait RegionLike {
    /// Failed rollers, 1-based.
    fn rollers(&self) -> &[usize];
    /// Area (m²).
    fn area_m2(&self) -> f64;
    /// End points (x, y) in direction order (m).
    fn boundary(&self) -> Vec<(f64, f64)>;
    /// Distances along the rays (m), in direction order.
    fn reaches(&self) -> Vec<f64>;
}

/// Both region types hold `rollers`, `area_m2` and `directions` with `end` and `reach`.
macro_rules! region_like {
    ($($region:ty),*) => {$(
        impl RegionLike for $region {
            fn rollers(&self) -> &[usize] {
                &self.rollers
            }
            fn area_m2(&self) -> f64 {
                self.area_m2
            }
            fn boundary(&self) -> Vec<(f64, f64)> {
                self.directions.iter().map(|d| d.end).collect()
            }
            fn reaches(&self) -> Vec<f64> {
                self.directions.iter().map(|d| d.reach).collect()
            }
        }
    )*};
}
region_like!(SweepRegion, ReachRegion);

/// The regions of one method: nominal, single failures, ranking, cumulative sets.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodResult<R> {
    /// The nominal robot.
    pub nominal: R,
    /// One region per roller failing alone, R1 first (empty without single failures).
    pub single: Vec<R>,
    /// Roller labels (1-based), least to most severe single failure.
    pub ranking: Vec<usize>,
    /// Cumulative sets in the order of `cumulative_order`: sizes 2 … m − D.
    pub cumulative: Vec<R>,
    /// The impact order used to build the cumulative sets (1-based).
    pub cumulative_order: Vec<usize>,
}

impl<R: RegionLike> MethodResult<R> {
    /// 100 · area / nominal area.
    pub fn preserved_pct(&self, region: &R) -> f64 {
        let a0 = self.nominal.area_m2();
        if a0 > 0.0 {
            100.0 * region.area_m2() / a0
        } else {
            f64::NAN
        }
    }
}

/// One direction where the DTCBF sweep stops sooner than the threshold sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoonerDirection {
    /// Direction angle (degrees).
    pub angle_deg: f64,
    /// DTCBF distance (m).
    pub dtcbf_reach: f64,
    /// Threshold distance (m).
    pub threshold_reach: f64,
    /// Why the DTCBF sweep stopped.
    pub dtcbf_stop: String,
    /// Why the threshold sweep stopped.
    pub threshold_stop: String,
}

/// The DTCBF against the fixed threshold, nominal robot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BarrierComparison {
    /// DTCBF region.
    pub dtcbf: SweepRegion,
    /// Threshold region.
    pub threshold: SweepRegion,
    /// dtcbf area / threshold area.
    pub ratio: f64,
    /// 100 · (ratio − 1).
    pub increase_pct: f64,
    /// Directions where the DTCBF stops sooner (by more than 1 mm), listed, not hidden.
    pub dtcbf_sooner: Vec<SoonerDirection>,
    /// Direction index of the example trajectory.
    pub example_direction: usize,
    /// Smallest σ_crit over every DTCBF direction (σ_min is the bound).
    pub dtcbf_sigma_min_seen: f64,
}

/// Everything [`analyse`] computed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkspaceAnalysis {
    /// Truss name.
    pub truss: String,
    /// Number of directions.
    pub directions: usize,
    /// The primary barrier (of every sweep region).
    pub barrier: BarrierMode,
    /// Sweep regions (when the method includes the sweep).
    pub sweep: Option<MethodResult<SweepRegion>>,
    /// Reach regions (when the method includes the reach program).
    pub reach: Option<MethodResult<ReachRegion>>,
    /// DTCBF against threshold (with `barriers = both`).
    pub comparison: Option<BarrierComparison>,
}

pub(super) fn labels(failed: &[usize]) -> Vec<usize> {
    failed.iter().map(|i| i + 1).collect()
}

/// Sweep every (set, direction) job in parallel, in order.
pub(super) fn sweep_sets(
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

/// Roller indices (0-based) ordered least to most severe by the areas of their single
/// failure regions (`areas[i]` for roller i): largest area first, ties in index order.
pub fn impact_ranking(areas: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..areas.len()).collect();
    order.sort_by(|&a, &b| areas[b].total_cmp(&areas[a]).then(a.cmp(&b)));
    order
}

/// Cumulative sets from an impact order (0-based): the first two, three, … up to `max_size`.
pub(super) fn cumulative_sets(order: &[usize], max_size: usize) -> Vec<Vec<usize>> {
    (2..=max_size.min(order.len()))
        .map(|k| {
            let mut s = order[..k].to_vec();
            s.sort_unstable();
            s
        })
        .collect()
}

/// The radial-sweep method for every failure set the scope asks for.
fn sweep_method(
    truss: &Truss,
    config: &SweepConfig,
    scope: FailureScope,
    progress: &(dyn Fn() + Sync),
) -> Result<MethodResult<SweepRegion>, AnalysisError> {
    let m = truss.num_rollers();
    let mut sets = vec![Vec::new()];
    if scope.singles() {
        sets.extend((0..m).map(|i| vec![i]));
    }
    let mut regions = sweep_sets(truss, config, &sets, progress)?.into_iter();
    let nominal = regions
        .next()
        .ok_or(AnalysisError::config("directions", "no region"))?;
    let single: Vec<SweepRegion> = regions.collect();
    let order = impact_ranking(&single.iter().map(|r| r.area_m2).collect::<Vec<_>>());
    let cumulative = if scope.cumulative() {
        let sets = cumulative_sets(&order, m.saturating_sub(truss.dim()));
        sweep_sets(truss, config, &sets, progress)?
    } else {
        Vec::new()
    };
    let ranking = labels(&order);
    Ok(MethodResult {
        nominal,
        single,
        cumulative_order: if scope.cumulative() {
            ranking.clone()
        } else {
            Vec::new()
        },
        ranking,
        cumulative,
    })
}

/// Compare the DTCBF and threshold sweeps of the nominal robot.
pub fn compare_barriers(
    dtcbf: SweepRegion,
    threshold: SweepRegion,
    example: Option<usize>,
) -> BarrierComparison {
    let ratio = if threshold.area_m2 > 0.0 {
        dtcbf.area_m2 / threshold.area_m2
    } else {
        f64::NAN
    };
    let dtcbf_sooner = dtcbf
        .directions
        .iter()
        .zip(&threshold.directions)
        .filter(|(a, b)| a.reach < b.reach - 1e-3)
        .map(|(a, b)| SoonerDirection {
            angle_deg: a.angle_deg,
            dtcbf_reach: a.reach,
            threshold_reach: b.reach,
            dtcbf_stop: a.stop.describe(),
            threshold_stop: b.stop.describe(),
        })
        .collect();
    let gains: Vec<f64> = dtcbf
        .directions
        .iter()
        .zip(&threshold.directions)
        .map(|(a, b)| a.reach - b.reach)
        .collect();
    let auto = (0..gains.len())
        .max_by(|&a, &b| gains[a].total_cmp(&gains[b]).then(b.cmp(&a)))
        .unwrap_or(0);
    let example_direction = example.filter(|&k| k < gains.len()).unwrap_or(auto);
    let dtcbf_sigma_min_seen = dtcbf
        .directions
        .iter()
        .map(|d| d.sigma_min_seen)
        .fold(f64::INFINITY, f64::min);
    BarrierComparison {
        ratio,
        increase_pct: 100.0 * (ratio - 1.0),
        dtcbf_sooner,
        example_direction,
        dtcbf_sigma_min_seen,
        dtcbf,
        threshold,
    }
}

/// Number of (set, direction) jobs [`analyse`] will run at most, for a progress bar (reach
/// laps stop early when they no longer improve).
pub fn job_count(truss: &Truss, config: &WorkspaceConfig) -> u64 {
    let n = config.sweep.directions as u64;
    let m = truss.num_rollers() as u64;
    let singles = if config.failures.singles() { m } else { 0 };
    let cumulative = if config.failures.cumulative() {
        (m.saturating_sub(truss.dim() as u64)).saturating_sub(1)
    } else {
        0
    };
    let sets = 1 + singles + cumulative;
    let comparison = u64::from(config.barriers == BarrierChoice::Both);
    let laps = config.reach.laps as u64;
    let reach = match config.method {
        Method::Sweep => 0,
        _ => {
            (1 + laps) * (1 + config.reach.rounds as u64) * (1 + singles + cumulative) + cumulative
        }
    };
    n * (sets + comparison + reach)
}

/// Run the workspace analysis; `progress` is called once per finished (set, direction) job.
pub fn analyse(
    truss: &Truss,
    config: &WorkspaceConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<WorkspaceAnalysis, AnalysisError> {
    config.sweep.validate()?;
    let reach_config = config.reach_config();
    if config.method != Method::Sweep {
        reach_config.validate()?;
    }
    let primary = config.primary_barrier();
    let sweeps = sweep_method(
        truss,
        &config.sweep_with(primary),
        config.failures,
        progress,
    )?;
    let comparison = if config.barriers == BarrierChoice::Both {
        let threshold = sweep_sets(
            truss,
            &config.sweep_with(BarrierMode::Threshold),
            &[Vec::new()],
            progress,
        )?
        .into_iter()
        .next()
        .ok_or(AnalysisError::config("directions", "no region"))?;
        Some(compare_barriers(
            sweeps.nominal.clone(),
            threshold,
            config.example_direction,
        ))
    } else {
        None
    };
    let reach = match config.method {
        Method::Sweep => None,
        _ => Some(super::reach_search::reach_method(
            truss, config, &sweeps, progress,
        )?),
    };
    Ok(WorkspaceAnalysis {
        truss: truss.name().to_string(),
        directions: config.sweep.directions,
        barrier: primary,
        sweep: (config.method != Method::Reach).then_some(sweeps),
        reach,
        comparison,
    })
}
