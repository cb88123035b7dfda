//! Closed-loop control of isoperimetric truss robots (SPEC §3–5): the `truss` command line,
//! and (as they land) the controller, simulated plant, estimators and analyses it drives.
//!
//! The binary is a thin shell over [`cli`]: [`cli::parse`] reads the arguments,
//! [`cli::run`] executes a subcommand, and every failure is a [`CliError`] whose message is
//! one line.

pub mod cli;
mod error;

pub use error::CliError;
