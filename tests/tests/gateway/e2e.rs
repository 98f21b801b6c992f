//! End-to-end tests of the gateway over real transports: a pty as its serial input, a Zenoh
//! peer of the test's own on loopback, the MCAP files it writes.

use crate::support;

use protocols::mavlink::{Header, RawFrame, Version, dialect, tlog};
use std::time::Duration;
use support::*;
use tokio::io::AsyncWriteExt;

/// A gateway with its radio on `pty`, logging to `logs`, a Zenoh peer of `port`; `extra` is
/// TOML appended at the top level.
fn config(
    name: &str,
    pty: &std::path::Path,
    port: u16,
    logs: &std::path::Path,
    extra: &str,
) -> String {
    let tail = test_support::gateway_zenoh_tail(200, port);
    format!(
        r#"
name = "{name}"
{extra}
[[input.mavlink_serial]]
name = "radio"
path = "{}"
baud = 115200
[output.mcap]
dir = "{}"
flush_ms = 200
{tail}"#,
        pty.display(),
        logs.display()
    )
}

fn raw_frames_of(c: &Collected) -> Vec<Vec<u8>> {
    c.samples()
        .iter()
        .map(|s| s.payload().to_bytes().into_owned())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn field_log_at_ten_times_its_pace_arrives_frame_for_frame_on_zenoh_and_in_mcap() {
    let Some(path) = field_log("field_log_at_ten_times_its_pace") else {
        return;
    };
    let bytes = std::fs::read(path).unwrap();
    let (records, counts) = tlog::read_all(&bytes);
    assert_eq!(counts.skipped_bytes, 0);
    assert_eq!(records.len(), 35_916, "the field log's frames");
    // QGroundControl recorded four frames whose checksum is wrong: the gateway must count and
    // skip them and deliver every other frame.
    let written = records.clone();
    let records: Vec<_> = written
        .iter()
        .filter(|(_, f)| protocols::mavlink::FrameRef::parse(f.as_bytes()).is_ok())
        .cloned()
        .collect();
    assert_eq!(
        written.len() - records.len(),
        4,
        "frames with a bad checksum in the field log"
    );
    let decodable = records
        .iter()
        .filter(|(_, f)| gateway::mavjson::decode(f.as_frame()).is_ok())
        .count();

    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _s1) = collect(&session, "mavlink_raw/out");
    let (json, _s2) = collect(&session, "mavlink/out");
    let (hb, _s3) = collect(&session, "mavlink/1/1/HEARTBEAT");
    let mut pty = transport::Pty::open_linked(dir.path().join("radio")).unwrap();
    let logs = dir.path().join("logs");
    let gw = Gateway::start(&config(
        "field",
        &dir.path().join("radio"),
        port,
        &logs,
        // Every frame is wanted: the telemetry's puts wait for room rather than drop.
        "[output.zenoh]\ntelemetry = \"block\"",
    ));
    wait_alive(&session, "field").await;

    // Replay at ten times the recorded pace.
    let t0 = written[0].0;
    let start = tokio::time::Instant::now();
    let mut i = 0;
    while i < written.len() {
        let due = Duration::from_micros((written[i].0 - t0) / 10);
        tokio::time::sleep_until(start + due).await;
        let mut chunk = Vec::new();
        let now = start.elapsed();
        while i < written.len() && Duration::from_micros((written[i].0 - t0) / 10) <= now {
            chunk.extend_from_slice(written[i].1.as_bytes());
            i += 1;
        }
        pty.write_all(&chunk).await.unwrap();
    }
    let (status, _s4) = collect(&session, "gateway/field/status");
    let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
    while raw.len() < records.len() {
        assert!(
            tokio::time::Instant::now() < deadline,
            "{} of {} raw frames on mavlink_raw/out; status {:?}",
            raw.len(),
            records.len(),
            last_status(&status)
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    wait_until(60, "every decoded message on mavlink/out", || {
        json.len() >= decodable
    })
    .await;
    wait_until(30, "the four bad checksums counted", || {
        last_status(&status).is_some_and(|s| s["links"]["radio"]["bad_crc"] == 4)
    })
    .await;
    let got = raw_frames_of(&raw);
    assert_eq!(got.len(), records.len());
    for (k, (g, (_, want))) in got.iter().zip(&records).enumerate() {
        assert_eq!(g.as_slice(), want.as_bytes(), "raw frame {k}");
    }
    for s in raw.samples().iter().take(3) {
        assert_eq!(s.encoding().to_string(), "application/octet-stream;mavlink");
        assert!(s.timestamp().is_some());
        assert!(s.attachment().is_some());
    }
    assert_eq!(json.len(), decodable);
    let first: serde_json::Value =
        serde_json::from_slice(&json.samples()[0].payload().to_bytes()).unwrap();
    assert!(first["header"]["system_id"].is_u64(), "{first}");
    assert!(first["message"]["type"].is_string(), "{first}");
    let heartbeats = records
        .iter()
        .filter(|(_, f)| {
            let h = f.as_frame().header();
            f.as_frame().msgid() == 0 && h.sysid == 1 && h.compid == 1
        })
        .count();
    assert!(heartbeats > 0);
    assert_eq!(hb.len(), heartbeats);
    gw.stop().await;

    // The log: every raw frame with its receive time, every decoded message on a JSON channel
    // with the generated schema, the dialect stored in the file.
    let files = mcap_files(&logs);
    assert_eq!(files.len(), 1, "{files:?}");
    let log = logbook::LogFile::open(&files[0]).unwrap();
    let msgs = log.messages().unwrap();
    let logged_raw: Vec<&[u8]> = msgs
        .iter()
        .filter(|m| m.topic == "/mavlink_raw/radio")
        .map(|m| m.data.as_slice())
        .collect();
    assert_eq!(logged_raw.len(), records.len());
    for (k, (g, (_, want))) in logged_raw.iter().zip(&records).enumerate() {
        assert_eq!(*g, want.as_bytes(), "logged raw frame {k}");
    }
    let decoded = msgs
        .iter()
        .filter(|m| m.topic.starts_with("/mavlink/"))
        .count();
    assert_eq!(decoded, decodable);
    let schemas = log.schemas().unwrap();
    let att = &schemas["/mavlink/ATTITUDE"];
    assert_eq!(
        (att.name.as_str(), att.encoding.as_str()),
        ("mavlink.ATTITUDE", "jsonschema")
    );
    let schema: serde_json::Value = serde_json::from_slice(&att.data).unwrap();
    assert_eq!(
        schema["properties"]["message"]["properties"]["roll"]["type"],
        serde_json::json!(["number", "null"])
    );
    let names: Vec<String> = log.attachments().into_iter().map(|a| a.0).collect();
    for want in [
        "mavlink/salvage.xml",
        "mavlink/common.xml",
        "mavlink/ardupilotmega.xml",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} in {names:?}");
    }
    assert!(msgs.iter().any(|m| m.topic == "/gateway/status"));
}

fn heartbeat(seq: u8) -> RawFrame {
    let m = dialect::common::MavMessage::HEARTBEAT(dialect::common::HEARTBEAT_DATA {
        custom_mode: u32::from(seq),
        mavtype: dialect::common::MavType::MAV_TYPE_SUBMARINE,
        autopilot: dialect::common::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: dialect::common::MavModeFlag::empty(),
        system_status: dialect::common::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    dialect::encode(
        Version::V2,
        Header {
            seq,
            sysid: 7,
            compid: 1,
        },
        &m,
    )
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_unplugged_and_replugged_pty_resumes_and_corrupt_bytes_are_counted_and_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _s1) = collect(&session, "mavlink_raw/out");
    let (status, _s2) = collect(&session, "gateway/replug/status");
    let link = dir.path().join("radio");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let gw = Gateway::start(&config("replug", &link, port, &dir.path().join("logs"), ""));
    wait_alive(&session, "replug").await;

    // Frames with garbage between them and one frame with a broken checksum.
    let mut bytes = Vec::new();
    let mut expected = Vec::new();
    for seq in 0..50u8 {
        let f = heartbeat(seq);
        if seq == 20 {
            let mut bad = f.as_bytes().to_vec();
            let n = bad.len();
            bad[n - 1] ^= 0xff;
            bytes.extend(bad);
        } else {
            bytes.extend_from_slice(f.as_bytes());
            expected.push(f.as_bytes().to_vec());
        }
        bytes.extend([0x00, 0x13, 0x37]);
    }
    pty.write_all(&bytes).await.unwrap();
    wait_until(30, "the intact frames", || raw.len() >= expected.len()).await;
    assert_eq!(raw_frames_of(&raw), expected);
    wait_until(30, "the status to count the damage", || {
        last_status(&status).is_some_and(|s| {
            let l = &s["links"]["radio"];
            l["bad_crc"] == 1
                && l["garbage_bytes"].as_u64().unwrap_or(0) >= 3 * 49
                && l["sources"]["7/1"]["seq_lost"] == 1
        })
    })
    .await;

    // Unplug: the port goes away; the gateway keeps running and says the link is down.
    drop(pty);
    wait_until(30, "the link reported closed", || {
        last_status(&status).is_some_and(|s| s["links"]["radio"]["open"] == false)
    })
    .await;
    // Replug under the same name: the gateway reopens it with backoff.
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    wait_until(30, "the link reopened", || {
        last_status(&status).is_some_and(|s| {
            s["links"]["radio"]["open"] == true
                && s["links"]["radio"]["opens"].as_u64().unwrap_or(0) >= 2
        })
    })
    .await;
    let before = raw.len();
    let mut more = Vec::new();
    let mut bytes = Vec::new();
    for seq in 50..100u8 {
        let f = heartbeat(seq);
        bytes.extend_from_slice(f.as_bytes());
        more.push(f.as_bytes().to_vec());
    }
    pty.write_all(&bytes).await.unwrap();
    wait_until(30, "the frames after replugging", || {
        raw.len() >= before + more.len()
    })
    .await;
    assert_eq!(raw_frames_of(&raw)[before..].to_vec(), more);
    gw.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_disk_below_the_free_space_floor_is_reported_while_publishing_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _s1) = collect(&session, "mavlink_raw/out");
    let (status, _s2) = collect(&session, "gateway/full/status");
    let link = dir.path().join("radio");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let logs = dir.path().join("logs");
    // A floor no disk meets: the recorder must refuse to write and say why.
    let cfg = config("full", &link, port, &logs, "")
        .replace("flush_ms = 200", "flush_ms = 200\nmin_free_mb = 1000000000");
    let gw = Gateway::start(&cfg);
    wait_alive(&session, "full").await;
    let mut bytes = Vec::new();
    for seq in 0..20u8 {
        bytes.extend_from_slice(heartbeat(seq).as_bytes());
    }
    pty.write_all(&bytes).await.unwrap();
    wait_until(30, "the frames on Zenoh", || raw.len() >= 20).await;
    wait_until(30, "the disk-full error in the status", || {
        last_status(&status).is_some_and(|s| {
            let r = &s["recorder"];
            r["writing"] == false
                && r["error"]
                    .as_str()
                    .is_some_and(|e| e.starts_with("disk full"))
                && r["unwritten"].as_u64().unwrap_or(0) >= 20
        })
    })
    .await;
    assert!(mcap_files(&logs).is_empty());
    gw.stop().await;
}
