//! Which kind of log a file is, from its content (never its name): the MCAP magic; a `.tlog`'s
//! records (a plausible big-endian microsecond timestamp, then a MAVLink frame, twice in a row);
//! candump `-l` lines; NMEA 0183 sentences. Anything else is refused with its first bytes shown.

use super::{LogsError, io_err};
use std::io::Read;
use std::path::Path;

/// A kind of log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum LogKind {
    /// MCAP.
    Mcap,
    /// MAVLink telemetry log (QGroundControl, MAVProxy, mavlink-router).
    Tlog,
    /// candump `-l` log (can-utils, python-can).
    Candump,
    /// Raw NMEA 0183 capture.
    Nmea,
}

impl LogKind {
    /// Its name, as the tool shows it.
    pub fn name(self) -> &'static str {
        match self {
            LogKind::Mcap => "MCAP",
            LogKind::Tlog => "tlog",
            LogKind::Candump => "candump",
            LogKind::Nmea => "NMEA 0183",
        }
    }
}

impl std::fmt::Display for LogKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How much of a file is looked at.
pub const SNIFF_BYTES: usize = 4096;

/// Timestamps a tlog may carry: 2000-01-01 to 2100-01-01, in microseconds.
const TLOG_US: std::ops::Range<u64> = 946_684_800_000_000..4_102_444_800_000_000;

/// The kind of the file at `path`.
pub fn detect(path: &Path) -> Result<LogKind, LogsError> {
    let mut f = std::fs::File::open(path).map_err(io_err(path))?;
    if f.metadata().map_err(io_err(path))?.is_dir() {
        return Err(LogsError::Invalid(format!(
            "{}: a folder (only MCAP recordings are read from folders)",
            path.display()
        )));
    }
    let mut head = Vec::with_capacity(SNIFF_BYTES);
    (&mut f)
        .take(SNIFF_BYTES as u64)
        .read_to_end(&mut head)
        .map_err(io_err(path))?;
    let at_end = head.len() < SNIFF_BYTES;
    detect_bytes(&head, at_end).ok_or_else(|| LogsError::NotALog {
        path: path.to_owned(),
        head: show(&head),
    })
}

/// The kind of a file starting with `head` (`at_end`: the file is no longer than that).
pub fn detect_bytes(head: &[u8], at_end: bool) -> Option<LogKind> {
    if logbook::reader::is_mcap(head) {
        return Some(LogKind::Mcap);
    }
    if is_tlog(head, at_end) {
        return Some(LogKind::Tlog);
    }
    let lines = complete_lines(head, at_end);
    if !lines.is_empty()
        && lines
            .iter()
            .all(|l| protocols::candump::LogEntry::parse(l).is_ok())
    {
        return Some(LogKind::Candump);
    }
    if is_nmea(&lines) {
        return Some(LogKind::Nmea);
    }
    None
}

/// Two records in a row (or one that fills a short file), from the first byte on, with
/// plausible timestamps.
fn is_tlog(head: &[u8], at_end: bool) -> bool {
    let mut reader = protocols::mavlink::TlogReader::new();
    reader.push(head);
    if at_end {
        reader.finish();
    }
    let mut records = 0;
    while records < 2 {
        let Some(r) = reader.next_record() else {
            break;
        };
        if !TLOG_US.contains(&r.timestamp_us) {
            return false;
        }
        records += 1;
    }
    let whole = reader.counts().skipped_bytes == 0;
    whole && (records == 2 || (records == 1 && at_end))
}

/// The lines of `head` that are whole (the last one only if the file ends there), blank ones
/// left out.
fn complete_lines(head: &[u8], at_end: bool) -> Vec<&[u8]> {
    let mut lines: Vec<&[u8]> = head.split(|&b| b == b'\n').collect();
    if !at_end {
        lines.pop();
    }
    lines
        .into_iter()
        .map(|l| l.strip_suffix(b"\r").unwrap_or(l))
        .filter(|l| !l.iter().all(u8::is_ascii_whitespace))
        .collect()
}

/// Sentences, allowing a capture that starts in the middle of one: every line after the first
/// parses, and there is at least one.
fn is_nmea(lines: &[&[u8]]) -> bool {
    let ok = |l: &&[u8]| protocols::nmea::Sentence::parse(l).is_ok();
    match lines {
        [] => false,
        [one] => ok(one),
        [first, rest @ ..] => (ok(first) || !first.starts_with(b"$")) && rest.iter().all(ok),
    }
}

/// The first bytes, shown as text when they are text, else in hex.
fn show(head: &[u8]) -> String {
    let first = &head[..head.len().min(16)];
    if first.is_empty() {
        return "nothing (the file is empty)".into();
    }
    if first
        .iter()
        .all(|b| b.is_ascii_graphic() || *b == b' ' || *b == b'\n' || *b == b'\r' || *b == b'\t')
    {
        format!("{:?}", String::from_utf8_lossy(first))
    } else {
        let hex: Vec<String> = first.iter().map(|b| format!("{b:02x}")).collect();
        format!("bytes {}", hex.join(" "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::mavlink::dialect::{self, common};
    use protocols::mavlink::{Header, Version};

    fn tlog(n: usize) -> Vec<u8> {
        let mut out = Vec::new();
        for i in 0..n {
            let f = dialect::encode(
                Version::V2,
                Header {
                    seq: i as u8,
                    sysid: 1,
                    compid: 1,
                },
                &common::MavMessage::HEARTBEAT(Default::default()),
            )
            .unwrap();
            protocols::mavlink::tlog::append_record(
                &mut out,
                1_700_000_000_000_000 + i as u64 * 1000,
                f.as_frame(),
            );
        }
        out
    }

    #[test]
    fn each_kind_is_told_from_its_content() {
        assert_eq!(
            detect_bytes(b"\x89MCAP0\r\n\x01", false),
            Some(LogKind::Mcap)
        );
        assert_eq!(detect_bytes(&tlog(1), true), Some(LogKind::Tlog));
        let long = tlog(300);
        assert_eq!(
            detect_bytes(&long[..SNIFF_BYTES], false),
            Some(LogKind::Tlog)
        );
        let candump = b"(1436509052.249713) can0 044#2A366C2BBA\n(1436509052.449847) can0 123#R\n(1436509052.6";
        assert_eq!(detect_bytes(candump, false), Some(LogKind::Candump));
        // A capture that starts in the middle of a sentence.
        let nmea =
            b"0,P,HULL*1C\r\n$YXXDR,P,101325,P,HULL*56\r\n$GPZDA,201530.00,04,07,2002,00,00*60\r\n";
        assert_eq!(detect_bytes(nmea, true), Some(LogKind::Nmea));
        assert_eq!(detect_bytes(b"hello world\n", true), None);
        assert_eq!(detect_bytes(b"", true), None);
        // A tlog's timestamps must be plausible: eight zero bytes then a frame is not one.
        let mut bad = tlog(2);
        bad[..8].copy_from_slice(&[0; 8]);
        assert_eq!(detect_bytes(&bad, true), None);
    }

    #[test]
    fn what_is_not_a_log_is_named_with_its_first_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("photo.jpg");
        std::fs::write(&p, [0xff, 0xd8, 0xff, 0xe0, 0, 0x10]).unwrap();
        let e = detect(&p).unwrap_err().to_string();
        assert!(e.contains("photo.jpg") && e.contains("ff d8 ff e0"), "{e}");
        let p = dir.path().join("notes.tlog");
        std::fs::write(&p, "just some notes\n").unwrap();
        let e = detect(&p).unwrap_err().to_string();
        assert!(
            e.contains("notes.tlog") && e.contains("just some notes"),
            "{e}"
        );
    }
}
