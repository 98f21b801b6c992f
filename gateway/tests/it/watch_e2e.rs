//! `gateway watch` end to end: a gateway (in this process) reads a pty on which the test plays
//! the board (HEARTBEAT, SALVAGE_TELEMETRY with known values and an alarm, a STATUSTEXT), and
//! publishes to a Zenoh peer of the test's own on a loopback port; the real `gateway watch
//! --once` binary connects to that peer as a client and prints the table, in which the test
//! finds the values, the alarm, the text and the link up. Also: with nobody there, `--once`
//! exits 1 saying no gateway was seen.
//!
//! The test lives in the gateway crate because only here Cargo builds the binary for it
//! (`CARGO_BIN_EXE_gateway`).

use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{Header, RawFrame, Version};
use std::path::Path;
use std::process::Output;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use zenoh::Wait;

const BIN: &str = env!("CARGO_BIN_EXE_gateway");

use crate::listening_session;
use test_support::free_port;

fn frame(seq: u8, m: &salvage::MavMessage) -> RawFrame {
    dialect::encode(
        Version::V2,
        Header {
            seq,
            sysid: 1,
            compid: 1,
        },
        m,
    )
    .unwrap()
}

/// One burst of the board's traffic: the text first and the telemetry last, so a watch that
/// has the telemetry of a burst has the rest of it.
fn burst(seq: &mut u8) -> Vec<u8> {
    let mut text = [0u8; 50];
    let t = b"watch e2e: ascent too fast";
    text[..t.len()].copy_from_slice(t);
    let messages = [
        salvage::MavMessage::STATUSTEXT(salvage::STATUSTEXT_DATA {
            severity: salvage::MavSeverity::MAV_SEVERITY_WARNING,
            text: text.into(),
            id: 0,
            chunk_seq: 0,
        }),
        salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA {
            mavtype: salvage::MavType::MAV_TYPE_SUBMARINE,
            system_status: salvage::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
            ..Default::default()
        }),
        salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
            time_boot_ms: 1000,
            depth: 23.5,
            depth_rate: -0.125,
            target_depth: 5.0,
            pitch: 5f32.to_radians(),
            pitch_rate: 0.0,
            gas_volume: 1.25,
            fill_valve: 0.5,
            dump_valve: 0.0,
            sliding: 0.0,
            alarms: salvage::SalvageAlarm::SALVAGE_ALARM_ASCENT_FAST,
            phase: salvage::SalvagePhase::SALVAGE_PHASE_ASCEND,
        }),
    ];
    let mut out = Vec::new();
    for m in &messages {
        *seq = seq.wrapping_add(1);
        out.extend_from_slice(frame(*seq, m).as_bytes());
    }
    out
}

/// The row of `table` whose first cell is `label`, split into cells.
fn row<'t>(table: &'t str, label: &str) -> Vec<&'t str> {
    let line = table
        .lines()
        .find(|l| l.trim_start().starts_with(label))
        .unwrap_or_else(|| panic!("no row {label:?} in\n{table}"));
    line.trim_start()[label.len()..]
        .split_whitespace()
        .collect()
}

fn watch(args: &[&str]) -> Output {
    std::process::Command::new(BIN)
        .arg("watch")
        .args(args)
        .output()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn watch_once_shows_the_boards_values_alarm_text_and_the_link_up() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let statuses: Arc<Mutex<Vec<serde_json::Value>>> = Arc::default();
    let s2 = statuses.clone();
    let _sub = session
        .declare_subscriber("gateway/watched/status")
        .callback(move |s| {
            if let Ok(v) = serde_json::from_slice(&s.payload().to_bytes()) {
                s2.lock().unwrap().push(v);
            }
        })
        .wait()
        .unwrap();
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let board = tokio::spawn(async move {
        let mut seq = 0u8;
        loop {
            let _ = pty.write_all(&burst(&mut seq)).await;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    let tail = test_support::gateway_zenoh_tail(200, port);
    let toml = format!(
        r#"
name = "watched"
[[input.mavlink_serial]]
name = "radio"
path = "{}"
baud = 115200
{tail}"#,
        link.display()
    );
    let cfg = gateway::config::Config::parse(&toml, Path::new("watch.toml")).unwrap();
    let (stop, rx) = tokio::sync::watch::channel(false);
    let gw = tokio::spawn(gateway::run::run(cfg, toml.clone(), gateway::Cancel(rx)));

    // The gateway reads the board: its status says the link is up.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        let up = statuses
            .lock()
            .unwrap()
            .last()
            .is_some_and(|s| s["links"]["radio"]["up"] == true);
        if up {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the gateway's link never came up: {:?}",
            statuses.lock().unwrap().last()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = tokio::task::spawn_blocking(move || {
        watch(&["--once", "--wait-ms", "20000", "--connect", &endpoint])
    })
    .await
    .unwrap();
    let table = String::from_utf8(out.stdout).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {err}\n{table}", out.status);
    assert!(!table.contains('\x1b'), "no terminal codes with --once");

    let mut lines = table.lines().skip_while(|l| *l != "BOARDS");
    assert_eq!(
        lines.nth(1).map(str::trim),
        Some("1/1"),
        "one board, 1/1: {table}"
    );
    assert_eq!(row(&table, "depth m"), ["23.50"], "{table}");
    assert_eq!(row(&table, "ascent speed m/s"), ["+0.125"], "{table}");
    assert_eq!(row(&table, "pitch deg"), ["+5.0"], "{table}");
    assert_eq!(row(&table, "phase"), ["ASCEND"], "{table}");
    assert_eq!(row(&table, "alarms"), ["ASCENT_FAST"], "{table}");
    assert_eq!(
        row(&table, "board 1/1"),
        ["SALVAGE_ALARM_ASCENT_FAST"],
        "the alarm in the alarm list: {table}"
    );
    assert_eq!(row(&table, "heartbeat")[0], "ACTIVE", "{table}");
    let text = table
        .lines()
        .find(|l| l.contains("watch e2e: ascent too fast"))
        .unwrap_or_else(|| panic!("no STATUSTEXT in\n{table}"));
    assert!(text.contains("WARNING"), "{text}");
    assert!(table.contains("watched  alive"), "{table}");
    let radio = row(&table, "radio");
    assert_eq!(radio[..2], ["mavlink_serial", "up"], "{table}");

    let _ = stop.send(true);
    tokio::time::timeout(Duration::from_secs(30), gw)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    board.abort();
}

#[tokio::test(flavor = "multi_thread")]
async fn watch_once_with_no_gateway_exits_1_saying_so() {
    // Nobody listening: the client cannot connect.
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let e = endpoint.clone();
    let out = tokio::task::spawn_blocking(move || {
        watch(&["--once", "--wait-ms", "1000", "--connect", &e])
    })
    .await
    .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("no gateway seen on {endpoint}")),
        "{err}"
    );
    assert!(out.stdout.is_empty());

    // A Zenoh peer there, but no gateway behind it.
    let _session = listening_session(port).await;
    let e = endpoint.clone();
    let out = tokio::task::spawn_blocking(move || {
        watch(&[
            "--once",
            "--wait-ms",
            "1000",
            "--mode",
            "peer",
            "--connect",
            &e,
        ])
    })
    .await
    .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("no gateway seen on {endpoint} within 1000 ms")),
        "{err}"
    );

    // The same through a gateway's configuration file: its [zenoh] endpoints and mode are
    // used (its listen endpoint, the port taken by the peer above, is not), and its prefix.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("gateway.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"surface\"\n[output.zenoh]\nprefix = \"boat/\"\n\
             [zenoh]\nmode = \"peer\"\nconnect.endpoints = [\"{endpoint}\"]\n\
             listen.endpoints = [\"{endpoint}\"]\n"
        ),
    )
    .unwrap();
    let f = file.clone();
    let out = tokio::task::spawn_blocking(move || {
        watch(&[
            "--once",
            "--wait-ms",
            "1000",
            "--config",
            f.to_str().unwrap(),
        ])
    })
    .await
    .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "no gateway seen on {endpoint} within 1000 ms (no status on boat/gateway/*/status"
        )),
        "{err}"
    );

    // A bad prefix is refused before anything opens.
    let out = watch(&["--once", "--prefix", "boat", "--connect", &endpoint]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--prefix \"boat\""), "{err}");
}
