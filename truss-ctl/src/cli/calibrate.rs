//! `truss calibrate`: fit the simulated plant's hardware effects to the paper's Table I and
//! report every cell, fitted and held out (docs/closed-loop.md, "Calibrated plant").

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use super::{CommonArgs, ControlArgs, Table};
use crate::analysis::calibrate::{
    calibrate, CalibrationConfig, CalibrationError, CalibrationReport, FitCells, Param,
    PlantProfile, TargetTable,
};
use crate::cli::CliError;
use crate::control::tracking::TrackConfig;

/// Arguments of `truss calibrate`.
#[derive(Debug, Clone, Args)]
pub struct CalibrateArgs {
    /// Truss selection and output options (`--out DIR` is required: the fitted plant file
    /// `plant.toml` and the report `calibration.json` go there).
    #[command(flatten)]
    pub common: CommonArgs,
    /// Backend and problem options (`--broken` is refused: the cells set the failures).
    #[command(flatten)]
    pub control: ControlArgs,
    /// Target table: `paper-table1` (the paper's hardware numbers, compiled in) or a TOML
    /// file of the same format (truss-ctl/data/paper-table1.toml)
    #[arg(long, default_value = "paper-table1", value_name = "NAME|FILE")]
    pub target: String,
    /// Cells to fit: `all-on` (OL and CL with every roller on; the other eight are held out)
    /// or `all`
    #[arg(long, default_value = "all-on", value_name = "CELLS")]
    pub fit: String,
    /// Parameters to fit (speed-error, motor-lag, compliance, dead-band, speed-droop,
    /// backlash, bowing-growth, failed-slip, target-tube-bowing)
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "target-tube-bowing,dead-band"
    )]
    pub params: Vec<String>,
    /// Plant file to start from (its values are the start of the fitted parameters and the
    /// fixed values of the others); default: the table's default plant
    #[arg(long, value_name = "FILE")]
    pub start: Option<PathBuf>,
    /// Seeds per cell
    #[arg(long, default_value_t = 5, allow_negative_numbers = true)]
    pub seeds: u64,
    /// Objective evaluations allowed (each simulates every seed of every fitted cell)
    #[arg(long = "max-evals", default_value_t = CalibrationConfig::default().max_evals, allow_negative_numbers = true)]
    pub max_evals: u32,
    /// Also report the sensitivity of every cell to every parameter at the fitted plant
    /// (relative change of each RMSE mean per unit of scaled parameter, forward differences
    /// of step 0.02 over the same seeds)
    #[arg(long)]
    pub sensitivity: bool,
    /// Hide the progress bar
    #[arg(long)]
    pub quiet: bool,
}

/// Step of `--sensitivity` in scaled parameter units: 2 % of each range, large enough that
/// the change of a 5-seed RMSE mean is well above its rounding, small enough to stay linear
/// in the smooth cells.
const SENSITIVITY_STEP: f64 = 0.02;

fn input(e: CalibrationError) -> CliError {
    match e {
        CalibrationError::Control(c) => CliError::Track(c),
        other => CliError::Input {
            message: other.to_string(),
        },
    }
}

/// Run `truss calibrate`.
pub fn run(args: &CalibrateArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
    let dir = args.common.out.clone().ok_or_else(|| CliError::Input {
        message: "--out DIR is required: the fitted plant file is written there".into(),
    })?;
    if truss.num_rollers() < 6 {
        return Err(CliError::Input {
            message: format!(
                "the Table I scenarios use rollers R1, R4 and R6; {} has {}",
                truss.name(),
                truss.num_rollers()
            ),
        });
    }
    if !args.control.broken.is_empty() {
        return Err(CliError::Input {
            message: "--broken: the Table I cells set the failures themselves".into(),
        });
    }
    let target = if args.target == "paper-table1" {
        TargetTable::paper()
    } else {
        std::fs::read_to_string(&args.target)
            .map_err(|e| CalibrationError::Io {
                path: args.target.clone(),
                reason: e.to_string(),
            })
            .and_then(|t| TargetTable::from_toml_str(&t))
    }
    .map_err(input)?;
    let params = args
        .params
        .iter()
        .map(|p| Param::parse(p.trim()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(input)?;
    let start = match &args.start {
        Some(path) => PlantProfile::from_file(path, &truss).map_err(input)?,
        None => PlantProfile::default(),
    };
    solvers::backend(&args.control.solver)?;
    let config = CalibrationConfig {
        fit: FitCells::parse(&args.fit).map_err(input)?,
        params,
        start,
        seeds: args.seeds,
        base: TrackConfig {
            controller: args.control.config(),
            ..TrackConfig::default()
        },
        solver: args.control.solver.clone(),
        max_evals: args.max_evals,
        sensitivity_step: args.sensitivity.then_some(SENSITIVITY_STEP),
        ..CalibrationConfig::default()
    };
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(u64::from(args.max_evals))
    };
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} evaluations ({elapsed})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message("calibrating");
    let mut report = calibrate(&truss, &target, &config, &|k, best| {
        bar.set_position(k as u64);
        bar.set_message(format!("calibrating (best J {best:.4})"));
    })
    .map_err(input)?;
    bar.finish_and_clear();
    report.profile.note = format!(
        "fitted by `truss calibrate --target {} --fit {} --params {} --seeds {} --prediction {}` to {} ({} evaluations, J = {:.5})",
        args.target,
        config.fit.name(),
        args.params.join(","),
        args.seeds,
        args.control.prediction,
        report.target_source,
        report.evaluations,
        report.objective
    );
    let toml = report.profile.to_toml_string().map_err(input)?;
    let plant = super::write_output_file(&dir, "plant.toml", &toml)?;
    let json = serde_json::to_string_pretty(&report)?;
    let json_path = super::write_output_file(&dir, "calibration.json", &json)?;
    args.common.print(out, &report, || {
        let mut s = text(&report);
        s += &format!("wrote {}\nwrote {}\n", plant.display(), json_path.display());
        s
    })
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("--".to_string(), |v| format!("{v:.digits$}"))
}

/// The text report.
pub fn text(report: &CalibrationReport) -> String {
    let mut s = format!(
        "Calibration to {} (fit: {}, {} seeds per cell): {} evaluations, J = {:.5} ({})\n",
        report.target_source,
        report.fit,
        report.seeds,
        report.evaluations,
        report.objective,
        report.optimiser_status
    );
    let mut t = Table::new(
        &["parameter", "value", "unit", "start", "bounds", "meaning"],
        &[false, true, false, true, false, false],
    );
    for p in &report.params {
        t.row(vec![
            p.name.clone(),
            format!(
                "{:.4e}{}",
                p.value,
                if p.at_bound { " (at bound)" } else { "" }
            ),
            p.unit.clone(),
            format!("{:.3e}", p.start),
            format!("[{}, {}]", p.lower, p.upper),
            p.meaning.clone(),
        ]);
    }
    s += &t.render(2);
    let mut t = Table::new(
        &[
            "condition",
            "variant",
            "cell",
            "paper (mm)",
            "calibrated (mm)",
            "error (%)",
            "default (mm)",
            "error (%)",
            "completed",
        ],
        &[false, false, false, true, true, true, true, true, true],
    );
    for c in &report.cells {
        t.row(vec![
            c.condition.clone(),
            c.variant.clone(),
            if c.fitted { "fitted" } else { "held out" }.into(),
            format!("{:.1}", c.target_mm),
            opt(c.predicted.rmse_mean_mm, 1),
            opt(c.relative_error_pct, 1),
            opt(c.default_plant.rmse_mean_mm, 1),
            opt(c.default_relative_error_pct, 1),
            format!("{}/{}", c.predicted.completed, report.seeds),
        ]);
    }
    s += &t.render(2);
    s += &format!(
        "MAPE of the RMSE means: held-out cells {} % (default plant {} %), fitted cells {} %\n",
        opt(report.mape_held_out_pct, 1),
        opt(report.default_mape_held_out_pct, 1),
        opt(report.mape_fitted_pct, 1)
    );
    let mut t = Table::new(
        &["relation", "paper (%)", "calibrated (%)", "claim", "holds"],
        &[false, true, true, false, false],
    );
    for r in &report.relations {
        t.row(vec![
            r.name.clone(),
            format!("{:.1}", r.target_pct),
            opt(r.predicted_pct, 1),
            format!("> {:.0} %", r.threshold_pct),
            if r.holds { "yes" } else { "no" }.into(),
        ]);
    }
    s += &t.render(2);
    if let Some(sens) = &report.sensitivity {
        s += &format!(
            "Sensitivity at the fitted plant: relative change of each cell per unit of scaled parameter (step {})\n",
            sens.step
        );
        let mut head = vec!["condition", "variant"];
        head.extend(sens.params.iter().map(String::as_str));
        let mut right = vec![false, false];
        right.extend(sens.params.iter().map(|_| true));
        let mut t = Table::new(&head, &right);
        for (r, &c) in sens.cells.iter().enumerate() {
            let mut row = match report.cells.get(c) {
                Some(cell) => vec![cell.condition.clone(), cell.variant.clone()],
                None => vec![c.to_string(), String::new()],
            };
            row.extend(sens.jacobian[r].iter().map(|v| opt(*v, 3)));
            t.row(row);
        }
        s += &t.render(2);
    }
    s
}
