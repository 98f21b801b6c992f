//! The layout of a gateway recording: which MCAP topics, encodings and schemas carry what, so
//! that a log converted from a `.tlog` or a candump file has the shape of a live recording and
//! every command reads both alike.
//!
//! The live gateway's drivers (`input`, `outputs`) spell the same layout; they are being
//! rewritten and are to take it from here (one home) when that lands.

use protocols::can::AnyFrame;

/// Message encoding of raw MAVLink frames (one frame per message).
pub const MAVLINK_ENCODING: &str = "mavlink";
/// Message encoding of raw CAN frames (one compact candump frame, `ID#DATA`, per message).
pub const CAN_ENCODING: &str = "candump";
/// Message encoding of raw NMEA 0183 sentences.
pub const NMEA_ENCODING: &str = "nmea0183";

/// Media type of the MAVLink XML definitions attached to a recording.
pub const MAVLINK_XML_MEDIA: &str = "application/xml";
/// Media type of the DBC files attached to a recording.
pub const DBC_MEDIA: &str = "text/plain; dbc";

/// Raw MAVLink frames of input `link`.
pub fn mavlink_raw_topic(link: &str) -> String {
    format!("/mavlink_raw/{link}")
}

/// Decoded messages named `name` (mavlink2rest JSON).
pub fn mavlink_topic(name: &str) -> String {
    format!("/mavlink/{name}")
}

/// Schema name of the decoded messages named `name`.
pub fn mavlink_schema_name(name: &str) -> String {
    format!("mavlink.{name}")
}

/// Raw frames of CAN bus `bus`.
pub fn can_raw_topic(bus: &str) -> String {
    format!("/can_raw/{bus}")
}

/// The bus of a raw CAN topic.
pub fn can_bus_of(topic: &str) -> Option<&str> {
    topic.strip_prefix("/can_raw/")
}

/// Decoded signals of DBC message `name` (a key chunk) on `bus`.
pub fn can_topic(bus: &str, name: &str) -> String {
    format!("/can/{bus}/{name}")
}

/// Schema name of DBC message `name`.
pub fn can_schema_name(name: &str) -> String {
    format!("dbc.{name}")
}

/// Name of the DBC attachment of bus `bus`.
pub fn dbc_attachment(bus: &str, file: &str) -> String {
    format!("can/{bus}/{file}")
}

/// Name of a MAVLink XML attachment.
pub fn mavlink_attachment(file: &str) -> String {
    format!("mavlink/{file}")
}

/// The compact candump text of a frame (`123#AABB`), the payload of a raw CAN message.
pub fn can_text(frame: &AnyFrame) -> Vec<u8> {
    let mut out = Vec::with_capacity(32);
    protocols::candump::emit_frame(frame, &mut out);
    out
}

/// The JSON of a decoded CAN frame: id, whether extended, the DBC message name, signal values
/// and value labels.
pub fn can_json(frame: &protocols::can::CanFrame, d: &protocols::dbc::DecodedFrame<'_>) -> Vec<u8> {
    let mut signals = serde_json::Map::new();
    let mut labels = serde_json::Map::new();
    for s in &d.signals {
        signals.insert(s.signal.name.clone(), serde_json::json!(s.value));
        if let Some(l) = s.label() {
            labels.insert(s.signal.name.clone(), l.into());
        }
    }
    serde_json::json!({
        "id": frame.id().raw(),
        "extended": frame.id().is_extended(),
        "name": d.message.name,
        "signals": signals,
        "labels": labels,
    })
    .to_string()
    .into_bytes()
}

/// The JSON Schema of [`can_json`] for one DBC message.
pub fn dbc_schema(m: &protocols::dbc::MessageDef) -> String {
    let mut signals = serde_json::Map::new();
    for s in &m.signals {
        let mut d = s.comment.clone().unwrap_or_default();
        if !s.unit.is_empty() {
            d = format!("{d} [{}]", s.unit);
        }
        signals.insert(
            s.name.clone(),
            serde_json::json!({"type": "number", "description": d.trim()}),
        );
    }
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": m.name,
        "description": m.comment.clone().unwrap_or_default(),
        "type": "object",
        "properties": {
            "id": {"type": "integer"},
            "extended": {"type": "boolean"},
            "name": {"const": m.name},
            "signals": {"type": "object", "properties": signals},
            "labels": {"type": "object", "additionalProperties": {"type": "string"}},
        },
        "required": ["id", "extended", "name", "signals"],
    })
    .to_string()
}
