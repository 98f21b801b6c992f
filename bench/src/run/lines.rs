//! The serial lines of a virtual board as the bench relays and listens to them: the NMEA backup
//! line (plant end to board end, counted on the way) and the board's telemetry line; [`Taps`],
//! the tasks that listen on a run's lines and what they count.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use bench::board::telemetry::StatusTexts;
use tokio::io::AsyncReadExt;
use tokio::task::JoinHandle;
use transport::{FarEndHold, Pty};

use super::gateway;
use super::records::NmeaCounts;

/// At the end of a run, how long the NMEA relay may take to pass the last bytes the plant wrote
/// before the bench counts without them (a guard against a stuck pty, not an expected delay).
const NMEA_DRAIN: Duration = Duration::from_secs(10);

/// At the end of a run, how long the reader of a virtual board's telemetry line may take to
/// read the line to its end once the board has exited (a guard, as [`NMEA_DRAIN`]).
const MAVLINK_DRAIN: Duration = Duration::from_secs(10);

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
    /// The bench's hold on the virtual board's end of its telemetry line, dropped once the
    /// board has exited ([`Taps::board_exited`]): the line's task then reads what the board
    /// wrote to its last byte, and sees the line end.
    board_line_hold: Option<FarEndHold>,
    /// `mavlink_task` is the virtual board's own reader (no gateway): it ends at the line's end.
    reader_ends: bool,
    /// The board has exited and its line was let end.
    board_line_released: bool,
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

    /// Takes the hold on the virtual board's telemetry line (`line`, the bench's end), to be let
    /// go when the board has exited. `own_reader`: the line's task will be [`drain_reader`]
    /// (no gateway), which ends at the line's end; the relay to a gateway does not.
    pub(super) fn hold_board_line(&mut self, line: &mut Pty, own_reader: bool) {
        self.board_line_hold = line.take_far_end_hold();
        self.reader_ends = own_reader;
    }

    /// The virtual board has exited (its descriptors are closed): its telemetry line ends once
    /// the bench has read it.
    pub(super) fn board_exited(&mut self) {
        self.board_line_released = self.board_line_hold.take().is_some();
    }

    /// Ends the board's telemetry line's task and counts the bytes it read. The virtual board's
    /// own reader is let read the line to its end first (the board's last `STATUSTEXT`s may
    /// still be in the pty when it has exited); the relay to the gateway is ended here, after
    /// the gateway has stopped (the gateway's end of the line stays open until then).
    pub(super) async fn end_mavlink(&mut self) -> u64 {
        if let Some(mut t) = self.mavlink_task.take() {
            if self.reader_ends
                && self.board_line_released
                && tokio::time::timeout(MAVLINK_DRAIN, &mut t).await.is_err()
            {
                eprintln!(
                    "warning: the board's telemetry line was not read to its end within {} s",
                    MAVLINK_DRAIN.as_secs()
                );
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    // One thread: the board has written and exited before the reader task first runs, so
    // ending the task at once would count nothing.
    #[tokio::test(flavor = "current_thread")]
    async fn the_line_of_a_board_that_has_exited_is_read_to_its_end() {
        let mut line = Pty::open().unwrap();
        let mut taps = Taps::default();
        taps.hold_board_line(&mut line, true);
        let sent = vec![0x55u8; 3000];
        std::fs::OpenOptions::new()
            .write(true)
            .open(line.path())
            .unwrap()
            .write_all(&sent)
            .unwrap();
        taps.mavlink_task = Some(tokio::spawn(drain_reader(
            line,
            taps.mavlink_bytes.clone(),
            taps.board_texts.clone(),
        )));
        taps.board_exited();
        assert_eq!(taps.end_mavlink().await, sent.len() as u64);
    }
}
