//! The roller-firmware emulator behind `truss emulate`: a [`SimulatedPlant`] served over the
//! wire protocol on TCP, as the radio bridge and its roller nodes would, with faults.
//!
//! Device time runs at `time_scale` × wall time from the moment a client connects. The
//! plant advances in ticks of [`EmulatorConfig::tick`] device seconds; at every tick each
//! roller node sends its telemetry (encoder counts, clock, flags), the bridge a heartbeat and
//! (unless disabled) a `TRUTH` frame with the true joint positions. A setpoint frame takes
//! effect when it arrives: the plant is first advanced to that instant under the previous
//! command, so command latency is modelled to the arrival time, not to the tick. A heartbeat
//! from the PC is a poll: the plant is advanced to its arrival and every node answers with
//! its telemetry at once. A node that has heard no setpoint for [`EmulatorConfig::watchdog`]
//! stops its motor.
//!
//! Faults ([`Faults`]): each frame, in either direction, is lost with probability `loss` and
//! otherwise has one byte altered with probability `corrupt` (drawn from a seeded RNG);
//! every frame is delivered `latency` device seconds late; a roller can stall at a time (its
//! motor stops for good and it flags `STALLED` while commanded), go silent at a time (its
//! node stops sending and hearing frames, and its watchdog stops its motor), and the whole
//! bridge can drop the connection at a time. `TRUTH` frames are instrumentation, exempt
//! from loss and corruption.
//!
//! **Lockstep** ([`EmulatorConfig::lockstep`], `truss emulate --lockstep`, with `truss run
//! --lockstep`): device time no longer follows the wall clock. It stands still until a poll
//! arrives, and each poll after the session's first advances the plant by exactly one
//! control period under the command in force, in the plant's own substeps (`substeps` of
//! Δt/`substeps` each, the in-process plant's integration), before the nodes answer. The
//! first poll is the reading the PC's estimator starts from. There are no periodic ticks; the
//! nodes answer the stop-all frames of the handshake (before the first poll, so that it
//! completes) and otherwise only polls, each answer ending with the bridge's heartbeat and the `TRUTH`
//! frame. A setpoint or stop-all frame takes effect for the whole period that the next poll
//! closes. What separates such a session from the in-process run of the same seed is then
//! only the wire's rounding (int16 setpoints, integer counts, µm truth frames); the latency
//! between the poll and the next setpoints, which a real robot and a real-time session have,
//! is gone by construction. Lockstep needs a lossless, undelayed link (a lost poll would put
//! the two clocks a period apart), so it refuses the loss, corruption and latency faults.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use truss_model::Truss;

use super::encoders::EncoderSampler;
use super::protocol::{
    encode, Flags, FrameReader, Message, ReaderCounters, RollerId, MAX_LINE, SETPOINT_UNIT,
    TRUTH_UNIT,
};
use super::transport::{Received, TcpTransport, Transport};
use super::{positive, HardwareError};
use crate::control::plant::{Plant, SimulatedPlant, SimulatedPlantConfig, TimedFailure};

/// Lockstep: the longest wall-clock wait for the client's next bytes before the stop flag
/// and the disconnect fault are looked at again.
const LOCKSTEP_WAIT: Duration = Duration::from_millis(20);

/// Faults the emulator injects.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Faults {
    /// Probability that a frame (either direction) is lost, in [0, 1).
    pub loss: f64,
    /// Probability that a frame that is not lost has one byte altered, in [0, 1).
    pub corrupt: f64,
    /// Extra delivery delay of every frame, device seconds (≥ 0).
    pub latency: f64,
    /// Rollers whose motor stalls for good at a time (0-based roller, device s).
    pub stalls: Vec<TimedFailure>,
    /// Rollers whose node stops answering at a time (0-based roller, device s).
    pub silent: Vec<TimedFailure>,
    /// Drop the connection at this device time.
    pub disconnect_at: Option<f64>,
    /// Seed of the fault RNG.
    pub seed: u64,
}

/// Settings of the emulator.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// The simulated robot (its failures, speed factors, lag, encoders, seed).
    pub plant: SimulatedPlantConfig,
    /// Injected faults.
    pub faults: Faults,
    /// Device seconds per wall second.
    pub time_scale: f64,
    /// Plant update and telemetry interval (device s). Default 0.05.
    pub tick: f64,
    /// A node without a setpoint for this long stops its motor (device s). Default 1.0.
    pub watchdog: f64,
    /// Counts per metre the nodes announce and count in. Default 10 000 (0.1 mm).
    pub counts_per_metre: u32,
    /// Bus address of each active roller (R1 first); empty for 1, 2, ….
    pub addresses: Vec<u8>,
    /// Send `TRUTH` frames. Default true.
    pub truth: bool,
    /// Give up waiting for a client after this many wall seconds (None: wait for ever).
    pub accept_timeout: Option<f64>,
    /// Lockstep with this control period (device s): every poll but the first advances the
    /// plant by exactly one period (module documentation). None (the default): device time
    /// runs at `time_scale` × wall time.
    pub lockstep: Option<f64>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            plant: SimulatedPlantConfig::default(),
            faults: Faults::default(),
            time_scale: 1.0,
            tick: 0.05,
            watchdog: 1.0,
            counts_per_metre: 10_000,
            addresses: Vec::new(),
            truth: true,
            accept_timeout: None,
            lockstep: None,
        }
    }
}

/// What one emulator session did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct EmulatorReport {
    /// Device time at the end (s).
    pub time_s: f64,
    /// Why the session ended.
    pub ended: String,
    /// Frames sent (after losses).
    pub frames_sent: u64,
    /// Outgoing frames dropped by the loss fault.
    pub dropped_out: u64,
    /// Outgoing frames corrupted by the fault.
    pub corrupted_out: u64,
    /// Incoming frames dropped by the loss fault.
    pub dropped_in: u64,
    /// Incoming frames corrupted by the fault.
    pub corrupted_in: u64,
    /// What the emulator's frame reader counted (after the incoming faults).
    pub reader: ReaderCounters,
    /// Setpoint frames applied.
    pub setpoints: u64,
    /// Stop-all frames received.
    pub stops: u64,
    /// Periods in which the plant could not realise its lengths (motors cut).
    pub plant_errors: u64,
    /// Largest |command| (m/s) in force when the session ended, per roller.
    pub final_command: Vec<f64>,
}

struct Session<'a> {
    config: &'a EmulatorConfig,
    plant: SimulatedPlant,
    encoders: EncoderSampler,
    addresses: Vec<u8>,
    rng: ChaCha8Rng,
    link: Box<dyn Transport>,
    reader: FrameReader,
    seq: u16,
    command: Vec<f64>,
    last_set: Vec<f64>,
    over_current: bool,
    pending_in: Vec<u8>,
    inbox: VecDeque<(f64, Vec<u8>)>,
    outbox: VecDeque<(f64, Vec<u8>)>,
    report: EmulatorReport,
    start: Instant,
    /// Polls received (lockstep: every one but the first closes a period).
    polls: u64,
}

/// Validate the configuration against `truss` (also done by [`serve`]; call it first to
/// refuse bad settings before binding a port).
pub fn validate(truss: &Truss, c: &EmulatorConfig) -> Result<(), HardwareError> {
    positive("time scale", c.time_scale)?;
    positive("tick", c.tick)?;
    positive("watchdog", c.watchdog)?;
    let f = &c.faults;
    for (field, p) in [("loss rate", f.loss), ("corrupt rate", f.corrupt)] {
        if !(0.0..1.0).contains(&p) {
            return Err(HardwareError::Config {
                field,
                reason: format!("{p} must lie in [0, 1)"),
            });
        }
    }
    if !(f.latency.is_finite() && f.latency >= 0.0) {
        return Err(HardwareError::Config {
            field: "latency",
            reason: format!("{} must be finite and ≥ 0", f.latency),
        });
    }
    let m = truss.num_rollers();
    for t in f.stalls.iter().chain(&f.silent) {
        if t.roller >= m || !(t.time.is_finite() && t.time >= 0.0) {
            return Err(HardwareError::Config {
                field: "stall/silent fault",
                reason: format!(
                    "R{} at {} s: the roller must exist and the time be ≥ 0",
                    t.roller + 1,
                    t.time
                ),
            });
        }
    }
    if c.counts_per_metre == 0 {
        return Err(HardwareError::Config {
            field: "counts per metre",
            reason: "must be > 0".into(),
        });
    }
    if !c.addresses.is_empty() {
        if c.addresses.len() != m {
            return Err(HardwareError::Config {
                field: "addresses",
                reason: format!("{} given for {m} rollers", c.addresses.len()),
            });
        }
        for (k, a) in c.addresses.iter().enumerate() {
            if c.addresses[..k].contains(a) {
                return Err(HardwareError::Config {
                    field: "addresses",
                    reason: format!("address {a} is used twice"),
                });
            }
        }
    }
    if m > 254 {
        return Err(HardwareError::Config {
            field: "addresses",
            reason: format!("{m} rollers do not fit the one-byte address space"),
        });
    }
    if let Some(period) = c.lockstep {
        positive("lockstep period", period)?;
        for (fault, on) in [
            ("loss", f.loss > 0.0),
            ("corrupt", f.corrupt > 0.0),
            ("latency", f.latency > 0.0),
        ] {
            if on {
                return Err(HardwareError::Config {
                    field: "lockstep",
                    reason: format!(
                        "the {fault} fault needs real time (a lost or late poll would put the two clocks a period apart)"
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Serve one client on `listener`: wait for a connection, then emulate until the client
/// closes it, the disconnect fault fires, or `stop` is set. The plant is built from
/// `config.plant` (with the stall faults added as mid-run failures) when the client connects.
pub fn serve(
    listener: &TcpListener,
    truss: &Truss,
    config: &EmulatorConfig,
    stop: &AtomicBool,
) -> Result<EmulatorReport, HardwareError> {
    validate(truss, config)?;
    let io = |what: &str, e: std::io::Error| HardwareError::Io {
        what: what.to_string(),
        message: e.to_string(),
    };
    listener
        .set_nonblocking(true)
        .map_err(|e| io("listen", e))?;
    let waited = Instant::now();
    let stream = loop {
        match listener.accept() {
            Ok((s, _)) => break s,
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if stop.load(Ordering::Relaxed) {
                    return Ok(not_connected());
                }
                check_accept_timeout(config, waited)?;
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) => return Err(io("accept", e)),
        }
    };
    stream
        .set_nonblocking(false)
        .map_err(|e| io("configure the connection", e))?;
    let link = TcpTransport::from_stream(stream)?;
    run_session(Box::new(link), Vec::new(), truss, config, stop)
}

/// The report of a session that never started.
pub(crate) fn not_connected() -> EmulatorReport {
    EmulatorReport {
        ended: "stopped before a client connected".into(),
        ..EmulatorReport::default()
    }
}

/// Fail once the accept time-out has passed since `waited`.
pub(crate) fn check_accept_timeout(
    config: &EmulatorConfig,
    waited: Instant,
) -> Result<(), HardwareError> {
    if config
        .accept_timeout
        .is_some_and(|t| waited.elapsed().as_secs_f64() > t)
    {
        return Err(HardwareError::Handshake(
            "no client connected within the accept time-out".into(),
        ));
    }
    Ok(())
}

/// Emulate one session over `link`, whose client has just appeared (`first` holds bytes it
/// already sent, if any): device time starts now.
pub(crate) fn run_session(
    link: Box<dyn Transport>,
    first: Vec<u8>,
    truss: &Truss,
    config: &EmulatorConfig,
    stop: &AtomicBool,
) -> Result<EmulatorReport, HardwareError> {
    let mut plant_config = config.plant.clone();
    plant_config.substeps = 1;
    // The plant runs noise-free; the sampler applies the encoder noise and quantisation, one
    // draw per poll, as the in-process plant draws one per period (super::encoders).
    let encoders = EncoderSampler::new(&config.plant, truss.num_rollers());
    plant_config.encoder_noise = 0.0;
    plant_config.encoder_step = 0.0;
    for s in &config.faults.stalls {
        match plant_config
            .failures_at
            .iter_mut()
            .find(|f| f.roller == s.roller)
        {
            Some(f) => f.time = f.time.min(s.time),
            None => plant_config.failures_at.push(*s),
        }
    }
    let plant = SimulatedPlant::new(truss, plant_config).map_err(|e| HardwareError::Config {
        field: "emulated plant",
        reason: e.to_string(),
    })?;
    let m = truss.num_rollers();
    let addresses = if config.addresses.is_empty() {
        // m ≤ 254 was checked.
        (1..=m).map(|a| a as u8).collect()
    } else {
        config.addresses.clone()
    };
    let mut s = Session {
        config,
        plant,
        encoders,
        addresses,
        rng: ChaCha8Rng::seed_from_u64(config.faults.seed),
        link,
        reader: FrameReader::new(),
        seq: 0,
        command: vec![0.0; m],
        last_set: vec![f64::NEG_INFINITY; m],
        over_current: false,
        pending_in: Vec::new(),
        inbox: VecDeque::new(),
        outbox: VecDeque::new(),
        report: EmulatorReport::default(),
        start: Instant::now(),
        polls: 0,
    };
    if !first.is_empty() {
        s.incoming(&first);
    }
    let ended = s.run(stop)?;
    s.report.ended = ended;
    s.report.time_s = s.plant.time();
    s.report.reader = s.reader.counters();
    s.report.final_command = s.command.clone();
    Ok(s.report)
}

impl Session<'_> {
    /// Device time: wall time × time scale, or in lockstep the plant's own clock.
    fn now(&self) -> f64 {
        if self.config.lockstep.is_some() {
            self.plant.time()
        } else {
            self.start.elapsed().as_secs_f64() * self.config.time_scale
        }
    }

    fn run(&mut self, stop: &AtomicBool) -> Result<String, HardwareError> {
        let tick = self.config.tick;
        let mut next_tick = tick;
        let mut buf = vec![0u8; 4096];
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok("stopped".into());
            }
            let now = self.now();
            if let Some(t) = self.config.faults.disconnect_at {
                if now >= t {
                    self.advance_to(t);
                    return Ok(format!("disconnect fault at {t} s"));
                }
            }
            if self.config.lockstep.is_none() && now >= next_tick {
                // Catch up at most one tick at a time; a late tick is sent late, not skipped.
                self.advance_to(next_tick);
                self.telemetry(next_tick);
                next_tick += tick;
                if next_tick < now - 10.0 * tick {
                    next_tick = now;
                }
            }
            if !self.flush_outbox(now)? {
                return Ok("the client closed the connection".into());
            }
            self.process_inbox(now);
            let mut wake = next_tick;
            if let Some((due, _)) = self.outbox.front() {
                wake = wake.min(*due);
            }
            if let Some((due, _)) = self.inbox.front() {
                wake = wake.min(*due);
            }
            let wait = if self.config.lockstep.is_some() {
                // Nothing is due by itself: wait for the client (and look at `stop` now and then).
                LOCKSTEP_WAIT
            } else {
                Duration::from_secs_f64(((wake - self.now()) / self.config.time_scale).max(1e-5))
            };
            match self.link.recv(&mut buf, wait)? {
                Received::Closed => return Ok("the client closed the connection".into()),
                Received::Data(n) => {
                    let bytes = buf[..n].to_vec();
                    self.incoming(&bytes);
                    let now = self.now();
                    self.process_inbox(now);
                }
                Received::Timeout => {}
            }
        }
    }

    fn silent(&self, roller: usize, t: f64) -> bool {
        self.config
            .faults
            .silent
            .iter()
            .any(|f| f.roller == roller && t >= f.time)
    }

    /// Advance the plant to device time `t` under the command in force.
    fn advance_to(&mut self, t: f64) {
        let h = t - self.plant.time();
        if h <= 1e-9 {
            return;
        }
        self.advance_by(h);
    }

    /// Lockstep: advance the plant by one control period under the command in force, in the
    /// substeps of the in-process plant (`substeps` pieces of `period / substeps`).
    fn advance_period(&mut self, period: f64) {
        let n = self.config.plant.substeps.max(1);
        let h = period / n as f64;
        for _ in 0..n {
            self.advance_by(h);
        }
    }

    /// Advance the plant by `h` device seconds under the command in force.
    fn advance_by(&mut self, h: f64) {
        let watchdog = self.config.watchdog;
        for i in 0..self.command.len() {
            if self.plant.time() - self.last_set[i] > watchdog {
                self.command[i] = 0.0;
            }
        }
        let u = DVector::from_vec(self.command.clone());
        if self.plant.apply(&u, h).is_err() {
            // The mechanism cannot take the commanded lengths: the drivers cut the motors.
            self.report.plant_errors += 1;
            self.over_current = true;
            self.command.fill(0.0);
            let zero = DVector::zeros(self.command.len());
            // At rest the plant always realises (the lengths do not change).
            let _ = self.plant.apply(&zero, h);
        }
    }

    fn telemetry(&mut self, t: f64) {
        let time_ms = (t * 1e3).round() as u32;
        let failed = self.plant.failed_rollers();
        for i in 0..self.addresses.len() {
            if self.silent(i, t) {
                continue;
            }
            let mut flags = 0u8;
            let stalled = self
                .config
                .faults
                .stalls
                .iter()
                .any(|f| f.roller == i && t >= f.time);
            if stalled && (self.command[i] != 0.0 || failed.contains(&i)) {
                flags |= Flags::STALLED;
            }
            if self.over_current {
                flags |= Flags::OVER_CURRENT;
            }
            let reading = self
                .encoders
                .reading(i, self.plant.motor_displacements()[i]);
            let counts = (reading * f64::from(self.config.counts_per_metre))
                .round()
                .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
            let m = Message::Telemetry {
                address: self.addresses[i],
                counts,
                time_ms,
                flags: Flags(flags),
            };
            self.queue_out(&m, true, t);
        }
        self.over_current = false;
        self.queue_out(&Message::Heartbeat { time_ms }, true, t);
        if self.config.truth {
            let positions_um = self
                .plant
                .pose()
                .iter()
                .map(|x| {
                    (x / TRUTH_UNIT)
                        .round()
                        .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
                })
                .collect();
            self.queue_out(
                &Message::Truth {
                    time_ms,
                    positions_um,
                },
                false,
                t,
            );
        }
    }

    /// Encode, apply the outgoing faults (unless exempt) and queue for delivery.
    fn queue_out(&mut self, m: &Message, faulty: bool, t: f64) {
        let mut line = encode(self.seq, m).into_bytes();
        self.seq = self.seq.wrapping_add(1);
        if faulty {
            if self.rng.gen::<f64>() < self.config.faults.loss {
                self.report.dropped_out += 1;
                return;
            }
            if self.rng.gen::<f64>() < self.config.faults.corrupt {
                self.corrupt(&mut line);
                self.report.corrupted_out += 1;
            }
        }
        self.outbox
            .push_back((t + self.config.faults.latency, line));
    }

    /// Alter one byte of a frame (never its final newline), to a different printable one.
    fn corrupt(&mut self, line: &mut [u8]) {
        if line.len() < 2 {
            return;
        }
        let k = self.rng.gen_range(0..line.len() - 1);
        let old = line[k];
        let mut new = self.rng.gen_range(b'!'..=b'~');
        if new == old {
            new = if old == b'~' { b'!' } else { old + 1 };
        }
        line[k] = new;
    }

    /// Send what is due; false when the client is gone.
    fn flush_outbox(&mut self, now: f64) -> Result<bool, HardwareError> {
        while self.outbox.front().is_some_and(|(due, _)| *due <= now) {
            let Some((_, line)) = self.outbox.pop_front() else {
                break;
            };
            match self.link.send(&line) {
                Ok(()) => self.report.frames_sent += 1,
                Err(HardwareError::Closed) => return Ok(false),
                Err(e) => return Err(e),
            }
        }
        Ok(true)
    }

    /// Split received bytes into lines, apply the incoming faults and queue them.
    fn incoming(&mut self, bytes: &[u8]) {
        let now = self.now();
        for &b in bytes {
            self.pending_in.push(b);
            if b == b'\n' || self.pending_in.len() > 2 * MAX_LINE {
                let mut line = std::mem::take(&mut self.pending_in);
                if self.rng.gen::<f64>() < self.config.faults.loss {
                    self.report.dropped_in += 1;
                    continue;
                }
                if self.rng.gen::<f64>() < self.config.faults.corrupt {
                    self.corrupt(&mut line);
                    self.report.corrupted_in += 1;
                }
                self.inbox
                    .push_back((now + self.config.faults.latency, line));
            }
        }
    }

    /// Act on the incoming frames that are due.
    fn process_inbox(&mut self, now: f64) {
        while self.inbox.front().is_some_and(|(due, _)| *due <= now) {
            let Some((due, line)) = self.inbox.pop_front() else {
                break;
            };
            let mut frames = Vec::new();
            self.reader.feed(&line, |f| frames.push(f));
            for f in frames {
                self.act(f.message, due);
            }
        }
    }

    fn act(&mut self, m: Message, t: f64) {
        match m {
            Message::Hello => {
                let ids = self
                    .addresses
                    .iter()
                    .map(|&address| RollerId {
                        address,
                        counts_per_metre: self.config.counts_per_metre,
                    })
                    .collect();
                let t = self.now();
                self.queue_out(&Message::Ident(ids), true, t);
            }
            Message::Setpoints(sps) => {
                self.advance_to(t);
                self.report.setpoints += 1;
                for (a, v) in sps {
                    if let Some(i) = self.addresses.iter().position(|&x| x == a) {
                        if !self.silent(i, t) {
                            self.command[i] = f64::from(v) * SETPOINT_UNIT;
                            self.last_set[i] = t;
                        }
                    }
                }
            }
            Message::Heartbeat { .. } => {
                // A poll: every node samples now and answers at once. In lockstep every poll
                // but the first closes a period.
                match self.config.lockstep {
                    Some(period) if self.polls > 0 => self.advance_period(period),
                    Some(_) => {}
                    None => self.advance_to(t),
                }
                self.polls += 1;
                self.encoders.poll();
                let now = self.now().max(t);
                self.telemetry(now);
            }
            Message::StopAll => {
                self.advance_to(t);
                self.report.stops += 1;
                for i in 0..self.command.len() {
                    if !self.silent(i, t) {
                        self.command[i] = 0.0;
                        self.last_set[i] = t;
                    }
                }
                if self.config.lockstep.is_some() && self.polls == 0 {
                    // No ticks in lockstep: the nodes answer the handshake's stop-all.
                    let now = self.now();
                    self.telemetry(now);
                }
            }
            _ => {}
        }
    }
}
