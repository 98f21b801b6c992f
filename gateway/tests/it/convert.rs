//! `gateway info` and `gateway convert` as processes: `.tlog` -> MCAP -> `.tlog` and candump ->
//! MCAP -> candump keep every frame and timestamp; the MCAP has the live recording's shape;
//! pymavlink and python-can read what we write; MCAP -> MCAP by time and topics; the field log;
//! bad input is refused with exit status 2, naming what is wrong, leaving nothing behind.

use logbook::{McapFile, ReadOptions, Recording};
use protocols::mavlink::{Header, RawFrame, Version, dialect};
use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_gateway");

use test_support::python;

fn py(script: &str, arg: &Path) -> String {
    let out = Command::new(python())
        .arg("-c")
        .arg(script)
        .arg(arg)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "python failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn gateway(args: &[&str], paths: &[&Path]) -> Output {
    let mut c = Command::new(BIN);
    c.args(args);
    for p in paths {
        c.arg(p);
    }
    c.output().unwrap()
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn refused(out: &Output) -> String {
    assert_eq!(
        out.status.code(),
        Some(2),
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

const T0_US: u64 = 1_765_000_000_000_000;

fn encode(seq: u8, sysid: u8, m: &dialect::common::MavMessage) -> RawFrame {
    dialect::encode(
        Version::V2,
        Header {
            seq,
            sysid,
            compid: 1,
        },
        m,
    )
    .unwrap()
}

/// A tlog of 3 s: ATTITUDE at 50 Hz from system 1 (sequence jumps once, 4 frames lost), a
/// HEARTBEAT a second from system 2, a frame of an unknown id, a silence of 1.5 s.
pub(crate) fn make_tlog(path: &Path) -> Vec<(u64, Vec<u8>)> {
    let mut records = Vec::new();
    let mut seq = 0u8;
    for i in 0..150u64 {
        let mut t = T0_US + i * 20_000;
        if i >= 100 {
            t += 1_500_000;
        }
        if i == 60 {
            seq = seq.wrapping_add(4);
        }
        let att = dialect::common::MavMessage::ATTITUDE(dialect::common::ATTITUDE_DATA {
            time_boot_ms: i as u32 * 20,
            roll: i as f32 * 0.01,
            ..Default::default()
        });
        records.push((t, encode(seq, 1, &att).as_bytes().to_vec()));
        seq = seq.wrapping_add(1);
        if i % 50 == 0 {
            let hb = dialect::common::MavMessage::HEARTBEAT(Default::default());
            records.push((t + 1, encode((i / 50) as u8, 2, &hb).as_bytes().to_vec()));
        }
        if i == 10 {
            let unknown = RawFrame::build(
                Version::V2,
                Header {
                    seq: 0,
                    sysid: 3,
                    compid: 1,
                },
                42_424,
                &[1, 2, 3],
                0,
            )
            .unwrap();
            records.push((t + 2, unknown.as_bytes().to_vec()));
        }
    }
    let mut bytes = Vec::new();
    for (t, f) in &records {
        bytes.extend_from_slice(&t.to_be_bytes());
        bytes.extend_from_slice(f);
    }
    std::fs::write(path, bytes).unwrap();
    records
}

#[test]
fn tlog_to_mcap_and_back_keeps_every_frame_and_timestamp_and_pymavlink_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("trial.tlog");
    let records = make_tlog(&tlog);
    let mcap = dir.path().join("trial.mcap");
    let said = ok(&gateway(&["convert"], &[&tlog, &mcap]));
    assert!(
        said.contains(&format!("{} messages written", records.len())),
        "{said}"
    );

    // The shape of a live recording: raw frames, decoded JSON with schemas, the XML attached.
    let f = McapFile::open(&mcap).unwrap();
    let msgs: Vec<logbook::Message> = f
        .messages(&ReadOptions::default())
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let raw: Vec<&logbook::Message> = msgs
        .iter()
        .filter(|m| m.channel.topic == "/mavlink_raw/tlog")
        .collect();
    assert_eq!(raw.len(), records.len());
    assert_eq!(raw[0].channel.message_encoding, "mavlink");
    let att: Vec<&logbook::Message> = msgs
        .iter()
        .filter(|m| m.channel.topic == "/mavlink/ATTITUDE")
        .collect();
    assert_eq!(att.len(), 150);
    let schema = att[0].channel.schema.as_ref().unwrap();
    assert_eq!(
        (schema.name.as_str(), schema.encoding.as_str()),
        ("mavlink.ATTITUDE", "jsonschema")
    );
    let json: serde_json::Value = serde_json::from_slice(&att[7].data).unwrap();
    assert_eq!(json["message"]["type"], "ATTITUDE");
    assert_eq!(json["header"]["system_id"], 1);
    assert_eq!(att[7].log_time, (T0_US + 7 * 20_000) * 1000);
    let names: Vec<String> = f.attachments().unwrap().into_iter().map(|a| a.0).collect();
    assert!(
        names.contains(&"mavlink/salvage.xml".to_string()),
        "{names:?}"
    );
    assert_eq!(
        f.metadata().unwrap()["gateway"]["converted_from_kind"],
        "tlog"
    );

    // And back: byte for byte the same file.
    let back = dir.path().join("back.tlog");
    ok(&gateway(&["convert"], &[&mcap, &back]));
    assert_eq!(std::fs::read(&back).unwrap(), std::fs::read(&tlog).unwrap());

    // pymavlink reads it: every frame, with its timestamp.
    let got = py(
        r#"
import sys
from pymavlink import mavutil
m = mavutil.mavlink_connection(sys.argv[1], dialect="common")
n = 0
first = None
while True:
    msg = m.recv_match(blocking=False)
    if msg is None:
        break
    if msg.get_type() == "BAD_DATA":
        continue
    n += 1
    if first is None:
        first = msg._timestamp
print(n, "%.6f" % first)
"#,
        &back,
    );
    // Every frame, the one of an id no dialect knows too (pymavlink names it UNKNOWN_<id>).
    let want = format!("{} {:.6}", records.len(), T0_US as f64 * 1e-6);
    assert_eq!(got.trim(), want);
}

#[test]
fn info_says_times_sources_losses_gaps_and_definitions() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("trial.tlog");
    let records = make_tlog(&tlog);
    let out = ok(&gateway(&["info"], &[&tlog]));
    assert!(out.contains("trial.tlog: tlog"), "{out}");
    assert!(out.contains("start      2025-12-06T05:46:40.000Z"), "{out}");
    assert!(
        out.contains(&format!("messages   {}", records.len())),
        "{out}"
    );
    assert!(out.contains("1/1  150 frames, 4 lost"), "{out}");
    assert!(out.contains("2/1  3 frames, 0 lost"), "{out}");
    assert!(out.contains("gaps longer than 1 s: 1"), "{out}");
    assert!(out.contains("ATTITUDE"), "{out}");
    // The same on its MCAP conversion, where the definitions are attached.
    let mcap = dir.path().join("trial.mcap");
    ok(&gateway(&["convert"], &[&tlog, &mcap]));
    let out = ok(&gateway(&["info"], &[&mcap]));
    assert!(out.contains("indexed"), "{out}");
    assert!(out.contains("1/1  150 frames, 4 lost"), "{out}");
    assert!(out.contains("/mavlink/ATTITUDE"), "{out}");
    assert!(out.contains("mavlink.ATTITUDE"), "{out}");
    assert!(out.contains("mavlink/salvage.xml"), "{out}");
    assert!(out.contains("gaps longer than 1 s: 1"), "{out}");
    assert!(out.contains("damage: none"), "{out}");
    // Cut: the damage is said, with where reading stopped.
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = ok(&gateway(&["info"], &[&cut]));
    assert!(out.contains("reading stopped at byte"), "{out}");
}

/// candump lines: frames of the salvage DBC and one it does not know, 6-digit timestamps.
pub(crate) fn make_candump(path: &Path) -> String {
    let mut text = String::new();
    for i in 0..200u64 {
        let us = 1_765_000_000_000_000 + i * 10_000;
        let (secs, frac) = (us / 1_000_000, us % 1_000_000);
        let line = match i % 4 {
            0 => format!("({secs:010}.{frac:06}) can0 110#{:08X}\n", 101_325 + i),
            1 => format!("({secs:010}.{frac:06}) can0 100#0102030405060708\n"),
            2 => format!("({secs:010}.{frac:06}) can1 7FF#DEAD\n"),
            _ => format!("({secs:010}.{frac:06}) can0 12345678#R\n"),
        };
        text.push_str(&line);
    }
    std::fs::write(path, &text).unwrap();
    text
}

#[test]
fn candump_to_mcap_and_back_keeps_every_frame_and_python_can_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("bus.log");
    let text = make_candump(&log);
    let mcap = dir.path().join("bus.mcap");
    ok(&gateway(&["convert"], &[&log, &mcap]));
    let f = McapFile::open(&mcap).unwrap();
    let topics: Vec<String> = f.channels().values().map(|c| c.topic.clone()).collect();
    for t in [
        "/can_raw/can0",
        "/can_raw/can1",
        "/can/can0/HullPressure",
        "/can/can0/Attitude",
    ] {
        assert!(topics.contains(&t.to_string()), "{t} not in {topics:?}");
    }
    let hull: Vec<logbook::Message> = f
        .messages(&ReadOptions {
            topics: Some(["/can/can0/HullPressure".to_string()].into()),
            ..Default::default()
        })
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(hull.len(), 50);
    let json: serde_json::Value = serde_json::from_slice(&hull[0].data).unwrap();
    assert_eq!(json["name"], "HullPressure");
    assert_eq!(
        hull[0].channel.schema.as_ref().unwrap().name,
        "dbc.HullPressure"
    );
    let att: Vec<String> = f.attachments().unwrap().into_iter().map(|a| a.0).collect();
    assert!(att.contains(&"can/can0/salvage.dbc".to_string()), "{att:?}");

    let back = dir.path().join("back.log");
    ok(&gateway(&["convert"], &[&mcap, &back]));
    assert_eq!(std::fs::read_to_string(&back).unwrap(), text);

    let got = py(
        r#"
import sys, can
n = 0
for m in can.CanutilsLogReader(sys.argv[1]):
    if n == 1:
        print("%.6f %x %s %s" % (m.timestamp, m.arbitration_id, m.data.hex(), m.channel))
    n += 1
print(n)
"#,
        &back,
    );
    let lines: Vec<&str> = got.lines().collect();
    assert_eq!(
        lines[0],
        format!("{:.6} 100 0102030405060708 can0", 1_765_000_000.01)
    );
    assert_eq!(lines[1], "200");

    // info names the ids through the attached DBC, with their periods.
    let out = ok(&gateway(&["info"], &[&mcap]));
    assert!(out.contains("can0 110 HullPressure"), "{out}");
    assert!(out.contains("40.00 ms"), "{out}");
    assert!(out.contains("can/can0/salvage.dbc"), "{out}");
}

#[test]
fn mcap_to_mcap_by_time_range_and_topics() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("trial.tlog");
    make_tlog(&tlog);
    let mcap = dir.path().join("trial.mcap");
    ok(&gateway(&["convert"], &[&tlog, &mcap]));
    let cut = dir.path().join("cut.mcap");
    ok(&gateway(
        &[
            "convert",
            "--start",
            "1s",
            "--end",
            "2s",
            "--topics",
            "^/mavlink/",
            "--exclude",
            "HEARTBEAT",
        ],
        &[&mcap, &cut],
    ));
    let r = Recording::open(&[cut]).unwrap();
    let msgs: Vec<logbook::Message> = r
        .messages(&ReadOptions::default())
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let t0 = T0_US * 1000;
    assert_eq!(msgs.len(), 50);
    assert!(msgs.iter().all(|m| m.channel.topic == "/mavlink/ATTITUDE"));
    assert!(
        msgs.iter()
            .all(|m| m.log_time >= t0 + 1_000_000_000 && m.log_time < t0 + 2_000_000_000)
    );
    // Attachments and metadata come along.
    assert!(!r.files()[0].attachments().unwrap().is_empty());
}

#[test]
fn the_field_log_converts_and_is_described() {
    let Some(field) = test_support::field_log("the_field_log_converts_and_is_described") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("field.mcap");
    ok(&gateway(&["convert"], &[&field, &mcap]));
    let back = dir.path().join("back.tlog");
    ok(&gateway(&["convert"], &[&mcap, &back]));
    let (orig, _) = protocols::mavlink::tlog::read_all(&std::fs::read(&field).unwrap());
    let (again, counts) = protocols::mavlink::tlog::read_all(&std::fs::read(&back).unwrap());
    assert_eq!(counts.skipped_bytes, 0);
    assert_eq!(orig.len(), again.len());
    assert!(orig == again, "frames or timestamps differ");
    let out = ok(&gateway(&["info"], &[&field]));
    assert!(out.contains(&format!("messages   {}", orig.len())), "{out}");
    assert!(out.contains("duration   26"), "{out}");
    assert!(out.contains("ATTITUDE"), "{out}");
    let out = ok(&gateway(&["info"], &[&mcap]));
    assert!(out.contains("/mavlink/ATTITUDE"), "{out}");
}

#[test]
fn bad_input_is_refused_by_name_with_status_2_and_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.tlog");
    std::fs::write(&junk, "these are my notes, not a log\n").unwrap();
    let out_path = dir.path().join("out.mcap");
    let err = refused(&gateway(&["info"], &[&junk]));
    assert!(
        err.contains("junk.tlog") && err.contains("not a log"),
        "{err}"
    );
    let err = refused(&gateway(&["convert"], &[&junk, &out_path]));
    assert!(err.contains("junk.tlog"), "{err}");
    assert!(!out_path.exists());

    let tlog = dir.path().join("trial.tlog");
    make_tlog(&tlog);
    let mcap = dir.path().join("trial.mcap");
    ok(&gateway(&["convert"], &[&tlog, &mcap]));
    // A topic filter that matches nothing: named, and no output (not even a partial one).
    let err = refused(&gateway(
        &["convert", "--topics", "^/nothing"],
        &[&mcap, &out_path],
    ));
    assert!(err.contains("--topics \"^/nothing\""), "{err}");
    assert!(!out_path.exists());
    assert!(!dir.path().join("out.mcap.partial").exists());
    // A regex that does not parse.
    let err = refused(&gateway(&["convert", "--topics", "("], &[&mcap, &out_path]));
    assert!(err.contains("--topics"), "{err}");
    // An output that exists is not overwritten.
    let err = refused(&gateway(&["convert"], &[&tlog, &mcap]));
    assert!(err.contains("exists already"), "{err}");
    // A conversion that does not exist.
    let err = refused(&gateway(&["convert"], &[&tlog, &dir.path().join("x.log")]));
    assert!(err.contains("cannot convert tlog to candump"), "{err}");
    // An output that cannot be written.
    let err = refused(&gateway(
        &["convert"],
        &[&tlog, &dir.path().join("no/such/dir/x.mcap")],
    ));
    assert!(err.contains("no/such/dir"), "{err}");
}
