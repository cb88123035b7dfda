//! `truss workspace`: the workspace of the target vertex by radial sweeps and by the
//! reachability program, per roller failure, and the DTCBF against the fixed threshold
//! (docs/conventions.md §4–5; [`crate::analysis`]).
//!
//! The failure sets are the `--failures` scope (single failures by default), or, with
//! `--broken R,..`, the nominal robot and exactly that set (1-based labels; bad, repeated
//! or missing labels are one-line errors; `--broken` with an explicit `--failures` is a
//! usage error). The set is reported under `broken` of each method, labelled like every
//! failure set ("R1+R4").

use std::collections::BTreeMap;
use std::io::Write;
use std::time::Instant;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use solvers::truss_opt::defaults;
use solvers::truss_opt::Prediction;
use truss_model::Truss;

use super::CommonArgs;
use crate::analysis::plots::write_figures;
use crate::analysis::{
    analyse, default_reach_solver, fallbacks_for, job_count, set_label, AnalysisError,
    BarrierChoice, DirectionSweep, FailureScope, Method, MethodResult, ReachConfig, RegionLike,
    SweepConfig, VerticalMotion, WorkspaceAnalysis, WorkspaceConfig,
};
use crate::cli::CliError;

/// Arguments of `truss workspace`.
#[derive(Debug, Clone, Args)]
pub struct WorkspaceArgs {
    /// Truss selection and output options (`--out DIR`: figures as SVG and PNG, CSV data).
    #[command(flatten)]
    pub common: CommonArgs,
    /// Rigidity guard of the sweep: the DTCBF, the paper's fixed threshold, or both (every
    /// region with the DTCBF, plus the threshold sweep of the nominal robot to compare)
    #[arg(long, value_enum, default_value = "both")]
    pub barrier: BarrierChoice,
    /// Workspace method: the paper's radial sweep, the reachability program, or both
    #[arg(long, value_enum, default_value = "both")]
    pub method: Method,
    /// Number of directions, uniformly spread
    #[arg(long, default_value_t = 72, allow_negative_numbers = true)]
    pub directions: usize,
    /// Failure sets besides the nominal robot (not with --broken)
    #[arg(long, value_enum, default_value = "single")]
    pub failures: FailureScope,
    /// Broken rollers ([`super::BROKEN_HELP`]): exactly this failure set is analysed besides
    /// the nominal robot, instead of the --failures scope.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "R,..",
        conflicts_with = "failures",
        allow_hyphen_values = true,
        help = format!("{}: the one failure set analysed besides the nominal robot, instead of the --failures scope (no single failures, ranking or cumulative sets); reported as `broken`", super::BROKEN_HELP)
    )]
    pub broken: Vec<usize>,
    /// Backend of the sweep's control steps ([`super::solver_help`]).
    #[arg(long, value_name = "NAME", default_value = solvers::DEFAULT_BACKEND, help = format!("{}; it solves the sweep's control steps", super::solver_help()))]
    pub solver: String,
    /// Backends tried, cold-started, on a sweep step the main backend does not solve:
    /// comma-separated names, `others` ([`solvers::fallback_order`] without the main one) or
    /// `none`.
    #[arg(long, value_name = "NAMES", default_value = "others", help = format!("Backends tried, cold-started, on a sweep step the main backend does not solve: comma-separated names, `others` ({} but the main one) or `none`", solvers::fallback_order("").join(", ")))]
    pub fallback: String,
    /// End a sweep direction on a step no backend solves to optimality, even when one
    /// returned a verified-feasible step (by default such a step is taken)
    #[arg(long)]
    pub require_optimal: bool,
    /// Backend of the reachability program
    #[arg(long = "reach-solver", value_name = "NAME", default_value = default_reach_solver())]
    pub reach_solver: String,
    /// DTCBF pose prediction ([`super::PREDICTION_HELP`]).
    #[arg(long, value_name = "PREDICTION", default_value_t = Prediction::default(), value_parser = super::control_args::prediction_parser(), help = super::PREDICTION_HELP)]
    pub prediction: Prediction,
    /// 3D only: the target's z free (projection onto the horizontal plane) or held (slice)
    #[arg(long, value_enum, default_value = "free")]
    pub vertical: VerticalMotion,
    /// Rigidity margin σ_min ([`super::SIGMA_MIN_HELP`]) of the barrier, the threshold and the
    /// reachability program.
    #[arg(long = "sigma-min", default_value_t = defaults::SIGMA_MIN, allow_negative_numbers = true, help = format!("{} (barrier, threshold and reach)", super::SIGMA_MIN_HELP))]
    pub sigma_min: f64,
    /// DTCBF decay rate α ∈ (0, 1]
    #[arg(long, default_value_t = defaults::ALPHA, allow_negative_numbers = true)]
    pub alpha: f64,
    /// Leave out the edge-length bounds L ≥ L_min (the paper's problem has none)
    #[arg(long = "no-length-bounds")]
    pub no_length_bounds: bool,
    /// Add the roller speed limit |ḋ| ≤ ḋ_max to every sweep step
    #[arg(long = "speed-limit")]
    pub speed_limit: bool,
    /// Keep non-adjacent tubes at least this far apart (m): in every sweep step (the
    /// clearance piece) and in every configuration of the reachability program
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    pub clearance: Option<f64>,
    /// Stop a direction at this distance (m) [default: a bound no configuration exceeds:
    /// the half-perimeter path length from a fully fixed vertex to the target, plus their
    /// nominal distance]
    #[arg(long = "max-distance", value_name = "M", allow_negative_numbers = true)]
    pub max_distance: Option<f64>,
    /// End a sweep direction when the realised target displacement of a step differs from
    /// the commanded one by more than this fraction of the step length
    #[arg(
        long,
        value_name = "FRACTION",
        default_value_t = 0.5,
        allow_negative_numbers = true
    )]
    pub deviation: f64,
    /// Direction index (0 … N−1) of the example σ_crit trajectory [default: the direction
    /// where the DTCBF gains most over the threshold]
    #[arg(
        long = "example-direction",
        value_name = "K",
        allow_negative_numbers = true
    )]
    pub example_direction: Option<usize>,
    /// Largest number of continuation laps of the reachability program
    #[arg(long, default_value_t = ReachConfig::default().laps, allow_negative_numbers = true)]
    pub laps: usize,
    /// Random starts per direction of the reachability program
    #[arg(
        long = "random-starts",
        default_value_t = ReachConfig::default().random_starts,
        allow_negative_numbers = true
    )]
    pub random_starts: usize,
    /// No progress bar
    #[arg(long)]
    pub quiet: bool,
}

impl WorkspaceArgs {
    /// The fallback backends `--fallback` names (checked by the analysis's validation).
    pub fn fallbacks(&self) -> Vec<String> {
        match self.fallback.trim() {
            "others" => fallbacks_for(&self.solver),
            "none" | "" => Vec::new(),
            list => list
                .split(',')
                .map(|n| n.trim().to_string())
                .filter(|n| !n.is_empty())
                .collect(),
        }
    }

    /// The analysis settings these options describe.
    pub fn config(&self) -> WorkspaceConfig {
        WorkspaceConfig {
            sweep: SweepConfig {
                directions: self.directions,
                prediction: self.prediction,
                vertical: self.vertical,
                sigma_min: self.sigma_min,
                alpha: self.alpha,
                length_bounds: !self.no_length_bounds,
                speed_limit: self.speed_limit,
                clearance: self.clearance,
                max_distance: self.max_distance,
                deviation: self.deviation,
                solver: self.solver.clone(),
                fallbacks: self.fallbacks(),
                accept_feasible: !self.require_optimal,
                ..SweepConfig::default()
            },
            reach: ReachConfig {
                laps: self.laps,
                random_starts: self.random_starts,
                solver: self.reach_solver.clone(),
                ..ReachConfig::default()
            },
            barriers: self.barrier,
            method: self.method,
            failures: self.failures,
            broken: (!self.broken.is_empty()).then(|| self.broken.clone()),
            example_direction: self.example_direction,
        }
    }
}

/// One region in the report.
#[derive(Debug, Clone, Serialize)]
pub struct RegionReport {
    /// Failed rollers, 1-based ("[]" for the nominal robot).
    pub rollers: Vec<usize>,
    /// "nominal", "R1", "R2+R3", …
    pub label: String,
    /// Area (m²).
    pub area_m2: f64,
    /// 100 · area / nominal area of the same method.
    pub preserved_pct: f64,
    /// End points (x, y) in direction order (m).
    pub boundary: Vec<[f64; 2]>,
    /// How the directions ended: stop reasons (sweep) or best sources (reach), with counts;
    /// for the sweep also `rescued_steps`, the steps a fallback backend solved, and
    /// `unconverged_steps`, the verified-feasible steps no backend solved to optimality.
    pub outcomes: BTreeMap<String, usize>,
}

/// One method in the report.
#[derive(Debug, Clone, Serialize)]
pub struct MethodReport {
    /// The nominal robot.
    pub nominal: RegionReport,
    /// Single failures, R1 first.
    pub single: Vec<RegionReport>,
    /// Roller labels, least to most severe single failure.
    pub ranking: Vec<usize>,
    /// Cumulative sets.
    pub cumulative: Vec<RegionReport>,
    /// The order the cumulative sets follow.
    pub cumulative_order: Vec<usize>,
    /// Smallest preserved percentage over the single failures (null without them).
    pub worst_single_preserved_pct: Option<f64>,
    /// The failure set of `--broken` (only with it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub broken: Option<RegionReport>,
}

/// One direction where the DTCBF stops sooner.
#[derive(Debug, Clone, Serialize)]
pub struct SoonerReport {
    /// Direction angle (degrees).
    pub angle_deg: f64,
    /// DTCBF distance (m).
    pub dtcbf_reach_m: f64,
    /// Threshold distance (m).
    pub threshold_reach_m: f64,
    /// Why the DTCBF sweep stopped.
    pub dtcbf_stop: String,
    /// Why the threshold sweep stopped.
    pub threshold_stop: String,
}

/// The DTCBF against the threshold.
#[derive(Debug, Clone, Serialize)]
pub struct ComparisonReport {
    /// DTCBF area (m²).
    pub dtcbf_area_m2: f64,
    /// Threshold area (m²).
    pub threshold_area_m2: f64,
    /// dtcbf / threshold.
    pub ratio: f64,
    /// 100 · (ratio − 1).
    pub increase_pct: f64,
    /// Threshold region boundary (m).
    pub threshold_boundary: Vec<[f64; 2]>,
    /// Directions where the DTCBF stops sooner (by more than 1 mm).
    pub dtcbf_sooner: Vec<SoonerReport>,
    /// Example direction: angle (degrees).
    pub example_angle_deg: f64,
    /// σ_crit along the example DTCBF sweep, one value per period from t = 0.
    pub example_dtcbf_sigma: Vec<f64>,
    /// σ_crit along the example threshold sweep.
    pub example_threshold_sigma: Vec<f64>,
    /// Smallest σ_crit over every DTCBF direction.
    pub dtcbf_sigma_min_seen: f64,
    /// σ_min.
    pub sigma_min: f64,
}

/// The `--json` report of `truss workspace`.
#[derive(Debug, Clone, Serialize)]
pub struct WorkspaceReport {
    /// Truss name.
    pub truss: String,
    /// Backend of the sweep steps.
    pub solver: String,
    /// Backend of the reachability program.
    pub reach_solver: String,
    /// Number of directions.
    pub directions: usize,
    /// Which region `area_m2` and `boundary` describe, e.g. "sweep, dtcbf, nominal".
    pub main_region: String,
    /// Area of the main region (m²).
    pub area_m2: f64,
    /// Boundary of the main region, end points in direction order (m).
    pub boundary: Vec<[f64; 2]>,
    /// The radial sweep (null when not run).
    pub sweep: Option<MethodReport>,
    /// The reachability program (null when not run).
    pub reach: Option<MethodReport>,
    /// DTCBF against threshold (null unless `--barrier both`).
    pub barrier_comparison: Option<ComparisonReport>,
    /// Wall time (s).
    pub runtime_s: f64,
    /// Files written with `--out`.
    pub files: Vec<String>,
}

fn points(b: Vec<(f64, f64)>) -> Vec<[f64; 2]> {
    b.into_iter().map(|(x, y)| [x, y]).collect()
}

fn region_report<R: RegionLike>(
    method: &MethodResult<R>,
    r: &R,
    outcomes: BTreeMap<String, usize>,
) -> RegionReport {
    RegionReport {
        rollers: r.rollers().to_vec(),
        label: set_label(r.rollers()),
        area_m2: r.area_m2(),
        preserved_pct: method.preserved_pct(r),
        boundary: points(r.boundary()),
        outcomes,
    }
}

fn count<I: IntoIterator<Item = String>>(items: I) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for i in items {
        *m.entry(i).or_insert(0) += 1;
    }
    m
}

fn method_report<R: RegionLike>(
    method: &MethodResult<R>,
    outcomes: &dyn Fn(&R) -> BTreeMap<String, usize>,
) -> MethodReport {
    let single: Vec<RegionReport> = method
        .single
        .iter()
        .map(|r| region_report(method, r, outcomes(r)))
        .collect();
    MethodReport {
        nominal: region_report(method, &method.nominal, outcomes(&method.nominal)),
        worst_single_preserved_pct: single.iter().map(|r| r.preserved_pct).reduce(f64::min),
        single,
        ranking: method.ranking.clone(),
        cumulative: method
            .cumulative
            .iter()
            .map(|r| region_report(method, r, outcomes(r)))
            .collect(),
        cumulative_order: method.cumulative_order.clone(),
        broken: method
            .broken
            .as_ref()
            .map(|r| region_report(method, r, outcomes(r))),
    }
}

fn report(
    truss: &Truss,
    args: &WorkspaceArgs,
    a: &WorkspaceAnalysis,
    runtime_s: f64,
    files: Vec<String>,
) -> WorkspaceReport {
    let sweep = a.sweep.as_ref().map(|m| {
        method_report(m, &|r| {
            let mut c = count(r.directions.iter().map(|d| d.stop.describe()));
            let steps: [(&str, fn(&DirectionSweep) -> usize); 2] = [
                ("rescued_steps", |d| d.rescued),
                ("unconverged_steps", |d| d.unconverged),
            ];
            for (key, of) in steps {
                let n: usize = r.directions.iter().map(of).sum();
                if n > 0 {
                    c.insert(key.to_string(), n);
                }
            }
            c
        })
    });
    let reach = a
        .reach
        .as_ref()
        .map(|m| method_report(m, &|r| count(r.directions.iter().map(|d| d.source.name()))));
    let (main_region, area_m2, boundary) = match (&sweep, &reach) {
        (Some(s), _) => (
            format!("sweep, {}, nominal", a.barrier.as_str()),
            s.nominal.area_m2,
            s.nominal.boundary.clone(),
        ),
        (None, Some(r)) => (
            "reach, nominal".to_string(),
            r.nominal.area_m2,
            r.nominal.boundary.clone(),
        ),
        (None, None) => (String::new(), 0.0, Vec::new()),
    };
    let barrier_comparison = a.comparison.as_ref().map(|c| {
        let k = c.example_direction;
        ComparisonReport {
            dtcbf_area_m2: c.dtcbf.area_m2,
            threshold_area_m2: c.threshold.area_m2,
            ratio: c.ratio,
            increase_pct: c.increase_pct,
            threshold_boundary: points(c.threshold.boundary()),
            dtcbf_sooner: c
                .dtcbf_sooner
                .iter()
                .map(|s| SoonerReport {
                    angle_deg: s.angle_deg,
                    dtcbf_reach_m: s.dtcbf_reach,
                    threshold_reach_m: s.threshold_reach,
                    dtcbf_stop: s.dtcbf_stop.clone(),
                    threshold_stop: s.threshold_stop.clone(),
                })
                .collect(),
            example_angle_deg: c.dtcbf.directions[k].angle_deg,
            example_dtcbf_sigma: c.dtcbf.directions[k].sigma_trace.clone(),
            example_threshold_sigma: c.threshold.directions[k].sigma_trace.clone(),
            dtcbf_sigma_min_seen: c.dtcbf_sigma_min_seen,
            sigma_min: args.sigma_min,
        }
    });
    WorkspaceReport {
        truss: truss.name().to_string(),
        solver: args.solver.clone(),
        reach_solver: args.reach_solver.clone(),
        directions: a.directions,
        main_region,
        area_m2,
        boundary,
        sweep,
        reach,
        barrier_comparison,
        runtime_s,
        files,
    }
}

impl From<AnalysisError> for CliError {
    fn from(e: AnalysisError) -> Self {
        match e {
            AnalysisError::Model(m) => CliError::Model(m),
            AnalysisError::Opt(o) => CliError::Opt(o),
            AnalysisError::Solver(s) => CliError::UnknownSolver(s),
            other => CliError::Input {
                message: other.to_string(),
            },
        }
    }
}

/// Run `truss workspace`.
pub fn run(args: &WorkspaceArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
    let config = args.config();
    if let Some(k) = args.example_direction {
        if k >= args.directions {
            return Err(CliError::Input {
                message: format!(
                    "--example-direction {k}: there are {} directions (0 … {})",
                    args.directions,
                    args.directions.saturating_sub(1)
                ),
            });
        }
    }
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(job_count(&truss, &config))
    };
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} direction jobs ({elapsed})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(format!("workspace of {}", truss.name()));
    let t0 = Instant::now();
    let analysis = analyse(&truss, &config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let runtime_s = t0.elapsed().as_secs_f64();
    let mut written = Vec::new();
    if let Some(dir) = &args.common.out {
        written = write_figures(dir, &truss, &analysis, config.sweep.dt, args.sigma_min)?
            .into_iter()
            .map(|p| p.display().to_string())
            .collect();
    }
    let report = report(&truss, args, &analysis, runtime_s, written);
    args.common.print(out, &report, || text(&report))
}

/// "  R1+R4 failed     1.234 m²   56.7 % preserved".
fn region_line(r: &RegionReport) -> String {
    format!(
        "  {:<14} {:>8.3} m²  {:>5.1} % preserved\n",
        format!("{} failed", r.label),
        r.area_m2,
        r.preserved_pct
    )
}

fn method_text(truss: &str, name: &str, m: &MethodReport) -> String {
    let mut s = format!("{name}: nominal {:.3} m²\n", m.nominal.area_m2);
    for r in &m.single {
        s += &region_line(r);
    }
    let testbed = truss == "testbed-2d";
    if !m.ranking.is_empty() {
        let ranking: Vec<String> = m.ranking.iter().map(|l| l.to_string()).collect();
        let paper = if testbed {
            " (paper, hardware: 4, 3, 1, 5, 6, 2)"
        } else {
            ""
        };
        s += &format!(
            "  ranking by impact, least to most severe: {}{paper}\n",
            ranking.join(", ")
        );
    }
    if let Some(w) = m.worst_single_preserved_pct {
        let paper = if testbed { " (paper: > 62 %)" } else { "" };
        s += &format!("  worst single failure preserves {w:.1} %{paper}\n");
    }
    if !m.cumulative.is_empty() {
        let order: Vec<String> = m.cumulative_order.iter().map(|l| l.to_string()).collect();
        s += &format!("  cumulative failures in the order {}:\n", order.join(", "));
        for r in &m.cumulative {
            s += &region_line(r);
        }
    }
    if let Some(r) = &m.broken {
        s += &region_line(r);
    }
    let outcomes: Vec<String> = m
        .nominal
        .outcomes
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    s += &format!("  nominal directions: {}\n", outcomes.join(", "));
    s
}

fn text(r: &WorkspaceReport) -> String {
    let mut s = format!(
        "workspace of {} ({} directions; steps {}, reach {}): {:.3} m² ({}), {:.1} s\n",
        r.truss, r.directions, r.solver, r.reach_solver, r.area_m2, r.main_region, r.runtime_s
    );
    if let Some(m) = &r.sweep {
        s += &method_text(&r.truss, "radial sweep", m);
    }
    if let Some(m) = &r.reach {
        s += &method_text(&r.truss, "reachability program", m);
    }
    if let Some(c) = &r.barrier_comparison {
        s += &format!(
            "DTCBF {:.3} m² against fixed threshold {:.3} m²: ratio {:.3} ({:+.1} %{}); smallest σ_crit under the DTCBF {:.6} (σ_min {})\n",
            c.dtcbf_area_m2,
            c.threshold_area_m2,
            c.ratio,
            c.increase_pct,
            match r.truss.as_str() {
                "testbed-2d" => "; paper: +69 %",
                "octahedron-3d" => "; paper: +41 %",
                _ => "",
            },
            c.dtcbf_sigma_min_seen,
            c.sigma_min
        );
        if c.dtcbf_sooner.is_empty() {
            s += "  the DTCBF stops sooner in no direction\n";
        } else {
            s += &format!(
                "  the DTCBF stops sooner in {} directions:\n",
                c.dtcbf_sooner.len()
            );
            for d in &c.dtcbf_sooner {
                s += &format!(
                    "    {:>5.1}°: DTCBF {:.3} m ({}), threshold {:.3} m ({})\n",
                    d.angle_deg,
                    d.dtcbf_reach_m,
                    d.dtcbf_stop,
                    d.threshold_reach_m,
                    d.threshold_stop
                );
            }
        }
        s += &format!("  example trajectory: {:.0}°\n", c.example_angle_deg);
    }
    for f in &r.files {
        s += &format!("wrote {f}\n");
    }
    s
}
