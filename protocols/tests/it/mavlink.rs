//! MAVLink framing, scanning, decoding, signing and tlog records on hand-made inputs.

use protocols::mavlink::dialect::{self, Decoded, ardupilotmega, salvage};
use protocols::mavlink::scanner::{self, ScanCounts};
use protocols::mavlink::signing::{SignError, SignatureBlock};
use protocols::mavlink::tlog::{self, TlogReader};
use protocols::mavlink::{
    FrameError, FrameRef, Header, RawFrame, SALVAGE_TELEMETRY_ID, Scanner, Signer, SigningKey,
    Timestamp, Verdict, Verifier, Version,
};

const HEADER: Header = Header {
    seq: 7,
    sysid: 42,
    compid: 1,
};

fn telemetry() -> salvage::MavMessage {
    salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
        time_boot_ms: 123_456,
        depth: 31.5,
        depth_rate: -0.25,
        target_depth: 5.0,
        pitch: 0.0576,
        pitch_rate: -0.001,
        gas_volume: 2.75,
        fill_valve: 0.4,
        dump_valve: 0.0,
        sliding: -0.125,
        alarms: salvage::SalvageAlarm::SALVAGE_ALARM_RELIEF_OPEN
            | salvage::SalvageAlarm::SALVAGE_ALARM_ASCENT_FAST,
        phase: salvage::SalvagePhase::SALVAGE_PHASE_ASCEND,
    })
}

fn heartbeat() -> ardupilotmega::MavMessage {
    ardupilotmega::MavMessage::HEARTBEAT(ardupilotmega::HEARTBEAT_DATA {
        custom_mode: 19,
        mavtype: ardupilotmega::MavType::MAV_TYPE_SUBMARINE,
        autopilot: ardupilotmega::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: ardupilotmega::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: ardupilotmega::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A frame of an id no dialect here knows, with an arbitrary CRC_EXTRA.
fn unknown_frame(payload: &[u8]) -> RawFrame {
    RawFrame::build(Version::V2, HEADER, 0x00AB_CDEF, payload, 0x77).unwrap()
}

fn key() -> SigningKey {
    SigningKey(core::array::from_fn(|i| i as u8 * 7 + 3))
}

#[test]
fn salvage_telemetry_round_trip() {
    let frame = dialect::encode(Version::V2, HEADER, &telemetry()).unwrap();
    let view = frame.as_frame();
    assert_eq!(view.msgid(), SALVAGE_TELEMETRY_ID);
    assert_eq!(view.header(), HEADER);
    assert!(view.is_known());
    assert_eq!(FrameRef::parse(frame.as_bytes()), Ok(view));
    assert_eq!(dialect::decode(view), Ok(Decoded::Salvage(telemetry())));
    assert_eq!(dialect::decode_salvage(view), Ok(telemetry()));
    // MAVLink 1 cannot carry an id above 255.
    assert_eq!(
        dialect::encode(Version::V1, HEADER, &telemetry()),
        Err(FrameError::OutOfRange)
    );
}

#[test]
fn heartbeat_in_both_versions() {
    for version in [Version::V1, Version::V2] {
        let frame = dialect::encode(version, HEADER, &heartbeat()).unwrap();
        let view = FrameRef::parse(frame.as_bytes()).unwrap();
        assert_eq!(view.version(), version);
        assert_eq!(
            dialect::decode(view),
            Ok(Decoded::Ardupilotmega(heartbeat()))
        );
    }
}

#[test]
fn salvage_command_round_trip() {
    let cmd = salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: salvage::MavCmd::MAV_CMD_SALVAGE_SET_TARGET_DEPTH,
        confirmation: 0,
        param1: 5.0,
        param2: 0.1,
        ..Default::default()
    });
    let frame = dialect::encode(Version::V2, HEADER, &cmd).unwrap();
    assert_eq!(dialect::decode_salvage(frame.as_frame()), Ok(cmd));
    // Through ardupilotmega the command id is not a MAV_CMD it knows.
    assert!(dialect::decode(frame.as_frame()).is_err());
}

#[test]
fn scanner_resyncs_and_counts_by_kind() {
    let good = dialect::encode(Version::V2, HEADER, &telemetry()).unwrap();
    let hb = dialect::encode(Version::V1, HEADER, &heartbeat()).unwrap();
    let mut corrupt = good.as_bytes().to_vec();
    corrupt[12] ^= 0x40; // payload bit: checksum now wrong
    // A known id with a right checksum but an impossible v1 length (HEARTBEAT is 9 bytes).
    let short = RawFrame::build(Version::V1, HEADER, 0, &[1, 2, 3], 50).unwrap();

    let mut input = b"noise \x00\x01".to_vec();
    input.extend_from_slice(good.as_bytes());
    input.extend_from_slice(&corrupt);
    input.extend_from_slice(hb.as_bytes());
    input.extend_from_slice(short.as_bytes());
    input.extend_from_slice(unknown_frame(&[9, 8, 7]).as_bytes());
    input.extend_from_slice(good.as_bytes());

    let (frames, counts) = scanner::scan_all(&input);
    let ids: Vec<u32> = frames.iter().map(|f| f.as_frame().msgid()).collect();
    assert_eq!(
        ids,
        [SALVAGE_TELEMETRY_ID, 0, 0x00AB_CDEF, SALVAGE_TELEMETRY_ID]
    );
    assert_eq!(counts.known, 3);
    assert_eq!(counts.unknown_kept, 1);
    assert_eq!(counts.bad_crc, 1);
    assert_eq!(counts.bad_length, 1);
    // 8 noise bytes plus the corrupt frame, skipped byte by byte.
    assert_eq!(counts.garbage_bytes, 8 + corrupt.len() as u64);
}

#[test]
fn unknown_frame_waits_for_the_next_start_byte() {
    let unknown = unknown_frame(&[1, 2, 3, 4]);
    let mut s = Scanner::new();
    s.push(unknown.as_bytes());
    assert!(s.next_frame().is_none(), "could be a false start: wait");
    s.push(&[0xFD]);
    assert_eq!(s.next_frame().map(|f| f.to_owned()), Some(unknown.clone()));
    // Followed by garbage, it is taken for a false start.
    let mut bytes = unknown.as_bytes().to_vec();
    bytes.push(b'x');
    let (frames, counts) = scanner::scan_all(&bytes);
    assert!(frames.is_empty());
    assert_eq!(counts.garbage_bytes, bytes.len() as u64);
    // At the end of the input it is kept.
    let (frames, counts) = scanner::scan_all(unknown.as_bytes());
    assert_eq!(frames, [unknown]);
    assert_eq!(counts.unknown_kept, 1);
}

#[test]
fn scanner_incomplete_is_not_an_error() {
    let good = dialect::encode(Version::V2, HEADER, &telemetry()).unwrap();
    let mut s = Scanner::new();
    for (i, b) in good.as_bytes().iter().enumerate() {
        assert!(s.next_frame().is_none(), "byte {i}");
        s.push(&[*b]);
    }
    assert_eq!(s.next_frame().map(|f| f.to_owned()), Some(good));
    assert_eq!(
        s.counts(),
        ScanCounts {
            known: 1,
            ..Default::default()
        }
    );
}

#[test]
fn sign_and_verify() {
    let plain = dialect::encode(Version::V2, HEADER, &telemetry()).unwrap();
    let mut signer = Signer::new(key(), 3);
    let t0 = Timestamp::from_unix_micros(1_765_000_000_000_000);
    let a = signer.sign(plain.as_frame(), t0).unwrap();
    let b = signer.sign(plain.as_frame(), t0).unwrap(); // same clock reading: next unit
    let (sa, sb) = (
        SignatureBlock::of(a.as_frame()).unwrap(),
        SignatureBlock::of(b.as_frame()).unwrap(),
    );
    assert_eq!((sa.link_id, sa.timestamp), (3, t0));
    assert_eq!(sb.timestamp.raw(), t0.raw() + 1);
    // Still a well-formed frame with a right checksum, and it still decodes.
    let view = FrameRef::parse(a.as_bytes()).unwrap();
    assert!(view.is_signed());
    assert_eq!(view.unsigned_part().len() + 13, view.len());
    assert_eq!(dialect::decode(view), Ok(Decoded::Salvage(telemetry())));

    let mut v = Verifier::new(key());
    assert_eq!(v.verify(a.as_frame()), Verdict::Accepted);
    assert_eq!(v.verify(a.as_frame()), Verdict::Replayed);
    assert_eq!(v.verify(b.as_frame()), Verdict::Accepted);
    assert_eq!(v.verify(plain.as_frame()), Verdict::Unsigned);
    let mut tampered = b.as_bytes().to_vec();
    tampered[11] ^= 1;
    assert_eq!(
        v.verify(FrameRef::parse_unchecked(&tampered).unwrap()),
        Verdict::BadSignature
    );
    let mut other = Verifier::new(SigningKey([0; 32]));
    assert_eq!(other.verify(a.as_frame()), Verdict::BadSignature);
    let c = v.counts();
    assert_eq!(
        (c.accepted, c.replayed, c.unsigned, c.bad_signature),
        (2, 1, 1, 1)
    );

    // A new stream more than a minute behind what the verifier has seen is a replay.
    let mut late = Signer::new(key(), 4);
    let old = late
        .sign(plain.as_frame(), Timestamp::from_raw(t0.raw() - 6_000_001))
        .unwrap();
    assert_eq!(v.verify(old.as_frame()), Verdict::Replayed);

    assert_eq!(signer.sign(a.as_frame(), t0), Err(SignError::AlreadySigned));
    let v1 = dialect::encode(Version::V1, HEADER, &heartbeat()).unwrap();
    assert_eq!(signer.sign(v1.as_frame(), t0), Err(SignError::Version1));
}

#[test]
fn unknown_ids_can_be_signed() {
    let plain = unknown_frame(&[5, 6, 7]);
    let signed = Signer::new(key(), 0)
        .sign(plain.as_frame(), Timestamp::from_raw(1))
        .unwrap();
    // The checksum was fixed for the signed flag without CRC_EXTRA: it is the one computed
    // over the signed header with the CRC_EXTRA the frame was built with.
    let view = signed.as_frame();
    assert!(view.is_signed());
    assert_eq!(view.checksum(), view.compute_crc(0x77));
    assert_ne!(view.checksum(), plain.as_frame().checksum());
    assert_eq!(view.payload(), [5, 6, 7]);
    assert_eq!(
        Verifier::new(key()).verify(signed.as_frame()),
        Verdict::Accepted
    );
}

#[test]
fn timestamps() {
    assert_eq!(Timestamp::from_unix_micros(1_420_070_400_000_000).raw(), 0);
    assert_eq!(Timestamp::from_unix_micros(1_420_070_400_000_010).raw(), 1);
    assert_eq!(Timestamp::from_unix_micros(0).raw(), 0);
    let t = Timestamp::from_unix_micros(1_765_000_000_123_450);
    assert_eq!(t.to_unix_micros(), 1_765_000_000_123_450);
}

#[test]
fn tlog_round_trip_and_resync() {
    let frames = [
        dialect::encode(Version::V2, HEADER, &telemetry()).unwrap(),
        dialect::encode(Version::V1, HEADER, &heartbeat()).unwrap(),
        Signer::new(key(), 1)
            .sign(
                dialect::encode(Version::V2, HEADER, &heartbeat())
                    .unwrap()
                    .as_frame(),
                Timestamp::from_raw(99),
            )
            .unwrap(),
    ];
    let mut log = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        tlog::append_record(&mut log, 1_765_000_000_000_000 + i as u64, f.as_frame());
    }
    let (records, counts) = tlog::read_all(&log);
    assert_eq!(counts.skipped_bytes, 0);
    assert_eq!(records.len(), 3);
    for (i, ((ts, f), expected)) in records.iter().zip(&frames).enumerate() {
        assert_eq!(*ts, 1_765_000_000_000_000 + i as u64);
        assert_eq!(f, expected);
    }

    // Garbage between records is skipped; a truncated last record is counted.
    let mut damaged = log[..records_len(&frames, 1)].to_vec();
    damaged.extend_from_slice(b"junk");
    damaged.extend_from_slice(&log[records_len(&frames, 1)..log.len() - 3]);
    let (records, counts) = tlog::read_all(&damaged);
    assert_eq!(records.len(), 2);
    assert_eq!(counts.records, 2);
    assert_eq!(
        counts.skipped_bytes as usize,
        4 + 8 + frames[2].as_bytes().len() - 3
    );

    // Streaming, a byte at a time.
    let mut reader = TlogReader::new();
    let mut n = 0;
    for b in &log {
        reader.push(std::slice::from_ref(b));
        while reader.next_record().is_some() {
            n += 1;
        }
    }
    assert_eq!(n, 3);
}

fn records_len(frames: &[RawFrame], n: usize) -> usize {
    frames[..n].iter().map(|f| 8 + f.as_bytes().len()).sum()
}
