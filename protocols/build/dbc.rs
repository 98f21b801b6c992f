//! Generates the typed messages of the bench's CAN catalogue from `can/salvage.dbc`, so the Rust
//! encoders and decoders cannot drift from the DBC: change the file and the code follows.
//!
//! The generator also enforces the catalogue's rules and fails the build when one is broken:
//! standard 11-bit identifiers, classic frames (at most 8 bytes), signals inside their frame and
//! not overlapping, a unit and a range on every signal, no multiplexing and no float signals
//! (the run-time decoder in `protocols::dbc` handles those for other catalogues).

use std::collections::{BTreeMap, HashSet};
use std::fmt::Write as _;
use std::path::PathBuf;

use can_dbc::{ByteOrder, Dbc, MessageId, MultiplexIndicator, NumericValue, ValueType};

const DBC_PATH: &str = "can/salvage.dbc";

pub fn main() {
    println!("cargo::rerun-if-changed={DBC_PATH}");
    println!("cargo::rerun-if-changed=build.rs");
    let text =
        std::fs::read_to_string(DBC_PATH).unwrap_or_else(|e| panic!("cannot read {DBC_PATH}: {e}"));
    let dbc = Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("{DBC_PATH}: {e}"));
    let code = generate(&dbc).unwrap_or_else(|e| panic!("{DBC_PATH}: {e}"));
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out.join("salvage_dbc.rs"), code)
        .unwrap_or_else(|e| panic!("cannot write the generated code: {e}"));
}

fn number(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

/// `SimTime` -> `sim_time`, `NodeId` -> `node_id`, `ABCValue` -> `abc_value`.
fn snake(name: &str) -> String {
    let chars: Vec<char> = name.chars().collect();
    let mut out = String::new();
    for (i, &c) in chars.iter().enumerate() {
        if c.is_ascii_uppercase() {
            let prev = i.checked_sub(1).map(|j| chars[j]);
            let next = chars.get(i + 1);
            let boundary = match prev {
                None => false,
                Some('_') => false,
                Some(p) if p.is_ascii_lowercase() || p.is_ascii_digit() => true,
                Some(p) => p.is_ascii_uppercase() && next.is_some_and(|n| n.is_ascii_lowercase()),
            };
            if boundary {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else if c.is_ascii_alphanumeric() {
            out.push(c);
        } else {
            out.push('_');
        }
    }
    const KEYWORDS: &[&str] = &[
        "as", "break", "const", "continue", "crate", "else", "enum", "extern", "false", "fn",
        "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref",
        "return", "self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use",
        "where", "while", "async", "await", "dyn", "gen", "try",
    ];
    if KEYWORDS.contains(&out.as_str()) || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.push('_');
    }
    out
}

/// A label or name as a CamelCase identifier: `"Closed"` -> `Closed`, `"no fault"` -> `NoFault`.
fn camel(label: &str) -> String {
    let mut out = String::new();
    for word in label.split(|c: char| !c.is_ascii_alphanumeric()) {
        let mut cs = word.chars();
        if let Some(first) = cs.next() {
            out.push(first.to_ascii_uppercase());
            out.extend(cs);
        }
    }
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, 'V');
    }
    out
}

fn uint_type(bits: u64) -> &'static str {
    match bits {
        0..=8 => "u8",
        9..=16 => "u16",
        17..=32 => "u32",
        _ => "u64",
    }
}

fn int_type(bits: u64) -> &'static str {
    match bits {
        0..=8 => "i8",
        9..=16 => "i16",
        17..=32 => "i32",
        _ => "i64",
    }
}

/// An f64 as a Rust literal that reads back to the same value.
fn lit(v: f64) -> String {
    let s = format!("{v:?}");
    if s.contains(['.', 'e', 'E']) || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

enum FieldType {
    Bool,
    Int(&'static str),
    Float,
    Enum { name: String, raw: &'static str },
}

struct Field {
    signal: String,
    ident: String,
    ty: FieldType,
    doc: String,
    start: u64,
    size: u64,
    big_endian: bool,
    signed: bool,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
}

struct Enum {
    name: String,
    size: u64,
    raw: &'static str,
    variants: Vec<(i64, String, String)>,
    doc: String,
}

/// Bits a signal occupies, as a mask over the little-endian payload word.
fn occupied(start: u64, size: u64, big_endian: bool) -> Result<u64, String> {
    if size == 0 || size > 64 || start > 63 {
        return Err(format!("start {start} / size {size} out of range"));
    }
    let run = |lsb: u64| {
        if size == 64 {
            u64::MAX
        } else {
            ((1u64 << size) - 1) << lsb
        }
    };
    if big_endian {
        let msb = 8 * (7 - start / 8) + start % 8;
        if msb + 1 < size {
            return Err("runs past the end of the frame".into());
        }
        Ok(run(msb + 1 - size).swap_bytes())
    } else {
        if start + size > 64 {
            return Err("runs past the end of the frame".into());
        }
        Ok(run(start))
    }
}

/// One `VAL_` table: raw value and label.
type ValueTable = Vec<(i64, String)>;

fn generate(dbc: &Dbc) -> Result<String, String> {
    // Value tables by signal name; one enum per name when all its tables agree.
    let mut tables: BTreeMap<String, Vec<ValueTable>> = BTreeMap::new();
    for m in &dbc.messages {
        for s in &m.signals {
            if let Some(v) = dbc.value_descriptions_for_signal(m.id, &s.name) {
                let entries = v.iter().map(|d| (d.id, d.description.clone())).collect();
                tables.entry(s.name.clone()).or_default().push(entries);
            }
        }
    }
    let message_names: HashSet<&str> = dbc.messages.iter().map(|m| m.name.as_str()).collect();
    let enum_name = |message: &str, signal: &str| -> String {
        let shared = tables
            .get(signal)
            .is_some_and(|t| t.windows(2).all(|w| w[0] == w[1]));
        let name = camel(signal);
        if shared && !message_names.contains(name.as_str()) {
            name
        } else {
            format!("{}{}", camel(message), name)
        }
    };

    let mut enums: BTreeMap<String, Enum> = BTreeMap::new();
    let mut messages = Vec::new();
    let mut ids = HashSet::new();
    for m in &dbc.messages {
        let id = match m.id {
            MessageId::Standard(id) if id <= 0x7FF => u32::from(id),
            other => return Err(format!("{}: id {other:?} is not 11-bit standard", m.name)),
        };
        if !ids.insert(id) {
            return Err(format!("{}: id {id:#x} used twice", m.name));
        }
        if m.size > 8 {
            return Err(format!(
                "{}: {} bytes is not a classic frame",
                m.name, m.size
            ));
        }
        let mut used = 0u64;
        let mut fields = Vec::new();
        let mut idents = HashSet::new();
        for s in &m.signals {
            let what = format!("{}.{}", m.name, s.name);
            if s.multiplexer_indicator != MultiplexIndicator::Plain {
                return Err(format!("{what}: the catalogue does not multiplex"));
            }
            if dbc.extended_value_type_for_signal(m.id, &s.name).is_some() {
                return Err(format!("{what}: the catalogue has no float signals"));
            }
            let big_endian = s.byte_order == ByteOrder::BigEndian;
            let bits =
                occupied(s.start_bit, s.size, big_endian).map_err(|e| format!("{what}: {e}"))?;
            let needed = if m.size == 0 {
                0
            } else {
                u64::MAX >> (64 - 8 * m.size)
            };
            if bits & !needed != 0 {
                return Err(format!("{what}: outside the message's {} bytes", m.size));
            }
            if bits & used != 0 {
                return Err(format!("{what}: overlaps another signal"));
            }
            used |= bits;
            let (min, max) = (number(&s.min), number(&s.max));
            if s.unit.is_empty() {
                return Err(format!("{what}: every signal needs a unit"));
            }
            if min >= max {
                return Err(format!("{what}: every signal needs a range [min|max]"));
            }
            if s.factor == 0.0 || !s.factor.is_finite() || !s.offset.is_finite() {
                return Err(format!("{what}: factor must be finite and non-zero"));
            }
            let signed = s.value_type == ValueType::Signed;
            // Counters, states and flags become integers, enums and bools; physical quantities
            // stay f64 even with factor 1 (they round and saturate like the others).
            let integer =
                s.factor == 1.0 && s.offset == 0.0 && matches!(s.unit.as_str(), "count" | "-");
            let ty = if let Some(entries) = dbc.value_descriptions_for_signal(m.id, &s.name)
                && !signed
                && integer
                && s.size > 1
            {
                let name = enum_name(&m.name, &s.name);
                let raw = uint_type(s.size);
                let mut seen = HashSet::new();
                let variants = entries
                    .iter()
                    .map(|d| {
                        let mut v = camel(&d.description);
                        if v == "Other" || !seen.insert(v.clone()) {
                            v = format!("{v}{}", d.id);
                        }
                        (d.id, v, d.description.clone())
                    })
                    .collect();
                enums.entry(name.clone()).or_insert_with(|| Enum {
                    name: name.clone(),
                    size: s.size,
                    raw,
                    variants,
                    doc: format!("Values of the `{}` signal.", s.name),
                });
                FieldType::Enum { name, raw }
            } else if integer && !signed && s.size == 1 {
                FieldType::Bool
            } else if integer {
                FieldType::Int(if signed {
                    int_type(s.size)
                } else {
                    uint_type(s.size)
                })
            } else {
                FieldType::Float
            };
            let ident = snake(&s.name);
            if !idents.insert(ident.clone()) {
                return Err(format!("{what}: field name {ident} used twice"));
            }
            let mut doc = dbc.signal_comment(m.id, &s.name).unwrap_or("").to_string();
            if !doc.is_empty() {
                doc.push_str("\n\n");
            }
            write!(
                doc,
                "Signal `{}`: unit `{}`, range [{}, {}], resolution {}.",
                s.name, s.unit, min, max, s.factor
            )
            .ok();
            fields.push(Field {
                signal: s.name.clone(),
                ident,
                ty,
                doc,
                start: s.start_bit,
                size: s.size,
                big_endian,
                signed,
                factor: s.factor,
                offset: s.offset,
                min,
                max,
            });
        }
        let cycle = dbc
            .message_attribute(m.id, "GenMsgCycleTime")
            .and_then(|v| match *v {
                can_dbc::AttributeValue::Uint(u) => Some(u),
                can_dbc::AttributeValue::Int(i) => u64::try_from(i).ok(),
                can_dbc::AttributeValue::Double(d) => Some(d as u64),
                can_dbc::AttributeValue::String(_) => None,
            })
            .filter(|&t| t > 0);
        messages.push((m, id, fields, cycle));
    }

    let mut o = String::new();
    o.push_str(
        "// Generated by protocols/build.rs from can/salvage.dbc. Do not edit: edit the DBC.\n\n",
    );
    o.push_str("use crate::can::{CanFrame, CanId};\nuse crate::dbc::{BitLayout, ByteOrder, DecodeError, Encoded, Linear, Payload};\n\n");

    for e in enums.values() {
        let complete = e.size < 63 && e.variants.len() as u64 == 1u64 << e.size;
        writeln!(o, "#[doc = {:?}]", e.doc).ok();
        o.push_str("#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]\n");
        writeln!(o, "pub enum {} {{", e.name).ok();
        for (raw, v, label) in &e.variants {
            writeln!(
                o,
                "    #[doc = {:?}]\n    {v},",
                format!("`{label}` (raw {raw})")
            )
            .ok();
        }
        if !complete {
            writeln!(
                o,
                "    /// A raw value the DBC gives no label.\n    Other({}),",
                e.raw
            )
            .ok();
        }
        o.push_str("}\n\n");
        writeln!(o, "impl {} {{", e.name).ok();
        writeln!(o, "    /// From the raw signal value.\n    pub const fn from_raw(raw: {}) -> Self {{\n        match raw {{", e.raw).ok();
        for (i, (raw, v, _)) in e.variants.iter().enumerate() {
            if complete && i + 1 == e.variants.len() {
                writeln!(o, "            _ => {}::{v},", e.name).ok();
            } else {
                writeln!(o, "            {raw} => {}::{v},", e.name).ok();
            }
        }
        if !complete {
            writeln!(o, "            other => {}::Other(other),", e.name).ok();
        }
        o.push_str("        }\n    }\n\n");
        writeln!(o, "    /// The raw signal value.\n    pub const fn raw(self) -> {} {{\n        match self {{", e.raw).ok();
        for (raw, v, _) in &e.variants {
            writeln!(o, "            {}::{v} => {raw},", e.name).ok();
        }
        if !complete {
            writeln!(o, "            {}::Other(raw) => raw,", e.name).ok();
        }
        o.push_str("        }\n    }\n\n");
        o.push_str("    /// The DBC's label, if the value has one.\n    pub const fn label(self) -> Option<&'static str> {\n        match self {\n");
        for (_, v, label) in &e.variants {
            writeln!(o, "            {}::{v} => Some({label:?}),", e.name).ok();
        }
        if !complete {
            writeln!(o, "            {}::Other(_) => None,", e.name).ok();
        }
        o.push_str("        }\n    }\n}\n\n");
    }

    for (m, id, fields, cycle) in &messages {
        let name = &m.name;
        let mut doc = dbc.message_comment(m.id).unwrap_or("").to_string();
        if !doc.is_empty() {
            doc.push_str("\n\n");
        }
        write!(
            doc,
            "DBC message `{name}`: identifier {id:#05x}, {} bytes",
            m.size
        )
        .ok();
        match cycle {
            Some(t) => write!(doc, ", every {t} ms").ok(),
            None => write!(doc, ", not periodic").ok(),
        };
        if let Some(tx) = &m.transmitter {
            write!(doc, ", sent by {tx}").ok();
        }
        doc.push('.');
        writeln!(o, "#[doc = {doc:?}]").ok();
        o.push_str("#[derive(Debug, Clone, Copy, PartialEq)]\n");
        writeln!(o, "pub struct {name} {{").ok();
        for f in fields {
            let ty = match &f.ty {
                FieldType::Bool => "bool".to_string(),
                FieldType::Int(t) => t.to_string(),
                FieldType::Float => "f64".to_string(),
                FieldType::Enum { name, .. } => name.clone(),
            };
            writeln!(o, "    #[doc = {:?}]\n    pub {}: {ty},", f.doc, f.ident).ok();
        }
        o.push_str("}\n\n");

        writeln!(o, "impl {name} {{").ok();
        writeln!(
            o,
            "    /// The DBC message name.\n    pub const NAME: &'static str = {name:?};"
        )
        .ok();
        writeln!(o, "    /// The identifier.\n    pub const ID: CanId = match CanId::standard({id:#05x}) {{\n        Ok(id) => id,\n        Err(_) => panic!(\"not an 11-bit identifier\"),\n    }};").ok();
        writeln!(
            o,
            "    /// The payload length, bytes.\n    pub const LEN: usize = {};",
            m.size
        )
        .ok();
        writeln!(o, "    /// The `GenMsgCycleTime` attribute, ms (`None`: not periodic).\n    pub const CYCLE_TIME_MS: Option<u32> = {};", match cycle { Some(t) => format!("Some({t})"), None => "None".into() }).ok();
        let names: Vec<String> = fields.iter().map(|f| format!("{:?}", f.signal)).collect();
        writeln!(o, "    /// The signal names, in DBC order (bit `i` of [`Encoded::saturated`] is the `i`-th).\n    pub const SIGNALS: [&'static str; {}] = [{}];", fields.len(), names.join(", ")).ok();
        for f in fields {
            writeln!(
                o,
                "    const {}: Linear = Linear {{\n        layout: BitLayout::new({}, {}, ByteOrder::{}, {}),\n        factor: {},\n        offset: {},\n        min: {},\n        max: {},\n    }};",
                f.ident.to_uppercase(),
                f.start,
                f.size,
                if f.big_endian { "BigEndian" } else { "LittleEndian" },
                f.signed,
                lit(f.factor),
                lit(f.offset),
                lit(f.min),
                lit(f.max)
            )
            .ok();
        }
        o.push_str("\n    /// Decodes the payload (zero-padded to 8 bytes); the caller has checked the id and length.\n    #[inline]\n    pub fn decode_payload(p: &Payload) -> Self {\n");
        writeln!(o, "        {name} {{").ok();
        for f in fields {
            let c = f.ident.to_uppercase();
            let expr = match &f.ty {
                FieldType::Bool => format!("Self::{c}.decode_int(p) != 0"),
                FieldType::Int(t) => format!("Self::{c}.decode_int(p) as {t}"),
                FieldType::Float => format!("Self::{c}.decode(p)"),
                FieldType::Enum { name, raw } => {
                    format!("{name}::from_raw(Self::{c}.decode_int(p) as {raw})")
                }
            };
            writeln!(o, "            {}: {expr},", f.ident).ok();
        }
        o.push_str("        }\n    }\n\n");
        o.push_str("    /// Decodes a frame of this message: a data frame with this identifier and at least\n    /// [`Self::LEN`] bytes.\n    pub fn from_frame(frame: &CanFrame) -> Result<Self, DecodeError> {\n        crate::dbc::check_data_frame(frame)?;\n        if frame.id() != Self::ID {\n            return Err(DecodeError::UnknownId(frame.id()));\n        }\n        let data = frame.data();\n        if data.len() < Self::LEN {\n            return Err(DecodeError::TooShort {\n                id: Self::ID,\n                expected: Self::LEN,\n                got: data.len(),\n            });\n        }\n        Ok(Self::decode_payload(&Payload::new(data)))\n    }\n\n");
        o.push_str("    /// Every signal's value by DBC name, in DBC order: physical values, flags as 0 or 1,\n    /// enums as their raw value.\n");
        writeln!(
            o,
            "    pub fn values(&self) -> [(&'static str, f64); {}] {{\n        [",
            fields.len()
        )
        .ok();
        for f in fields {
            let expr = match &f.ty {
                FieldType::Bool => format!("f64::from(u8::from(self.{}))", f.ident),
                FieldType::Int(_) => format!("self.{} as f64", f.ident),
                FieldType::Float => format!("self.{}", f.ident),
                FieldType::Enum { .. } => format!("self.{}.raw() as f64", f.ident),
            };
            writeln!(o, "            ({:?}, {expr}),", f.signal).ok();
        }
        o.push_str("        ]\n    }\n\n");
        o.push_str("    /// Encodes the frame; out-of-range values saturate to the signal's range and are\n    /// flagged in [`Encoded::saturated`].\n    pub fn encode(&self) -> Encoded {\n        let mut buf = [0u8; 8];\n        let mut saturated = 0u64;\n");
        for (i, f) in fields.iter().enumerate() {
            let c = f.ident.to_uppercase();
            let call = match &f.ty {
                FieldType::Bool => format!(
                    "Self::{c}.encode_int(i128::from(self.{}), &mut buf)",
                    f.ident
                ),
                FieldType::Int(_) => format!(
                    "Self::{c}.encode_int(i128::from(self.{}), &mut buf)",
                    f.ident
                ),
                FieldType::Float => format!("Self::{c}.encode(self.{}, &mut buf)", f.ident),
                FieldType::Enum { .. } => format!(
                    "Self::{c}.encode_int(i128::from(self.{}.raw()), &mut buf)",
                    f.ident
                ),
            };
            writeln!(
                o,
                "        if {call} {{\n            saturated |= 1 << {i};\n        }}"
            )
            .ok();
        }
        o.push_str("        Encoded {\n            frame: crate::dbc::data_frame(Self::ID, &buf, Self::LEN),\n            saturated,\n        }\n    }\n}\n\n");
    }

    o.push_str("/// Any message of the catalogue.\n#[derive(Debug, Clone, Copy, PartialEq)]\npub enum Message {\n");
    for (m, ..) in &messages {
        writeln!(
            o,
            "    #[doc = {:?}]\n    {}({}),",
            format!("`{}`", m.name),
            m.name,
            m.name
        )
        .ok();
    }
    o.push_str("}\n\nimpl Message {\n");
    o.push_str("    /// Decodes any frame of the catalogue. Remote and error frames, unknown identifiers and\n    /// short frames are errors; bytes beyond the message's length are ignored.\n    #[inline]\n    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {\n        crate::dbc::check_data_frame(frame)?;\n        let id = frame.id();\n        if id.is_extended() {\n            return Err(DecodeError::UnknownId(id));\n        }\n        let (len, data) = (\n            match id.raw() {\n");
    for (m, id, ..) in &messages {
        writeln!(o, "                {id:#05x} => {}::LEN,", m.name).ok();
    }
    o.push_str("                _ => return Err(DecodeError::UnknownId(id)),\n            },\n            frame.data(),\n        );\n        if data.len() < len {\n            return Err(DecodeError::TooShort {\n                id,\n                expected: len,\n                got: data.len(),\n            });\n        }\n        let p = Payload::new(data);\n        Ok(match id.raw() {\n");
    for (m, id, ..) in &messages {
        writeln!(
            o,
            "            {id:#05x} => Message::{0}({0}::decode_payload(&p)),",
            m.name
        )
        .ok();
    }
    o.push_str("            _ => return Err(DecodeError::UnknownId(id)),\n        })\n    }\n\n");
    o.push_str("    /// Encodes the frame (see each message's `encode`).\n    pub fn encode(&self) -> Encoded {\n        match self {\n");
    for (m, ..) in &messages {
        writeln!(o, "            Message::{}(m) => m.encode(),", m.name).ok();
    }
    o.push_str("        }\n    }\n\n    /// Every signal's value by DBC name (see each message's `values`).\n    pub fn values(&self) -> Vec<(&'static str, f64)> {\n        match self {\n");
    for (m, ..) in &messages {
        writeln!(
            o,
            "            Message::{}(m) => m.values().to_vec(),",
            m.name
        )
        .ok();
    }
    o.push_str("        }\n    }\n\n    /// The DBC message name.\n    pub const fn name(&self) -> &'static str {\n        match self {\n");
    for (m, ..) in &messages {
        writeln!(o, "            Message::{0}(_) => {0}::NAME,", m.name).ok();
    }
    o.push_str("        }\n    }\n\n    /// The number of signals.\n    pub const fn signal_count(&self) -> usize {\n        match self {\n");
    for (m, ..) in &messages {
        writeln!(
            o,
            "            Message::{0}(_) => {0}::SIGNALS.len(),",
            m.name
        )
        .ok();
    }
    o.push_str("        }\n    }\n}\n\n");

    o.push_str("/// A message's identity, for tables and checks.\n#[derive(Debug, Clone, Copy, PartialEq, Eq)]\npub struct MessageInfo {\n    /// DBC name.\n    pub name: &'static str,\n    /// Identifier.\n    pub id: CanId,\n    /// Payload length, bytes.\n    pub len: usize,\n    /// Period, ms.\n    pub cycle_time_ms: Option<u32>,\n    /// Signal names in DBC order.\n    pub signals: &'static [&'static str],\n}\n\n");
    writeln!(o, "/// Every message of the catalogue, in DBC order.\npub const MESSAGES: [MessageInfo; {}] = [", messages.len()).ok();
    for (m, ..) in &messages {
        writeln!(o, "    MessageInfo {{\n        name: {0}::NAME,\n        id: {0}::ID,\n        len: {0}::LEN,\n        cycle_time_ms: {0}::CYCLE_TIME_MS,\n        signals: &{0}::SIGNALS,\n    }},", m.name).ok();
    }
    o.push_str("];\n");
    Ok(o)
}
