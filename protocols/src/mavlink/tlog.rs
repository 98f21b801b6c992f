//! `.tlog` telemetry logs (QGroundControl, MAVProxy, Mission Planner), sans-IO.
//!
//! A tlog is a sequence of records, each an 8-byte big-endian UNIX timestamp in microseconds
//! followed by one raw MAVLink frame, with no length field and no file header: the frame's own
//! header gives its length.
//!
//! [`TlogReader`] is streaming (push bytes, take records, `None` is "incomplete") and total.
//! It frames records by the MAVLink header only; checksums are the
//! [`Scanner`](super::scanner::Scanner)'s or [`FrameRef::parse`]'s business. When a record does
//! not start with a frame it moves on a byte at a time until it finds a start byte 8 bytes on
//! whose timestamp is within a day of the last good one, and counts the bytes it skipped.

use super::frame::{self, FrameRef, Peek};

/// Length of a record's timestamp.
pub const TIMESTAMP_LEN: usize = 8;
/// When resynchronising, how far (microseconds) a timestamp may be from the last good one.
pub const RESYNC_WINDOW_US: u64 = 86_400_000_000;

/// One record: when it was logged, and the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record<'a> {
    /// UNIX time in microseconds.
    pub timestamp_us: u64,
    /// The frame (framed, not checked).
    pub frame: FrameRef<'a>,
}

/// Counts of a [`TlogReader`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TlogCounts {
    /// Records returned.
    pub records: u64,
    /// Bytes skipped while looking for a record (including a truncated last record).
    pub skipped_bytes: u64,
}

/// Appends one record to `out`.
pub fn append_record(out: &mut Vec<u8>, timestamp_us: u64, frame: FrameRef<'_>) {
    out.extend_from_slice(&timestamp_us.to_be_bytes());
    out.extend_from_slice(frame.as_bytes());
}

/// A streaming tlog reader. See the [module docs](self).
#[derive(Debug, Default, Clone)]
pub struct TlogReader {
    buf: Vec<u8>,
    pos: usize,
    ended: bool,
    last_timestamp: Option<u64>,
    counts: TlogCounts,
}

impl TlogReader {
    /// A reader with nothing buffered.
    pub fn new() -> TlogReader {
        TlogReader::default()
    }

    /// Appends input (drops what was consumed before).
    pub fn push(&mut self, bytes: &[u8]) {
        if self.pos > 0 {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Marks the end of the input: a truncated last record is then skipped (and counted).
    pub fn finish(&mut self) {
        self.ended = true;
    }

    /// Counts so far.
    pub fn counts(&self) -> TlogCounts {
        self.counts
    }

    /// The next record, or `None` when more input is needed (or, after
    /// [`finish`](TlogReader::finish), when the input is exhausted).
    pub fn next_record(&mut self) -> Option<Record<'_>> {
        loop {
            let rest = &self.buf[self.pos..];
            if rest.len() <= TIMESTAMP_LEN {
                if self.ended {
                    self.counts.skipped_bytes += rest.len() as u64;
                    self.pos = self.buf.len();
                }
                return None;
            }
            let timestamp_us = u64::from_be_bytes(rest[..TIMESTAMP_LEN].try_into().ok()?);
            let plausible = self
                .last_timestamp
                .is_none_or(|last| timestamp_us.abs_diff(last) <= RESYNC_WINDOW_US);
            let peek = frame::peek(&rest[TIMESTAMP_LEN..]);
            match peek {
                Peek::Frame(n) if plausible => {
                    if rest.len() < TIMESTAMP_LEN + n {
                        if self.ended {
                            self.skip();
                            continue;
                        }
                        return None;
                    }
                    let start = self.pos + TIMESTAMP_LEN;
                    self.pos = start + n;
                    self.last_timestamp = Some(timestamp_us);
                    self.counts.records += 1;
                    return Some(Record {
                        timestamp_us,
                        frame: FrameRef::new_unchecked(&self.buf[start..start + n]),
                    });
                }
                Peek::Incomplete if !self.ended => return None,
                _ => self.skip(),
            }
        }
    }

    fn skip(&mut self) {
        self.pos += 1;
        self.counts.skipped_bytes += 1;
    }
}

/// Reads a whole tlog at once: `(timestamp_us, frame)` for every record, and the counts.
pub fn read_all(bytes: &[u8]) -> (Vec<(u64, frame::RawFrame)>, TlogCounts) {
    let mut reader = TlogReader::new();
    reader.push(bytes);
    reader.finish();
    let mut records = Vec::new();
    while let Some(r) = reader.next_record() {
        records.push((r.timestamp_us, r.frame.to_owned()));
    }
    (records, reader.counts())
}
