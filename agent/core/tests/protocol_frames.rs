//! Protocol framing: round trips, golden byte vectors, and recovery from bad
//! input (garbage, overlong frames, flipped bits, arbitrary chunking).

use pepper_core::protocol::framing::MAX_ENCODED_LEN;
use pepper_core::protocol::*;
use proptest::prelude::*;
use std::fmt::Write as _;

fn pose(k: f32) -> Pose {
    Pose {
        xyz: [0.5 + k, -0.25, 1.125],
        xyzw: [
            0.0,
            0.0,
            core::f32::consts::FRAC_1_SQRT_2,
            core::f32::consts::FRAC_1_SQRT_2,
        ],
    }
}

/// One sample of every message (with varints of several lengths), as
/// `(name, message)`. The golden file holds their bytes.
fn samples() -> Vec<(&'static str, Message)> {
    let mut vps = Viewpoints::new();
    vps.extend_from_slice(&[0, 2]).unwrap();
    vec![
        (
            "classify",
            Message::Classify(Classify {
                seq: 1,
                pepper_id: 300,
                camera: pose(0.0),
                target: None,
            }),
        ),
        (
            "move_to",
            Message::MoveTo(MoveTo {
                seq: 128,
                viewpoint: 2,
                target: pose(0.25),
            }),
        ),
        ("ack", Message::Ack(Ack { seq: 128 })),
        (
            "arrived",
            Message::Arrived(Arrived {
                seq: 128,
                reached: pose(0.25),
            }),
        ),
        (
            "verdict",
            Message::Verdict(Verdict {
                seq: 1,
                pepper_id: 300,
                mature: true,
                certainty: 0.75,
                viewpoints: vps,
                expected_gain_eur: 0.0125,
                cost_eur: 0.000_952,
                degraded: false,
            }),
        ),
        (
            "error_reply",
            Message::Error(ErrorReport::new(
                Some(128),
                ErrorCode::UNREACHABLE,
                "joint 4 limit",
            )),
        ),
        (
            "error_notice",
            Message::Error(ErrorReport::new(None, ErrorCode::CAMERA, "no depth")),
        ),
        (
            "heartbeat",
            Message::Heartbeat(Heartbeat {
                nonce: 0x0123_4567_89AB_CDEF,
                peer_nonce: 0x0000_0000_DEAD_BEEF,
                count: 70_000,
            }),
        ),
        // Revision 2 (tag 7): the camera of `classify`, which looks along
        // base +z; the target 0.25 m in front of it, 6.25 cm to one side.
        (
            "classify_target",
            Message::Classify(Classify {
                seq: 2,
                pepper_id: 301,
                camera: pose(0.0),
                target: Some([0.5625, -0.25, 1.375]),
            }),
        ),
    ]
}

/// The largest instance of every message.
fn worst_cases() -> Vec<Message> {
    let mut vps = Viewpoints::new();
    vps.extend_from_slice(&[255; 6]).unwrap();
    let p = Pose {
        xyz: [f32::MAX; 3],
        xyzw: [f32::MAX; 4],
    };
    vec![
        Message::Classify(Classify {
            seq: u32::MAX,
            pepper_id: u32::MAX,
            camera: p,
            target: None,
        }),
        Message::MoveTo(MoveTo {
            seq: u32::MAX,
            viewpoint: 255,
            target: p,
        }),
        Message::Ack(Ack { seq: u32::MAX }),
        Message::Arrived(Arrived {
            seq: u32::MAX,
            reached: p,
        }),
        Message::Verdict(Verdict {
            seq: u32::MAX,
            pepper_id: u32::MAX,
            mature: true,
            certainty: 1.0,
            viewpoints: vps,
            expected_gain_eur: 1.0,
            cost_eur: 1.0,
            degraded: true,
        }),
        Message::Error(ErrorReport::new(
            Some(u32::MAX),
            ErrorCode(u16::MAX),
            "0123456789abcdef0123456789abcdef",
        )),
        Message::Heartbeat(Heartbeat {
            nonce: u64::MAX,
            peer_nonce: u64::MAX,
            count: u32::MAX,
        }),
        Message::Classify(Classify {
            seq: u32::MAX,
            pepper_id: u32::MAX,
            camera: p,
            target: Some([f32::MAX; 3]),
        }),
    ]
}

fn hex(bytes: &[u8]) -> String {
    let mut s = String::new();
    for (i, b) in bytes.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        write!(s, "{b:02x}").unwrap();
    }
    s
}

fn decode_all(dec: &mut FrameDecoder, bytes: &[u8]) -> Vec<Result<Message, FrameError>> {
    dec.feed(bytes).collect()
}

fn ok_messages(outcomes: Vec<Result<Message, FrameError>>) -> Vec<Message> {
    outcomes.into_iter().filter_map(Result::ok).collect()
}

#[test]
fn every_message_round_trips() {
    for (name, m) in samples()
        .into_iter()
        .chain(worst_cases().into_iter().map(|m| ("worst", m)))
    {
        let f = encode(&m).unwrap();
        let mut d = FrameDecoder::new();
        assert_eq!(decode_all(&mut d, &f), vec![Ok(m.clone())], "{name}");
    }
}

#[test]
fn worst_cases_fit_the_documented_limits() {
    let mut longest = 0;
    let mut sizes = Vec::new();
    for m in worst_cases() {
        let n = postcard::to_allocvec(&m).unwrap().len();
        sizes.push(n);
        longest = longest.max(n);
        let f = encode(&m).unwrap();
        assert!(f.len() <= MAX_FRAME_LEN);
    }
    // As listed in docs/protocol.md: classify 1+5+5+28, move 1+5+1+28, ack
    // 1+5, arrived 1+5+28, verdict 1+5+5+1+4+(1+6)+4+4+1, error 1+(1+5)+3+(1+32),
    // heartbeat 1+8+8+5, classify with target 1+5+5+28+12.
    assert_eq!(sizes, [39, 35, 6, 34, 32, 43, 22, 51]);
    assert_eq!(longest, 51);
    assert!(longest <= MAX_MESSAGE_LEN);
    // 51 + 4 CRC + 1 COBS + 1 delimiter: 57 bytes, 9 CAN frames of 7.
    let f = encode(worst_cases().last().unwrap()).unwrap();
    assert_eq!(f.len(), 57);
}

#[test]
fn an_error_text_over_capacity_is_a_bad_message() {
    // A text longer than the heapless capacity cannot be built; an over-long
    // message can only come from the wire, where it is a bad message:
    // an error report whose text length says 33.
    let mut payload = vec![5u8, 0, 1, 33];
    payload.extend(std::iter::repeat_n(b'a', 33));
    let crc = FRAME_CRC.checksum(&payload).to_le_bytes();
    payload.extend_from_slice(&crc);
    let mut enc = vec![0u8; 80];
    let n = cobs::encode(&payload, &mut enc);
    assert!(matches!(
        decode_frame(&mut enc[..n]),
        Err(FrameError::BadMessage { .. })
    ));
}

/// The golden file: every sample message's postcard bytes and frame bytes.
fn golden_text() -> String {
    let mut s = String::from(
        "# Golden byte vectors of the agent <-> arm controller protocol (hex).\n\
         # Generated by agent/tests/protocol_frames.rs (UPDATE_GOLDEN=1 to regenerate).\n\
         # `message` = postcard bytes; `frame` = COBS(message ++ CRC-32 LE) ++ 00.\n",
    );
    for (name, m) in samples() {
        let raw = postcard::to_allocvec(&m).unwrap();
        let crc = FRAME_CRC.checksum(&raw);
        let f = encode(&m).unwrap();
        writeln!(s, "\n[{name}]").unwrap();
        writeln!(s, "value   {m:?}").unwrap();
        writeln!(s, "message {}", hex(&raw)).unwrap();
        writeln!(s, "crc32   {crc:08x}").unwrap();
        writeln!(s, "frame   {}", hex(&f)).unwrap();
    }
    s
}

#[test]
fn golden_vectors_match_the_committed_file() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/protocol_vectors.txt");
    let now = golden_text();
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, &now).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (run with UPDATE_GOLDEN=1 to create it)",
            path.display()
        )
    });
    assert_eq!(
        committed,
        now,
        "{} differs from the encoder's output",
        path.display()
    );
    // And every frame written there decodes to the sample of that name.
    let by_name: std::collections::HashMap<_, _> = samples().into_iter().collect();
    let mut name = "";
    let mut checked = 0;
    for line in committed.lines() {
        if let Some(n) = line.strip_prefix('[') {
            name = n.trim_end_matches(']');
        } else if let Some(h) = line.strip_prefix("frame   ") {
            let bytes: Vec<u8> = h
                .split(' ')
                .map(|b| u8::from_str_radix(b, 16).unwrap())
                .collect();
            let mut d = FrameDecoder::new();
            assert_eq!(
                decode_all(&mut d, &bytes),
                vec![Ok(by_name[name].clone())],
                "{name}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, by_name.len());
}

/// Revision 1 of the protocol as a decoder built from its spec would have
/// it: tags 0..=6, `Classify` without a target. What an agent (or a
/// controller) from before tag 7 does with revision-2 bytes.
mod revision_1 {
    use pepper_core::protocol::{Ack, Arrived, ErrorReport, Heartbeat, MoveTo, Pose, Verdict};
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Deserialize)]
    pub struct Classify {
        pub seq: u32,
        pub pepper_id: u32,
        pub camera: Pose,
    }

    #[allow(dead_code)]
    #[derive(Debug, PartialEq, Deserialize)]
    pub enum Message {
        Classify(Classify),
        MoveTo(MoveTo),
        Ack(Ack),
        Arrived(Arrived),
        Verdict(Verdict),
        Error(ErrorReport),
        Heartbeat(Heartbeat),
    }
}

#[test]
fn a_revision_1_decoder_reads_classify_without_target_and_refuses_tag_7() {
    let by_name: std::collections::HashMap<_, _> = samples().into_iter().collect();
    let plain = postcard::to_allocvec(&by_name["classify"]).unwrap();
    let old: revision_1::Message = postcard::from_bytes(&plain).unwrap();
    assert_eq!(
        old,
        revision_1::Message::Classify(revision_1::Classify {
            seq: 1,
            pepper_id: 300,
            camera: pose(0.0),
        })
    );
    // Every revision-1 message is the same bytes in both revisions.
    for (name, m) in samples() {
        let bytes = postcard::to_allocvec(&m).unwrap();
        let old = postcard::take_from_bytes::<revision_1::Message>(&bytes);
        if name == "classify_target" {
            // Unknown variant index 7: "not a message", dropped unanswered.
            assert!(old.is_err(), "{old:?}");
        } else {
            let (_, rest) = old.unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(rest.is_empty(), "{name}");
        }
    }
}

#[test]
fn hand_checked_bytes_of_ack_and_heartbeat() {
    // Ack{seq: 128}: tag 2, varint 128 = 80 01.
    assert_eq!(
        postcard::to_allocvec(&Message::Ack(Ack { seq: 128 })).unwrap(),
        [2, 0x80, 0x01]
    );
    // Heartbeat: tag 6, nonce and peer nonce fixed 8 bytes LE, count varint
    // 70000 = f0 a2 04.
    let hb = Message::Heartbeat(Heartbeat {
        nonce: 0x0123_4567_89AB_CDEF,
        peer_nonce: 0xDEAD_BEEF,
        count: 70_000,
    });
    assert_eq!(
        postcard::to_allocvec(&hb).unwrap(),
        [
            6, 0xef, 0xcd, 0xab, 0x89, 0x67, 0x45, 0x23, 0x01, 0xef, 0xbe, 0xad, 0xde, 0, 0, 0, 0,
            0xf0, 0xa2, 0x04
        ]
    );
    // Error reply: tag 5, Some = 01, seq 128 = 80 01, code 1, len 2, "ok".
    let e = Message::Error(ErrorReport::new(Some(128), ErrorCode(1), "ok"));
    assert_eq!(
        postcard::to_allocvec(&e).unwrap(),
        [5, 1, 0x80, 1, 1, 2, b'o', b'k']
    );
}

#[test]
fn garbage_before_a_frame_is_skipped() {
    let m = samples()[0].1.clone();
    let mut bytes = b"\x13\x37garbage\xff\xfe".to_vec();
    bytes.push(0);
    bytes.extend_from_slice(&encode(&m).unwrap());
    let mut d = FrameDecoder::new();
    let out = decode_all(&mut d, &bytes);
    assert_eq!(out.len(), 2);
    assert!(out[0].is_err());
    assert_eq!(out[1], Ok(m));
    assert_eq!(d.stats().frames, 1);
    assert_eq!(d.stats().dropped(), 1);
}

#[test]
fn garbage_without_a_delimiter_before_a_frame_loses_only_that_frame() {
    // Line noise glued to the front of a frame corrupts it; the next is fine.
    let (a, b) = (samples()[2].1.clone(), samples()[3].1.clone());
    let mut bytes = vec![0x55, 0x66];
    bytes.extend_from_slice(&encode(&a).unwrap());
    bytes.extend_from_slice(&encode(&b).unwrap());
    let mut d = FrameDecoder::new();
    assert_eq!(ok_messages(decode_all(&mut d, &bytes)), vec![b]);
    assert_eq!(d.stats().dropped(), 1);
}

#[test]
fn an_overlong_frame_is_discarded_whole_and_the_next_is_decoded() {
    // The overlong "frame" ends with a complete valid frame minus its delimiter
    // glued on: a CobsAccumulator-style decoder would hand back that tail.
    let inner = encode(&Message::Ack(Ack { seq: 9 })).unwrap();
    let mut bytes = vec![0x01u8; MAX_ENCODED_LEN + 10];
    bytes.extend_from_slice(&inner); // tail then delimiter
    let good = samples()[4].1.clone();
    bytes.extend_from_slice(&encode(&good).unwrap());
    let mut d = FrameDecoder::new();
    let out = decode_all(&mut d, &bytes);
    assert_eq!(out, vec![Err(FrameError::Overlong), Ok(good)]);
    assert_eq!(d.stats().overlong, 1);
    assert_eq!(d.stats().frames, 1);
}

#[test]
fn a_frame_of_exactly_the_maximum_length_is_accepted() {
    // Build a payload whose COBS encoding is exactly MAX_ENCODED_LEN: the
    // decoder buffer must hold it (it is then rejected for its content only).
    let raw = vec![0x41u8; MAX_ENCODED_LEN - 1];
    let mut enc = vec![0u8; MAX_ENCODED_LEN + 2];
    let n = cobs::encode(&raw, &mut enc);
    assert_eq!(n, MAX_ENCODED_LEN);
    enc[n] = 0;
    let mut d = FrameDecoder::new();
    let out = decode_all(&mut d, &enc[..=n]);
    assert!(
        matches!(out[..], [Err(FrameError::BadCrc { .. })]),
        "{out:?}"
    );
}

#[test]
fn every_flipped_bit_is_caught() {
    for (name, m) in samples() {
        let f = encode(&m).unwrap();
        for byte in 0..f.len() - 1 {
            for bit in 0..8 {
                let mut g = f.to_vec();
                g[byte] ^= 1 << bit;
                let mut d = FrameDecoder::new();
                let out = decode_all(&mut d, &g);
                assert!(
                    out.iter().all(|r| r.is_err()),
                    "{name}: bit {bit} of byte {byte} flipped still decoded: {out:?}"
                );
            }
        }
    }
}

#[test]
fn crc_error_is_reported_as_such() {
    let m = Message::Heartbeat(Heartbeat {
        nonce: 7,
        peer_nonce: 0,
        count: 1,
    });
    let f = encode(&m).unwrap();
    // Byte 2 is inside the nonce (no COBS code there): a pure payload change.
    let mut g = f.to_vec();
    g[2] ^= 0x10;
    let mut d = FrameDecoder::new();
    assert!(matches!(
        decode_all(&mut d, &g)[..],
        [Err(FrameError::BadCrc { .. })]
    ));
    assert_eq!(d.stats().bad_crc, 1);
}

#[test]
fn split_at_every_position() {
    let mut stream = Vec::new();
    let msgs: Vec<Message> = samples().into_iter().map(|(_, m)| m).collect();
    for m in &msgs {
        stream.extend_from_slice(&encode(m).unwrap());
    }
    for cut in 0..=stream.len() {
        let mut d = FrameDecoder::new();
        let mut got = ok_messages(decode_all(&mut d, &stream[..cut]));
        got.extend(ok_messages(decode_all(&mut d, &stream[cut..])));
        assert_eq!(got, msgs, "cut at {cut}");
    }
    // And byte by byte.
    let mut d = FrameDecoder::new();
    let mut got = Vec::new();
    for b in &stream {
        got.extend(ok_messages(decode_all(&mut d, std::slice::from_ref(b))));
    }
    assert_eq!(got, msgs);
}

/// A stress test standing in for fuzzing on a stable toolchain: millions of
/// random bytes (several byte distributions), the decoder must not panic, and
/// its counters must add up.
#[test]
fn millions_of_random_bytes_never_panic() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
    let mut d = FrameDecoder::new();
    let mut outcomes = 0u64;
    let mut buf = vec![0u8; 4096];
    for round in 0..1000 {
        // Alternate uniform bytes, sparse zeros, and bytes biased to small values.
        for b in buf.iter_mut() {
            *b = match round % 3 {
                0 => rng.random(),
                1 => rng.random_range(1..=255),
                _ => rng.random_range(0..8),
            };
        }
        let chunk = rng.random_range(1..=buf.len());
        for part in buf.chunks(chunk) {
            outcomes += d.feed(part).count() as u64;
        }
    }
    let s = d.stats();
    assert_eq!(outcomes, u64::from(s.frames + s.dropped()));
    assert!(s.overlong > 0 && s.bad_cobs + s.bad_crc + s.too_short > 0);
}

fn arb_pose() -> impl Strategy<Value = Pose> {
    (
        prop::array::uniform3(any::<f32>()),
        prop::array::uniform4(any::<f32>()),
    )
        .prop_map(|(xyz, xyzw)| Pose { xyz, xyzw })
}

fn arb_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (
            any::<u32>(),
            any::<u32>(),
            arb_pose(),
            prop::option::of(prop::array::uniform3(any::<f32>()))
        )
            .prop_map(|(seq, pepper_id, camera, target)| {
                Message::Classify(Classify {
                    seq,
                    pepper_id,
                    camera,
                    target,
                })
            }),
        (any::<u32>(), any::<u8>(), arb_pose()).prop_map(|(seq, viewpoint, target)| {
            Message::MoveTo(MoveTo {
                seq,
                viewpoint,
                target,
            })
        }),
        any::<u32>().prop_map(|seq| Message::Ack(Ack { seq })),
        (any::<u32>(), arb_pose())
            .prop_map(|(seq, reached)| Message::Arrived(Arrived { seq, reached })),
        (
            any::<u32>(),
            any::<u32>(),
            any::<bool>(),
            any::<f32>(),
            prop::collection::vec(any::<u8>(), 0..=6),
            any::<f32>(),
            any::<f32>(),
            any::<bool>()
        )
            .prop_map(|(seq, pepper_id, mature, certainty, v, g, c, degraded)| {
                Message::Verdict(Verdict {
                    seq,
                    pepper_id,
                    mature,
                    certainty,
                    viewpoints: Viewpoints::from_slice(&v).unwrap(),
                    expected_gain_eur: g,
                    cost_eur: c,
                    degraded,
                })
            }),
        (prop::option::of(any::<u32>()), any::<u16>(), ".{0,40}").prop_map(|(seq, code, text)| {
            Message::Error(ErrorReport::new(seq, ErrorCode(code), &text))
        }),
        (any::<u64>(), any::<u64>(), any::<u32>()).prop_map(|(nonce, peer_nonce, count)| {
            Message::Heartbeat(Heartbeat {
                nonce,
                peer_nonce,
                count,
            })
        }),
    ]
}

/// Compares messages bitwise for floats (NaN payloads included).
fn same(a: &Message, b: &Message) -> bool {
    postcard::to_allocvec(a).unwrap() == postcard::to_allocvec(b).unwrap()
}

proptest! {
    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2000), cut in 0usize..2000) {
        let mut d = FrameDecoder::new();
        let cut = cut.min(bytes.len());
        let n = d.feed(&bytes[..cut]).count() + d.feed(&bytes[cut..]).count();
        let s = d.stats();
        prop_assert_eq!(n as u32, s.frames + s.dropped());
    }

    #[test]
    fn random_message_sequences_are_all_recovered(
        msgs in prop::collection::vec(arb_message(), 1..20),
        noise in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..30), 20),
        chunk in 1usize..64,
    ) {
        // Each message is preceded by noise closed by a delimiter, so noise can
        // cost nothing but dropped frames.
        let mut stream = Vec::new();
        for (m, n) in msgs.iter().zip(&noise) {
            stream.extend_from_slice(n);
            stream.push(0);
            stream.extend_from_slice(&encode(m).unwrap());
        }
        let mut d = FrameDecoder::new();
        let mut got = Vec::new();
        for part in stream.chunks(chunk) {
            got.extend(ok_messages(decode_all(&mut d, part)));
        }
        // Noise may itself decode as a message only with a valid CRC-32 (odds
        // 2^-32 per frame); compare the tail that must be ours.
        prop_assert!(got.len() >= msgs.len());
        let tail = &got[got.len() - msgs.len()..];
        for (a, b) in tail.iter().zip(&msgs) {
            prop_assert!(same(a, b), "{:?} != {:?}", a, b);
        }
    }

    #[test]
    fn random_can_transfers_are_recovered(msgs in prop::collection::vec(arb_message(), 1..10), drop_at in 0usize..200) {
        let mut fr = Fragmenter::new();
        let mut re = Reassembler::new();
        let mut pieces = Vec::new();
        for m in &msgs {
            let f = encode(m).unwrap();
            pieces.extend(fr.split(&f).map(|p| p.bytes().to_vec()));
        }
        let dropped = drop_at < pieces.len();
        if dropped {
            pieces.remove(drop_at);
        }
        let got: Vec<Message> = pieces.iter().filter_map(|p| re.push(p)).filter_map(Result::ok).collect();
        prop_assert_eq!(got.len(), msgs.len() - usize::from(dropped));
    }
}
