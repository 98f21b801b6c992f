//! The gateway's links over real transports: the TCP server forward endpoint (each client its
//! own router link), frames of unknown message ids forwarded untouched, a signed board, MAVLink
//! over UDP and TCP inputs, a Zenoh router that goes away and comes back, baud probing, MCAP
//! rotation and NMEA source timestamps.
//!
//! The board is played by the test on a pty; ground stations are loopback sockets of the
//! test. No test asserts on timing: every wait is for a condition, with a generous timeout that
//! only turns a hang into a failure.

mod gateway_support;

use gateway_support::board::*;
use gateway_support::*;
use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::signing::SignatureBlock;
use protocols::mavlink::{
    FrameRef, Header, RawFrame, Scanner, Signer, SigningKey, Timestamp, Verdict, Verifier, Version,
};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWriteExt};

const KEY: [u8; 32] = [0x5a; 32];
const KEY_HEX: &str = "5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a";
/// A gateway configuration: the radio on `pty`, Zenoh connecting to the test's peer on
/// `port`, and `extra` TOML (more `[command]` keys first, then input tables, forward
/// endpoints, `[output.mcap]`, ...).
fn config(name: &str, pty: &Path, port: u16, radio_extra: &str, extra: &str) -> String {
    format!(
        r#"
name = "{name}"
[[input.mavlink_serial]]
name = "radio"
path = "{}"
baud = 115200
{radio_extra}
[command]
retry_ms = 300
retries = 2
{extra}
[health]
status_ms = 100
[zenoh]
mode = "peer"
connect.endpoints = ["tcp/127.0.0.1:{port}"]
scouting.gossip.enabled = false
"#,
        pty.display(),
    )
}

fn custom_mode(f: FrameRef<'_>) -> Option<u32> {
    match dialect::decode_salvage(f) {
        Ok(salvage::MavMessage::HEARTBEAT(h)) => Some(h.custom_mode),
        _ => None,
    }
}

/// A message id no dialect of the gateway knows.
const UNKNOWN_ID: u32 = 42_424;

fn unknown_frame(seq: u8) -> RawFrame {
    assert!(protocols::mavlink::known::lookup(UNKNOWN_ID).is_none());
    RawFrame::build(
        Version::V2,
        Header {
            seq,
            sysid: 1,
            compid: 1,
        },
        UNKNOWN_ID,
        &[0xde, 0xad, 0xbe, 0xef, 1, 2, 3, 4, 5, 6, 7],
        0x77,
    )
    .unwrap()
}

/// Frames read off a byte stream (a TCP client's socket).
struct FrameReader<R> {
    r: R,
    scanner: Scanner,
    ready: std::collections::VecDeque<RawFrame>,
}

impl<R: AsyncRead + Unpin> FrameReader<R> {
    fn new(r: R) -> Self {
        FrameReader {
            r,
            scanner: Scanner::new(),
            ready: Default::default(),
        }
    }

    /// The next frame; fails after 30 s or at the end of the stream.
    async fn next(&mut self) -> RawFrame {
        let mut buf = [0u8; 4096];
        loop {
            if let Some(f) = self.ready.pop_front() {
                return f;
            }
            let n = tokio::time::timeout(Duration::from_secs(30), self.r.read(&mut buf))
                .await
                .expect("a frame within 30 s")
                .unwrap();
            assert!(n > 0, "the stream ended");
            self.scanner.push(&buf[..n]);
            while let Some(f) = self.scanner.next_frame() {
                self.ready.push_back(f.to_owned());
            }
        }
    }

    /// Reads frames until `stop` holds for one; returns every frame before it.
    async fn until(&mut self, mut stop: impl FnMut(&RawFrame) -> bool) -> Vec<RawFrame> {
        let mut before = Vec::new();
        loop {
            let f = self.next().await;
            if stop(&f) {
                return before;
            }
            before.push(f);
        }
    }
}

async fn connect_retry(port: u16) -> tokio::net::TcpStream {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        match tokio::net::TcpStream::connect(("127.0.0.1", port)).await {
            Ok(s) => return s,
            Err(e) => {
                assert!(
                    tokio::time::Instant::now() < deadline,
                    "nothing listens on {port}: {e}"
                );
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    }
}

/// Receives one datagram (30 s guard).
async fn recv_datagram(sock: &tokio::net::UdpSocket) -> (Vec<u8>, std::net::SocketAddr) {
    let mut buf = vec![0u8; 2048];
    let (n, from) = tokio::time::timeout(Duration::from_secs(30), sock.recv_from(&mut buf))
        .await
        .expect("a datagram within 30 s")
        .unwrap();
    buf.truncate(n);
    (buf, from)
}

// ---------------------------------------------------------------------------------------------
// Forward endpoints

/// `tcp_listen`: two ground stations connect; both get the board's frames; what one sends
/// reaches the board and the other client, never itself (each accepted connection is its own
/// router link, as in mavlink-router); a client that leaves does not disturb the others, and a
/// new one is served.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_tcp_listen_endpoint_serves_each_client_as_a_link_of_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/tcpl/status");
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let listen = free_port();
    let extra = format!(
        "[[output.mavlink_forward]]\nname = \"gcs\"\ntcp_listen = \"127.0.0.1:{listen}\"\n"
    );
    let gw = Gateway::start(&config("tcpl", &link, port, "", &extra));
    wait_alive(&session, "tcpl").await;

    let (ra, mut wa) = connect_retry(listen).await.into_split();
    let (rb, wb) = connect_retry(listen).await.into_split();
    let mut a = FrameReader::new(ra);
    let mut b = FrameReader::new(rb);
    // The board's frames reach both clients, as the board sent them.
    for c in [&mut a, &mut b] {
        let f = c.next().await;
        assert_eq!(f.as_frame().header().sysid, 1);
        assert!(custom_mode(f.as_frame()).is_some());
    }

    // Client A (a ground station, 255/190) sends a heartbeat.
    let from_a = heartbeat(3, 255, 190, 0xa1);
    wa.write_all(from_a.as_bytes()).await.unwrap();
    wait_until(30, "client A's frame at the board", || {
        board.received(from_a.as_bytes()).is_some()
    })
    .await;
    // Client B gets it, bytes as sent.
    let got_b = b.until(|f| f.as_frame().header().sysid == 255).await;
    assert!(got_b.iter().all(|f| f.as_frame().header().sysid == 1));
    // Client A does not: it was routed before the board's marker, so it would come first.
    let m = board.marker(200);
    let before_marker = a.until(|f| f.as_bytes() == m.as_bytes()).await;
    for f in &before_marker {
        assert_eq!(
            f.as_frame().header().sysid,
            1,
            "only the board's frames come back to the client that sent one"
        );
    }
    // B received A's frame untouched.
    let b_rest = b.until(|f| f.as_bytes() == m.as_bytes()).await;
    assert!(b_rest.iter().all(|f| f.as_frame().header().sysid == 1));

    // B leaves; A is still a link: its next frame reaches the board.
    drop((b, wb));
    let from_a2 = heartbeat(4, 255, 190, 0xa2);
    wa.write_all(from_a2.as_bytes()).await.unwrap();
    wait_until(30, "client A's second frame at the board", || {
        board.received(from_a2.as_bytes()).is_some()
    })
    .await;
    // A third client is served, and gets what A sends from now on.
    let (rc, _wc) = connect_retry(listen).await.into_split();
    let mut c = FrameReader::new(rc);
    assert_eq!(c.next().await.as_frame().header().sysid, 1);
    let from_a3 = heartbeat(5, 255, 190, 0xa3);
    wa.write_all(from_a3.as_bytes()).await.unwrap();
    c.until(|f| f.as_bytes() == from_a3.as_bytes()).await;
    wait_until(30, "three clients counted on the endpoint", || {
        last_status(&status).is_some_and(|s| {
            let l = &s["links"]["gcs"];
            l["kind"] == "mavlink_forward_tcp_listen"
                && l["open"] == true
                && l["opens"] == 3
                && l["frames"].as_u64() >= Some(3)
                && l["forwarded"].as_u64() > Some(0)
        })
    })
    .await;
    gw.stop().await;
}

/// A frame whose message id no dialect knows goes from the board to a UDP endpoint byte for
/// byte (and to Zenoh raw), and one from the endpoint reaches the board untouched too (a UDP
/// datagram ends the frame: nothing waits for a next start byte).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_frame_of_an_unknown_message_id_is_forwarded_untouched_both_ways() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let extra = format!("[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n");
    let gw = Gateway::start(&config("unk", &link, port, "", &extra));
    wait_alive(&session, "unk").await;
    let (_, from) = recv_datagram(&gcs).await;

    let unknown = unknown_frame(99);
    board.send.send(unknown.clone()).unwrap();
    loop {
        let (d, _) = recv_datagram(&gcs).await;
        let f = FrameRef::parse_unchecked(&d).unwrap();
        if f.msgid() == UNKNOWN_ID {
            assert_eq!(d, unknown.as_bytes(), "forwarded byte for byte");
            break;
        }
    }
    wait_until(30, "the unknown frame on mavlink_raw/out", || {
        raw.samples()
            .iter()
            .any(|s| s.payload().to_bytes().as_ref() == unknown.as_bytes())
    })
    .await;

    // The other way: a ground station's frame of an unknown id, alone in its datagram.
    let up = RawFrame::build(
        Version::V2,
        Header {
            seq: 5,
            sysid: 255,
            compid: 190,
        },
        UNKNOWN_ID,
        &[9, 8, 7, 6, 5],
        0x11,
    )
    .unwrap();
    gcs.send_to(up.as_bytes(), from).await.unwrap();
    // The board's own scanner (like any stream reader) takes a frame of an unknown id once the
    // next start byte follows: the ground station's next datagram gives it one. Had the
    // gateway waited for a start byte within the datagram, the frame would be lost.
    let after = heartbeat(6, 255, 190, 0xa6);
    gcs.send_to(after.as_bytes(), from).await.unwrap();
    wait_until(
        30,
        "the ground station's unknown frame at the board",
        || board.received(up.as_bytes()).is_some(),
    )
    .await;
    gw.stop().await;
}

// ---------------------------------------------------------------------------------------------
// Signing

/// A board that signs with the link's key: its frames are admitted, the gateway's start
/// command reaches it signed with the key (the board's own verifier accepts it) and the query's
/// reply is the board's (signed) ACK.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_signed_board_answers_a_signed_start_command_and_the_reply_is_its_ack() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/sgn/status");
    let (hb, _h) = collect(&session, "mavlink/1/1/HEARTBEAT");
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), Some(KEY), true);
    let signing = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 3\n");
    let gw = Gateway::start(&config("sgn", &link, port, &signing, ""));
    wait_alive(&session, "sgn").await;
    wait_until(30, "the board's signed heartbeats on zenoh", || {
        hb.len() > 2
    })
    .await;

    let reply = query(&session, "salvage/command/start?depth=7.5").await;
    assert_eq!(reply["outcome"], "ack", "{reply}");
    assert_eq!(reply["result"], "MAV_RESULT_ACCEPTED", "{reply}");
    let starts: Vec<_> = board
        .got
        .lock()
        .unwrap()
        .iter()
        .filter(|(f, _)| {
            matches!(dialect::decode_salvage(f.as_frame()),
                Ok(salvage::MavMessage::COMMAND_LONG(c)) if c.command == salvage::MavCmd::MAV_CMD_SALVAGE_START)
        })
        .cloned()
        .collect();
    assert!(!starts.is_empty());
    let (cmd, verdict) = &starts[0];
    assert_eq!(
        *verdict,
        Some(Verdict::Accepted),
        "signed with the link's key"
    );
    assert_eq!(SignatureBlock::of(cmd.as_frame()).unwrap().link_id, 3);
    wait_until(30, "the signing counts", || {
        last_status(&status).is_some_and(|s| {
            let g = &s["links"]["radio"]["signing"];
            g["authenticated"].as_u64() > Some(2)
                && g["signed_out"].as_u64() >= Some(1)
                && g["refused_unsigned"] == 0
                && g["refused_bad_signature"] == 0
        })
    })
    .await;
    gw.stop().await;
}

/// A ground station on an unsigned UDP endpoint sends an ARM command and a frame it signed
/// with a key of its own, towards the signed board link: both reach the board exactly as sent.
/// The gateway never signs for a peer that did not authenticate (MAVProxy #1683): the board's
/// verifier finds the first unsigned and the second's signature not made with the board's key.
/// The board's signed frames reach the ground station with their signatures.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_peers_frame_to_a_signed_link_is_not_signed_by_the_gateway() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/peer/status");
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), Some(KEY), true);
    let signing = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 3\n");
    // The ground station may command the board (deny by default otherwise).
    let extra = format!(
        "commands_from = [\"qgc\"]\n[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n"
    );
    let gw = Gateway::start(&config("peer", &link, port, &signing, &extra));
    wait_alive(&session, "peer").await;
    // The board's frames arrive signed, as the board signed them.
    let (d, from) = recv_datagram(&gcs).await;
    let f = FrameRef::parse(&d).unwrap();
    assert_eq!(f.header().sysid, 1);
    assert!(f.is_signed());
    assert_eq!(
        Verifier::new(SigningKey(KEY)).verify(f),
        Verdict::Accepted,
        "the board's signature, untouched"
    );

    let arm = encode(
        9,
        255,
        190,
        &salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
            command: salvage::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    gcs.send_to(arm.as_bytes(), from).await.unwrap();
    let peer_signed = Signer::new(SigningKey([3; 32]), 9)
        .sign(
            heartbeat(10, 255, 190, 0xbad).as_frame(),
            Timestamp::from_unix_micros(now_us()),
        )
        .unwrap();
    gcs.send_to(peer_signed.as_bytes(), from).await.unwrap();
    wait_until(
        30,
        "both of the ground station's frames at the board",
        || {
            board.received(arm.as_bytes()).is_some()
                && board.received(peer_signed.as_bytes()).is_some()
        },
    )
    .await;
    assert_eq!(
        board.received(arm.as_bytes()),
        Some(Some(Verdict::Unsigned)),
        "the command arrives unsigned, byte for byte"
    );
    assert_eq!(
        board.received(peer_signed.as_bytes()),
        Some(Some(Verdict::BadSignature)),
        "the peer's own signature, untouched"
    );
    // Nothing from the ground station reached the board signed with the board's key.
    for (f, v) in board.got.lock().unwrap().iter() {
        if f.as_frame().header().sysid == 255 {
            assert_ne!(*v, Some(Verdict::Accepted), "{:?}", f.as_bytes());
        }
    }
    wait_until(
        30,
        "the unauthenticated frames counted, none signed",
        || {
            last_status(&status).is_some_and(|s| {
                let g = &s["links"]["radio"]["signing"];
                g["unauthenticated_forwarded"].as_u64() >= Some(2) && g["signed_out"] == 0
            })
        },
    )
    .await;
    gw.stop().await;
}

// ---------------------------------------------------------------------------------------------
// MAVLink over UDP and TCP inputs

/// `[output.mcap]` writing to `dir`, chunks ended every 100 ms.
fn mcap(dir: &Path) -> String {
    format!(
        "[output.mcap]\ndir = \"{}\"\nflush_ms = 100\n",
        dir.display()
    )
}

/// The raw frames of one source system among the collected `mavlink_raw/out` samples.
fn raw_of(c: &Collected, sysid: u8) -> Vec<Vec<u8>> {
    c.samples()
        .iter()
        .map(|s| s.payload().to_bytes().into_owned())
        .filter(|b| FrameRef::parse_unchecked(b).is_ok_and(|f| f.header().sysid == sysid))
        .collect()
}

/// The decoded messages of one source system among the collected `mavlink/out` samples.
fn json_of(c: &Collected, sysid: u8) -> Vec<serde_json::Value> {
    c.samples()
        .iter()
        .map(|s| serde_json::from_slice::<serde_json::Value>(&s.payload().to_bytes()).unwrap())
        .filter(|v| v["header"]["system_id"] == sysid)
        .collect()
}

/// A peer sends MAVLink datagrams to a `mavlink_udp` input: one frame per datagram, two
/// frames in one, and a frame of an unknown id alone in one. Every frame arrives on
/// `mavlink_raw/out` in order and byte for byte, every known one decoded on `mavlink/out`, and
/// all of them in the MCAP.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn mavlink_datagrams_on_a_udp_input_reach_zenoh_and_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let _radio = transport::Pty::open_linked(&link).unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (json, _j) = collect(&session, "mavlink/out");
    let (status, _s) = collect(&session, "gateway/udpin/status");
    let udp_port = free_port();
    let logs = dir.path().join("logs");
    let extra = format!(
        "[[input.mavlink_udp]]\nname = \"sitl\"\nlisten = \"127.0.0.1:{udp_port}\"\n{}",
        mcap(&logs)
    );
    let gw = Gateway::start(&config("udpin", &link, port, "", &extra));
    wait_alive(&session, "udpin").await;
    wait_until(30, "the UDP input bound", || {
        last_status(&status).is_some_and(|s| s["links"]["sitl"]["open"] == true)
    })
    .await;

    let peer = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut sent: Vec<Vec<u8>> = Vec::new();
    let mut known = 0;
    for k in 0..40u8 {
        let f = heartbeat(k, 7, 1, 1000 + u32::from(k));
        let mut datagram = f.as_bytes().to_vec();
        sent.push(f.as_bytes().to_vec());
        known += 1;
        if k == 10 {
            let g = heartbeat(k, 7, 2, 5000);
            datagram.extend_from_slice(g.as_bytes());
            sent.push(g.as_bytes().to_vec());
            known += 1;
        }
        peer.send_to(&datagram, ("127.0.0.1", udp_port))
            .await
            .unwrap();
        if k == 20 {
            let mut u = unknown_frame(k).as_bytes().to_vec();
            u[5] = 7; // source system 7 (an unknown id's checksum cannot be checked)
            peer.send_to(&u, ("127.0.0.1", udp_port)).await.unwrap();
            sent.push(u);
        }
        // One at a time: the gateway's socket buffer never overflows.
        let want = sent.len();
        wait_until(30, "the datagram's frames on zenoh", || {
            raw_of(&raw, 7).len() >= want
        })
        .await;
    }
    assert_eq!(
        raw_of(&raw, 7),
        sent,
        "every frame, in order, byte for byte"
    );
    wait_until(30, "every known frame decoded", || {
        json_of(&json, 7).len() >= known
    })
    .await;
    let decoded = json_of(&json, 7);
    assert_eq!(decoded.len(), known);
    assert_eq!(decoded[0]["message"]["type"], "HEARTBEAT");
    assert_eq!(decoded[0]["message"]["custom_mode"], 1000);
    gw.stop().await;
    assert_eq!(logged(&logs, "/mavlink_raw/sitl"), sent);
}

/// A `mavlink_tcp` input connects to the test's server; the server sends frames, hangs up,
/// and takes the gateway's next connection: the frames of both connections arrive, in order,
/// on Zenoh and in the MCAP, and the link counts two opens.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_tcp_input_reconnects_after_its_server_hangs_up_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let _radio = transport::Pty::open_linked(&link).unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (json, _j) = collect(&session, "mavlink/out");
    let (status, _s) = collect(&session, "gateway/tcpin/status");
    let server = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let at = server.local_addr().unwrap();
    let logs = dir.path().join("logs");
    let extra = format!(
        "[[input.mavlink_tcp]]\nname = \"sitl\"\nconnect = \"{at}\"\n{}",
        mcap(&logs)
    );
    let gw = Gateway::start(&config("tcpin", &link, port, "", &extra));
    wait_alive(&session, "tcpin").await;

    let mut sent = Vec::new();
    for round in 0..2u8 {
        let (mut conn, _) = tokio::time::timeout(Duration::from_secs(30), server.accept())
            .await
            .expect("the gateway connects")
            .unwrap();
        let mut bytes = Vec::new();
        for k in 0..25u8 {
            let seq = round * 25 + k;
            let f = heartbeat(seq, 8, 1, 2000 + u32::from(seq));
            bytes.extend_from_slice(f.as_bytes());
            sent.push(f.as_bytes().to_vec());
        }
        conn.write_all(&bytes).await.unwrap();
        let want = sent.len();
        wait_until(30, "this connection's frames on zenoh", || {
            raw_of(&raw, 8).len() >= want
        })
        .await;
        // Hang up.
        drop(conn);
    }
    assert_eq!(raw_of(&raw, 8), sent);
    wait_until(30, "every frame decoded", || {
        json_of(&json, 8).len() >= sent.len()
    })
    .await;
    assert_eq!(json_of(&json, 8).len(), sent.len());
    wait_until(30, "two opens and the hang-up in the status", || {
        last_status(&status).is_some_and(|s| {
            let l = &s["links"]["sitl"];
            l["kind"] == "mavlink_tcp" && l["opens"].as_u64() >= Some(2) && l["frames"] == 50
        })
    })
    .await;
    gw.stop().await;
    assert_eq!(logged(&logs, "/mavlink_raw/sitl"), sent);
}

// ---------------------------------------------------------------------------------------------
// A Zenoh router that goes away

fn no_scouting() -> &'static str {
    r#"scouting: {multicast: {enabled: false}, gossip: {enabled: false}}"#
}

/// A Zenoh router in this process on `tcp/127.0.0.1:port`; the port may still be held by a
/// router just closed, so opening is retried (30 s guard).
async fn router(port: u16) -> zenoh::Session {
    let cfg = format!(
        r#"{{mode: "router", listen: {{endpoints: ["tcp/127.0.0.1:{port}"]}}, {}}}"#,
        no_scouting()
    );
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        match zenoh::open(zenoh::Config::from_json5(&cfg).unwrap()).await {
            Ok(s) => return s,
            Err(e) => {
                assert!(
                    tokio::time::Instant::now() < deadline,
                    "no router on {port}: {e}"
                );
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

/// A Zenoh client of the router on `port`.
async fn client_of(port: u16) -> zenoh::Session {
    let cfg = format!(
        r#"{{mode: "client", connect: {{endpoints: ["tcp/127.0.0.1:{port}"]}}, {}}}"#,
        no_scouting()
    );
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}

/// The gateway as a Zenoh client of a router, the board's frames flowing. The router is
/// closed: the gateway keeps running and keeps logging (the open MCAP file, read while it is
/// written, grows). A new router on the same port: a subscriber through it receives the
/// board's frames again. After the stop, the log holds the board's frames with no sequence
/// gap from the first to the last: nothing was lost while no router was there.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_zenoh_router_going_away_stops_neither_logging_nor_later_publishing() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let rport = free_port();
    let r1 = router(rport).await;
    let s1 = client_of(rport).await;
    let (raw1, sub1) = collect(&s1, "mavlink_raw/out");
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let logs = dir.path().join("logs");
    let cfg = config("rtr", &link, rport, "", &mcap(&logs))
        .replace("mode = \"peer\"", "mode = \"client\"");
    let gw = Gateway::start(&cfg);
    wait_until(60, "the board's frames through the first router", || {
        raw1.len() > 5
    })
    .await;

    drop(sub1);
    s1.close().await.unwrap();
    r1.close().await.unwrap();
    let at_close = logged(&logs, "/mavlink_raw/radio").len();
    wait_until(60, "the log growing with no router", || {
        logged(&logs, "/mavlink_raw/radio").len() >= at_close + 40
    })
    .await;
    assert!(
        gw.is_running(),
        "the gateway does not exit without its router"
    );

    let _r2 = router(rport).await;
    let s2 = client_of(rport).await;
    let (raw2, _sub2) = collect(&s2, "mavlink_raw/out");
    wait_until(90, "the board's frames through the new router", || {
        raw2.len() > 5
    })
    .await;
    assert!(gw.is_running());
    gw.stop().await;
    drop(board);

    let frames = logged(&logs, "/mavlink_raw/radio");
    assert!(frames.len() >= at_close + 40 + 5, "{} frames", frames.len());
    let seqs: Vec<u8> = frames
        .iter()
        .map(|b| FrameRef::parse(b).unwrap().header().seq)
        .collect();
    for (i, w) in seqs.windows(2).enumerate() {
        assert_eq!(w[1], w[0].wrapping_add(1), "sequence gap in the log at {i}");
    }
    // What came through the second router was logged too.
    for s in raw2.samples() {
        let b = s.payload().to_bytes();
        assert!(frames.iter().any(|f| f.as_slice() == b.as_ref()));
    }
}

// ---------------------------------------------------------------------------------------------
// Baud probing

/// Bytes with no MAVLink start byte in them: noise as a wrong baud rate gives it.
fn garbage(n: usize, salt: u8) -> Vec<u8> {
    (0..n)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(salt) % 0xf0)
        .collect()
}

/// Baud probing with `baud = [9600, 57600, 115200]`.
///
/// What a pty can and cannot show: a pty ignores the baud rate (bytes pass whatever rate
/// either end sets), so this test cannot show the probe finding the rate a board really
/// writes at — on a pty every rate "works". What it shows is the probe's logic, which is
/// the same on a real port: while only garbage arrives, the input gives up on each rate after
/// `probe_ms` without a valid frame, says so in the health (`no valid frames at N baud`) and
/// reopens the port at the next rate of the list, round and round; once valid frames arrive
/// it locks on the rate in use (health `baud`), clears the probe's error, and keeps that rate
/// when the port is later lost and reopened, even if the first bytes after the reopen are
/// garbage.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_baud_probe_moves_on_without_valid_frames_and_locks_once_frames_arrive() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (status, _s) = collect(&session, "gateway/baud/status");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let cfg = config("baud", &link, port, "", "")
        .replace(
            "baud = 115200",
            "baud = [9600, 57600, 115200]\nprobe_ms = 300",
        )
        .replace("[health]\n", "[health]\nlink_timeout_ms = 1000\n");
    let gw = Gateway::start(&cfg);
    wait_alive(&session, "baud").await;

    // Garbage only, until the probe has given up on every rate of the list.
    let radio = |s: &serde_json::Value| s["links"]["radio"].clone();
    let mut errors = std::collections::BTreeSet::new();
    let mut bauds = std::collections::BTreeSet::new();
    let mut k = 0u8;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while errors.len() < 3 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the probe's errors seen: {errors:?}"
        );
        k = k.wrapping_add(1);
        pty.write_all(&garbage(64, k)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        for s in status.samples() {
            let st: serde_json::Value = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
            let l = radio(&st);
            if let Some(e) = l["last_error"].as_str() {
                errors.insert(e.to_owned());
            }
            if let Some(b) = l["baud"].as_u64() {
                bauds.insert(b);
            }
        }
    }
    let want: std::collections::BTreeSet<String> = [9600, 57600, 115200]
        .iter()
        .map(|b| format!("no valid frames at {b} baud"))
        .collect();
    assert_eq!(errors, want);
    assert!(
        bauds.iter().all(|b| [9600, 57600, 115200].contains(b)),
        "{bauds:?}"
    );
    assert_eq!(raw.len(), 0);
    let probing = last_status(&status).map(|s| radio(&s)).unwrap();
    assert_eq!(probing["frames"], 0);
    assert!(probing["garbage_bytes"].as_u64() > Some(0));

    // Valid frames: the probe locks on the rate it is at.
    let mut sent = 0usize;
    let mut seq = 0u8;
    while raw.len() == 0 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "no frame got through"
        );
        seq = seq.wrapping_add(1);
        pty.write_all(heartbeat(seq, 1, 1, 1).as_bytes())
            .await
            .unwrap();
        sent += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(sent > 0);
    wait_until(30, "the link up, locked", || {
        last_status(&status).is_some_and(|s| {
            let l = radio(&s);
            l["up"] == true && l["frames"].as_u64() > Some(0)
        })
    })
    .await;
    let locked = radio(&last_status(&status).unwrap());
    let baud = locked["baud"].as_u64().unwrap();
    let opens = locked["opens"].as_u64().unwrap();
    assert!([9600, 57600, 115200].contains(&baud));
    assert_eq!(
        locked["last_error"],
        serde_json::Value::Null,
        "the probe's error is cleared once it locks"
    );

    // The port goes away and comes back with garbage first: reopened once, at the locked rate,
    // no probing (a probe would give up after 300 ms and reopen at another rate).
    drop(pty);
    wait_until(30, "the link reported closed", || {
        last_status(&status).is_some_and(|s| radio(&s)["open"] == false)
    })
    .await;
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    wait_until(30, "the link reopened", || {
        last_status(&status).is_some_and(|s| radio(&s)["opens"].as_u64() > Some(opens))
    })
    .await;
    let g0 = radio(&last_status(&status).unwrap())["garbage_bytes"]
        .as_u64()
        .unwrap();
    // Garbage for much longer than a probe would wait (counted, not timed: 2 KiB at 64 B a
    // 20 ms write is over half a second).
    while radio(&last_status(&status).unwrap())["garbage_bytes"]
        .as_u64()
        .unwrap()
        < g0 + 2048
    {
        assert!(tokio::time::Instant::now() < deadline + Duration::from_secs(60));
        k = k.wrapping_add(1);
        pty.write_all(&garbage(64, k)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let before = raw.len();
    let f = heartbeat(seq.wrapping_add(1), 1, 1, 2);
    pty.write_all(f.as_bytes()).await.unwrap();
    wait_until(30, "the frame after the reopen", || raw.len() > before).await;
    let after = radio(&last_status(&status).unwrap());
    assert_eq!(after["baud"].as_u64(), Some(baud), "still the locked rate");
    assert_eq!(
        after["opens"].as_u64(),
        Some(opens + 1),
        "reopened once, no probing"
    );
    assert!(
        !after["last_error"]
            .as_str()
            .is_some_and(|e| e.starts_with("no valid frames")),
        "{after}"
    );
    gw.stop().await;
}

// ---------------------------------------------------------------------------------------------
// MCAP rotation

/// ATTITUDE frames with seeded pseudo-random angles (JSON that compresses poorly, so the log
/// grows), `n` of them from sequence `first`.
fn attitudes(first: u32, n: u32) -> Vec<RawFrame> {
    let mut x = 0x2545_f491_u32 ^ first;
    (first..first + n)
        .map(|i| {
            let mut r = || {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                f32::from_bits(0x3f80_0000 | (x >> 9)) - 1.0
            };
            encode(
                i as u8,
                1,
                1,
                &salvage::MavMessage::ATTITUDE(salvage::ATTITUDE_DATA {
                    time_boot_ms: i,
                    roll: r(),
                    pitch: r(),
                    yaw: r(),
                    rollspeed: r(),
                    pitchspeed: r(),
                    yawspeed: r(),
                }),
            )
        })
        .collect()
}

/// Checks a finished set of rotated files: each is complete (read through its summary by
/// logbook's reader) and carries the MAVLink definitions; together their raw frames are
/// exactly `sent`, each once, in order, and each frame's decoded message is logged once.
/// Returns each file's raw frame count.
fn check_rotated(logs: &Path, sent: &[RawFrame]) -> Vec<usize> {
    let files = mcap_files(logs);
    let mut all = Vec::new();
    let mut per_file = Vec::new();
    let mut decoded_all = 0;
    for p in &files {
        let log = logbook::LogFile::open(p).unwrap();
        let msgs = log
            .messages()
            .unwrap_or_else(|e| panic!("{} reads: {e}", p.display()));
        assert!(
            log.attachments()
                .iter()
                .any(|a| a.0 == "mavlink/common.xml"),
            "{} carries its dialect",
            p.display()
        );
        let raw: Vec<Vec<u8>> = msgs
            .iter()
            .filter(|m| m.topic == "/mavlink_raw/radio")
            .map(|m| m.data.clone())
            .collect();
        let decoded = msgs
            .iter()
            .filter(|m| m.topic.starts_with("/mavlink/"))
            .count();
        // A rotation may fall between a frame's raw record and its decoded one.
        assert!(
            decoded.abs_diff(raw.len()) <= 1,
            "{}: {decoded} decoded, {} raw",
            p.display(),
            raw.len()
        );
        decoded_all += decoded;
        per_file.push(raw.len());
        all.extend(raw);
    }
    let want: Vec<Vec<u8>> = sent.iter().map(|f| f.as_bytes().to_vec()).collect();
    assert_eq!(all.len(), want.len(), "frames in all files together");
    assert_eq!(
        decoded_all,
        want.len(),
        "decoded messages in all files together"
    );
    assert!(all == want, "every frame once, in order, across the files");
    per_file
}

fn recorder_files(status: &Collected) -> u64 {
    last_status(status)
        .and_then(|s| s["recorder"]["files"].as_u64())
        .unwrap_or(0)
}

/// `rotate_size_mb = 1`: frames are written until the recorder has started a third file;
/// after the stop every file reads back on its own, every file but the last reached the size,
/// and together they hold every frame once.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn mcap_files_rotate_by_size_and_together_hold_every_frame_once() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (status, _s) = collect(&session, "gateway/rotsize/status");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let logs = dir.path().join("logs");
    let extra = format!("{}rotate_size_mb = 1\n", mcap(&logs));
    let gw = Gateway::start(&config("rotsize", &link, port, "", &extra));
    wait_alive(&session, "rotsize").await;
    wait_until(30, "the first file", || recorder_files(&status) >= 1).await;

    let mut sent = Vec::new();
    while recorder_files(&status) < 3 {
        assert!(
            sent.len() < 400_000,
            "no rotation after {} frames",
            sent.len()
        );
        let batch = attitudes(sent.len() as u32, 1000);
        let bytes: Vec<u8> = batch.iter().flat_map(|f| f.as_bytes().to_vec()).collect();
        pty.write_all(&bytes).await.unwrap();
        sent.extend(batch);
        let want = sent.len();
        wait_until(60, "the batch on zenoh", || raw.len() >= want).await;
        // Let the recorder catch up before deciding whether to send more.
        wait_until(60, "the batch recorded", || {
            last_status(&status)
                .is_some_and(|s| s["recorder"]["records"].as_u64().unwrap_or(0) >= 2 * want as u64)
        })
        .await;
    }
    gw.stop().await;
    let files = mcap_files(&logs);
    assert!(files.len() >= 3, "{files:?}");
    let per_file = check_rotated(&logs, &sent);
    assert!(
        per_file.iter().filter(|&&n| n > 0).count() >= 2,
        "{per_file:?}"
    );
    for p in &files[..files.len() - 1] {
        let size = std::fs::metadata(p).unwrap().len();
        assert!(size >= 1 << 20, "{}: {size} bytes", p.display());
    }
}

/// `rotate_minutes = 0.01` (0.6 s): a batch of frames, then a wait until the recorder has
/// started another file, four times; after the stop there are at least five files, each
/// readable on its own, and together they hold every frame once.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn mcap_files_rotate_by_age_and_together_hold_every_frame_once() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (status, _s) = collect(&session, "gateway/rotage/status");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let logs = dir.path().join("logs");
    let extra = format!("{}rotate_minutes = 0.01\n", mcap(&logs));
    let gw = Gateway::start(&config("rotage", &link, port, "", &extra));
    wait_alive(&session, "rotage").await;
    wait_until(30, "the first file", || recorder_files(&status) >= 1).await;

    let mut sent = Vec::new();
    for _ in 0..4 {
        let batch = attitudes(sent.len() as u32, 50);
        let bytes: Vec<u8> = batch.iter().flat_map(|f| f.as_bytes().to_vec()).collect();
        pty.write_all(&bytes).await.unwrap();
        sent.extend(batch);
        let want = sent.len();
        wait_until(30, "the batch on zenoh", || raw.len() >= want).await;
        let files = recorder_files(&status);
        wait_until(30, "another file", || recorder_files(&status) > files).await;
    }
    gw.stop().await;
    assert!(mcap_files(&logs).len() >= 5, "{:?}", mcap_files(&logs));
    let per_file = check_rotated(&logs, &sent);
    assert!(
        per_file.iter().filter(|&&n| n > 0).count() >= 2,
        "{per_file:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// NMEA source timestamps

/// `body` (`GPZDA,...`) as a sentence line with its checksum.
fn nmea_line(body: &str) -> String {
    format!(
        "${body}*{:02X}\r\n",
        protocols::nmea::checksum(body.as_bytes())
    )
}

/// NMEA lines written on a pty: sentences with a UTC time field are stamped with it (RMC and
/// ZDA with their own date, GGA with the last date known, across midnight), others and a GGA
/// before any date with the receive time. Checked on Zenoh (the time attachment and the
/// sample timestamp) and in the MCAP (publish time = the stamp, log time = receive time).
/// The expected times are Unix seconds from `date -u -d 2026-07-04T20:15:30Z +%s` and
/// `... 23:59:59Z`, not from the gateway's arithmetic.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn nmea_sentences_carry_their_own_utc_else_the_receive_time() {
    const S: u64 = 1_000_000_000;
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let _radio = transport::Pty::open_linked(&link).unwrap();
    let gps = dir.path().join("gps");
    let mut pty = transport::Pty::open_linked(&gps).unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "nmea_raw/gps");
    let (rmc, _m) = collect(&session, "nmea/GP/RMC");
    let logs = dir.path().join("logs");
    let extra = format!(
        "[[input.nmea_serial]]\nname = \"gps\"\npath = \"{}\"\n{}",
        gps.display(),
        mcap(&logs)
    );
    let gw = Gateway::start(&config("nmea", &link, port, "", &extra));
    wait_alive(&session, "nmea").await;

    let gga = |t: &str| format!("GPGGA,{t},4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,");
    // (sentence body, expected source time in ns; None: the receive time)
    let cases: Vec<(String, Option<u64>)> = vec![
        (gga("120000.00"), None),
        (
            "GPZDA,201530.00,04,07,2026,00,00".into(),
            Some(1_783_196_130 * S),
        ),
        (gga("201531.50"), Some(1_783_196_131 * S + S / 2)),
        ("YXXDR,P,101325,P,HULL".into(), None),
        (
            "GPRMC,235959.00,A,4807.038,N,01131.000,E,022.4,084.4,040726,003.1,W".into(),
            Some(1_783_209_599 * S),
        ),
        (gga("000001.00"), Some(1_783_209_601 * S)),
    ];
    // Wait for the port to be open: the first line must not be lost to a closed port.
    let (status, _s) = collect(&session, "gateway/nmea/status");
    wait_until(30, "the NMEA port open", || {
        last_status(&status).is_some_and(|s| s["links"]["gps"]["open"] == true)
    })
    .await;
    for (k, (body, _)) in cases.iter().enumerate() {
        pty.write_all(nmea_line(body).as_bytes()).await.unwrap();
        wait_until(30, "the sentence on zenoh", || raw.len() > k).await;
    }
    let samples = raw.samples();
    assert_eq!(samples.len(), cases.len());
    for (s, (body, want)) in samples.iter().zip(&cases) {
        let text = String::from_utf8(s.payload().to_bytes().into_owned()).unwrap();
        assert!(text.starts_with(&format!("${body}*")), "{text}");
        let att: serde_json::Value =
            serde_json::from_slice(&s.attachment().unwrap().to_bytes()).unwrap();
        let t = att["t_ns"].as_u64().unwrap();
        let rx = att["rx_ns"].as_u64().unwrap();
        match want {
            Some(w) => {
                assert_eq!(att["clock"], "source", "{body}: {att}");
                assert_eq!(t, *w, "{body}");
            }
            None => {
                assert_eq!(att["clock"], "receive", "{body}: {att}");
                assert_eq!(t, rx, "{body}");
            }
        }
        let ts = s.timestamp().unwrap().get_time().to_duration().as_nanos() as u64;
        assert!(ts.abs_diff(t) < 1000, "{body}: timestamp {ts} vs {t}");
    }
    assert_eq!(rmc.len(), 1);
    let att: serde_json::Value =
        serde_json::from_slice(&rmc.samples()[0].attachment().unwrap().to_bytes()).unwrap();
    assert_eq!(att["t_ns"].as_u64(), Some(1_783_209_599 * S));
    gw.stop().await;

    let files = mcap_files(&logs);
    let msgs: Vec<logbook::LoggedMessage> = files
        .iter()
        .flat_map(|p| logbook::LogFile::open(p).unwrap().messages().unwrap())
        .filter(|m| m.topic == "/nmea/gps")
        .collect();
    assert_eq!(msgs.len(), cases.len());
    for (m, (body, want)) in msgs.iter().zip(&cases) {
        match want {
            Some(w) => assert_eq!(m.publish_time, *w, "{body}"),
            None => assert_eq!(m.publish_time, m.log_time, "{body}"),
        }
    }
}

/// The TCP and UDP inputs are links of the router, as the serial one: a board behind the TCP
/// input (the gateway connects to it, as to ArduSub's SITL) gets the start command and its ACK
/// is the query's reply, and a ground station on a UDP forward endpoint sees its frames; a
/// peer behind the UDP input gets the ground station's frames at the address it sends from.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_tcp_and_udp_inputs_are_router_links_commands_and_forwarding_reach_them() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let _radio = transport::Pty::open_linked(&link).unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (hb, _h) = collect(&session, "mavlink/1/1/HEARTBEAT");
    let server = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let at = server.local_addr().unwrap();
    let udp_port = free_port();
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let extra = format!(
        "[[input.mavlink_tcp]]\nname = \"sitl\"\nconnect = \"{at}\"\n\
         [[input.mavlink_udp]]\nname = \"companion\"\nlisten = \"127.0.0.1:{udp_port}\"\n\
         [[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n"
    );
    let gw = Gateway::start(&config("routed", &link, port, "", &extra));
    wait_alive(&session, "routed").await;
    let (conn, _) = tokio::time::timeout(Duration::from_secs(30), server.accept())
        .await
        .expect("the gateway connects")
        .unwrap();
    let board = Board::start(conn, None, true);
    wait_until(30, "the TCP board's heartbeats on zenoh", || hb.len() > 2).await;

    let reply = query(&session, "salvage/command/start?depth=4").await;
    assert_eq!(reply["outcome"], "ack", "{reply}");
    assert!(board.got.lock().unwrap().iter().any(|(f, _)| {
        matches!(dialect::decode_salvage(f.as_frame()),
            Ok(salvage::MavMessage::COMMAND_LONG(c)) if c.command == salvage::MavCmd::MAV_CMD_SALVAGE_START && c.param1 == 4.0)
    }));
    // The TCP board's frames reach the ground station.
    let (d, from) = recv_datagram(&gcs).await;
    assert_eq!(FrameRef::parse(&d).unwrap().header().sysid, 1);

    // A companion computer (2/1) behind the UDP input makes itself known; the ground
    // station's heartbeat then reaches it.
    let companion = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hello = heartbeat(0, 2, 1, 0xc0);
    companion
        .send_to(hello.as_bytes(), ("127.0.0.1", udp_port))
        .await
        .unwrap();
    // Its heartbeat reaches the ground station through the router.
    loop {
        let (d, _) = recv_datagram(&gcs).await;
        if d == hello.as_bytes() {
            break;
        }
    }
    let from_gcs = heartbeat(1, 255, 190, 0xa7);
    gcs.send_to(from_gcs.as_bytes(), from).await.unwrap();
    loop {
        let (d, _) = recv_datagram(&companion).await;
        if d == from_gcs.as_bytes() {
            break;
        }
    }
    gw.stop().await;
}

/// A signing key given inline (`key_hex`) is the attacker's prize in every copy of the log: the
/// configuration recorded in each MCAP file has it redacted, the rest as written.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_signing_key_given_inline_never_reaches_the_recorded_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    let port = free_port();
    let session = listening_session(port).await;
    let signing = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 3\n");
    let gw = Gateway::start(&config(
        "redact",
        &dir.path().join("no-radio"),
        port,
        &signing,
        &mcap(&logs),
    ));
    wait_alive(&session, "redact").await;
    wait_until(30, "an MCAP file", || !mcap_files(&logs).is_empty()).await;
    gw.stop().await;
    let files = mcap_files(&logs);
    assert!(!files.is_empty());
    for p in files {
        let attachments = logbook::LogFile::open(&p).unwrap().attachments();
        let (_, _, toml) = attachments
            .iter()
            .find(|(name, _, _)| name == "gateway.toml")
            .expect("the configuration is recorded");
        let toml = String::from_utf8(toml.clone()).unwrap();
        assert!(
            !toml.contains(KEY_HEX),
            "{}: the key is in:\n{toml}",
            p.display()
        );
        assert!(toml.contains("key_hex = \"<redacted>\""), "{toml}");
        assert!(toml.contains("link_id = 3"), "{toml}");
        let bytes = std::fs::read(&p).unwrap();
        assert!(
            !bytes
                .windows(KEY_HEX.len())
                .any(|w| w == KEY_HEX.as_bytes()),
            "{}: the key's text is somewhere in the file",
            p.display()
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Whom the gateway believes

/// A COMMAND_ACK of the board's system id, addressed to the gateway.
fn ack_from_board(seq: u8, command: salvage::MavCmd) -> RawFrame {
    encode(
        seq,
        1,
        1,
        &salvage::MavMessage::COMMAND_ACK(salvage::COMMAND_ACK_DATA {
            command,
            result: salvage::MavResult::MAV_RESULT_ACCEPTED,
            target_system: 245,
            target_component: 190,
            ..Default::default()
        }),
    )
}

/// A spoofer behind a ground station's UDP endpoint answers the gateway's hold command with
/// ACKs claiming to be the board (system 1) while the real board, on the radio, stays silent:
/// the query's answer is the timeout, the spoofed frames are refused and counted, and none of
/// them is published as the board's.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_spoofed_ack_from_a_ground_station_link_does_not_answer_a_command() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/spoof/status");
    let (acks, _a) = collect(&session, "mavlink/1/1/COMMAND_ACK");
    let (hb, _h) = collect(&session, "mavlink/1/1/HEARTBEAT");
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    // The board does not answer commands.
    let _board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let extra = format!("[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n");
    let gw = Gateway::start(&config("spoof", &link, port, "", &extra));
    wait_alive(&session, "spoof").await;
    wait_until(30, "the board's heartbeats", || hb.len() > 2).await;
    let (_, endpoint) = recv_datagram(&gcs).await;
    let gcs = Arc::new(gcs);
    let spoofer = {
        let gcs = gcs.clone();
        tokio::spawn(async move {
            let mut seq = 0u8;
            loop {
                seq = seq.wrapping_add(1);
                let f = ack_from_board(seq, salvage::MavCmd::MAV_CMD_SALVAGE_HOLD);
                let _ = gcs.send_to(f.as_bytes(), endpoint).await;
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
    };
    wait_until(30, "spoofed frames refused", || {
        last_status(&status)
            .is_some_and(|s| s["links"]["qgc"]["refused_not_board"].as_u64() > Some(3))
    })
    .await;
    let reply = query(&session, "salvage/command/hold").await;
    spoofer.abort();
    assert_eq!(
        reply["outcome"], "timeout",
        "a spoofed ACK answered: {reply}"
    );
    assert_eq!(acks.len(), 0, "a spoofed ACK was published as the board's");
    gw.stop().await;
}

/// The board's link signs and the board (here) does not: each of its frames is refused. None
/// reaches Zenoh or the log's MAVLink channels; each is counted and recorded on
/// `/mavlink/refused` with the link and the reason.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn frames_the_signing_check_refuses_reach_neither_zenoh_nor_the_log_as_genuine() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let logs = dir.path().join("logs");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/refuse/status");
    let (mav, _m) = collect(&session, "mavlink/**");
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let _board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let signing = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 3\n");
    let gw = Gateway::start(&config("refuse", &link, port, &signing, &mcap(&logs)));
    wait_alive(&session, "refuse").await;
    wait_until(30, "refused frames counted", || {
        last_status(&status).is_some_and(|s| {
            s["links"]["radio"]["refused"].as_u64() > Some(5)
                && s["links"]["radio"]["signing"]["refused_unsigned"].as_u64() > Some(5)
        })
    })
    .await;
    gw.stop().await;
    assert_eq!(
        raw_of(&raw, 1).len(),
        0,
        "refused frames on mavlink_raw/out"
    );
    let board_json: Vec<_> = mav
        .samples()
        .iter()
        .filter(|s| s.key_expr().as_str().starts_with("mavlink/1/"))
        .map(|s| s.key_expr().to_string())
        .collect();
    assert!(
        board_json.is_empty(),
        "refused frames published: {board_json:?}"
    );
    assert_eq!(json_of(&mav, 1).len(), 0, "refused frames on mavlink/out");
    assert!(logged(&logs, "/mavlink_raw/radio").is_empty());
    assert!(logged(&logs, "/mavlink/HEARTBEAT").is_empty());
    let refused = logged(&logs, "/mavlink/refused");
    assert!(
        refused.len() > 5,
        "{} refused frames recorded",
        refused.len()
    );
    for r in &refused {
        let v: serde_json::Value = serde_json::from_slice(r).unwrap();
        assert_eq!(v["link"], "radio", "{v}");
        assert_eq!(v["reason"], "unsigned", "{v}");
        assert_eq!(
            (v["sysid"].as_u64(), v["msgid"].as_u64()),
            (Some(1), Some(0)),
            "{v}"
        );
        let text = v["frame"].as_str().unwrap();
        let bytes: Vec<u8> = (0..text.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&text[i..i + 2], 16).unwrap())
            .collect();
        assert!(FrameRef::parse(&bytes).is_ok(), "{v}");
    }
}

/// A peer behind a UDP input is known by its valid frames. A stranger's garbage datagram,
/// and its frame claiming the board's system id, teach the input nothing: what the router
/// has for the link keeps going to the peer, and the stranger receives none of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn garbage_or_a_spoofed_frame_on_a_udp_input_does_not_divert_its_traffic() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/divert/status");
    let (hb, _h) = collect(&session, "mavlink/1/1/HEARTBEAT");
    let udp_port = free_port();
    let _board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let extra =
        format!("[[input.mavlink_udp]]\nname = \"companion\"\nlisten = \"127.0.0.1:{udp_port}\"\n");
    let gw = Gateway::start(&config("divert", &link, port, "", &extra));
    wait_alive(&session, "divert").await;
    wait_until(30, "the board's heartbeats", || hb.len() > 2).await;
    let companion = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    companion
        .send_to(heartbeat(0, 2, 1, 0xc0).as_bytes(), ("127.0.0.1", udp_port))
        .await
        .unwrap();
    // The board's frames now come to the companion.
    let (d, _) = recv_datagram(&companion).await;
    assert_eq!(FrameRef::parse(&d).unwrap().header().sysid, 1);
    let stranger = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let junk = garbage(64, 9);
    stranger
        .send_to(&junk, ("127.0.0.1", udp_port))
        .await
        .unwrap();
    stranger
        .send_to(
            heartbeat(0, 1, 1, 0xbad).as_bytes(),
            ("127.0.0.1", udp_port),
        )
        .await
        .unwrap();
    wait_until(30, "the stranger's datagrams taken in", || {
        last_status(&status).is_some_and(|s| {
            let l = &s["links"]["companion"];
            l["garbage_bytes"].as_u64() >= Some(junk.len() as u64)
                && l["refused_not_board"].as_u64() >= Some(1)
        })
    })
    .await;
    // Whatever the router writes on the link from now on goes to the companion.
    for _ in 0..10 {
        let (d, _) = recv_datagram(&companion).await;
        assert_eq!(FrameRef::parse(&d).unwrap().header().sysid, 1);
    }
    let mut buf = [0u8; 2048];
    assert!(
        stranger.try_recv_from(&mut buf).is_err(),
        "the stranger received the link's traffic"
    );
    gw.stop().await;
}

/// Deny by default: a ground station on a forwarding endpoint not listed in
/// `[command] commands_from` sends an ARM command to the board: it is not routed (counted as
/// `commands_denied`), while its heartbeat sent after it still reaches the board.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_ground_stations_command_is_not_routed_to_the_board_unless_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/deny/status");
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let extra = format!("[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n");
    let gw = Gateway::start(&config("deny", &link, port, "", &extra));
    wait_alive(&session, "deny").await;
    let (_, from) = recv_datagram(&gcs).await;
    let arm = encode(
        9,
        255,
        190,
        &salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
            command: salvage::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    let after = heartbeat(10, 255, 190, 0xa1);
    gcs.send_to(arm.as_bytes(), from).await.unwrap();
    gcs.send_to(after.as_bytes(), from).await.unwrap();
    wait_until(
        30,
        "the heartbeat sent after the command at the board",
        || board.received(after.as_bytes()).is_some(),
    )
    .await;
    assert_eq!(
        board.received(arm.as_bytes()),
        None,
        "the command reached the board"
    );
    wait_until(30, "the denied command counted", || {
        last_status(&status)
            .is_some_and(|s| s["links"]["qgc"]["commands_denied"].as_u64() >= Some(1))
    })
    .await;
    gw.stop().await;
}
