//! `truss track`: the square path in simulation (SPEC §3, §5).

use std::io::Write;

use clap::Args;
use serde::Serialize;

use super::{parse_degrade, CommonArgs, ControlArgs};
use crate::plant::SpeedFactor;
use crate::table_one::{scenario_plant, Condition, Disturbance};
use crate::tracking::{run_track, LoopMode, TrackConfig, TrackResult};
use crate::CliError;

/// Options describing the simulated robot's deviations from the model.
#[derive(Debug, Clone, Args)]
pub struct DisturbanceArgs {
    /// Std of each roller's speed factor around 1 (velocity-tracking error)
    #[arg(long = "speed-error", default_value_t = Disturbance::default().speed_error)]
    pub speed_error: f64,
    /// Motor time constant τ (s)
    #[arg(long = "motor-lag", default_value_t = Disturbance::default().motor_time_constant)]
    pub motor_lag: f64,
    /// Encoder quantisation step (m)
    #[arg(long = "encoder-step", default_value_t = Disturbance::default().encoder_step)]
    pub encoder_step: f64,
    /// Encoder noise standard deviation (m)
    #[arg(long = "encoder-noise", default_value_t = Disturbance::default().encoder_noise)]
    pub encoder_noise: f64,
    /// An ideal robot: no speed error, lag, quantisation or noise
    #[arg(long)]
    pub ideal: bool,
}

impl DisturbanceArgs {
    /// The disturbance profile.
    pub fn profile(&self) -> Disturbance {
        if self.ideal {
            Disturbance {
                speed_error: 0.0,
                motor_time_constant: 0.0,
                encoder_step: 0.0,
                encoder_noise: 0.0,
            }
        } else {
            Disturbance {
                speed_error: self.speed_error,
                motor_time_constant: self.motor_lag,
                encoder_step: self.encoder_step,
                encoder_noise: self.encoder_noise,
            }
        }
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
    /// Seed of the simulated robot's disturbances
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Side of the square (m)
    #[arg(long, default_value_t = 0.45)]
    pub side: f64,
    /// Give up after this many periods
    #[arg(long = "max-steps", default_value_t = 600)]
    pub max_steps: usize,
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
}

/// Build the tracking configuration from the arguments.
pub fn track_config(args: &TrackArgs, truss: &truss_model::Truss) -> Result<TrackConfig, CliError> {
    let broken = args.control.broken(truss)?;
    let mut plant = scenario_plant(
        truss,
        Condition::AllOn,
        &args.disturbance.profile(),
        args.seed,
    );
    plant.failed = broken;
    for (roller, factor) in parse_degrade(&args.degrade, truss)? {
        match plant.speed_factors.iter_mut().find(|s| s.roller == roller) {
            Some(s) => s.factor *= factor,
            None => plant.speed_factors.push(SpeedFactor { roller, factor }),
        }
    }
    if !(args.side.is_finite() && args.side > 0.0) {
        return Err(CliError::Input {
            message: format!("--side {} must be positive", args.side),
        });
    }
    Ok(TrackConfig {
        mode: args.mode,
        failure_aware: !args.unaware,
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
    let report = report(&result, &args.control.solver);
    args.common.print(out, &report, || {
        let mut s = format!(
            "{} loop, {}: RMSE {:.1} mm over {} periods ({} halted), {} of 5 corners{}, endpoint ({}) mm, min σ_crit {:.4}, median solve {:.0} µs\n",
            match config.mode {
                LoopMode::Open => "open",
                LoopMode::Closed => "closed",
            },
            if config.failure_aware { "failure-aware" } else { "failure-unaware" },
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
        for p in &written {
            s += &format!("wrote {}\n", p.display());
        }
        s
    })
}

fn report(r: &TrackResult, solver: &str) -> TrackReport {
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
    }
}
