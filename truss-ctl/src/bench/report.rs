//! The `truss bench` report: per backend, the square-path timing and the fixed-problem
//! timings, ratios to the fastest backend and to the paper's SciPy timing.

use std::time::Duration;

use serde::Serialize;
use solvers::truss_opt::NlpSolver;
use truss_model::Truss;

use super::cases::{
    case_label, find_near_boundary_case, nominal_case, NearBoundary, PoseKind, StepCase,
};
use super::measure::{time_case_within, time_square_path_within, CaseTiming, PathTiming};
use super::BenchError;
use crate::analysis::table_one::{scenario_plant, Condition, Disturbance};
use crate::control::tracking::TrackConfig;

/// The paper's solve times (SciPy SLSQP, 100-iteration cap), µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperTiming {
    /// Median: 27 ms.
    pub median_us: f64,
    /// Mean: 33 ms.
    pub mean_us: f64,
    /// 99th percentile: 120 ms.
    pub p99_us: f64,
}

/// The paper's reported timing.
pub const PAPER: PaperTiming = PaperTiming {
    median_us: 27_000.0,
    mean_us: 33_000.0,
    p99_us: 120_000.0,
};

/// How many times faster than the paper a backend's square-path solves are (paper / ours).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperSpeedup {
    /// Paper median / our median.
    pub median: f64,
    /// Paper mean / our mean.
    pub mean: f64,
    /// Paper p99 / our p99.
    pub p99: f64,
}

/// Which linear algebra a backend factorises its systems with.
pub fn uses_sparse_factorisation(solver: &str) -> bool {
    solvers::backend_info(solver).is_some_and(|b| b.sparse_factorisation)
}

/// One backend's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BackendBench {
    /// Backend name.
    pub solver: String,
    /// Whether its QP/KKT systems are factorised sparse (Clarabel's and OSQP's QDLDL) or
    /// dense (nalgebra, NLopt's SLSQP).
    pub sparse_factorisation: bool,
    /// Every step of the square-path runs.
    pub square_path: PathTiming,
    /// The fixed step problems.
    pub fixed: Vec<CaseTiming>,
    /// Square-path median solve time over the fastest backend's.
    pub ratio_to_fastest: Option<f64>,
    /// Paper timing over ours (square path).
    pub paper_speedup: Option<PaperSpeedup>,
}

/// The whole `truss bench` report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    /// Truss name.
    pub truss: String,
    /// Dimension D.
    pub dim: usize,
    /// Number of pose coordinates D·N.
    pub num_coords: usize,
    /// Triangles (tubes).
    pub triangles: usize,
    /// Active rollers.
    pub rollers: usize,
    /// Logical CPUs visible to the process (the runs themselves use one thread).
    pub cpus: usize,
    /// Timed solves per fixed problem.
    pub repeats: usize,
    /// Time budget of each measurement (s; None: none), [`BenchOptions::time_budget`].
    pub time_budget_s: Option<f64>,
    /// The paper's timing.
    pub paper: PaperTiming,
    /// Backend with the smallest square-path median solve time.
    pub fastest: Option<String>,
    /// Per backend.
    pub backends: Vec<BackendBench>,
    /// Remarks on the fixed cases: a near-boundary case with its own σ_min, or one that is
    /// not applicable to this truss (and why).
    pub notes: Vec<CaseNote>,
}

/// A remark on one fixed case of `truss bench`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseNote {
    /// Case label ("near-boundary", "near-boundary R1 broken", …).
    pub case: String,
    /// Whether the case was timed (false: not applicable).
    pub applicable: bool,
    /// σ_min the case was solved with, when it is not the controller's.
    pub sigma_min: Option<f64>,
    /// One sentence.
    pub note: String,
}

/// What `truss bench` measures.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchOptions {
    /// Backends to run (registry names).
    pub solvers: Vec<String>,
    /// Cap on the steps of each square-path run (None: the full run).
    pub steps: Option<usize>,
    /// Square-path runs timed. Default 3.
    pub runs: usize,
    /// Timed solves per fixed problem. Default 200.
    pub repeats: usize,
    /// Untimed solves before them. Default 20.
    pub warmup: usize,
    /// Failure set of the fixed problems "with failures" (0-based; empty: only the
    /// failure-free ones). Default R1.
    pub failures: Vec<usize>,
    /// The closed-loop run (default: closed loop, failure-aware, all rollers on, the paper's
    /// disturbance profile, seed 1).
    pub track: TrackConfig,
    /// Time budget of each measurement (one backend's square-path runs, or one backend's
    /// solves of one fixed problem), warm-up included; None: no budget. Default
    /// [`DEFAULT_TIME_BUDGET`] (`bench::measure` module docs).
    pub time_budget: Option<Duration>,
}

/// Default [`BenchOptions::time_budget`]: 2 s per measurement. Small trusses never reach it
/// (testbed-2d's longest measurement, argmin's 220 near-boundary solves, takes about 0.2 s);
/// on strip-101 it bounds the dense backends' measurements, whose steps take 0.3–0.7 s.
pub const DEFAULT_TIME_BUDGET: Duration = Duration::from_secs(2);

impl BenchOptions {
    /// Defaults for `truss` (the track configuration depends on the truss's rollers).
    pub fn new(truss: &Truss) -> Self {
        Self {
            solvers: solvers::available().iter().map(|s| s.to_string()).collect(),
            steps: None,
            runs: 3,
            repeats: 200,
            warmup: 20,
            failures: vec![0],
            track: default_track(truss),
            time_budget: Some(DEFAULT_TIME_BUDGET),
        }
    }
}

/// The square-path configuration of `truss bench`: closed loop, failure-aware, all rollers
/// on, the paper's disturbance profile, seed 1.
pub fn default_track(truss: &Truss) -> TrackConfig {
    TrackConfig {
        plant: scenario_plant(truss, Condition::AllOn, &Disturbance::default(), 1),
        ..TrackConfig::default()
    }
}

/// The fixed cases of `truss bench`: nominal and near-boundary, without failures and with
/// `failures` (when non-empty); the near-boundary poses are checked active with
/// `reference`. A near-boundary case that cannot be built is left out ([`bench_cases_noted`]
/// says why).
pub fn bench_cases(
    truss: &Truss,
    options: &BenchOptions,
    reference: &mut dyn NlpSolver,
) -> Result<Vec<StepCase>, BenchError> {
    Ok(bench_cases_noted(truss, options, reference)?.0)
}

/// [`bench_cases`], with a note for each near-boundary case that has its own σ_min or is not
/// applicable.
pub fn bench_cases_noted(
    truss: &Truss,
    options: &BenchOptions,
    reference: &mut dyn NlpSolver,
) -> Result<(Vec<StepCase>, Vec<CaseNote>), BenchError> {
    let mut sets = vec![Vec::new()];
    if !options.failures.is_empty() {
        sets.push(options.failures.clone());
    }
    let mut cases = Vec::new();
    let mut notes = Vec::new();
    for f in &sets {
        cases.push(nominal_case(truss, f)?);
    }
    if options.track.controller.barrier {
        let config = &options.track.controller;
        for f in &sets {
            match find_near_boundary_case(truss, f, config, reference)? {
                NearBoundary::Found(case) => {
                    if let Some(s) = case.sigma_min {
                        notes.push(CaseNote {
                            case: case.label(),
                            applicable: true,
                            sigma_min: Some(s),
                            note: format!(
                                "relative margin: σ_min = {s:.6e} (σ_crit/σ_min = {:.6}), as \
                                 no pose at σ_crit = 1.2·σ_min = {:.4e} makes the barrier bind",
                                case.sigma_crit / s,
                                1.2 * config.sigma_min
                            ),
                        });
                    }
                    cases.push(case);
                }
                NearBoundary::NotApplicable(reason) => {
                    let label = case_label(PoseKind::NearBoundary, f);
                    notes.push(CaseNote {
                        case: label,
                        applicable: false,
                        sigma_min: None,
                        note: format!("not applicable: {reason}"),
                    });
                }
            }
        }
    }
    Ok((cases, notes))
}

/// The reference backend that near-boundary cases are checked with: the default backend,
/// or the first compiled-in one.
pub fn reference_backend() -> Result<Box<dyn NlpSolver>, BenchError> {
    let name = if solvers::available().contains(&solvers::DEFAULT_BACKEND) {
        solvers::DEFAULT_BACKEND
    } else {
        solvers::available()
            .first()
            .copied()
            .unwrap_or(solvers::DEFAULT_BACKEND)
    };
    Ok(solvers::backend(name)?)
}

/// Run `truss bench` on `truss`.
pub fn run_bench(truss: &Truss, options: &BenchOptions) -> Result<BenchReport, BenchError> {
    truss.roller_indices(&options.failures.iter().map(|i| i + 1).collect::<Vec<_>>())?;
    let mut reference = reference_backend()?;
    let (cases, notes) = bench_cases_noted(truss, options, reference.as_mut())?;
    let mut backends = Vec::with_capacity(options.solvers.len());
    for name in &options.solvers {
        let mut solver = solvers::backend(name)?;
        let mut fixed = Vec::with_capacity(cases.len());
        for case in &cases {
            fixed.push(time_case_within(
                truss,
                case,
                &options.track.controller,
                solver.as_mut(),
                options.warmup,
                options.repeats,
                options.time_budget,
            )?);
        }
        let square_path = time_square_path_within(
            truss,
            &options.track,
            name,
            options.runs,
            options.steps,
            options.time_budget,
        )?;
        backends.push(BackendBench {
            solver: name.clone(),
            sparse_factorisation: uses_sparse_factorisation(name),
            paper_speedup: square_path.solve.map(|s| PaperSpeedup {
                median: PAPER.median_us / s.median_us,
                mean: PAPER.mean_us / s.mean_us,
                p99: PAPER.p99_us / s.p99_us,
            }),
            square_path,
            fixed,
            ratio_to_fastest: None,
        });
    }
    let fastest = fill_ratios(&mut backends);
    Ok(BenchReport {
        truss: truss.name().to_string(),
        dim: truss.dim(),
        num_coords: truss.num_coords(),
        triangles: truss.num_triangles(),
        rollers: truss.num_rollers(),
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        repeats: options.repeats,
        time_budget_s: options.time_budget.map(|b| b.as_secs_f64()),
        paper: PAPER,
        fastest,
        backends,
        notes,
    })
}

/// Fill the ratios to the fastest backend (square path, and per fixed case); returns the
/// fastest backend's name.
pub fn fill_ratios(backends: &mut [BackendBench]) -> Option<String> {
    let median = |b: &BackendBench| b.square_path.solve.map(|s| s.median_us);
    let best = backends
        .iter()
        .filter_map(|b| median(b).map(|m| (m, b.solver.clone())))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    if let Some((m, _)) = &best {
        for b in backends.iter_mut() {
            b.ratio_to_fastest = median(b).map(|v| v / m);
        }
    }
    let cases = backends.first().map_or(0, |b| b.fixed.len());
    for k in 0..cases {
        let best_case = backends
            .iter()
            .filter_map(|b| b.fixed.get(k).and_then(|c| c.solve).map(|s| s.median_us))
            .min_by(f64::total_cmp);
        if let Some(m) = best_case {
            for b in backends.iter_mut() {
                if let Some(c) = b.fixed.get_mut(k) {
                    c.ratio_to_fastest = c.solve.map(|s| s.median_us / m);
                }
            }
        }
    }
    best.map(|(_, name)| name)
}
