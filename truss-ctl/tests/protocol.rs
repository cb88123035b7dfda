//! The wire protocol under fuzzing: the parser never panics, every message survives an
//! encode/decode round trip, and a stream with damaged frames yields exactly the undamaged
//! ones (the damaged ones counted, never fatal).

#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use truss_ctl::hardware::protocol::{
    crc16, decode, encode, Flags, FrameReader, Message, RollerId, MAX_LINE,
};

fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        Just(Message::Hello),
        Just(Message::StopAll),
        prop::collection::vec((any::<u8>(), 1u32..), 0..12).prop_map(|v| Message::Ident(
            v.into_iter()
                .map(|(address, counts_per_metre)| RollerId {
                    address,
                    counts_per_metre
                })
                .collect()
        )),
        prop::collection::vec((any::<u8>(), any::<i16>()), 0..12).prop_map(Message::Setpoints),
        (any::<u8>(), any::<i32>(), any::<u32>(), any::<u8>()).prop_map(|(a, c, t, f)| {
            Message::Telemetry {
                address: a,
                counts: c,
                time_ms: t,
                flags: Flags(f),
            }
        }),
        any::<u32>().prop_map(|time_ms| Message::Heartbeat { time_ms }),
        (any::<u32>(), prop::collection::vec(any::<i32>(), 0..12)).prop_map(
            |(time_ms, positions_um)| Message::Truth {
                time_ms,
                positions_um
            }
        ),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn every_message_round_trips(seq in any::<u16>(), m in message()) {
        let line = encode(seq, &m);
        prop_assert!(line.ends_with('\n') && line.len() <= MAX_LINE + 1);
        let f = decode(line.trim_end_matches('\n').as_bytes()).unwrap();
        prop_assert_eq!(f.seq, seq);
        prop_assert_eq!(f.message, m);
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_parser(bytes in prop::collection::vec(any::<u8>(), 0..700)) {
        let _ = decode(&bytes);
        let mut r = FrameReader::new();
        let mut n = 0u64;
        r.feed(&bytes, |_| n += 1);
        prop_assert_eq!(n, r.counters().frames);
    }

    #[test]
    fn frame_like_garbage_never_panics(body in "[A-Z0-9,\\-]{0,80}", crc in "[0-9A-Fa-f]{0,5}") {
        let line = format!("$V1,{body}*{crc}");
        let _ = decode(line.as_bytes());
        // With the right checksum the content itself is parsed (and may still be rejected).
        let inner = format!("V1,{body}");
        let line = format!("${inner}*{:04X}", crc16(inner.as_bytes()));
        let _ = decode(line.as_bytes());
    }

    #[test]
    fn damaged_frames_are_dropped_and_the_rest_delivered(
        msgs in prop::collection::vec(message(), 1..20),
        damage in prop::collection::vec((any::<bool>(), any::<prop::sample::Index>(), 1u8..=255), 20),
    ) {
        let mut stream = Vec::new();
        let mut expected = Vec::new();
        let mut damaged = 0;
        for (k, m) in msgs.iter().enumerate() {
            let mut line = encode(k as u16, m).into_bytes();
            let (hit, at, x) = damage[k];
            if hit {
                // Flip bits of one byte before the newline; CRC-16 detects every
                // single-byte error.
                let i = at.index(line.len() - 1);
                line[i] ^= x;
                damaged += 1;
            } else {
                expected.push(m.clone());
            }
            stream.extend_from_slice(&line);
        }
        let mut r = FrameReader::new();
        let mut got = Vec::new();
        r.feed(&stream, |f| got.push(f.message));
        // CRC-16 detects every single-byte error, and a damaged '$' or newline only ever
        // spoils its own frame: exactly the intact frames come through, in order.
        prop_assert_eq!(got, expected);
        let c = r.counters();
        prop_assert!(c.corrupt <= 2 * damaged as u64);
        prop_assert_eq!(c.stale, 0);
        if damaged > 0 {
            prop_assert!(c.corrupt + c.garbage_bytes > 0);
        }
    }
}

#[test]
fn the_documented_example_frames_decode() {
    // The examples of docs/protocol.md, with their checksums as computed here.
    for m in [
        Message::Hello,
        Message::Setpoints(vec![(1, 2655), (2, -160)]),
        Message::Telemetry {
            address: 1,
            counts: 99,
            time_ms: 450,
            flags: Flags(Flags::STALLED),
        },
    ] {
        let line = encode(7, &m);
        assert_eq!(decode(line.trim_end().as_bytes()).unwrap().message, m);
    }
}
