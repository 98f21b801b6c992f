//! candump log lines (`candump -l` / `-L` format), read and write, sans-IO.
//!
//! A line is `(SECONDS.FRACTION) IFNAME FRAME` with an optional trailing ` R` (received) or
//! ` T` (transmitted), for example `(1436509052.249713) can0 044#2A366C2BBA`. The fraction has 6
//! digits (microseconds) or 9 (nanoseconds). `FRAME` is the compact `cansend` notation:
//!
//! | text | frame |
//! | --- | --- |
//! | `123#11223344` | standard data frame (3 hex id digits) |
//! | `1234ABCD#` | extended data frame (8 hex id digits), no data |
//! | `123#R`, `123#R5` | remote frame, DLC 0 or the digit given |
//! | `123##1AABB` | CAN FD: `##`, a flags nibble (1 = BRS, 2 = ESI; 4 = FDF is ignored), data |
//! | `20000080#0000000000000000` | error frame: 8 id digits with `CAN_ERR_FLAG` (0x20000000), 8 data bytes |
//!
//! Data bytes may be separated by `.` on input (`11.22.33`); output never uses separators and
//! writes upper-case hex. The `_` length-code suffix of `candump -8` is not supported (such a
//! line is malformed).
//!
//! # No panics
//! [`LogEntry::parse`], [`parse_frame`] and [`Decoder`] are total: any bytes give a value, an
//! error or "incomplete". The decoder buffers at most [`MAX_LINE`] bytes of an unterminated
//! line.

use crate::ascii::{self, LineBuf, LineEvent, Out};
use crate::can::{
    AnyFrame, CAN_ERR_FLAG, CAN_MAX_DLEN, CANFD_MAX_DLEN, CanError, CanFdFrame, CanFrame, CanId,
    EFF_MAX,
};
use thiserror::Error;

/// Longest line the decoder accepts (a 64-byte CAN FD frame with separators fits easily).
pub const MAX_LINE: usize = 512;

/// Why a line did not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CandumpError {
    /// The `(SECONDS.FRACTION)` field is missing or malformed (the fraction needs 6 or 9 digits).
    #[error("malformed timestamp")]
    BadTimestamp,
    /// The interface name is missing, longer than 15 bytes or not printable ASCII.
    #[error("malformed interface name")]
    BadInterface,
    /// The identifier is not 3 or 8 hex digits, or has flag bits other than `CAN_ERR_FLAG`.
    #[error("malformed CAN id")]
    BadId,
    /// The data is not hex pairs, is too long, or the `#`/`##`/`#R` part is malformed.
    #[error("malformed frame data")]
    BadData,
    /// Something other than ` R` or ` T` after the frame.
    #[error("unexpected text after the frame")]
    Trailing,
    /// The frame is out of range (id, DLC, or a CAN FD length no DLC encodes).
    #[error(transparent)]
    Frame(#[from] CanError),
}

/// A log timestamp: seconds and nanoseconds since the epoch, with the precision it was written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Timestamp {
    /// Whole seconds.
    pub secs: u64,
    /// Nanoseconds, 0..1_000_000_000.
    pub nanos: u32,
    /// Written with 6 or 9 fractional digits.
    pub precision: Precision,
}

/// How many fractional digits a timestamp has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Precision {
    /// 6 digits (classic `candump -l`); nanoseconds below a microsecond are dropped on output.
    Micros,
    /// 9 digits.
    Nanos,
}

/// A network interface name: 1..=15 printable, non-space ASCII bytes, stored inline.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct IfName {
    len: u8,
    bytes: [u8; 15],
}

impl IfName {
    /// Validates a name.
    pub fn new(name: &[u8]) -> Result<IfName, CandumpError> {
        if name.is_empty() || name.len() > 15 || !name.iter().all(u8::is_ascii_graphic) {
            return Err(CandumpError::BadInterface);
        }
        let mut bytes = [0u8; 15];
        bytes[..name.len()].copy_from_slice(name);
        Ok(IfName {
            len: name.len() as u8,
            bytes,
        })
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Only ASCII is ever stored.
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl std::fmt::Debug for IfName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

/// The optional direction marker at the end of a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// ` R`: received.
    Rx,
    /// ` T`: transmitted.
    Tx,
}

/// One log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LogEntry {
    /// When the frame was seen.
    pub timestamp: Timestamp,
    /// Interface it was seen on.
    pub interface: IfName,
    /// The frame.
    pub frame: AnyFrame,
    /// Direction marker, if the line had one.
    pub direction: Option<Direction>,
}

/// Parses hex data with optional `.` separators between bytes into `out`.
fn parse_data(s: &[u8], out: &mut [u8]) -> Result<usize, CandumpError> {
    let mut n = 0;
    let mut i = 0;
    while i < s.len() {
        if s[i] == b'.' && n > 0 && i + 1 < s.len() {
            i += 1;
        }
        let (Some(hi), Some(lo)) = (
            s.get(i).copied().and_then(ascii::hex_digit),
            s.get(i + 1).copied().and_then(ascii::hex_digit),
        ) else {
            return Err(CandumpError::BadData);
        };
        let slot = out.get_mut(n).ok_or(CandumpError::BadData)?;
        *slot = (hi << 4) | lo;
        n += 1;
        i += 2;
    }
    Ok(n)
}

/// Parses the compact frame notation (`123#AABB`, `123#R`, `123##1AABB`, error frames).
pub fn parse_frame(s: &[u8]) -> Result<AnyFrame, CandumpError> {
    let hash = s
        .iter()
        .position(|&b| b == b'#')
        .ok_or(CandumpError::BadData)?;
    let (id_text, rest) = (&s[..hash], &s[hash + 1..]);
    let raw = ascii::hex_u32(id_text).ok_or(CandumpError::BadId)?;
    let (id, error) = match id_text.len() {
        3 => (CanId::standard(raw)?, false),
        8 if raw & !(EFF_MAX | CAN_ERR_FLAG) != 0 => return Err(CandumpError::BadId),
        8 => (CanId::extended(raw & EFF_MAX)?, raw & CAN_ERR_FLAG != 0),
        _ => return Err(CandumpError::BadId),
    };
    match rest {
        [b'#', flags, data @ ..] => {
            if error {
                return Err(CandumpError::BadId);
            }
            let flags = ascii::hex_digit(*flags).ok_or(CandumpError::BadData)?;
            let mut buf = [0u8; CANFD_MAX_DLEN];
            let n = parse_data(data, &mut buf)?;
            Ok(CanFdFrame::new(id, &buf[..n], flags & 1 != 0, flags & 2 != 0)?.into())
        }
        [b'R' | b'r', dlc @ ..] if !error => {
            let dlc = match dlc {
                [] => 0,
                [d] if d.is_ascii_digit() => d - b'0',
                _ => return Err(CandumpError::BadData),
            };
            Ok(CanFrame::new_remote(id, dlc)?.into())
        }
        data => {
            let mut buf = [0u8; CAN_MAX_DLEN];
            let n = parse_data(data, &mut buf)?;
            if error {
                let data: [u8; CAN_MAX_DLEN] = buf;
                if n != CAN_MAX_DLEN {
                    return Err(CandumpError::BadData);
                }
                Ok(CanFrame::new_error(id.raw(), data)?.into())
            } else {
                Ok(CanFrame::new_data(id, &buf[..n])?.into())
            }
        }
    }
}

fn write_frame(frame: &AnyFrame, out: &mut impl Out) {
    let id = frame.id();
    let error = matches!(frame, AnyFrame::Classic(f) if f.is_error());
    if error {
        ascii::push_hex_u32(out, id.raw() | CAN_ERR_FLAG, 8);
    } else {
        ascii::push_hex_u32(out, id.raw(), if id.is_extended() { 8 } else { 3 });
    }
    out.push(b'#');
    match frame {
        AnyFrame::Classic(f) if f.is_remote() => {
            out.push(b'R');
            if f.dlc() > 0 {
                out.push(b'0' + f.dlc());
            }
        }
        AnyFrame::Classic(f) => {
            for &b in f.data() {
                ascii::push_hex_byte(out, b);
            }
        }
        AnyFrame::Fd(f) => {
            out.push(b'#');
            out.push(ascii::HEX_UPPER[usize::from(f.brs()) | (usize::from(f.esi()) << 1)]);
            for &b in f.data() {
                ascii::push_hex_byte(out, b);
            }
        }
    }
}

/// Appends the compact frame notation (no line end).
pub fn emit_frame(frame: &AnyFrame, out: &mut Vec<u8>) {
    write_frame(frame, out);
}

fn push_dec(out: &mut impl Out, mut v: u64, min_digits: usize) {
    let mut digits = [0u8; 20];
    let mut n = 0;
    while v > 0 || n < min_digits.max(1) {
        digits[n] = b'0' + (v % 10) as u8;
        v /= 10;
        n += 1;
        if n == digits.len() {
            break;
        }
    }
    for &d in digits[..n].iter().rev() {
        out.push(d);
    }
}

fn parse_timestamp(s: &[u8]) -> Result<Timestamp, CandumpError> {
    let inner = s
        .strip_prefix(b"(")
        .and_then(|s| s.strip_suffix(b")"))
        .ok_or(CandumpError::BadTimestamp)?;
    let dot = inner
        .iter()
        .position(|&b| b == b'.')
        .ok_or(CandumpError::BadTimestamp)?;
    let secs = ascii::dec_u64(&inner[..dot]).ok_or(CandumpError::BadTimestamp)?;
    let frac_text = &inner[dot + 1..];
    let frac = ascii::dec_u64(frac_text).ok_or(CandumpError::BadTimestamp)? as u32;
    let (nanos, precision) = match frac_text.len() {
        6 => (frac * 1000, Precision::Micros),
        9 => (frac, Precision::Nanos),
        _ => return Err(CandumpError::BadTimestamp),
    };
    Ok(Timestamp {
        secs,
        nanos,
        precision,
    })
}

impl LogEntry {
    /// Parses one line, without or with its line end (`\n`, `\r\n`). Fields may be separated
    /// by several spaces or tabs.
    pub fn parse(line: &[u8]) -> Result<LogEntry, CandumpError> {
        let mut fields = line
            .split(|&b| b == b' ' || b == b'\t' || b == b'\r' || b == b'\n')
            .filter(|f| !f.is_empty());
        let timestamp = parse_timestamp(fields.next().ok_or(CandumpError::BadTimestamp)?)?;
        let interface = IfName::new(fields.next().ok_or(CandumpError::BadInterface)?)?;
        let frame = parse_frame(fields.next().ok_or(CandumpError::BadData)?)?;
        let direction = match fields.next() {
            None => None,
            Some(b"R") => Some(Direction::Rx),
            Some(b"T") => Some(Direction::Tx),
            Some(_) => return Err(CandumpError::Trailing),
        };
        if fields.next().is_some() {
            return Err(CandumpError::Trailing);
        }
        Ok(LogEntry {
            timestamp,
            interface,
            frame,
            direction,
        })
    }

    /// Appends the line and its `\n`: 10-digit zero-padded seconds, upper-case hex.
    pub fn emit(&self, out: &mut Vec<u8>) {
        out.push(b'(');
        push_dec(out, self.timestamp.secs, 10);
        out.push(b'.');
        let nanos = u64::from(self.timestamp.nanos.min(999_999_999));
        match self.timestamp.precision {
            Precision::Micros => push_dec(out, nanos / 1000, 6),
            Precision::Nanos => push_dec(out, nanos, 9),
        }
        out.extend_from_slice(b") ");
        out.extend_from_slice(self.interface.as_str().as_bytes());
        out.push(b' ');
        write_frame(&self.frame, out);
        match self.direction {
            Some(Direction::Rx) => out.extend_from_slice(b" R"),
            Some(Direction::Tx) => out.extend_from_slice(b" T"),
            None => {}
        }
        out.push(b'\n');
    }
}

/// What the decoder delivered and dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Entries delivered.
    pub decoded: u64,
    /// Lines that did not parse.
    pub malformed: u64,
    /// Lines longer than [`MAX_LINE`].
    pub overlong: u64,
    /// Empty or whitespace-only lines (skipped, not an error).
    pub blank: u64,
}

/// Streaming decoder of a candump log: push bytes, take [`LogEntry`]s.
///
/// ```
/// use protocols::candump::Decoder;
/// let mut d = Decoder::new();
/// d.push(b"(1436509052.249713) can0 044#2A366C2BBA\n(1436509052.2");
/// let e = d.next_entry().unwrap();
/// assert_eq!(e.frame.data(), &[0x2A, 0x36, 0x6C, 0x2B, 0xBA]);
/// assert!(d.next_entry().is_none()); // incomplete line: wait for more bytes
/// ```
#[derive(Debug, Clone)]
pub struct Decoder {
    lines: LineBuf,
    stats: Stats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Decoder {
            lines: LineBuf::new(MAX_LINE),
            stats: Stats::default(),
        }
    }

    /// Appends bytes read from the log.
    pub fn push(&mut self, bytes: &[u8]) {
        self.lines.push(bytes);
    }

    /// The next entry; `None` means more bytes are needed. Bad lines are dropped and counted.
    pub fn next_entry(&mut self) -> Option<LogEntry> {
        loop {
            match self.lines.next_line(|b| b == b'\n')? {
                LineEvent::Overlong => self.stats.overlong += 1,
                LineEvent::Line { start, end, .. } => {
                    let line = self.lines.get(start, end);
                    if line.iter().all(|b| b.is_ascii_whitespace()) {
                        self.stats.blank += 1;
                        continue;
                    }
                    match LogEntry::parse(line) {
                        Ok(e) => {
                            self.stats.decoded += 1;
                            return Some(e);
                        }
                        Err(_) => self.stats.malformed += 1,
                    }
                }
            }
        }
    }

    /// Ends the input: a last line without `\n` is parsed (or counted as malformed).
    pub fn finish(&mut self) -> Option<LogEntry> {
        if self.lines.pending() > 0 {
            self.lines.push(b"\n");
        }
        self.next_entry()
    }

    /// What was decoded and dropped so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip_line(text: &[u8]) -> LogEntry {
        let e = LogEntry::parse(text).unwrap();
        let mut out = Vec::new();
        e.emit(&mut out);
        assert_eq!(out, text, "{}", String::from_utf8_lossy(&out));
        e
    }

    #[test]
    fn documented_examples() {
        let e = roundtrip_line(b"(1436509052.249713) can0 044#2A366C2BBA\n");
        assert_eq!(e.timestamp.secs, 1_436_509_052);
        assert_eq!(e.timestamp.nanos, 249_713_000);
        assert_eq!(e.interface.as_str(), "can0");
        assert_eq!(e.frame.id(), CanId::standard(0x44).unwrap());
        assert_eq!(e.direction, None);

        let e = roundtrip_line(b"(1436509052.249713123) vcan1 1234ABCD#R3 T\n");
        assert_eq!(e.timestamp.precision, Precision::Nanos);
        assert_eq!(e.direction, Some(Direction::Tx));
        let AnyFrame::Classic(f) = e.frame else {
            panic!()
        };
        assert!(f.is_remote() && f.id().is_extended());
        assert_eq!(f.dlc(), 3);

        let e = roundtrip_line(b"(0000000001.000000) can0 123##300112233 R\n");
        let AnyFrame::Fd(f) = e.frame else { panic!() };
        assert!(f.brs() && f.esi());
        assert_eq!(f.data(), &[0, 0x11, 0x22, 0x33]);

        let e = roundtrip_line(b"(0000000001.000000) can0 20000004#0004000000000000\n");
        let AnyFrame::Classic(f) = e.frame else {
            panic!()
        };
        assert!(f.is_error());
        assert_eq!(f.socketcan_id(), 0x2000_0004);
        assert_eq!(f.data()[1], 0x04);
    }

    #[test]
    fn liberal_input() {
        let e = LogEntry::parse(b"(12.000001)  can0\t123#aa.bb.cc R\r\n").unwrap();
        assert_eq!(e.frame.data(), &[0xAA, 0xBB, 0xCC]);
        assert_eq!(e.direction, Some(Direction::Rx));
        // FDF (4) in the flags nibble is accepted and ignored.
        let e = LogEntry::parse(b"(1.000000) can0 123##5AA").unwrap();
        let AnyFrame::Fd(f) = e.frame else { panic!() };
        assert!(f.brs() && !f.esi());
    }

    #[test]
    fn errors() {
        let p = |s: &[u8]| LogEntry::parse(s).unwrap_err();
        assert_eq!(
            p(b"1436509052.249713 can0 044#"),
            CandumpError::BadTimestamp
        );
        assert_eq!(p(b"(1.2497) can0 044#"), CandumpError::BadTimestamp);
        assert_eq!(p(b"(1.249713) can0"), CandumpError::BadData);
        assert_eq!(p(b"(1.249713) can0 44#"), CandumpError::BadId);
        assert_eq!(
            p(b"(1.249713) can0 800#"),
            CanError::StandardIdTooLarge(0x800).into()
        );
        assert_eq!(p(b"(1.249713) can0 40000000#"), CandumpError::BadId);
        assert_eq!(p(b"(1.249713) can0 123#123"), CandumpError::BadData);
        assert_eq!(
            p(b"(1.249713) can0 123#112233445566778899"),
            CandumpError::BadData
        );
        assert_eq!(
            p(b"(1.249713) can0 123#R9"),
            CanError::DlcTooLarge(9).into()
        );
        assert_eq!(
            p(b"(1.249713) can0 123##0112233445566778899"),
            CanError::InvalidFdLength(9).into()
        );
        assert_eq!(p(b"(1.249713) can0 20000004#00"), CandumpError::BadData);
        assert_eq!(p(b"(1.249713) can0 123#11 X"), CandumpError::Trailing);
        assert_eq!(
            p(b"(1.249713) this-name-is-too-long 123#11"),
            CandumpError::BadInterface
        );
    }

    #[test]
    fn decoder_counts() {
        let mut d = Decoder::new();
        d.push(b"\n(1.000000) can0 123#11\nnot a line\n");
        d.push(&[b'x'; 600]);
        d.push(b"\n(2.000000) can0 124#22");
        assert_eq!(d.next_entry().unwrap().timestamp.secs, 1);
        assert!(d.next_entry().is_none());
        assert_eq!(d.finish().unwrap().timestamp.secs, 2);
        assert_eq!(
            *d.stats(),
            Stats {
                decoded: 2,
                malformed: 1,
                overlong: 1,
                blank: 1
            }
        );
    }
}
