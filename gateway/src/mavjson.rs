//! MAVLink messages as mavlink2rest-style JSON, and the JSON Schemas of that JSON generated from
//! the MAVLink XML definitions the dialects were built from (parsed with mavlink-bindgen's
//! parser, the same one that generated the Rust types), not guessed from a sample.
//!
//! JSON shape (BlueOS mavlink-server / mavlink2rest):
//! `{"header": {"system_id", "component_id", "sequence", "message_id"}, "message": {"type": NAME,
//! field: value, ...}}`, values as the mavlink crate's serde representation gives them: enums
//! `{"type": "ENTRY_NAME"}`, bitmasks as the text of their flags, `char[]` as strings, the field
//! `type` named `mavtype`, NaN as `null`.

use mavlink_bindgen::parser::{MavField, MavProfile, MavType};
use protocols::mavlink::FrameRef;
use protocols::mavlink::dialect::{self, ardupilotmega, salvage};
use serde::Serialize;
use serde_json::{Map, Value, json};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;
use thiserror::Error;

/// The definitions could not be parsed.
#[derive(Debug, Error)]
#[error("MAVLink definitions: {0}")]
pub struct CatalogueError(String);

/// A decoded message of one of the dialects.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// `ardupilotmega` (with `common`).
    Ardupilotmega(ardupilotmega::MavMessage),
    /// The salvage dialect (its own messages, and `common` messages whose enum values only the
    /// salvage dialect knows, e.g. `COMMAND_LONG` with a salvage command).
    Salvage(salvage::MavMessage),
}

impl Message {
    /// The message name.
    pub fn name(&self) -> &'static str {
        use mavlink::Message as _;
        match self {
            Message::Ardupilotmega(m) => m.message_name(),
            Message::Salvage(m) => m.message_name(),
        }
    }
}

/// Decodes a checked frame: `ardupilotmega` first, then the salvage dialect (which also takes
/// `common` messages carrying salvage enum values that `ardupilotmega` refuses).
pub fn decode(frame: FrameRef<'_>) -> Result<Message, dialect::DecodeError> {
    use mavlink::Message as _;
    let (version, id, payload) = (frame.version().into(), frame.msgid(), frame.payload());
    match ardupilotmega::MavMessage::parse(version, id, payload) {
        Ok(m) => Ok(Message::Ardupilotmega(m)),
        Err(first) => match salvage::MavMessage::parse(version, id, payload) {
            Ok(m) => Ok(Message::Salvage(m)),
            Err(mavlink::error::ParserError::UnknownMessage { .. })
                if !matches!(first, mavlink::error::ParserError::UnknownMessage { .. }) =>
            {
                Err(dialect::DecodeError::InvalidPayload {
                    msgid: id,
                    reason: first.to_string(),
                })
            }
            Err(mavlink::error::ParserError::UnknownMessage { .. }) => {
                Err(dialect::DecodeError::UnknownMessage(id))
            }
            Err(e) => Err(dialect::DecodeError::InvalidPayload {
                msgid: id,
                reason: e.to_string(),
            }),
        },
    }
}

#[derive(Serialize)]
struct Header {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    message_id: u32,
}

#[derive(Serialize)]
struct Envelope<'a, M> {
    header: Header,
    message: &'a M,
}

/// Appends the mavlink2rest JSON of `message` (decoded from `frame`) to `out`.
pub fn write_json(frame: FrameRef<'_>, message: &Message, out: &mut Vec<u8>) {
    let h = frame.header();
    let header = Header {
        system_id: h.sysid,
        component_id: h.compid,
        sequence: h.seq,
        message_id: frame.msgid(),
    };
    // Serialising generated message types into a Vec cannot fail (no maps with non-string keys).
    let r = match message {
        Message::Ardupilotmega(m) => {
            serde_json::to_writer(&mut *out, &Envelope { header, message: m })
        }
        Message::Salvage(m) => serde_json::to_writer(&mut *out, &Envelope { header, message: m }),
    };
    debug_assert!(r.is_ok(), "{r:?}");
}

/// What the gateway knows of each message id from the definitions.
#[derive(Debug, Clone)]
pub struct MessageInfo {
    /// Name.
    pub name: String,
    /// JSON Schema (text) of the envelope JSON of this message.
    pub schema: String,
    /// Byte offset of a `time_boot_ms` (uint32) field in the payload, if the message has one.
    pub time_boot_ms_at: Option<usize>,
}

/// Every message of the salvage and ardupilotmega dialects (and what they include).
#[derive(Debug, Clone)]
pub struct Catalogue {
    by_id: HashMap<u32, MessageInfo>,
}

impl Catalogue {
    /// Parses the definitions the dialects were generated from
    /// ([`dialect::definitions::DEFINITION_FILES`]).
    pub fn load() -> Result<Catalogue, CatalogueError> {
        let dir = std::env::temp_dir().join(format!(
            "gateway-mavlink-defs-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0)
        ));
        std::fs::create_dir_all(&dir)
            .map_err(|e| CatalogueError(format!("{}: {e}", dir.display())))?;
        let result = Self::load_from(&dir);
        let _ = std::fs::remove_dir_all(&dir);
        result
    }

    fn load_from(dir: &Path) -> Result<Catalogue, CatalogueError> {
        for (name, text) in dialect::definitions::DEFINITION_FILES {
            std::fs::write(dir.join(name), text)
                .map_err(|e| CatalogueError(format!("{name}: {e}")))?;
        }
        let mut messages: BTreeMap<u32, mavlink_bindgen::parser::MavMessage> = BTreeMap::new();
        let mut enums: BTreeMap<String, (bool, Vec<String>)> = BTreeMap::new();
        for top in ["salvage.xml", "ardupilotmega.xml"] {
            let profile: MavProfile =
                mavlink_bindgen::parser::parse_profile(dir, Path::new(top), &mut HashSet::new())
                    .map_err(|e| CatalogueError(format!("{top}: {e}")))?;
            for m in profile.messages.into_values() {
                messages.entry(m.id).or_insert(m);
            }
            for e in profile.enums.into_values() {
                let entry = enums
                    .entry(e.name.clone())
                    .or_insert((e.bitmask, Vec::new()));
                for v in e.entries {
                    if !entry.1.contains(&v.name) {
                        entry.1.push(v.name);
                    }
                }
            }
        }
        let by_id = messages
            .into_values()
            .map(|m| {
                let info = MessageInfo {
                    name: m.name.clone(),
                    schema: message_schema(&m, &enums).to_string(),
                    time_boot_ms_at: field_offset(&m, "time_boot_ms", &MavType::UInt32),
                };
                (m.id, info)
            })
            .collect();
        Ok(Catalogue { by_id })
    }

    /// A message by id.
    pub fn get(&self, id: u32) -> Option<&MessageInfo> {
        self.by_id.get(&id)
    }

    /// Number of messages known.
    pub fn len(&self) -> usize {
        self.by_id.len()
    }

    /// Whether none is known.
    pub fn is_empty(&self) -> bool {
        self.by_id.is_empty()
    }
}

/// Payload offset of the field `name` of type `ty`, in wire order (the parser's field order).
fn field_offset(
    m: &mavlink_bindgen::parser::MavMessage,
    name: &str,
    ty: &MavType,
) -> Option<usize> {
    let mut at = 0;
    for f in &m.fields {
        if f.name == name && &f.mavtype == ty {
            return Some(at);
        }
        at += f.mavtype.size();
    }
    None
}

fn primitive_schema(t: &MavType) -> Value {
    let int = |min: i128, max: i128| json!({"type": "integer", "minimum": min, "maximum": max});
    match t {
        MavType::UInt8MavlinkVersion | MavType::UInt8 | MavType::Char => int(0, 255),
        MavType::UInt16 => int(0, 65535),
        MavType::UInt32 => int(0, u32::MAX.into()),
        MavType::UInt64 => int(0, u64::MAX.into()),
        MavType::Int8 => int(i8::MIN.into(), i8::MAX.into()),
        MavType::Int16 => int(i16::MIN.into(), i16::MAX.into()),
        MavType::Int32 => int(i32::MIN.into(), i32::MAX.into()),
        MavType::Int64 => int(i64::MIN.into(), i64::MAX.into()),
        // serde_json writes NaN and infinities as null.
        MavType::Float | MavType::Double => json!({"type": ["number", "null"]}),
        MavType::CharArray(n) => json!({"type": "string", "maxLength": n}),
        MavType::Array(t, n) => {
            json!({"type": "array", "items": primitive_schema(t), "minItems": n, "maxItems": n})
        }
    }
}

fn field_schema(f: &MavField, enums: &BTreeMap<String, (bool, Vec<String>)>) -> Value {
    let mut s = match (&f.enumtype, &f.mavtype) {
        (Some(e), MavType::Array(..)) | (Some(e), MavType::CharArray(..)) => {
            let _ = e;
            primitive_schema(&f.mavtype)
        }
        (Some(e), _) => match enums.get(e) {
            Some((true, names)) => json!({
                "type": "string",
                "description": format!("flags of {e}, joined by ' | ' (unknown bits as hex): {}", names.join(", ")),
            }),
            Some((false, names)) => json!({
                "type": "object",
                "properties": {"type": {"type": "string", "enum": names}},
                "required": ["type"],
            }),
            None => primitive_schema(&f.mavtype),
        },
        (None, t) => primitive_schema(t),
    };
    let mut description = f.description.clone().unwrap_or_default();
    if let Some(obj) = s.as_object_mut() {
        if let Some(existing) = obj.get("description").and_then(Value::as_str) {
            description = format!("{description} ({existing})");
        }
        if !description.is_empty() {
            obj.insert(
                "description".into(),
                Value::String(description.trim().to_owned()),
            );
        }
    }
    s
}

fn message_schema(
    m: &mavlink_bindgen::parser::MavMessage,
    enums: &BTreeMap<String, (bool, Vec<String>)>,
) -> Value {
    let mut props = Map::new();
    props.insert("type".into(), json!({"const": m.name}));
    let mut required = vec![Value::String("type".into())];
    for f in &m.fields {
        props.insert(f.name.clone(), field_schema(f, enums));
        required.push(Value::String(f.name.clone()));
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": m.name,
        "description": m.description.clone().unwrap_or_default().trim(),
        "type": "object",
        "properties": {
            "header": {
                "type": "object",
                "properties": {
                    "system_id": {"type": "integer", "minimum": 0, "maximum": 255},
                    "component_id": {"type": "integer", "minimum": 0, "maximum": 255},
                    "sequence": {"type": "integer", "minimum": 0, "maximum": 255},
                    "message_id": {"type": "integer", "minimum": 0, "maximum": 16777215},
                },
                "required": ["system_id", "component_id", "sequence", "message_id"],
            },
            "message": {
                "type": "object",
                "properties": props,
                "required": required,
            },
        },
        "required": ["header", "message"],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::mavlink::{Header as FHeader, Version};

    #[test]
    fn heartbeat_json_has_the_mavlink2rest_shape_and_matches_its_schema() {
        let cat = Catalogue::load().unwrap();
        assert!(cat.len() > 200, "{}", cat.len());
        let hb = ardupilotmega::MavMessage::HEARTBEAT(ardupilotmega::HEARTBEAT_DATA {
            custom_mode: 19,
            mavtype: ardupilotmega::MavType::MAV_TYPE_SUBMARINE,
            autopilot: ardupilotmega::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: ardupilotmega::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: ardupilotmega::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let raw = dialect::encode(
            Version::V2,
            FHeader {
                seq: 7,
                sysid: 1,
                compid: 1,
            },
            &hb,
        )
        .unwrap();
        let m = decode(raw.as_frame()).unwrap();
        let mut out = Vec::new();
        write_json(raw.as_frame(), &m, &mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["header"]["system_id"], 1);
        assert_eq!(v["header"]["sequence"], 7);
        assert_eq!(v["header"]["message_id"], 0);
        assert_eq!(v["message"]["type"], "HEARTBEAT");
        assert_eq!(v["message"]["mavtype"]["type"], "MAV_TYPE_SUBMARINE");
        assert_eq!(v["message"]["custom_mode"], 19);
        let schema: Value = serde_json::from_str(&cat.get(0).unwrap().schema).unwrap();
        let props = schema["properties"]["message"]["properties"]
            .as_object()
            .unwrap();
        let got = v["message"].as_object().unwrap();
        let mut a: Vec<_> = props.keys().collect();
        let mut b: Vec<_> = got.keys().collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        assert_eq!(
            v["message"]["base_mode"].is_string(),
            props["base_mode"]["type"] == "string"
        );
        assert_eq!(cat.get(2).unwrap().time_boot_ms_at, Some(8));
        assert_eq!(cat.get(30).unwrap().time_boot_ms_at, Some(0));
    }
}
