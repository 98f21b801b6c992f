//! Raw MAVLink frames: the bytes of one MAVLink 1 or MAVLink 2 packet, whatever its message.
//!
//! ```text
//! v1: FE len seq sysid compid msgid            payload[len] crc_lo crc_hi
//! v2: FD len incompat compat seq sysid compid msgid[3, LE] payload[len] crc_lo crc_hi [signature 13]
//! ```
//!
//! The checksum covers everything after the start byte, then the message's CRC_EXTRA. A MAVLink 2
//! frame with bit 0 of `incompat` set carries a 13-byte signature (see
//! [`signing`](super::signing)).
//!
//! [`FrameRef`] is a checked view of such bytes, [`RawFrame`] an owned copy (inline, no heap).
//! [`FrameRef::parse`] checks one complete frame held in a buffer of its own (a tlog record, a
//! UDP datagram); the stream [`Scanner`](super::scanner::Scanner) finds frames in a byte stream.

use super::crc;
use super::known::{self, KnownMessage};
use thiserror::Error;

/// Start byte of a MAVLink 1 frame.
pub const STX_V1: u8 = 0xFE;
/// Start byte of a MAVLink 2 frame.
pub const STX_V2: u8 = 0xFD;
/// Header length of a MAVLink 1 frame, start byte included.
pub const HEADER_LEN_V1: usize = 6;
/// Header length of a MAVLink 2 frame, start byte included.
pub const HEADER_LEN_V2: usize = 10;
/// Length of the checksum.
pub const CHECKSUM_LEN: usize = 2;
/// Length of a MAVLink 2 signature block (link id, timestamp, signature).
pub const SIGNATURE_LEN: usize = 13;
/// The only incompatibility flag MAVLink 2 defines: the frame is signed.
pub const INCOMPAT_SIGNED: u8 = 0x01;
/// Longest possible frame (a signed MAVLink 2 frame with a 255-byte payload).
pub const MAX_FRAME_LEN: usize = HEADER_LEN_V2 + 255 + CHECKSUM_LEN + SIGNATURE_LEN;
/// Largest message id MAVLink 1 can carry.
pub const MAX_V1_MSGID: u32 = 0xFF;
/// Largest message id MAVLink 2 can carry (24 bits).
pub const MAX_V2_MSGID: u32 = 0x00FF_FFFF;

/// Protocol version of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Version {
    /// MAVLink 1 (start byte 0xFE).
    V1,
    /// MAVLink 2 (start byte 0xFD).
    V2,
}

impl Version {
    /// The version a start byte announces.
    pub fn from_stx(stx: u8) -> Option<Version> {
        match stx {
            STX_V1 => Some(Version::V1),
            STX_V2 => Some(Version::V2),
            _ => None,
        }
    }

    fn header_len(self) -> usize {
        match self {
            Version::V1 => HEADER_LEN_V1,
            Version::V2 => HEADER_LEN_V2,
        }
    }
}

impl From<Version> for mavlink_core::MavlinkVersion {
    fn from(v: Version) -> Self {
        match v {
            Version::V1 => mavlink_core::MavlinkVersion::V1,
            Version::V2 => mavlink_core::MavlinkVersion::V2,
        }
    }
}

/// Who sends a frame, and its sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Header {
    /// Sequence number (wraps at 255).
    pub seq: u8,
    /// Sending system.
    pub sysid: u8,
    /// Sending component.
    pub compid: u8,
}

/// Why bytes are not one valid frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FrameError {
    /// Fewer bytes than the header announces (`needed` in all).
    #[error("incomplete frame: {needed} bytes needed, {available} available")]
    Incomplete {
        /// Length of the frame the header announces (or of the header itself).
        needed: usize,
        /// Bytes present.
        available: usize,
    },
    /// More bytes than the frame the header announces.
    #[error("{extra} bytes after the frame")]
    TrailingBytes {
        /// How many.
        extra: usize,
    },
    /// The first byte is neither 0xFE nor 0xFD.
    #[error("bad start byte {0:#04x}")]
    BadStart(u8),
    /// A MAVLink 2 incompatibility flag this implementation does not know (it must not parse).
    #[error("unknown incompatibility flags {0:#04x}")]
    UnknownIncompatFlags(u8),
    /// The checksum does not match (known messages only).
    #[error("bad checksum: computed {computed:#06x}, received {received:#06x}")]
    BadCrc {
        /// Computed over the frame with the message's CRC_EXTRA.
        computed: u16,
        /// Carried by the frame.
        received: u16,
    },
    /// A known message with a payload length it cannot have.
    #[error("message {msgid} cannot have a {len}-byte payload")]
    BadLength {
        /// The message id.
        msgid: u32,
        /// The payload length.
        len: usize,
    },
    /// A payload longer than 255 bytes, or a message id the version cannot carry.
    #[error("payload or message id out of range for this version")]
    OutOfRange,
}

/// What a header says about the frame it starts, from the first bytes of a buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Peek {
    /// Not enough bytes to know yet.
    Incomplete,
    /// The bytes cannot start a frame.
    Invalid,
    /// A frame of this many bytes in all.
    Frame(usize),
}

/// Reads the header at the start of `bytes`: the frame's total length if it is plausible.
#[inline]
pub(crate) fn peek(bytes: &[u8]) -> Peek {
    let Some(&stx) = bytes.first() else {
        return Peek::Incomplete;
    };
    match stx {
        STX_V1 => match bytes.get(1) {
            None => Peek::Incomplete,
            Some(&len) => Peek::Frame(HEADER_LEN_V1 + usize::from(len) + CHECKSUM_LEN),
        },
        STX_V2 => {
            if bytes.len() < 3 {
                return Peek::Incomplete;
            }
            let (len, incompat) = (usize::from(bytes[1]), bytes[2]);
            if incompat & !INCOMPAT_SIGNED != 0 {
                return Peek::Invalid;
            }
            let sig = if incompat & INCOMPAT_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            Peek::Frame(HEADER_LEN_V2 + len + CHECKSUM_LEN + sig)
        }
        _ => Peek::Invalid,
    }
}

/// How a complete frame fares against the table of known messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Check {
    /// Known id, checksum and length right.
    Known,
    /// Unknown id: the checksum cannot be checked.
    Unknown,
    /// Known id, checksum wrong.
    BadCrc { computed: u16, received: u16 },
    /// Known id, checksum right, length impossible for the message.
    BadLength,
}

/// Checks a complete frame (`bytes` is exactly one frame as [`peek`] measured it).
#[inline]
pub(crate) fn check(bytes: &[u8]) -> Check {
    let view = FrameRef { bytes };
    let Some(known) = known::lookup(view.msgid()) else {
        return Check::Unknown;
    };
    let computed = view.compute_crc(known.crc_extra);
    let received = view.checksum();
    if computed != received {
        return Check::BadCrc { computed, received };
    }
    if !length_ok(view.version(), view.payload_len(), known) {
        return Check::BadLength;
    }
    Check::Known
}

/// MAVLink 1 sends the whole original (non-extension) payload; MAVLink 2 may truncate trailing
/// zeros and may add extension fields, up to the full length.
fn length_ok(version: Version, len: usize, known: &KnownMessage) -> bool {
    match version {
        Version::V1 => len == usize::from(known.base_len),
        Version::V2 => len <= usize::from(known.max_len),
    }
}

/// A view of the bytes of one complete frame (start byte through checksum or signature).
///
/// Obtained from [`FrameRef::parse`], a [`RawFrame`] or the [`Scanner`](super::scanner::Scanner):
/// the length always matches the header, so the accessors cannot fail.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameRef<'a> {
    bytes: &'a [u8],
}

impl<'a> FrameRef<'a> {
    /// Checks that `bytes` is exactly one frame: the start byte, the length, the incompatibility
    /// flags, and for a known message id the checksum and payload length. An unknown id is
    /// accepted unchecked (see [`FrameRef::is_known`]).
    pub fn parse(bytes: &'a [u8]) -> Result<FrameRef<'a>, FrameError> {
        let frame = Self::parse_unchecked(bytes)?;
        match check(bytes) {
            Check::Known | Check::Unknown => Ok(frame),
            Check::BadCrc { computed, received } => Err(FrameError::BadCrc { computed, received }),
            Check::BadLength => Err(FrameError::BadLength {
                msgid: frame.msgid(),
                len: frame.payload_len(),
            }),
        }
    }

    /// Like [`FrameRef::parse`] but checks the framing only (no checksum, no length table).
    pub fn parse_unchecked(bytes: &'a [u8]) -> Result<FrameRef<'a>, FrameError> {
        match peek(bytes) {
            Peek::Incomplete => Err(FrameError::Incomplete {
                needed: bytes.first().map_or(1, |&stx| {
                    Version::from_stx(stx).map_or(1, |v| v.header_len())
                }),
                available: bytes.len(),
            }),
            Peek::Invalid => Err(match bytes[0] {
                STX_V2 => FrameError::UnknownIncompatFlags(bytes[2]),
                other => FrameError::BadStart(other),
            }),
            Peek::Frame(n) if n > bytes.len() => Err(FrameError::Incomplete {
                needed: n,
                available: bytes.len(),
            }),
            Peek::Frame(n) if n < bytes.len() => Err(FrameError::TrailingBytes {
                extra: bytes.len() - n,
            }),
            Peek::Frame(_) => Ok(FrameRef { bytes }),
        }
    }

    /// A view of bytes known to be one frame (checked by the caller).
    pub(crate) fn new_unchecked(bytes: &'a [u8]) -> FrameRef<'a> {
        FrameRef { bytes }
    }

    /// The frame's bytes, start byte through checksum (and signature).
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// Total length in bytes.
    #[allow(clippy::len_without_is_empty)] // a frame is never empty
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    /// MAVLink 1 or 2.
    pub fn version(&self) -> Version {
        if self.bytes[0] == STX_V1 {
            Version::V1
        } else {
            Version::V2
        }
    }

    fn header_len(&self) -> usize {
        self.version().header_len()
    }

    /// Length of the payload.
    pub fn payload_len(&self) -> usize {
        usize::from(self.bytes[1])
    }

    /// MAVLink 2 incompatibility flags (0 for MAVLink 1).
    pub fn incompat_flags(&self) -> u8 {
        match self.version() {
            Version::V1 => 0,
            Version::V2 => self.bytes[2],
        }
    }

    /// MAVLink 2 compatibility flags (0 for MAVLink 1).
    pub fn compat_flags(&self) -> u8 {
        match self.version() {
            Version::V1 => 0,
            Version::V2 => self.bytes[3],
        }
    }

    /// Sequence number, sender system and component.
    pub fn header(&self) -> Header {
        let at = match self.version() {
            Version::V1 => 2,
            Version::V2 => 4,
        };
        Header {
            seq: self.bytes[at],
            sysid: self.bytes[at + 1],
            compid: self.bytes[at + 2],
        }
    }

    /// Message id.
    pub fn msgid(&self) -> u32 {
        match self.version() {
            Version::V1 => u32::from(self.bytes[5]),
            Version::V2 => u32::from_le_bytes([self.bytes[7], self.bytes[8], self.bytes[9], 0]),
        }
    }

    /// The message id is in the table of known messages (salvage and ardupilotmega dialects).
    pub fn is_known(&self) -> bool {
        known::lookup(self.msgid()).is_some()
    }

    /// The payload (as sent: MAVLink 2 may have truncated trailing zeros).
    pub fn payload(&self) -> &'a [u8] {
        let start = self.header_len();
        &self.bytes[start..start + self.payload_len()]
    }

    /// The checksummed part: after the start byte, through the payload.
    pub(crate) fn crc_body(&self) -> &'a [u8] {
        &self.bytes[1..self.header_len() + self.payload_len()]
    }

    /// The checksum the frame carries.
    pub fn checksum(&self) -> u16 {
        let at = self.header_len() + self.payload_len();
        u16::from_le_bytes([self.bytes[at], self.bytes[at + 1]])
    }

    /// The checksum computed over the frame with a message's CRC_EXTRA.
    pub fn compute_crc(&self, crc_extra: u8) -> u16 {
        crc::frame_crc(self.crc_body(), crc_extra)
    }

    /// Whether the frame carries a signature (MAVLink 2, incompatibility bit 0).
    pub fn is_signed(&self) -> bool {
        self.incompat_flags() & INCOMPAT_SIGNED != 0
    }

    /// The signature block (link id, timestamp, signature), if signed.
    pub fn signature(&self) -> Option<&'a [u8; SIGNATURE_LEN]> {
        if !self.is_signed() {
            return None;
        }
        let at = self.bytes.len() - SIGNATURE_LEN;
        self.bytes[at..].try_into().ok()
    }

    /// Everything the signature covers (start byte through checksum), for a signed frame; the
    /// whole frame otherwise.
    pub fn unsigned_part(&self) -> &'a [u8] {
        let end = self.header_len() + self.payload_len() + CHECKSUM_LEN;
        &self.bytes[..end]
    }

    /// An owned copy.
    pub fn to_owned(&self) -> RawFrame {
        RawFrame::copy_from(self.bytes)
    }
}

/// An owned frame: the bytes inline (no heap), at most [`MAX_FRAME_LEN`].
#[derive(Clone)]
pub struct RawFrame {
    buf: [u8; MAX_FRAME_LEN],
    len: u16,
}

impl RawFrame {
    /// Copies bytes already checked to be one frame.
    fn copy_from(bytes: &[u8]) -> RawFrame {
        let mut buf = [0u8; MAX_FRAME_LEN];
        buf[..bytes.len()].copy_from_slice(bytes);
        RawFrame {
            buf,
            len: bytes.len() as u16,
        }
    }

    /// Checks and copies one frame (see [`FrameRef::parse`]).
    pub fn parse(bytes: &[u8]) -> Result<RawFrame, FrameError> {
        FrameRef::parse(bytes).map(|f| f.to_owned())
    }

    /// Builds an unsigned frame around a serialized payload, with the checksum computed from
    /// `crc_extra`. MAVLink 2 keeps the payload as given (truncating trailing zeros is the
    /// serializer's business); MAVLink 1 needs `msgid <= 255`.
    pub fn build(
        version: Version,
        header: Header,
        msgid: u32,
        payload: &[u8],
        crc_extra: u8,
    ) -> Result<RawFrame, FrameError> {
        let Ok(len) = u8::try_from(payload.len()) else {
            return Err(FrameError::OutOfRange);
        };
        let mut buf = [0u8; MAX_FRAME_LEN];
        let head = match version {
            Version::V1 => {
                let Ok(id) = u8::try_from(msgid) else {
                    return Err(FrameError::OutOfRange);
                };
                buf[..HEADER_LEN_V1].copy_from_slice(&[
                    STX_V1,
                    len,
                    header.seq,
                    header.sysid,
                    header.compid,
                    id,
                ]);
                HEADER_LEN_V1
            }
            Version::V2 => {
                if msgid > MAX_V2_MSGID {
                    return Err(FrameError::OutOfRange);
                }
                let id = msgid.to_le_bytes();
                buf[..HEADER_LEN_V2].copy_from_slice(&[
                    STX_V2,
                    len,
                    0,
                    0,
                    header.seq,
                    header.sysid,
                    header.compid,
                    id[0],
                    id[1],
                    id[2],
                ]);
                HEADER_LEN_V2
            }
        };
        let end = head + payload.len();
        buf[head..end].copy_from_slice(payload);
        let crc = crc::frame_crc(&buf[1..end], crc_extra);
        buf[end..end + CHECKSUM_LEN].copy_from_slice(&crc.to_le_bytes());
        Ok(RawFrame {
            buf,
            len: (end + CHECKSUM_LEN) as u16,
        })
    }

    /// The checked view.
    pub fn as_frame(&self) -> FrameRef<'_> {
        FrameRef::new_unchecked(self.as_bytes())
    }

    /// The frame's bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..usize::from(self.len)]
    }

    /// Sets the signed flag, fixes the checksum without needing CRC_EXTRA, and appends a
    /// signature block computed by `sign` from the bytes it covers (start byte through checksum).
    /// The frame must be an unsigned MAVLink 2 frame.
    pub(crate) fn append_signature(
        &mut self,
        sign: impl FnOnce(&[u8]) -> [u8; SIGNATURE_LEN],
    ) -> bool {
        let frame = self.as_frame();
        if frame.version() != Version::V2 || frame.is_signed() {
            return false;
        }
        let body_len = frame.crc_body().len();
        let crc_at = 1 + body_len;
        let crc = frame.checksum() ^ crc::signed_flag_delta(body_len);
        self.buf[2] |= INCOMPAT_SIGNED;
        self.buf[crc_at..crc_at + CHECKSUM_LEN].copy_from_slice(&crc.to_le_bytes());
        let end = crc_at + CHECKSUM_LEN;
        let block = sign(&self.buf[..end]);
        self.buf[end..end + SIGNATURE_LEN].copy_from_slice(&block);
        self.len = (end + SIGNATURE_LEN) as u16;
        true
    }
}

impl PartialEq for RawFrame {
    fn eq(&self, other: &Self) -> bool {
        self.as_bytes() == other.as_bytes()
    }
}

impl Eq for RawFrame {}

impl std::fmt::Debug for RawFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawFrame")
            .field("msgid", &self.as_frame().msgid())
            .field("bytes", &self.as_bytes())
            .finish()
    }
}

impl<'a> From<&'a RawFrame> for FrameRef<'a> {
    fn from(f: &'a RawFrame) -> Self {
        f.as_frame()
    }
}
