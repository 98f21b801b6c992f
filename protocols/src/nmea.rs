//! NMEA 0183 sentences, sans-IO: framing, checksum, and the typed `XDR` and `MTW` sentences.
//!
//! A sentence is `$` (or `!` for encapsulated data), an address (talker id + sentence
//! formatter, `IIXDR`), comma-separated fields, `*HH` (XOR of every byte between the start
//! character and `*`, as two hex digits) and CRLF, at most 82 characters in all. The checksum
//! is optional in the standard for some sentences: [`Sentence::parse`] accepts a sentence without
//! one (and says so in [`Sentence::checksum`]); a checksum that is present must match.
//!
//! Typed sentences:
//! * [`Xdr`]: transducer measurements, one or more quadruplets `type,value,unit,name`, for
//!   example pressure `P` in bar `B` or pascal `P`, angular displacement `A` in degrees `D`,
//!   temperature `C` in degrees Celsius `C`.
//! * [`Mtw`]: water temperature in degrees Celsius.
//!
//! # No panics
//! [`Sentence::parse`], [`Xdr::parse`], [`Mtw::parse`] and [`Decoder`] are total on any input.
//! Emitting returns an error (and leaves the output as it was) rather than writing a sentence
//! that is too long or contains reserved characters.

use crate::ascii::{self, LineBuf, LineEvent};
use thiserror::Error;

/// Longest sentence, from the start character through the CRLF.
pub const MAX_SENTENCE: usize = 82;
/// Longest line the decoder buffers while looking for a sentence in it.
pub const MAX_LINE: usize = 1024;

/// Why a sentence did not parse or could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum NmeaError {
    /// Longer than 82 characters including CRLF.
    #[error("sentence longer than 82 characters")]
    TooLong,
    /// The checksum does not match.
    #[error("checksum mismatch: computed {computed:#04x}, received {received:#04x}")]
    BadChecksum {
        /// XOR of the sentence's bytes.
        computed: u8,
        /// The `*HH` value.
        received: u8,
    },
    /// Missing start character, bad address, reserved or non-printable character, bad `*HH`.
    #[error("malformed sentence")]
    Malformed,
    /// The sentence is well formed but not the type asked for.
    #[error("unexpected sentence type")]
    WrongType,
    /// A field of a typed sentence is missing or invalid.
    #[error("invalid field {0}")]
    BadField(usize),
}

/// Bytes that may not appear inside a sentence's fields.
fn is_reserved(b: u8) -> bool {
    matches!(b, b'$' | b'!' | b'*' | b'\\' | b'^' | b'~') || !(0x20..0x7F).contains(&b)
}

/// XOR checksum of the bytes between the start character and `*`.
pub fn checksum(body: &[u8]) -> u8 {
    body.iter().fold(0, |acc, b| acc ^ b)
}

/// A framed, checksum-verified sentence borrowing its text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sentence<'a> {
    text: &'a str,
    layout: Layout,
}

/// Positions inside a sentence's text (`$`..before `*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Layout {
    addr_end: usize,
    body_end: usize,
    checksum: Option<u8>,
}

/// Validates a sentence without its line end; returns its layout.
fn scan(s: &[u8]) -> Result<Layout, NmeaError> {
    if s.len() + 2 > MAX_SENTENCE {
        return Err(NmeaError::TooLong);
    }
    match s.first() {
        Some(b'$' | b'!') => {}
        _ => return Err(NmeaError::Malformed),
    }
    let (body_end, received) = match s.len().checked_sub(3) {
        Some(star) if s[star] == b'*' => {
            let hi = ascii::hex_digit(s[star + 1]).ok_or(NmeaError::Malformed)?;
            let lo = ascii::hex_digit(s[star + 2]).ok_or(NmeaError::Malformed)?;
            (star, Some((hi << 4) | lo))
        }
        _ => (s.len(), None),
    };
    let body = &s[1..body_end];
    if body.iter().any(|&b| is_reserved(b)) {
        return Err(NmeaError::Malformed);
    }
    let addr_end = 1 + body.iter().position(|&b| b == b',').unwrap_or(body.len());
    let addr = &s[1..addr_end];
    if addr.len() < 2 || addr.len() > 16 || !addr.iter().all(u8::is_ascii_alphanumeric) {
        return Err(NmeaError::Malformed);
    }
    if let Some(received) = received {
        let computed = checksum(body);
        if computed != received {
            return Err(NmeaError::BadChecksum { computed, received });
        }
    }
    Ok(Layout {
        addr_end,
        body_end,
        checksum: received,
    })
}

/// Drops a trailing `\r\n`, `\n` or `\r`.
fn trim_line_end(line: &[u8]) -> &[u8] {
    let line = line.strip_suffix(b"\n").unwrap_or(line);
    line.strip_suffix(b"\r").unwrap_or(line)
}

impl<'a> Sentence<'a> {
    /// Parses one sentence, with or without its CRLF.
    pub fn parse(line: &'a [u8]) -> Result<Sentence<'a>, NmeaError> {
        let s = trim_line_end(line);
        let layout = scan(s)?;
        Ok(Self::from_layout(s, layout))
    }

    fn from_layout(s: &'a [u8], layout: Layout) -> Sentence<'a> {
        // scan() admitted only printable ASCII before `*HH`, and `HH` are hex digits.
        Sentence {
            text: std::str::from_utf8(s).unwrap_or(""),
            layout,
        }
    }

    /// `b'$'` or `b'!'`.
    pub fn start(&self) -> u8 {
        self.text.as_bytes().first().copied().unwrap_or(b'$')
    }

    /// The address field: talker and formatter (`IIXDR`), or a proprietary `P...` address.
    pub fn address(&self) -> &'a str {
        self.text.get(1..self.layout.addr_end).unwrap_or("")
    }

    /// The two-character talker id, `None` for proprietary (`P...`) sentences.
    pub fn talker(&self) -> Option<Talker> {
        let a = self.address().as_bytes();
        match a {
            [b'P', ..] => None,
            [t0, t1, ..] => Talker::new([*t0, *t1]).ok(),
            _ => None,
        }
    }

    /// The sentence formatter: the address after the talker id (`XDR`).
    pub fn formatter(&self) -> &'a str {
        self.address().get(2..).unwrap_or("")
    }

    /// The fields after the address (empty fields included); none if the address is alone.
    pub fn fields(&self) -> impl Iterator<Item = &'a str> + use<'a> {
        let body = self
            .text
            .get(self.layout.addr_end..self.layout.body_end)
            .unwrap_or("");
        body.strip_prefix(',')
            .map(|b| b.split(','))
            .into_iter()
            .flatten()
    }

    /// The checksum the sentence carried (verified), `None` if it had none.
    pub fn checksum(&self) -> Option<u8> {
        self.layout.checksum
    }

    /// The sentence text without its line end.
    pub fn as_str(&self) -> &'a str {
        self.text
    }
}

/// A two-character talker id (`II` integrated instrumentation, `YX` transducer, `GP`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Talker([u8; 2]);

impl Talker {
    /// Integrated instrumentation.
    pub const II: Talker = Talker(*b"II");
    /// Transducer.
    pub const YX: Talker = Talker(*b"YX");

    /// Two upper-case letters or digits.
    pub fn new(id: [u8; 2]) -> Result<Talker, NmeaError> {
        if id
            .iter()
            .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit())
        {
            Ok(Talker(id))
        } else {
            Err(NmeaError::Malformed)
        }
    }

    /// The two characters.
    pub fn as_bytes(&self) -> [u8; 2] {
        self.0
    }
}

/// Writes a sentence: start character, address, `,field` for each field, `*HH`, CRLF.
/// Returns the bytes written; on error `out` is left as it was.
pub fn emit_sentence(
    out: &mut Vec<u8>,
    start: u8,
    address: &str,
    fields: &[&str],
) -> Result<usize, NmeaError> {
    let begin = out.len();
    let result = (|| {
        if start != b'$' && start != b'!' {
            return Err(NmeaError::Malformed);
        }
        let addr = address.as_bytes();
        if addr.len() < 2 || addr.len() > 16 || !addr.iter().all(u8::is_ascii_alphanumeric) {
            return Err(NmeaError::Malformed);
        }
        out.push(start);
        out.extend_from_slice(addr);
        for f in fields {
            if f.bytes().any(|b| is_reserved(b) || b == b',') {
                return Err(NmeaError::Malformed);
            }
            out.push(b',');
            out.extend_from_slice(f.as_bytes());
        }
        let sum = checksum(&out[begin + 1..]);
        out.push(b'*');
        ascii::push_hex_byte(out, sum);
        out.extend_from_slice(b"\r\n");
        if out.len() - begin > MAX_SENTENCE {
            return Err(NmeaError::TooLong);
        }
        Ok(out.len() - begin)
    })();
    if result.is_err() {
        out.truncate(begin);
    }
    result
}

/// Parses an NMEA decimal field: optional sign, digits, optional fraction. Empty is `None`.
fn parse_number(field: &str, index: usize) -> Result<Option<f64>, NmeaError> {
    if field.is_empty() {
        return Ok(None);
    }
    let digits = field.strip_prefix(['-', '+']).unwrap_or(field);
    let mut dots = 0;
    let mut count = 0;
    for b in digits.bytes() {
        match b {
            b'0'..=b'9' => count += 1,
            b'.' => dots += 1,
            _ => return Err(NmeaError::BadField(index)),
        }
    }
    if count == 0 || dots > 1 {
        return Err(NmeaError::BadField(index));
    }
    field
        .parse::<f64>()
        .map(Some)
        .map_err(|_| NmeaError::BadField(index))
}

fn format_number(v: Option<f64>, index: usize) -> Result<String, NmeaError> {
    match v {
        None => Ok(String::new()),
        Some(v) if v.is_finite() => Ok(format!("{v}")),
        Some(_) => Err(NmeaError::BadField(index)),
    }
}

/// The kind of transducer in an XDR quadruplet, with the units this crate knows for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Transducer {
    /// `P`: pressure in bar (`B`).
    PressureBar,
    /// `P`: pressure in pascal (`P`).
    PressurePascal,
    /// `A`: angular displacement in degrees (`D`).
    AngleDegrees,
    /// `C`: temperature in degrees Celsius (`C`).
    TemperatureCelsius,
    /// Any other type/unit pair, as two upper-case letters or digits.
    Other {
        /// The type character.
        kind: u8,
        /// The unit character.
        unit: u8,
    },
}

impl Transducer {
    /// The type and unit characters.
    pub fn codes(self) -> (u8, u8) {
        match self {
            Transducer::PressureBar => (b'P', b'B'),
            Transducer::PressurePascal => (b'P', b'P'),
            Transducer::AngleDegrees => (b'A', b'D'),
            Transducer::TemperatureCelsius => (b'C', b'C'),
            Transducer::Other { kind, unit } => (kind, unit),
        }
    }

    /// Maps type and unit characters; any pair of upper-case letters or digits is accepted,
    /// known pairs become the named variants.
    pub fn from_codes(kind: u8, unit: u8) -> Option<Transducer> {
        let ok = |b: u8| b.is_ascii_uppercase() || b.is_ascii_digit();
        if !ok(kind) || !ok(unit) {
            return None;
        }
        Some(match (kind, unit) {
            (b'P', b'B') => Transducer::PressureBar,
            (b'P', b'P') => Transducer::PressurePascal,
            (b'A', b'D') => Transducer::AngleDegrees,
            (b'C', b'C') => Transducer::TemperatureCelsius,
            (kind, unit) => Transducer::Other { kind, unit },
        })
    }
}

/// One XDR quadruplet.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Transducer type and unit.
    pub transducer: Transducer,
    /// The reading; `None` for an empty (null) field.
    pub value: Option<f64>,
    /// The transducer's name (may be empty; no `,`, `*` or other reserved characters).
    pub name: String,
}

impl Measurement {
    /// The value in pascal, for a pressure reading in bar or pascal.
    pub fn pressure_pa(&self) -> Option<f64> {
        match self.transducer {
            Transducer::PressureBar => self.value.map(|v| v * 100_000.0),
            Transducer::PressurePascal => self.value,
            _ => None,
        }
    }
}

/// `XDR`: transducer measurements.
#[derive(Debug, Clone, PartialEq)]
pub struct Xdr {
    /// Who sent it.
    pub talker: Talker,
    /// One or more measurements.
    pub measurements: Vec<Measurement>,
}

fn expect_type(s: &Sentence<'_>, formatter: &str) -> Result<Talker, NmeaError> {
    match s.talker() {
        Some(t) if s.formatter() == formatter && s.start() == b'$' => Ok(t),
        _ => Err(NmeaError::WrongType),
    }
}

fn single_char(field: &str, index: usize) -> Result<u8, NmeaError> {
    match field.as_bytes() {
        [c] => Ok(*c),
        _ => Err(NmeaError::BadField(index)),
    }
}

impl Xdr {
    /// Reads an XDR sentence.
    pub fn parse(s: &Sentence<'_>) -> Result<Xdr, NmeaError> {
        let talker = expect_type(s, "XDR")?;
        let mut measurements = Vec::new();
        let mut fields = s.fields().enumerate();
        while let Some((i, kind)) = fields.next() {
            let mut next = || fields.next().ok_or(NmeaError::BadField(i + 3));
            let (_, value) = next()?;
            let (_, unit) = next()?;
            let (_, name) = next()?;
            let transducer =
                Transducer::from_codes(single_char(kind, i)?, single_char(unit, i + 2)?)
                    .ok_or(NmeaError::BadField(i))?;
            measurements.push(Measurement {
                transducer,
                value: parse_number(value, i + 1)?,
                name: name.to_owned(),
            });
        }
        if measurements.is_empty() {
            return Err(NmeaError::BadField(0));
        }
        Ok(Xdr {
            talker,
            measurements,
        })
    }

    /// Appends the sentence with checksum and CRLF; fails (writing nothing) if it would exceed
    /// 82 characters, a name holds a reserved character, a value is not finite or there are no
    /// measurements.
    pub fn emit(&self, out: &mut Vec<u8>) -> Result<usize, NmeaError> {
        if self.measurements.is_empty() {
            return Err(NmeaError::BadField(0));
        }
        let mut owned: Vec<String> = Vec::with_capacity(self.measurements.len() * 4);
        for (i, m) in self.measurements.iter().enumerate() {
            let (kind, unit) = m.transducer.codes();
            if Transducer::from_codes(kind, unit).is_none() {
                return Err(NmeaError::BadField(4 * i));
            }
            owned.push(char::from(kind).to_string());
            owned.push(format_number(m.value, 4 * i + 1)?);
            owned.push(char::from(unit).to_string());
            owned.push(m.name.clone());
        }
        let fields: Vec<&str> = owned.iter().map(String::as_str).collect();
        emit_sentence(out, b'$', &address(self.talker, "XDR"), &fields)
    }
}

fn address(talker: Talker, formatter: &str) -> String {
    let [a, b] = talker.as_bytes();
    format!("{}{}{formatter}", char::from(a), char::from(b))
}

/// `MTW`: water temperature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mtw {
    /// Who sent it.
    pub talker: Talker,
    /// Degrees Celsius; `None` for an empty field.
    pub celsius: Option<f64>,
}

impl Mtw {
    /// Reads an MTW sentence (`$--MTW,x.x,C`).
    pub fn parse(s: &Sentence<'_>) -> Result<Mtw, NmeaError> {
        let talker = expect_type(s, "MTW")?;
        let mut fields = s.fields();
        let value = fields.next().ok_or(NmeaError::BadField(0))?;
        let unit = fields.next().ok_or(NmeaError::BadField(1))?;
        if unit != "C" {
            return Err(NmeaError::BadField(1));
        }
        if fields.next().is_some() {
            return Err(NmeaError::BadField(2));
        }
        Ok(Mtw {
            talker,
            celsius: parse_number(value, 0)?,
        })
    }

    /// Appends the sentence with checksum and CRLF.
    pub fn emit(&self, out: &mut Vec<u8>) -> Result<usize, NmeaError> {
        let value = format_number(self.celsius, 0)?;
        emit_sentence(out, b'$', &address(self.talker, "MTW"), &[&value, "C"])
    }
}

/// What the decoder delivered and dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Sentences delivered.
    pub decoded: u64,
    /// Delivered sentences that had no checksum.
    pub without_checksum: u64,
    /// Sentences dropped for a wrong checksum.
    pub bad_checksum: u64,
    /// Sentences (or lines) dropped for length.
    pub overlong: u64,
    /// Sentences dropped as malformed, including ones cut short by a new start character.
    pub malformed: u64,
    /// Bytes outside any sentence (other than whitespace), skipped while resynchronising.
    pub noise_bytes: u64,
}

/// Streaming sentence decoder: push bytes, take [`Sentence`]s.
///
/// Sentences end at LF (CR before it optional). A sentence starts at the last `$` or `!` on its
/// line: text before it is noise, or a truncated sentence if it holds a start character itself.
///
/// ```
/// use protocols::nmea::{Decoder, Mtw};
/// let mut d = Decoder::new();
/// d.push(b"noise$YXMTW,11.5,C*17\r\n$YXMTW,1");
/// let s = d.next_sentence().unwrap();
/// assert_eq!(Mtw::parse(&s).unwrap().celsius, Some(11.5));
/// assert!(d.next_sentence().is_none()); // the rest is incomplete
/// assert_eq!(d.stats().noise_bytes, 5);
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

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.lines.push(bytes);
    }

    /// The next valid sentence; `None` means more bytes are needed.
    pub fn next_sentence(&mut self) -> Option<Sentence<'_>> {
        let (begin, end, layout) = loop {
            match self.lines.next_line(|b| b == b'\n')? {
                LineEvent::Overlong => self.stats.overlong += 1,
                LineEvent::Line { start, end, .. } => {
                    let line = trim_line_end(self.lines.get(start, end));
                    let Some(pos) = line.iter().rposition(|&b| b == b'$' || b == b'!') else {
                        self.stats.noise_bytes +=
                            line.iter().filter(|b| !b.is_ascii_whitespace()).count() as u64;
                        continue;
                    };
                    let prefix = &line[..pos];
                    let truncated = prefix.iter().filter(|&&b| b == b'$' || b == b'!').count();
                    self.stats.malformed += truncated as u64;
                    if truncated == 0 {
                        self.stats.noise_bytes +=
                            prefix.iter().filter(|b| !b.is_ascii_whitespace()).count() as u64;
                    }
                    let sentence = &line[pos..];
                    match scan(sentence) {
                        Ok(layout) => break (start + pos, start + pos + sentence.len(), layout),
                        Err(NmeaError::TooLong) => self.stats.overlong += 1,
                        Err(NmeaError::BadChecksum { .. }) => self.stats.bad_checksum += 1,
                        Err(_) => self.stats.malformed += 1,
                    }
                }
            }
        };
        self.stats.decoded += 1;
        if layout.checksum.is_none() {
            self.stats.without_checksum += 1;
        }
        Some(Sentence::from_layout(self.lines.get(begin, end), layout))
    }

    /// What was decoded and dropped so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sentence_framing_and_checksum() {
        let s = Sentence::parse(b"$IIXDR,P,1.02,B,BARO*5F\r\n").unwrap();
        assert_eq!(s.address(), "IIXDR");
        assert_eq!(s.talker(), Some(Talker::II));
        assert_eq!(s.formatter(), "XDR");
        assert_eq!(s.fields().collect::<Vec<_>>(), ["P", "1.02", "B", "BARO"]);
        assert_eq!(s.checksum(), Some(0x5F));
        // Lower-case checksum digits are accepted.
        assert!(Sentence::parse(b"$IIXDR,P,1.02,B,BARO*5f").is_ok());
        assert_eq!(
            Sentence::parse(b"$IIXDR,P,1.02,B,BARO*5E\r\n"),
            Err(NmeaError::BadChecksum {
                computed: 0x5F,
                received: 0x5E
            })
        );
        let s = Sentence::parse(b"!AIVDM,1,1,,A,13aEOK?P00PD2wVMdLDRhgvL289?,0").unwrap();
        assert_eq!(s.start(), b'!');
        assert_eq!(s.checksum(), None);
        assert_eq!(Sentence::parse(b"IIXDR,P"), Err(NmeaError::Malformed));
        assert_eq!(Sentence::parse(b"$I,P"), Err(NmeaError::Malformed));
        assert_eq!(Sentence::parse(b"$IIXDR,P\x01"), Err(NmeaError::Malformed));
        assert_eq!(Sentence::parse(b"$IIXDR,P*G0"), Err(NmeaError::Malformed));
        let long = format!("$IIXDR,{}", "1".repeat(74));
        assert_eq!(Sentence::parse(long.as_bytes()), Err(NmeaError::TooLong));
        assert!(Sentence::parse(&long.as_bytes()[..80]).is_ok());
        let s = Sentence::parse(b"$PGRMZ").unwrap();
        assert_eq!(s.talker(), None);
        assert_eq!(s.fields().count(), 0);
    }

    #[test]
    fn xdr_typed() {
        let line = b"$IIXDR,P,1.02,B,BARO,A,-3.5,D,PITCH,C,,C,ENGINE*17\r\n";
        let s = Sentence::parse(line).unwrap();
        let x = Xdr::parse(&s).unwrap();
        assert_eq!(x.measurements.len(), 3);
        assert_eq!(x.measurements[0].transducer, Transducer::PressureBar);
        assert_eq!(x.measurements[0].pressure_pa(), Some(102_000.0));
        assert_eq!(x.measurements[1].transducer, Transducer::AngleDegrees);
        assert_eq!(x.measurements[1].value, Some(-3.5));
        assert_eq!(x.measurements[2].value, None);
        assert_eq!(x.measurements[2].name, "ENGINE");
        let mut out = Vec::new();
        assert_eq!(x.emit(&mut out), Ok(line.len()));
        assert_eq!(out, line);

        let bad = |t: &str| {
            let mut v = Vec::new();
            let fields: Vec<&str> = t.split(',').collect();
            emit_sentence(&mut v, b'$', "IIXDR", &fields).unwrap();
            Xdr::parse(&Sentence::parse(&v).unwrap()).unwrap_err()
        };
        assert_eq!(bad("P,1.0,B"), NmeaError::BadField(3));
        assert_eq!(bad("P,1e5,B,X"), NmeaError::BadField(1));
        assert_eq!(bad("P,1.0,bar,X"), NmeaError::BadField(2));
        assert_eq!(bad("p,1.0,B,X"), NmeaError::BadField(0));
        let mtw = Sentence::parse(b"$YXMTW,11.5,C*17").unwrap();
        assert_eq!(Xdr::parse(&mtw), Err(NmeaError::WrongType));
    }

    #[test]
    fn mtw_typed() {
        let m = Mtw {
            talker: Talker::YX,
            celsius: Some(-1.25),
        };
        let mut out = Vec::new();
        m.emit(&mut out).unwrap();
        assert_eq!(out, b"$YXMTW,-1.25,C*39\r\n");
        assert_eq!(Mtw::parse(&Sentence::parse(&out).unwrap()), Ok(m));
        let f = Sentence::parse(b"$YXMTW,11.5,F").unwrap();
        assert_eq!(Mtw::parse(&f), Err(NmeaError::BadField(1)));
        let inf = Mtw {
            talker: Talker::YX,
            celsius: Some(f64::INFINITY),
        };
        assert_eq!(inf.emit(&mut out), Err(NmeaError::BadField(0)));
    }

    #[test]
    fn emit_refuses_bad_sentences() {
        let mut out = b"keep".to_vec();
        assert_eq!(
            emit_sentence(&mut out, b'$', "IIXDR", &["a*b"]),
            Err(NmeaError::Malformed)
        );
        let long = "x".repeat(80);
        assert_eq!(
            emit_sentence(&mut out, b'$', "IIXDR", &[&long]),
            Err(NmeaError::TooLong)
        );
        assert_eq!(out, b"keep");
    }

    #[test]
    fn decoder_resyncs_and_counts() {
        let mut d = Decoder::new();
        d.push(b"$YXMTW,11.5,C*17\r\n");
        d.push(b"$YXMTW,1$YXMTW,11.5,C*17\r\n"); // truncated, then good
        d.push(b"$YXMTW,11.5,C*16\r\n"); // bad checksum
        d.push(b"$YXMTW,11.5,C*1\r\n"); // malformed
        d.push(format!("$IIXDR,{}\r\n", "1".repeat(80)).as_bytes()); // overlong
        d.push(b"xyz\n\n$YXMTW,11.5,C\n"); // noise, blank, no checksum
        let mut n = 0;
        while let Some(s) = d.next_sentence() {
            assert_eq!(Mtw::parse(&s).unwrap().celsius, Some(11.5));
            n += 1;
        }
        assert_eq!(n, 3);
        assert_eq!(
            *d.stats(),
            Stats {
                decoded: 3,
                without_checksum: 1,
                bad_checksum: 1,
                overlong: 1,
                malformed: 2,
                noise_bytes: 3,
            }
        );
    }
}
