//! The serial lines of a virtual board as the bench relays and listens to them: the NMEA backup
//! line (plant end to board end, counted on the way) and the board's telemetry line; [`Taps`],
//! the tasks that listen on a run's lines and what they count.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use bench::board::telemetry::StatusTexts;
use tokio::io::AsyncReadExt;
use tokio::task::JoinHandle;
use transport::Pty;

use super::gateway;
use super::records::NmeaCounts;

/// At the end of a run, how long the NMEA relay may take to pass the last bytes the plant wrote
/// before the bench counts without them (a guard against a stuck pty, not an expected delay).
const NMEA_DRAIN: Duration = Duration::from_secs(10);

/// What the bench hears on the board's lines and on the ground station's socket: the tasks
/// that listen, and what they count.
#[derive(Default)]
pub(super) struct Taps {
    /// Bytes the board sent on its MAVLink line.
    pub(super) mavlink_bytes: Arc<AtomicU64>,
    /// The board's `STATUSTEXT`s, from its line or through the gateway.
    pub(super) board_texts: Arc<Mutex<StatusTexts>>,
    /// The NMEA line as the board's end gets it.
    pub(super) nmea: Arc<Mutex<NmeaCounts>>,
    /// The radio line and the gateway's forward endpoint (`--gateway`).
    pub(super) radio: gateway::Shared,
    /// The reader of the board's telemetry line, or with `--gateway` the relay to the gateway.
    pub(super) mavlink_task: Option<JoinHandle<()>>,
    /// The NMEA relay (virtual mode).
    pub(super) nmea_task: Option<JoinHandle<()>>,
    /// The ground station behind the gateway's forward endpoint.
    pub(super) collect_task: Option<JoinHandle<()>>,
}

impl Taps {
    /// Ends the NMEA relay once it has passed the `plant_wrote` bytes the plant wrote (or
    /// [`NMEA_DRAIN`] is over), and counts what arrived.
    pub(super) async fn end_nmea(&mut self, plant_wrote: u64) -> NmeaCounts {
        if let Some(t) = self.nmea_task.take() {
            // Every byte the plant wrote crosses the relay before the count is taken (in lockstep
            // the board has read them all already; in real time some may still be in the ptys).
            let relayed = || self.nmea.lock().map(|c| c.bytes).unwrap_or(u64::MAX);
            let give_up = tokio::time::Instant::now() + NMEA_DRAIN;
            while relayed() < plant_wrote && tokio::time::Instant::now() < give_up {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            if relayed() < plant_wrote {
                eprintln!(
                    "warning: the NMEA relay passed {} of the {} bytes the plant wrote within {} s",
                    relayed(),
                    plant_wrote,
                    NMEA_DRAIN.as_secs()
                );
            }
            t.abort();
        }
        self.nmea.lock().map(|c| *c).unwrap_or_default()
    }

    /// Ends the board's telemetry line's task and counts the bytes it read.
    pub(super) fn end_mavlink(&mut self) -> u64 {
        if let Some(t) = self.mavlink_task.take() {
            t.abort();
        }
        self.mavlink_bytes.load(Ordering::Relaxed)
    }

    /// The board's texts and the controller events they announced (their names), in order.
    pub(super) fn board_texts(&self) -> (Vec<String>, Vec<&'static str>) {
        self.board_texts
            .lock()
            .map(|t| (t.texts().to_vec(), t.events().to_vec()))
            .unwrap_or_default()
    }
}

/// Copies the bytes of one pty master to another (the NMEA line: the plant's end to the
/// board's end), decoding them on the way to count what arrives intact. Ends when `stop` is
/// set and the line has been quiet.
pub(super) async fn pipe(from: Pty, to: Pty, counts: Arc<Mutex<NmeaCounts>>) {
    let (mut a, mut b) = (from, to);
    // Reading and counting never wait for the board's end: a board that has stopped reading
    // (it ends on the plant's Stopping heartbeat, which can overtake the bench's relay now that
    // the bench is off the lockstep path) must not stop the count of what the plant sent.
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<Vec<u8>>();
    let reader = async move {
        let mut buf = [0u8; 4096];
        let mut d = protocols::nmea::Decoder::new();
        loop {
            match a.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    d.push(&buf[..n]);
                    while d.next_sentence().is_some() {}
                    let st = *d.stats();
                    if let Ok(mut c) = counts.lock() {
                        c.bytes += n as u64;
                        c.sentences = st.decoded;
                        c.bad_checksum = st.bad_checksum;
                        c.malformed = st.malformed;
                    }
                    if tx.send(buf[..n].to_vec()).is_err() {
                        return;
                    }
                }
            }
        }
    };
    let writer = async move {
        while let Some(bytes) = rx.recv().await {
            if tokio::io::AsyncWriteExt::write_all(&mut b, &bytes)
                .await
                .is_err()
            {
                // The board's end is gone: keep draining so the reader goes on counting.
                while rx.recv().await.is_some() {}
                return;
            }
        }
    };
    tokio::join!(reader, writer);
}

/// Reads (and counts) what the board sends on its telemetry line until the line closes,
/// keeping its `STATUSTEXT`s.
pub(super) async fn drain_reader(
    mut port: impl tokio::io::AsyncRead + Unpin,
    count: Arc<AtomicU64>,
    texts: Arc<Mutex<StatusTexts>>,
) {
    let mut buf = [0u8; 4096];
    loop {
        match port.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => {
                count.fetch_add(n as u64, Ordering::Relaxed);
                if let Ok(mut t) = texts.lock() {
                    t.push(&buf[..n]);
                }
            }
        }
    }
}
