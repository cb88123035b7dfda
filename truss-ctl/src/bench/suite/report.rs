//! The whole suite run: problems built (or loaded), best known objectives filled, every
//! backend on every problem, the summaries per backend and accuracy (over all problems and
//! per subset), the rollouts, and the files.

use std::path::{Path, PathBuf};

use serde::Serialize;
use solvers::truss_opt::NlpSolver;

use super::library::{build_subset_with, LibraryOptions, SUBSETS};
use super::problem::{ProblemFile, SuiteProblem, TrussCache};
use super::rollout::{run_rollouts, RolloutOptions, RolloutSummary};
use super::run::{
    build, fill_best_known, over_limit_record, run_problem, OverLimit, Record, RunOptions,
};
use super::stats::{performance_profile, shifted_geometric_mean, wins, Cell};
use super::{no_progress, Progress, SuiteError, ACCURACIES, SUITE_VERSION, TIME_SHIFT_US};
use crate::bench::IterationSummary;
use crate::figures::{time_series, write_csv, Axes, LegendPosition, Series};

/// What `truss bench --suite` runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteOptions {
    /// Subsets to build (ignored when `problem_files` is given). Default: all four.
    pub subsets: Vec<String>,
    /// Problem files to load instead of building the subsets.
    pub problem_files: Vec<PathBuf>,
    /// The library's contents.
    pub library: LibraryOptions,
    /// How problems are run.
    pub run: RunOptions,
    /// Backends (registry names). Default: every compiled-in one.
    pub solvers: Vec<String>,
    /// Closed-loop rollouts (None: none).
    pub rollouts: Option<RolloutOptions>,
    /// Write the problem files (best known objectives included) into this directory.
    pub write_problems: Option<PathBuf>,
}

impl Default for SuiteOptions {
    fn default() -> Self {
        Self {
            subsets: SUBSETS.iter().map(|s| s.to_string()).collect(),
            problem_files: Vec::new(),
            library: LibraryOptions::default(),
            run: RunOptions::default(),
            solvers: solvers::available().iter().map(|s| s.to_string()).collect(),
            rollouts: Some(RolloutOptions::default()),
            write_problems: None,
        }
    }
}

/// One backend at one accuracy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AccuracySummary {
    /// "low", "medium", "high".
    pub accuracy: String,
    /// Its tolerance.
    pub tol: f64,
    /// Problems solved (success rule).
    pub solved: usize,
    /// solved / problems supported.
    pub success_rate: f64,
    /// Claimed solved by the backend but failed the rule.
    pub claimed_unverified: usize,
    /// Shifted geometric mean of the time (µs, shift 10 µs), failures charged the limit.
    pub shifted_geomean_us: Option<f64>,
    /// The performance profile: [τ, ρ(τ)] in increasing τ.
    pub profile: Vec<[f64; 2]>,
    /// Problems on which it succeeded fastest.
    pub wins: usize,
}

/// One backend over a set of problems.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BackendSummary {
    /// Backend.
    pub solver: String,
    /// Problems counted for it (supported, with a reference, within the size cap).
    pub problems: usize,
    /// Problems it cannot express.
    pub unsupported: usize,
    /// Problems it refused with an error (counted as failures).
    pub errors: usize,
    /// Solves over the time limit (failures).
    pub over_time_limit: usize,
    /// Iterations over the problems it ran.
    pub iterations: Option<IterationSummary>,
    /// Per accuracy, in the order of [`ACCURACIES`].
    pub accuracies: Vec<AccuracySummary>,
}

/// The summaries of one subset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubsetSummary {
    /// Subset.
    pub subset: String,
    /// Problems in it.
    pub problems: usize,
    /// Skipped (above the size cap).
    pub skipped: usize,
    /// Without a best known objective (no backend found a verified point) nor an
    /// infeasibility certificate: not counted.
    pub no_reference: usize,
    /// Proven infeasible (a certificate in the problem file): a backend succeeds on them
    /// by reporting `infeasible`.
    pub infeasible: usize,
    /// Per backend.
    pub backends: Vec<BackendSummary>,
}

/// The `truss bench --suite` report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SuiteReport {
    /// Library version.
    pub suite_version: u32,
    /// Accuracies (name, tolerance).
    pub accuracies: Vec<(String, f64)>,
    /// Subsets run.
    pub subsets: Vec<String>,
    /// Backends.
    pub solvers: Vec<String>,
    /// Time limit per solve (ms).
    pub time_limit_ms: f64,
    /// Size cap (triangles).
    pub size_cap: usize,
    /// Timed solves per problem.
    pub repeats: usize,
    /// Extra starts for the best known objectives.
    pub multistart: usize,
    /// Shift of the geometric mean (µs).
    pub time_shift_us: f64,
    /// Problems in the run.
    pub problems: usize,
    /// Over all subsets, per backend.
    pub backends: Vec<BackendSummary>,
    /// Per subset.
    pub by_subset: Vec<SubsetSummary>,
    /// Closed-loop rollouts, per backend.
    pub rollouts: Option<Vec<RolloutSummary>>,
    /// Every backend on every problem.
    pub records: Vec<Record>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// The problem files of a run: loaded, or built.
pub fn problem_files(
    options: &SuiteOptions,
    progress: &dyn Fn(Progress<'_>),
) -> Result<Vec<ProblemFile>, SuiteError> {
    if !options.problem_files.is_empty() {
        return options
            .problem_files
            .iter()
            .map(|p| ProblemFile::read(p))
            .collect();
    }
    options
        .subsets
        .iter()
        .map(|s| build_subset_with(s, &options.library, progress))
        .collect()
}

/// Every backend on every problem of `files` within the size cap (others recorded
/// "skipped"), in problem order then backend order.
///
/// The time limit carries across sizes ([`OverLimit`]): a backend whose solve took longer
/// than the limit on a truss is not run on the larger trusses of its family, which are
/// recorded as failures charged the limit.
pub fn evaluate(
    files: &[ProblemFile],
    trusses: &TrussCache,
    backends: &mut [Box<dyn NlpSolver>],
    run: &RunOptions,
    progress: &dyn Fn(Progress<'_>),
) -> Result<Vec<Record>, SuiteError> {
    let mut records = Vec::new();
    let mut over = OverLimit::default();
    for problem in files.iter().flat_map(|f| &f.problems) {
        if problem.triangles() > run.size_cap {
            for b in backends.iter() {
                records.push(skipped(problem, b.name(), run.size_cap));
            }
            progress(Progress::Item { name: &problem.id });
            continue;
        }
        let built = build(problem, trusses)?;
        for b in backends.iter_mut() {
            if let Some(reason) = over.skip(b.name(), problem) {
                records.push(over_limit_record(problem, b.name(), reason));
                continue;
            }
            let r = run_problem(problem, built.instance(), b.as_mut(), run);
            if r.over_time_limit {
                over.note(b.name(), problem);
            }
            records.push(r);
        }
        progress(Progress::Item { name: &problem.id });
    }
    Ok(records)
}

fn skipped(problem: &SuiteProblem, solver: &str, cap: usize) -> Record {
    Record {
        problem: problem.id.clone(),
        subset: problem.subset.clone(),
        solver: solver.to_string(),
        outcome: "skipped".into(),
        reason: Some(format!(
            "{} triangles, above the size cap {cap}",
            problem.triangles()
        )),
        claimed_status: None,
        status: None,
        objective: None,
        best_known: problem.best_known.as_ref().map(|b| b.objective),
        max_violation: None,
        iterations: None,
        time_us: None,
        over_time_limit: false,
        success: vec![false; ACCURACIES.len()],
        claimed_unverified: vec![false; ACCURACIES.len()],
    }
}

/// The summaries of `solvers` over the records whose problem passes `keep`.
pub fn summarise(
    records: &[Record],
    solvers: &[String],
    run: &RunOptions,
    keep: impl Fn(&Record) -> bool,
) -> Vec<BackendSummary> {
    // Problems counted: some record of them ran or errored.
    let mut problems: Vec<&str> = Vec::new();
    for r in records.iter().filter(|r| keep(r)) {
        if (r.counted() || r.outcome == "unsupported") && !problems.contains(&r.problem.as_str()) {
            problems.push(&r.problem);
        }
    }
    let find = |s: &str, p: &str| records.iter().find(|r| r.solver == s && r.problem == p);
    let limit_us = run.time_limit.as_secs_f64() * 1e6;
    let cells: Vec<Vec<Vec<Cell>>> = (0..ACCURACIES.len())
        .map(|a| {
            solvers
                .iter()
                .map(|s| {
                    problems
                        .iter()
                        .map(|p| match find(s, p) {
                            Some(r) if r.outcome == "unsupported" => Cell::Unsupported,
                            Some(r) if r.success[a] => Cell::Solved(r.time_us.unwrap_or(limit_us)),
                            _ => Cell::Failed,
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    let profiles: Vec<Vec<Vec<(f64, f64)>>> =
        cells.iter().map(|c| performance_profile(c)).collect();
    let won: Vec<Vec<usize>> = cells.iter().map(|c| wins(c)).collect();
    solvers
        .iter()
        .enumerate()
        .map(|(si, s)| {
            let mine: Vec<&Record> = problems.iter().filter_map(|p| find(s, p)).collect();
            let counted: Vec<&&Record> = mine.iter().filter(|r| r.counted()).collect();
            let iters: Vec<usize> = counted.iter().filter_map(|r| r.iterations).collect();
            let accuracies = ACCURACIES
                .iter()
                .enumerate()
                .map(|(a, &(name, tol))| {
                    let solved = counted.iter().filter(|r| r.success[a]).count();
                    let times: Vec<f64> = counted
                        .iter()
                        .map(|r| {
                            if r.success[a] {
                                r.time_us.unwrap_or(limit_us)
                            } else {
                                limit_us
                            }
                        })
                        .collect();
                    AccuracySummary {
                        accuracy: name.to_string(),
                        tol,
                        solved,
                        success_rate: if counted.is_empty() {
                            0.0
                        } else {
                            solved as f64 / counted.len() as f64
                        },
                        claimed_unverified: counted
                            .iter()
                            .filter(|r| r.claimed_unverified[a])
                            .count(),
                        shifted_geomean_us: shifted_geometric_mean(&times, TIME_SHIFT_US),
                        profile: profiles[a][si].iter().map(|&(t, r)| [t, r]).collect(),
                        wins: won[a][si],
                    }
                })
                .collect();
            BackendSummary {
                solver: s.clone(),
                problems: counted.len(),
                unsupported: mine.iter().filter(|r| r.outcome == "unsupported").count(),
                errors: mine.iter().filter(|r| r.outcome == "error").count(),
                over_time_limit: mine.iter().filter(|r| r.over_time_limit).count(),
                iterations: IterationSummary::of(&iters),
                accuracies,
            }
        })
        .collect()
}

/// Run the suite: problems, best known objectives (from `options.solvers`), every backend,
/// summaries, rollouts; the problem files written when asked.
pub fn run_suite(options: &SuiteOptions) -> Result<SuiteReport, SuiteError> {
    run_suite_with(options, &no_progress)
}

/// [`run_suite`], reporting its stages and items to `progress`.
pub fn run_suite_with(
    options: &SuiteOptions,
    progress: &dyn Fn(Progress<'_>),
) -> Result<SuiteReport, SuiteError> {
    if options.solvers.is_empty() {
        return Err(SuiteError::Options("no backend to run".into()));
    }
    if options.run.repeats == 0 {
        return Err(SuiteError::Options("repeats must be at least 1".into()));
    }
    let mut files = problem_files(options, progress)?;
    let mut trusses = TrussCache::default();
    for f in &files {
        trusses.load_for(&f.problems, options.run.size_cap)?;
    }
    let mut backends = options
        .solvers
        .iter()
        .map(|s| solvers::backend(s))
        .collect::<Result<Vec<_>, _>>()?;
    let total: usize = files.iter().map(|f| f.problems.len()).sum();
    progress(Progress::Stage {
        name: "best known",
        total,
    });
    for f in &mut files {
        fill_best_known(
            &mut f.problems,
            &trusses,
            &mut backends,
            &options.run,
            progress,
        )?;
    }
    let mut written = Vec::new();
    if let Some(dir) = &options.write_problems {
        for f in &files {
            let path = dir.join(format!("{}.json", f.subset));
            f.write(&path)?;
            written.push(path);
        }
    }
    progress(Progress::Stage {
        name: "solves",
        total,
    });
    let records = evaluate(&files, &trusses, &mut backends, &options.run, progress)?;
    let mut report = report_of(&files, records, &options.solvers, &options.run);
    report.files = written;
    if let Some(r) = &options.rollouts {
        progress(Progress::Stage {
            name: "rollouts",
            total: options.solvers.len(),
        });
        let mut all = Vec::with_capacity(options.solvers.len());
        for s in &options.solvers {
            all.extend(run_rollouts(std::slice::from_ref(s), r)?);
            progress(Progress::Item { name: s });
        }
        report.rollouts = Some(all);
    }
    Ok(report)
}

/// The report of evaluated records (no rollouts, no files).
pub fn report_of(
    files: &[ProblemFile],
    records: Vec<Record>,
    solvers: &[String],
    run: &RunOptions,
) -> SuiteReport {
    let by_subset = files
        .iter()
        .map(|f| {
            let of = |outcome: &str| {
                f.problems
                    .iter()
                    .filter(|p| {
                        records
                            .iter()
                            .any(|r| r.problem == p.id && r.outcome == outcome)
                    })
                    .count()
            };
            SubsetSummary {
                subset: f.subset.clone(),
                problems: f.problems.len(),
                skipped: of("skipped"),
                no_reference: of("no-reference"),
                infeasible: f.problems.iter().filter(|p| p.infeasible.is_some()).count(),
                backends: summarise(&records, solvers, run, |r| r.subset == f.subset),
            }
        })
        .collect();
    SuiteReport {
        suite_version: SUITE_VERSION,
        accuracies: ACCURACIES
            .iter()
            .map(|&(n, t)| (n.to_string(), t))
            .collect(),
        subsets: files.iter().map(|f| f.subset.clone()).collect(),
        solvers: solvers.to_vec(),
        time_limit_ms: run.time_limit.as_secs_f64() * 1e3,
        size_cap: run.size_cap,
        repeats: run.repeats,
        multistart: run.multistart,
        time_shift_us: TIME_SHIFT_US,
        problems: files.iter().map(|f| f.problems.len()).sum(),
        backends: summarise(&records, solvers, run, |_| true),
        by_subset,
        rollouts: None,
        records,
        files: Vec::new(),
    }
}

/// Write the records CSV, the profiles CSV and one profile figure per accuracy (x axis
/// log₂ τ) into `dir`; returns the files.
pub fn write_suite_files(r: &SuiteReport, dir: &Path) -> Result<Vec<PathBuf>, SuiteError> {
    let mut files = Vec::new();
    let opt = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v}"));
    let rows: Vec<Vec<String>> = r
        .records
        .iter()
        .map(|x| {
            let mut row = vec![
                x.problem.clone(),
                x.subset.clone(),
                x.solver.clone(),
                x.outcome.clone(),
                x.claimed_status.clone().unwrap_or_default(),
                x.status.clone().unwrap_or_default(),
                opt(x.objective),
                opt(x.best_known),
                opt(x.max_violation),
                x.iterations.map_or_else(String::new, |i| i.to_string()),
                opt(x.time_us),
            ];
            row.extend(x.success.iter().map(|b| b.to_string()));
            row
        })
        .collect();
    let path = dir.join("suite-records.csv");
    let mut header = vec![
        "problem",
        "subset",
        "solver",
        "outcome",
        "claimed_status",
        "status",
        "objective",
        "best_known",
        "max_violation",
        "iterations",
        "time_us",
    ];
    let names: Vec<String> = ACCURACIES
        .iter()
        .map(|(n, _)| format!("success_{n}"))
        .collect();
    header.extend(names.iter().map(String::as_str));
    write_csv(&path, &header, &rows)?;
    files.push(path);
    let mut rows = Vec::new();
    for b in &r.backends {
        for a in &b.accuracies {
            for p in &a.profile {
                rows.push(vec![
                    a.accuracy.clone(),
                    b.solver.clone(),
                    format!("{}", p[0]),
                    format!("{}", p[1]),
                ]);
            }
        }
    }
    let path = dir.join("suite-profiles.csv");
    write_csv(&path, &["accuracy", "solver", "tau", "rho"], &rows)?;
    files.push(path);
    for (a, &(name, tol)) in ACCURACIES.iter().enumerate() {
        let series: Vec<Series> = r
            .backends
            .iter()
            .map(|b| {
                let mut pts = Vec::new();
                let mut last = 0.0;
                let prof = &b.accuracies[a].profile;
                for p in prof {
                    let x = p[0].log2();
                    pts.push((x, last));
                    pts.push((x, p[1]));
                    last = p[1];
                }
                // Carry the last level to the right edge of the common range.
                let right = r
                    .backends
                    .iter()
                    .flat_map(|c| c.accuracies[a].profile.last().map(|p| p[0].log2()))
                    .fold(1.0f64, f64::max);
                pts.push((right, last));
                Series::new(b.solver.clone(), pts)
            })
            .collect();
        let fig = time_series(
            dir,
            &format!("profile-{name}"),
            &format!("performance profile, {name} accuracy (tol {tol:.0e})"),
            &series,
            &[],
            &Axes::new(
                "log₂ τ (time ratio to the fastest)",
                "ρ(τ): fraction of problems",
            )
            .with_legend(LegendPosition::LowerRight),
            false,
        )?;
        files.extend([fig.svg, fig.png, fig.csv]);
    }
    Ok(files)
}
