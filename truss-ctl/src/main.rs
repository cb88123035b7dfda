//! The `truss` command: inspect, control and analyse isoperimetric truss robots.
//! All logic lives in [`truss_ctl::cli`]; this file only reports the outcome.

use std::process::ExitCode;

fn main() -> ExitCode {
    truss_ctl::cli::install_panic_hook();
    match truss_ctl::cli::parse().and_then(truss_ctl::cli::run) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", truss_ctl::cli::one_line(&e.to_string()));
            ExitCode::from(2)
        }
    }
}
