//! `truss manipulability`: manipulability and condition number of the target vertex along
//! the square path, each roller failed in turn, with ellipses at the four corners (docs/conventions.md §4,
//! §5; [`crate::analysis::manipulability`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::Args;
use serde::Serialize;
use truss_model::Truss;

use super::{CommonArgs, ControlArgs, Table};
use crate::analysis::manipulability::{
    run_manipulability, ManipulabilityConfig, ManipulabilityError, ManipulabilityResult,
    MeasureSeries,
};
use crate::cli::CliError;
use crate::figures::{
    ellipses, time_series, write_csv, Axes, Ellipse, EllipsePanel, FigureFiles, LegendPosition,
    Series,
};

/// Arguments of `truss manipulability`.
#[derive(Debug, Clone, Args)]
pub struct ManipulabilityArgs {
    /// Truss selection and output options (`--out DIR`: figures as SVG and PNG, CSV data).
    #[command(flatten)]
    pub common: CommonArgs,
    /// Backend and problem options of the controller that drives the path (`--broken` is
    /// refused: the path runs with all rollers on and every roller is failed in turn).
    #[command(flatten)]
    pub control: ControlArgs,
    /// Side of the square (m)
    #[arg(long, default_value_t = 0.45, allow_negative_numbers = true)]
    pub side: f64,
    /// Give up after this many periods
    #[arg(
        long = "max-steps",
        default_value_t = 600,
        allow_negative_numbers = true
    )]
    pub max_steps: usize,
}

/// The `--json` report of `truss manipulability`: the analysis (series, retention per
/// roller, ellipses) plus the backend, the ranking and the files written. Non-finite values
/// (an infinite condition number) are `null`.
#[derive(Debug, Clone, Serialize)]
pub struct ManipulabilityReport {
    /// Backend that drove the path.
    pub solver: String,
    /// Failed rollers from most to least severe (by mean M/M_max), labels "R1" ….
    pub ranking: Vec<String>,
    /// The analysis.
    #[serde(flatten)]
    pub result: ManipulabilityResult,
    /// Files written with `--out`.
    pub files: Vec<PathBuf>,
}

impl From<ManipulabilityError> for CliError {
    fn from(e: ManipulabilityError) -> Self {
        match e {
            ManipulabilityError::Model(m) => CliError::Model(m),
            ManipulabilityError::Opt(o) => o.into(),
            ManipulabilityError::Solver(s) => CliError::UnknownSolver(s),
            other => CliError::Input {
                message: other.to_string(),
            },
        }
    }
}

/// Run `truss manipulability`.
pub fn run(args: &ManipulabilityArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
    if !args.control.broken.is_empty() {
        return Err(CliError::Input {
            message: "--broken is not used by `truss manipulability`: the path runs with all \
                      rollers on and each roller is failed in turn"
                .into(),
        });
    }
    let config = ManipulabilityConfig {
        controller: args.control.config(),
        side: args.side,
        max_steps: args.max_steps,
        ..ManipulabilityConfig::default()
    };
    let result = run_manipulability(&truss, &config, &args.control.solver)?;
    let files = match &args.common.out {
        Some(dir) => write_figures(dir, &truss, &result)?,
        None => Vec::new(),
    };
    let report = ManipulabilityReport {
        solver: args.control.solver.clone(),
        ranking: result
            .ranking()
            .into_iter()
            .map(Truss::roller_label)
            .collect(),
        result,
        files,
    };
    args.common.print(out, &report, || text(&report))
}

fn text(r: &ManipulabilityReport) -> String {
    let res = &r.result;
    let fmt_pos = |p: &[f64]| {
        p.iter()
            .map(|v| format!("{v:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut s = format!(
        "manipulability along the square path on {} ({}): {} periods ({} halted), {} of 5 corners{}\n",
        res.truss,
        r.solver,
        res.steps,
        res.halted_steps,
        res.corners_reached,
        if res.completed { " (completed)" } else { " (NOT completed)" },
    );
    s += &format!(
        "M_max = {:.4} at t = {:.1} s, target ({}) m\n",
        res.m_max,
        res.time.get(res.m_max_sample).copied().unwrap_or(f64::NAN),
        fmt_pos(res.target.get(res.m_max_sample).map_or(&[], Vec::as_slice)),
    );
    let mut table = Table::new(
        &[
            "failed",
            "mean M/M_max",
            "min M/M_max",
            "mean M/M_full",
            "mean cond",
            "max cond",
        ],
        &[false, true, true, true, true, true],
    );
    for series in std::iter::once(&res.full).chain(&res.failures) {
        let q = &series.retention;
        table.row(vec![
            series.roller.map_or("none".into(), Truss::roller_label),
            format!("{:.1} %", 100.0 * q.mean),
            format!("{:.1} %", 100.0 * q.min),
            format!("{:.1} %", 100.0 * q.mean_ratio_to_full),
            format!("{:.2}", q.mean_condition_number),
            format!("{:.2}", q.max_condition_number),
        ]);
    }
    s += &table.render(2);
    s += &format!(
        "trends (Pearson r, all rollers): M vs extension {:+.2}; cond vs extension {:+.2}, vs target displacement {:+.2}, vs ‖L − L0‖ {:+.2}\n",
        res.trends.manipulability_vs_extension,
        res.trends.condition_vs_extension,
        res.trends.condition_vs_displacement,
        res.trends.condition_vs_length_deviation,
    );
    s += &format!(
        "ranking by mean retention (most severe first): {}\n",
        r.ranking.join(", ")
    );
    for h in &res.halts {
        s += &format!("  halted at period {}: {}\n", h.step, h.reason);
    }
    for p in &r.files {
        s += &format!("wrote {}\n", p.display());
    }
    s
}

fn legend_label(series: &MeasureSeries) -> String {
    match series.roller {
        Some(i) => format!("{} failed", Truss::roller_label(i)),
        None => series.label.clone(),
    }
}

fn files(f: FigureFiles) -> [PathBuf; 3] {
    [f.svg, f.png, f.csv]
}

/// Write the figures (M/M_max and condition number against time, ellipses at the four
/// instants; SVG, PNG and CSV each) and the per-period and per-roller CSV tables into `dir`.
pub fn write_figures(
    dir: &Path,
    truss: &Truss,
    result: &ManipulabilityResult,
) -> Result<Vec<PathBuf>, CliError> {
    let all: Vec<&MeasureSeries> = std::iter::once(&result.full)
        .chain(&result.failures)
        .collect();
    let curves = |pick: &dyn Fn(&MeasureSeries) -> &[f64]| -> Vec<Series> {
        all.iter()
            .map(|s| {
                let points = result.time.iter().copied().zip(pick(s).iter().copied());
                Series::new(legend_label(s), points.collect())
            })
            .collect()
    };
    let name = format!(
        "{} (target {})",
        truss.name(),
        truss.labels()[truss.target()]
    );
    let mut out = Vec::new();
    out.extend(files(time_series(
        dir,
        "manipulability",
        &format!("Manipulability retention along the square path, {name}"),
        &curves(&|s| &s.normalised),
        &[],
        &Axes::new("t (s)", "M / M_max (1)").with_legend(LegendPosition::LowerRight),
        false,
    )?));
    // Log y when the finite condition numbers span more than a decade (near a rank loss).
    let finite = all
        .iter()
        .flat_map(|s| s.condition_number.iter().copied())
        .filter(|c| c.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, 0.0_f64), |(lo, hi), c| {
        (lo.min(c), hi.max(c))
    });
    out.extend(files(time_series(
        dir,
        "condition-number",
        &format!("Condition number of J_t along the square path, {name}"),
        &curves(&|s| &s.condition_number),
        &[],
        &Axes::new("t (s)", "cond(J_t) (1)").with_legend(LegendPosition::UpperLeft),
        hi > 10.0 * lo,
    )?));
    let panels: Vec<EllipsePanel> = result
        .instants
        .iter()
        .map(|inst| {
            let shapes = inst
                .ellipses
                .iter()
                .zip(&all)
                .map(|(e, s)| Ellipse::new(legend_label(s), (0.0, 0.0), e.matrix))
                .collect();
            EllipsePanel::new(format!("{}, t = {:.1} s", inst.label, inst.time), shapes)
        })
        .collect();
    let what = if result.ellipses_projected {
        "horizontal projection of the manipulability ellipsoids"
    } else {
        "manipulability ellipses"
    };
    out.extend(files(ellipses(
        dir,
        "manipulability-ellipses",
        &format!("Target {what}, {name}"),
        &panels,
        &Axes::new("ẋ (m/s per m/s of roller)", "ẏ (m/s per m/s of roller)").with_size(1400, 1200),
    )?));
    out.push(write_series_csv(dir, result)?);
    out.push(write_retention_csv(dir, result)?);
    Ok(out)
}

/// `manipulability-series.csv`: one row per sample (time, target, M, M/M_max, κ of the full
/// robot and of each failure).
fn write_series_csv(dir: &Path, result: &ManipulabilityResult) -> Result<PathBuf, CliError> {
    let all: Vec<&MeasureSeries> = std::iter::once(&result.full)
        .chain(&result.failures)
        .collect();
    let mut header: Vec<String> = vec!["sample".into(), "t_s".into()];
    header.extend((0..result.dim).map(|k| format!("target_{}_m", ["x", "y", "z"][k])));
    header.extend([
        "extension_m".into(),
        "displacement_m".into(),
        "length_deviation_m".into(),
    ]);
    for s in &all {
        let key = s.roller.map_or("full".into(), |i| {
            format!("{}_failed", Truss::roller_label(i))
        });
        header.push(format!("{key}_M"));
        header.push(format!("{key}_M_over_Mmax"));
        header.push(format!("{key}_cond"));
    }
    let rows: Vec<Vec<String>> = result
        .time
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let mut row = vec![k.to_string(), format!("{t}")];
            if let Some(p) = result.target.get(k) {
                row.extend(p.iter().map(|v| format!("{v:.9}")));
            }
            for v in [
                &result.extension,
                &result.displacement,
                &result.length_deviation,
            ] {
                row.push(v.get(k).map_or(String::new(), |v| format!("{v:.9}")));
            }
            for s in &all {
                for v in [&s.manipulability, &s.normalised, &s.condition_number] {
                    row.push(v.get(k).map_or(String::new(), |v| format!("{v:.9e}")));
                }
            }
            row
        })
        .collect();
    let path = dir.join("manipulability-series.csv");
    let header_ref: Vec<&str> = header.iter().map(String::as_str).collect();
    write_csv(&path, &header_ref, &rows)?;
    Ok(path)
}

/// `manipulability-retention.csv`: the table of the text output.
fn write_retention_csv(dir: &Path, result: &ManipulabilityResult) -> Result<PathBuf, CliError> {
    let rows: Vec<Vec<String>> = std::iter::once(&result.full)
        .chain(&result.failures)
        .map(|s| {
            let q = &s.retention;
            vec![
                s.roller.map_or("none".into(), Truss::roller_label),
                format!("{:.6}", q.mean),
                format!("{:.6}", q.min),
                format!("{:.6}", q.mean_ratio_to_full),
                format!("{:.6}", q.mean_condition_number),
                format!("{:.6}", q.max_condition_number),
            ]
        })
        .collect();
    let path = dir.join("manipulability-retention.csv");
    write_csv(
        &path,
        &[
            "failed",
            "mean_M_over_Mmax",
            "min_M_over_Mmax",
            "mean_M_over_Mfull",
            "mean_cond",
            "max_cond",
        ],
        &rows,
    )?;
    Ok(path)
}
