//! The layout of a gateway recording beside its topics ([`crate::topics`]): the message
//! encodings, schema names, JSON and attachments, so that a log converted from a `.tlog` or a
//! candump file has the shape of a live recording (`input` and `outputs` take them from here
//! too) and every command reads both alike.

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

/// Schema name of the decoded MAVLink messages named `name`.
pub fn mavlink_schema_name(name: &str) -> String {
    format!("mavlink.{name}")
}

/// Schema name of DBC message `name`.
pub fn can_schema_name(name: &str) -> String {
    format!("dbc.{name}")
}

/// Name of the DBC attachment of bus `bus`.
pub fn dbc_attachment(bus: &str, file: &str) -> String {
    format!("can/{bus}/{file}")
}

/// The bus a DBC attachment named by [`dbc_attachment`] decoded.
pub fn dbc_attachment_bus(name: &str) -> Option<&str> {
    name.strip_prefix("can/").and_then(|r| r.split('/').next())
}

/// Name of a MAVLink XML attachment.
pub fn mavlink_attachment(file: &str) -> String {
    format!("mavlink/{file}")
}

/// Whether an attachment is named as [`mavlink_attachment`] names them.
pub fn is_mavlink_attachment(name: &str) -> bool {
    name.starts_with("mavlink/")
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn can_text_is_the_compact_candump_frame_live_and_converted() {
        use protocols::can::{CanFrame, CanId};
        let f = |id, data: &[u8]| AnyFrame::from(CanFrame::new_data(id, data).unwrap());
        let std = CanId::standard(0x123).unwrap();
        let ext = CanId::extended(0x1234_5678).unwrap();
        assert_eq!(can_text(&f(std, &[0xAA, 0x0B])), b"123#AA0B");
        assert_eq!(can_text(&f(ext, &[])), b"12345678#");
        let remote = CanFrame::new_remote(ext, 0).unwrap();
        assert_eq!(can_text(&remote.into()), b"12345678#R");
    }

    #[test]
    fn attachment_names_read_back() {
        assert_eq!(
            dbc_attachment_bus(&dbc_attachment("can0", "salvage.dbc")),
            Some("can0")
        );
        assert_eq!(dbc_attachment_bus("salvage.dbc"), None);
        assert!(is_mavlink_attachment(&mavlink_attachment("common.xml")));
        assert!(!is_mavlink_attachment(&dbc_attachment(
            "can0",
            "salvage.dbc"
        )));
    }
}
