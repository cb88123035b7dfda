//! Byte streams the protocol runs over: a TCP connection (the emulator, or a network bridge)
//! and a serial port (the USB link to the radio bridge node).

use std::io::{ErrorKind, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

use super::HardwareError;

/// Default baud rate of `serial:PATH` without `@BAUD`.
pub const DEFAULT_BAUD: u32 = 115_200;

/// What a read with a time-out gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    /// This many bytes were read into the buffer (> 0).
    Data(usize),
    /// Nothing arrived within the time-out.
    Timeout,
    /// The other end closed the stream.
    Closed,
}

/// A bidirectional byte stream with a read time-out.
pub trait Transport: Send {
    /// Write all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> Result<(), HardwareError>;
    /// Read what is available, waiting at most `timeout`; a zero time-out does not wait (it
    /// reads what is already buffered, else reports [`Received::Timeout`]).
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Received, HardwareError>;
    /// A one-line description (`tcp:127.0.0.1:7000`, `serial:/dev/ttyUSB0@115200`).
    fn describe(&self) -> String;
}

/// Where the robot is: `tcp:HOST:PORT` or `serial:PATH[@BAUD]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// A TCP server (the emulator or a network bridge).
    Tcp(String),
    /// A serial device and its baud rate.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        path: String,
        /// Baud rate.
        baud: u32,
    },
}

impl std::str::FromStr for Endpoint {
    type Err = HardwareError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |why: &str| HardwareError::Endpoint {
            endpoint: s.to_string(),
            reason: why.to_string(),
        };
        if let Some(addr) = s.strip_prefix("tcp:") {
            let (host, port) = addr
                .rsplit_once(':')
                .ok_or_else(|| bad("expected tcp:HOST:PORT"))?;
            if host.is_empty() || port.parse::<u16>().is_err() {
                return Err(bad("expected tcp:HOST:PORT with a port 0–65535"));
            }
            Ok(Endpoint::Tcp(addr.to_string()))
        } else if let Some(rest) = s.strip_prefix("serial:") {
            let (path, baud) = match rest.rsplit_once('@') {
                Some((p, b)) => (
                    p,
                    b.parse::<u32>()
                        .ok()
                        .filter(|&b| b > 0)
                        .ok_or_else(|| bad("the baud rate after '@' must be a positive integer"))?,
                ),
                None => (rest, DEFAULT_BAUD),
            };
            if path.is_empty() {
                return Err(bad("expected serial:PATH[@BAUD]"));
            }
            Ok(Endpoint::Serial {
                path: path.to_string(),
                baud,
            })
        } else {
            Err(bad("expected tcp:HOST:PORT or serial:PATH[@BAUD]"))
        }
    }
}

impl Endpoint {
    /// Open the endpoint, waiting at most `timeout` to connect.
    pub fn open(&self, timeout: Duration) -> Result<Box<dyn Transport>, HardwareError> {
        match self {
            Endpoint::Tcp(addr) => Ok(Box::new(TcpTransport::connect(addr, timeout)?)),
            Endpoint::Serial { path, baud } => Ok(Box::new(SerialTransport::open(path, *baud)?)),
        }
    }
}

fn io_error(what: &str, e: &std::io::Error) -> HardwareError {
    HardwareError::Io {
        what: what.to_string(),
        message: e.to_string(),
    }
}

/// TCP transport.
#[derive(Debug)]
pub struct TcpTransport {
    stream: TcpStream,
    peer: String,
}

impl TcpTransport {
    /// Connect to `addr` (`HOST:PORT`).
    pub fn connect(addr: &str, timeout: Duration) -> Result<Self, HardwareError> {
        let addrs: Vec<_> = addr
            .to_socket_addrs()
            .map_err(|e| io_error(&format!("resolve {addr}"), &e))?
            .collect();
        let mut last = None;
        for a in &addrs {
            match TcpStream::connect_timeout(a, timeout.max(Duration::from_millis(1))) {
                Ok(stream) => return Self::from_stream(stream),
                Err(e) => last = Some(e),
            }
        }
        Err(match last {
            Some(e) => io_error(&format!("connect to tcp:{addr}"), &e),
            None => HardwareError::Endpoint {
                endpoint: format!("tcp:{addr}"),
                reason: "the host name resolves to no address".into(),
            },
        })
    }

    /// Wrap an accepted or connected stream.
    pub fn from_stream(stream: TcpStream) -> Result<Self, HardwareError> {
        stream
            .set_nodelay(true)
            .map_err(|e| io_error("set TCP_NODELAY", &e))?;
        let peer = stream
            .peer_addr()
            .map_or_else(|_| "?".to_string(), |a| a.to_string());
        Ok(Self { stream, peer })
    }
}

impl Transport for TcpTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), HardwareError> {
        self.stream.write_all(bytes).map_err(|e| match e.kind() {
            ErrorKind::BrokenPipe | ErrorKind::ConnectionReset | ErrorKind::ConnectionAborted => {
                HardwareError::Closed
            }
            _ => io_error("send", &e),
        })
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Received, HardwareError> {
        // A read time-out of zero means "for ever" to the socket: read without blocking.
        let now_only = timeout.is_zero();
        if now_only {
            self.stream
                .set_nonblocking(true)
                .map_err(|e| io_error("set non-blocking", &e))?;
        } else {
            self.stream
                .set_read_timeout(Some(timeout))
                .map_err(|e| io_error("set read time-out", &e))?;
        }
        let got = self.stream.read(buf);
        if now_only {
            self.stream
                .set_nonblocking(false)
                .map_err(|e| io_error("set blocking", &e))?;
        }
        match got {
            Ok(0) => Ok(Received::Closed),
            Ok(n) => Ok(Received::Data(n)),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                Ok(Received::Timeout)
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => Ok(Received::Timeout),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::ConnectionReset | ErrorKind::ConnectionAborted
                ) =>
            {
                Ok(Received::Closed)
            }
            Err(e) => Err(io_error("receive", &e)),
        }
    }
    fn describe(&self) -> String {
        format!("tcp:{}", self.peer)
    }
}

/// Serial-port transport (8N1, no flow control).
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
    path: String,
    baud: u32,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("path", &self.path)
            .field("baud", &self.baud)
            .finish()
    }
}

impl SerialTransport {
    /// Open `path` at `baud`.
    pub fn open(path: &str, baud: u32) -> Result<Self, HardwareError> {
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(10))
            .open()
            .map_err(|e| HardwareError::Io {
                what: format!("open serial:{path}"),
                message: e.to_string(),
            })?;
        Ok(Self {
            port,
            path: path.to_string(),
            baud,
        })
    }
}

impl Transport for SerialTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), HardwareError> {
        self.port
            .write_all(bytes)
            .and_then(|()| self.port.flush())
            .map_err(|e| match e.kind() {
                // The other end hung up: a USB adapter pulled out, the emulator's pty closed.
                ErrorKind::BrokenPipe => HardwareError::Closed,
                _ => io_error("send", &e),
            })
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Received, HardwareError> {
        // serialport waits in ppoll/poll, so a zero time-out returns at once.
        self.port
            .set_timeout(timeout)
            .map_err(|e| HardwareError::Io {
                what: "set serial time-out".into(),
                message: e.to_string(),
            })?;
        match self.port.read(buf) {
            Ok(0) => Ok(Received::Timeout),
            Ok(n) => Ok(Received::Data(n)),
            Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => {
                Ok(Received::Timeout)
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => Ok(Received::Timeout),
            // A USB adapter pulled out: the device is gone.
            Err(e) if e.kind() == ErrorKind::BrokenPipe => Ok(Received::Closed),
            Err(e) => Err(io_error("receive", &e)),
        }
    }
    fn describe(&self) -> String {
        format!("serial:{}@{}", self.path, self.baud)
    }
}

/// The master side of a pseudo-terminal pair, as the emulator serves it (`truss emulate
/// --pty`, [`super::pty`]). A hang-up (the client closed the slave) reads as
/// [`Received::Closed`]: on Linux the master's poll reports `POLLHUP` and a read `EIO`.
#[cfg(unix)]
pub struct PtyMaster {
    port: serialport::TTYPort,
    path: String,
}

#[cfg(unix)]
impl std::fmt::Debug for PtyMaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PtyMaster")
            .field("slave", &self.path)
            .finish()
    }
}

#[cfg(unix)]
impl PtyMaster {
    /// Wrap the master `port` of the pair whose slave is `slave_path`.
    pub fn new(port: serialport::TTYPort, slave_path: &str) -> Self {
        Self {
            port,
            path: slave_path.to_string(),
        }
    }
}

#[cfg(unix)]
impl Transport for PtyMaster {
    fn send(&mut self, bytes: &[u8]) -> Result<(), HardwareError> {
        use serialport::SerialPort as _;
        // A client that stops reading fills the slave's input queue; wait up to 1 s for room.
        self.port
            .set_timeout(Duration::from_secs(1))
            .map_err(|e| HardwareError::Io {
                what: "set pty time-out".into(),
                message: e.to_string(),
            })?;
        self.port.write_all(bytes).map_err(|e| match e.kind() {
            ErrorKind::BrokenPipe | ErrorKind::Other => HardwareError::Closed,
            _ => io_error("send", &e),
        })
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Received, HardwareError> {
        use serialport::SerialPort as _;
        self.port
            .set_timeout(timeout)
            .map_err(|e| HardwareError::Io {
                what: "set pty time-out".into(),
                message: e.to_string(),
            })?;
        match self.port.read(buf) {
            Ok(0) => Ok(Received::Closed),
            Ok(n) => Ok(Received::Data(n)),
            Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => {
                Ok(Received::Timeout)
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => Ok(Received::Timeout),
            // POLLHUP (BrokenPipe) or EIO (Other): no process has the slave open any more.
            Err(e) if matches!(e.kind(), ErrorKind::BrokenPipe | ErrorKind::Other) => {
                Ok(Received::Closed)
            }
            Err(e) => Err(io_error("receive", &e)),
        }
    }
    fn describe(&self) -> String {
        format!("pty:{}", self.path)
    }
}
