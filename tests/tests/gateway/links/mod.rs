//! The gateway's links over real transports: the TCP server forward endpoint (each client its
//! own router link), frames of unknown message ids forwarded untouched, a signed board, MAVLink
//! over UDP and TCP inputs, a Zenoh router that goes away and comes back, baud probing, MCAP
//! rotation and NMEA source timestamps.
//!
//! The board is played by the test on a pty; ground stations are loopback sockets of the
//! test. No test asserts on timing: every wait is for a condition, with a generous timeout that
//! only turns a hang into a failure.

mod baud;
mod forward;
mod inputs;
mod nmea;
mod rotation;
mod router;
mod signing;
mod trust;

use crate::support;

use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::signing::SignatureBlock;
use protocols::mavlink::{
    FrameRef, Header, RawFrame, Scanner, Signer, SigningKey, Timestamp, Verdict, Verifier, Version,
};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use support::board::*;
use support::*;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWriteExt};

const KEY: [u8; 32] = [0x5a; 32];
const KEY_HEX: &str = "5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a";
/// A gateway configuration: the radio on `pty`, Zenoh connecting to the test's peer on
/// `port`, and `extra` TOML (more `[command]` keys first, then input tables, forward
/// endpoints, `[output.mcap]`, ...).
fn config(name: &str, pty: &Path, port: u16, radio_extra: &str, extra: &str) -> String {
    let rest = format!("[command]\nretry_ms = 300\nretries = 2\n{extra}");
    radio_config(name, pty, radio_extra, &rest, 100, port)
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

/// Bytes with no MAVLink start byte in them: noise as a wrong baud rate gives it.
fn garbage(n: usize, salt: u8) -> Vec<u8> {
    (0..n)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(salt) % 0xf0)
        .collect()
}
