//! The `truss` command line (docs/conventions.md §5): the top-level parser, the options every subcommand
//! shares, and dispatch. One file per subcommand; each exposes an `…Args` struct (flattening
//! [`CommonArgs`]) and a `run` that writes to a given stream.
//!
//! Conventions shared by all subcommands: the truss comes from `--preset NAME` or
//! `--truss FILE` (default preset [`DEFAULT_PRESET`]); `--json` prints one JSON object on
//! stdout instead of text; `--out DIR` also writes data files (CSV) there. Roller labels
//! are 1-based (R1 …) and vertex labels are those of the truss, as in the paper.

mod bench;
mod calibrate;
mod control_args;
mod emulate;
mod error;
mod figures_out;
mod inspect;
mod manipulability;
mod run;
mod step;
mod table;
mod text_table;
mod track;
mod workspace;

pub use bench::{BenchArgs, ScalingJson};
pub use calibrate::CalibrateArgs;
pub use control_args::{
    parse_degrade, prediction_parser, relative_sigma_min, solver_help, start_pose_warning,
    ControlArgs, MarginReport, BROKEN_HELP, PREDICTION_HELP, SIGMA_MIN_HELP,
};
pub use emulate::{emulator_config, EmulateArgs};
pub use error::CliError;
pub use inspect::{
    EdgeReport, InspectArgs, InspectReport, RollerReport, TriangleReport, VertexReport,
};
pub use manipulability::{ManipulabilityArgs, ManipulabilityReport};
pub use run::{interrupt_flag, run_with as run_on_robot, RunArgs, RunReport};
pub use step::{StepArgs, StepReport};
pub use table::{TableArgs, TableReport};
pub use text_table::Table;
pub use track::{DisturbanceArgs, TrackArgs, TrackReport};
pub use workspace::{WorkspaceArgs, WorkspaceReport};

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand};
use serde::Serialize;
use truss_model::{Truss, TrussDescription};

/// Preset used when neither `--preset` nor `--truss` is given.
pub const DEFAULT_PRESET: &str = "testbed-2d";

/// `truss`: inspect, control and analyse isoperimetric truss robots.
#[derive(Debug, Clone, Parser)]
#[command(name = "truss", version)]
pub struct Cli {
    /// The subcommand to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands of `truss`.
#[derive(Debug, Clone, Subcommand)]
pub enum Command {
    /// Geometry, rollers, rigidity margin, manipulability and Jacobian at the nominal pose
    Inspect(InspectArgs),
    /// Solve one control step (the paper's problem by default) and report it
    Step(StepArgs),
    /// Track the square path in simulation (open or closed loop)
    Track(TrackArgs),
    /// The paper's Table I scenarios in simulation
    Table(TableArgs),
    /// Manipulability and condition number along the square path, each roller failed in turn
    Manipulability(ManipulabilityArgs),
    /// Per-step solve time per backend (median, mean, p99, max), or the scaling study
    Bench(BenchArgs),
    /// Workspace of the target by radial sweeps and the reachability program, per roller
    /// failure, and the DTCBF against the fixed threshold
    Workspace(WorkspaceArgs),
    /// Fit the simulated plant's hardware effects to the paper's Table I and predict the
    /// cells not fitted
    Calibrate(CalibrateArgs),
    /// The square path on a robot over the wire protocol (serial or TCP), paced by the wall
    /// clock, with halts, stop-all on every error and a JSON-lines log
    Run(RunArgs),
    /// The roller-firmware emulator: a simulated robot served over TCP, with faults
    Emulate(EmulateArgs),
}

/// Which truss to work on: `--preset NAME` or `--truss FILE`, not both.
#[derive(Debug, Clone, Default, Args)]
#[group(multiple = false)]
pub struct TrussArgs {
    /// Preset or generator: testbed-2d, octahedron-3d, strip-N, lattice-K,
    /// octahedron-chain-N [default: testbed-2d]
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// TOML truss description (format: docs/truss-format.md)
    #[arg(long = "truss", value_name = "FILE")]
    pub truss_file: Option<PathBuf>,
}

impl TrussArgs {
    /// Build the selected truss: the description file if given, else the preset or generator
    /// (anything [`truss_model::named`] accepts), else [`DEFAULT_PRESET`].
    pub fn load(&self) -> Result<Truss, CliError> {
        let truss = match (&self.truss_file, &self.preset) {
            (Some(path), _) => TrussDescription::from_file(path)?,
            (None, Some(name)) => truss_model::named(name)?,
            (None, None) => truss_model::named(DEFAULT_PRESET)?,
        };
        Ok(truss)
    }
}

/// Options every subcommand flattens into its own arguments.
#[derive(Debug, Clone, Default, Args)]
pub struct CommonArgs {
    /// The truss to work on.
    #[command(flatten)]
    pub truss: TrussArgs,
    /// Print one JSON object on stdout instead of text
    #[arg(long)]
    pub json: bool,
    /// Also write data files (CSV) into this directory, creating it if needed
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

impl CommonArgs {
    /// Print a report: `report` as one line of JSON with `--json`, else the text `text()`.
    pub fn print<T: Serialize>(
        &self,
        out: &mut dyn Write,
        report: &T,
        text: impl FnOnce() -> String,
    ) -> Result<(), CliError> {
        let mut s = if self.json {
            serde_json::to_string(report)?
        } else {
            text()
        };
        if !s.ends_with('\n') {
            s.push('\n');
        }
        write_stdout(out, &s)
    }
}

/// Parse the process arguments. `--help` and `--version` print and exit with status 0; any
/// other command-line problem is [`CliError::Usage`] with a one-line message.
pub fn parse() -> Result<Cli, CliError> {
    parse_from(std::env::args_os())
}

/// [`parse`] from an explicit argument list (the first item is the program name).
pub fn parse_from<I, T>(args: I) -> Result<Cli, CliError>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    use clap::error::ErrorKind;
    match Cli::try_parse_from(args) {
        Ok(cli) => Ok(cli),
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            let names: Vec<String> = <Cli as clap::CommandFactory>::command()
                .get_subcommands()
                .map(|c| c.get_name().to_string())
                .collect();
            Err(CliError::Usage {
                message: format!(
                    "a subcommand is required: {} (see `truss --help`)",
                    names.join(", ")
                ),
            })
        }
        Err(e) => Err(CliError::Usage {
            message: clap_message(&e.to_string()),
        }),
    }
}

/// Run the parsed command, writing its report to standard output.
pub fn run(cli: Cli) -> Result<(), CliError> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    execute(&cli, &mut out)
}

/// Run the parsed command, writing its report to `out`.
pub fn execute(cli: &Cli, out: &mut dyn Write) -> Result<(), CliError> {
    match &cli.command {
        Command::Inspect(args) => inspect::run(args, out),
        Command::Step(args) => step::run(args, out),
        Command::Track(args) => track::run(args, out),
        Command::Table(args) => table::run(args, out),
        Command::Manipulability(args) => manipulability::run(args, out),
        Command::Bench(args) => bench::run(args, out),
        Command::Workspace(args) => workspace::run(args, out),
        Command::Calibrate(args) => calibrate::run(args, out),
        Command::Run(args) => run::run(args, out),
        Command::Emulate(args) => emulate::run(args, out),
    }
}

/// Write `contents` to `dir/name`, creating `dir` if needed; returns the path written.
pub fn write_output_file(dir: &Path, name: &str, contents: &str) -> Result<PathBuf, CliError> {
    std::fs::create_dir_all(dir).map_err(|e| CliError::write(dir.display().to_string(), &e))?;
    let path = dir.join(name);
    std::fs::write(&path, contents).map_err(|e| CliError::write(path.display().to_string(), &e))?;
    Ok(path)
}

/// Write to standard output; a closed pipe (`truss … | head`) is not an error.
fn write_stdout(out: &mut dyn Write, s: &str) -> Result<(), CliError> {
    match out.write_all(s.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(CliError::write("standard output", &e))
        }
        _ => Ok(()),
    }
}

/// Join the non-empty lines of a message with "; " so that it prints as one line.
pub fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// clap's error text without its "error:" prefix and usage block, on one line.
fn clap_message(rendered: &str) -> String {
    let body: Vec<&str> = rendered
        .lines()
        .take_while(|l| !l.starts_with("Usage:"))
        .filter(|l| !l.starts_with("For more information"))
        .collect();
    let message = one_line(&body.join("\n"));
    let message = message.strip_prefix("error: ").unwrap_or(&message);
    format!("{message} (see `truss --help`)")
}

/// Replace the default panic report (a multi-line trace) by one line on stderr. A panic is a
/// bug, never the user's fault: every bad input is a [`CliError`].
pub fn install_panic_hook() {
    std::panic::set_hook(Box::new(|info| {
        let payload = info.payload();
        let what = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown cause".to_string());
        let place = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        eprintln!(
            "error: internal error{place}: {} (this is a bug in truss, please report it)",
            one_line(&what)
        );
    }));
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn preset_and_truss_file_are_mutually_exclusive() {
        let e = parse_from(["truss", "inspect", "--preset", "x", "--truss", "y"]).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, CliError::Usage { .. }));
        assert!(!msg.contains('\n') && msg.contains("--truss"), "{msg}");
    }

    #[test]
    fn default_truss_is_the_testbed() {
        let cli = parse_from(["truss", "inspect"]).unwrap();
        let Command::Inspect(args) = cli.command else {
            panic!("not inspect")
        };
        assert_eq!(args.common.truss.load().unwrap().name(), DEFAULT_PRESET);
    }

    #[test]
    fn usage_errors_are_one_line() {
        let e = parse_from(["truss", "inspect", "--jsn"]).unwrap_err();
        let msg = e.to_string();
        assert!(!msg.contains('\n') && msg.contains("--jsn"), "{msg}");
        let e = parse_from(["truss"]).unwrap_err();
        assert!(!e.to_string().contains('\n'), "{e}");
    }
}
