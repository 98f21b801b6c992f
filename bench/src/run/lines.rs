//! The serial lines of a virtual board as the bench relays and listens to them: the NMEA backup
//! line (plant end to board end, counted on the way) and the board's telemetry line.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::AsyncReadExt;
use transport::Pty;

use super::records::NmeaCounts;

/// At the end of a run, how long the NMEA relay may take to pass the last bytes the plant wrote
/// before the bench counts without them (a guard against a stuck pty, not an expected delay).
pub(super) const NMEA_DRAIN: Duration = Duration::from_secs(10);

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
    count: Arc<std::sync::atomic::AtomicU64>,
    texts: Arc<Mutex<bench::board::telemetry::StatusTexts>>,
) {
    let mut buf = [0u8; 4096];
    loop {
        match port.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => {
                count.fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
                if let Ok(mut t) = texts.lock() {
                    t.push(&buf[..n]);
                }
            }
        }
    }
}
