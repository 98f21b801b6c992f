//! The message sets: the salvage dialect generated at build time from `salvage.xml` (which
//! includes `common.xml`), and the `common` and `ardupilotmega` sets of the `mavlink` crate
//! (a board may run ArduSub).
//!
//! [`decode`] turns a checked frame into a typed message: ids `ardupilotmega` knows (it includes
//! `common`) decode through it, the salvage messages through [`salvage`]. [`encode`] serializes a
//! message of any of these sets into a [`RawFrame`].

use super::frame::{FrameError, FrameRef, Header, RawFrame, Version};
use mavlink_core::Message;
use mavlink_core::error::ParserError;
use thiserror::Error;

pub use ::mavlink::dialects::ardupilotmega;
pub use ::mavlink::dialects::common;

include!(concat!(env!("OUT_DIR"), "/mavlink_salvage_mod.rs"));

/// The MAVLink XML files the dialects were generated from (`salvage.xml`, `common.xml`,
/// `ardupilotmega.xml` and what they include), as `(file name, text)`, sorted by name.
pub mod definitions {
    include!(concat!(env!("OUT_DIR"), "/mavlink_xml.rs"));
}

/// A decoded message.
#[derive(Debug, Clone, PartialEq)]
pub enum Decoded {
    /// A message of `ardupilotmega` or what it includes (`common`, ...).
    Ardupilotmega(ardupilotmega::MavMessage),
    /// A message only the salvage dialect defines.
    Salvage(salvage::MavMessage),
}

impl Decoded {
    /// The message's name as in the XML.
    pub fn name(&self) -> &'static str {
        match self {
            Decoded::Ardupilotmega(m) => m.message_name(),
            Decoded::Salvage(m) => m.message_name(),
        }
    }
}

/// Why a frame did not decode.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Neither dialect knows the message id.
    #[error("unknown message id {0}")]
    UnknownMessage(u32),
    /// The payload holds a value the message's types cannot (an enum value out of range, ...).
    #[error("message {msgid}: {reason}")]
    InvalidPayload {
        /// Message id.
        msgid: u32,
        /// What the deserializer said.
        reason: String,
    },
}

fn invalid(msgid: u32, e: ParserError) -> DecodeError {
    match e {
        ParserError::UnknownMessage { .. } => DecodeError::UnknownMessage(msgid),
        other => DecodeError::InvalidPayload {
            msgid,
            reason: other.to_string(),
        },
    }
}

/// Decodes a frame's payload (the frame's checksum is the scanner's or [`FrameRef::parse`]'s
/// business, not checked again here).
pub fn decode(frame: FrameRef<'_>) -> Result<Decoded, DecodeError> {
    let (version, id, payload) = (frame.version().into(), frame.msgid(), frame.payload());
    match ardupilotmega::MavMessage::parse(version, id, payload) {
        Ok(m) => Ok(Decoded::Ardupilotmega(m)),
        Err(ParserError::UnknownMessage { .. }) => salvage::MavMessage::parse(version, id, payload)
            .map(Decoded::Salvage)
            .map_err(|e| invalid(id, e)),
        Err(e) => Err(invalid(id, e)),
    }
}

/// Decodes a frame with the salvage dialect only (its own messages and `common`'s).
pub fn decode_salvage(frame: FrameRef<'_>) -> Result<salvage::MavMessage, DecodeError> {
    salvage::MavMessage::parse(frame.version().into(), frame.msgid(), frame.payload())
        .map_err(|e| invalid(frame.msgid(), e))
}

/// Serializes a message of any generated dialect into an unsigned frame. MAVLink 2 truncates
/// trailing zeros of the payload (keeping one byte); MAVLink 1 needs a message id below 256 and
/// sends no extension fields.
pub fn encode<M: Message>(
    version: Version,
    header: Header,
    message: &M,
) -> Result<RawFrame, FrameError> {
    let id = message.message_id();
    if version == Version::V1 && id > super::frame::MAX_V1_MSGID {
        return Err(FrameError::OutOfRange);
    }
    let mut payload = [0u8; 255];
    let len = message.ser(version.into(), &mut payload);
    RawFrame::build(version, header, id, &payload[..len], M::extra_crc(id))
}
