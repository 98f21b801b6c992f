//! LAWICEL / slcan ASCII protocol, host and adapter sides, sans-IO.
//!
//! The host sends [`Command`]s to the adapter; the adapter sends [`Response`]s (replies and
//! received frames) to the host. Each side has a `parse`/`emit` pair for single messages and a
//! streaming decoder for the bytes it receives: [`CommandDecoder`] (adapter side, reads what the
//! host sends) and [`ResponseDecoder`] (host side, reads what the adapter sends).
//!
//! Wire format: every command, reply and frame ends with CR (`\r`). A bare CR from the adapter is
//! "OK"; BEL (0x07, no CR) is "error". Frames:
//!
//! | text | meaning |
//! | --- | --- |
//! | `tiiildd..` | standard data frame: 3 hex id digits, DLC `0`-`8`, 2 hex digits per byte |
//! | `Tiiiiiiiildd..` | extended data frame: 8 hex id digits |
//! | `riiil` / `Riiiiiiiil` | standard / extended remote frame with its DLC |
//!
//! A frame from the adapter may carry a 4-hex-digit millisecond timestamp after its data (`Z1`).
//! Commands handled: `O` open, `L` open listen-only, `C` close, `S0`-`S8` bit rate, `V` version
//! (reply `Vhhss`), `N` serial number (reply `Nxxxx`), `F` status flags (reply `Fxx`), `Z0`/`Z1`
//! timestamps off/on, and the adapter's transmit acknowledgements `z` / `Z`.
//!
//! # No panics
//! Every `parse` function and both decoders are total: any byte sequence, truncated or random,
//! yields a value, an error or "incomplete", never a panic. Decoders buffer at most
//! [`MAX_LINE`] bytes of an unterminated line before dropping it.
//!
//! # Liberal decoding
//! The decoders accept lower-case hex, CRLF or bare LF line ends, empty lines (a bare CR is
//! [`Response::Ok`] / [`Command::Empty`]; an empty LF-terminated line is skipped), and repeated
//! commands (`O` twice decodes as two [`Command::Open`]). A line that does not parse is dropped,
//! counted in [`Stats`] by kind, and decoding resumes at the next line.

use crate::ascii::{self, LineBuf, LineEvent, Out, SliceOut};
use crate::can::{CAN_MAX_DLEN, CanError, CanFrame, CanId};
use thiserror::Error;

/// Longest line a decoder buffers: `T` + 8 id + DLC + 16 data + 4 timestamp is 30 bytes.
pub const MAX_LINE: usize = 64;
/// Longest encoded message including its CR (an extended frame with 8 bytes and a timestamp).
pub const MAX_ENCODED_LEN: usize = 31;

const CR: u8 = b'\r';
const LF: u8 = b'\n';
const BEL: u8 = 0x07;

/// The `Sn` bit rates. S7 is 800 kbit/s in LAWICEL's documentation and the Linux driver;
/// CANable firmware and python-can use 750 kbit/s for it. [`Bitrate::bits_per_second`] follows
/// LAWICEL.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Bitrate {
    /// `S0`: 10 kbit/s.
    S0 = 0,
    /// `S1`: 20 kbit/s.
    S1 = 1,
    /// `S2`: 50 kbit/s.
    S2 = 2,
    /// `S3`: 100 kbit/s.
    S3 = 3,
    /// `S4`: 125 kbit/s.
    S4 = 4,
    /// `S5`: 250 kbit/s.
    S5 = 5,
    /// `S6`: 500 kbit/s.
    S6 = 6,
    /// `S7`: 800 kbit/s (750 kbit/s on CANable).
    S7 = 7,
    /// `S8`: 1 Mbit/s.
    S8 = 8,
}

impl Bitrate {
    const ALL: [Bitrate; 9] = [
        Bitrate::S0,
        Bitrate::S1,
        Bitrate::S2,
        Bitrate::S3,
        Bitrate::S4,
        Bitrate::S5,
        Bitrate::S6,
        Bitrate::S7,
        Bitrate::S8,
    ];

    /// The bit rate for the digit `n` of `Sn`.
    pub fn from_code(n: u8) -> Option<Bitrate> {
        Self::ALL.get(usize::from(n)).copied()
    }

    /// The digit `n` of `Sn`.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The nominal bit rate (LAWICEL values).
    pub fn bits_per_second(self) -> u32 {
        [
            10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000,
        ][self as usize]
    }

    /// The `Sn` code for an exact LAWICEL bit rate.
    pub fn from_bits_per_second(bps: u32) -> Option<Bitrate> {
        Self::ALL.into_iter().find(|b| b.bits_per_second() == bps)
    }
}

/// Why a line did not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SlcanError {
    /// The line starts with a byte that is no known command or reply.
    #[error("unknown command or reply {0:#04x}")]
    Unknown(u8),
    /// A byte that should be a hex digit is not.
    #[error("invalid hex digit")]
    BadHex,
    /// The line has the wrong length for its type (or a DLC above 8).
    #[error("wrong length for this message")]
    BadLength,
    /// The identifier or DLC is out of range.
    #[error(transparent)]
    Frame(#[from] CanError),
    /// A byte that is not printable ASCII.
    #[error("non-ASCII byte {0:#04x}")]
    NotAscii(u8),
    /// The caller's buffer is too small for the encoded message.
    #[error("output buffer too small")]
    BufferTooSmall,
}

/// What decoders dropped, by kind, and what they delivered.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Messages delivered.
    pub decoded: u64,
    /// Lines starting with an unknown byte.
    pub unknown: u64,
    /// Lines with a bad hex digit or non-ASCII byte.
    pub bad_hex: u64,
    /// Lines of the wrong length, or with an out-of-range DLC or id.
    pub bad_length: u64,
    /// Lines longer than [`MAX_LINE`].
    pub overlong: u64,
    /// Bytes in front of a BEL that formed no message (line noise before an error reply).
    pub noise: u64,
}

impl Stats {
    fn count(&mut self, e: SlcanError) {
        match e {
            SlcanError::Unknown(_) => self.unknown += 1,
            SlcanError::BadHex | SlcanError::NotAscii(_) => self.bad_hex += 1,
            SlcanError::BadLength | SlcanError::Frame(_) | SlcanError::BufferTooSmall => {
                self.bad_length += 1
            }
        }
    }

    /// Everything dropped, all kinds together (noise counted in bytes).
    pub fn dropped(&self) -> u64 {
        self.unknown + self.bad_hex + self.bad_length + self.overlong + self.noise
    }
}

/// Parses a frame line (`t`, `T`, `r`, `R`, without CR) and its optional 4-digit timestamp.
pub fn parse_frame(line: &[u8]) -> Result<(CanFrame, Option<u16>), SlcanError> {
    let (&kind, rest) = line.split_first().ok_or(SlcanError::BadLength)?;
    let (id_len, remote) = match kind {
        b't' => (3, false),
        b'T' => (8, false),
        b'r' => (3, true),
        b'R' => (8, true),
        other => return Err(SlcanError::Unknown(other)),
    };
    if rest.len() < id_len + 1 {
        return Err(SlcanError::BadLength);
    }
    let raw = ascii::hex_u32(&rest[..id_len]).ok_or(SlcanError::BadHex)?;
    let id = if id_len == 3 {
        CanId::standard(raw)?
    } else {
        CanId::extended(raw)?
    };
    let dlc_byte = rest[id_len];
    if !dlc_byte.is_ascii_digit() {
        return Err(if ascii::hex_digit(dlc_byte).is_some() {
            SlcanError::BadLength
        } else {
            SlcanError::BadHex
        });
    }
    let dlc = dlc_byte - b'0';
    if usize::from(dlc) > CAN_MAX_DLEN {
        return Err(SlcanError::BadLength);
    }
    let rest = &rest[id_len + 1..];
    let data_len = if remote { 0 } else { 2 * usize::from(dlc) };
    let timestamp = match rest.len().checked_sub(data_len) {
        Some(0) => None,
        Some(4) => Some(ascii::hex_u32(&rest[data_len..]).ok_or(SlcanError::BadHex)? as u16),
        _ => return Err(SlcanError::BadLength),
    };
    let frame = if remote {
        CanFrame::new_remote(id, dlc)?
    } else {
        let mut data = [0u8; CAN_MAX_DLEN];
        let n = ascii::hex_bytes(&rest[..data_len], &mut data).ok_or(SlcanError::BadHex)?;
        CanFrame::new_data(id, &data[..n])?
    };
    Ok((frame, timestamp))
}

/// Writes a data or remote frame (and optional timestamp) without the CR.
///
/// Error frames have no slcan form; they are written as the data frame with the same id and data.
fn emit_frame(frame: &CanFrame, timestamp: Option<u16>, out: &mut impl Out) {
    let id = frame.id();
    let kind = match (id.is_extended(), frame.is_remote()) {
        (false, false) => b't',
        (true, false) => b'T',
        (false, true) => b'r',
        (true, true) => b'R',
    };
    out.push(kind);
    ascii::push_hex_u32(out, id.raw(), if id.is_extended() { 8 } else { 3 });
    out.push(b'0' + frame.dlc());
    for &b in frame.data() {
        ascii::push_hex_byte(out, b);
    }
    if let Some(ts) = timestamp {
        ascii::push_hex_u32(out, u32::from(ts), 4);
    }
}

fn check_ascii(line: &[u8]) -> Result<(), SlcanError> {
    match line.iter().find(|b| !(0x20..0x7F).contains(*b)) {
        Some(&b) => Err(SlcanError::NotAscii(b)),
        None => Ok(()),
    }
}

/// A message from the host to the adapter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// `O`: open the channel.
    Open,
    /// `L`: open the channel listen-only.
    ListenOnly,
    /// `C`: close the channel.
    Close,
    /// `Sn`: set the bit rate.
    SetBitrate(Bitrate),
    /// `V`: ask for the hardware and software version.
    Version,
    /// `N`: ask for the serial number.
    SerialNumber,
    /// `F`: ask for (and clear) the status flags.
    StatusFlags,
    /// `Z0` / `Z1`: turn receive timestamps off / on.
    Timestamps(bool),
    /// `t`/`T`/`r`/`R`: transmit a frame (never carries a timestamp). slcan has no error
    /// frames: an error frame given here is written as an extended data frame with its class
    /// as the id.
    Transmit(CanFrame),
    /// A bare CR (python-can sends one to flush the adapter's input).
    Empty,
}

impl Command {
    /// Parses one command line without its terminator.
    pub fn parse(line: &[u8]) -> Result<Command, SlcanError> {
        check_ascii(line)?;
        let Some((&first, rest)) = line.split_first() else {
            return Ok(Command::Empty);
        };
        let simple = |c: Command| {
            if rest.is_empty() {
                Ok(c)
            } else {
                Err(SlcanError::BadLength)
            }
        };
        match first {
            b'O' => simple(Command::Open),
            b'L' => simple(Command::ListenOnly),
            b'C' => simple(Command::Close),
            b'V' => simple(Command::Version),
            b'N' => simple(Command::SerialNumber),
            b'F' => simple(Command::StatusFlags),
            b'S' => match rest {
                [d] if d.is_ascii_digit() => Bitrate::from_code(d - b'0')
                    .map(Command::SetBitrate)
                    .ok_or(SlcanError::BadLength),
                _ => Err(SlcanError::BadLength),
            },
            b'Z' => match rest {
                b"0" => Ok(Command::Timestamps(false)),
                b"1" => Ok(Command::Timestamps(true)),
                _ => Err(SlcanError::BadLength),
            },
            b't' | b'T' | b'r' | b'R' => match parse_frame(line)? {
                (frame, None) => Ok(Command::Transmit(frame)),
                (_, Some(_)) => Err(SlcanError::BadLength),
            },
            other => Err(SlcanError::Unknown(other)),
        }
    }

    fn write(&self, out: &mut impl Out) {
        match self {
            Command::Open => out.push(b'O'),
            Command::ListenOnly => out.push(b'L'),
            Command::Close => out.push(b'C'),
            Command::SetBitrate(b) => out.extend_from_slice(&[b'S', b'0' + b.code()]),
            Command::Version => out.push(b'V'),
            Command::SerialNumber => out.push(b'N'),
            Command::StatusFlags => out.push(b'F'),
            Command::Timestamps(on) => out.extend_from_slice(if *on { b"Z1" } else { b"Z0" }),
            Command::Transmit(frame) => emit_frame(frame, None, out),
            Command::Empty => {}
        }
        out.push(CR);
    }

    /// Appends the command and its CR to `out`.
    pub fn emit(&self, out: &mut Vec<u8>) {
        self.write(out);
    }

    /// Writes the command and its CR into `buf`, returning the length written.
    pub fn emit_slice(&self, buf: &mut [u8]) -> Result<usize, SlcanError> {
        let mut so = SliceOut::new(buf);
        self.write(&mut so);
        so.finish().ok_or(SlcanError::BufferTooSmall)
    }
}

/// Status flag bits of the `Fxx` reply (LAWICEL).
pub mod status {
    /// Receive FIFO full.
    pub const RX_FIFO_FULL: u8 = 0x01;
    /// Transmit FIFO full.
    pub const TX_FIFO_FULL: u8 = 0x02;
    /// Error warning.
    pub const ERROR_WARNING: u8 = 0x04;
    /// Data overrun.
    pub const DATA_OVERRUN: u8 = 0x08;
    /// Error passive.
    pub const ERROR_PASSIVE: u8 = 0x20;
    /// Arbitration lost.
    pub const ARBITRATION_LOST: u8 = 0x40;
    /// Bus error.
    pub const BUS_ERROR: u8 = 0x80;
}

/// Bus state in the Linux kernel's slcan state line (`s` + state + counters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusState {
    /// `a`: error active.
    Active,
    /// `w`: error warning.
    Warning,
    /// `p`: error passive.
    Passive,
    /// `b`: bus off.
    BusOff,
}

impl BusState {
    fn code(self) -> u8 {
        match self {
            BusState::Active => b'a',
            BusState::Warning => b'w',
            BusState::Passive => b'p',
            BusState::BusOff => b'b',
        }
    }

    fn from_code(c: u8) -> Option<BusState> {
        Some(match c {
            b'a' => BusState::Active,
            b'w' => BusState::Warning,
            b'p' => BusState::Passive,
            b'b' => BusState::BusOff,
            _ => return None,
        })
    }
}

/// Bus errors of the Linux kernel's slcan error line (`e` + count + one letter each), as bits.
pub mod bus_error {
    /// `a`: acknowledgement error.
    pub const ACK: u8 = 0x01;
    /// `b`: bit-0 error.
    pub const BIT0: u8 = 0x02;
    /// `B`: bit-1 error.
    pub const BIT1: u8 = 0x04;
    /// `c`: CRC error.
    pub const CRC: u8 = 0x08;
    /// `f`: form error.
    pub const FORM: u8 = 0x10;
    /// `o`: receive overrun.
    pub const RX_OVERRUN: u8 = 0x20;
    /// `O`: transmit overrun.
    pub const TX_OVERRUN: u8 = 0x40;
    /// `s`: stuff error.
    pub const STUFF: u8 = 0x80;

    /// Each bit with its letter, in the order they are written.
    pub(crate) const LETTERS: [(u8, u8); 8] = [
        (ACK, b'a'),
        (BIT0, b'b'),
        (BIT1, b'B'),
        (CRC, b'c'),
        (FORM, b'f'),
        (RX_OVERRUN, b'o'),
        (TX_OVERRUN, b'O'),
        (STUFF, b's'),
    ];
}

/// A message from the adapter to the host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Response {
    /// A bare CR: the last command succeeded.
    Ok,
    /// BEL: the last command failed.
    Error,
    /// A received frame, with its millisecond timestamp when timestamps are on. As for
    /// [`Command::Transmit`], an error frame is written as an extended data frame.
    Frame {
        /// The frame (data or remote).
        frame: CanFrame,
        /// Milliseconds, 0..=59999 on LAWICEL adapters (any `u16` is accepted).
        timestamp: Option<u16>,
    },
    /// `Vhhss`: hardware and software version, two hex digits each (`V1013` is 0x10, 0x13).
    Version {
        /// Hardware version.
        hardware: u8,
        /// Software version.
        software: u8,
    },
    /// `Nxxxx`: four alphanumeric ASCII characters.
    Serial([u8; 4]),
    /// `Fxx`: status flags, see [`status`].
    Status(u8),
    /// `z` / `Z`: a standard / extended frame was queued for transmission.
    Sent {
        /// `Z` (extended) rather than `z`.
        extended: bool,
    },
    /// The Linux kernel's state line, `sSRRRTTT`: bus state and the receive and transmit error
    /// counters in three decimal digits each (`sb256256` is bus-off with both at 256).
    BusState {
        /// The state.
        state: BusState,
        /// Receive error counter, 0..=999.
        rx_errors: u16,
        /// Transmit error counter, 0..=999.
        tx_errors: u16,
    },
    /// The Linux kernel's error line, `eN` and N letters (`e3bcO`: bit-0, CRC and transmit
    /// overrun errors), as [`bus_error`] bits.
    BusErrors(u8),
}

impl Response {
    /// Parses one CR-terminated reply without its CR (an empty line is [`Response::Ok`]).
    /// BEL is not a line: pass `[0x07]` to get [`Response::Error`].
    pub fn parse(line: &[u8]) -> Result<Response, SlcanError> {
        if line == [BEL] {
            return Ok(Response::Error);
        }
        check_ascii(line)?;
        let Some((&first, rest)) = line.split_first() else {
            return Ok(Response::Ok);
        };
        match first {
            b't' | b'T' | b'r' | b'R' => {
                let (frame, timestamp) = parse_frame(line)?;
                Ok(Response::Frame { frame, timestamp })
            }
            b'z' | b'Z' if rest.is_empty() => Ok(Response::Sent {
                extended: first == b'Z',
            }),
            b'V' => {
                let mut v = [0u8; 2];
                if rest.len() != 4 {
                    return Err(SlcanError::BadLength);
                }
                ascii::hex_bytes(rest, &mut v).ok_or(SlcanError::BadHex)?;
                Ok(Response::Version {
                    hardware: v[0],
                    software: v[1],
                })
            }
            b'N' => match rest {
                [a, b, c, d] => {
                    let s = [*a, *b, *c, *d];
                    if s.iter().all(u8::is_ascii_alphanumeric) {
                        Ok(Response::Serial(s))
                    } else {
                        Err(SlcanError::BadHex)
                    }
                }
                _ => Err(SlcanError::BadLength),
            },
            b'F' => {
                let mut v = [0u8; 1];
                if rest.len() != 2 {
                    return Err(SlcanError::BadLength);
                }
                ascii::hex_bytes(rest, &mut v).ok_or(SlcanError::BadHex)?;
                Ok(Response::Status(v[0]))
            }
            b'z' | b'Z' => Err(SlcanError::BadLength),
            b's' => {
                let [st, digits @ ..] = rest else {
                    return Err(SlcanError::BadLength);
                };
                let state = BusState::from_code(*st).ok_or(SlcanError::Unknown(*st))?;
                if digits.len() != 6 {
                    return Err(SlcanError::BadLength);
                }
                let dec = |d: &[u8]| -> Result<u16, SlcanError> {
                    d.iter().try_fold(0u16, |acc, &c| {
                        if c.is_ascii_digit() {
                            Ok(acc * 10 + u16::from(c - b'0'))
                        } else {
                            Err(SlcanError::BadHex)
                        }
                    })
                };
                Ok(Response::BusState {
                    state,
                    rx_errors: dec(&digits[..3])?,
                    tx_errors: dec(&digits[3..])?,
                })
            }
            b'e' => {
                let [n, letters @ ..] = rest else {
                    return Err(SlcanError::BadLength);
                };
                if !(b'0'..=b'8').contains(n) || letters.len() != usize::from(n - b'0') {
                    return Err(SlcanError::BadLength);
                }
                let mut bits = 0u8;
                for &c in letters {
                    let (bit, _) = bus_error::LETTERS
                        .iter()
                        .find(|(_, l)| *l == c)
                        .ok_or(SlcanError::Unknown(c))?;
                    bits |= bit;
                }
                Ok(Response::BusErrors(bits))
            }
            other => Err(SlcanError::Unknown(other)),
        }
    }

    fn write(&self, out: &mut impl Out) {
        match self {
            Response::Ok => {}
            Response::Error => {
                out.push(BEL);
                return;
            }
            Response::Frame { frame, timestamp } => emit_frame(frame, *timestamp, out),
            Response::Version { hardware, software } => {
                out.push(b'V');
                ascii::push_hex_byte(out, *hardware);
                ascii::push_hex_byte(out, *software);
            }
            Response::Serial(s) => {
                out.push(b'N');
                out.extend_from_slice(s);
            }
            Response::Status(f) => {
                out.push(b'F');
                ascii::push_hex_byte(out, *f);
            }
            Response::Sent { extended } => out.push(if *extended { b'Z' } else { b'z' }),
            Response::BusState {
                state,
                rx_errors,
                tx_errors,
            } => {
                out.push(b's');
                out.push(state.code());
                for v in [*rx_errors, *tx_errors] {
                    let v = v.min(999);
                    out.extend_from_slice(&[
                        b'0' + (v / 100) as u8,
                        b'0' + (v / 10 % 10) as u8,
                        b'0' + (v % 10) as u8,
                    ]);
                }
            }
            Response::BusErrors(bits) => {
                out.push(b'e');
                out.push(b'0' + bits.count_ones() as u8);
                for (bit, letter) in bus_error::LETTERS {
                    if bits & bit != 0 {
                        out.push(letter);
                    }
                }
            }
        }
        out.push(CR);
    }

    /// Appends the reply (with its CR, or a lone BEL for [`Response::Error`]) to `out`.
    ///
    /// A [`Response::Serial`] with non-alphanumeric bytes is written as given and will not parse
    /// back.
    pub fn emit(&self, out: &mut Vec<u8>) {
        self.write(out);
    }

    /// Writes the reply into `buf`, returning the length written.
    pub fn emit_slice(&self, buf: &mut [u8]) -> Result<usize, SlcanError> {
        let mut so = SliceOut::new(buf);
        self.write(&mut so);
        so.finish().ok_or(SlcanError::BufferTooSmall)
    }
}

/// Splits a byte stream into slcan lines: CR, LF and BEL terminate; empty LF lines are skipped.
#[derive(Debug, Clone)]
struct Lines {
    buf: LineBuf,
    stats: Stats,
}

enum Line {
    /// Line content range and whether it ended with BEL.
    Text(usize, usize, bool),
}

impl Lines {
    fn new() -> Self {
        Lines {
            buf: LineBuf::new(MAX_LINE),
            stats: Stats::default(),
        }
    }

    fn next(&mut self) -> Option<Line> {
        loop {
            match self.buf.next_line(|b| b == CR || b == LF || b == BEL)? {
                LineEvent::Overlong => self.stats.overlong += 1,
                LineEvent::Line { start, end, term } => {
                    if term == LF && start == end {
                        continue;
                    }
                    return Some(Line::Text(start, end, term == BEL));
                }
            }
        }
    }
}

/// Adapter side: decodes the host's byte stream into [`Command`]s.
///
/// ```
/// use protocols::slcan::{Bitrate, Command, CommandDecoder};
/// let mut d = CommandDecoder::new();
/// d.push(b"C\rS6\r\rO\rO\r");
/// let mut got = Vec::new();
/// while let Some(c) = d.next_command() {
///     got.push(c);
/// }
/// assert_eq!(got, [Command::Close, Command::SetBitrate(Bitrate::S6), Command::Empty,
///                  Command::Open, Command::Open]);
/// ```
#[derive(Debug, Clone)]
pub struct CommandDecoder {
    lines: Lines,
}

impl Default for CommandDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl CommandDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        CommandDecoder {
            lines: Lines::new(),
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.lines.buf.push(bytes);
    }

    /// The next complete command; `None` means more bytes are needed. Bad lines are dropped
    /// and counted.
    pub fn next_command(&mut self) -> Option<Command> {
        loop {
            let Line::Text(start, end, bel) = self.lines.next()?;
            if bel {
                // A BEL has no meaning from the host: the line before it is noise.
                self.lines.stats.noise += (end - start) as u64 + 1;
                continue;
            }
            match Command::parse(self.lines.buf.get(start, end)) {
                Ok(c) => {
                    self.lines.stats.decoded += 1;
                    return Some(c);
                }
                Err(e) => self.lines.stats.count(e),
            }
        }
    }

    /// What was decoded and dropped so far.
    pub fn stats(&self) -> &Stats {
        &self.lines.stats
    }

    /// Bytes buffered in an incomplete line.
    pub fn pending(&self) -> usize {
        self.lines.buf.pending()
    }
}

/// Host side: decodes the adapter's byte stream into [`Response`]s.
///
/// ```
/// use protocols::slcan::{Response, ResponseDecoder};
/// let mut d = ResponseDecoder::new();
/// d.push(b"\r\x07t12320102\r\nt1");
/// assert_eq!(d.next_response(), Some(Response::Ok));
/// assert_eq!(d.next_response(), Some(Response::Error));
/// assert!(matches!(d.next_response(), Some(Response::Frame { .. })));
/// assert_eq!(d.next_response(), None); // "t1" is incomplete, not an error
/// ```
#[derive(Debug, Clone)]
pub struct ResponseDecoder {
    lines: Lines,
}

impl Default for ResponseDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl ResponseDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        ResponseDecoder {
            lines: Lines::new(),
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.lines.buf.push(bytes);
    }

    /// The next complete reply or frame; `None` means more bytes are needed. Bad lines are
    /// dropped and counted; bytes in front of a BEL count as noise and the BEL is still
    /// delivered as [`Response::Error`].
    pub fn next_response(&mut self) -> Option<Response> {
        loop {
            let Line::Text(start, end, bel) = self.lines.next()?;
            if bel {
                self.lines.stats.noise += (end - start) as u64;
                self.lines.stats.decoded += 1;
                return Some(Response::Error);
            }
            match Response::parse(self.lines.buf.get(start, end)) {
                Ok(r) => {
                    self.lines.stats.decoded += 1;
                    return Some(r);
                }
                Err(e) => self.lines.stats.count(e),
            }
        }
    }

    /// What was decoded and dropped so far.
    pub fn stats(&self) -> &Stats {
        &self.lines.stats
    }

    /// Bytes buffered in an incomplete line.
    pub fn pending(&self) -> usize {
        self.lines.buf.pending()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn std_id(id: u32) -> CanId {
        CanId::standard(id).unwrap()
    }

    #[test]
    fn frames_parse_and_emit() {
        let (f, ts) = parse_frame(b"t1232ABcd").unwrap();
        assert_eq!(f.id(), std_id(0x123));
        assert_eq!(f.data(), &[0xAB, 0xCD]);
        assert_eq!(ts, None);

        let (f, ts) = parse_frame(b"T1FFFFFFF0EA5F").unwrap();
        assert_eq!(f.id().raw(), 0x1FFF_FFFF);
        assert!(f.data().is_empty());
        assert_eq!(ts, Some(0xEA5F));

        let (f, _) = parse_frame(b"r7FF8").unwrap();
        assert!(f.is_remote());
        assert_eq!(f.dlc(), 8);

        assert_eq!(
            parse_frame(b"t8000"),
            Err(CanError::StandardIdTooLarge(0x800).into())
        );
        assert_eq!(
            parse_frame(b"T200000000"),
            Err(CanError::ExtendedIdTooLarge(0x2000_0000).into())
        );
        assert_eq!(parse_frame(b"t1239"), Err(SlcanError::BadLength));
        assert_eq!(parse_frame(b"t1232AB"), Err(SlcanError::BadLength));
        assert_eq!(parse_frame(b"t1231XY"), Err(SlcanError::BadHex));
        assert_eq!(parse_frame(b"t12"), Err(SlcanError::BadLength));

        let mut out = Vec::new();
        Response::Frame {
            frame: CanFrame::new_data(std_id(0x12), &[1, 0xFE]).unwrap(),
            timestamp: Some(0x1F),
        }
        .emit(&mut out);
        assert_eq!(out, b"t012201FE001F\r");
    }

    #[test]
    fn commands() {
        for (text, cmd) in [
            (&b"O"[..], Command::Open),
            (b"L", Command::ListenOnly),
            (b"C", Command::Close),
            (b"S0", Command::SetBitrate(Bitrate::S0)),
            (b"S8", Command::SetBitrate(Bitrate::S8)),
            (b"V", Command::Version),
            (b"N", Command::SerialNumber),
            (b"F", Command::StatusFlags),
            (b"Z1", Command::Timestamps(true)),
            (b"Z0", Command::Timestamps(false)),
            (b"", Command::Empty),
        ] {
            assert_eq!(Command::parse(text), Ok(cmd));
            let mut out = Vec::new();
            cmd.emit(&mut out);
            assert_eq!(&out[..out.len() - 1], text);
            assert_eq!(out.last(), Some(&CR));
        }
        assert_eq!(Command::parse(b"S9"), Err(SlcanError::BadLength));
        assert_eq!(Command::parse(b"OX"), Err(SlcanError::BadLength));
        assert_eq!(Command::parse(b"Q"), Err(SlcanError::Unknown(b'Q')));
        assert_eq!(
            Command::parse(b"t1230AAAA"),
            Err(SlcanError::BadLength),
            "a host frame carries no timestamp"
        );
        assert_eq!(Bitrate::S7.bits_per_second(), 800_000);
        assert_eq!(Bitrate::from_bits_per_second(500_000), Some(Bitrate::S6));
    }

    #[test]
    fn replies() {
        assert_eq!(
            Response::parse(b"V1013"),
            Ok(Response::Version {
                hardware: 0x10,
                software: 0x13
            })
        );
        assert_eq!(Response::parse(b"NA1b2"), Ok(Response::Serial(*b"A1b2")));
        assert_eq!(Response::parse(b"F0c"), Ok(Response::Status(0x0C)));
        assert_eq!(
            Response::parse(b"z"),
            Ok(Response::Sent { extended: false })
        );
        assert_eq!(Response::parse(b"Z"), Ok(Response::Sent { extended: true }));
        assert_eq!(Response::parse(b""), Ok(Response::Ok));
        assert_eq!(Response::parse(b"N12"), Err(SlcanError::BadLength));
        assert_eq!(Response::parse(b"t123\x001"), Err(SlcanError::NotAscii(0)));
        let mut buf = [0u8; 4];
        assert_eq!(Response::Error.emit_slice(&mut buf), Ok(1));
        assert_eq!(buf[0], BEL);
        assert_eq!(
            Response::Version {
                hardware: 1,
                software: 2
            }
            .emit_slice(&mut buf),
            Err(SlcanError::BufferTooSmall)
        );
    }

    #[test]
    fn decoder_resyncs_and_counts() {
        let mut d = ResponseDecoder::new();
        d.push(b"garbage\rt1231AA\r\x80\x81\rq\r");
        d.push(&[b'x'; 100]);
        d.push(b"\rXY\x07t1230\r\n");
        let mut got = Vec::new();
        while let Some(r) = d.next_response() {
            got.push(r);
        }
        assert_eq!(got.len(), 3, "{got:?}");
        assert!(matches!(got[0], Response::Frame { .. }));
        assert_eq!(got[1], Response::Error);
        assert!(matches!(got[2], Response::Frame { .. }));
        let s = d.stats();
        assert_eq!(s.decoded, 3);
        assert_eq!(s.unknown, 2, "'garbage' and 'q'");
        assert_eq!(s.bad_hex, 1);
        assert_eq!(s.overlong, 1);
        assert_eq!(s.noise, 2);
        assert_eq!(d.pending(), 0);
    }

    #[test]
    fn command_decoder_handles_crlf_and_lowercase() {
        let mut d = CommandDecoder::new();
        d.push(b"S6\r\nO\r\nt7ff1ab\r\n");
        assert_eq!(d.next_command(), Some(Command::SetBitrate(Bitrate::S6)));
        assert_eq!(d.next_command(), Some(Command::Open));
        let Some(Command::Transmit(f)) = d.next_command() else {
            panic!("expected a frame")
        };
        assert_eq!(f.id(), std_id(0x7FF));
        assert_eq!(f.data(), &[0xAB]);
        assert_eq!(d.next_command(), None);
        assert_eq!(d.stats().dropped(), 0);
    }
}

#[cfg(test)]
mod kernel_line_tests {
    use super::*;

    #[test]
    fn the_kernels_state_and_error_lines_parse_and_emit() {
        let bus_off = Response::BusState {
            state: BusState::BusOff,
            rx_errors: 256,
            tx_errors: 256,
        };
        assert_eq!(Response::parse(b"sb256256"), Ok(bus_off));
        let active = Response::BusState {
            state: BusState::Active,
            rx_errors: 57,
            tx_errors: 33,
        };
        assert_eq!(Response::parse(b"sa057033"), Ok(active));
        let three = bus_error::BIT0 | bus_error::CRC | bus_error::TX_OVERRUN;
        assert_eq!(Response::parse(b"e3bcO"), Ok(Response::BusErrors(three)));
        assert_eq!(
            Response::parse(b"e1a"),
            Ok(Response::BusErrors(bus_error::ACK))
        );
        for r in [
            bus_off,
            active,
            Response::BusErrors(three),
            Response::BusErrors(0),
        ] {
            let mut out = Vec::new();
            r.emit(&mut out);
            assert_eq!(out.last(), Some(&CR));
            assert_eq!(
                Response::parse(&out[..out.len() - 1]),
                Ok(r),
                "{:?}",
                String::from_utf8_lossy(&out)
            );
        }
        assert!(Response::parse(b"sx000000").is_err(), "unknown state");
        assert!(Response::parse(b"sa0570").is_err(), "short counters");
        assert!(Response::parse(b"sa05703x").is_err(), "non-digit counter");
        assert!(
            Response::parse(b"e2a").is_err(),
            "count does not match the letters"
        );
        assert!(Response::parse(b"e1z").is_err(), "unknown error letter");
    }

    #[test]
    fn the_host_decoder_delivers_kernel_lines_between_frames() {
        let mut d = ResponseDecoder::new();
        d.push(b"t1230\rsp128000\re1s\r");
        assert!(matches!(d.next_response(), Some(Response::Frame { .. })));
        assert_eq!(
            d.next_response(),
            Some(Response::BusState {
                state: BusState::Passive,
                rx_errors: 128,
                tx_errors: 0
            })
        );
        assert_eq!(
            d.next_response(),
            Some(Response::BusErrors(bus_error::STUFF))
        );
        assert_eq!(d.next_response(), None);
    }
}
