//! `truss track`: the square path in simulation (docs/conventions.md §3, §5).

use std::io::Write;

use clap::Args;
use serde::Serialize;

use super::{parse_degrade, CommonArgs, ControlArgs};
use crate::analysis::calibrate::PlantProfile;
use crate::analysis::table_one::{scenario_plant, Condition, Disturbance};
use crate::cli::CliError;
use crate::control::detector::DetectorConfig;
use crate::control::plant::{SpeedFactor, TimedFailure};
use crate::control::tracking::{run_track, LoopMode, TrackConfig, TrackResult};

/// Options describing the simulated robot's deviations from the model.
#[derive(Debug, Clone, Args)]
pub struct DisturbanceArgs {
    /// Std of each roller's speed factor around 1 (velocity-tracking error)
    #[arg(long = "speed-error", default_value_t = Disturbance::default().speed_error, allow_negative_numbers = true)]
    pub speed_error: f64,
    /// Motor time constant τ (s)
    #[arg(long = "motor-lag", default_value_t = Disturbance::default().motor_time_constant, allow_negative_numbers = true)]
    pub motor_lag: f64,
    /// Encoder quantisation step (m)
    #[arg(long = "encoder-step", default_value_t = Disturbance::default().encoder_step, allow_negative_numbers = true)]
    pub encoder_step: f64,
    /// Encoder noise standard deviation (m)
    #[arg(long = "encoder-noise", default_value_t = Disturbance::default().encoder_noise, allow_negative_numbers = true)]
    pub encoder_noise: f64,
    /// An ideal robot: no speed error, lag, quantisation or noise
    #[arg(long)]
    pub ideal: bool,
}

impl DisturbanceArgs {
    /// The disturbance profile. The values given are checked by [`Disturbance::validate`]
    /// (the speed error finite and in [0, 0.5], the lag and encoder values finite and ≥ 0)
    /// even with `--ideal`, so a mistyped option is never silently ignored.
    pub fn profile(&self) -> Result<Disturbance, CliError> {
        let given = Disturbance {
            speed_error: self.speed_error,
            motor_time_constant: self.motor_lag,
            encoder_step: self.encoder_step,
            encoder_noise: self.encoder_noise,
        };
        given.validate().map_err(|e| CliError::Input {
            message: e.to_string(),
        })?;
        Ok(if self.ideal {
            Disturbance {
                speed_error: 0.0,
                motor_time_constant: 0.0,
                encoder_step: 0.0,
                encoder_noise: 0.0,
            }
        } else {
            given
        })
    }
}

/// Arguments of `truss track`.
#[derive(Debug, Clone, Args)]
pub struct TrackArgs {
    /// Truss selection and output options.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Backend and problem options (`--broken` fails those rollers on the robot).
    #[command(flatten)]
    pub control: ControlArgs,
    /// The robot's deviations from the model.
    #[command(flatten)]
    pub disturbance: DisturbanceArgs,
    /// Open loop (estimate integrates ẋ*) or closed loop (forward kinematics from encoders)
    #[arg(long, value_enum, default_value = "closed")]
    pub mode: LoopMode,
    /// Failure-unaware: the controller does not know the broken rollers
    #[arg(long)]
    pub unaware: bool,
    /// Unmodelled degradation ROLLER:FACTOR, 1-based (e.g. 6:0.66)
    #[arg(long, value_name = "R:F")]
    pub degrade: Vec<String>,
    /// Mid-run failure ROLLER:TIME, 1-based roller, time in s (e.g. 1:10.0); known to the
    /// controller from the start unless --unaware or --detect
    #[arg(long = "fail-at", value_name = "R:T")]
    pub fail_at: Vec<String>,
    /// Detect failed rollers and speed factors online from the encoders and compensate them
    /// (the controller is told nothing: implies --unaware)
    #[arg(long)]
    pub detect: bool,
    /// Detection interval T (s): a roller commanded but not responding for T is flagged
    #[arg(long = "detect-interval", default_value_t = DetectorConfig::default().interval, allow_negative_numbers = true)]
    pub detect_interval: f64,
    /// Seed of the simulated robot's disturbances
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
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
    /// Plant file (TOML, e.g. docs/calibrated-plant.toml from `truss calibrate`): its
    /// disturbance profile and hardware effects replace the disturbance options
    #[arg(long = "plant-config", value_name = "FILE")]
    pub plant_config: Option<std::path::PathBuf>,
}

/// The `--json` report of `truss track`.
#[derive(Debug, Clone, Serialize)]
pub struct TrackReport {
    /// RMS distance of the true target path from the square (mm).
    pub rmse_mm: f64,
    /// Final true target position (mm).
    pub endpoint_mm: Vec<f64>,
    /// Periods run.
    pub steps: usize,
    /// Halted periods.
    pub halted_steps: usize,
    /// Smallest true σ_crit along the run.
    pub barrier_min: f64,
    /// Whether the square was completed.
    pub completed: bool,
    /// Corners reached (of 5).
    pub corners_reached: usize,
    /// Median solve time (µs).
    pub median_solve_us: f64,
    /// Backend.
    pub solver: String,
    /// Failures the detector flagged (empty without `--detect`).
    pub detections: Vec<DetectionReport>,
    /// Final speed-factor estimates (empty without `--detect`).
    pub speed_factors: Vec<SpeedFactorReport>,
}

/// A detected failure in the `--json` report.
#[derive(Debug, Clone, Serialize)]
pub struct DetectionReport {
    /// Roller label (R1 …).
    pub roller: String,
    /// Time of detection (s).
    pub time_s: f64,
    /// Period whose readings decided it (0-based).
    pub period: usize,
    /// Delay from the injected failure of that roller (s), if one was injected.
    pub delay_s: Option<f64>,
}

/// A speed-factor estimate in the `--json` report.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedFactorReport {
    /// Roller label (R1 …).
    pub roller: String,
    /// Estimated factor.
    pub factor: f64,
    /// Its standard error.
    pub standard_error: f64,
    /// Whether the estimate is confident.
    pub confident: bool,
    /// Whether the roller was flagged failed (its estimate is then frozen at the detection).
    pub flagged_failed: bool,
    /// The plant's true factor (simulation ground truth; 0 for a failed roller).
    pub true_factor: f64,
}

/// Parse `--fail-at R:T` entries (1-based roller, time ≥ 0 s) into mid-run failures.
pub fn parse_fail_at(
    entries: &[String],
    truss: &truss_model::Truss,
) -> Result<Vec<TimedFailure>, CliError> {
    entries
        .iter()
        .map(|e| {
            let bad = || CliError::Input {
                message: format!("--fail-at {e:?}: expected ROLLER:TIME, e.g. 1:10.0"),
            };
            let (r, t) = e.split_once(':').ok_or_else(bad)?;
            let r: usize = r.trim().parse().map_err(|_| bad())?;
            let time: f64 = t.trim().parse().map_err(|_| bad())?;
            if !(time.is_finite() && time >= 0.0) {
                return Err(CliError::Input {
                    message: format!("--fail-at {e:?}: the time must be finite and ≥ 0 s"),
                });
            }
            let roller = truss.roller_indices(&[r])?[0];
            Ok(TimedFailure { roller, time })
        })
        .collect()
}

/// Build the tracking configuration from the arguments.
pub fn track_config(args: &TrackArgs, truss: &truss_model::Truss) -> Result<TrackConfig, CliError> {
    let broken = args.control.broken(truss)?;
    let profile = match &args.plant_config {
        Some(path) => Some(
            PlantProfile::from_file(path, truss).map_err(|e| CliError::Input {
                message: format!("--plant-config: {e}"),
            })?,
        ),
        None => None,
    };
    let disturbance = match &profile {
        Some(p) => p.disturbance,
        None => args.disturbance.profile()?,
    };
    let mut plant = scenario_plant(truss, Condition::AllOn, &disturbance, args.seed);
    if let Some(p) = profile {
        plant.effects = p.effects;
    }
    plant.failed = broken;
    for (roller, factor) in parse_degrade(&args.degrade, truss)? {
        match plant.speed_factors.iter_mut().find(|s| s.roller == roller) {
            Some(s) => s.factor *= factor,
            None => plant.speed_factors.push(SpeedFactor { roller, factor }),
        }
    }
    plant.failures_at = parse_fail_at(&args.fail_at, truss)?;
    for (k, f) in plant.failures_at.iter().enumerate() {
        if plant.failures_at[..k].iter().any(|g| g.roller == f.roller) {
            return Err(CliError::Input {
                message: format!("--fail-at: roller R{} is listed twice", f.roller + 1),
            });
        }
    }
    if !(args.side.is_finite() && args.side > 0.0) {
        return Err(CliError::Input {
            message: format!("--side {} must be positive", args.side),
        });
    }
    if !(args.detect_interval.is_finite() && args.detect_interval > 0.0) {
        return Err(CliError::Input {
            message: format!(
                "--detect-interval {} must be positive",
                args.detect_interval
            ),
        });
    }
    let detector = args.detect.then(|| {
        DetectorConfig {
            interval: args.detect_interval,
            ..DetectorConfig::default()
        }
        .for_plant(&plant)
    });
    Ok(TrackConfig {
        mode: args.mode,
        failure_aware: !args.unaware && !args.detect,
        detector,
        controller: args.control.config(),
        plant,
        side: args.side,
        max_steps: args.max_steps,
        ..TrackConfig::default()
    })
}

/// Run `truss track`.
pub fn run(args: &TrackArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
    let config = track_config(args, &truss)?;
    solvers::backend(&args.control.solver)?;
    let result = run_track(&truss, &config, &args.control.solver)?;
    let mut written = Vec::new();
    if let Some(dir) = &args.common.out {
        written = super::figures_out::track_figure(
            dir,
            &truss,
            &config,
            std::slice::from_ref(&result),
            "track",
        )?;
    }
    let report = report(&result, &config, &args.control.solver);
    args.common.print(out, &report, || {
        let awareness = if config.detector.is_some() {
            "detecting failures online"
        } else if config.failure_aware {
            "failure-aware"
        } else {
            "failure-unaware"
        };
        let mut s = format!(
            "{} loop, {}: RMSE {:.1} mm over {} periods ({} halted), {} of 5 corners{}, endpoint ({}) mm, min σ_crit {:.4}, median solve {:.0} µs\n",
            match config.mode {
                LoopMode::Open => "open",
                LoopMode::Closed => "closed",
            },
            awareness,
            report.rmse_mm,
            report.steps,
            report.halted_steps,
            report.corners_reached,
            if report.completed { " (completed)" } else { " (NOT completed)" },
            report.endpoint_mm.iter().map(|v| format!("{v:.1}")).collect::<Vec<_>>().join(", "),
            report.barrier_min,
            report.median_solve_us
        );
        for h in &result.halts {
            s += &format!("  halted at period {}: {}\n", h.step, h.reason);
        }
        for d in &report.detections {
            s += &format!(
                "  {} detected failed at t = {:.1} s (period {}){}\n",
                d.roller,
                d.time_s,
                d.period,
                d.delay_s
                    .map_or(" — no failure was injected".to_string(), |v| format!(
                        ", {v:.1} s after the failure"
                    ))
            );
        }
        if !report.speed_factors.is_empty() {
            let list: Vec<String> = report
                .speed_factors
                .iter()
                .map(|f| {
                    if f.flagged_failed {
                        format!("{} failed", f.roller)
                    } else {
                        format!(
                            "{} {:.3} (±{:.4}{}, true {:.3})",
                            f.roller,
                            f.factor,
                            f.standard_error,
                            if f.confident { "" } else { ", not confident" },
                            f.true_factor
                        )
                    }
                })
                .collect();
            s += &format!("  speed factors: {}\n", list.join(", "));
        }
        for p in &written {
            s += &format!("wrote {}\n", p.display());
        }
        s
    })
}

fn report(r: &TrackResult, config: &TrackConfig, solver: &str) -> TrackReport {
    let plant = &config.plant;
    let true_factor = |i: usize| {
        if plant.failed.contains(&i) || plant.failures_at.iter().any(|f| f.roller == i) {
            0.0
        } else {
            plant
                .speed_factors
                .iter()
                .find(|s| s.roller == i)
                .map_or(1.0, |s| s.factor)
        }
    };
    TrackReport {
        rmse_mm: r.rmse_mm,
        endpoint_mm: r.endpoint.iter().map(|v| v * 1e3).collect(),
        steps: r.steps,
        halted_steps: r.halted_steps,
        barrier_min: r.barrier_min,
        completed: r.completed,
        corners_reached: r.corners_reached,
        median_solve_us: r.median_solve_us,
        solver: solver.to_string(),
        detections: r
            .detections
            .iter()
            .map(|d| DetectionReport {
                roller: truss_model::Truss::roller_label(d.roller),
                time_s: d.time,
                period: d.period,
                delay_s: plant
                    .failures_at
                    .iter()
                    .find(|f| f.roller == d.roller)
                    .map(|f| f.time)
                    .or_else(|| plant.failed.contains(&d.roller).then_some(0.0))
                    .map(|t| d.time - t),
            })
            .collect(),
        speed_factors: r
            .speed_factors
            .iter()
            .map(|f| SpeedFactorReport {
                roller: truss_model::Truss::roller_label(f.roller),
                factor: f.factor,
                standard_error: f.standard_error,
                confident: f.confident,
                flagged_failed: r.detections.iter().any(|d| d.roller == f.roller),
                true_factor: true_factor(f.roller),
            })
            .collect(),
    }
}
