//! Field logs after the trial: which kind a file is (from its content), what is in it
//! (`gateway info`), and conversions between the ecosystem's formats and MCAP recordings of the
//! live gateway's shape (`gateway convert`).
//!
//! * [`kind`]: MCAP, `.tlog`, candump `-l` and raw NMEA 0183 recognised from their first bytes.
//! * [`layout`]: the encodings, schema names, JSON and attachments of a gateway recording (its
//!   topics are [`crate::topics`]).
//! * [`info`]: a sans-IO [`info::Inspector`] fed message by message, and [`info::describe`],
//!   the streaming driver over files of any kind.
//! * [`convert`]: `.tlog` and candump to and from MCAP, NMEA 0183 captures to MCAP, MCAP to
//!   MCAP by time range and topics.
//! * [`nmea`]: an NMEA capture's times, from its sentences' own UTC fields.
//!
//! Every reader streams (memory bounded whatever the file size): MCAP through
//! [`logbook::reader`], the other kinds through the `protocols` codecs fed in blocks.

pub mod convert;
pub mod info;
pub mod kind;
pub mod layout;
pub mod nmea;

pub use kind::{LogKind, detect};

use std::io::Read;
use std::path::{Path, PathBuf};

/// A log that could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum LogsError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is none of the kinds this tool reads.
    #[error(
        "{path}: not a log this tool reads (MCAP, .tlog, candump -l, NMEA 0183); it starts with {head}"
    )]
    NotALog {
        /// The file.
        path: PathBuf,
        /// Its first bytes, shown.
        head: String,
    },
    /// An MCAP file that could not be read or written.
    #[error(transparent)]
    Mcap(#[from] logbook::LogError),
    /// A request that cannot be met (a conversion between two kinds, a filter matching
    /// nothing, an argument out of range).
    #[error("{0}")]
    Invalid(String),
}

/// Block size of the streaming readers.
pub const BLOCK: usize = 64 * 1024;

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LogsError + '_ {
    move |source| LogsError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Longer lines are cut here (an NMEA sentence is 82 bytes at most).
const MAX_LINE: usize = 1024;

/// Each line of `input` in order, without its line end (empty lines left out), with its
/// length on the wire (CR LF counted).
pub(crate) fn for_each_line(
    input: &Path,
    mut each: impl FnMut(&[u8], u64) -> Result<(), LogsError>,
) -> Result<(), LogsError> {
    let mut line = Vec::new();
    let mut one = |line: &[u8]| {
        let l = line.strip_suffix(b"\r").unwrap_or(line);
        if l.is_empty() {
            return Ok(());
        }
        each(l, l.len() as u64 + 2)
    };
    for_each_block(input, |b| {
        for &byte in b {
            if byte == b'\n' {
                one(&line)?;
                line.clear();
            } else if line.len() < MAX_LINE {
                line.push(byte);
            }
        }
        Ok(())
    })?;
    if !line.is_empty() {
        one(&line)?;
    }
    Ok(())
}

/// Feeds `path` to `each` in blocks of [`BLOCK`] bytes (memory bounded whatever its size).
pub(crate) fn for_each_block(
    path: &Path,
    mut each: impl FnMut(&[u8]) -> Result<(), LogsError>,
) -> Result<(), LogsError> {
    let mut f = std::fs::File::open(path).map_err(io_err(path))?;
    let mut buf = vec![0u8; BLOCK];
    loop {
        let n = match f.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(io_err(path)(e)),
        };
        each(&buf[..n])?;
    }
}

/// A time on the command line: an offset from the start of the recording (`90s`, `1m30s`,
/// `0`) or a UTC time (`2026-12-17T05:00:00Z`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeArg {
    /// From the recording's first message.
    Offset(std::time::Duration),
    /// Nanoseconds since the epoch.
    Utc(u64),
}

impl std::str::FromStr for TimeArg {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim() == "0" {
            return Ok(TimeArg::Offset(std::time::Duration::ZERO));
        }
        if let Ok(d) = humantime::parse_duration(s) {
            return Ok(TimeArg::Offset(d));
        }
        match humantime::parse_rfc3339_weak(s) {
            Ok(t) => {
                let ns = t
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_err(|_| format!("{s}: before 1970"))?
                    .as_nanos();
                Ok(TimeArg::Utc(
                    u64::try_from(ns).map_err(|_| format!("{s}: too far"))?,
                ))
            }
            Err(_) => Err(format!(
                "{s}: neither an offset from the start (90s, 1m30s) nor a UTC time \
                 (2026-12-17T05:00:00Z)"
            )),
        }
    }
}

impl TimeArg {
    /// Nanoseconds since the epoch, offsets counted from `start`.
    pub fn resolve(self, start: u64) -> u64 {
        match self {
            TimeArg::Offset(d) => {
                start.saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            }
            TimeArg::Utc(t) => t,
        }
    }
}

/// The time of the first message of the logs at `paths` (MCAP files and folders as one
/// recording, or one `.tlog` or candump log); `None` for a log without times.
pub fn first_time(paths: &[PathBuf]) -> Result<Option<u64>, LogsError> {
    let Some(first) = paths.first() else {
        return Ok(None);
    };
    let kind = if first.is_dir() {
        LogKind::Mcap
    } else {
        detect(first)?
    };
    match kind {
        LogKind::Mcap => Ok(logbook::Recording::open(paths)?.time_range().map(|r| r.0)),
        LogKind::Tlog => {
            let mut reader = protocols::mavlink::TlogReader::new();
            let mut t = None;
            let mut f = std::fs::File::open(first).map_err(io_err(first))?;
            let mut buf = vec![0u8; BLOCK];
            while t.is_none() {
                let n = f.read(&mut buf).map_err(io_err(first))?;
                if n == 0 {
                    reader.finish();
                } else {
                    reader.push(&buf[..n]);
                }
                t = reader.next_record().map(|r| r.timestamp_us * 1000);
                if n == 0 {
                    break;
                }
            }
            Ok(t)
        }
        LogKind::Candump => {
            let mut dec = protocols::candump::Decoder::new();
            let mut f = std::fs::File::open(first).map_err(io_err(first))?;
            let mut buf = vec![0u8; BLOCK];
            loop {
                let n = f.read(&mut buf).map_err(io_err(first))?;
                if n == 0 {
                    return Ok(dec
                        .finish()
                        .map(|e| e.timestamp.secs * 1_000_000_000 + u64::from(e.timestamp.nanos)));
                }
                dec.push(&buf[..n]);
                if let Some(e) = dec.next_entry() {
                    return Ok(Some(
                        e.timestamp.secs * 1_000_000_000 + u64::from(e.timestamp.nanos),
                    ));
                }
            }
        }
        LogKind::Nmea => Ok(None),
    }
}
