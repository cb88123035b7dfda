//! `truss emulate`: the roller-firmware emulator on TCP or a pseudo-terminal pair
//! (docs/hardware.md): a simulated robot behind the wire protocol, with injectable faults.

use std::io::Write;
use std::net::TcpListener;
use std::path::PathBuf;

use clap::Args;

use super::track::{parse_fail_at, DisturbanceArgs};
use super::{parse_degrade, CommonArgs, BROKEN_HELP};
use crate::analysis::table_one::{scenario_plant, Condition};
use crate::cli::CliError;
use crate::control::plant::{SpeedFactor, TimedFailure};
use crate::hardware::{serve, serve_pty, EmulatorConfig, EmulatorReport, Faults, PtyDevice};
use solvers::truss_opt::defaults;

/// Arguments of `truss emulate`.
#[derive(Debug, Clone, Args)]
pub struct EmulateArgs {
    /// Truss selection and output options.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The simulated robot's deviations from the model.
    #[command(flatten)]
    pub disturbance: DisturbanceArgs,
    /// Address to listen on (port 0 picks a free port; the address is printed on stderr)
    #[arg(long, value_name = "HOST:PORT", default_value = "127.0.0.1:7878")]
    pub listen: String,
    /// Serve on a pseudo-terminal pair instead of TCP (unix): its slave's path is printed on
    /// stderr, for `truss run --plant serial:PATH`
    #[arg(long, conflicts_with = "listen")]
    pub pty: bool,
    /// With --pty: also make a symlink PATH to the slave (replacing a stale symlink there)
    #[arg(long, value_name = "PATH", requires = "pty")]
    pub link: Option<PathBuf>,
    /// Device seconds per wall second (`truss run` must use the same)
    #[arg(
        long = "time-scale",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    pub time_scale: f64,
    /// Broken rollers of the robot ([`BROKEN_HELP`]).
    #[arg(long, value_delimiter = ',', value_name = "R,..", allow_hyphen_values = true, help = BROKEN_HELP)]
    pub broken: Vec<usize>,
    /// Unmodelled degradation ROLLER:FACTOR, 1-based (e.g. 6:0.66)
    #[arg(long, value_name = "R:F")]
    pub degrade: Vec<String>,
    /// Mid-run failure ROLLER:TIME of the simulated robot (no flag: only the encoders show it)
    #[arg(long = "fail-at", value_name = "R:T")]
    pub fail_at: Vec<String>,
    /// Seed of the simulated robot's disturbances
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Probability that a frame (either direction) is lost
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub loss: f64,
    /// Probability that a frame has one byte altered
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub corrupt: f64,
    /// Extra delivery delay of every frame (s)
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub latency: f64,
    /// A roller that stalls for good at a time ROLLER:TIME and flags it
    #[arg(long, value_name = "R:T")]
    pub stall: Vec<String>,
    /// A roller whose node stops answering at a time ROLLER:TIME
    #[arg(long, value_name = "R:T")]
    pub silent: Vec<String>,
    /// Drop the connection at this time (s)
    #[arg(
        long = "disconnect-at",
        value_name = "T",
        allow_negative_numbers = true
    )]
    pub disconnect_at: Option<f64>,
    /// Seed of the fault injection
    #[arg(
        long = "fault-seed",
        default_value_t = 1,
        allow_negative_numbers = true
    )]
    pub fault_seed: u64,
    /// Plant update and telemetry interval (s)
    #[arg(long, default_value_t = EmulatorConfig::default().tick, allow_negative_numbers = true)]
    pub tick: f64,
    /// A node without a setpoint for this long (s) stops its motor
    #[arg(long, default_value_t = EmulatorConfig::default().watchdog, allow_negative_numbers = true)]
    pub watchdog: f64,
    /// Encoder counts per metre announced and counted
    #[arg(
        long = "counts-per-metre",
        default_value_t = EmulatorConfig::default().counts_per_metre,
        allow_negative_numbers = true
    )]
    pub counts_per_metre: u32,
    /// Bus address of each roller, R1 first (default 1, 2, …)
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "A,..",
        allow_hyphen_values = true
    )]
    pub addresses: Vec<u8>,
    /// Do not send TRUTH frames (behave like real hardware)
    #[arg(long = "no-truth")]
    pub no_truth: bool,
    /// Give up if no client connects within this many wall seconds
    #[arg(
        long = "accept-timeout",
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub accept_timeout: Option<f64>,
    /// Lockstep (with `truss run --lockstep`): device time stands still between polls and
    /// each poll advances the robot by exactly one control period, whatever the wall clock
    /// does. Removes the real-time latency between the poll and the next setpoints, so that a
    /// session reproduces the in-process `truss track` run up to the wire's rounding; refuses
    /// --loss, --corrupt and --latency (docs/hardware.md)
    #[arg(long)]
    pub lockstep: bool,
    /// With --lockstep: the control rate (Hz) of the `truss run` it serves, Δt = 1/rate
    /// (default: the default Δt of `truss run`, 2 Hz)
    #[arg(long, requires = "lockstep", allow_negative_numbers = true)]
    pub rate: Option<f64>,
}

/// Parse ROLLER:TIME entries of an emulator fault option.
fn parse_timed(
    option: &str,
    entries: &[String],
    truss: &truss_model::Truss,
) -> Result<Vec<TimedFailure>, CliError> {
    parse_fail_at(entries, truss).map_err(|e| CliError::Input {
        message: e.to_string().replace("--fail-at", option),
    })
}

/// The emulator configuration the arguments describe.
pub fn emulator_config(
    args: &EmulateArgs,
    truss: &truss_model::Truss,
) -> Result<EmulatorConfig, CliError> {
    let mut plant = scenario_plant(
        truss,
        Condition::AllOn,
        &args.disturbance.profile()?,
        args.seed,
    );
    plant.failed = truss.roller_indices(&args.broken)?;
    for (roller, factor) in parse_degrade(&args.degrade, truss)? {
        match plant.speed_factors.iter_mut().find(|s| s.roller == roller) {
            Some(s) => s.factor *= factor,
            None => plant.speed_factors.push(SpeedFactor { roller, factor }),
        }
    }
    plant.failures_at = parse_fail_at(&args.fail_at, truss)?;
    plant
        .validate(truss.num_rollers(), truss.num_edges())
        .map_err(|e| CliError::Input {
            message: e.to_string(),
        })?;
    if let Some(t) = args.disconnect_at {
        if !(t.is_finite() && t >= 0.0) {
            return Err(CliError::Input {
                message: format!("--disconnect-at {t} must be finite and ≥ 0 s"),
            });
        }
    }
    if let Some(t) = args.accept_timeout {
        if !(t.is_finite() && t > 0.0) {
            return Err(CliError::Input {
                message: format!("--accept-timeout {t} must be finite and > 0 s"),
            });
        }
    }
    let lockstep = match (args.lockstep, args.rate) {
        (false, _) => None,
        (true, None) => Some(defaults::DT),
        (true, Some(rate)) if rate.is_finite() && rate > 0.0 => Some(1.0 / rate),
        (true, Some(rate)) => {
            return Err(CliError::Input {
                message: format!("--rate {rate} must be finite and > 0 Hz"),
            })
        }
    };
    Ok(EmulatorConfig {
        plant,
        faults: Faults {
            loss: args.loss,
            corrupt: args.corrupt,
            latency: args.latency,
            stalls: parse_timed("--stall", &args.stall, truss)?,
            silent: parse_timed("--silent", &args.silent, truss)?,
            disconnect_at: args.disconnect_at,
            seed: args.fault_seed,
        },
        time_scale: args.time_scale,
        tick: args.tick,
        watchdog: args.watchdog,
        counts_per_metre: args.counts_per_metre,
        addresses: args.addresses.clone(),
        truth: !args.no_truth,
        accept_timeout: args.accept_timeout,
        lockstep,
    })
}

/// The `--json` report of `truss emulate`: the session's report and where it was served.
#[derive(Debug, Clone, serde::Serialize)]
struct SessionReport<'a> {
    #[serde(flatten)]
    report: &'a EmulatorReport,
    /// `tcp:ADDR` or `serial:PTY`: what `truss run --plant` takes.
    endpoint: String,
    /// The pty's slave path (with --pty).
    #[serde(skip_serializing_if = "Option::is_none")]
    pty: Option<String>,
    /// The symlink to the slave (with --link).
    #[serde(skip_serializing_if = "Option::is_none")]
    link: Option<String>,
}

/// Run `truss emulate`: serve one session, then report it.
pub fn run(args: &EmulateArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let truss = args.common.truss.load()?;
    let config = emulator_config(args, &truss)?;
    // Bad settings are refused before a port is bound or anything is printed.
    crate::hardware::emulator::validate(&truss, &config)?;
    let stop = super::run::interrupt_flag();
    let (report, endpoint, pty, link) = if args.pty {
        let device = PtyDevice::open(args.link.as_deref())?;
        let path = device.path().to_string();
        let link = device.link().map(|l| l.display().to_string());
        // The path goes to stderr so that stdout holds only the report; with --json as a
        // JSON object, so that a script can read it before the session.
        if args.common.json {
            eprintln!(
                "{}",
                serde_json::json!({"listening": format!("serial:{path}"), "pty": path, "link": link})
            );
        } else {
            eprintln!("listening on {path}");
        }
        let report = serve_pty(device, &truss, &config, stop)?;
        (report, format!("serial:{path}"), Some(path), link)
    } else {
        let listener = TcpListener::bind(&args.listen).map_err(|e| CliError::Input {
            message: format!("--listen {}: {e}", args.listen),
        })?;
        let addr = listener
            .local_addr()
            .map_or_else(|_| args.listen.clone(), |a| a.to_string());
        // The address goes to stderr so that stdout holds only the report.
        eprintln!("listening on {addr}");
        let report = serve(&listener, &truss, &config, stop)?;
        (report, format!("tcp:{addr}"), None, None)
    };
    let json = SessionReport {
        report: &report,
        endpoint,
        pty,
        link,
    };
    args.common.print(out, &json, || {
        format!(
            "emulator session on {} ended after {:.1} s: {}; {} frames sent ({} lost, {} corrupted), {} setpoint and {} stop-all frames applied, {} received frames dropped, {} corrupted, {} corrupt lines counted\n",
            json.endpoint,
            report.time_s,
            report.ended,
            report.frames_sent,
            report.dropped_out,
            report.corrupted_out,
            report.setpoints,
            report.stops,
            report.dropped_in,
            report.corrupted_in,
            report.reader.corrupt,
        )
    })
}
