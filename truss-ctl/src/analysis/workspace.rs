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
//! **One named failure set.** With [`WorkspaceConfig::broken`] (`truss workspace --broken
//! 1,4`) the analysed sets are the nominal robot and exactly that set, whatever
//! [`WorkspaceConfig::failures`] says: no single failures, ranking or cumulative sets. Its
//! sweep region is the same as in any other run (every (set, direction) sweep is
//! independent); its reach region is searched from the nominal robot's configurations
//! (stage 2 below, as for a single failure) and exchanges with the nominal robot only, so
//! it can differ from the same set's region in a run that also computes its subsets.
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

use serde::{Deserialize, Serialize};
use truss_model::Truss;

use super::error::AnalysisError;
use super::reach::{reach_method, ReachConfig, ReachRegion};
use super::regions::{
    cumulative_sets, failure_set, impact_ranking, labels, FailureScope, MethodResult,
};
use super::sweep::{sweep_sets, BarrierMode, SweepConfig, SweepRegion};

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
    /// Failure sets. Default single. Ignored when `broken` is given.
    pub failures: FailureScope,
    /// One failure set to analyse, by 1-based roller labels (e.g. `[1, 4]` for R1+R4):
    /// when given, the analysed sets are the nominal robot and exactly this one (no single
    /// failures, no ranking, no cumulative sets; results in [`MethodResult::broken`]).
    /// Default none.
    pub broken: Option<Vec<usize>>,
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
            broken: None,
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

    /// The scope in force: `failures`, or none besides the named set when `broken` is given.
    pub fn scope(&self) -> FailureScope {
        if self.broken.is_some() {
            FailureScope::None
        } else {
            self.failures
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
            clearance: self.sweep.clearance,
            ..self.reach.clone()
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

/// The radial-sweep method for every failure set the scope asks for, and for the named set
/// `broken` (0-based) when there is one.
fn sweep_method(
    truss: &Truss,
    config: &SweepConfig,
    scope: FailureScope,
    broken: Option<&[usize]>,
    progress: &(dyn Fn() + Sync),
) -> Result<MethodResult<SweepRegion>, AnalysisError> {
    let m = truss.num_rollers();
    let mut sets = vec![Vec::new()];
    if scope.singles() {
        sets.extend((0..m).map(|i| vec![i]));
    }
    sets.extend(broken.map(<[usize]>::to_vec));
    let mut regions = sweep_sets(truss, config, &sets, progress)?;
    let broken = broken.and_then(|_| regions.pop());
    let mut regions = regions.into_iter();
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
        broken,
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
    let scope = config.scope();
    let singles = if scope.singles() { m } else { 0 };
    let cumulative = if scope.cumulative() {
        (m.saturating_sub(truss.dim() as u64)).saturating_sub(1)
    } else {
        0
    };
    let named = u64::from(config.broken.is_some());
    let sets = 1 + singles + cumulative + named;
    let comparison = u64::from(config.barriers == BarrierChoice::Both);
    let laps = config.reach.laps as u64;
    let reach = match config.method {
        Method::Sweep => 0,
        _ => (1 + laps) * (1 + config.reach.rounds as u64) * sets + cumulative,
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
    let broken = match &config.broken {
        Some(labels) => Some(failure_set(labels, truss.num_rollers())?),
        None => None,
    };
    let primary = config.primary_barrier();
    let sweep_config = config.sweep_with(primary);
    let sweeps = sweep_method(
        truss,
        &sweep_config,
        config.scope(),
        broken.as_deref(),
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
        _ => Some(reach_method(
            truss,
            &reach_config,
            &sweep_config,
            config.scope(),
            &sweeps,
            progress,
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
