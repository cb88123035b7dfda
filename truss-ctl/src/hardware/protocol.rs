//! The roller-bus wire protocol (docs/protocol.md): one ASCII line per frame,
//!
//! `$V1,<seq>,<TYPE>[,<field>…]*<CRC>\n`
//!
//! where `<seq>` is the sender's frame counter (0–65535, wrapping), `<CRC>` is the CRC-16/CCITT
//! (polynomial 0x1021, initial value 0xFFFF) of every byte between `$` and `*`, as four
//! upper-case hex digits. Integers are decimal, flags two hex digits. A line longer than
//! [`MAX_LINE`] bytes, a bad checksum, a malformed field or an unknown type is counted by the
//! [`FrameReader`] and dropped, never fatal.

use std::fmt::Write as _;

use thiserror::Error;

/// The protocol version this build speaks (the `V1` of every frame).
pub const VERSION: u32 = 1;

/// Longest accepted frame, newline excluded (bytes).
pub const MAX_LINE: usize = 512;

/// Setpoint unit: one count of a setpoint is this many m/s (10 µm/s), so an int16 covers
/// ±0.327 m/s.
pub const SETPOINT_UNIT: f64 = 1e-5;

/// Position unit of the emulator's truth frames (m): 1 µm.
pub const TRUTH_UNIT: f64 = 1e-6;

/// Status flags of one roller's telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Flags(pub u8);

impl Flags {
    /// The motor is commanded but does not turn.
    pub const STALLED: u8 = 0x01;
    /// The motor driver reports over-current (the firmware has cut the motor).
    pub const OVER_CURRENT: u8 = 0x02;
    /// The bridge lost the radio link to this node (the reading is the last one it had).
    pub const LOST: u8 = 0x04;

    /// Whether `bit` is set.
    pub fn has(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
    /// Whether any fault bit is set.
    pub fn any_fault(self) -> bool {
        self.0 & (Self::STALLED | Self::OVER_CURRENT | Self::LOST) != 0
    }
}

/// One roller node as announced in the identification handshake.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RollerId {
    /// Bus address of the node (1–254).
    pub address: u8,
    /// Nominal encoder counts per metre of tube travel (the firmware's value).
    pub counts_per_metre: u32,
}

/// A protocol message (the payload of one frame).
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// `HELLO`: the PC asks the bridge to identify the bus.
    Hello,
    /// `ID,<n>,<addr>,<cpm>,…`: the rollers on the bus.
    Ident(Vec<RollerId>),
    /// `SET,<addr>,<sp>,…`: velocity setpoints (int16, [`SETPOINT_UNIT`]) per roller address.
    Setpoints(Vec<(u8, i16)>),
    /// `STOP`: every motor to zero at once.
    StopAll,
    /// `TEL,<addr>,<counts>,<t_ms>,<flags>`: one roller's encoder count, the device clock and
    /// its status flags.
    Telemetry {
        /// Node address.
        address: u8,
        /// Encoder counts since power-on (signed).
        counts: i32,
        /// Device clock (ms, wrapping).
        time_ms: u32,
        /// Status flags.
        flags: Flags,
    },
    /// `HB,<t_ms>`: heartbeat (either direction), the sender's clock in ms.
    Heartbeat {
        /// Sender clock (ms, wrapping).
        time_ms: u32,
    },
    /// `TRUTH,<t_ms>,<x_1>,…`: the emulator's true joint positions (µm); never sent by real
    /// hardware, used to evaluate a run against ground truth.
    Truth {
        /// Device clock (ms).
        time_ms: u32,
        /// Joint positions (µm, D·N entries).
        positions_um: Vec<i32>,
    },
}

impl Message {
    /// The frame type word.
    pub fn kind(&self) -> &'static str {
        match self {
            Message::Hello => "HELLO",
            Message::Ident(_) => "ID",
            Message::Setpoints(_) => "SET",
            Message::StopAll => "STOP",
            Message::Telemetry { .. } => "TEL",
            Message::Heartbeat { .. } => "HB",
            Message::Truth { .. } => "TRUTH",
        }
    }
}

/// A decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Sender's sequence number.
    pub seq: u16,
    /// Payload.
    pub message: Message,
}

/// Why a line is not a valid frame.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The line exceeds [`MAX_LINE`].
    #[error("frame longer than {MAX_LINE} bytes")]
    TooLong,
    /// The line does not have the `$…*XXXX` shape or is not ASCII.
    #[error("malformed frame: {0}")]
    Malformed(&'static str),
    /// The checksum does not match.
    #[error("checksum mismatch: frame says {claimed:04X}, content gives {computed:04X}")]
    Checksum {
        /// CRC in the frame.
        claimed: u16,
        /// CRC of the content.
        computed: u16,
    },
    /// Another protocol version.
    #[error("unsupported protocol version {0:?}")]
    Version(String),
    /// A well-formed frame of a type this build does not know.
    #[error("unknown frame type {0:?}")]
    UnknownType(String),
    /// A field is missing, extra or out of range.
    #[error("bad {kind} frame: {reason}")]
    Field {
        /// Frame type.
        kind: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor).
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Encode one frame as a line, newline included.
pub fn encode(seq: u16, message: &Message) -> String {
    let mut body = format!("V{VERSION},{seq},{}", message.kind());
    // Writing into a String cannot fail.
    let mut push = |v: &dyn std::fmt::Display| {
        let _ = write!(body, ",{v}");
    };
    match message {
        Message::Hello | Message::StopAll => {}
        Message::Ident(ids) => {
            push(&ids.len());
            for id in ids {
                push(&id.address);
                push(&id.counts_per_metre);
            }
        }
        Message::Setpoints(sps) => {
            for (a, v) in sps {
                push(a);
                push(v);
            }
        }
        Message::Telemetry {
            address,
            counts,
            time_ms,
            flags,
        } => {
            push(address);
            push(counts);
            push(time_ms);
            push(&format_args!("{:02X}", flags.0));
        }
        Message::Heartbeat { time_ms } => push(time_ms),
        Message::Truth {
            time_ms,
            positions_um,
        } => {
            push(time_ms);
            for p in positions_um {
                push(p);
            }
        }
    }
    let crc = crc16(body.as_bytes());
    format!("${body}*{crc:04X}\n")
}

fn field<T: std::str::FromStr>(
    kind: &'static str,
    s: Option<&str>,
    what: &str,
) -> Result<T, FrameError> {
    let s = s.ok_or_else(|| FrameError::Field {
        kind,
        reason: format!("missing {what}"),
    })?;
    if !canonical(s) {
        return Err(FrameError::Field {
            kind,
            reason: format!("{what} {s:?} is not a decimal integer"),
        });
    }
    s.parse().map_err(|_| FrameError::Field {
        kind,
        reason: format!("{what} {s:?} is not a valid number"),
    })
}

fn no_more<'a>(
    kind: &'static str,
    mut rest: impl Iterator<Item = &'a str>,
) -> Result<(), FrameError> {
    match rest.next() {
        None => Ok(()),
        Some(x) => Err(FrameError::Field {
            kind,
            reason: format!("unexpected extra field {x:?}"),
        }),
    }
}

/// Upper-case hex digit (the only spelling the protocol accepts, so that a damaged checksum
/// or flag field never decodes to the same value).
fn upper_hex(b: u8) -> bool {
    b.is_ascii_digit() || (b'A'..=b'F').contains(&b)
}

/// Whether `s` is a canonical decimal integer: an optional '-' then digits, no leading zero
/// (the only spelling [`encode`] produces; "+5" or "05" would decode to the value of "5").
fn canonical(s: &str) -> bool {
    let digits = s.strip_prefix('-').unwrap_or(s);
    !digits.is_empty()
        && digits.bytes().all(|b| b.is_ascii_digit())
        && (digits == "0" || !digits.starts_with('0'))
        && s != "-0"
}

/// Decode one line (without its newline; a trailing `\r` is ignored).
pub fn decode(line: &[u8]) -> Result<Frame, FrameError> {
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    if line.len() > MAX_LINE {
        return Err(FrameError::TooLong);
    }
    let text = std::str::from_utf8(line).map_err(|_| FrameError::Malformed("not ASCII"))?;
    if !text.is_ascii() {
        return Err(FrameError::Malformed("not ASCII"));
    }
    let text = text
        .strip_prefix('$')
        .ok_or(FrameError::Malformed("no leading '$'"))?;
    let (body, crc) = text
        .rsplit_once('*')
        .ok_or(FrameError::Malformed("no '*' before the checksum"))?;
    if crc.len() != 4 || !crc.bytes().all(upper_hex) {
        return Err(FrameError::Malformed(
            "checksum is not four upper-case hex digits",
        ));
    }
    let claimed =
        u16::from_str_radix(crc, 16).map_err(|_| FrameError::Malformed("checksum is not hex"))?;
    let computed = crc16(body.as_bytes());
    if claimed != computed {
        return Err(FrameError::Checksum { claimed, computed });
    }
    let mut parts = body.split(',');
    let version = parts.next().unwrap_or_default();
    if version != format!("V{VERSION}") {
        return Err(FrameError::Version(version.to_string()));
    }
    let seq: u16 = parts
        .next()
        .filter(|s| canonical(s))
        .and_then(|s| s.parse().ok())
        .ok_or(FrameError::Malformed("sequence number is not 0–65535"))?;
    let kind = parts.next().ok_or(FrameError::Malformed("no frame type"))?;
    let message = match kind {
        "HELLO" => {
            no_more("HELLO", parts)?;
            Message::Hello
        }
        "STOP" => {
            no_more("STOP", parts)?;
            Message::StopAll
        }
        "ID" => {
            let n: usize = field("ID", parts.next(), "roller count")?;
            if n > 255 {
                return Err(FrameError::Field {
                    kind: "ID",
                    reason: format!("{n} rollers announced (at most 255)"),
                });
            }
            let mut ids = Vec::with_capacity(n);
            for k in 0..n {
                let address = field("ID", parts.next(), &format!("address {}", k + 1))?;
                let counts_per_metre: u32 =
                    field("ID", parts.next(), &format!("counts per metre {}", k + 1))?;
                if counts_per_metre == 0 {
                    return Err(FrameError::Field {
                        kind: "ID",
                        reason: format!("roller {} has 0 counts per metre", k + 1),
                    });
                }
                ids.push(RollerId {
                    address,
                    counts_per_metre,
                });
            }
            no_more("ID", parts)?;
            Message::Ident(ids)
        }
        "SET" => {
            let rest: Vec<&str> = parts.collect();
            if rest.len() % 2 != 0 {
                return Err(FrameError::Field {
                    kind: "SET",
                    reason: "address without a setpoint".into(),
                });
            }
            let mut sps = Vec::with_capacity(rest.len() / 2);
            for pair in rest.chunks(2) {
                let a: u8 = field("SET", pair.first().copied(), "address")?;
                let v: i16 = field("SET", pair.get(1).copied(), "setpoint")?;
                sps.push((a, v));
            }
            Message::Setpoints(sps)
        }
        "TEL" => {
            let address = field("TEL", parts.next(), "address")?;
            let counts = field("TEL", parts.next(), "counts")?;
            let time_ms = field("TEL", parts.next(), "time")?;
            let flags = parts.next().ok_or_else(|| FrameError::Field {
                kind: "TEL",
                reason: "missing flags".into(),
            })?;
            if flags.len() != 2 || !flags.bytes().all(upper_hex) {
                return Err(FrameError::Field {
                    kind: "TEL",
                    reason: format!("flags {flags:?} are not two upper-case hex digits"),
                });
            }
            let flags = u8::from_str_radix(flags, 16).map_err(|_| FrameError::Field {
                kind: "TEL",
                reason: format!("flags {flags:?} are not hex"),
            })?;
            no_more("TEL", parts)?;
            Message::Telemetry {
                address,
                counts,
                time_ms,
                flags: Flags(flags),
            }
        }
        "HB" => {
            let time_ms = field("HB", parts.next(), "time")?;
            no_more("HB", parts)?;
            Message::Heartbeat { time_ms }
        }
        "TRUTH" => {
            let time_ms = field("TRUTH", parts.next(), "time")?;
            let positions_um = parts
                .map(|p| field("TRUTH", Some(p), "position"))
                .collect::<Result<Vec<i32>, _>>()?;
            Message::Truth {
                time_ms,
                positions_um,
            }
        }
        other => return Err(FrameError::UnknownType(other.to_string())),
    };
    Ok(Frame { seq, message })
}

/// What a [`FrameReader`] has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReaderCounters {
    /// Valid frames decoded.
    pub frames: u64,
    /// Lines dropped for a bad shape, checksum, field or length.
    pub corrupt: u64,
    /// Lines dropped for an unknown type or version.
    pub unknown: u64,
    /// Bytes discarded outside any frame (before a `$`).
    pub garbage_bytes: u64,
    /// Frames missing according to the sender's sequence numbers.
    pub seq_gaps: u64,
    /// Frames dropped as repeated or out of order (sequence number not newer).
    pub stale: u64,
}

/// Splits a byte stream into frames, counting and dropping whatever is not a valid one.
#[derive(Debug, Clone, Default)]
pub struct FrameReader {
    line: Vec<u8>,
    in_frame: bool,
    overflow: bool,
    last_seq: Option<u16>,
    counters: ReaderCounters,
}

impl FrameReader {
    /// An empty reader.
    pub fn new() -> Self {
        Self::default()
    }

    /// The counters so far.
    pub fn counters(&self) -> ReaderCounters {
        self.counters
    }

    /// Forget the sender's last sequence number (a new session).
    pub fn reset_sequence(&mut self) {
        self.last_seq = None;
    }

    /// Feed bytes; every complete valid frame is passed to `sink`, in order.
    pub fn feed(&mut self, bytes: &[u8], mut sink: impl FnMut(Frame)) {
        for &b in bytes {
            if b == b'$' {
                if self.in_frame {
                    // A new frame starts inside another: the first was cut short.
                    self.counters.corrupt += 1;
                }
                self.line.clear();
                self.line.push(b);
                self.in_frame = true;
                self.overflow = false;
                continue;
            }
            if !self.in_frame {
                if b != b'\n' && b != b'\r' {
                    self.counters.garbage_bytes += 1;
                }
                continue;
            }
            if b == b'\n' {
                self.in_frame = false;
                if self.overflow {
                    self.counters.corrupt += 1;
                    continue;
                }
                match decode(&self.line) {
                    Ok(frame) => {
                        if self.accept_seq(frame.seq) {
                            self.counters.frames += 1;
                            sink(frame);
                        } else {
                            self.counters.stale += 1;
                        }
                    }
                    Err(FrameError::UnknownType(_) | FrameError::Version(_)) => {
                        self.counters.unknown += 1;
                    }
                    Err(_) => self.counters.corrupt += 1,
                }
                continue;
            }
            if self.line.len() > MAX_LINE + 1 {
                self.overflow = true;
            } else {
                self.line.push(b);
            }
        }
    }

    /// Track the sender's sequence numbers: a frame is accepted when it is newer than the
    /// last (modulo 2¹⁶, within half the range); skipped numbers count as gaps.
    fn accept_seq(&mut self, seq: u16) -> bool {
        match self.last_seq {
            None => {
                self.last_seq = Some(seq);
                true
            }
            Some(last) => {
                let ahead = seq.wrapping_sub(last);
                if ahead == 0 || ahead >= 0x8000 {
                    false
                } else {
                    self.counters.seq_gaps += u64::from(ahead - 1);
                    self.last_seq = Some(seq);
                    true
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_standard_check_value() {
        // The catalogue check value of CRC-16/CCITT-FALSE over "123456789".
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn a_flipped_byte_is_counted_corrupt_and_the_next_frame_still_decodes() {
        let a = encode(1, &Message::Heartbeat { time_ms: 5 });
        let b = encode(2, &Message::StopAll);
        let mut bytes = a.into_bytes();
        bytes[8] ^= 0x01;
        bytes.extend_from_slice(b.as_bytes());
        let mut got = Vec::new();
        let mut r = FrameReader::new();
        r.feed(&bytes, |f| got.push(f));
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].message, Message::StopAll);
        assert_eq!(r.counters().corrupt, 1);
    }

    #[test]
    fn sequence_gaps_and_repeats_are_counted() {
        let mut r = FrameReader::new();
        let mut n = 0;
        for seq in [65534u16, 65535, 2, 2, 1] {
            r.feed(encode(seq, &Message::StopAll).as_bytes(), |_| n += 1);
        }
        assert_eq!(n, 3);
        assert_eq!(r.counters().seq_gaps, 2, "0 and 1 were skipped");
        assert_eq!(r.counters().stale, 2);
    }
}
