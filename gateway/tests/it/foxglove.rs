//! The Foxglove output, seen by a client written here against the protocol's spec
//! (`foxglove/ws-protocol`, the `foxglove.sdk.v1` subprotocol), not by the SDK that serves it:
//! a live gateway's channels are advertised with their schemas and their messages decode; a
//! replay's channels too, with the app's timeline (time range, clock) and its playback
//! controls driving the replay; a non-loopback address is refused.

use futures_util::{SinkExt, StreamExt};
use logbook::JsonLog;
use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{Header, Version};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
use test_support::free_port;
use tokio::io::AsyncWriteExt;
use tokio_tungstenite::tungstenite::Message as Ws;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

const BIN: &str = env!("CARGO_BIN_EXE_gateway");
const T0: u64 = 1_765_000_000_000_000_000;
const MS: u64 = 1_000_000;

/// What the server sent, decoded by the spec.
#[derive(Debug)]
enum Got {
    /// A JSON message (`serverInfo`, `advertise`, `status`, ...).
    Json(Value),
    /// Message data: subscription id, log time, payload.
    Data(u32, u64, Vec<u8>),
    /// The server's clock.
    Time(u64),
    /// Playback state: status (0 playing, 1 paused, 3 ended), time, speed, request id.
    Playback(u8, u64, f32, Option<String>),
}

struct Client {
    ws: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
}

impl Client {
    /// Connects (retrying while the server starts) and returns the `serverInfo`.
    async fn connect(port: u16) -> (Client, Value) {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
        let ws = loop {
            let mut req = format!("ws://127.0.0.1:{port}/")
                .into_client_request()
                .unwrap();
            req.headers_mut()
                .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
            match tokio_tungstenite::connect_async(req).await {
                Ok((ws, resp)) => {
                    assert_eq!(
                        resp.headers()
                            .get("sec-websocket-protocol")
                            .map(|v| v.to_str().unwrap()),
                        Some("foxglove.sdk.v1")
                    );
                    break ws;
                }
                Err(e) if tokio::time::Instant::now() < deadline => {
                    let _ = e;
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                Err(e) => panic!("no Foxglove server on {port} within 30 s: {e}"),
            }
        };
        let mut c = Client { ws };
        match c.next().await {
            Got::Json(v) if v["op"] == "serverInfo" => (c, v),
            other => panic!("the first message is not serverInfo: {other:?}"),
        }
    }

    async fn next(&mut self) -> Got {
        loop {
            let m = tokio::time::timeout(Duration::from_secs(30), self.ws.next())
                .await
                .expect("a message within 30 s")
                .expect("the connection open")
                .expect("a good frame");
            match m {
                Ws::Text(t) => return Got::Json(serde_json::from_str(&t).unwrap()),
                Ws::Binary(b) => return decode(&b),
                _ => continue,
            }
        }
    }

    async fn send_json(&mut self, v: Value) {
        self.ws.send(Ws::Text(v.to_string().into())).await.unwrap();
    }

    /// Subscribes to each channel, with the channel's id as the subscription's.
    async fn subscribe(&mut self, channels: &[u64]) {
        let subs: Vec<Value> = channels
            .iter()
            .map(|c| json!({"id": c, "channelId": c}))
            .collect();
        self.send_json(json!({"op": "subscribe", "subscriptions": subs}))
            .await;
    }

    /// A playback control request (0 play, 1 pause).
    async fn playback(&mut self, command: u8, speed: f32, seek: Option<u64>, id: &str) {
        let mut b = vec![3u8, command];
        b.extend(speed.to_le_bytes());
        b.push(u8::from(seek.is_some()));
        b.extend(seek.unwrap_or(0).to_le_bytes());
        b.extend((id.len() as u32).to_le_bytes());
        b.extend(id.as_bytes());
        self.ws.send(Ws::Binary(b.into())).await.unwrap();
    }
}

fn decode(b: &[u8]) -> Got {
    let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().unwrap());
    let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().unwrap());
    match b[0] {
        1 => Got::Data(u32_at(1), u64_at(5), b[13..].to_vec()),
        2 => Got::Time(u64_at(1)),
        5 => {
            let n = u32_at(15) as usize;
            let id = String::from_utf8(b[19..19 + n].to_vec()).unwrap();
            Got::Playback(
                b[1],
                u64_at(2),
                f32::from_le_bytes(b[10..14].try_into().unwrap()),
                (!id.is_empty()).then_some(id),
            )
        }
        op => panic!("unknown binary opcode {op}"),
    }
}

/// The advertised channels by topic, gathered until `want` are all there.
async fn advertised(c: &mut Client, want: &[&str]) -> BTreeMap<String, Value> {
    let mut channels = BTreeMap::new();
    while !want.iter().all(|t| channels.contains_key(*t)) {
        if let Got::Json(v) = c.next().await
            && v["op"] == "advertise"
        {
            for ch in v["channels"].as_array().unwrap() {
                channels.insert(ch["topic"].as_str().unwrap().to_owned(), ch.clone());
            }
        }
    }
    channels
}

fn telemetry(seq: u8, depth: f32) -> Vec<u8> {
    dialect::encode(
        Version::V2,
        Header {
            seq,
            sysid: 1,
            compid: 1,
        },
        &salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
            time_boot_ms: 1000 + u32::from(seq),
            depth,
            ..Default::default()
        }),
    )
    .unwrap()
    .as_bytes()
    .to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_live_gateway_serves_its_recording_channels_with_schemas_and_messages_that_decode() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let board = tokio::spawn(async move {
        let mut seq = 0u8;
        loop {
            let _ = pty.write_all(&telemetry(seq, 23.5)).await;
            seq = seq.wrapping_add(1);
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let fox = free_port();
    let tail = test_support::gateway_zenoh_tail(200, free_port());
    let toml = format!(
        r#"
name = "fox"
[[input.mavlink_serial]]
name = "radio"
path = "{}"
baud = 115200
[output.foxglove]
listen = "127.0.0.1:{fox}"
{tail}"#,
        link.display()
    );
    let cfg = gateway::config::Config::parse(&toml, Path::new("fox.toml")).unwrap();
    let (stop, rx) = tokio::sync::watch::channel(false);
    let gw = tokio::spawn(gateway::run::run(cfg, toml.clone(), gateway::Cancel(rx)));

    let (mut c, info) = Client::connect(fox).await;
    assert_eq!(info["name"], "fox", "{info}");
    let topics = ["/mavlink/SALVAGE_TELEMETRY", "/mavlink_raw/radio"];
    let channels = advertised(&mut c, &topics).await;
    let json_ch = &channels[topics[0]];
    assert_eq!(json_ch["encoding"], "json", "{json_ch}");
    assert_eq!(json_ch["schemaEncoding"], "jsonschema", "{json_ch}");
    assert_eq!(
        json_ch["schemaName"], "mavlink.SALVAGE_TELEMETRY",
        "{json_ch}"
    );
    let schema: Value = serde_json::from_str(json_ch["schema"].as_str().unwrap()).unwrap();
    assert!(schema.to_string().contains("depth"), "{schema}");
    let raw_ch = &channels[topics[1]];
    assert_eq!(raw_ch["encoding"], "mavlink", "{raw_ch}");
    let ids: Vec<u64> = [json_ch, raw_ch]
        .iter()
        .map(|c| c["id"].as_u64().unwrap())
        .collect();
    c.subscribe(&ids).await;
    let (mut decoded, mut raw) = (None, None);
    while decoded.is_none() || raw.is_none() {
        if let Got::Data(sub, t, payload) = c.next().await {
            let age = gateway::clock::now_ns().abs_diff(t);
            assert!(age < 60_000_000_000, "log time {t} is the receive time");
            if u64::from(sub) == ids[0] {
                decoded = Some(serde_json::from_slice::<Value>(&payload).unwrap());
            } else if u64::from(sub) == ids[1] {
                raw = Some(payload);
            }
        }
    }
    let decoded = decoded.unwrap();
    assert_eq!(decoded["message"]["depth"], 23.5, "{decoded}");
    let raw = raw.unwrap();
    assert_eq!(raw[0], 0xFD, "a MAVLink 2 frame: {raw:02x?}");
    stop.send(true).unwrap();
    tokio::time::timeout(Duration::from_secs(20), gw)
        .await
        .expect("the gateway stops")
        .unwrap()
        .unwrap();
    board.abort();
}

/// 40 messages 100 ms apart on a JSON channel with a schema and a raw channel.
fn make_recording(path: &Path) -> Vec<(u64, Vec<u8>)> {
    let mut log = JsonLog::create(path).unwrap();
    let depth = log
        .channel_with_schema(
            "/can/can0/Depth",
            "can.Depth",
            br#"{"type":"object","properties":{"depth_m":{"type":"number"}}}"#,
        )
        .unwrap();
    let raw = log
        .raw_channel("/can_raw/can0", "candump", BTreeMap::new())
        .unwrap();
    let mut out = Vec::new();
    for i in 0..40u64 {
        let t = T0 + i * 100 * MS;
        let data = if i % 2 == 0 {
            log.write_bytes(depth, t, t, format!(r#"{{"depth_m":{i}}}"#).as_bytes())
                .unwrap();
            format!(r#"{{"depth_m":{i}}}"#)
        } else {
            let line = format!("110#{i:08X}");
            log.write_bytes(raw, t, t, line.as_bytes()).unwrap();
            line
        };
        out.push((t, data.into_bytes()));
    }
    log.finish().unwrap();
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replay_to_foxglove_plays_on_the_apps_controls_every_message_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("trial.mcap");
    let recorded = make_recording(&rec);
    let port = free_port();
    let mut child = Command::new(BIN)
        .args(["replay", rec.to_str().unwrap(), "--paused", "--to"])
        .arg(format!("foxglove:127.0.0.1:{port}"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (mut c, info) = Client::connect(port).await;
    let caps: Vec<&str> = info["capabilities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(caps.contains(&"playbackControl"), "{info}");
    assert!(caps.contains(&"time"), "{info}");
    assert_eq!(info["dataStartTime"]["sec"], T0 / 1_000_000_000, "{info}");

    // Every channel of the recording is advertised at once, before anything plays: the app
    // subscribes to them all, then says play (from the start, at 10x). The server handles a
    // client's messages in order, so the subscriptions hold before the first message goes.
    let topics = ["/can/can0/Depth", "/can_raw/can0"];
    let channels = advertised(&mut c, &topics).await;
    assert_eq!(channels.len(), 2, "{channels:?}");
    let depth = &channels[topics[0]];
    assert_eq!(depth["schemaName"], "can.Depth", "{depth}");
    assert_eq!(depth["schemaEncoding"], "jsonschema", "{depth}");
    assert!(
        depth["schema"].as_str().unwrap().contains("depth_m"),
        "{depth}"
    );
    assert_eq!(channels[topics[1]]["encoding"], "candump");
    let ids: Vec<u64> = channels
        .values()
        .map(|c| c["id"].as_u64().unwrap())
        .collect();
    c.subscribe(&ids).await;
    c.playback(0, 10.0, Some(T0), "play-1").await;
    let mut answered = None;
    let mut got: Vec<(u64, Vec<u8>)> = Vec::new();
    let mut times = 0;
    // The server's control messages (playback states) and message data travel apart: the
    // state saying the end may come before the last message does.
    let mut ended = false;
    while got.len() < recorded.len() {
        match c.next().await {
            Got::Data(_, t, payload) => got.push((t, payload)),
            Got::Time(t) => {
                assert!((T0..=T0 + 4000 * MS).contains(&t), "clock {t}");
                times += 1;
            }
            Got::Playback(status, _, speed, Some(id)) if id == "play-1" => {
                answered = Some((status, speed));
            }
            Got::Playback(3, ..) => ended = true,
            _ => {}
        }
    }
    assert_eq!(
        answered,
        Some((0, 10.0)),
        "the app's request answered, playing at 10x"
    );
    assert!(times > 0, "the app's clock follows the replay");
    // Every message, in order, with its recorded time and bytes.
    assert_eq!(got, recorded);

    // The end: the app is told, and the replay waits for its controls; a seek back and a
    // pause are answered with the state there.
    while !ended {
        ended = matches!(c.next().await, Got::Playback(3, ..));
    }
    let at = T0 + 1000 * MS;
    c.playback(1, 10.0, Some(at), "seek-1").await;
    let (mut answer, mut reached, mut latest) = (None, None, Vec::new());
    while answer.is_none() || reached.is_none() || latest.len() < 2 {
        match c.next().await {
            Got::Playback(status, t, _, Some(id)) if id == "seek-1" => answer = Some((status, t)),
            // The replay's own word on where it is, once the request is applied.
            Got::Playback(status, t, _, None) if answer.is_some() => reached = Some((status, t)),
            Got::Data(_, t, payload) => latest.push((t, payload)),
            _ => {}
        }
    }
    assert_eq!(
        answer,
        Some((1, at)),
        "the answer: paused at the seek point"
    );
    assert_eq!(
        reached,
        Some((1, at)),
        "the replay: paused at the seek point"
    );
    // The latest value of each channel before the point, at once though paused.
    latest.sort();
    assert_eq!(latest, recorded[8..10].to_vec());
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&child),
        rustix::process::Signal::INT,
    )
    .unwrap();
    let out = tokio::task::spawn_blocking(move || {
        let _ = &mut child;
        child.wait_with_output().unwrap()
    })
    .await
    .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_foxglove_address_off_loopback_is_refused_with_the_key_named() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("gw.toml");
    std::fs::write(
        &cfg,
        "name = \"g\"\n[output.foxglove]\nlisten = \"0.0.0.0:8765\"\n",
    )
    .unwrap();
    let out = Command::new(BIN)
        .args(["check", "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("output.foxglove.listen"), "{err}");
    let rec = dir.path().join("r.mcap");
    make_recording(&rec);
    let out = Command::new(BIN)
        .args([
            "replay",
            rec.to_str().unwrap(),
            "--to",
            "foxglove:0.0.0.0:8765",
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("loopback"), "{err}");
}
