//! Scaling study: per-step solve time against truss size, per backend, for 2D strips, 2D
//! lattices and 3D octahedron chains, with a power law fitted per backend and family.
//!
//! Each point is the nominal-pose step of one truss (the first step of its square path: the
//! target heads for the first corner at the default target speed), solved from zero `repeats` times
//! after one untimed solve, or fewer when the point's time allowance runs out (at least 3).
//! A backend whose median *step* time at some size exceeds the per-point budget is not run at
//! the larger sizes of that family; those points are listed as skipped, with the reason.
//!
//! **Barrier margin.** σ_crit at the nominal pose falls as the generated trusses grow
//! (strip-51: 0.011, below the default σ_min = 0.05), so with the default margin a long
//! strip's nominal step starts *inside* the barrier's forbidden region and is a hard,
//! barrier-active nonconvex problem, not the routine step the testbed's nominal is. Each
//! point therefore uses σ_min = min(σ_min, ½ σ_crit(x_nominal)): the DTCBF is in the problem
//! and evaluated (SVDs included) but, as at the testbed's nominal pose, not binding. The
//! margin used is reported per point.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::cases::nominal_case;
use super::measure::CaseTiming;
use super::report::uses_sparse_factorisation;
use super::stats::{IterationSummary, TimeSummary};
use super::BenchError;
use crate::control::controller::ControllerConfig;
use crate::figures::{loglog_fit, Axes, FigureError, LegendPosition, Series};

/// A truss family of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// `strip-N`, N triangles.
    Strip,
    /// `lattice-K`, K(K+1)/2 triangles.
    Lattice,
    /// `octahedron-chain-N`, 4 + 3(N − 1) triangles.
    OctahedronChain,
}

impl Family {
    /// Generator prefix ("strip", "lattice", "octahedron-chain").
    pub fn as_str(self) -> &'static str {
        match self {
            Family::Strip => "strip",
            Family::Lattice => "lattice",
            Family::OctahedronChain => "octahedron-chain",
        }
    }
    /// Every family.
    pub const ALL: [Family; 3] = [Family::Strip, Family::Lattice, Family::OctahedronChain];

    /// Smallest truss (in triangles) in the fitted growth exponent: strips from 11 triangles,
    /// lattices from 10 (side 4), octahedron chains from one octahedron (4). Smaller trusses are
    /// measured and plotted, but their steps are dominated by fixed per-step costs, which
    /// would flatten the fitted power law (issue 14 fits strips over 11–1001 triangles and
    /// chains over 4–256).
    pub fn fit_min_triangles(self) -> usize {
        match self {
            Family::Strip => 11,
            Family::Lattice => 10,
            Family::OctahedronChain => 4,
        }
    }
}

/// What the study measures.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalingOptions {
    /// Backends.
    pub solvers: Vec<String>,
    /// (family, generator parameters in increasing size). Default: strips of 3–1001
    /// triangles, lattices of side 2–20 (3–210 triangles), chains of 1–85 octahedra (4–256
    /// triangles).
    pub sizes: Vec<(Family, Vec<usize>)>,
    /// Timed solves per point. Default 21.
    pub repeats: usize,
    /// Time allowance per point (s); at least 3 solves are timed anyway. Default 2 s.
    pub point_time: Duration,
    /// Per-point budget on the median step time: above it, larger sizes are skipped.
    /// Default 200 ms.
    pub budget: Duration,
    /// The controller's problem.
    pub controller: ControllerConfig,
}

impl Default for ScalingOptions {
    fn default() -> Self {
        Self {
            solvers: solvers::available().iter().map(|s| s.to_string()).collect(),
            sizes: vec![
                (Family::Strip, vec![3, 5, 11, 21, 51, 101, 201, 501, 1001]),
                (Family::Lattice, vec![2, 3, 5, 7, 10, 14, 20]),
                (Family::OctahedronChain, vec![1, 2, 4, 8, 16, 32, 64, 85]),
            ],
            repeats: 21,
            point_time: Duration::from_secs(2),
            budget: Duration::from_millis(200),
            controller: ControllerConfig::default(),
        }
    }
}

/// One (family, size, backend) point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScalingPoint {
    /// Family.
    pub family: Family,
    /// Truss name (e.g. "strip-101").
    pub truss: String,
    /// Triangles.
    pub triangles: usize,
    /// Pose coordinates D·N.
    pub num_coords: usize,
    /// Variables of the step problem.
    pub num_vars: usize,
    /// Backend.
    pub solver: String,
    /// Status of the first timed solve ("skipped" when not run).
    pub status: String,
    /// Backend call time (µs).
    pub solve: Option<TimeSummary>,
    /// Assembly + call + verification (µs).
    pub step: Option<TimeSummary>,
    /// Iterations.
    pub iterations: Option<IterationSummary>,
    /// σ_crit at the nominal pose.
    pub sigma_crit: f64,
    /// σ_min of the barrier at this point (module documentation).
    pub sigma_min: f64,
    /// Why the point was not measured.
    pub skipped: Option<String>,
}

/// A fitted growth exponent: time ∝ triangles^exponent.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GrowthFit {
    /// Family.
    pub family: Family,
    /// Backend.
    pub solver: String,
    /// Which time: "solve" or "step".
    pub time: String,
    /// Fitted exponent (log–log least squares over the measured points from
    /// [`Family::fit_min_triangles`] on).
    pub exponent: f64,
    /// Points in the fit.
    pub points: usize,
    /// Smallest and largest truss in the fit (triangles).
    pub triangles: (usize, usize),
}

/// The study's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScalingReport {
    /// Every point, measured or skipped.
    pub points: Vec<ScalingPoint>,
    /// Exponents per family and backend (solve and step times).
    pub fits: Vec<GrowthFit>,
    /// Per backend: whether it factorises sparse.
    pub sparse_factorisation: Vec<(String, bool)>,
    /// Per-point budget on the median step time (ms).
    pub budget_ms: f64,
}

/// Run the study; `progress` is called after each point (e.g. to print it).
pub fn run_scaling(
    options: &ScalingOptions,
    mut progress: impl FnMut(&ScalingPoint),
) -> Result<ScalingReport, BenchError> {
    let mut points = Vec::new();
    for (family, sizes) in &options.sizes {
        for name in &options.solvers {
            let mut solver = solvers::backend(name)?;
            let mut over: Option<String> = None;
            for &size in sizes {
                let truss = truss_model::named(&format!("{}-{size}", family.as_str()))?;
                let case = nominal_case(&truss, &[])?;
                let mut controller = options.controller.clone();
                controller.sigma_min = controller.sigma_min.min(0.5 * case.sigma_crit);
                let num_vars = case.problem(&truss, &controller)?.num_vars();
                let mut point = ScalingPoint {
                    family: *family,
                    truss: truss.name().to_string(),
                    triangles: truss.num_triangles(),
                    num_coords: truss.num_coords(),
                    num_vars,
                    solver: name.clone(),
                    status: "skipped".into(),
                    solve: None,
                    step: None,
                    iterations: None,
                    sigma_crit: case.sigma_crit,
                    sigma_min: controller.sigma_min,
                    skipped: over.clone(),
                };
                if over.is_none() {
                    let t = time_point(&truss, &case, &controller, options, solver.as_mut())?;
                    point.status = t.status;
                    point.solve = t.solve;
                    point.step = t.step;
                    point.iterations = t.iterations;
                    let budget_us = options.budget.as_secs_f64() * 1e6;
                    if let Some(s) = t.step.filter(|s| s.median_us > budget_us) {
                        over = Some(format!(
                            "over budget: median step {:.1} ms at {} > {:.0} ms",
                            s.median_us / 1e3,
                            truss.name(),
                            budget_us / 1e3
                        ));
                    }
                }
                progress(&point);
                points.push(point);
            }
        }
    }
    let mut fits = Vec::new();
    for (family, _) in &options.sizes {
        for name in &options.solvers {
            for time in ["solve", "step"] {
                let pts: Vec<(f64, f64)> = series_points(&points, *family, name, time)
                    .into_iter()
                    .filter(|&(t, _)| t >= family.fit_min_triangles() as f64)
                    .collect();
                if let Some((slope, _)) = crate::figures::fit_power_law(&pts) {
                    let lo = pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
                    let hi = pts.iter().map(|p| p.0).fold(0.0, f64::max);
                    fits.push(GrowthFit {
                        family: *family,
                        solver: name.clone(),
                        time: time.into(),
                        exponent: slope,
                        points: pts.len(),
                        triangles: (lo as usize, hi as usize),
                    });
                }
            }
        }
    }
    Ok(ScalingReport {
        points,
        fits,
        sparse_factorisation: options
            .solvers
            .iter()
            .map(|s| (s.clone(), uses_sparse_factorisation(s)))
            .collect(),
        budget_ms: options.budget.as_secs_f64() * 1e3,
    })
}

fn time_point(
    truss: &truss_model::Truss,
    case: &super::cases::StepCase,
    controller: &ControllerConfig,
    options: &ScalingOptions,
    solver: &mut dyn solvers::truss_opt::NlpSolver,
) -> Result<CaseTiming, BenchError> {
    // One untimed solve, then as many of `repeats` as fit in the point's allowance (≥ 3).
    let t0 = Instant::now();
    super::measure::time_case(truss, case, controller, solver, 1, 1)?;
    let one = t0.elapsed().as_secs_f64() / 2.0;
    let fit = (options.point_time.as_secs_f64() / one.max(1e-9)) as usize;
    let count = options.repeats.min(fit).max(3);
    super::measure::time_case(truss, case, controller, solver, 0, count)
}

/// (triangles, median µs) of one backend on one family, `time` "solve" or "step".
fn series_points(
    points: &[ScalingPoint],
    family: Family,
    solver: &str,
    time: &str,
) -> Vec<(f64, f64)> {
    points
        .iter()
        .filter(|p| p.family == family && p.solver == solver)
        .filter_map(|p| {
            let s = if time == "solve" { p.solve } else { p.step };
            s.map(|s| (p.triangles as f64, s.median_us))
        })
        .collect()
}

/// Write one log–log figure per family and time (`scaling-<family>-<time>.svg/png/csv`)
/// into `dir`, plus `scaling.csv` with every point; returns the files written.
pub fn write_scaling_figures(
    report: &ScalingReport,
    dir: &Path,
) -> Result<Vec<PathBuf>, FigureError> {
    let mut files = Vec::new();
    let families: Vec<Family> = Family::ALL
        .into_iter()
        .filter(|f| report.points.iter().any(|p| p.family == *f))
        .collect();
    let solvers: Vec<String> = report
        .sparse_factorisation
        .iter()
        .map(|(s, _)| s.clone())
        .collect();
    for family in families {
        for time in ["solve", "step"] {
            let series: Vec<Series> = solvers
                .iter()
                .map(|s| Series::new(s.clone(), series_points(&report.points, family, s, time)))
                .filter(|s| s.points.len() >= 2)
                .collect();
            if series.is_empty() {
                continue;
            }
            let what = if time == "solve" {
                "backend call"
            } else {
                "whole step (assembly + call + verification)"
            };
            let fig = loglog_fit(
                dir,
                &format!("scaling-{}-{time}", family.as_str()),
                &format!("{} trusses: median {what} per step", family.as_str()),
                &series,
                &Axes::new("triangles", "median time per step (µs)")
                    .with_legend(LegendPosition::UpperLeft),
            )?;
            files.extend([fig.files.svg, fig.files.png, fig.files.csv]);
        }
    }
    let rows: Vec<Vec<String>> = report
        .points
        .iter()
        .map(|p| {
            let t = |s: Option<TimeSummary>, f: fn(&TimeSummary) -> f64| {
                s.map_or_else(String::new, |s| format!("{}", f(&s)))
            };
            vec![
                p.family.as_str().to_string(),
                p.truss.clone(),
                p.triangles.to_string(),
                p.num_coords.to_string(),
                p.num_vars.to_string(),
                p.solver.clone(),
                p.status.clone(),
                t(p.solve, |s| s.median_us),
                t(p.solve, |s| s.p99_us),
                t(p.step, |s| s.median_us),
                p.iterations
                    .map_or_else(String::new, |i| format!("{}", i.median)),
                p.solve.map_or(0, |s| s.count).to_string(),
                format!("{}", p.sigma_crit),
                format!("{}", p.sigma_min),
                p.skipped.clone().unwrap_or_default(),
            ]
        })
        .collect();
    let path = dir.join("scaling.csv");
    crate::figures::write_csv(
        &path,
        &[
            "family",
            "truss",
            "triangles",
            "num_coords",
            "num_vars",
            "solver",
            "status",
            "solve_median_us",
            "solve_p99_us",
            "step_median_us",
            "iterations_median",
            "samples",
            "sigma_crit",
            "sigma_min",
            "skipped",
        ],
        &rows,
    )?;
    files.push(path);
    Ok(files)
}
