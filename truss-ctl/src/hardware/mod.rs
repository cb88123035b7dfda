//! The hardware bridge (feature `hardware`, docs/hardware.md): the roller-bus wire protocol,
//! serial and TCP transports, [`HardwarePlant`] (the [`Plant`](crate::Plant) trait over a
//! byte stream), the wall-clock real-time loop behind `truss run`, and the roller-firmware
//! emulator behind `truss emulate`.
//!
//! - [`protocol`]: frames, messages, CRC, the counting [`FrameReader`](protocol::FrameReader);
//! - [`transport`]: [`Endpoint`] (`tcp:HOST:PORT`, `serial:PATH[@BAUD]`) and the byte streams;
//! - [`map`]: which bus address drives which roller, counts per metre, direction;
//! - [`plant`]: [`HardwarePlant`];
//! - [`realtime`]: the paced loop with its halts and its JSON-lines log;
//! - [`emulator`]: [`SimulatedPlant`](crate::SimulatedPlant) behind the protocol, with faults;
//! - [`encoders`]: the emulator's encoder noise, drawn as the in-process plant draws it;
//! - [`pty`]: the emulator on a pseudo-terminal pair (unix), for the serial transport.

pub mod emulator;
pub mod encoders;
pub mod map;
pub mod plant;
pub mod protocol;
pub mod pty;
pub mod realtime;
pub mod transport;

use thiserror::Error;

pub use emulator::{serve, EmulatorConfig, EmulatorReport, Faults};
pub use map::{RollerChannel, RollerMapEntry, RollerMapFile};
pub use plant::{HardwareConfig, HardwarePlant, LinkCounters};
pub use pty::{serve_pty, PtyDevice};
pub use realtime::{run_realtime, HaltCause, RealtimeHalt, RealtimeRecord, RealtimeSettings};
pub use transport::{Endpoint, Received, Transport};

/// Why the link to a robot could not be set up or failed. Every message is one line.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum HardwareError {
    /// `--plant` (or an emulator address) is not a usable endpoint.
    #[error("endpoint {endpoint:?}: {reason}")]
    Endpoint {
        /// As given.
        endpoint: String,
        /// What is wrong.
        reason: String,
    },
    /// An operating-system I/O call failed.
    #[error("{what}: {message}")]
    Io {
        /// The operation.
        what: String,
        /// OS message.
        message: String,
    },
    /// The device closed the connection.
    #[error("the device closed the connection")]
    Closed,
    /// No valid frame arrived for longer than the link time-out.
    #[error("no frame from the device for {silent_s:.2} s (link time-out {timeout_s:.2} s)")]
    Silent {
        /// Device seconds since the last valid frame.
        silent_s: f64,
        /// The time-out (device s).
        timeout_s: f64,
    },
    /// The identification handshake failed.
    #[error("handshake: {0}")]
    Handshake(String),
    /// The roller-address map does not fit the truss or the bus.
    #[error("roller map: {0}")]
    Map(String),
    /// A setting is out of range.
    #[error("{field}: {reason}")]
    Config {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The run was interrupted (Ctrl-C).
    #[error("interrupted (stop-all sent)")]
    Interrupted,
}

impl From<HardwareError> for crate::control::PlantError {
    fn from(e: HardwareError) -> Self {
        crate::control::PlantError::Link {
            reason: e.to_string(),
        }
    }
}

/// Check that a time setting is finite and positive.
pub(crate) fn positive(field: &'static str, v: f64) -> Result<(), HardwareError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(HardwareError::Config {
            field,
            reason: format!("{v} must be finite and > 0"),
        })
    }
}

/// Join the non-empty lines of a message with "; ".
pub(crate) fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}
