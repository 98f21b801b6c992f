//! socketcand raw mode, server and client sides, sans-IO.
//!
//! socketcand speaks in `< ... >` tokens of space-separated words over TCP. A raw-mode session:
//!
//! ```text
//! server: < hi >
//! client: < open can0 >       server: < ok >
//! client: < rawmode >         server: < ok >
//! server: < frame 123 1436509052.249713 2A366C >      (received frame, data contiguous hex)
//! client: < send 123 3 2A 36 6C >                     (frame to transmit, one word per byte)
//! server: < error could not open bus >                (any failure)
//! ```
//!
//! Identifiers are hex: 1-3 digits are a standard id, 4-8 digits an extended one; ids are written
//! as 3 or 8 digits. Only classic data frames travel in raw mode here: encoding a remote or error
//! frame is refused with [`SocketcandError::Unsupported`]. `< echo >` is understood both ways.
//!
//! [`ServerMessage`] is what a server sends (a client decodes it with [`ServerDecoder`]);
//! [`ClientMessage`] is what a client sends (a server decodes it with [`ClientDecoder`]).
//!
//! # No panics
//! `parse_token` and the decoders are total on any input; a decoder buffers at most
//! [`MAX_TOKEN`] bytes of an unterminated token.

use crate::ascii;
use crate::can::{CAN_MAX_DLEN, CanError, CanFrame, CanId};
use crate::candump::IfName;
use std::marker::PhantomData;
use thiserror::Error;

/// Longest token content (between `<` and `>`) a decoder accepts.
pub const MAX_TOKEN: usize = 256;

/// Why a token did not parse or a message could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SocketcandError {
    /// The first word is no command this side understands.
    #[error("unknown command")]
    Unknown,
    /// Wrong number of words, or a malformed word.
    #[error("malformed arguments")]
    BadArgs,
    /// The id is not 1-8 hex digits.
    #[error("malformed CAN id")]
    BadId,
    /// The timestamp is not `SECONDS.FRACTION` with 1-6 fractional digits.
    #[error("malformed timestamp")]
    BadTimestamp,
    /// The frame's id or length is out of range.
    #[error(transparent)]
    Frame(#[from] CanError),
    /// Remote and error frames have no raw-mode form here.
    #[error("remote and error frames are not supported in raw mode")]
    Unsupported,
    /// Error text containing `<`, `>` or non-printable bytes.
    #[error("text not allowed inside a token")]
    BadText,
}

/// A raw-mode receive timestamp: seconds and microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Timestamp {
    /// Whole seconds.
    pub secs: u64,
    /// Microseconds, 0..1_000_000.
    pub usecs: u32,
}

/// What a socketcand server sends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ServerMessage {
    /// `< hi >`: greeting on connect.
    Hi,
    /// `< ok >`: the last command succeeded.
    Ok,
    /// `< error TEXT >`: the last command failed. Parsing joins the words with single spaces.
    Error(String),
    /// `< echo >`: reply to the client's echo.
    Echo,
    /// `< frame ID SEC.USEC HEXDATA >`: a received frame.
    Frame {
        /// The data frame.
        frame: CanFrame,
        /// When it was received.
        timestamp: Timestamp,
    },
}

/// What a socketcand client sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClientMessage {
    /// `< open BUS >`.
    Open(IfName),
    /// `< rawmode >`.
    RawMode,
    /// `< echo >`.
    Echo,
    /// `< send ID LEN B0 B1 ... >`: transmit a data frame.
    Send(CanFrame),
}

fn words(content: &[u8]) -> impl Iterator<Item = &[u8]> {
    content
        .split(|b| b.is_ascii_whitespace())
        .filter(|w| !w.is_empty())
}

fn parse_id(w: &[u8]) -> Result<CanId, SocketcandError> {
    let raw = ascii::hex_u32(w).ok_or(SocketcandError::BadId)?;
    Ok(if w.len() <= 3 {
        CanId::standard(raw)?
    } else {
        CanId::extended(raw)?
    })
}

fn parse_timestamp(w: &[u8]) -> Result<Timestamp, SocketcandError> {
    let dot = w
        .iter()
        .position(|&b| b == b'.')
        .ok_or(SocketcandError::BadTimestamp)?;
    let secs = ascii::dec_u64(&w[..dot]).ok_or(SocketcandError::BadTimestamp)?;
    let frac = &w[dot + 1..];
    if frac.len() > 6 {
        return Err(SocketcandError::BadTimestamp);
    }
    let mut usecs = ascii::dec_u64(frac).ok_or(SocketcandError::BadTimestamp)? as u32;
    for _ in frac.len()..6 {
        usecs *= 10;
    }
    Ok(Timestamp { secs, usecs })
}

fn data_frame(frame: &CanFrame) -> Result<&CanFrame, SocketcandError> {
    if frame.is_remote() || frame.is_error() {
        Err(SocketcandError::Unsupported)
    } else {
        Ok(frame)
    }
}

fn push_id(out: &mut Vec<u8>, id: CanId) {
    ascii::push_hex_u32(out, id.raw(), if id.is_extended() { 8 } else { 3 });
}

/// A message type the streaming [`Decoder`] can produce.
pub trait Message: Sized {
    /// Parses a token's content, the bytes between `<` and `>`.
    fn parse_token(content: &[u8]) -> Result<Self, SocketcandError>;
}

impl Message for ServerMessage {
    fn parse_token(content: &[u8]) -> Result<Self, SocketcandError> {
        let mut w = words(content);
        let cmd = w.next().ok_or(SocketcandError::Unknown)?;
        let rest: Vec<&[u8]> = w.collect();
        match (cmd, rest.as_slice()) {
            (b"hi", []) => Ok(ServerMessage::Hi),
            (b"ok", []) => Ok(ServerMessage::Ok),
            (b"echo", []) => Ok(ServerMessage::Echo),
            (b"error", _) => {
                let text = rest
                    .iter()
                    .map(|w| String::from_utf8_lossy(w))
                    .collect::<Vec<_>>()
                    .join(" ");
                Ok(ServerMessage::Error(text))
            }
            (b"frame", [id, ts, data @ ..]) if data.len() <= 1 => {
                let id = parse_id(id)?;
                let timestamp = parse_timestamp(ts)?;
                let mut buf = [0u8; CAN_MAX_DLEN];
                let hex = data.first().copied().unwrap_or(b"");
                let n = if hex.len() > 2 * CAN_MAX_DLEN && hex.len().is_multiple_of(2) {
                    return Err(CanError::DataTooLong(hex.len() / 2).into());
                } else {
                    ascii::hex_bytes(hex, &mut buf).ok_or(SocketcandError::BadArgs)?
                };
                Ok(ServerMessage::Frame {
                    frame: CanFrame::new_data(id, &buf[..n])?,
                    timestamp,
                })
            }
            (b"hi" | b"ok" | b"echo" | b"frame", _) => Err(SocketcandError::BadArgs),
            _ => Err(SocketcandError::Unknown),
        }
    }
}

impl ServerMessage {
    /// Appends the token (`< ... >`, no line end).
    pub fn emit(&self, out: &mut Vec<u8>) -> Result<(), SocketcandError> {
        match self {
            ServerMessage::Hi => out.extend_from_slice(b"< hi >"),
            ServerMessage::Ok => out.extend_from_slice(b"< ok >"),
            ServerMessage::Echo => out.extend_from_slice(b"< echo >"),
            ServerMessage::Error(text) => {
                if text
                    .bytes()
                    .any(|b| b == b'<' || b == b'>' || !(0x20..0x7F).contains(&b))
                {
                    return Err(SocketcandError::BadText);
                }
                out.extend_from_slice(b"< error ");
                if !text.trim().is_empty() {
                    out.extend_from_slice(text.as_bytes());
                    out.push(b' ');
                }
                out.push(b'>');
            }
            ServerMessage::Frame { frame, timestamp } => {
                let frame = data_frame(frame)?;
                if timestamp.usecs >= 1_000_000 {
                    return Err(SocketcandError::BadTimestamp);
                }
                out.extend_from_slice(b"< frame ");
                push_id(out, frame.id());
                out.push(b' ');
                out.extend_from_slice(
                    format!("{}.{:06} ", timestamp.secs, timestamp.usecs).as_bytes(),
                );
                for &b in frame.data() {
                    ascii::push_hex_byte(out, b);
                }
                if !frame.data().is_empty() {
                    out.push(b' ');
                }
                out.push(b'>');
            }
        }
        Ok(())
    }
}

impl Message for ClientMessage {
    fn parse_token(content: &[u8]) -> Result<Self, SocketcandError> {
        let mut w = words(content);
        let cmd = w.next().ok_or(SocketcandError::Unknown)?;
        match cmd {
            b"open" => {
                let name = w.next().ok_or(SocketcandError::BadArgs)?;
                if w.next().is_some() {
                    return Err(SocketcandError::BadArgs);
                }
                Ok(ClientMessage::Open(
                    IfName::new(name).map_err(|_| SocketcandError::BadArgs)?,
                ))
            }
            b"rawmode" | b"echo" => {
                if w.next().is_some() {
                    return Err(SocketcandError::BadArgs);
                }
                Ok(if cmd == b"echo" {
                    ClientMessage::Echo
                } else {
                    ClientMessage::RawMode
                })
            }
            b"send" => {
                let id = parse_id(w.next().ok_or(SocketcandError::BadArgs)?)?;
                let len = match w.next().ok_or(SocketcandError::BadArgs)? {
                    [d] if d.is_ascii_digit() => usize::from(d - b'0'),
                    _ => return Err(SocketcandError::BadArgs),
                };
                if len > CAN_MAX_DLEN {
                    return Err(CanError::DataTooLong(len).into());
                }
                let mut data = [0u8; CAN_MAX_DLEN];
                let mut n = 0;
                for byte in w {
                    if n == len || byte.len() > 2 {
                        return Err(SocketcandError::BadArgs);
                    }
                    data[n] = ascii::hex_u32(byte).ok_or(SocketcandError::BadArgs)? as u8;
                    n += 1;
                }
                if n != len {
                    return Err(SocketcandError::BadArgs);
                }
                Ok(ClientMessage::Send(CanFrame::new_data(id, &data[..n])?))
            }
            _ => Err(SocketcandError::Unknown),
        }
    }
}

impl ClientMessage {
    /// Appends the token (`< ... >`, no line end).
    pub fn emit(&self, out: &mut Vec<u8>) -> Result<(), SocketcandError> {
        match self {
            ClientMessage::Open(bus) => {
                out.extend_from_slice(b"< open ");
                out.extend_from_slice(bus.as_str().as_bytes());
                out.extend_from_slice(b" >");
            }
            ClientMessage::RawMode => out.extend_from_slice(b"< rawmode >"),
            ClientMessage::Echo => out.extend_from_slice(b"< echo >"),
            ClientMessage::Send(frame) => {
                let frame = data_frame(frame)?;
                out.extend_from_slice(b"< send ");
                push_id(out, frame.id());
                out.push(b' ');
                out.push(b'0' + frame.dlc());
                for &b in frame.data() {
                    out.push(b' ');
                    ascii::push_hex_byte(out, b);
                }
                out.extend_from_slice(b" >");
            }
        }
        Ok(())
    }
}

/// What a decoder delivered and dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Messages delivered.
    pub decoded: u64,
    /// Tokens whose command this side does not know.
    pub unknown: u64,
    /// Tokens that did not parse, including ones cut short by a new `<`.
    pub malformed: u64,
    /// Tokens longer than [`MAX_TOKEN`].
    pub overlong: u64,
    /// Non-whitespace bytes outside any token.
    pub noise_bytes: u64,
}

/// Streaming `< ... >` token decoder producing `M` ([`ServerMessage`] or [`ClientMessage`]).
///
/// ```
/// use protocols::socketcand::{ServerDecoder, ServerMessage};
/// let mut d = ServerDecoder::new();
/// d.push(b"< hi >< ok ><fra");
/// assert_eq!(d.next_message(), Some(ServerMessage::Hi));
/// assert_eq!(d.next_message(), Some(ServerMessage::Ok));
/// assert_eq!(d.next_message(), None); // incomplete, not an error
/// ```
#[derive(Debug, Clone)]
pub struct Decoder<M> {
    buf: Vec<u8>,
    start: usize,
    discarding: bool,
    stats: Stats,
    _message: PhantomData<fn() -> M>,
}

/// Decodes what a server sends (used by a client).
pub type ServerDecoder = Decoder<ServerMessage>;
/// Decodes what a client sends (used by a server).
pub type ClientDecoder = Decoder<ClientMessage>;

impl<M: Message> Default for Decoder<M> {
    fn default() -> Self {
        Self::new()
    }
}

impl<M: Message> Decoder<M> {
    /// An empty decoder.
    pub fn new() -> Self {
        Decoder {
            buf: Vec::new(),
            start: 0,
            discarding: false,
            stats: Stats::default(),
            _message: PhantomData,
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    fn noise(&mut self, from: usize, to: usize) {
        self.stats.noise_bytes += self.buf[from..to]
            .iter()
            .filter(|b| !b.is_ascii_whitespace())
            .count() as u64;
    }

    /// The next message; `None` means more bytes are needed. Bad tokens are dropped and counted.
    pub fn next_message(&mut self) -> Option<M> {
        loop {
            let rest = &self.buf[self.start..];
            if self.discarding {
                match rest.iter().position(|&b| b == b'<' || b == b'>') {
                    None => {
                        self.buf.clear();
                        self.start = 0;
                        return None;
                    }
                    Some(i) => {
                        self.discarding = false;
                        self.start += i + usize::from(rest[i] == b'>');
                        continue;
                    }
                }
            }
            let Some(lt) = rest.iter().position(|&b| b == b'<') else {
                self.noise(self.start, self.buf.len());
                self.start = self.buf.len();
                return None;
            };
            self.noise(self.start, self.start + lt);
            self.start += lt;
            let body = &self.buf[self.start + 1..];
            match body.iter().position(|&b| b == b'>' || b == b'<') {
                None => {
                    if body.len() > MAX_TOKEN {
                        self.stats.overlong += 1;
                        self.discarding = true;
                        self.buf.clear();
                        self.start = 0;
                    }
                    return None;
                }
                Some(i) if body[i] == b'<' => {
                    // A token cut short by a new `<`; one that had already grown past the
                    // limit counts as overlong, as it would had it arrived in pieces.
                    if i > MAX_TOKEN {
                        self.stats.overlong += 1;
                    } else {
                        self.stats.malformed += 1;
                    }
                    self.start += 1 + i;
                }
                Some(i) => {
                    let content = &body[..i];
                    let result = if i > MAX_TOKEN {
                        None
                    } else {
                        Some(M::parse_token(content))
                    };
                    self.start += i + 2;
                    match result {
                        None => self.stats.overlong += 1,
                        Some(Ok(m)) => {
                            self.stats.decoded += 1;
                            return Some(m);
                        }
                        Some(Err(SocketcandError::Unknown)) => self.stats.unknown += 1,
                        Some(Err(_)) => self.stats.malformed += 1,
                    }
                }
            }
        }
    }

    /// What was decoded and dropped so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: CanId, data: &[u8]) -> CanFrame {
        CanFrame::new_data(id, data).unwrap()
    }

    #[test]
    fn server_messages() {
        let p = |s: &[u8]| ServerMessage::parse_token(s);
        assert_eq!(p(b" hi "), Ok(ServerMessage::Hi));
        assert_eq!(p(b" ok "), Ok(ServerMessage::Ok));
        assert_eq!(
            p(b" error could not open bus "),
            Ok(ServerMessage::Error("could not open bus".into()))
        );
        let id = CanId::standard(0x123).unwrap();
        assert_eq!(
            p(b" frame 123 1436509052.249713 2A366C "),
            Ok(ServerMessage::Frame {
                frame: frame(id, &[0x2A, 0x36, 0x6C]),
                timestamp: Timestamp {
                    secs: 1_436_509_052,
                    usecs: 249_713
                }
            })
        );
        let Ok(ServerMessage::Frame {
            frame: f,
            timestamp,
        }) = p(b"frame 1ABCDEF0 5.5 ")
        else {
            panic!()
        };
        assert!(f.id().is_extended() && f.data().is_empty());
        assert_eq!(timestamp.usecs, 500_000);
        assert_eq!(p(b" frame 123 1.0 112 "), Err(SocketcandError::BadArgs));
        assert_eq!(
            p(b" frame 123 1.0 112233445566778899 "),
            Err(CanError::DataTooLong(9).into())
        );
        assert_eq!(
            p(b" frame 123 1.1234567 "),
            Err(SocketcandError::BadTimestamp)
        );
        assert_eq!(
            p(b" frame 800 1.0 "),
            Err(CanError::StandardIdTooLarge(0x800).into())
        );
        assert_eq!(p(b" hello "), Err(SocketcandError::Unknown));
        assert_eq!(p(b" ok now "), Err(SocketcandError::BadArgs));
    }

    #[test]
    fn client_messages_and_emit() {
        let id = CanId::extended(0x1234_5678).unwrap();
        let cases = [
            (
                ClientMessage::Open(IfName::new(b"can0").unwrap()),
                &b"< open can0 >"[..],
            ),
            (ClientMessage::RawMode, b"< rawmode >"),
            (ClientMessage::Echo, b"< echo >"),
            (
                ClientMessage::Send(frame(id, &[1, 0xAB])),
                b"< send 12345678 2 01 AB >",
            ),
            (
                ClientMessage::Send(frame(CanId::standard(5).unwrap(), &[])),
                b"< send 005 0 >",
            ),
        ];
        for (msg, text) in cases {
            let mut out = Vec::new();
            msg.emit(&mut out).unwrap();
            assert_eq!(out, text);
            assert_eq!(
                ClientMessage::parse_token(&text[1..text.len() - 1]),
                Ok(msg)
            );
        }
        let p = |s: &[u8]| ClientMessage::parse_token(s);
        assert_eq!(
            p(b"send 123 2 1 2"),
            Ok(ClientMessage::Send(frame(
                CanId::standard(0x123).unwrap(),
                &[1, 2]
            )))
        );
        assert_eq!(p(b"send 123 2 1"), Err(SocketcandError::BadArgs));
        assert_eq!(p(b"send 123 1 1 2"), Err(SocketcandError::BadArgs));
        assert_eq!(p(b"send 123 1 123"), Err(SocketcandError::BadArgs));
        assert_eq!(p(b"send 123 9"), Err(CanError::DataTooLong(9).into()));
        assert_eq!(p(b"open"), Err(SocketcandError::BadArgs));
        let remote = CanFrame::new_remote(id, 1).unwrap();
        assert_eq!(
            ClientMessage::Send(remote).emit(&mut Vec::new()),
            Err(SocketcandError::Unsupported)
        );
        assert_eq!(
            ServerMessage::Error("a > b".into()).emit(&mut Vec::new()),
            Err(SocketcandError::BadText)
        );
    }

    #[test]
    fn decoder_resyncs_and_counts() {
        let mut d = ClientDecoder::new();
        d.push(b"junk < open can0 >\n< rawmode <");
        d.push(b" send 123 1 FF >< bcmmode >< send 123 >");
        d.push(&[b'x'; 300]);
        d.push(b"<");
        d.push(&[b'y'; 300]);
        d.push(b">  < echo >");
        let mut got = Vec::new();
        while let Some(m) = d.next_message() {
            got.push(m);
        }
        assert_eq!(got.len(), 3, "{got:?}");
        assert_eq!(got[2], ClientMessage::Echo);
        assert_eq!(
            *d.stats(),
            Stats {
                decoded: 3,
                unknown: 1,
                malformed: 2,
                overlong: 1,
                noise_bytes: 304,
            }
        );
    }
}
