//! The emulator on a pseudo-terminal pair (`truss emulate --pty`): the emulator holds the
//! master side and serves the protocol on it; `truss run --plant serial:PATH` opens the slave
//! side like any USB serial adapter, so the serial transport is exercised for real.
//!
//! A pty has no accept: the session starts with the first bytes the client writes. Until
//! then the emulator keeps its own handle of the slave open (without one, Linux reports a
//! hang-up on the master and a read would not wait); once the client is there it closes it,
//! so that the client's close shows on the master as a hang-up, which ends the session like
//! a closed TCP connection.
//!
//! Only on unix; elsewhere [`PtyDevice::open`] is a one-line [`HardwareError::Config`].

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use truss_model::Truss;

use super::emulator::EmulatorConfig;
use super::emulator::EmulatorReport;
use super::HardwareError;

/// A pseudo-terminal pair held by the emulator, with an optional symlink to its slave.
#[derive(Debug)]
pub struct PtyDevice {
    #[cfg(unix)]
    master: serialport::TTYPort,
    #[cfg(unix)]
    slave: Option<serialport::TTYPort>,
    path: String,
    link: Option<PathBuf>,
}

impl PtyDevice {
    /// Open a pty pair (raw mode) and, with `link`, point a symlink at its slave. An existing
    /// symlink at `link` is replaced (a stale one of an earlier session); any other file
    /// there is an error.
    #[cfg(unix)]
    pub fn open(link: Option<&Path>) -> Result<Self, HardwareError> {
        let (master, slave) = serialport::TTYPort::pair().map_err(|e| HardwareError::Io {
            what: "open a pseudo-terminal pair".into(),
            message: e.to_string(),
        })?;
        let path = serialport::SerialPort::name(&slave).ok_or_else(|| HardwareError::Io {
            what: "open a pseudo-terminal pair".into(),
            message: "the slave side has no path".into(),
        })?;
        if let Some(l) = link {
            make_link(l, &path)?;
        }
        Ok(Self {
            master,
            slave: Some(slave),
            path,
            link: link.map(Path::to_path_buf),
        })
    }

    /// Pseudo-terminals need a unix platform.
    #[cfg(not(unix))]
    pub fn open(_link: Option<&Path>) -> Result<Self, HardwareError> {
        Err(HardwareError::Config {
            field: "--pty",
            reason: "pseudo-terminals are available on unix platforms only (use --listen)".into(),
        })
    }

    /// The slave's device path (`/dev/pts/N`), what `truss run --plant serial:PATH` opens.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The symlink made to the slave, if any.
    pub fn link(&self) -> Option<&Path> {
        self.link.as_deref()
    }
}

impl Drop for PtyDevice {
    fn drop(&mut self) {
        // Remove the symlink only if it still points at this session's slave.
        if let Some(l) = &self.link {
            if std::fs::read_link(l).is_ok_and(|t| t == Path::new(&self.path)) {
                let _ = std::fs::remove_file(l);
            }
        }
    }
}

#[cfg(unix)]
fn make_link(link: &Path, target: &str) -> Result<(), HardwareError> {
    let err = |message: String| HardwareError::Io {
        what: format!("--link {}", link.display()),
        message,
    };
    match std::fs::symlink_metadata(link) {
        Ok(m) if m.file_type().is_symlink() => {
            std::fs::remove_file(link).map_err(|e| err(e.to_string()))?;
        }
        Ok(_) => return Err(err("exists and is not a symlink".into())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(err(e.to_string())),
    }
    std::os::unix::fs::symlink(target, link).map_err(|e| err(e.to_string()))
}

/// Serve one session on the master side of `pty`: wait for the client's first bytes (at most
/// the accept time-out), then emulate as [`serve`](super::serve) does over TCP, until the
/// client closes the slave, the disconnect fault fires, or `stop` is set.
#[cfg(unix)]
pub fn serve_pty(
    mut pty: PtyDevice,
    truss: &Truss,
    config: &EmulatorConfig,
    stop: &AtomicBool,
) -> Result<EmulatorReport, HardwareError> {
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};

    use super::emulator::{check_accept_timeout, not_connected, run_session, validate};
    use super::transport::{PtyMaster, Received, Transport};

    validate(truss, config)?;
    let master = pty
        .master
        .try_clone_native()
        .map_err(|e| HardwareError::Io {
            what: "use the pseudo-terminal".into(),
            message: e.to_string(),
        })?;
    let mut link = PtyMaster::new(master, &pty.path);
    let waited = Instant::now();
    let mut buf = vec![0u8; 4096];
    let first = loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(not_connected());
        }
        check_accept_timeout(config, waited)?;
        match link.recv(&mut buf, Duration::from_millis(20))? {
            Received::Data(n) => break buf[..n].to_vec(),
            Received::Timeout => {}
            // Our own slave handle is open, so a hang-up means the pty itself failed.
            Received::Closed => {
                return Err(HardwareError::Io {
                    what: format!("pseudo-terminal {}", pty.path),
                    message: "hung up before a client connected".into(),
                })
            }
        }
    };
    // The client has the slave open now: let its close be seen.
    pty.slave = None;
    let report = run_session(Box::new(link), first, truss, config, stop);
    drop(pty);
    report
}

/// Pseudo-terminals need a unix platform.
#[cfg(not(unix))]
pub fn serve_pty(
    _pty: PtyDevice,
    _truss: &Truss,
    _config: &EmulatorConfig,
    _stop: &AtomicBool,
) -> Result<EmulatorReport, HardwareError> {
    Err(HardwareError::Config {
        field: "--pty",
        reason: "pseudo-terminals are available on unix platforms only (use --listen)".into(),
    })
}
