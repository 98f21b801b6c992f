//! The gateway against independent peers (tests/python/gateway_interop.py): pymavlink writes
//! into the gateway's serial input and an eclipse-zenoh subscriber receives every frame, in
//! order; the reference mcap reader reads the log; python-can traffic on the virtual bus
//! appears decoded (as cantools decodes it) on Zenoh.

use crate::support;

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use support::*;

fn script() -> std::path::PathBuf {
    workspace().join("tests/python/gateway_interop.py")
}

fn run_py(args: &[&str]) -> Value {
    let out = Command::new(python())
        .arg(script())
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "gateway_interop.py {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(text.lines().last().expect("a line of output")).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn pymavlink_into_the_pty_reaches_a_python_zenoh_subscriber_in_order_and_the_mcap_reader() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let link = dir.path().join("radio");
    let logs = dir.path().join("logs");
    // The gateway reads pty A's far end. pymavlink writes pty B's far end; the test copies
    // what comes out of B's master into A's master (a null-modem cable between two ports).
    // Telemetry with congestion control `block`: every frame is held to reach the subscriber.
    // Under the default `drop` a subscriber slowed by a loaded machine loses samples by design
    // (seen: 378 of 400 at the subscriber while the gateway's MCAP held all 400).
    let pty_a = transport::Pty::open_linked(&link).unwrap();
    let gw_cfg = format!(
        r#"
name = "py"
[[input.mavlink_serial]]
name = "radio"
path = "{}"
baud = 115200
[output.mcap]
dir = "{}"
flush_ms = 200
[output.zenoh]
telemetry = "block"
[zenoh]
mode = "peer"
listen.endpoints = ["tcp/127.0.0.1:{port}"]
"#,
        link.display(),
        logs.display()
    );
    let py_link = dir.path().join("pymavlink");
    let pty_b = transport::Pty::open_linked(&py_link).unwrap();
    let forward = tokio::spawn(async move {
        let (mut rb, _wb) = tokio::io::split(pty_b);
        let (_ra, mut wa) = tokio::io::split(pty_a);
        let _ = tokio::io::copy(&mut rb, &mut wa).await;
    });
    let gw = Gateway::start(&gw_cfg);

    let count = 400;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut sub = Command::new(python())
        .arg(script())
        .args(["subscribe", &endpoint, "py", &count.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(sub.stdout.take().unwrap()).lines();
    let ready: Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    assert_eq!(ready["event"], "ready");

    let sent = run_py(&["send", py_link.to_str().unwrap(), &count.to_string()]);
    let sent: Vec<String> = sent["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_owned())
        .collect();
    assert_eq!(sent.len(), count);

    let done: Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    assert!(sub.wait().unwrap().success());
    let got: Vec<&str> = done["raw"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(got, sent, "every frame, in order, nothing else");
    let json = done["json"].as_array().unwrap();
    assert_eq!(json.len(), count);
    for (i, m) in json.iter().enumerate() {
        assert_eq!(m["header"]["system_id"], 42);
        assert_eq!(m["header"]["sequence"], i % 256);
        let want = if i % 2 == 0 {
            "HEARTBEAT"
        } else {
            "SYS_STATUS"
        };
        assert_eq!(m["message"]["type"], want);
    }
    assert_eq!(json[2]["message"]["custom_mode"], 2);
    assert_eq!(json[3]["message"]["voltage_battery"], 12003);
    assert!(
        done["encodings"]
            .as_array()
            .unwrap()
            .iter()
            .all(|e| e == "application/octet-stream;mavlink")
    );
    gw.stop().await;
    forward.abort();

    let files = mcap_files(&logs);
    assert_eq!(files.len(), 1);
    let read = run_py(&["mcap", files[0].to_str().unwrap()]);
    let raw: Vec<&str> = read["raw"]["/mavlink_raw/radio"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(raw, sent);
    assert_eq!(read["topics"]["/mavlink/HEARTBEAT"], count / 2);
    assert_eq!(read["topics"]["/mavlink/SYS_STATUS"], count / 2);
    assert_eq!(
        read["schemas"]["/mavlink/HEARTBEAT"],
        serde_json::json!(["mavlink.HEARTBEAT", "jsonschema"])
    );
    let att: Vec<&str> = read["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(att.contains(&"mavlink/salvage.xml"), "{att:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn python_can_frames_on_the_virtual_bus_appear_decoded_on_zenoh() {
    let hub = transport::VirtualBus::start("127.0.0.1:0").await.unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (decoded, _s1) = collect(&session, "can/can0/*");
    let (raw, _s2) = collect(&session, "can_raw/can0");
    let gw = Gateway::start(&format!(
        r#"
name = "can"
[[input.can]]
name = "can0"
address = "{}"
[zenoh]
mode = "peer"
connect.endpoints = ["tcp/127.0.0.1:{port}"]
"#,
        hub.address("can0")
    ));
    wait_alive(&session, "can").await;
    // The gateway has joined the bus once its member shows in the hub.
    wait_until(30, "the gateway on the bus", || {
        !hub.member_stats().is_empty()
    })
    .await;
    let dbc = workspace().join("protocols/can/salvage.dbc");
    let addr = hub.addr();
    let sent = run_py(&[
        "can",
        &addr.ip().to_string(),
        &addr.port().to_string(),
        "can0",
        dbc.to_str().unwrap(),
    ]);
    let sent = sent["frames"].as_array().unwrap().clone();
    assert!(sent.len() >= 3, "{sent:?}");
    wait_until(30, "every frame decoded", || decoded.len() >= sent.len()).await;
    wait_until(30, "every raw frame", || raw.len() >= sent.len()).await;
    let got = decoded.samples();
    assert_eq!(got.len(), sent.len());
    for (s, want) in got.iter().zip(&sent) {
        let name = want["name"].as_str().unwrap();
        assert_eq!(s.key_expr().as_str(), format!("can/can0/{name}"));
        let v: Value = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
        assert_eq!(v["id"], want["id"]);
        for (sig, x) in want["signals"].as_object().unwrap() {
            let a = v["signals"][sig]
                .as_f64()
                .unwrap_or_else(|| panic!("{name}.{sig} in {v}"));
            let b = x.as_f64().unwrap();
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                "{name}.{sig}: ours {a}, cantools {b}"
            );
        }
    }
    gw.stop().await;
}
