//! MAVLink interop with pymavlink, and the real ArduSub field log through our tlog reader and
//! scanner.
//!
//! pymavlink is generated at test time from our `salvage.xml` (with pymavlink's own
//! `common.xml`, `standard.xml` and `minimal.xml`) by `tests/python/mavlink_interop.py`. The
//! interpreter comes from `SALVAGE_PYTHON` (exported by `scripts/test`; `scripts/setup-python`
//! makes the venv), falling back to the workspace's `.venv`.

use protocols::mavlink::dialect::{self, Decoded, salvage};
use protocols::mavlink::signing::SignatureBlock;
use protocols::mavlink::{
    FrameError, FrameRef, Header, RawFrame, SALVAGE_COMMANDS, SALVAGE_TELEMETRY_ID, Scanner,
    Signer, SigningKey, Timestamp, TlogReader, Verdict, Verifier, Version,
};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

const KEY: [u8; 32] = *b"salvage-bench-shared-signing-key";
const FIELD_LOG_FRAMES: usize = 35_916;

use test_support::{field_log, python, workspace};

fn helper(args: &[&str]) -> String {
    let script = workspace().join("tests/python/mavlink_interop.py");
    let out = Command::new(python())
        .arg(&script)
        .args(args)
        .output()
        .expect("run the Python helper");
    assert!(
        out.status.success(),
        "mavlink_interop.py {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

fn json_lines(text: &str) -> Vec<Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

/// The folder holding the pymavlink module generated from our dialect (once per test binary).
fn generated() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("salvage-pymavlink-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let xml = workspace().join("protocols/mavlink/salvage.xml");
        helper(&["gen", dir.to_str().unwrap(), xml.to_str().unwrap()]);
        dir
    })
}

fn scratch(name: &str) -> PathBuf {
    generated().join(name)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn concat(frames: &[RawFrame]) -> Vec<u8> {
    frames.iter().flat_map(|f| f.as_bytes().to_vec()).collect()
}

fn telemetry(i: u32) -> salvage::MavMessage {
    salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
        time_boot_ms: 1000 * i,
        depth: 30.0 - i as f32 * 0.5,
        depth_rate: -0.25,
        target_depth: 5.0,
        pitch: 0.0625,
        pitch_rate: -0.125,
        gas_volume: 2.5 + i as f32,
        fill_valve: 0.75,
        dump_valve: 0.0,
        sliding: 1.5,
        alarms: salvage::SalvageAlarm::SALVAGE_ALARM_ASCENT_FAST,
        phase: salvage::SalvagePhase::SALVAGE_PHASE_ASCEND,
    })
}

fn salvage_cmd(value: u16) -> salvage::MavCmd {
    match value {
        47100 => salvage::MavCmd::MAV_CMD_SALVAGE_START,
        47101 => salvage::MavCmd::MAV_CMD_SALVAGE_SET_TARGET_DEPTH,
        47102 => salvage::MavCmd::MAV_CMD_SALVAGE_HOLD,
        47103 => salvage::MavCmd::MAV_CMD_SALVAGE_ABORT,
        other => panic!("not a salvage command: {other}"),
    }
}

fn command(cmd: u16, p1: f32) -> salvage::MavMessage {
    salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: salvage_cmd(cmd),
        confirmation: 0,
        param1: p1,
        ..Default::default()
    })
}

/// Frames we send: telemetry, the four commands, a heartbeat in MAVLink 1 and 2.
fn our_frames() -> Vec<RawFrame> {
    let mut frames = Vec::new();
    let mut seq = 0u8;
    let mut header = || {
        seq = seq.wrapping_add(1);
        Header {
            seq,
            sysid: 1,
            compid: 1,
        }
    };
    for i in 0..3 {
        frames.push(dialect::encode(Version::V2, header(), &telemetry(i)).unwrap());
    }
    for (i, &c) in SALVAGE_COMMANDS.iter().enumerate() {
        let msg = command(c, i as f32 + 0.5);
        frames.push(dialect::encode(Version::V2, header(), &msg).unwrap());
    }
    let hb = salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: salvage::MavType::MAV_TYPE_SUBMARINE,
        autopilot: salvage::MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: salvage::MavModeFlag::empty(),
        system_status: salvage::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    frames.push(dialect::encode(Version::V1, header(), &hb).unwrap());
    frames.push(dialect::encode(Version::V2, header(), &hb).unwrap());
    frames
}

fn check_pymavlink_saw(lines: &[Value], frames: &[RawFrame], signed: bool) {
    assert_eq!(lines.len(), frames.len(), "{lines:?}");
    for (line, frame) in lines.iter().zip(frames) {
        let view = frame.as_frame();
        assert_eq!(line["msgid"], view.msgid());
        assert_eq!(line["seq"], view.header().seq);
        assert_eq!(line["signed"], signed, "{line}");
        let fields = &line["fields"];
        match dialect::decode_salvage(view).unwrap() {
            salvage::MavMessage::SALVAGE_TELEMETRY(t) => {
                assert_eq!(line["name"], "SALVAGE_TELEMETRY");
                assert_eq!(fields["time_boot_ms"], t.time_boot_ms);
                assert_eq!(fields["depth"].as_f64(), Some(f64::from(t.depth)));
                assert_eq!(fields["gas_volume"].as_f64(), Some(f64::from(t.gas_volume)));
                assert_eq!(fields["sliding"].as_f64(), Some(f64::from(t.sliding)));
                assert_eq!(fields["alarms"], t.alarms.bits());
                assert_eq!(fields["phase"], t.phase as u8);
            }
            salvage::MavMessage::COMMAND_LONG(c) => {
                assert_eq!(line["name"], "COMMAND_LONG");
                assert_eq!(fields["command"], c.command as u16);
                assert_eq!(fields["param1"].as_f64(), Some(f64::from(c.param1)));
            }
            salvage::MavMessage::HEARTBEAT(h) => {
                assert_eq!(line["name"], "HEARTBEAT");
                assert_eq!(fields["type"], h.mavtype as u8);
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}

#[test]
fn pymavlink_parses_our_frames() {
    let frames = our_frames();
    let path = scratch("ours-plain.bin");
    std::fs::write(&path, concat(&frames)).unwrap();
    let dir = generated().to_str().unwrap();
    let mut lines = json_lines(&helper(&["parse", dir, path.to_str().unwrap()]));
    let summary = lines.pop().unwrap();
    assert_eq!(summary["bad"], 0, "{summary}");
    check_pymavlink_saw(&lines, &frames, false);
}

#[test]
fn pymavlink_verifies_our_signatures() {
    let plain = our_frames();
    let mut signer = Signer::new(SigningKey(KEY), 9);
    let now = Timestamp::from_unix_micros(1_796_083_200_000_000);
    let signed: Vec<RawFrame> = plain
        .iter()
        .filter(|f| f.as_frame().version() == Version::V2)
        .map(|f| signer.sign(f.as_frame(), now).unwrap())
        .collect();
    let path = scratch("ours-signed.bin");
    std::fs::write(&path, concat(&signed)).unwrap();
    let dir = generated().to_str().unwrap();
    let mut lines = json_lines(&helper(&["parse", dir, path.to_str().unwrap(), &hex(&KEY)]));
    let summary = lines.pop().unwrap();
    assert_eq!(summary["bad"], 0, "{summary}");
    assert_eq!(summary["goodsig"], signed.len(), "{summary}");
    check_pymavlink_saw(&lines, &signed, true);
    assert!(lines.iter().all(|l| l["link_id"] == 9));

    // With another key pymavlink rejects every one of them.
    let other = hex(&[0x55; 32]);
    let mut lines = json_lines(&helper(&["parse", dir, path.to_str().unwrap(), &other]));
    let summary = lines.pop().unwrap();
    assert_eq!(summary["good"], 0, "{summary}");
    assert_eq!(summary["badsig"], signed.len(), "{summary}");
}

/// What pymavlink's `emit` wrote: the frames as our scanner finds them, and its JSON lines.
fn pymavlink_frames(signed: bool) -> (Vec<RawFrame>, Vec<Value>) {
    let name = if signed {
        "theirs-signed.bin"
    } else {
        "theirs-plain.bin"
    };
    let path = scratch(name);
    let dir = generated().to_str().unwrap();
    let key = hex(&KEY);
    let mut args = vec!["emit", dir, path.to_str().unwrap()];
    if signed {
        args.extend([key.as_str(), "3"]);
    }
    let sent = json_lines(&helper(&args));
    let bytes = std::fs::read(&path).unwrap();
    let mut scanner = Scanner::new();
    scanner.push(&bytes);
    scanner.finish();
    let mut frames = Vec::new();
    while let Some(f) = scanner.next_frame() {
        frames.push(f.to_owned());
    }
    let counts = scanner.counts();
    assert!(!counts.dropped_any(), "{counts:?}");
    assert_eq!(counts.unknown_kept, 0);
    (frames, sent)
}

fn check_we_saw(frames: &[RawFrame], sent: &[Value]) {
    assert_eq!(frames.len(), sent.len());
    for (frame, line) in frames.iter().zip(sent) {
        let view = frame.as_frame();
        assert_eq!(view.msgid(), line["msgid"]);
        assert_eq!(view.header().sysid, 7);
        assert_eq!(view.header().compid, 191);
        let fields = &line["fields"];
        let f = |name: &str| fields[name].as_f64().unwrap();
        match dialect::decode_salvage(view).unwrap() {
            salvage::MavMessage::SALVAGE_TELEMETRY(t) => {
                assert_eq!(t.time_boot_ms, 987_654);
                assert_eq!(f64::from(t.depth), f("depth"));
                assert_eq!(f64::from(t.depth_rate), f("depth_rate"));
                assert_eq!(f64::from(t.target_depth), f("target_depth"));
                assert_eq!(f64::from(t.pitch), f("pitch"));
                assert_eq!(f64::from(t.pitch_rate), f("pitch_rate"));
                assert_eq!(f64::from(t.gas_volume), f("gas_volume"));
                assert_eq!(f64::from(t.fill_valve), f("fill_valve"));
                assert_eq!(f64::from(t.dump_valve), f("dump_valve"));
                assert_eq!(f64::from(t.sliding), f("sliding"));
                assert_eq!(
                    u64::from(t.alarms.bits()),
                    fields["alarms"].as_u64().unwrap()
                );
                assert_eq!(t.phase, salvage::SalvagePhase::SALVAGE_PHASE_HOLD);
            }
            salvage::MavMessage::COMMAND_LONG(c) => {
                assert_eq!(
                    u64::from(c.command as u16),
                    fields["command"].as_u64().unwrap()
                );
                assert_eq!(f64::from(c.param1), f("param1"));
            }
            salvage::MavMessage::HEARTBEAT(h) => {
                assert_eq!(h.mavtype, salvage::MavType::MAV_TYPE_SUBMARINE);
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    let commands: Vec<u64> = sent
        .iter()
        .filter(|l| l["name"] == "COMMAND_LONG")
        .map(|l| l["fields"]["command"].as_u64().unwrap())
        .collect();
    assert_eq!(commands, SALVAGE_COMMANDS.map(u64::from));
    assert!(
        frames
            .iter()
            .any(|f| f.as_frame().msgid() == SALVAGE_TELEMETRY_ID)
    );
}

#[test]
fn we_parse_pymavlink_frames() {
    let (frames, sent) = pymavlink_frames(false);
    assert!(frames.iter().all(|f| !f.as_frame().is_signed()));
    check_we_saw(&frames, &sent);
    let mut v = Verifier::new(SigningKey(KEY));
    for f in &frames {
        assert_eq!(v.verify(f.as_frame()), Verdict::Unsigned);
    }
    assert_eq!(v.counts().unsigned, frames.len() as u64);
}

#[test]
fn we_verify_pymavlink_signatures() {
    let (frames, sent) = pymavlink_frames(true);
    check_we_saw(&frames, &sent);
    let mut v = Verifier::new(SigningKey(KEY));
    for f in &frames {
        let block = SignatureBlock::of(f.as_frame()).expect("signed");
        assert_eq!(block.link_id, 3);
        assert_eq!(v.verify(f.as_frame()), Verdict::Accepted);
    }
    // Replaying them is caught, and so is a wrong key.
    for f in &frames {
        assert_eq!(v.verify(f.as_frame()), Verdict::Replayed);
    }
    let mut wrong = Verifier::new(SigningKey([0x55; 32]));
    for f in &frames {
        assert_eq!(wrong.verify(f.as_frame()), Verdict::BadSignature);
    }
    let c = v.counts();
    let n = frames.len() as u64;
    assert_eq!((c.accepted, c.replayed), (n, n));
}

/// Whether a frame's checksum is the one of the same frame with its payload padded with zeros
/// (and the length byte raised to match): a sender that truncated the payload's trailing zeros
/// after computing the checksum.
fn crc_of_untruncated_payload(frame: FrameRef<'_>) -> bool {
    let Some(known) = protocols::mavlink::known::lookup(frame.msgid()) else {
        return false;
    };
    let mut payload = frame.payload().to_vec();
    (payload.len()..usize::from(known.max_len)).any(|_| {
        payload.push(0);
        let padded = RawFrame::build(
            frame.version(),
            frame.header(),
            frame.msgid(),
            &payload,
            known.crc_extra,
        )
        .unwrap();
        padded.as_frame().checksum() == frame.checksum()
    })
}

#[test]
fn field_log_through_tlog_reader_and_scanner() {
    let Some(path) = field_log("field_log_through_tlog_reader_and_scanner") else {
        return;
    };
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));

    let mut reader = TlogReader::new();
    let mut scanner = Scanner::new();
    let mut records = 0usize;
    let mut frames = 0usize;
    let mut by_id: BTreeMap<u32, u64> = BTreeMap::new();
    let mut undecodable: BTreeMap<u32, String> = BTreeMap::new();
    let mut corrupt: Vec<(u32, usize)> = Vec::new();
    let mut last_ts = 0u64;
    let mut take = |scanner: &mut Scanner| {
        while let Some(f) = scanner.next_frame() {
            frames += 1;
            *by_id.entry(f.msgid()).or_default() += 1;
            if f.is_known()
                && let Err(e) = dialect::decode(f)
            {
                undecodable.insert(f.msgid(), e.to_string());
            }
        }
    };
    // Feed the file in 64 KiB reads, and each record's frame into the scanner.
    for chunk in bytes.chunks(64 * 1024) {
        reader.push(chunk);
        while let Some(record) = reader.next_record() {
            records += 1;
            assert!(record.timestamp_us >= last_ts, "timestamps go forward");
            last_ts = record.timestamp_us;
            if let Err(e) = FrameRef::parse(record.frame.as_bytes()) {
                assert!(matches!(e, FrameError::BadCrc { .. }), "{e}");
                assert!(crc_of_untruncated_payload(record.frame));
                corrupt.push((record.frame.msgid(), record.frame.len()));
            }
            scanner.push(record.frame.as_bytes());
            take(&mut scanner);
        }
    }
    reader.finish();
    assert!(reader.next_record().is_none());
    scanner.finish();
    take(&mut scanner);

    let counts = scanner.counts();
    eprintln!("field log: {records} records, scanner {counts:?}, bad CRC {corrupt:?}");
    // Every record is read.
    assert_eq!(reader.counts().skipped_bytes, 0);
    assert_eq!(records, FIELD_LOG_FRAMES);
    // Four frames of the camera component (compid 100) carry a checksum computed before their
    // payload was truncated (see `crc_of_untruncated_payload`): no valid MAVLink frame, and
    // pymavlink rejects the same four. Everything else comes through, and decodes.
    let ids: Vec<u32> = corrupt.iter().map(|c| c.0).collect();
    assert_eq!(ids, [259, 269, 260, 262]);
    assert_eq!(frames, FIELD_LOG_FRAMES - corrupt.len(), "{counts:?}");
    assert_eq!(counts.bad_crc, corrupt.len() as u64);
    assert_eq!(counts.bad_length, 0);
    assert_eq!(counts.unknown_kept, 0);
    // A rejected candidate is skipped byte by byte: its bytes and nothing else are garbage.
    let corrupt_bytes: usize = corrupt.iter().map(|c| c.1).sum();
    assert_eq!(counts.garbage_bytes, corrupt_bytes as u64);
    assert!(undecodable.is_empty(), "{undecodable:?}");

    // pymavlink (its own ardupilotmega dialect) sees the same frames: the ones it decodes plus
    // the ones it reports as bad data, and the same count for every id it decodes.
    let theirs: Value = serde_json::from_str(helper(&["tlog", path.to_str().unwrap()]).trim())
        .expect("JSON summary");
    eprintln!("pymavlink: {theirs}");
    assert_eq!(theirs["bad"], corrupt.len(), "{theirs}");
    assert_eq!(theirs["bad_ids"], serde_json::json!(ids), "{theirs}");
    assert_eq!(theirs["total"], frames, "{theirs}");
    for (id, n) in theirs["by_id"].as_object().unwrap() {
        let id: u32 = id.parse().unwrap();
        assert_eq!(by_id.get(&id).copied(), n.as_u64(), "message id {id}");
    }
}

#[test]
fn field_log_decodes_to_plausible_values() {
    let Some(path) = field_log("field_log_decodes_to_plausible_values") else {
        return;
    };
    let (records, counts) = protocols::mavlink::tlog::read_all(&std::fs::read(path).unwrap());
    assert_eq!((records.len(), counts.skipped_bytes), (FIELD_LOG_FRAMES, 0));
    let mut attitudes = 0;
    for (_, f) in &records {
        if let Ok(Decoded::Ardupilotmega(dialect::ardupilotmega::MavMessage::ATTITUDE(a))) =
            dialect::decode(f.as_frame())
        {
            attitudes += 1;
            assert!(a.roll.abs() <= std::f32::consts::PI + 1e-3);
            assert!(a.pitch.abs() <= std::f32::consts::FRAC_PI_2 + 1e-3);
        }
    }
    assert_eq!(attitudes, 5245);
}
