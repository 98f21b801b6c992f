//! Property tests of the MAVLink codecs: totality on arbitrary bytes, chunking invariance of the
//! scanner and the tlog reader, sign-then-verify round trips, and tampering always detected.

use proptest::prelude::*;
use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::scanner::{self, Scanner};
use protocols::mavlink::tlog::{self, TlogReader};
use protocols::mavlink::{
    FrameRef, Header, RawFrame, Signer, SigningKey, Timestamp, Verdict, Verifier, Version,
};

fn header() -> impl Strategy<Value = Header> {
    (any::<u8>(), any::<u8>(), any::<u8>()).prop_map(|(seq, sysid, compid)| Header {
        seq,
        sysid,
        compid,
    })
}

/// Frames of known messages (a salvage telemetry or a common message), of unknown ids with
/// arbitrary payloads, in both versions.
fn frame() -> impl Strategy<Value = RawFrame> {
    let telemetry = (
        header(),
        any::<u32>(),
        prop::array::uniform8(-1.0e3f32..1.0e3),
        0u8..=5,
        any::<u16>(),
    )
        .prop_map(|(h, t, v, phase, alarms)| {
            let msg = salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
                time_boot_ms: t,
                depth: v[0],
                depth_rate: v[1],
                target_depth: v[2],
                pitch: v[3],
                pitch_rate: v[4],
                gas_volume: v[5],
                fill_valve: v[6],
                dump_valve: v[7],
                sliding: v[0] - v[1],
                alarms: salvage::SalvageAlarm::from_bits_truncate(alarms),
                phase: num_traits::FromPrimitive::from_u8(phase).unwrap(),
            });
            dialect::encode(Version::V2, h, &msg).unwrap()
        });
    let attitude =
        (header(), any::<bool>(), prop::array::uniform6(-4.0f32..4.0)).prop_map(|(h, v1, a)| {
            let msg = salvage::MavMessage::ATTITUDE(salvage::ATTITUDE_DATA {
                time_boot_ms: 1000,
                roll: a[0],
                pitch: a[1],
                yaw: a[2],
                rollspeed: a[3],
                pitchspeed: a[4],
                yawspeed: a[5],
            });
            let version = if v1 { Version::V1 } else { Version::V2 };
            dialect::encode(version, h, &msg).unwrap()
        });
    let unknown = (
        header(),
        60_000u32..60_003, // a gap between known ids
        prop::collection::vec(any::<u8>(), 0..=255),
        any::<u8>(),
    )
        .prop_map(|(h, id, payload, extra)| {
            RawFrame::build(Version::V2, h, id, &payload, extra).unwrap()
        });
    prop_oneof![3 => telemetry, 3 => attitude, 1 => unknown]
}

fn key() -> impl Strategy<Value = SigningKey> {
    any::<[u8; 32]>().prop_map(SigningKey)
}

/// Splits `bytes` at the given cut points (taken modulo the length).
fn chunks(bytes: &[u8], cuts: &[usize]) -> Vec<Vec<u8>> {
    let mut points: Vec<usize> = cuts
        .iter()
        .map(|c| c % (bytes.len() + 1))
        .chain([0, bytes.len()])
        .collect();
    points.sort_unstable();
    points
        .windows(2)
        .map(|w| bytes[w[0]..w[1]].to_vec())
        .collect()
}

fn scan_chunked(pieces: &[Vec<u8>]) -> (Vec<RawFrame>, protocols::mavlink::ScanCounts) {
    let mut s = Scanner::new();
    let mut out = Vec::new();
    for p in pieces {
        s.push(p);
        while let Some(f) = s.next_frame() {
            out.push(f.to_owned());
        }
    }
    s.finish();
    while let Some(f) = s.next_frame() {
        out.push(f.to_owned());
    }
    (out, s.counts())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn scanner_is_total_and_accounts_for_every_byte(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let (frames, counts) = scanner::scan_all(&bytes);
        let framed: usize = frames.iter().map(|f| f.as_bytes().len()).sum();
        // Every byte is in a returned frame, or skipped, or in a frame dropped for its length.
        prop_assert!(framed as u64 + counts.garbage_bytes <= bytes.len() as u64);
        for f in &frames {
            let _ = dialect::decode(f.as_frame());
            prop_assert!(FrameRef::parse(f.as_bytes()).is_ok());
        }
        let _ = FrameRef::parse(&bytes);
        let _ = tlog::read_all(&bytes);
    }

    #[test]
    fn scanner_output_does_not_depend_on_chunking(
        parts in prop::collection::vec(
            (frame(), prop::collection::vec(any::<u8>(), 0..8)), 1..12),
        cuts in prop::collection::vec(any::<usize>(), 0..16),
    ) {
        let mut stream = Vec::new();
        let mut expected = Vec::new();
        for (f, garbage) in &parts {
            stream.extend_from_slice(garbage);
            stream.extend_from_slice(f.as_bytes());
            expected.push(f.clone());
        }
        let whole = scanner::scan_all(&stream);
        let chunked = scan_chunked(&chunks(&stream, &cuts));
        prop_assert_eq!(&whole, &chunked);
        // Without garbage every frame comes back exactly.
        let clean: Vec<u8> = expected.iter().flat_map(|f| f.as_bytes().to_vec()).collect();
        let (frames, counts) = scan_chunked(&chunks(&clean, &cuts));
        prop_assert_eq!(frames, expected);
        prop_assert!(!counts.dropped_any());
    }

    #[test]
    fn garbage_in_front_does_not_hide_known_frames(
        garbage in prop::collection::vec(any::<u8>(), 0..64),
        f in frame().prop_filter("known", |f| f.as_frame().is_known()),
    ) {
        // The scanner resynchronises: the frame after any garbage is found. The one way to
        // hide it is a false start in the garbage that reads as an unknown-id frame ending
        // just before a start byte or at the end of the input (unknown ids have no checksum
        // to check): then an unknown frame is what came out.
        let mut stream = garbage.clone();
        stream.extend_from_slice(f.as_bytes());
        let (frames, _) = scanner::scan_all(&stream);
        prop_assert!(
            frames.last() == Some(&f) || frames.iter().any(|g| !g.as_frame().is_known()),
            "{:?}", frames
        );
        // Garbage without start bytes can never hide it.
        let noise: Vec<u8> = garbage.iter().copied().filter(|&b| b != 0xFD && b != 0xFE).collect();
        let mut stream = noise.clone();
        stream.extend_from_slice(f.as_bytes());
        let (frames, counts) = scanner::scan_all(&stream);
        prop_assert_eq!(frames, vec![f]);
        prop_assert_eq!(counts.garbage_bytes, noise.len() as u64);
    }

    #[test]
    fn sign_then_verify(
        k in key(),
        link in any::<u8>(),
        ts in 0u64..(1 << 47),
        frames in prop::collection::vec(frame(), 1..6),
    ) {
        let mut signer = Signer::new(k.clone(), link);
        let mut verifier = Verifier::new(k);
        for f in frames.iter().filter(|f| f.as_frame().version() == Version::V2) {
            let signed = signer.sign(f.as_frame(), Timestamp::from_raw(ts)).unwrap();
            let view = FrameRef::parse(signed.as_bytes()).unwrap();
            prop_assert!(view.is_signed());
            prop_assert_eq!(view.payload(), f.as_frame().payload());
            prop_assert_eq!(verifier.verify(view), Verdict::Accepted);
            prop_assert_eq!(verifier.verify(view), Verdict::Replayed);
            // The scanner finds it in a stream too.
            let (found, _) = scanner::scan_all(signed.as_bytes());
            prop_assert_eq!(found, vec![signed.clone()]);
        }
    }

    #[test]
    fn tampered_frames_fail(
        k in key(),
        f in frame().prop_filter("v2", |f| f.as_frame().version() == Version::V2),
        bit in any::<usize>(),
        other_key in key(),
    ) {
        let signed = Signer::new(k.clone(), 1).sign(f.as_frame(), Timestamp::from_raw(5)).unwrap();
        let mut bytes = signed.as_bytes().to_vec();
        let bit = bit % (bytes.len() * 8);
        bytes[bit / 8] ^= 1 << (bit % 8);
        // Either it is no longer one frame, or the verifier rejects it.
        if let Ok(view) = FrameRef::parse_unchecked(&bytes) {
            prop_assert_ne!(Verifier::new(k.clone()).verify(view), Verdict::Accepted);
        }
        if other_key != k {
            prop_assert_eq!(
                Verifier::new(other_key).verify(signed.as_frame()),
                Verdict::BadSignature
            );
        }
    }

    #[test]
    fn tlog_round_trip_any_chunking(
        records in prop::collection::vec((0u64..(1 << 53), frame()), 0..10),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        // Timestamps of a real log stay close; spread them over an hour.
        let base = 1_765_000_000_000_000u64;
        let mut log = Vec::new();
        for (t, f) in &records {
            tlog::append_record(&mut log, base + t % 3_600_000_000, f.as_frame());
        }
        let mut reader = TlogReader::new();
        let mut got = Vec::new();
        for piece in chunks(&log, &cuts) {
            reader.push(&piece);
            while let Some(r) = reader.next_record() {
                got.push((r.timestamp_us, r.frame.to_owned()));
            }
        }
        reader.finish();
        prop_assert!(reader.next_record().is_none());
        let expected: Vec<(u64, RawFrame)> = records
            .iter()
            .map(|(t, f)| (base + t % 3_600_000_000, f.clone()))
            .collect();
        prop_assert_eq!(got, expected);
        prop_assert_eq!(reader.counts().skipped_bytes, 0);
    }
}
