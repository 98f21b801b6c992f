//! The model of `gateway watch`, sans-IO: the state built from the Zenoh samples (boards'
//! MAVLink, gateways' status and liveliness, CAN signals), read by [`super::alarms`] and
//! [`super::render`] (and by anything else that shows it). Nothing here reads a clock or
//! formats a table.

use crate::keys::{KeyKind, Keys};
use protocols::mavlink::dialect::salvage;
use serde::Deserialize;
use serde_json::Value;
use std::collections::{BTreeMap, VecDeque};

/// `STATUSTEXT` lines kept per component.
pub const STATUSTEXT_LINES: usize = 5;

/// The watch's state: everything seen so far.
#[derive(Debug, Clone)]
pub struct Watch {
    pub(super) keys: Keys,
    pub(super) boards: BTreeMap<(u8, u8), Board>,
    pub(super) gateways: BTreeMap<String, Gateway>,
    pub(super) can: BTreeMap<(String, String), CanLatest>,
    pub(super) samples: u64,
    pub(super) rejected: u64,
    pub(super) last_rejection: Option<String>,
}

/// The latest `SALVAGE_TELEMETRY` of a board, in the message's units (NaN where the board sent
/// NaN, which the JSON carries as `null`).
#[derive(Debug, Clone, PartialEq)]
pub struct Telemetry {
    /// Depth, m, positive down.
    pub depth: f64,
    /// Depth rate, m/s, positive down.
    pub depth_rate: f64,
    /// Target depth, m.
    pub target_depth: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate: f64,
    /// Gas volume in the bags, m^3.
    pub gas_volume: f64,
    /// Fill valve command, 0 to 1.
    pub fill_valve: f64,
    /// Dump valve command, 0 to 1.
    pub dump_valve: f64,
    /// The phase's entry name (`SALVAGE_PHASE_ASCEND`, ...).
    pub phase: String,
    /// The alarm flags set, by name (`SALVAGE_ALARM_ASCENT_FAST`, ...), then any bits the
    /// dialect does not name, in hex.
    pub alarms: Vec<String>,
}

impl Telemetry {
    /// Ascent speed, m/s, up positive.
    pub fn ascent_speed(&self) -> f64 {
        -self.depth_rate
    }
}

#[derive(Debug, Clone, Default)]
pub(super) struct Board {
    pub(super) last_ns: u64,
    pub(super) samples: u64,
    pub(super) heartbeat: Option<(u64, String)>,
    pub(super) telemetry: Option<(u64, Telemetry)>,
    pub(super) texts: VecDeque<Text>,
}

impl Board {
    fn is_board(&self) -> bool {
        self.heartbeat.is_some() || self.telemetry.is_some()
    }
}

#[derive(Debug, Clone, PartialEq)]
pub(super) struct Text {
    pub(super) at_ns: u64,
    pub(super) severity: String,
    pub(super) text: String,
    pub(super) repeats: u32,
}

#[derive(Debug, Clone, Default)]
pub(super) struct Gateway {
    /// `Some(true)` after a token appeared, `Some(false)` after it went away.
    pub(super) alive: Option<bool>,
    pub(super) alive_changed_ns: u64,
    pub(super) status: Option<StatusView>,
    pub(super) status_ns: u64,
    pub(super) period_ns: Option<u64>,
}

#[derive(Debug, Clone)]
pub(super) struct CanLatest {
    pub(super) at_ns: u64,
    pub(super) signals: Vec<(String, String)>,
}

/// The part of [`crate::health::Status`] the watch shows, read tolerantly (fields missing from
/// an older or newer gateway take their defaults).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub(super) struct StatusView {
    pub(super) uptime_s: f64,
    pub(super) links: BTreeMap<String, LinkView>,
    pub(super) recorder: Option<RecorderView>,
    pub(super) publisher: PublisherView,
    pub(super) alarms: Vec<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub(super) struct LinkView {
    pub(super) kind: String,
    pub(super) open: bool,
    pub(super) up: bool,
    pub(super) rate_hz: f64,
    pub(super) frames: u64,
    pub(super) bad_crc: u64,
    pub(super) malformed: u64,
    pub(super) sources: BTreeMap<String, SourceView>,
    pub(super) signing: Option<SigningView>,
    pub(super) forward_dropped: u64,
    pub(super) last_error: Option<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub(super) struct SourceView {
    pub(super) seq_lost: u64,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub(super) struct SigningView {
    pub(super) refused_unsigned: u64,
    pub(super) refused_bad_signature: u64,
    pub(super) refused_replayed: u64,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub(super) struct RecorderView {
    pub(super) writing: bool,
    pub(super) file: Option<String>,
    pub(super) file_bytes: u64,
    pub(super) free_bytes: Option<u64>,
    pub(super) queue_drops: u64,
    pub(super) unwritten: u64,
    pub(super) error: Option<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub(super) struct PublisherView {
    pub(super) samples: u64,
    pub(super) errors: u64,
    pub(super) last_error: Option<String>,
}

/// Why a sample was not taken (counted, shown in the table's header).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejected {
    /// The key is not one the watch reads.
    #[error("{0}: not a key the watch reads")]
    Key(String),
    /// The payload is not the JSON expected on that key.
    #[error("{key}: {reason}")]
    Payload {
        /// The key.
        key: String,
        /// What was wrong.
        reason: String,
    },
}

/// What has been seen so far (`gateway watch --once` waits for a board and a gateway).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seen {
    /// Components that sent a `HEARTBEAT` or a `SALVAGE_TELEMETRY`.
    pub boards: usize,
    /// Gateways whose status arrived.
    pub gateway_statuses: usize,
}

#[derive(Deserialize)]
struct Envelope {
    header: EnvelopeHeader,
    message: Value,
}

#[derive(Deserialize)]
struct EnvelopeHeader {
    system_id: u8,
    component_id: u8,
}

impl Watch {
    /// A watch of the keys under `prefix` (empty, or ending in `/`).
    pub fn new(prefix: &str) -> Watch {
        Watch {
            keys: Keys::new(prefix),
            boards: BTreeMap::new(),
            gateways: BTreeMap::new(),
            can: BTreeMap::new(),
            samples: 0,
            rejected: 0,
            last_rejection: None,
        }
    }

    /// The keys it reads (the driver subscribes to `mavlink_out`, `status_any`,
    /// `can_message_any` and the liveliness of `alive_any`).
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// A sample received at `now_ns` (ns since the epoch). A sample that does not parse is
    /// counted and skipped; nothing seen before is lost.
    pub fn sample(&mut self, key: &str, payload: &[u8], now_ns: u64) -> Result<(), Rejected> {
        let r = self.take(key, payload, now_ns);
        match &r {
            Ok(()) => self.samples += 1,
            Err(e) => {
                self.rejected += 1;
                self.last_rejection = Some(e.to_string());
            }
        }
        r
    }

    fn take(&mut self, key: &str, payload: &[u8], now_ns: u64) -> Result<(), Rejected> {
        let bad = |reason: String| Rejected::Payload {
            key: key.to_owned(),
            reason,
        };
        match self.keys.parse(key) {
            Some(KeyKind::MavlinkOut) => {
                let env: Envelope =
                    serde_json::from_slice(payload).map_err(|e| bad(e.to_string()))?;
                let id = (env.header.system_id, env.header.component_id);
                let kind = env
                    .message
                    .get("type")
                    .and_then(Value::as_str)
                    .ok_or_else(|| bad("message without a type".into()))?;
                // Parse first, so a bad message leaves the board as it was.
                enum Update {
                    None,
                    Heartbeat(String),
                    Telemetry(Telemetry),
                    Text(String, String),
                }
                let update = match kind {
                    "HEARTBEAT" => Update::Heartbeat(
                        enum_name(&env.message, "system_status")
                            .map_err(bad)?
                            .to_owned(),
                    ),
                    "SALVAGE_TELEMETRY" => Update::Telemetry(telemetry(&env.message).map_err(bad)?),
                    "STATUSTEXT" => {
                        let severity = enum_name(&env.message, "severity").map_err(bad)?;
                        let text = env
                            .message
                            .get("text")
                            .and_then(Value::as_str)
                            .ok_or_else(|| bad("STATUSTEXT without a text".into()))?;
                        Update::Text(severity.to_owned(), text.trim_end_matches('\0').to_owned())
                    }
                    _ => Update::None,
                };
                let b = self.boards.entry(id).or_default();
                b.last_ns = b.last_ns.max(now_ns);
                b.samples += 1;
                match update {
                    Update::None => {}
                    Update::Heartbeat(state) => b.heartbeat = Some((now_ns, state)),
                    Update::Telemetry(t) => b.telemetry = Some((now_ns, t)),
                    Update::Text(severity, text) => match b.texts.back_mut() {
                        Some(last) if last.severity == severity && last.text == text => {
                            last.repeats += 1;
                            last.at_ns = now_ns;
                        }
                        _ => {
                            b.texts.push_back(Text {
                                at_ns: now_ns,
                                severity,
                                text,
                                repeats: 1,
                            });
                            while b.texts.len() > STATUSTEXT_LINES {
                                b.texts.pop_front();
                            }
                        }
                    },
                }
                Ok(())
            }
            Some(KeyKind::Status(name)) => {
                let status: StatusView =
                    serde_json::from_slice(payload).map_err(|e| bad(e.to_string()))?;
                let g = self.gateways.entry(name.to_owned()).or_default();
                if g.status.is_some() && now_ns > g.status_ns {
                    g.period_ns = Some(now_ns - g.status_ns);
                }
                g.status = Some(status);
                g.status_ns = now_ns;
                Ok(())
            }
            Some(KeyKind::CanMessage { bus, message }) => {
                let v: Value = serde_json::from_slice(payload).map_err(|e| bad(e.to_string()))?;
                let signals = v
                    .get("signals")
                    .and_then(Value::as_object)
                    .ok_or_else(|| bad("no signals".into()))?;
                let labels = v.get("labels").and_then(Value::as_object);
                let signals = signals
                    .iter()
                    .map(|(name, value)| {
                        let shown = match labels.and_then(|l| l.get(name)).and_then(Value::as_str) {
                            Some(label) => label.to_owned(),
                            None => match value.as_f64() {
                                Some(x) => format_signal(x),
                                None => value.to_string(),
                            },
                        };
                        (name.clone(), shown)
                    })
                    .collect();
                self.can.insert(
                    (bus.to_owned(), message.to_owned()),
                    CanLatest {
                        at_ns: now_ns,
                        signals,
                    },
                );
                Ok(())
            }
            Some(KeyKind::Alive(_) | KeyKind::AlarmAck) | None => {
                Err(Rejected::Key(key.to_owned()))
            }
        }
    }

    /// A gateway's liveliness token appeared (`alive`) or went away, at `now_ns`.
    pub fn liveliness(&mut self, key: &str, alive: bool, now_ns: u64) -> Result<(), Rejected> {
        match self.keys.parse(key) {
            Some(KeyKind::Alive(name)) => {
                let g = self.gateways.entry(name.to_owned()).or_default();
                g.alive = Some(alive);
                g.alive_changed_ns = now_ns;
                Ok(())
            }
            _ => {
                self.rejected += 1;
                let e = Rejected::Key(key.to_owned());
                self.last_rejection = Some(e.to_string());
                Err(e)
            }
        }
    }

    /// What has been seen so far.
    pub fn seen(&self) -> Seen {
        Seen {
            boards: self.boards.values().filter(|b| b.is_board()).count(),
            gateway_statuses: self
                .gateways
                .values()
                .filter(|g| g.status.is_some())
                .count(),
        }
    }

    /// The latest telemetry of component `sysid/compid`.
    pub fn telemetry(&self, sysid: u8, compid: u8) -> Option<&Telemetry> {
        self.boards
            .get(&(sysid, compid))
            .and_then(|b| b.telemetry.as_ref())
            .map(|(_, t)| t)
    }

    /// Samples taken and samples rejected.
    pub fn counts(&self) -> (u64, u64) {
        (self.samples, self.rejected)
    }
}

/// `message[field]` as an enum entry name (`{"type": NAME}`).
fn enum_name<'v>(message: &'v Value, field: &str) -> Result<&'v str, String> {
    message
        .get(field)
        .and_then(|v| v.get("type"))
        .and_then(Value::as_str)
        .ok_or_else(|| format!("{field}: not an enum entry"))
}

/// A float field; `null` (how serde_json writes NaN) is NaN.
fn float(message: &Value, field: &str) -> Result<f64, String> {
    match message.get(field) {
        Some(Value::Null) => Ok(f64::NAN),
        Some(v) => v
            .as_f64()
            .ok_or_else(|| format!("SALVAGE_TELEMETRY.{field}: not a number")),
        None => Err(format!("SALVAGE_TELEMETRY.{field}: missing")),
    }
}

fn telemetry(m: &Value) -> Result<Telemetry, String> {
    // The bitmask as mavjson writes it (the mavlink crate's serde: the flag names joined by
    // " | ", unknown bits in hex), read back by the same serde.
    let alarms: salvage::SalvageAlarm = serde_json::from_value(
        m.get("alarms")
            .cloned()
            .ok_or("SALVAGE_TELEMETRY.alarms: missing")?,
    )
    .map_err(|e| format!("SALVAGE_TELEMETRY.alarms: {e}"))?;
    let mut names: Vec<String> = alarms.iter_names().map(|(n, _)| n.to_owned()).collect();
    let unknown = alarms.bits() & !salvage::SalvageAlarm::all().bits();
    if unknown != 0 {
        names.push(format!("SALVAGE_ALARM_0x{unknown:x}"));
    }
    let phase: salvage::SalvagePhase = serde_json::from_value(
        m.get("phase")
            .cloned()
            .ok_or("SALVAGE_TELEMETRY.phase: missing")?,
    )
    .map_err(|e| format!("SALVAGE_TELEMETRY.phase: {e}"))?;
    Ok(Telemetry {
        depth: float(m, "depth")?,
        depth_rate: float(m, "depth_rate")?,
        target_depth: float(m, "target_depth")?,
        pitch: float(m, "pitch")?,
        pitch_rate: float(m, "pitch_rate")?,
        gas_volume: float(m, "gas_volume")?,
        fill_valve: float(m, "fill_valve")?,
        dump_valve: float(m, "dump_valve")?,
        phase: format!("{phase:?}"),
        alarms: names,
    })
}

/// A CAN signal's value as kept: an integer without decimals, else at most six.
fn format_signal(x: f64) -> String {
    if x.fract() == 0.0 && x.abs() < 1e15 {
        format!("{x:.0}")
    } else {
        let s = format!("{x:.6}");
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{T0, statustext_json as text};
    use super::*;

    #[test]
    fn repeated_statustexts_fold_and_only_the_last_lines_are_kept() {
        let mut w = Watch::new("");
        for i in 0..3 {
            w.sample("mavlink/out", text("same").as_bytes(), T0 + i)
                .unwrap();
        }
        for i in 0..10 {
            w.sample("mavlink/out", text(&format!("n{i}")).as_bytes(), T0)
                .unwrap();
        }
        let b = &w.boards[&(1, 1)];
        assert_eq!(b.texts.len(), STATUSTEXT_LINES);
        assert_eq!(b.texts.back().unwrap().text, "n9");
    }
}
