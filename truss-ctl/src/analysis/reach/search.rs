//! The search of the reachability program over failure sets and directions (see
//! [`crate::analysis::workspace`] for the stages): starting configurations, continuation laps in the
//! direction angle, exchange rounds between failure sets, and the monotone maximum.

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use truss_model::Truss;

use super::direction::reach_direction;
use super::types::{DirectionReach, ReachConfig, ReachRegion, ReachSource, ReachStart};
use crate::analysis::error::AnalysisError;
use crate::analysis::polygon::area;
use crate::analysis::regions::{
    cumulative_sets, impact_ranking, labels, FailureScope, MethodResult,
};
use crate::analysis::sweep::{sweep_sets, DirectionSweep, SweepConfig, SweepRegion};

/// The program's starting points for failure set `failed` along direction `k`: the nominal
/// pose, the set's sweep end pose, and [`ReachConfig::random_starts`] random configurations
/// (roller displacements uniform in ±[`ReachConfig::random_scale`] m, failed rollers at 0,
/// halved until they realise from the nominal pose; a ChaCha8 stream seeded by the
/// direction, so deterministic and the same for every set).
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
        // Halved until the tube lengths have a realisation (at most four times).
        for _ in 0..5 {
            if let Ok(pose) = truss.pose_at_rollers(&d) {
                starts.push(ReachStart {
                    source: ReachSource::Random,
                    rollers: d,
                    pose,
                });
                break;
            }
            d *= 0.5;
        }
    }
    starts
}

/// The best configuration of `d` as a start labelled `source` (`None` when none certified).
fn start_of(d: &DirectionReach, source: ReachSource) -> Option<ReachStart> {
    d.best.as_ref().map(|c| ReachStart {
        source,
        rollers: c.rollers.clone(),
        pose: c.pose.clone(),
    })
}

/// The best configuration of a smaller failure set projected onto this one: its roller
/// displacements with d_F set to 0, realised by continuation from its pose (the healthier
/// robot's configuration, restricted). `None` when there is none or it has no realisation.
fn projected_start(
    truss: &Truss,
    d: &DirectionReach,
    failed: &[usize],
    source: ReachSource,
) -> Option<ReachStart> {
    let best = d.best.as_ref()?;
    let mut rollers = best.rollers.clone();
    for &i in failed {
        rollers[i] = 0.0;
    }
    let lengths = truss.nominal_lengths() + truss.roller_matrix() * &rollers;
    let pose = truss.realise(&lengths, &best.pose).ok()?;
    Some(ReachStart {
        source,
        rollers,
        pose,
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
/// pose, random configurations, the best configuration of every prior set G ⊇ F in the same
/// direction, and that of every prior set G ⊂ F projected onto d_F = 0. Then, per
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
            let set = &sets[s];
            let mut starts = first_starts(truss, config, set, k, &seeds[s].directions[k]);
            for (g, results) in prior {
                if set.iter().all(|i| g.contains(i)) {
                    let source = ReachSource::Superset { rollers: labels(g) };
                    starts.extend(start_of(&results[k], source));
                } else if g.iter().all(|i| set.contains(i)) {
                    let source = ReachSource::Projected { rollers: labels(g) };
                    starts.extend(projected_start(truss, &results[k], set, source));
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

/// Rounds of exchange between the sets (at most [`ReachConfig::rounds`], until no direction
/// of any set improves by more than 1 µm): after the monotone maximum, every (set,
/// direction) job restarts from the best configuration of every other set in the same
/// direction — directly for a larger set, projected onto d_F = 0 for a smaller one — and
/// laps follow. Returns the monotone maximum of the last round.
fn refine(
    truss: &Truss,
    config: &ReachConfig,
    sweep: &SweepConfig,
    sets: &[Vec<usize>],
    mut best: Vec<Vec<DirectionReach>>,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<Vec<DirectionReach>>, AnalysisError> {
    for _ in 0..config.rounds {
        let current = monotone_max(sets, &best);
        let restarted = reach_jobs(
            truss,
            config,
            sweep,
            sets,
            &|s, k| {
                let set = &sets[s];
                let mut starts = Vec::new();
                for (g, other) in sets.iter().enumerate().filter(|&(g, _)| g != s) {
                    if set.iter().all(|i| other.contains(i)) {
                        let source = ReachSource::Superset {
                            rollers: labels(other),
                        };
                        starts.extend(start_of(&current[g][k], source));
                    } else if other.iter().all(|i| set.contains(i)) {
                        let source = ReachSource::Projected {
                            rollers: labels(other),
                        };
                        starts.extend(projected_start(truss, &current[g][k], set, source));
                    }
                }
                starts
            },
            progress,
        )?;
        let merged: Vec<Vec<DirectionReach>> = current
            .iter()
            .cloned()
            .zip(restarted)
            .map(|(a, b)| a.into_iter().zip(b).map(|(x, y)| better(x, y)).collect())
            .collect();
        let relapped: Vec<Vec<DirectionReach>> = merged
            .into_par_iter()
            .zip(sets.par_iter())
            .map(|(b, set)| laps(truss, config, sweep, set, b, progress))
            .collect::<Result<_, _>>()?;
        let improved = relapped
            .iter()
            .flatten()
            .zip(current.iter().flatten())
            .any(|(a, b)| a.reach > b.reach + 1e-6);
        best = relapped;
        if !improved {
            break;
        }
    }
    Ok(monotone_max(sets, &best))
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

/// Largest number of times the cumulative sets are recomputed because the exchange rounds
/// reordered the single failures (see [`reach_method`]).
const CUMULATIVE_PASSES: usize = 3;

/// Area of the polygon of the directions' end points (m²).
fn region_area(directions: &[DirectionReach]) -> f64 {
    area(&directions.iter().map(|d| d.end).collect::<Vec<_>>())
}

fn reach_region(set: &[usize], directions: Vec<DirectionReach>) -> ReachRegion {
    ReachRegion {
        rollers: labels(set),
        area_m2: region_area(&directions),
        directions,
    }
}

/// The reach method for every failure set of `scope`, and for the named set of
/// `sweeps.broken` when there is one; `sweeps` are the sweep regions of the same sets (the
/// primary barrier, `sweep`), used as starts.
pub(crate) fn reach_method(
    truss: &Truss,
    reach: &ReachConfig,
    sweep: &SweepConfig,
    scope: FailureScope,
    sweeps: &MethodResult<SweepRegion>,
    progress: &(dyn Fn() + Sync),
) -> Result<MethodResult<ReachRegion>, AnalysisError> {
    let m = truss.num_rollers();
    let mut sets = vec![Vec::new()];
    let mut seeds = vec![sweeps.nominal.clone()];
    if scope.singles() {
        sets.extend((0..m).map(|i| vec![i]));
        seeds.extend(sweeps.single.iter().cloned());
    }
    let singles_end = sets.len();
    // The named set is seeded like a single failure: from its sweep and the nominal robot.
    if let Some(broken) = &sweeps.broken {
        sets.push(broken.rollers.iter().map(|l| l - 1).collect());
        seeds.push(broken.clone());
    }
    // Stage A: the nominal robot, then the singles seeded with its configurations projected
    // onto d_i = 0.
    let mut merged = reach_sets(truss, reach, sweep, &sets[..1], &seeds[..1], &[], progress)?;
    let prior = vec![(Vec::new(), merged[0].clone())];
    merged.extend(reach_sets(
        truss,
        reach,
        sweep,
        &sets[1..],
        &seeds[1..],
        &prior,
        progress,
    )?);
    let single_areas: Vec<f64> = monotone_max(&sets, &merged)[1..singles_end]
        .iter()
        .map(|d| region_area(d))
        .collect();
    let mut order = impact_ranking(&single_areas);
    // Stages B and C, repeated while the exchange rounds reorder the single failures (at
    // most CUMULATIVE_PASSES times): the cumulative sets in the current order, then
    // exchange between every set computed so far (earlier orders' sets stay as sources).
    let mut cumulative_sets_used: Vec<Vec<usize>> = Vec::new();
    let mut pass = 0;
    let (finals, final_order) = loop {
        pass += 1;
        if scope.cumulative() {
            let wanted = cumulative_sets(&order, m.saturating_sub(truss.dim()));
            let new: Vec<Vec<usize>> = wanted
                .iter()
                .filter(|w| !sets.contains(w))
                .cloned()
                .collect();
            if !new.is_empty() {
                let cum_seeds = sweep_sets(truss, sweep, &new, progress)?;
                let prior: Vec<(Vec<usize>, Vec<DirectionReach>)> =
                    sets.iter().cloned().zip(merged.iter().cloned()).collect();
                merged.extend(reach_sets(
                    truss, reach, sweep, &new, &cum_seeds, &prior, progress,
                )?);
                sets.extend(new);
            }
            cumulative_sets_used = wanted;
        }
        let finals = refine(truss, reach, sweep, &sets, merged, progress)?;
        let final_order = impact_ranking(
            &finals[1..singles_end]
                .iter()
                .map(|d| region_area(d))
                .collect::<Vec<_>>(),
        );
        if !scope.cumulative() || final_order == order || pass >= CUMULATIVE_PASSES {
            break (finals, final_order);
        }
        order = final_order;
        merged = finals;
    };
    let region_of = |set: &Vec<usize>| -> Result<ReachRegion, AnalysisError> {
        let i = sets
            .iter()
            .position(|s| s == set)
            .ok_or(AnalysisError::config(
                "failures",
                "a failure set was not computed",
            ))?;
        Ok(reach_region(set, finals[i].clone()))
    };
    let nominal = region_of(&sets[0])?;
    let single = sets[1..singles_end]
        .iter()
        .map(&region_of)
        .collect::<Result<Vec<_>, _>>()?;
    let cumulative = cumulative_sets_used
        .iter()
        .map(&region_of)
        .collect::<Result<Vec<_>, _>>()?;
    Ok(MethodResult {
        nominal,
        single,
        ranking: labels(&final_order),
        cumulative_order: if scope.cumulative() {
            labels(&order)
        } else {
            Vec::new()
        },
        cumulative,
        broken: sweeps
            .broken
            .as_ref()
            .map(|_| reach_region(&sets[singles_end], finals[singles_end].clone())),
    })
}
