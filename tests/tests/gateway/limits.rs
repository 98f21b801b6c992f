//! What traffic from the wire can make the gateway hold is bounded (`[limits]`): a flood of
//! forged sources and message names, and more TCP clients than an endpoint serves. Each limit
//! reached is counted and raises an alarm in the status; no sample is lost for it.

use crate::support;

use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{Header, RawFrame, Version};
use std::path::Path;
use std::time::Duration;
use support::*;
use tokio::io::AsyncReadExt;

fn config(name: &str, port: u16, extra: &str) -> String {
    let tail = test_support::gateway_zenoh_tail(100, port);
    format!(
        r#"
name = "{name}"
{extra}
{tail}"#
    )
}

fn encode(seq: u8, sysid: u8, compid: u8, m: &salvage::MavMessage) -> RawFrame {
    dialect::encode(Version::V2, Header { seq, sysid, compid }, m).unwrap()
}

fn alarms(status: &serde_json::Value) -> Vec<String> {
    status["alarms"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default()
}

/// The topics of the JSON channels in the MCAP files of `dir` and the number of raw frames on
/// `raw`.
fn recorded(dir: &Path, raw: &str) -> (Vec<String>, usize) {
    let mut topics = std::collections::BTreeSet::new();
    let mut frames = 0;
    for p in mcap_files(dir) {
        let (msgs, _) = logbook::LogFile::open(&p).unwrap().messages_until_damage();
        for m in msgs {
            if m.topic == raw {
                frames += 1;
            } else if m.topic.starts_with("/mavlink/") {
                topics.insert(m.topic);
            }
        }
    }
    (topics.into_iter().collect(), frames)
}

/// 200 forged sources, each sending a heartbeat and an attitude, on a UDP input whose limits
/// are small: the status lists 8 sources, 16 publishers are declared, one JSON channel is made.
/// Every frame still reaches Zenoh and the raw channel of the recording.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_flood_of_forged_sources_and_names_is_bounded_counted_and_loses_nothing() {
    const SOURCES: u8 = 200;
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/flood/status");
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (beats, _b) = collect(&session, "mavlink/*/*/HEARTBEAT");
    let udp_port = free_port();
    let extra = format!(
        "[[input.mavlink_udp]]\nname = \"sitl\"\nlisten = \"127.0.0.1:{udp_port}\"\n\
         [output.zenoh]\ntelemetry = \"block\"\n\
         [output.mcap]\ndir = \"{}\"\nflush_ms = 100\n\
         [limits]\nzenoh_publishers = 16\nmcap_channels = 1\nstatus_sources = 8\n",
        logs.display()
    );
    let gw = Gateway::start(&config("flood", port, &extra));
    wait_alive(&session, "flood").await;
    wait_until(30, "the UDP input bound", || {
        last_status(&status).is_some_and(|s| s["links"]["sitl"]["open"] == true)
    })
    .await;

    let peer = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    for sys in 1..=SOURCES {
        let mut datagram = encode(
            0,
            sys,
            1,
            &salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA::default()),
        )
        .as_bytes()
        .to_vec();
        datagram.extend_from_slice(
            encode(
                1,
                sys,
                1,
                &salvage::MavMessage::ATTITUDE(salvage::ATTITUDE_DATA::default()),
            )
            .as_bytes(),
        );
        peer.send_to(&datagram, ("127.0.0.1", udp_port))
            .await
            .unwrap();
        // One at a time: the gateway's socket buffer never overflows.
        let want = 2 * usize::from(sys);
        wait_until(30, "the datagram's frames on zenoh", || raw.len() >= want).await;
    }
    let total = 2 * usize::from(SOURCES);
    wait_until(30, "every heartbeat on its key", || {
        beats.len() == usize::from(SOURCES)
    })
    .await;
    wait_until(30, "the limits counted in the status", || {
        last_status(&status).is_some_and(|s| {
            s["limits"]["status_sources_left_out"] == u64::from(SOURCES) - 8
                && s["limits"]["zenoh_unpublished_keys"].as_u64() > Some(0)
                && s["limits"]["mcap_raw_only"] == u64::from(SOURCES)
        })
    })
    .await;
    let st = last_status(&status).unwrap();
    assert_eq!(
        st["links"]["sitl"]["sources"].as_object().map(|o| o.len()),
        Some(8),
        "{st}"
    );
    let alarms = alarms(&st);
    for limit in [
        "limits.zenoh_publishers",
        "limits.mcap_channels",
        "limits.status_sources",
    ] {
        assert!(alarms.iter().any(|a| a.starts_with(limit)), "{alarms:?}");
    }
    assert_eq!(raw.len(), total);
    gw.stop().await;
    let (topics, frames) = recorded(&logs, "/mavlink_raw/sitl");
    assert_eq!(frames, total, "every frame on the raw channel");
    assert_eq!(
        topics,
        ["/mavlink/HEARTBEAT"],
        "one JSON channel: the first message name seen"
    );
}

/// An endpoint serving two clients turns the third away at once, and says so.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_tcp_client_past_the_endpoints_limit_is_turned_away_and_counted() {
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/crowd/status");
    let listen = free_port();
    let udp_port = free_port();
    let extra = format!(
        "[[input.mavlink_udp]]\nname = \"sitl\"\nlisten = \"127.0.0.1:{udp_port}\"\n\
         [[output.mavlink_forward]]\nname = \"gcs\"\ntcp_listen = \"127.0.0.1:{listen}\"\n\
         [limits]\ntcp_clients = 2\n"
    );
    let gw = Gateway::start(&config("crowd", port, &extra));
    wait_alive(&session, "crowd").await;
    wait_until(30, "the endpoint listening", || {
        last_status(&status).is_some_and(|s| s["links"]["gcs"]["open"] == true)
    })
    .await;
    let first = tokio::net::TcpStream::connect(("127.0.0.1", listen))
        .await
        .unwrap();
    let second = tokio::net::TcpStream::connect(("127.0.0.1", listen))
        .await
        .unwrap();
    wait_until(30, "two clients served", || {
        last_status(&status).is_some_and(|s| s["links"]["gcs"]["opens"] == 2)
    })
    .await;
    let mut third = tokio::net::TcpStream::connect(("127.0.0.1", listen))
        .await
        .unwrap();
    let mut buf = [0u8; 64];
    let n = tokio::time::timeout(Duration::from_secs(30), third.read(&mut buf))
        .await
        .expect("the third client closed within 30 s");
    assert!(
        matches!(n, Ok(0) | Err(_)),
        "the third client was served: {n:?}"
    );
    wait_until(30, "the refusal counted", || {
        last_status(&status).is_some_and(|s| {
            s["limits"]["tcp_clients_refused"] == 1
                && alarms(&s)
                    .iter()
                    .any(|a| a.starts_with("limits.tcp_clients"))
        })
    })
    .await;
    // The two served clients were not disturbed.
    for c in [&first, &second] {
        let mut b = [0u8; 1];
        assert!(
            matches!(c.try_read(&mut b), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock),
            "a served client was closed"
        );
    }
    gw.stop().await;
}
