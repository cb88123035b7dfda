//! `truss table`: the paper's Table I scenarios in simulation.

use std::io::Write;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::track::DisturbanceArgs;
use super::{CommonArgs, ControlArgs, Table};
use crate::analysis::calibrate::PlantProfile;
use crate::analysis::table_one::{run_table, ScenarioSummary, TableConfig};
use crate::cli::CliError;
use crate::control::detector::DetectorConfig;
use crate::control::plant::HardwareEffects;
use crate::control::tracking::TrackConfig;

/// Arguments of `truss table`.
#[derive(Debug, Clone, Args)]
pub struct TableArgs {
    /// Truss selection and output options.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Backend and problem options (`--broken` is refused: the scenarios set the failures).
    #[command(flatten)]
    pub control: ControlArgs,
    /// The robot's deviations from the model.
    #[command(flatten)]
    pub disturbance: DisturbanceArgs,
    /// Repetitions (seeds) per scenario
    #[arg(long, default_value_t = 5, allow_negative_numbers = true)]
    pub seeds: u64,
    /// Hide the progress bar
    #[arg(long)]
    pub quiet: bool,
    /// Add the online-detection rows: R1 failing mid-run under failure-unaware, failure-aware
    /// and detecting control, and detection with speed-factor compensation (not in the paper)
    #[arg(long)]
    pub detection: bool,
    /// Time (s) at which R1 fails in the detection rows
    #[arg(long = "failure-time", default_value_t = TableConfig::default().failure_time, allow_negative_numbers = true)]
    pub failure_time: f64,
    /// Detection interval T (s) of the detection rows
    #[arg(long = "detect-interval", default_value_t = DetectorConfig::default().interval, allow_negative_numbers = true)]
    pub detect_interval: f64,
    /// Plant file (TOML, e.g. docs/calibrated-plant.toml from `truss calibrate`): its
    /// disturbance profile and hardware effects replace the disturbance options
    #[arg(long = "plant-config", value_name = "FILE")]
    pub plant_config: Option<std::path::PathBuf>,
}

/// The `--json` report of `truss table`.
#[derive(Debug, Clone, Serialize)]
pub struct TableReport {
    /// Truss.
    pub truss: String,
    /// Backend.
    pub solver: String,
    /// Seeds per scenario.
    pub seeds: u64,
    /// One entry per scenario, in the paper's column order.
    pub scenarios: Vec<ScenarioSummary>,
}

/// Run `truss table`.
pub fn run(args: &TableArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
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
            message: "--broken: the Table I scenarios set the failures themselves".into(),
        });
    }
    if args.seeds == 0 {
        return Err(CliError::Input {
            message: "--seeds must be at least 1".into(),
        });
    }
    solvers::backend(&args.control.solver)?;
    for (name, v) in [
        ("--failure-time", args.failure_time),
        ("--detect-interval", args.detect_interval),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(CliError::Input {
                message: format!("{name} {v} must be positive"),
            });
        }
    }
    let (disturbance, effects) = match &args.plant_config {
        Some(path) => {
            let p = PlantProfile::from_file(path, &truss).map_err(|e| CliError::Input {
                message: format!("--plant-config: {e}"),
            })?;
            (p.disturbance, p.effects)
        }
        None => (args.disturbance.profile()?, HardwareEffects::default()),
    };
    let config = TableConfig {
        seeds: args.seeds,
        disturbance,
        effects,
        base: TrackConfig {
            controller: args.control.config(),
            ..TrackConfig::default()
        },
        solver: args.control.solver.clone(),
        detection: args.detection.then(|| DetectorConfig {
            interval: args.detect_interval,
            ..DetectorConfig::default()
        }),
        failure_time: args.failure_time,
        ..TableConfig::default()
    };
    let total = config.scenarios().len() as u64 * args.seeds;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs ({elapsed})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message("Table I scenarios");
    let rows = run_table(&truss, &config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let mut written = Vec::new();
    if let Some(dir) = &args.common.out {
        written = super::figures_out::table_figures(dir, &truss, &config, &rows)?;
    }
    let report = TableReport {
        truss: truss.name().into(),
        solver: config.solver.clone(),
        seeds: args.seeds,
        scenarios: rows,
    };
    args.common.print(out, &report, || {
        let mut header = vec!["condition", "variant", "RMSE mean (mm)", "RMSE std (mm)", "endpoint std (mm)", "global (%)", "local (%)", "completed", "halts", "min σ_crit"];
        if args.detection {
            header.extend(["detected", "delay mean (s)", "delay max (s)", "false alarms"]);
        }
        let right: Vec<bool> = header.iter().enumerate().map(|(k, _)| k >= 2).collect();
        let mut t = Table::new(&header, &right);
        let pct = |v: Option<f64>| v.map_or("--".to_string(), |v| format!("{v:.1}"));
        let secs = |v: Option<f64>| v.map_or("--".to_string(), |v| format!("{v:.1}"));
        for r in &report.scenarios {
            let mut cells = vec![
                r.condition.clone(),
                r.variant.clone(),
                format!("{:.1}", r.rmse_mean_mm),
                format!("{:.1}", r.rmse_std_mm),
                format!("{:.1}", r.endpoint_std_mm),
                pct(r.improvement_global_pct),
                pct(r.improvement_local_pct),
                format!("{}/{}", r.completed, report.seeds),
                r.halted_steps.to_string(),
                format!("{:.4}", r.barrier_min),
            ];
            if args.detection {
                cells.extend([
                    r.detected.map_or("--".to_string(), |d| format!("{d}/{}", report.seeds)),
                    secs(r.detection_delay_mean_s),
                    secs(r.detection_delay_max_s),
                    r.false_alarms.map_or("--".to_string(), |n| n.to_string()),
                ]);
            }
            t.row(cells);
        }
        let mut s = format!(
            "Table I in simulation: {} on {}, {} seeds per scenario (paper: hardware, 5 repetitions)\n",
            report.solver, report.truss, report.seeds
        );
        if let Some(path) = &args.plant_config {
            s += &format!("plant: {}\n", path.display());
        }
        s += &t.render(2);
        for p in &written {
            s += &format!("wrote {}\n", p.display());
        }
        s
    })
}
