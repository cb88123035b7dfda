//! `truss bench`: per-step solve time per backend (docs/conventions.md §5), or with `--scaling` the
//! scaling study over truss sizes. The measurements are [`crate::bench`]'s.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::control_args::{
    prediction_parser, solver_help, BROKEN_HELP, PREDICTION_HELP, SIGMA_MIN_HELP,
};
use super::{write_output_file, CommonArgs, Table};
use crate::bench::suite::stats::profile_at;
use crate::bench::suite::{
    run_suite_with, write_suite_files, AccuracySummary, BackendSummary, LibraryOptions, Progress,
    RolloutOptions, RolloutSummary, RunOptions, SubsetSummary, SuiteError, SuiteOptions,
    SuiteReport, SUBSETS,
};
use crate::bench::{
    run_bench, run_scaling, write_scaling_figures, BenchOptions, BenchReport, Family,
    ScalingOptions, ScalingReport, TimeSummary, PAPER,
};
use crate::cli::CliError;
use solvers::truss_opt::{defaults, Prediction};

/// Help text of `truss bench --solver`: the shared one, plus the lists bench accepts.
fn bench_solver_help() -> String {
    format!(
        "{}; or a comma-separated list of them, or all",
        solver_help()
    )
}

/// Arguments of `truss bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Truss selection and output options.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Backends to time: one, a comma-separated list, or all.
    #[arg(long, value_name = "NAME", default_value = "all", help = bench_solver_help())]
    pub solver: String,
    /// Cap on the control steps of each square-path run [default: the full run]
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    pub steps: Option<usize>,
    /// Square-path runs timed (after one untimed warm-up run)
    #[arg(long, default_value_t = 3, allow_negative_numbers = true)]
    pub runs: usize,
    /// Timed solves of each fixed step problem (nominal, near-boundary)
    #[arg(long, default_value_t = 200, allow_negative_numbers = true)]
    pub repeats: usize,
    /// Untimed solves before them
    #[arg(long, default_value_t = 20, allow_negative_numbers = true)]
    pub warmup: usize,
    /// Seconds each measurement (one backend's square-path runs, or its solves of one fixed
    /// problem) may take, warm-up included; fewer samples are taken past it (at least 3,
    /// reported). 0: no budget
    #[arg(
        long = "time-budget",
        value_name = "S",
        default_value_t = crate::bench::DEFAULT_TIME_BUDGET.as_secs_f64(),
        allow_negative_numbers = true
    )]
    pub time_budget: f64,
    /// Failure set of the fixed problems "with failures", 1-based labels.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "R,..",
        default_value = "1",
        allow_hyphen_values = true,
        help = format!("{BROKEN_HELP}; here the failure set of the fixed problems \"with failures\"")
    )]
    pub broken: Vec<usize>,
    /// DTCBF pose prediction ([`PREDICTION_HELP`]).
    #[arg(long, value_name = "PREDICTION", default_value_t = Prediction::default(), value_parser = prediction_parser(), help = PREDICTION_HELP)]
    pub prediction: Prediction,
    /// Rigidity margin σ_min of the barrier ([`SIGMA_MIN_HELP`]).
    #[arg(long = "sigma-min", default_value_t = defaults::SIGMA_MIN, allow_negative_numbers = true, help = SIGMA_MIN_HELP)]
    pub sigma_min: f64,
    /// Only the failure-free fixed problems
    #[arg(long = "no-failures")]
    pub no_failures: bool,
    /// Leave the DTCBF piece out (no near-boundary problems then)
    #[arg(long = "no-barrier")]
    pub no_barrier: bool,
    /// Run the scaling study (strips, lattices, octahedron chains) instead; --preset and
    /// --truss are then ignored
    #[arg(long)]
    pub scaling: bool,
    /// Scaling: largest truss, in triangles
    #[arg(
        long = "max-triangles",
        default_value_t = 1001,
        allow_negative_numbers = true
    )]
    pub max_triangles: usize,
    /// Scaling: timed solves per point
    #[arg(
        long = "point-repeats",
        default_value_t = 21,
        allow_negative_numbers = true
    )]
    pub point_repeats: usize,
    /// Scaling: budget on a point's median step time (ms); larger sizes are skipped above it
    #[arg(
        long = "budget-ms",
        default_value_t = 200.0,
        allow_negative_numbers = true
    )]
    pub budget_ms: f64,
    /// Run the solver benchmark suite instead (docs/benchmarks.md): the problem library,
    /// success at three accuracies, performance profiles, closed-loop rollouts; --preset and
    /// --truss are then ignored
    #[arg(long)]
    pub suite: bool,
    /// Suite: subsets to build and run (paper, boundary, scale, hs), comma-separated
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "NAME",
        default_value = "paper,boundary,scale,hs"
    )]
    pub subset: Vec<String>,
    /// Suite: load these problem files (JSON, as written by --write-problems) instead of
    /// building the subsets
    #[arg(long, value_delimiter = ',', value_name = "FILE")]
    pub problems: Vec<PathBuf>,
    /// Suite: write the problem files, best known objectives included, into this directory
    #[arg(long = "write-problems", value_name = "DIR")]
    pub write_problems: Option<PathBuf>,
    /// Suite: problems on trusses with more triangles are skipped (reported)
    #[arg(
        long = "size-cap",
        default_value_t = crate::bench::suite::DEFAULT_SIZE_CAP,
        allow_negative_numbers = true
    )]
    pub size_cap: usize,
    /// Suite: a solve slower than this (ms) is a failure, charged this time
    #[arg(
        long = "time-limit-ms",
        default_value_t = 1000.0,
        allow_negative_numbers = true
    )]
    pub time_limit_ms: f64,
    /// Suite: timed solves per backend and problem (their median is recorded)
    #[arg(
        long = "suite-repeats",
        default_value_t = 3,
        allow_negative_numbers = true
    )]
    pub suite_repeats: usize,
    /// Suite: extra seeded starts per backend for the best known objectives
    #[arg(long, default_value_t = 3, allow_negative_numbers = true)]
    pub multistart: usize,
    /// Suite: trusses of the paper and boundary subsets, comma-separated [default: the
    /// library's]
    #[arg(long = "suite-trusses", value_delimiter = ',', value_name = "NAME")]
    pub suite_trusses: Vec<String>,
    /// Suite: largest failure set of the paper subset (rollers)
    #[arg(
        long = "max-failures",
        default_value_t = 2,
        allow_negative_numbers = true
    )]
    pub max_failures: usize,
    /// Suite: replace the generated part of this Markdown file (between the lines
    /// `<!-- suite:begin -->` and `<!-- suite:end -->`) with the run's tables
    #[arg(long = "update-doc", value_name = "FILE")]
    pub update_doc: Option<PathBuf>,
    /// Suite: leave out the closed-loop rollouts
    #[arg(long = "no-rollouts")]
    pub no_rollouts: bool,
    /// Hide the progress bar (of --suite, on stderr)
    #[arg(long)]
    pub quiet: bool,
}

impl BenchArgs {
    fn solvers(&self) -> Result<Vec<String>, CliError> {
        if self.solver == "all" {
            return Ok(solvers::available().iter().map(|s| s.to_string()).collect());
        }
        let names: Vec<String> = self
            .solver
            .split(',')
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect();
        for n in &names {
            solvers::backend(n)?;
        }
        if names.is_empty() {
            return Err(CliError::Input {
                message: "--solver: give a backend name, a list, or all".into(),
            });
        }
        Ok(names)
    }
}

/// Run `truss bench`.
pub fn run(args: &BenchArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let solvers = args.solvers()?;
    if args.runs == 0 || args.repeats == 0 || args.point_repeats == 0 {
        return Err(CliError::Input {
            message: "--runs, --repeats and --point-repeats must be at least 1".into(),
        });
    }
    if args.steps == Some(0) {
        return Err(CliError::Input {
            message: "--steps must be at least 1".into(),
        });
    }
    if !(args.budget_ms.is_finite() && args.budget_ms > 0.0) {
        return Err(CliError::Input {
            message: "--budget-ms must be positive".into(),
        });
    }
    if !(args.time_budget.is_finite() && args.time_budget >= 0.0) {
        return Err(CliError::Input {
            message: "--time-budget must be a number of seconds ≥ 0 (0: no budget)".into(),
        });
    }
    if args.suite {
        return run_suite_cli(args, solvers, out);
    }
    if args.scaling {
        return run_scaling_study(args, solvers, out);
    }
    let truss = args.common.truss.load()?;
    let mut options = BenchOptions::new(&truss);
    options.solvers = solvers;
    options.steps = args.steps;
    options.runs = args.runs;
    options.repeats = args.repeats;
    options.warmup = args.warmup;
    options.time_budget = if args.time_budget > 0.0 {
        Some(
            Duration::try_from_secs_f64(args.time_budget).map_err(|_| CliError::Input {
                message: format!("--time-budget {} s is too large", args.time_budget),
            })?,
        )
    } else {
        None
    };
    options.track.controller.barrier = !args.no_barrier;
    options.track.controller.prediction = args.prediction;
    options.track.controller.sigma_min = bench_sigma_min(&truss, args.sigma_min)?;
    options.failures = if args.no_failures {
        Vec::new()
    } else {
        truss.roller_indices(&args.broken)?
    };
    let report = run_bench(&truss, &options).map_err(bench_error)?;
    if let Some(dir) = &args.common.out {
        write_output_file(dir, "bench.csv", &bench_csv(&report))?;
    }
    args.common.print(out, &report, || bench_text(&report))
}

/// σ_min of a bench run: `--sigma-min`, unless the truss's nominal pose already violates it
/// (σ_crit(nominal) ≤ σ_min, e.g. the default 0.05 on strip-101 where σ_crit = 0.003): then
/// ½ σ_crit(nominal), as the scaling study does, with a note on stderr.
fn bench_sigma_min(truss: &truss_model::Truss, sigma_min: f64) -> Result<f64, CliError> {
    let nominal = truss.sigma_crit(truss.nominal_pose())?;
    if nominal > sigma_min {
        return Ok(sigma_min);
    }
    eprintln!(
        "note: σ_crit at the nominal pose ({nominal:.4e}) is below --sigma-min {sigma_min}; \
         benchmarking with σ_min = ½ σ_crit(nominal) = {:.4e}",
        0.5 * nominal
    );
    Ok(0.5 * nominal)
}

fn bench_error(e: crate::bench::BenchError) -> CliError {
    use crate::bench::BenchError as B;
    match e {
        B::Opt(o) => o.into(),
        B::Model(m) => CliError::Model(m),
        B::Solver(s) => CliError::UnknownSolver(s),
        B::Track(t) => CliError::Track(t),
        other => CliError::Input {
            message: other.to_string(),
        },
    }
}

fn us(v: f64) -> String {
    if v >= 1e4 {
        format!("{:.0}", v)
    } else {
        format!("{:.1}", v)
    }
}

fn time_cells(s: Option<TimeSummary>) -> Vec<String> {
    match s {
        Some(s) => vec![us(s.median_us), us(s.mean_us), us(s.p99_us), us(s.max_us)],
        None => vec!["-".into(); 4],
    }
}

fn ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "-".into(), |r| format!("{r:.2}"))
}

/// "27× faster", "1.4× faster", "0.08×, slower": the paper's time over ours.
fn speedup(x: f64) -> String {
    if x >= 10.0 {
        format!("{x:.0}× faster")
    } else if x >= 1.0 {
        format!("{x:.1}× faster")
    } else {
        format!("{x:.2}×, slower")
    }
}

/// "; within S s each, …" when the report had a time budget.
fn budget_phrase(r: &BenchReport) -> String {
    r.time_budget_s.map_or_else(String::new, |b| {
        format!("; within {b} s each, * where reached")
    })
}

/// The human-readable report.
pub fn bench_text(r: &BenchReport) -> String {
    let mut s = format!(
        "truss bench: {} ({}D, DN = {}, {} triangles, {} rollers), one thread, {} CPUs visible\n\
         times per control step in µs; solve = backend call, step = assembly + call + verification\n\n",
        r.truss, r.dim, r.num_coords, r.triangles, r.rollers, r.cpus
    );
    if let Some(first) = r.backends.first() {
        let p = &first.square_path;
        s += &format!(
            "square path, closed loop ({} run(s), {} steps{}{}):\n",
            p.runs,
            p.steps,
            p.steps_cap
                .map_or_else(String::new, |c| format!(", at most {c} per run")),
            budget_phrase(r)
        );
    }
    let mut t = Table::new(
        &[
            "solver",
            "median",
            "mean",
            "p99",
            "max",
            "step med",
            "step p99",
            "iters med",
            "iters max",
            "solved",
            "halted",
            "barrier on",
            "×fastest",
            "sparse",
        ],
        &[
            false, true, true, true, true, true, true, true, true, true, true, true, true, false,
        ],
    );
    for b in &r.backends {
        let p = &b.square_path;
        let mut row = vec![b.solver.clone()];
        row.extend(time_cells(p.solve));
        row.push(p.step.map_or_else(|| "-".into(), |s| us(s.median_us)));
        row.push(p.step.map_or_else(|| "-".into(), |s| us(s.p99_us)));
        row.push(
            p.iterations
                .map_or_else(|| "-".into(), |i| format!("{}", i.median)),
        );
        row.push(
            p.iterations
                .map_or_else(|| "-".into(), |i| i.max.to_string()),
        );
        row.push(format!(
            "{}/{}{}",
            p.solved,
            p.steps,
            if p.budget_reached { "*" } else { "" }
        ));
        row.push(p.halted.to_string());
        row.push(p.barrier_active_steps.to_string());
        row.push(ratio(b.ratio_to_fastest));
        row.push(if b.sparse_factorisation { "yes" } else { "no" }.into());
        t.row(row);
    }
    s += &t.render(2);
    s += &format!(
        "\nfixed step problems ({} solves each, from zero{}):\n",
        r.repeats,
        budget_phrase(r)
    );
    let mut t = Table::new(
        &[
            "case",
            "solver",
            "median",
            "mean",
            "p99",
            "max",
            "step med",
            "iters med",
            "iters max",
            "status",
            "slack",
            "×fastest",
        ],
        &[
            false, false, true, true, true, true, true, true, true, false, true, true,
        ],
    );
    let cases = r.backends.first().map_or(0, |b| b.fixed.len());
    for k in 0..cases {
        for b in &r.backends {
            let Some(c) = b.fixed.get(k) else { continue };
            let mut row = vec![c.case.clone(), b.solver.clone()];
            row.extend(time_cells(c.solve));
            row.push(c.step.map_or_else(|| "-".into(), |s| us(s.median_us)));
            row.push(
                c.iterations
                    .map_or_else(|| "-".into(), |i| format!("{}", i.median)),
            );
            row.push(
                c.iterations
                    .map_or_else(|| "-".into(), |i| i.max.to_string()),
            );
            row.push(format!(
                "{} {}/{}{}",
                c.status,
                c.solved,
                c.count,
                if c.budget_reached { "*" } else { "" }
            ));
            row.push(
                c.barrier_slack
                    .map_or_else(|| "-".into(), |v| format!("{v:.1e}")),
            );
            row.push(ratio(c.ratio_to_fastest));
            t.row(row);
        }
    }
    s += &t.render(2);
    for n in &r.notes {
        s += &format!("  {}: {}\n", n.case, n.note);
    }
    let cut = r
        .backends
        .iter()
        .any(|b| b.square_path.budget_reached || b.fixed.iter().any(|c| c.budget_reached));
    if let (true, Some(b)) = (cut, r.time_budget_s) {
        s += &format!(
            "  * fewer samples: the measurement reached its {b} s time budget (--time-budget)\n"
        );
    }
    s += &format!(
        "\npaper (SciPy SLSQP): median {:.0} ms, mean {:.0} ms, p99 {:.0} ms per solve\n",
        PAPER.median_us / 1e3,
        PAPER.mean_us / 1e3,
        PAPER.p99_us / 1e3
    );
    for b in &r.backends {
        if let Some(x) = b.paper_speedup {
            s += &format!(
                "  {}: {} (median), {} (mean), {} (p99)\n",
                b.solver,
                speedup(x.median),
                speedup(x.mean),
                speedup(x.p99)
            );
        }
    }
    if let Some(f) = &r.fastest {
        s += &format!("fastest on the square path: {f}\n");
    }
    s
}

/// One CSV row per backend and measurement (square path, then each fixed case).
pub fn bench_csv(r: &BenchReport) -> String {
    let mut s = String::from(
        "truss,solver,measurement,count,solve_median_us,solve_mean_us,solve_p99_us,solve_max_us,\
         step_median_us,step_p99_us,iterations_median,iterations_max,solved,barrier_slack,ratio_to_fastest\n",
    );
    let f = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v}"));
    for b in &r.backends {
        let p = &b.square_path;
        let mut rows = vec![(
            "square-path".to_string(),
            p.steps,
            p.solve,
            p.step,
            p.iterations,
            p.solved,
            None,
            b.ratio_to_fastest,
        )];
        for c in &b.fixed {
            rows.push((
                c.case.replace(' ', "-"),
                c.count,
                c.solve,
                c.step,
                c.iterations,
                c.solved,
                c.barrier_slack,
                c.ratio_to_fastest,
            ));
        }
        for (name, count, solve, step, it, solved, slack, ratio) in rows {
            s += &format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                r.truss,
                b.solver,
                name,
                count,
                f(solve.map(|t| t.median_us)),
                f(solve.map(|t| t.mean_us)),
                f(solve.map(|t| t.p99_us)),
                f(solve.map(|t| t.max_us)),
                f(step.map(|t| t.median_us)),
                f(step.map(|t| t.p99_us)),
                f(it.map(|i| i.median)),
                it.map_or_else(String::new, |i| i.max.to_string()),
                solved,
                f(slack),
                f(ratio),
            );
        }
    }
    s
}

/// The `--json` report of `truss bench --scaling`.
#[derive(Debug, Clone, Serialize)]
pub struct ScalingJson {
    /// The study.
    pub scaling: ScalingReport,
    /// Files written with `--out`.
    pub files: Vec<PathBuf>,
}

fn run_scaling_study(
    args: &BenchArgs,
    solvers: Vec<String>,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let mut options = ScalingOptions {
        solvers,
        repeats: args.point_repeats,
        budget: Duration::from_secs_f64(args.budget_ms / 1e3),
        ..ScalingOptions::default()
    };
    options.controller.barrier = !args.no_barrier;
    options.controller.prediction = args.prediction;
    options.controller.sigma_min = args.sigma_min;
    let max = args.max_triangles;
    for (family, sizes) in &mut options.sizes {
        sizes.retain(|&k| triangles(*family, k) <= max);
    }
    options.sizes.retain(|(_, s)| !s.is_empty());
    // Progress on stderr (the study takes minutes); stdout carries only the report.
    let report = run_scaling(&options, |p| {
        eprintln!(
            "  {:<22} {:<16} {}",
            p.truss,
            p.solver,
            p.step.map_or_else(
                || p.status.clone(),
                |s| format!("step median {:.1} µs", s.median_us)
            )
        );
    })
    .map_err(bench_error)?;
    let files = match &args.common.out {
        Some(dir) => write_scaling_figures(&report, dir)?,
        None => Vec::new(),
    };
    let json = ScalingJson {
        scaling: report,
        files,
    };
    args.common.print(out, &json, || scaling_text(&json))
}

/// Triangles of generator `family` at parameter `k`.
fn triangles(family: Family, k: usize) -> usize {
    match family {
        Family::Strip => k,
        Family::Lattice => k * (k + 1) / 2,
        Family::OctahedronChain => 4 + 3 * k.saturating_sub(1),
    }
}

/// The human-readable scaling report.
pub fn scaling_text(j: &ScalingJson) -> String {
    let r = &j.scaling;
    let mut s =
        String::from("scaling study: nominal-pose step, median over the timed solves (µs)\n");
    let mut t = Table::new(
        &[
            "truss",
            "triangles",
            "DN",
            "solver",
            "solve med",
            "solve p99",
            "step med",
            "iters",
            "status",
        ],
        &[false, true, true, false, true, true, true, true, false],
    );
    for p in &r.points {
        t.row(vec![
            p.truss.clone(),
            p.triangles.to_string(),
            p.num_coords.to_string(),
            p.solver.clone(),
            p.solve.map_or_else(|| "-".into(), |s| us(s.median_us)),
            p.solve.map_or_else(|| "-".into(), |s| us(s.p99_us)),
            p.step.map_or_else(|| "-".into(), |s| us(s.median_us)),
            p.iterations
                .map_or_else(|| "-".into(), |i| format!("{}", i.median)),
            p.skipped.clone().unwrap_or_else(|| p.status.clone()),
        ]);
    }
    s += &t.render(2);
    s += "\ngrowth exponents (time ∝ triangles^k, log–log least squares):\n";
    let mut t = Table::new(
        &[
            "family",
            "solver",
            "k (solve)",
            "k (step)",
            "points",
            "triangles",
        ],
        &[false, false, true, true, true, false],
    );
    for f in r.fits.iter().filter(|f| f.time == "solve") {
        let step = r
            .fits
            .iter()
            .find(|g| g.time == "step" && g.family == f.family && g.solver == f.solver);
        t.row(vec![
            f.family.as_str().into(),
            f.solver.clone(),
            format!("{:.2}", f.exponent),
            step.map_or_else(|| "-".into(), |g| format!("{:.2}", g.exponent)),
            f.points.to_string(),
            format!("{}–{}", f.triangles.0, f.triangles.1),
        ]);
    }
    s += &t.render(2);
    s += "sparse factorisation: ";
    s += &r
        .sparse_factorisation
        .iter()
        .map(|(n, sp)| format!("{n} {}", if *sp { "yes" } else { "no (dense)" }))
        .collect::<Vec<_>>()
        .join(", ");
    s.push('\n');
    for f in &j.files {
        s += &format!("wrote {}\n", f.display());
    }
    s
}

fn suite_error(e: SuiteError) -> CliError {
    match e {
        SuiteError::Opt(o) => o.into(),
        SuiteError::Model(m) => CliError::Model(m),
        SuiteError::Solver(s) => CliError::UnknownSolver(s),
        SuiteError::Track(t) => CliError::Track(t),
        SuiteError::Bench(b) => bench_error(b),
        other => CliError::Input {
            message: other.to_string(),
        },
    }
}

fn run_suite_cli(
    args: &BenchArgs,
    solvers: Vec<String>,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    if !(args.time_limit_ms.is_finite() && args.time_limit_ms > 0.0) {
        return Err(CliError::Input {
            message: "--time-limit-ms must be positive".into(),
        });
    }
    if args.suite_repeats == 0 {
        return Err(CliError::Input {
            message: "--suite-repeats must be at least 1".into(),
        });
    }
    if let Some(bad) = args.subset.iter().find(|s| !SUBSETS.contains(&s.as_str())) {
        return Err(suite_error(SuiteError::UnknownSubset { name: bad.clone() }));
    }
    let mut library = LibraryOptions {
        max_failures: args.max_failures,
        ..LibraryOptions::default()
    };
    if !args.suite_trusses.is_empty() {
        for t in &args.suite_trusses {
            truss_model::named(t)?;
        }
        library.paper_trusses = args.suite_trusses.clone();
        library.boundary_trusses = args.suite_trusses.clone();
    }
    let options = SuiteOptions {
        subsets: args.subset.clone(),
        library,
        problem_files: args.problems.clone(),
        run: RunOptions {
            repeats: args.suite_repeats,
            time_limit: Duration::from_secs_f64(args.time_limit_ms / 1e3),
            size_cap: args.size_cap,
            multistart: args.multistart,
            ..RunOptions::default()
        },
        solvers,
        rollouts: (!args.no_rollouts).then(RolloutOptions::default),
        write_problems: args.write_problems.clone(),
        ..SuiteOptions::default()
    };
    // Progress on stderr, one bar per stage; stdout carries only the report.
    let bar = std::cell::RefCell::new(ProgressBar::hidden());
    let quiet = args.quiet;
    let progress = |p: Progress<'_>| match p {
        Progress::Stage { name, total } => {
            let new = if quiet {
                ProgressBar::hidden()
            } else {
                ProgressBar::new(total as u64)
            };
            if let Ok(style) = ProgressStyle::with_template(
                "{prefix:>14} [{bar:30}] {pos}/{len} ({elapsed}) {msg}",
            ) {
                new.set_style(style.progress_chars("=> "));
            }
            new.set_prefix(name.to_string());
            let old = bar.replace(new);
            old.finish_and_clear();
        }
        Progress::Item { name } => {
            let b = bar.borrow();
            b.set_message(name.to_string());
            b.inc(1);
        }
    };
    let result = run_suite_with(&options, &progress);
    bar.borrow().finish_and_clear();
    let mut report = result.map_err(suite_error)?;
    if let Some(dir) = &args.common.out {
        let files = write_suite_files(&report, dir).map_err(suite_error)?;
        report.files.extend(files);
    }
    if let Some(doc) = &args.update_doc {
        update_doc(doc, &suite_markdown(&report))?;
    }
    args.common.print(out, &report, || suite_text(&report))
}

/// Markers of the generated part of docs/benchmarks.md.
const DOC_BEGIN: &str = "<!-- suite:begin -->";
const DOC_END: &str = "<!-- suite:end -->";

fn update_doc(path: &std::path::Path, generated: &str) -> Result<(), CliError> {
    let bad = |message: String| CliError::Input {
        message: format!("--update-doc {}: {message}", path.display()),
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let (Some(a), Some(b)) = (text.find(DOC_BEGIN), text.find(DOC_END)) else {
        return Err(bad(format!("no {DOC_BEGIN} … {DOC_END} lines")));
    };
    if b < a {
        return Err(bad(format!("{DOC_END} before {DOC_BEGIN}")));
    }
    let new = format!("{}{DOC_BEGIN}\n{generated}{}", &text[..a], &text[b..]);
    std::fs::write(path, new).map_err(|e| bad(e.to_string()))
}

/// The run's tables in Markdown, for docs/benchmarks.md.
pub fn suite_markdown(r: &SuiteReport) -> String {
    let mut s = format!(
        "Library version {}, {} problems ({}); {} CPUs visible, one thread; time limit {} ms \
         per solve, size cap {} triangles, median of {} timed solves, {} extra starts for the \
         best known objectives. Generated by the command above; times are from a shared \
         machine and vary between runs, the success columns do not.\n",
        r.suite_version,
        r.problems,
        r.subsets.join(", "),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        r.time_limit_ms,
        r.size_cap,
        r.repeats,
        r.multistart
    );
    let sections = suite_sections(r, "All subsets", |sub| {
        format!(
            "Subset `{}`: {} problems, {} skipped (size cap), {} proven infeasible, {} without \
             a reference",
            sub.subset, sub.problems, sub.skipped, sub.infeasible, sub.no_reference
        )
    });
    for (title, backends) in sections {
        s += &format!(
            "\n#### {title}\n\n| backend | problems | unsupported | accuracy | success | \
             claimed, unverified | shifted geo. mean (µs) | wins | ρ(1) | median iterations |\n\
             |---|---:|---:|---|---:|---:|---:|---:|---:|---:|\n"
        );
        for b in backends {
            for a in &b.accuracies {
                s += &markdown_row(&accuracy_cells(b, a, true));
            }
        }
    }
    if let Some(rollouts) = &r.rollouts {
        s += "\n#### Closed-loop rollouts\n\n| backend | square runs | completed | halted \
              periods | mean RMSE (mm) | runs with σ < σ_min | radial pushes | halted periods | \
              periods with σ < σ_min | smallest σ_crit |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
        for o in rollouts {
            s += &markdown_row(&rollout_cells(o));
        }
    }
    s
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.digits$}"))
}

fn markdown_row(cells: &[String]) -> String {
    format!("| {} |\n", cells.join(" | "))
}

/// The report's sections: every subset together (titled `all`), then each subset.
fn suite_sections<'a>(
    r: &'a SuiteReport,
    all: &str,
    title: impl Fn(&SubsetSummary) -> String,
) -> Vec<(String, &'a [BackendSummary])> {
    std::iter::once((all.to_string(), r.backends.as_slice()))
        .chain(
            r.by_subset
                .iter()
                .map(|sub| (title(sub), sub.backends.as_slice())),
        )
        .collect()
}

/// One row of a backend's results at one accuracy: solver, problems, unsupported, accuracy,
/// success, claimed-but-unverified, shifted geometric mean, wins, ρ(1), median iterations
/// (`markdown` spells the accuracy and the percentage for the docs' tables).
fn accuracy_cells(b: &BackendSummary, a: &AccuracySummary, markdown: bool) -> [String; 10] {
    let profile: Vec<(f64, f64)> = a.profile.iter().map(|p| (p[0], p[1])).collect();
    let success = 100.0 * a.success_rate;
    [
        b.solver.clone(),
        b.problems.to_string(),
        b.unsupported.to_string(),
        if markdown {
            format!("{} ({:.0e})", a.accuracy, a.tol)
        } else {
            format!("{} {:.0e}", a.accuracy, a.tol)
        },
        if markdown {
            format!("{success:.1} %")
        } else {
            format!("{success:.1}%")
        },
        a.claimed_unverified.to_string(),
        cell(a.shifted_geomean_us, 1),
        a.wins.to_string(),
        format!("{:.2}", profile_at(&profile, 1.0)),
        b.iterations
            .map_or_else(|| "-".into(), |i| format!("{}", i.median)),
    ]
}

/// One closed-loop rollout row (the columns of both reports' rollout tables).
fn rollout_cells(o: &RolloutSummary) -> [String; 10] {
    [
        o.solver.clone(),
        o.square_runs.to_string(),
        o.completed_runs.to_string(),
        o.square_halted_steps.to_string(),
        cell(o.rmse_mm, 2),
        o.square_barrier_violations.to_string(),
        o.radial_runs.to_string(),
        o.radial_halted_steps.to_string(),
        o.radial_barrier_violations.to_string(),
        format!("{:.4}", o.sigma_min_seen),
    ]
}

/// The human-readable report.
pub fn suite_text(r: &SuiteReport) -> String {
    let mut s = format!(
        "truss bench --suite (library version {}): {} problems in {}; time limit {} ms per \
         solve, size cap {} triangles, median of {} timed solves\n\
         success = every constraint within tol and objective within tol (relative) of the best \
         known; time = shifted geometric mean (shift {} µs), failures charged the limit\n",
        r.suite_version,
        r.problems,
        r.subsets.join(", "),
        r.time_limit_ms,
        r.size_cap,
        r.repeats,
        r.time_shift_us
    );
    let sections = suite_sections(r, "all subsets", |sub| {
        format!(
            "{} ({} problems, {} skipped, {} proven infeasible, {} without reference)",
            sub.subset, sub.problems, sub.skipped, sub.infeasible, sub.no_reference
        )
    });
    for (title, backends) in sections {
        s += &format!("\n{title}:\n");
        let mut t = Table::new(
            &[
                "solver",
                "problems",
                "unsup",
                "accuracy",
                "success",
                "claimed≠ok",
                "sgm µs",
                "wins",
                "ρ(1)",
                "iters med",
            ],
            &[false, true, true, false, true, true, true, true, true, true],
        );
        for b in backends {
            for a in &b.accuracies {
                t.row(accuracy_cells(b, a, false).to_vec());
            }
        }
        s += &t.render(2);
    }
    if let Some(rollouts) = &r.rollouts {
        s += "\nclosed-loop rollouts (failures injected mid-run):\n";
        let mut t = Table::new(
            &[
                "solver",
                "square",
                "completed",
                "halted",
                "RMSE mm",
                "σ<σmin runs",
                "radial",
                "halted",
                "σ<σmin steps",
                "min σ",
            ],
            &[false, true, true, true, true, true, true, true, true, true],
        );
        for o in rollouts {
            t.row(rollout_cells(o).to_vec());
        }
        s += &t.render(2);
    }
    for f in &r.files {
        s += &format!("wrote {}\n", f.display());
    }
    s
}
