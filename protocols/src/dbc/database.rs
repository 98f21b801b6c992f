//! Run-time decoding of any DBC catalogue: parse the text with `can-dbc`, keep what a classic
//! frame can carry, and turn frames into named physical values.

use std::collections::HashMap;

use can_dbc::{
    AttributeValue, Dbc, MessageId, MultiplexIndicator, NumericValue, SignalExtendedValueType,
};

use super::bits::{BitLayout, ByteOrder, Cut, Linear, Payload};
use super::{DecodeError, LoadError};
use crate::can::{CanFrame, CanId};

/// How a signal's raw bits become a number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueKind {
    /// An integer (signed or unsigned as the layout says), then scaled.
    Integer,
    /// IEEE 754 single precision (`SIG_VALTYPE_ ... : 1`), then scaled.
    Float32,
    /// IEEE 754 double precision (`SIG_VALTYPE_ ... : 2`), then scaled.
    Float64,
}

/// When a signal is present in its message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Presence {
    /// Always.
    Always,
    /// This signal is the message's multiplexor switch.
    Multiplexor,
    /// Only when the multiplexor's raw value equals this.
    When(u64),
}

/// One signal of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalDef {
    /// Name.
    pub name: String,
    /// Layout and scaling.
    pub scaling: Linear,
    /// Integer or IEEE float.
    pub kind: ValueKind,
    /// Multiplexing.
    pub presence: Presence,
    /// Unit text (may be empty).
    pub unit: String,
    /// `CM_ SG_` text.
    pub comment: Option<String>,
    /// `VAL_` entries: raw value and label.
    pub choices: Vec<(i64, String)>,
    cut: Cut,
}

impl SignalDef {
    /// The label of a raw value, from the signal's `VAL_` table.
    pub fn label(&self, raw: i128) -> Option<&str> {
        self.choices
            .iter()
            .find(|(v, _)| i128::from(*v) == raw)
            .map(|(_, l)| l.as_str())
    }

    /// The layout.
    pub fn layout(&self) -> BitLayout {
        self.scaling.layout
    }

    #[inline]
    fn value(&self, p: &Payload) -> (i128, f64) {
        let l = &self.scaling;
        match self.kind {
            ValueKind::Integer => {
                let raw = self.cut.int(p);
                (raw, raw as f64 * l.factor + l.offset)
            }
            ValueKind::Float32 => {
                let bits = self.cut.bits(p);
                let v = f64::from(f32::from_bits(bits as u32));
                (i128::from(bits), v * l.factor + l.offset)
            }
            ValueKind::Float64 => {
                let bits = self.cut.bits(p);
                (i128::from(bits), f64::from_bits(bits) * l.factor + l.offset)
            }
        }
    }
}

/// One message of the catalogue.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageDef {
    /// Identifier.
    pub id: CanId,
    /// Name.
    pub name: String,
    /// Declared payload length, bytes (0..=8).
    pub len: usize,
    /// Sending node, if named.
    pub transmitter: Option<String>,
    /// `GenMsgCycleTime`, ms, if set and non-zero.
    pub cycle_time_ms: Option<u64>,
    /// `CM_ BO_` text.
    pub comment: Option<String>,
    /// Signals in file order.
    pub signals: Vec<SignalDef>,
    multiplexor: Option<usize>,
}

/// A message the loader left out, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    /// Message name.
    pub message: String,
    /// Why it cannot be decoded here.
    pub reason: String,
}

/// One decoded signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalValue<'a> {
    /// Its definition.
    pub signal: &'a SignalDef,
    /// Raw value (sign-extended for signed integers; the bit pattern for floats).
    pub raw: i128,
    /// Physical value, `raw * factor + offset`.
    pub value: f64,
}

impl<'a> SignalValue<'a> {
    /// The `VAL_` label of the raw value, if the signal has one for it.
    pub fn label(&self) -> Option<&'a str> {
        self.signal.label(self.raw)
    }
}

/// A decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedFrame<'a> {
    /// The message it is.
    pub message: &'a MessageDef,
    /// Its signals present in this frame (multiplexed ones only for the active switch value).
    pub signals: Vec<SignalValue<'a>>,
}

impl<'a> DecodedFrame<'a> {
    /// A signal by name.
    pub fn get(&self, name: &str) -> Option<&SignalValue<'a>> {
        self.signals.iter().find(|s| s.signal.name == name)
    }
}

/// A DBC catalogue ready to decode classic CAN frames.
#[derive(Debug, Clone)]
pub struct Database {
    messages: Vec<MessageDef>,
    /// Message index by standard id; `u32::MAX` when none.
    standard: Vec<u32>,
    extended: HashMap<u32, usize>,
    skipped: Vec<Skipped>,
    baudrate: Option<u64>,
}

/// The pseudo-message Vector's tools keep unassigned signals in.
const INDEPENDENT_SIGNALS: &str = "VECTOR__INDEPENDENT_SIG_MSG";

fn number(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

impl Database {
    /// Parses DBC text. Messages that a classic frame cannot carry or whose signals do not fit
    /// are left out and listed by [`Database::skipped`]; only text that is not DBC is an error.
    pub fn parse(text: &str) -> Result<Self, LoadError> {
        let dbc = Dbc::try_from(text).map_err(|e| LoadError::Parse(e.to_string()))?;
        Ok(Database::from_dbc(&dbc))
    }

    /// Parses a DBC file's bytes: UTF-8, or else Windows-1252 (the encoding Vector's tools
    /// write).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, LoadError> {
        match std::str::from_utf8(bytes) {
            Ok(text) => Database::parse(text),
            Err(_) => {
                let text = can_dbc::decode_cp1252(bytes).ok_or(LoadError::Encoding)?;
                Database::parse(&text)
            }
        }
    }

    /// Builds the decoder from an already parsed DBC.
    pub fn from_dbc(dbc: &Dbc) -> Self {
        let mut db = Database {
            messages: Vec::new(),
            standard: vec![u32::MAX; 0x800],
            extended: HashMap::new(),
            skipped: Vec::new(),
            baudrate: match dbc
                .attribute_values_database
                .iter()
                .find(|a| a.name == "Baudrate")
            {
                Some(a) => attribute_u64(&a.value),
                None => dbc.attribute_default("Baudrate").and_then(attribute_u64),
            },
        };
        for m in &dbc.messages {
            if m.name == INDEPENDENT_SIGNALS {
                continue;
            }
            match message_def(dbc, m) {
                Ok(def) => {
                    let slot = if def.id.is_extended() {
                        db.extended.get(&def.id.raw()).copied()
                    } else {
                        let s = db.standard[def.id.raw() as usize];
                        (s != u32::MAX).then_some(s as usize)
                    };
                    if let Some(other) = slot {
                        db.skipped.push(Skipped {
                            message: def.name,
                            reason: format!(
                                "identifier {:#x} already used by {}",
                                def.id.raw(),
                                db.messages[other].name
                            ),
                        });
                        continue;
                    }
                    let index = db.messages.len();
                    if def.id.is_extended() {
                        db.extended.insert(def.id.raw(), index);
                    } else {
                        db.standard[def.id.raw() as usize] = index as u32;
                    }
                    db.messages.push(def);
                }
                Err(reason) => db.skipped.push(Skipped {
                    message: m.name.clone(),
                    reason,
                }),
            }
        }
        db
    }

    /// The messages it decodes.
    pub fn messages(&self) -> &[MessageDef] {
        &self.messages
    }

    /// Messages left out at load, with the reason.
    pub fn skipped(&self) -> &[Skipped] {
        &self.skipped
    }

    /// The bus bit rate from the `Baudrate` attribute, if any.
    pub fn baudrate(&self) -> Option<u64> {
        self.baudrate
    }

    /// The message with this identifier.
    #[inline]
    pub fn message(&self, id: CanId) -> Option<&MessageDef> {
        let index = if id.is_extended() {
            *self.extended.get(&id.raw())?
        } else {
            let s = *self.standard.get(id.raw() as usize)?;
            if s == u32::MAX {
                return None;
            }
            s as usize
        };
        self.messages.get(index)
    }

    /// The message with this name.
    pub fn message_by_name(&self, name: &str) -> Option<&MessageDef> {
        self.messages.iter().find(|m| m.name == name)
    }

    /// Decodes a frame into its signals. Errors for remote and error frames, unknown
    /// identifiers and frames shorter than the message; bytes beyond it are ignored.
    pub fn decode<'a>(&'a self, frame: &CanFrame) -> Result<DecodedFrame<'a>, DecodeError> {
        let mut signals = Vec::new();
        let message = self.decode_into(frame, &mut signals)?;
        Ok(DecodedFrame { message, signals })
    }

    /// As [`Database::decode`], appending the signals to `out` (cleared first) to reuse its
    /// allocation.
    #[inline]
    pub fn decode_into<'a>(
        &'a self,
        frame: &CanFrame,
        out: &mut Vec<SignalValue<'a>>,
    ) -> Result<&'a MessageDef, DecodeError> {
        out.clear();
        super::check_data_frame(frame)?;
        let message = self
            .message(frame.id())
            .ok_or(DecodeError::UnknownId(frame.id()))?;
        let data = frame.data();
        if data.len() < message.len {
            return Err(DecodeError::TooShort {
                id: frame.id(),
                expected: message.len,
                got: data.len(),
            });
        }
        let p = Payload::new(data);
        let switch = message
            .multiplexor
            .and_then(|i| message.signals.get(i))
            .map(|s| s.cut.bits(&p));
        for signal in &message.signals {
            if let Presence::When(v) = signal.presence
                && switch != Some(v)
            {
                continue;
            }
            let (raw, value) = signal.value(&p);
            out.push(SignalValue { signal, raw, value });
        }
        Ok(message)
    }
}

fn attribute_u64(v: &AttributeValue) -> Option<u64> {
    match *v {
        AttributeValue::Uint(u) => Some(u),
        AttributeValue::Int(i) => u64::try_from(i).ok(),
        AttributeValue::Double(d) if d >= 0.0 && d.is_finite() => Some(d as u64),
        _ => None,
    }
}

fn message_def(dbc: &Dbc, m: &can_dbc::Message) -> Result<MessageDef, String> {
    let id = match m.id {
        MessageId::Standard(id) => CanId::standard(u32::from(id)),
        MessageId::Extended(id) => CanId::extended(id),
    }
    .map_err(|e| e.to_string())?;
    let len = usize::try_from(m.size)
        .ok()
        .filter(|&l| l <= 8)
        .ok_or_else(|| format!("{} bytes is more than a classic frame carries", m.size))?;
    if dbc.extended_multiplex.iter().any(|x| x.message_id == m.id) {
        return Err("extended multiplexing (SG_MUL_VAL_) is not supported".into());
    }
    let mut signals = Vec::with_capacity(m.signals.len());
    let mut multiplexor = None;
    for s in &m.signals {
        let presence = match s.multiplexer_indicator {
            MultiplexIndicator::Plain => Presence::Always,
            MultiplexIndicator::Multiplexor => {
                if multiplexor.is_some() {
                    return Err("more than one multiplexor switch".into());
                }
                multiplexor = Some(signals.len());
                Presence::Multiplexor
            }
            MultiplexIndicator::MultiplexedSignal(v) => Presence::When(v),
            MultiplexIndicator::MultiplexorAndMultiplexedSignal(_) => {
                return Err(format!(
                    "signal {}: nested multiplexing is not supported",
                    s.name
                ));
            }
        };
        let size = u8::try_from(s.size).unwrap_or(0);
        let start = u16::try_from(s.start_bit).unwrap_or(u16::MAX);
        let order = match s.byte_order {
            can_dbc::ByteOrder::LittleEndian => ByteOrder::LittleEndian,
            can_dbc::ByteOrder::BigEndian => ByteOrder::BigEndian,
        };
        let signed = s.value_type == can_dbc::ValueType::Signed;
        let layout = BitLayout::new(start, size, order, signed);
        layout
            .check(len)
            .map_err(|e| format!("signal {}: {e}", s.name))?;
        let cut =
            Cut::new(&layout).ok_or_else(|| format!("signal {}: outside the frame", s.name))?;
        let kind = match dbc.extended_value_type_for_signal(m.id, &s.name) {
            None | Some(SignalExtendedValueType::SignedOrUnsignedInteger) => ValueKind::Integer,
            Some(SignalExtendedValueType::IEEEfloat32Bit) if size == 32 => ValueKind::Float32,
            Some(SignalExtendedValueType::IEEEdouble64bit) if size == 64 => ValueKind::Float64,
            Some(_) => {
                return Err(format!(
                    "signal {}: float type does not match its {size} bits",
                    s.name
                ));
            }
        };
        if presence == Presence::Multiplexor && kind != ValueKind::Integer {
            return Err(format!("signal {}: a float multiplexor", s.name));
        }
        if !s.factor.is_finite() || !s.offset.is_finite() {
            return Err(format!("signal {}: factor or offset not finite", s.name));
        }
        let choices = dbc
            .value_descriptions_for_signal(m.id, &s.name)
            .map(|v| {
                v.iter()
                    .map(|d| (d.id, d.description.clone()))
                    .collect::<Vec<_>>()
            })
            .unwrap_or_default();
        signals.push(SignalDef {
            name: s.name.clone(),
            scaling: Linear {
                layout,
                factor: s.factor,
                offset: s.offset,
                min: number(&s.min),
                max: number(&s.max),
            },
            kind,
            presence,
            unit: s.unit.clone(),
            comment: dbc.signal_comment(m.id, &s.name).map(str::to_owned),
            choices,
            cut,
        });
    }
    if multiplexor.is_none()
        && signals
            .iter()
            .any(|s| matches!(s.presence, Presence::When(_)))
    {
        return Err("multiplexed signals without a multiplexor switch".into());
    }
    let cycle_time_ms = dbc
        .message_attribute(m.id, "GenMsgCycleTime")
        .or_else(|| dbc.attribute_default("GenMsgCycleTime"))
        .and_then(attribute_u64)
        .filter(|&t| t > 0);
    Ok(MessageDef {
        id,
        name: m.name.clone(),
        len,
        transmitter: m.transmitter.clone(),
        cycle_time_ms,
        comment: dbc.message_comment(m.id).map(str::to_owned),
        signals,
        multiplexor,
    })
}
