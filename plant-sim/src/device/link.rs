//! The truth link: what `plant-sim` tells the bench apart from the bus (ground truth, events,
//! timing), as a stream of records over a loopback TCP connection the bench listens on.
//!
//! Each record is a tag byte then its body:
//! * `0x01` step: the plant time (u64 ns) and the [`StateVector`] (8 f64), little-endian,
//!   72 bytes, once per plant step, so the bench's judge sees every step as in `bench sim`;
//! * `0x02` message: a u32 little-endian length and that many bytes of JSON, one [`Report`].
//!
//! [`Decoder`] reads them back from any chunking of the stream.

use super::DeviceStats;
use crate::events::{DeviceEvent, Event};
use crate::model::{NX, StateVector};
use crate::plant::Truth;
use protocols::time::SimTime;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Tag of a step record.
pub const TAG_STEP: u8 = 0x01;
/// Tag of a JSON message.
pub const TAG_MESSAGE: u8 = 0x02;
/// Largest JSON message a decoder accepts.
pub const MAX_MESSAGE: usize = 1 << 20;
const STEP_BODY: usize = 8 + 8 * NX;

/// Percentiles of a set of durations, ns.
#[derive(Debug, Clone, Copy, PartialEq, Default, JsonSchema, Serialize, Deserialize)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median, ns.
    pub p50: u64,
    /// 99th percentile, ns.
    pub p99: u64,
    /// Largest, ns.
    pub max: u64,
}

impl Percentiles {
    /// From samples (sorted in place).
    pub fn of(samples: &mut [u64]) -> Percentiles {
        if samples.is_empty() {
            return Percentiles::default();
        }
        samples.sort_unstable();
        let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
        Percentiles {
            count: samples.len() as u64,
            p50: at(0.5),
            p99: at(0.99),
            max: samples[samples.len() - 1],
        }
    }
}

/// The wall-clock figures of a run.
#[derive(Debug, Clone, Copy, PartialEq, Default, JsonSchema, Serialize, Deserialize)]
pub struct Timing {
    /// `lockstep` or `realtime`.
    pub realtime: bool,
    /// Wall-clock duration of the run, s.
    pub wall_seconds: f64,
    /// Plant time over wall time.
    pub speed: f64,
    /// Lockstep: a Sync and a round trip after every step (`plant-sim --per-step`), not only
    /// at the instants something crosses the bus.
    #[serde(default)]
    pub per_step: bool,
    /// Real time: the plant's thread runs under `SCHED_FIFO` (it asks; a process without the
    /// privilege is refused and runs under the default policy).
    #[serde(default)]
    pub sched_fifo: bool,
    /// Real time: the plant's memory is locked (`mlockall`), so no page fault waits on a disk.
    #[serde(default)]
    pub memory_locked: bool,
    /// Execution time of the plant's work between two sends on the bus (per step in real time
    /// and per-step lockstep; event-driven, the steps to the next instant and its frames), ns.
    pub step_exec: Percentiles,
    /// Real time: lateness of each step's frames against the ideal 1 kHz grid, ns.
    pub send_jitter: Percentiles,
    /// Real time: steps that finished after the next step's deadline.
    pub overruns: u64,
    /// Lockstep: wall time from Sync sent to the matching command received, ns; its count is
    /// the round trips of the run.
    pub round_trip: Percentiles,
    /// Lockstep: steps whose command did not come within the wall-clock timeout.
    pub answer_timeouts: u64,
}

/// One JSON message of the truth link.
// `End` is the large one and goes once per run: boxing it would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, JsonSchema, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Report {
    /// The first record: what runs.
    Hello {
        /// Scenario name.
        scenario: String,
        /// Seed in use.
        seed: u64,
        /// Whether the plant runs on the wall clock.
        realtime: bool,
    },
    /// Ground truth at the truth rate.
    Truth(Truth),
    /// A plant event.
    Event(Event),
    /// A device event (fail-safe).
    Device(DeviceEvent),
    /// The last records: the counts, the timing and the final truth.
    End {
        /// The device's counts.
        stats: DeviceStats,
        /// Wall-clock figures.
        timing: Timing,
        /// The state at the end.
        truth: Truth,
        /// The hosted bus's drop counts (`plant-sim --host-bus`), else absent.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        bus: Option<HubReport>,
    },
    /// First on the link when the plant hosts the CAN bus (`--host-bus`): its address,
    /// `socketcand:HOST:PORT/BUS`, for the board and the bench to join.
    Bus {
        /// The address.
        address: String,
    },
}

/// What a bus hosted by the plant dropped.
#[derive(Debug, Clone, PartialEq, Eq, JsonSchema, Serialize, Deserialize)]
pub struct HubReport {
    /// Frames dropped for any member.
    pub dropped: u64,
    /// Each member's drops, by peer address (`local` for the plant's own member).
    pub members: Vec<MemberDrops>,
    /// TCP members that had not read the bus to its end and closed their connection when
    /// the plant stopped waiting (0: every member has every frame delivered to it).
    #[serde(default)]
    pub unclosed: usize,
}

/// One member's drops on a hosted bus.
#[derive(Debug, Clone, PartialEq, Eq, JsonSchema, Serialize, Deserialize)]
pub struct MemberDrops {
    /// The member's TCP peer address.
    pub peer: String,
    /// Frames it lost because its queue was full.
    pub dropped: u64,
}

/// Appends a step record.
pub fn put_step(out: &mut Vec<u8>, time: SimTime, x: &StateVector) {
    out.push(TAG_STEP);
    out.extend_from_slice(&time.as_nanos().to_le_bytes());
    for v in x {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Appends a message record.
pub fn put_report(out: &mut Vec<u8>, report: &Report) {
    out.push(TAG_MESSAGE);
    let at = out.len();
    out.extend_from_slice(&[0; 4]);
    // Serialising these plain types into a Vec cannot fail.
    let _ = serde_json::to_writer(&mut *out, report);
    let len = (out.len() - at - 4) as u32;
    out[at..at + 4].copy_from_slice(&len.to_le_bytes());
}

/// A decoded record.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A plant step.
    Step(SimTime, StateVector),
    /// A message.
    Report(Box<Report>),
}

/// Why the stream is unreadable (the link then ends).
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A tag byte no record has.
    #[error("truth link: unknown record tag 0x{0:02x}")]
    Tag(u8),
    /// A message longer than [`MAX_MESSAGE`].
    #[error("truth link: message of {0} bytes is too long")]
    TooLong(usize),
    /// A message that is not a [`Report`].
    #[error("truth link: bad message: {0}")]
    Json(#[from] serde_json::Error),
}

/// Reads records from the stream's bytes.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    pos: usize,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Adds received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.pos > 0 && self.pos == self.buf.len() {
            self.buf.clear();
            self.pos = 0;
        } else if self.pos > 64 * 1024 {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete record, `Ok(None)` when more bytes are needed.
    pub fn next_record(&mut self) -> Result<Option<Record>, LinkError> {
        let rest = &self.buf[self.pos..];
        let Some(&tag) = rest.first() else {
            return Ok(None);
        };
        match tag {
            TAG_STEP => {
                if rest.len() < 1 + STEP_BODY {
                    return Ok(None);
                }
                let b = &rest[1..1 + STEP_BODY];
                let word = |i: usize| {
                    let mut w = [0u8; 8];
                    w.copy_from_slice(&b[i * 8..i * 8 + 8]);
                    w
                };
                let t = SimTime::from_nanos(u64::from_le_bytes(word(0)));
                let mut x = [0.0; NX];
                for (i, v) in x.iter_mut().enumerate() {
                    *v = f64::from_le_bytes(word(i + 1));
                }
                self.pos += 1 + STEP_BODY;
                Ok(Some(Record::Step(t, x)))
            }
            TAG_MESSAGE => {
                if rest.len() < 5 {
                    return Ok(None);
                }
                let len = u32::from_le_bytes([rest[1], rest[2], rest[3], rest[4]]) as usize;
                if len > MAX_MESSAGE {
                    return Err(LinkError::TooLong(len));
                }
                if rest.len() < 5 + len {
                    return Ok(None);
                }
                let r: Report = serde_json::from_slice(&rest[5..5 + len])?;
                self.pos += 5 + len;
                Ok(Some(Record::Report(Box::new(r))))
            }
            other => Err(LinkError::Tag(other)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_in_any_chunking() {
        let mut out = Vec::new();
        let x = [1.0, -2.5, 3.0, 0.0, 5.0, 6.0, 7.0, f64::MAX];
        put_step(&mut out, SimTime::from_nanos(42), &x);
        let hello = Report::Hello {
            scenario: "s".into(),
            seed: 7,
            realtime: false,
        };
        put_report(&mut out, &hello);
        put_step(&mut out, SimTime::from_nanos(43), &x);
        for chunk in [1, 3, 7, 1000] {
            let mut d = Decoder::new();
            let mut got = Vec::new();
            for c in out.chunks(chunk) {
                d.push(c);
                while let Some(r) = d.next_record().unwrap() {
                    got.push(r);
                }
            }
            assert_eq!(
                got,
                vec![
                    Record::Step(SimTime::from_nanos(42), x),
                    Record::Report(Box::new(hello.clone())),
                    Record::Step(SimTime::from_nanos(43), x),
                ]
            );
        }
        let mut d = Decoder::new();
        d.push(&[0x7f]);
        assert!(matches!(d.next_record(), Err(LinkError::Tag(0x7f))));
    }
}
