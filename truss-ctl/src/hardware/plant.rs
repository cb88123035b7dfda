//! [`HardwarePlant`]: the [`Plant`] trait over the roller-bus protocol.
//!
//! Each call of [`Plant::apply`] is one control period on the wall clock: the setpoints are
//! sent at once and repeated every [`HardwareConfig::resend_interval`] (so a lost frame delays
//! a command by a fraction of a period, and the nodes' watchdog stays fed), telemetry is
//! collected until shortly before the period's deadline, the rest of the period is slept (a
//! sleep keeps time, a socket's read time-out does not); at the deadline the
//! plant polls (a heartbeat,
//! which every node answers with a fresh sample) and waits at most
//! [`HardwareConfig::poll_timeout`] for the answers, so the encoders the controller reads were
//! sampled at the period boundary. The encoders are the latest count of each roller divided by
//! its counts per metre (sign per the roller map). Deadlines advance by Δt / time-scale from the
//! previous one, so the pace does not drift with the solve time. The plant has no ground
//! truth unless the device sends `TRUTH` frames (the emulator does).
//!
//! **Lockstep** ([`HardwareConfig::lockstep`], `truss run --lockstep`, only against `truss
//! emulate --lockstep`): the period is not paced by the wall clock. [`Plant::apply`] sends the
//! command once and polls at once; the emulator advances its plant by exactly Δt at that poll
//! and answers with every node's telemetry, its heartbeat (carrying its clock, which must
//! equal the PC's period clock: a device that is not in lockstep, or at another period, is
//! refused) and its truth. The command was then in force for the whole period
//! ([`last_applied`](HardwarePlant::last_applied) = [`last_interval`](HardwarePlant::last_interval)
//! = Δt), device time is the number of periods × Δt, and telemetry ages are counted on that
//! clock. A poll's answer is awaited for up to the link time-out.
//!
//! Dropping the plant sends stop-all.

use std::time::{Duration, Instant};

use nalgebra::DVector;

use super::map::{resolve, RollerChannel, RollerMapFile};
use super::protocol::{encode, Flags, Frame, FrameReader, Message, ReaderCounters, TRUTH_UNIT};
use super::protocol::{RollerId, SETPOINT_UNIT};
use super::transport::{Received, Transport};
use super::{positive, HardwareError};
use crate::control::plant::{Plant, PlantError};

/// The last stretch of a period (wall clock) that is slept rather than spent in a read with a
/// time-out: a socket's read time-out (`SO_RCVTIMEO`) counts in scheduler ticks, and on a
/// 250 Hz kernel a 1 ms time-out returned 5–11 ms late, which moved the poll, and with it the
/// encoder sample, by up to 4 % of a time-scaled period. A sleep ends within tens of µs.
const PRECISE_TAIL: Duration = Duration::from_millis(20);

/// Most non-blocking reads that empty the receive buffer before a poll (each takes up to 4 KiB).
const MAX_DRAIN_READS: usize = 64;

/// Time-outs and pacing of a [`HardwarePlant`]; times are device seconds (wall seconds ×
/// time scale).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HardwareConfig {
    /// Device seconds per wall-clock second (1 on a robot; > 1 runs an emulator faster).
    pub time_scale: f64,
    /// Longest wait for the identification reply and the first telemetry of every roller.
    pub handshake_timeout: f64,
    /// No valid frame at all for this long: the link is dead (error).
    pub link_timeout: f64,
    /// No telemetry from one roller for this long: that roller is lost.
    pub roller_timeout: f64,
    /// Setpoints (or stop-all) are repeated this often within a period.
    pub resend_interval: f64,
    /// Longest wait for the answers to the poll at the end of a period.
    pub poll_timeout: f64,
    /// Lockstep with the emulator: one period per poll, no wall-clock pacing (module
    /// documentation). Default false.
    pub lockstep: bool,
}

impl Default for HardwareConfig {
    fn default() -> Self {
        Self {
            time_scale: 1.0,
            handshake_timeout: 3.0,
            link_timeout: 0.75,
            roller_timeout: 1.5,
            resend_interval: 0.1,
            poll_timeout: 0.05,
            lockstep: false,
        }
    }
}

impl HardwareConfig {
    /// Check every field.
    pub fn validate(&self) -> Result<(), HardwareError> {
        positive("time scale", self.time_scale)?;
        positive("handshake time-out", self.handshake_timeout)?;
        positive("link time-out", self.link_timeout)?;
        positive("roller time-out", self.roller_timeout)?;
        positive("resend interval", self.resend_interval)?;
        positive("poll time-out", self.poll_timeout)
    }

    fn wall(&self, device_s: f64) -> Duration {
        Duration::from_secs_f64((device_s / self.time_scale).max(0.0))
    }
}

/// Link counters of a run (the `link` object of `truss run --json`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkCounters {
    /// Frames sent.
    pub sent: u64,
    /// What the frame reader counted.
    #[serde(flatten)]
    pub reader: ReaderCounters,
    /// Telemetry frames from an address that is not mapped.
    pub unknown_address: u64,
    /// Setpoints clipped to the int16 range.
    pub saturated: u64,
    /// Periods that started after their deadline had passed.
    pub overruns: u64,
}

#[derive(Debug, Clone, Copy)]
struct RollerState {
    counts: i32,
    time_ms: u32,
    flags: Flags,
    seen: Option<Instant>,
    /// Lockstep: the period clock (device s) when it was seen.
    seen_device: f64,
}

/// A robot (or the emulator) behind the wire protocol.
pub struct HardwarePlant {
    link: Box<dyn Transport>,
    reader: FrameReader,
    seq: u16,
    config: HardwareConfig,
    channels: Vec<RollerChannel>,
    rollers: Vec<RollerState>,
    coords: usize,
    encoders: DVector<f64>,
    truth: Option<DVector<f64>>,
    truth_seen: Option<Instant>,
    start: Instant,
    deadline: Instant,
    last_frame: Instant,
    counters: LinkCounters,
    setpoints: Vec<i16>,
    applied: f64,
    last_sample: Instant,
    interval: f64,
    buf: Vec<u8>,
    /// Lockstep: periods × Δt so far (device s).
    clock: f64,
    /// The device's latest heartbeat: when it arrived and the clock it carried (ms).
    heartbeat: Option<(Instant, u32)>,
    /// The clock of the latest truth frame (ms).
    truth_ms: u32,
}

impl std::fmt::Debug for HardwarePlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HardwarePlant")
            .field("link", &self.link.describe())
            .field("channels", &self.channels)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl HardwarePlant {
    /// Identify the bus over `link`, resolve the roller map for a truss with `rollers` active
    /// rollers and `coords` coordinates, send stop-all and wait for the first telemetry of
    /// every roller. The period clock starts when this returns.
    pub fn connect(
        link: Box<dyn Transport>,
        rollers: usize,
        coords: usize,
        map: Option<&RollerMapFile>,
        config: HardwareConfig,
    ) -> Result<Self, HardwareError> {
        config.validate()?;
        let now = Instant::now();
        let mut p = Self {
            link,
            reader: FrameReader::new(),
            seq: 0,
            config,
            channels: Vec::new(),
            rollers: Vec::new(),
            coords,
            encoders: DVector::zeros(rollers),
            truth: None,
            truth_seen: None,
            start: now,
            deadline: now,
            last_frame: now,
            counters: LinkCounters::default(),
            setpoints: vec![0; rollers],
            applied: 0.0,
            last_sample: now,
            interval: 0.0,
            buf: vec![0; 4096],
            clock: 0.0,
            heartbeat: None,
            truth_ms: 0,
        };
        let ident = p.identify()?;
        p.channels = resolve(rollers, &ident, map)?;
        p.rollers = vec![
            RollerState {
                counts: 0,
                time_ms: 0,
                flags: Flags::default(),
                seen: None,
                seen_device: 0.0,
            };
            rollers
        ];
        p.stop_all()?;
        let give_up = Instant::now() + config.wall(config.handshake_timeout);
        let mut last_stop = Instant::now();
        while p.rollers.iter().any(|r| r.seen.is_none()) {
            let now = Instant::now();
            if now >= give_up {
                let missing: Vec<String> = p
                    .rollers
                    .iter()
                    .enumerate()
                    .filter(|(_, r)| r.seen.is_none())
                    .map(|(i, _)| format!("R{} (address {})", i + 1, p.channels[i].address))
                    .collect();
                return Err(HardwareError::Handshake(format!(
                    "no telemetry within {:.1} s from {}",
                    config.handshake_timeout,
                    missing.join(", ")
                )));
            }
            if now - last_stop >= config.wall(config.resend_interval) {
                p.send(&Message::StopAll)?;
                last_stop = now;
            }
            p.receive((give_up - now).min(config.wall(config.resend_interval)))?;
        }
        p.start = Instant::now();
        p.last_sample = p.poll()?;
        p.update_encoders();
        let now = Instant::now();
        p.start = now;
        p.deadline = now;
        p.last_frame = now;
        Ok(p)
    }

    fn identify(&mut self) -> Result<Vec<RollerId>, HardwareError> {
        let give_up = Instant::now() + self.config.wall(self.config.handshake_timeout);
        let retry = self.config.wall(0.25);
        loop {
            self.send(&Message::Hello)?;
            let until = (Instant::now() + retry).min(give_up);
            while Instant::now() < until {
                let wait = until.saturating_duration_since(Instant::now());
                for f in self.read_frames(wait)?.0 {
                    if let Message::Ident(ids) = f.message {
                        return Ok(ids);
                    }
                }
            }
            if Instant::now() >= give_up {
                return Err(HardwareError::Handshake(format!(
                    "no identification reply from {} within {:.1} s",
                    self.link.describe(),
                    self.config.handshake_timeout
                )));
            }
        }
    }

    fn send(&mut self, m: &Message) -> Result<(), HardwareError> {
        let line = encode(self.seq, m);
        self.seq = self.seq.wrapping_add(1);
        self.link.send(line.as_bytes())?;
        self.counters.sent += 1;
        Ok(())
    }

    /// Read for at most `wait`: the frames decoded, and whether any bytes arrived.
    fn read_frames(&mut self, wait: Duration) -> Result<(Vec<Frame>, bool), HardwareError> {
        let mut frames = Vec::new();
        let got = match self.link.recv(&mut self.buf, wait)? {
            Received::Data(n) => {
                let bytes = &self.buf[..n];
                self.reader.feed(bytes, |f| frames.push(f));
                true
            }
            Received::Timeout => false,
            Received::Closed => return Err(HardwareError::Closed),
        };
        self.counters.reader = self.reader.counters();
        if !frames.is_empty() {
            self.last_frame = Instant::now();
        }
        Ok((frames, got))
    }

    /// Receive and handle frames for at most `wait`; whether any bytes arrived.
    fn receive(&mut self, wait: Duration) -> Result<bool, HardwareError> {
        let (frames, got) = self.read_frames(wait)?;
        for f in frames {
            match f.message {
                Message::Telemetry {
                    address,
                    counts,
                    time_ms,
                    flags,
                } => match self.channels.iter().position(|c| c.address == address) {
                    Some(i) => {
                        self.rollers[i] = RollerState {
                            counts,
                            time_ms,
                            flags,
                            seen: Some(Instant::now()),
                            seen_device: self.clock,
                        };
                    }
                    None => self.counters.unknown_address += 1,
                },
                Message::Truth {
                    positions_um,
                    time_ms,
                } if positions_um.len() == self.coords => {
                    self.truth_ms = time_ms;
                    self.truth = Some(DVector::from_iterator(
                        self.coords,
                        positions_um.iter().map(|&p| f64::from(p) * TRUTH_UNIT),
                    ));
                    self.truth_seen = Some(Instant::now());
                }
                Message::Heartbeat { time_ms } => {
                    self.heartbeat = Some((Instant::now(), time_ms));
                }
                _ => {}
            }
        }
        Ok(got)
    }

    fn update_encoders(&mut self) {
        for (i, (r, c)) in self.rollers.iter().zip(&self.channels).enumerate() {
            if r.seen.is_some() {
                self.encoders[i] = c.sign() * f64::from(r.counts) / c.counts_per_metre;
            }
        }
    }

    fn check_silence(&self) -> Result<(), HardwareError> {
        let silent = self.last_frame.elapsed().as_secs_f64() * self.config.time_scale;
        if silent > self.config.link_timeout {
            return Err(HardwareError::Silent {
                silent_s: silent,
                timeout_s: self.config.link_timeout,
            });
        }
        Ok(())
    }

    /// Setpoints (int16, [`SETPOINT_UNIT`]) of a roller velocity command, saturated.
    fn setpoints_of(&mut self, u: &DVector<f64>) -> Vec<i16> {
        let mut out = Vec::with_capacity(u.len());
        for (v, c) in u.iter().zip(&self.channels) {
            let raw = (c.sign() * v / SETPOINT_UNIT).round();
            let clipped = raw.clamp(f64::from(i16::MIN), f64::from(i16::MAX));
            if clipped != raw {
                self.counters.saturated += 1;
            }
            // In range after the clamp.
            out.push(clipped as i16);
        }
        out
    }

    /// One period of `dt` device seconds: `command` (m/s per active roller) or, with `None`,
    /// stop-all, sent at once and repeated until the deadline while telemetry is collected.
    /// Fails when the device closes the link or stays silent past the link time-out.
    pub fn run_period(
        &mut self,
        command: Option<&DVector<f64>>,
        dt: f64,
    ) -> Result<(), HardwareError> {
        positive("period", dt)?;
        let message = match command {
            Some(u) => {
                if u.len() != self.channels.len() || u.iter().any(|v| !v.is_finite()) {
                    return Err(HardwareError::Config {
                        field: "roller command",
                        reason: format!(
                            "{} entries (expected {}), all finite",
                            u.len(),
                            self.channels.len()
                        ),
                    });
                }
                self.setpoints = self.setpoints_of(u);
                Message::Setpoints(
                    self.channels
                        .iter()
                        .map(|c| c.address)
                        .zip(self.setpoints.iter().copied())
                        .collect(),
                )
            }
            None => {
                self.setpoints.fill(0);
                Message::StopAll
            }
        };
        if self.config.lockstep {
            // The device waits for the poll: the command is in force for exactly Δt.
            self.send(&message)?;
            self.clock += dt;
            self.last_sample = self.poll()?;
            self.applied = dt;
            self.interval = dt;
            self.check_silence()?;
            self.update_encoders();
            return Ok(());
        }
        let period = self.config.wall(dt);
        let now = Instant::now();
        self.deadline += period;
        if self.deadline < now {
            self.counters.overruns += 1;
            self.deadline = now + period;
        }
        let resend = self.config.wall(self.config.resend_interval);
        self.send(&message)?;
        let first_send = Instant::now();
        let mut last_send = first_send;
        loop {
            let now = Instant::now();
            if now >= self.deadline {
                break;
            }
            if now - last_send >= resend {
                self.send(&message)?;
                last_send = now;
            }
            let left = self.deadline - now;
            if left <= PRECISE_TAIL {
                // The last stretch is slept, which is precise; what arrives meanwhile waits in
                // the buffer and is read by the poll.
                std::thread::sleep(left);
                break;
            }
            let wait = (left - PRECISE_TAIL).min(resend.saturating_sub(now - last_send));
            self.receive(wait)?;
            self.check_silence()?;
        }
        let sampled = self.poll()?;
        self.applied = (sampled - first_send).as_secs_f64() * self.config.time_scale;
        self.interval = (sampled - self.last_sample).as_secs_f64() * self.config.time_scale;
        self.last_sample = sampled;
        self.check_silence()?;
        self.update_encoders();
        Ok(())
    }

    /// Device seconds from the sending of the last period's command to the sampling of the
    /// encoders that ended it: how long the command was in force before the readings, the
    /// period an estimator should integrate over (Δt only when the pace is exact).
    pub fn last_applied(&self) -> f64 {
        self.applied
    }

    /// Device seconds between the sampling of the encoders that started the last period and
    /// of those that ended it: [`last_applied`](Self::last_applied) plus the time the
    /// previous command (or stop-all) was still in force while the PC solved, before the new
    /// setpoints went out. The encoder differences the estimator reads span this interval.
    pub fn last_interval(&self) -> f64 {
        self.interval
    }

    /// Poll every node (a heartbeat) and wait until each roller that is not lost has answered
    /// (and, from a device that sends `TRUTH` frames, the truth of the same instant) or the
    /// poll time-out has passed; returns when the poll was sent (the sampling instant,
    /// up to half the round trip).
    fn poll(&mut self) -> Result<Instant, HardwareError> {
        // Read what has already arrived first: a tick's telemetry (or truth) still in the
        // buffer must not pass for an answer to this poll.
        for _ in 0..MAX_DRAIN_READS {
            if !self.receive(Duration::ZERO)? {
                break;
            }
        }
        let time_ms = (self.time() * 1e3).round() as u32;
        let sent = Instant::now();
        self.send(&Message::Heartbeat { time_ms })?;
        if self.config.lockstep {
            return self.lockstep_answer(sent, time_ms);
        }
        let give_up = sent + self.config.wall(self.config.poll_timeout);
        let lost = self.lost_rollers();
        loop {
            // A device that reports truth answers a poll with it too (after the telemetry):
            // wait for it, or the pose recorded for the period would be an older tick's.
            let fresh = self
                .rollers
                .iter()
                .enumerate()
                .all(|(i, r)| lost.contains(&i) || r.seen.is_some_and(|t| t >= sent))
                && self.truth_seen.is_none_or(|t| t >= sent);
            let now = Instant::now();
            if fresh || now >= give_up {
                return Ok(sent);
            }
            self.receive(give_up - now)?;
        }
    }

    /// Lockstep: wait (up to the link time-out) for the answer to the poll sent at `sent`:
    /// the device's heartbeat and, from a device that reports truth, its truth frame, both at
    /// the period clock `time_ms` (within a millisecond). The frames of an earlier instant
    /// (the answers to the handshake's repeated stop-all) come before it and are passed over;
    /// a device whose heartbeats carry another clock is not in lockstep with this run.
    fn lockstep_answer(&mut self, sent: Instant, time_ms: u32) -> Result<Instant, HardwareError> {
        let give_up = sent + self.config.wall(self.config.link_timeout);
        let at_clock = |ms: u32| ms.abs_diff(time_ms) <= 1;
        loop {
            let heartbeat = self.heartbeat.filter(|&(t, _)| t >= sent);
            let answered = heartbeat.is_some_and(|(_, ms)| at_clock(ms))
                && self
                    .truth_seen
                    .is_none_or(|t| t >= sent && at_clock(self.truth_ms));
            if answered {
                return Ok(sent);
            }
            let now = Instant::now();
            if now >= give_up {
                return Err(match heartbeat {
                    Some((_, device_ms)) if !at_clock(device_ms) => HardwareError::Config {
                        field: "lockstep",
                        reason: format!(
                            "the device clock is at {device_ms} ms, the period clock at {time_ms} ms (is the emulator in lockstep, at the same rate?)"
                        ),
                    },
                    _ => HardwareError::Silent {
                        silent_s: (now - sent).as_secs_f64() * self.config.time_scale,
                        timeout_s: self.config.link_timeout,
                    },
                });
            }
            self.receive(give_up - now)?;
        }
    }

    /// Send stop-all twice (it is idempotent; twice survives one lost frame).
    pub fn stop_all(&mut self) -> Result<(), HardwareError> {
        self.setpoints.fill(0);
        self.send(&Message::StopAll)?;
        self.send(&Message::StopAll)
    }

    /// The channels in use, one per active roller.
    pub fn channels(&self) -> &[RollerChannel] {
        &self.channels
    }

    /// The link counters so far.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// The setpoints last commanded (int16, one per active roller; zero after stop-all).
    pub fn setpoints(&self) -> &[i16] {
        &self.setpoints
    }

    /// Device seconds since each roller's latest telemetry arrived (in lockstep, on the
    /// period clock).
    pub fn telemetry_ages(&self) -> Vec<f64> {
        if self.config.lockstep {
            return self
                .rollers
                .iter()
                .map(|r| r.seen.map_or(f64::INFINITY, |_| self.clock - r.seen_device))
                .collect();
        }
        self.rollers
            .iter()
            .map(|r| {
                r.seen.map_or(f64::INFINITY, |t| {
                    t.elapsed().as_secs_f64() * self.config.time_scale
                })
            })
            .collect()
    }

    /// Each roller's latest status flags.
    pub fn flags(&self) -> Vec<Flags> {
        self.rollers.iter().map(|r| r.flags).collect()
    }

    /// Each roller's latest device clock (ms).
    pub fn device_times_ms(&self) -> Vec<u32> {
        self.rollers.iter().map(|r| r.time_ms).collect()
    }

    /// Rollers (0-based) silent for longer than the roller time-out.
    pub fn lost_rollers(&self) -> Vec<usize> {
        self.telemetry_ages()
            .iter()
            .enumerate()
            .filter(|(_, &a)| a > self.config.roller_timeout)
            .map(|(i, _)| i)
            .collect()
    }

    /// The settings in force.
    pub fn config(&self) -> &HardwareConfig {
        &self.config
    }

    /// A description of the link.
    pub fn describe(&self) -> String {
        self.link.describe()
    }
}

impl Plant for HardwarePlant {
    fn apply(&mut self, roller_velocity: &DVector<f64>, dt: f64) -> Result<(), PlantError> {
        Ok(self.run_period(Some(roller_velocity), dt)?)
    }
    fn encoders(&self) -> &DVector<f64> {
        &self.encoders
    }
    /// The emulator's latest `TRUTH` frame; `None` on real hardware.
    fn pose(&self) -> Option<&DVector<f64>> {
        self.truth.as_ref()
    }
    fn roller_displacements(&self) -> Option<&DVector<f64>> {
        None
    }
    /// Device seconds since the period clock started (wall clock × time scale; in lockstep
    /// the periods run × Δt).
    fn time(&self) -> f64 {
        if self.config.lockstep {
            self.clock
        } else {
            self.start.elapsed().as_secs_f64() * self.config.time_scale
        }
    }
}

impl Drop for HardwarePlant {
    fn drop(&mut self) {
        // Best effort: the link may already be gone.
        let _ = self.stop_all();
    }
}
