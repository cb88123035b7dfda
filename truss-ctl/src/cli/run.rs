//! `truss run`: the square path on a real robot (or the emulator) over the wire protocol,
//! paced by the wall clock (docs/hardware.md).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;
use std::time::Duration;

use clap::Args;
use serde::Serialize;

use super::track::{DetectionReport, DisturbanceArgs};
use super::{CommonArgs, ControlArgs};
use crate::analysis::table_one::{scenario_plant, Condition};
use crate::cli::CliError;
use crate::control::detector::{DetectorConfig, FailureDetector};
use crate::control::estimator::{Estimator, ForwardKinematicsEstimator, OpenLoopEstimator};
use crate::control::goal_loop::LoopLimits;
use crate::control::path::SquarePath;
use crate::control::tracking::{LoopMode, TrackConfig};
use crate::control::Controller;
use solvers::truss_opt::DEFAULT_CLEARANCE;

use crate::hardware::{
    run_realtime, Endpoint, HardwareConfig, HardwarePlant, LinkCounters, RealtimeHalt,
    RealtimeSettings, RollerMapFile,
};

/// Arguments of `truss run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// Truss selection and output options.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Backend and problem options (`--broken` tells the controller which rollers are broken).
    #[command(flatten)]
    pub control: ControlArgs,
    /// The robot's motor and encoder model, used by the failure detector (`--detect`).
    #[command(flatten)]
    pub disturbance: DisturbanceArgs,
    /// The robot: tcp:HOST:PORT (the emulator, a network bridge) or serial:PATH, optionally serial:PATH@BAUD
    #[arg(long, value_name = "ENDPOINT")]
    pub plant: String,
    /// Control rate (Hz); sets the period Δt = 1/rate, overriding --dt
    #[arg(long, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// Lockstep with `truss emulate --lockstep` (emulator only): no wall-clock pacing; each
    /// period sends its command and polls at once, and the emulator advances exactly one
    /// period per poll. Removes the real-time latency on purpose (docs/hardware.md)
    #[arg(long)]
    pub lockstep: bool,
    /// Device seconds per wall second (1 on a robot; the emulator must use the same)
    #[arg(
        long = "time-scale",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    pub time_scale: f64,
    /// Roller-address map (TOML, docs/hardware.md); without it the bus order is R1, R2, …
    #[arg(long, value_name = "FILE")]
    pub map: Option<PathBuf>,
    /// JSON-lines log, one line per period, flushed each period
    #[arg(long, value_name = "FILE", default_value = "truss-run.jsonl")]
    pub log: PathBuf,
    /// Open loop (estimate integrates ẋ*) or closed loop (forward kinematics from encoders)
    #[arg(long, value_enum, default_value = "closed")]
    pub mode: LoopMode,
    /// Failure-unaware: the controller is not told the --broken rollers
    #[arg(long)]
    pub unaware: bool,
    /// Detect failed rollers and speed factors online from the encoders (implies --unaware)
    #[arg(long)]
    pub detect: bool,
    /// Detection interval T (s)
    #[arg(long = "detect-interval", default_value_t = DetectorConfig::default().interval, allow_negative_numbers = true)]
    pub detect_interval: f64,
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
    /// A solve longer than this fraction of the period halts it (missed period)
    #[arg(long = "solve-budget", default_value_t = RealtimeSettings::default().solve_budget, allow_negative_numbers = true)]
    pub solve_budget: f64,
    /// Telemetry of a working roller older than this (s) halts the period
    #[arg(long = "late-after", default_value_t = RealtimeSettings::default().late_after, allow_negative_numbers = true)]
    pub late_after: f64,
    /// No frame at all for this long (s): the link is dead, stop and exit
    #[arg(long = "link-timeout", default_value_t = HardwareConfig::default().link_timeout, allow_negative_numbers = true)]
    pub link_timeout: f64,
    /// No telemetry from one roller for this long (s): it is failed
    #[arg(long = "roller-timeout", default_value_t = HardwareConfig::default().roller_timeout, allow_negative_numbers = true)]
    pub roller_timeout: f64,
    /// Leave out the clearance piece (on by default in `truss run` at
    /// [`DEFAULT_CLEARANCE`] unless --clearance gives another distance)
    #[arg(long = "no-clearance", conflicts_with = "clearance")]
    pub no_clearance: bool,
    /// Wait at most this long (s) for the handshake and the first telemetry
    #[arg(long = "handshake-timeout", default_value_t = HardwareConfig::default().handshake_timeout, allow_negative_numbers = true)]
    pub handshake_timeout: f64,
}

/// The `--json` report of `truss run`: the keys of `truss track --json` and the link's.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// RMS distance of the target path from the square (mm): of the true path when the
    /// device reports truth (the emulator), else of the estimated path (`rmse_source`).
    pub rmse_mm: f64,
    /// Final target position (mm), true or estimated as `rmse_source`.
    pub endpoint_mm: Vec<f64>,
    /// Periods run.
    pub steps: usize,
    /// Halted periods (every cause).
    pub halted_steps: usize,
    /// Smallest σ_crit along the run (true pose, or estimate without truth).
    pub barrier_min: f64,
    /// Whether the square was completed.
    pub completed: bool,
    /// Corners reached (of 5).
    pub corners_reached: usize,
    /// Median solve time (µs).
    pub median_solve_us: f64,
    /// Backend.
    pub solver: String,
    /// "truth" (the device's TRUTH frames) or "estimate".
    pub rmse_source: &'static str,
    /// Halts with their causes.
    pub halts: Vec<RealtimeHalt>,
    /// Rollers declared failed (detector or hardware).
    pub detections: Vec<DetectionReport>,
    /// Link counters.
    pub link: LinkCounters,
    /// The endpoint.
    pub plant: String,
    /// The log written.
    pub log: String,
}

/// The process-wide Ctrl-C flag (the handler is installed on first use).
pub fn interrupt_flag() -> &'static AtomicBool {
    static FLAG: OnceLock<&'static AtomicBool> = OnceLock::new();
    FLAG.get_or_init(|| {
        static RAISED: AtomicBool = AtomicBool::new(false);
        // Without a handler (e.g. one is already installed) Ctrl-C kills the process: the
        // nodes' watchdog then stops the motors.
        let _ = ctrlc::set_handler(|| RAISED.store(true, Ordering::SeqCst));
        &RAISED
    })
}

fn positive(name: &str, v: f64) -> Result<(), CliError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(CliError::Input {
            message: format!("{name} {v} must be finite and > 0"),
        })
    }
}

/// Run `truss run` with the process's Ctrl-C flag.
pub fn run(args: &RunArgs, out: &mut dyn Write) -> Result<(), CliError> {
    run_with(args, out, interrupt_flag())
}

/// Run `truss run`, stopping when `interrupt` is set.
pub fn run_with(
    args: &RunArgs,
    out: &mut dyn Write,
    interrupt: &AtomicBool,
) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
    let mut control = args.control.config();
    if args.no_clearance {
        control.clearance = None;
    } else if control.clearance.is_none() {
        control.clearance = Some(DEFAULT_CLEARANCE);
    }
    if let Some(rate) = args.rate {
        positive("--rate", rate)?;
        control.dt = 1.0 / rate;
    }
    positive("--time-scale", args.time_scale)?;
    positive("--side", args.side)?;
    positive("--solve-budget", args.solve_budget)?;
    positive("--late-after", args.late_after)?;
    positive("--detect-interval", args.detect_interval)?;
    let hw = HardwareConfig {
        time_scale: args.time_scale,
        handshake_timeout: args.handshake_timeout,
        link_timeout: args.link_timeout,
        roller_timeout: args.roller_timeout,
        lockstep: args.lockstep,
        ..HardwareConfig::default()
    };
    hw.validate().map_err(|e| CliError::Input {
        message: e.to_string(),
    })?;
    let endpoint: Endpoint = args
        .plant
        .parse()
        .map_err(|e: crate::hardware::HardwareError| CliError::Input {
            message: format!("--plant: {e}"),
        })?;
    let map = args
        .map
        .as_deref()
        .map(RollerMapFile::from_file)
        .transpose()?;
    let broken = args.control.broken(&truss)?;
    let known = if args.unaware || args.detect {
        Vec::new()
    } else {
        broken
    };
    let backend = solvers::backend(&args.control.solver)?;
    let mut controller = Controller::new(&truss, control.clone(), backend, known)?;
    let defaults = TrackConfig::default();
    let mut estimator: Box<dyn Estimator> = match args.mode {
        LoopMode::Open => Box::new(OpenLoopEstimator::new(&truss)),
        LoopMode::Closed => Box::new(
            ForwardKinematicsEstimator::new(&truss, defaults.estimator)
                .map_err(crate::Error::from)?,
        ),
    };
    let mut detector = if args.detect {
        let model = scenario_plant(&truss, Condition::AllOn, &args.disturbance.profile()?, 1);
        let config = DetectorConfig {
            interval: args.detect_interval,
            ..DetectorConfig::default()
        }
        .for_plant(&model);
        Some(FailureDetector::new(truss.num_rollers(), config).map_err(crate::Error::from)?)
    } else {
        None
    };
    let file =
        File::create(&args.log).map_err(|e| CliError::write(args.log.display().to_string(), &e))?;
    let mut log = BufWriter::new(file);
    let link = endpoint.open(Duration::from_secs_f64(
        (args.handshake_timeout / args.time_scale).max(0.01),
    ))?;
    let mut plant = HardwarePlant::connect(
        link,
        truss.num_rollers(),
        truss.num_coords(),
        map.as_ref(),
        hw,
    )?;
    let square = SquarePath::centred(&truss.target_position(truss.nominal_pose()), args.side);
    let limits = LoopLimits {
        max_steps: args.max_steps,
        tolerance: defaults.corner_tolerance,
        max_consecutive_halts: defaults.max_consecutive_halts,
    };
    let settings = RealtimeSettings {
        solve_budget: args.solve_budget,
        late_after: args.late_after,
    };
    let r = run_realtime(
        &truss,
        &mut controller,
        &mut plant,
        estimator.as_mut(),
        detector.as_mut(),
        &square.corners,
        &limits,
        &settings,
        &mut log,
        interrupt,
    )?;
    let with_truth = !r.traced.is_empty() && r.traced.len() == r.steps;
    let path = if with_truth { &r.traced } else { &r.estimated };
    let from = r.first_reached_at.unwrap_or(path.len());
    let rmse_mm = if from < path.len() {
        square.rmse(&path[from..]) * 1e3
    } else {
        f64::NAN
    };
    let end = if with_truth {
        r.final_truth.as_ref()
    } else {
        r.final_estimate.as_ref()
    };
    let endpoint_mm = end
        .map(|x| truss.target_position(x).iter().map(|v| v * 1e3).collect())
        .unwrap_or_default();
    let mut times = r.solve_us.clone();
    times.sort_by(f64::total_cmp);
    let report = RunReport {
        rmse_mm,
        endpoint_mm,
        steps: r.steps,
        halted_steps: r.halts.len(),
        barrier_min: r.barrier_min,
        completed: r.goals_reached == square.corners.len(),
        corners_reached: r.goals_reached,
        median_solve_us: times.get(times.len() / 2).copied().unwrap_or(f64::NAN),
        solver: args.control.solver.clone(),
        rmse_source: if with_truth { "truth" } else { "estimate" },
        halts: r.halts.clone(),
        detections: r
            .detections
            .iter()
            .map(|d| DetectionReport {
                roller: truss_model::Truss::roller_label(d.roller),
                time_s: d.time,
                period: d.period,
                delay_s: None,
            })
            .collect(),
        link: plant.counters(),
        plant: plant.describe(),
        log: args.log.display().to_string(),
    };
    args.common.print(out, &report, || {
        let mut s = format!(
            "run on {}: RMSE {:.1} mm ({}) over {} periods ({} halted), {} of 5 corners{}, min σ_crit {:.4}, median solve {:.0} µs\n",
            report.plant,
            report.rmse_mm,
            report.rmse_source,
            report.steps,
            report.halted_steps,
            report.corners_reached,
            if report.completed { " (completed)" } else { " (NOT completed)" },
            report.barrier_min,
            report.median_solve_us,
        );
        for h in &report.halts {
            s += &format!("  halted at period {}: {} ({})\n", h.step, h.cause.name(), h.detail);
        }
        for d in &report.detections {
            s += &format!("  {} failed at t = {:.1} s (period {})\n", d.roller, d.time_s, d.period);
        }
        let l = &report.link;
        s += &format!(
            "  link: {} frames sent, {} received, {} corrupt, {} unknown, {} sequence gaps, {} overruns\n  log: {}\n",
            l.sent, l.reader.frames, l.reader.corrupt, l.reader.unknown, l.reader.seq_gaps, l.overruns, report.log
        );
        s
    })
}
