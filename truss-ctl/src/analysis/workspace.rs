//! The workspace analysis (SPEC §4, paper §IV-B/C): regions over all directions for the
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
//! **Reach, structurally monotone.** The program is solved in two passes per failure set: from
//! the nominal pose and the set's own sweep end pose, then from the best configurations of the
//! neighbouring directions and of every computed larger failure set in the same direction.
//! Finally each direction of set F takes the best certified configuration over every computed
//! set G ⊇ F: such a configuration has d_G = 0, so it is one the robot with failures F can hold
//! too. A failure can therefore never enlarge a reach region (the true reachable set has that
//! property; taking the maximum keeps our lower bound honest and gives it the same).
//!
//! **Determinism.** Every (failure set, direction) job is independent within a stage and
//! deterministic; jobs run in parallel with rayon and are collected in order, so the results
//! are bitwise identical whatever the thread count.

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use truss_model::Truss;

use super::polygon::area;
use super::reach::{reach_direction, DirectionReach, ReachConfig, ReachSource, ReachStart};
use super::sweep::{sweep_direction, BarrierMode, DirectionSweep, SweepConfig};
use super::AnalysisError;

/// Which failure sets to analyse besides the nominal robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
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
    fn singles(self) -> bool {
        self != FailureScope::None
    }
    fn cumulative(self) -> bool {
        matches!(self, FailureScope::Cumulative | FailureScope::All)
    }
}

/// Which workspace method(s) to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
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
    /// Reach settings (σ_min, vertical motion and solver are taken from `sweep`).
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
    fn sweep_with(&self, barrier: BarrierMode) -> SweepConfig {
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
            solver: self.sweep.solver.clone(),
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

impl RegionLike for SweepRegion {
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

impl RegionLike for ReachRegion {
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

fn labels(failed: &[usize]) -> Vec<usize> {
    failed.iter().map(|i| i + 1).collect()
}

/// Sweep every (set, direction) job in parallel, in order.
fn sweep_sets(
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
fn cumulative_sets(order: &[usize], max_size: usize) -> Vec<Vec<usize>> {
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

/// The program's starting points for failure set `failed` along direction `k`: the nominal
/// pose, the set's sweep end pose, and [`ReachConfig::random_starts`] random configurations
/// (roller displacements uniform in ±[`ReachConfig::random_scale`] m, failed rollers at 0,
/// realised from the nominal pose; a ChaCha8 stream seeded by the direction, so deterministic
/// and the same for every set).
fn first_starts(
    truss: &Truss,
    config: &ReachConfig,
    failed: &[usize],
    k: usize,
    sweep: &DirectionSweep,
) -> Vec<ReachStart> {
    let mut starts = vec![
        ReachStart {
            source: ReachSource::Nominal,
            rollers: DVector::zeros(truss.num_rollers()),
            pose: truss.nominal_pose().clone(),
        },
        ReachStart {
            source: ReachSource::Sweep,
            rollers: sweep.end_rollers.clone(),
            pose: sweep.end_pose.clone(),
        },
    ];
    // Seeded by the direction only: every failure set starts from the same random
    // configurations, restricted to d_F = 0.
    let mut rng = ChaCha8Rng::seed_from_u64(k as u64);
    for _ in 0..config.random_starts {
        let mut d = DVector::from_fn(truss.num_rollers(), |_, _| {
            rng.gen_range(-config.random_scale..=config.random_scale)
        });
        for &i in failed {
            d[i] = 0.0;
        }
        let lengths = truss.nominal_lengths() + truss.roller_matrix() * &d;
        if let Ok(pose) = truss.realise(&lengths, truss.nominal_pose()) {
            starts.push(ReachStart {
                source: ReachSource::Random,
                rollers: d,
                pose,
            });
        }
    }
    starts
}

fn start_of(d: &DirectionReach, source: ReachSource) -> Option<ReachStart> {
    d.best.as_ref().map(|c| ReachStart {
        source,
        rollers: c.rollers.clone(),
        pose: c.pose.clone(),
    })
}

/// Run the program for every (set, direction) job with the starts `starts(s, k)`.
fn reach_jobs(
    truss: &Truss,
    config: &ReachConfig,
    sweep: &SweepConfig,
    sets: &[Vec<usize>],
    starts: &(dyn Fn(usize, usize) -> Vec<ReachStart> + Sync),
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<Vec<DirectionReach>>, AnalysisError> {
    let n = sweep.directions;
    let jobs: Vec<(usize, usize)> = (0..sets.len())
        .flat_map(|s| (0..n).map(move |k| (s, k)))
        .collect();
    let results: Vec<Result<DirectionReach, AnalysisError>> = jobs
        .par_iter()
        .map(|&(s, k)| {
            let angle = 360.0 * k as f64 / n as f64;
            let r = reach_direction(
                truss,
                config,
                &sets[s],
                angle,
                sweep.direction(k),
                &starts(s, k),
            );
            progress();
            r
        })
        .collect();
    let mut results = results.into_iter();
    let mut out = Vec::with_capacity(sets.len());
    for _ in sets {
        out.push(results.by_ref().take(n).collect::<Result<Vec<_>, _>>()?);
    }
    Ok(out)
}

/// Keep the better of two results for one direction (the larger certified distance; the
/// first on ties), merging the record of runs.
fn better(mut a: DirectionReach, b: DirectionReach) -> DirectionReach {
    if b.reach > a.reach {
        let mut b = b;
        let mut runs = a.runs;
        runs.extend(b.runs);
        b.runs = runs;
        b
    } else {
        a.runs.extend(b.runs);
        a
    }
}

/// The program for `sets` (0-based), seeded by the sweeps `seeds` (one region per set, same
/// order) and by `prior`, results already computed for other sets (each with its set).
///
/// Pass 1, every (set, direction) job in parallel: from the nominal pose, the set's sweep end
/// pose and the best configuration of every prior set G ⊇ F in the same direction. Then, per
/// set (sets in parallel), laps of continuation in the direction angle: forward k = 0 … N−1
/// from the best configuration of direction k − 1, backward from that of k + 1 (each lap
/// sees the updates of the lap so far), until a lap improves no direction by more than 1 µm
/// or [`ReachConfig::laps`] laps ran. Returns the best result per set and direction.
fn reach_sets(
    truss: &Truss,
    config: &ReachConfig,
    sweep: &SweepConfig,
    sets: &[Vec<usize>],
    seeds: &[SweepRegion],
    prior: &[(Vec<usize>, Vec<DirectionReach>)],
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<Vec<DirectionReach>>, AnalysisError> {
    let pass1 = reach_jobs(
        truss,
        config,
        sweep,
        sets,
        &|s, k| {
            let mut starts = first_starts(truss, config, &sets[s], k, &seeds[s].directions[k]);
            for (g, results) in prior {
                if sets[s].iter().all(|i| g.contains(i)) {
                    let source = ReachSource::Superset { rollers: labels(g) };
                    starts.extend(start_of(&results[k], source));
                }
            }
            starts
        },
        progress,
    )?;
    pass1
        .into_par_iter()
        .zip(sets.par_iter())
        .map(|(best, set)| laps(truss, config, sweep, set, best, progress))
        .collect()
}

/// Continuation laps around the circle of directions for one set (see [`reach_sets`]).
fn laps(
    truss: &Truss,
    config: &ReachConfig,
    sweep: &SweepConfig,
    set: &[usize],
    mut best: Vec<DirectionReach>,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<DirectionReach>, AnalysisError> {
    let n = best.len();
    for lap in 0..config.laps {
        let forward = lap % 2 == 0;
        let mut improved = false;
        for step in 0..n {
            let (k, from) = if forward {
                (step, (step + n - 1) % n)
            } else {
                (n - 1 - step, (2 * n - step) % n)
            };
            let Some(start) = start_of(&best[from], ReachSource::Neighbour) else {
                progress();
                continue;
            };
            let angle = 360.0 * k as f64 / n as f64;
            let r = reach_direction(truss, config, set, angle, sweep.direction(k), &[start])?;
            progress();
            if r.reach > best[k].reach + 1e-6 {
                improved = true;
            }
            let current = std::mem::replace(&mut best[k], r.clone());
            best[k] = better(current, r);
        }
        if !improved {
            break;
        }
    }
    Ok(best)
}

/// The monotone maximum: each direction of set F takes the best certified configuration
/// over every set G ⊇ F (one F can hold too, as d_G = 0 implies d_F = 0).
fn monotone_max(sets: &[Vec<usize>], merged: &[Vec<DirectionReach>]) -> Vec<Vec<DirectionReach>> {
    let mut finals = merged.to_vec();
    for s in 0..sets.len() {
        let supersets =
            (0..sets.len()).filter(|&g| g != s && sets[s].iter().all(|i| sets[g].contains(i)));
        for g in supersets {
            for k in 0..merged[g].len() {
                let cand = &merged[g][k];
                if cand.reach > finals[s][k].reach {
                    let mut d = cand.clone();
                    d.source = ReachSource::Superset {
                        rollers: labels(&sets[g]),
                    };
                    d.runs = std::mem::take(&mut finals[s][k].runs);
                    finals[s][k] = d;
                }
            }
        }
    }
    finals
}

fn reach_region(set: &[usize], directions: Vec<DirectionReach>) -> ReachRegion {
    let boundary: Vec<(f64, f64)> = directions.iter().map(|d| d.end).collect();
    ReachRegion {
        rollers: labels(set),
        area_m2: area(&boundary),
        directions,
    }
}

/// The reach method for every failure set of the scope; `sweeps` are the primary-barrier
/// sweep regions of the same sets (nominal, singles, cumulative), used as starts.
fn reach_method(
    truss: &Truss,
    config: &WorkspaceConfig,
    sweeps: &MethodResult<SweepRegion>,
    progress: &(dyn Fn() + Sync),
) -> Result<MethodResult<ReachRegion>, AnalysisError> {
    let reach = config.reach_config();
    let sweep = config.sweep_with(config.primary_barrier());
    let m = truss.num_rollers();
    let mut sets = vec![Vec::new()];
    let mut seeds = vec![sweeps.nominal.clone()];
    if config.failures.singles() {
        sets.extend((0..m).map(|i| vec![i]));
        seeds.extend(sweeps.single.iter().cloned());
    }
    // Stage A: the singles, then the nominal robot seeded with their configurations.
    let mut merged = reach_sets(
        truss,
        &reach,
        &sweep,
        &sets[1..],
        &seeds[1..],
        &[],
        progress,
    )?;
    let prior: Vec<(Vec<usize>, Vec<DirectionReach>)> = sets[1..]
        .iter()
        .cloned()
        .zip(merged.iter().cloned())
        .collect();
    let nominal = reach_sets(
        truss,
        &reach,
        &sweep,
        &sets[..1],
        &seeds[..1],
        &prior,
        progress,
    )?;
    merged.splice(0..0, nominal);
    let single_areas: Vec<f64> = monotone_max(&sets, &merged)
        .iter()
        .skip(1)
        .map(|d| area(&d.iter().map(|x| x.end).collect::<Vec<_>>()))
        .collect();
    let order = impact_ranking(&single_areas);
    // Stage B: the cumulative sets in that order; then the maximum over every set.
    if config.failures.cumulative() {
        let cumulative = cumulative_sets(&order, m.saturating_sub(truss.dim()));
        let cum_seeds = sweep_sets(truss, &sweep, &cumulative, progress)?;
        merged.extend(reach_sets(
            truss,
            &reach,
            &sweep,
            &cumulative,
            &cum_seeds,
            &[],
            progress,
        )?);
        sets.extend(cumulative);
    }
    let finals = monotone_max(&sets, &merged);
    let mut regions = finals
        .into_iter()
        .zip(sets.iter())
        .map(|(d, s)| reach_region(s, d));
    let nominal = regions
        .next()
        .ok_or(AnalysisError::config("directions", "no region"))?;
    let single: Vec<ReachRegion> = regions
        .by_ref()
        .take(if config.failures.singles() { m } else { 0 })
        .collect();
    let cumulative: Vec<ReachRegion> = regions.collect();
    let final_order = impact_ranking(&single.iter().map(|r| r.area_m2).collect::<Vec<_>>());
    Ok(MethodResult {
        nominal,
        single,
        ranking: labels(&final_order),
        cumulative_order: if config.failures.cumulative() {
            labels(&order)
        } else {
            Vec::new()
        },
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
            dtcbf_stop: a.stop.name().to_string(),
            threshold_stop: b.stop.name().to_string(),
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
        _ => (1 + laps) * (1 + singles + cumulative) + cumulative,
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
        _ => Some(reach_method(truss, config, &sweeps, progress)?),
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
