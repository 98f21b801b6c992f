//! `gateway watch`: the live values and alarms of every board and gateway seen on Zenoh, as a
//! plain-text table for the surface crew.
//!
//! Sans-IO: [`Watch`] is fed the samples the driver receives (`key`, payload, receive time) and
//! the liveliness changes of the gateways' tokens; [`Watch::render`] draws the table for a
//! given time as a `String` without terminal codes (the binary's driver clears the screen
//! between redraws). Nothing here reads a clock.
//!
//! What it reads:
//! * `mavlink/out` (mavlink2rest JSON, [`crate::mavjson`]): every MAVLink component by
//!   `header.system_id/component_id`; `SALVAGE_TELEMETRY` (depth, depth rate, target, pitch,
//!   pitch rate, gas volume, valves, phase, the `SALVAGE_ALARM` bitmask, written by the mavlink
//!   crate's serde as the flag names joined by ` | ` and parsed back here by the same serde),
//!   `HEARTBEAT` (system status) and `STATUSTEXT` (severity and text).
//! * `gateway/<name>/status` ([`crate::health::Status`] JSON) and the liveliness tokens
//!   `gateway/<name>/alive`.
//! * `can/<bus>/<Message>`: the decoded signals, latest value of each message.
//!
//! Alarms: every `SALVAGE_ALARM` flag set; a component with no sample for more than
//! [`STALE_AFTER_NS`]; a heartbeat lost for [`HEARTBEAT_LOST_NS`]; a board reporting
//! `MAV_STATE_CRITICAL` or `MAV_STATE_EMERGENCY`; a gateway whose token went away or whose
//! status stopped; an input link down or a forwarding endpoint not connected; a recorder error.

use crate::keys::{KeyKind, Keys};
use protocols::mavlink::dialect::salvage;
use serde::Deserialize;
use serde_json::Value;
use std::collections::{BTreeMap, VecDeque};
use std::fmt::Write as _;

/// A component whose last sample is older than this is stale (an alarm).
pub const STALE_AFTER_NS: u64 = 2_000_000_000;
/// A heartbeat older than this (three missed 1 Hz beats) is lost (an alarm).
pub const HEARTBEAT_LOST_NS: u64 = 3_000_000_000;
/// A gateway status is stale when older than this or than three of its observed periods,
/// whichever is longer.
pub const STATUS_STALE_MIN_NS: u64 = 3_000_000_000;
/// `STATUSTEXT` lines kept per component.
pub const STATUSTEXT_LINES: usize = 5;

/// The watch's state: everything seen so far.
#[derive(Debug, Clone)]
pub struct Watch {
    keys: Keys,
    boards: BTreeMap<(u8, u8), Board>,
    gateways: BTreeMap<String, Gateway>,
    can: BTreeMap<(String, String), CanLatest>,
    samples: u64,
    rejected: u64,
    last_rejection: Option<String>,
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
struct Board {
    last_ns: u64,
    samples: u64,
    heartbeat: Option<(u64, String)>,
    telemetry: Option<(u64, Telemetry)>,
    texts: VecDeque<Text>,
}

impl Board {
    fn is_board(&self) -> bool {
        self.heartbeat.is_some() || self.telemetry.is_some()
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Text {
    at_ns: u64,
    severity: String,
    text: String,
    repeats: u32,
}

#[derive(Debug, Clone, Default)]
struct Gateway {
    /// `Some(true)` after a token appeared, `Some(false)` after it went away.
    alive: Option<bool>,
    alive_changed_ns: u64,
    status: Option<StatusView>,
    status_ns: u64,
    period_ns: Option<u64>,
}

#[derive(Debug, Clone)]
struct CanLatest {
    at_ns: u64,
    signals: Vec<(String, String)>,
}

/// The part of [`crate::health::Status`] the watch shows, read tolerantly (fields missing from
/// an older or newer gateway take their defaults).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
struct StatusView {
    uptime_s: f64,
    links: BTreeMap<String, LinkView>,
    recorder: Option<RecorderView>,
    publisher: PublisherView,
    alarms: Vec<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
struct LinkView {
    kind: String,
    open: bool,
    up: bool,
    rate_hz: f64,
    frames: u64,
    bad_crc: u64,
    malformed: u64,
    sources: BTreeMap<String, SourceView>,
    signing: Option<SigningView>,
    forward_dropped: u64,
    last_error: Option<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
struct SourceView {
    seq_lost: u64,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
struct SigningView {
    refused_unsigned: u64,
    refused_bad_signature: u64,
    refused_replayed: u64,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
struct RecorderView {
    writing: bool,
    file: Option<String>,
    file_bytes: u64,
    free_bytes: Option<u64>,
    queue_drops: u64,
    unwritten: u64,
    error: Option<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
struct PublisherView {
    samples: u64,
    errors: u64,
    last_error: Option<String>,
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

/// One alarm: where, and what.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Alarm {
    /// `board 1/1`, `gateway surface`.
    pub source: String,
    /// What is wrong.
    pub what: String,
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
            Some(KeyKind::Alive(_)) | None => Err(Rejected::Key(key.to_owned())),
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

    /// Every alarm holding at `now_ns`, boards first, then gateways, each in name order.
    pub fn alarms(&self, now_ns: u64) -> Vec<Alarm> {
        let mut out = Vec::new();
        for (&(sys, comp), b) in &self.boards {
            let source = format!("board {sys}/{comp}");
            let mut push = |what: String| {
                out.push(Alarm {
                    source: source.clone(),
                    what,
                })
            };
            let age = now_ns.saturating_sub(b.last_ns);
            if age > STALE_AFTER_NS {
                push(format!("stale: no sample for {}", seconds(age)));
            }
            if let Some((at, state)) = &b.heartbeat {
                let age = now_ns.saturating_sub(*at);
                if age > HEARTBEAT_LOST_NS {
                    push(format!("heartbeat lost {} ago", seconds(age)));
                }
                if state == "MAV_STATE_CRITICAL" || state == "MAV_STATE_EMERGENCY" {
                    push(format!("system status {}", short(state, "MAV_STATE_")));
                }
            }
            if let Some((_, t)) = &b.telemetry {
                for a in &t.alarms {
                    push(a.clone());
                }
            }
        }
        for (name, g) in &self.gateways {
            let source = format!("gateway {name}");
            let mut push = |what: String| {
                out.push(Alarm {
                    source: source.clone(),
                    what,
                })
            };
            if g.alive == Some(false) {
                push("gone (liveliness token lost)".into());
            }
            let Some(s) = &g.status else {
                continue;
            };
            let age = now_ns.saturating_sub(g.status_ns);
            if age > status_stale_after(g.period_ns) {
                push(format!("status stale: none for {}", seconds(age)));
            }
            for (link, l) in &s.links {
                match LinkRole::of(&l.kind) {
                    LinkRole::Input if !l.up => push(format!(
                        "link {link} down{}",
                        if l.open { "" } else { " (not open)" }
                    )),
                    LinkRole::Forward if !l.open => {
                        push(format!("forward endpoint {link} not connected"))
                    }
                    _ => {}
                }
            }
            if let Some(r) = &s.recorder
                && let Some(e) = &r.error
            {
                push(format!("recorder: {e}"));
            }
            for a in &s.alarms {
                push(a.clone());
            }
        }
        out
    }

    /// The table at `now_ns`, plain text (no terminal codes), ending in a newline. Control
    /// characters arriving in the data (a board's `STATUSTEXT`, an error text) are shown as `?`,
    /// so nothing received can drive the terminal.
    pub fn render(&self, now_ns: u64) -> String {
        self.render_raw(now_ns)
            .chars()
            .map(|c| if c.is_control() && c != '\n' { '?' } else { c })
            .collect()
    }

    fn render_raw(&self, now_ns: u64) -> String {
        let mut o = String::new();
        let prefix = if self.keys.prefix().is_empty() {
            "(none)".to_owned()
        } else {
            format!("{:?}", self.keys.prefix())
        };
        let _ = writeln!(
            o,
            "gateway watch  {} UTC  key prefix {prefix}  samples {}  rejected {}",
            clock(now_ns),
            self.samples,
            self.rejected
        );
        if let Some(r) = &self.last_rejection {
            let _ = writeln!(o, "  last rejected: {r}");
        }

        let alarms = self.alarms(now_ns);
        let _ = writeln!(o, "\nALARMS ({})", alarms.len());
        if alarms.is_empty() {
            let _ = writeln!(o, "  none");
        } else {
            let rows: Vec<Vec<String>> = alarms
                .iter()
                .map(|a| vec![a.source.clone(), a.what.clone()])
                .collect();
            table(&mut o, "  ", &[], &rows, &[Align::Left, Align::Left]);
        }

        self.render_boards(&mut o, now_ns);
        self.render_gateways(&mut o, now_ns);
        if !self.can.is_empty() {
            let _ = writeln!(o, "\nCAN (latest)");
            let rows: Vec<Vec<String>> = self
                .can
                .iter()
                .map(|((bus, msg), c)| {
                    vec![
                        format!("{bus}/{msg}"),
                        seconds(now_ns.saturating_sub(c.at_ns)),
                        c.signals
                            .iter()
                            .map(|(n, v)| format!("{n}={v}"))
                            .collect::<Vec<_>>()
                            .join(" "),
                    ]
                })
                .collect();
            table(
                &mut o,
                "  ",
                &["message", "age", "signals"],
                &rows,
                &[Align::Left, Align::Right, Align::Left],
            );
        }
        o
    }

    fn render_boards(&self, o: &mut String, now_ns: u64) {
        let _ = writeln!(o, "\nBOARDS");
        if self.boards.is_empty() {
            let _ = writeln!(o, "  none seen on {}", self.keys.mavlink_out());
            return;
        }
        let ids: Vec<&(u8, u8)> = self.boards.keys().collect();
        let mut header = vec!["".to_owned()];
        header.extend(ids.iter().map(|(s, c)| format!("{s}/{c}")));
        let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
        type Field = fn(&Telemetry) -> String;
        let fields: [(&str, Field); 9] = [
            ("phase", |t| short(&t.phase, "SALVAGE_PHASE_").to_owned()),
            ("depth m", |t| num(t.depth, 2, false)),
            ("ascent speed m/s", |t| num(t.ascent_speed(), 3, true)),
            ("target depth m", |t| num(t.target_depth, 2, false)),
            ("pitch deg", |t| num(t.pitch.to_degrees(), 1, true)),
            ("pitch rate deg/s", |t| {
                num(t.pitch_rate.to_degrees(), 2, true)
            }),
            ("gas volume m3", |t| num(t.gas_volume, 3, false)),
            ("fill valve", |t| num(t.fill_valve, 2, false)),
            ("dump valve", |t| num(t.dump_valve, 2, false)),
        ];
        let mut rows: Vec<Vec<String>> = Vec::new();
        for (label, f) in fields {
            let mut row = vec![label.to_owned()];
            for id in &ids {
                let b = &self.boards[*id];
                row.push(b.telemetry.as_ref().map_or("-".into(), |(_, t)| f(t)));
            }
            rows.push(row);
        }
        let mut row = vec!["alarms".to_owned()];
        for id in &ids {
            let b = &self.boards[*id];
            row.push(b.telemetry.as_ref().map_or("-".into(), |(_, t)| {
                if t.alarms.is_empty() {
                    "none".into()
                } else {
                    t.alarms
                        .iter()
                        .map(|a| short(a, "SALVAGE_ALARM_"))
                        .collect::<Vec<_>>()
                        .join(" ")
                }
            }));
        }
        rows.push(row);
        let mut row = vec!["telemetry".to_owned()];
        for id in &ids {
            let b = &self.boards[*id];
            row.push(b.telemetry.as_ref().map_or("never".into(), |(at, _)| {
                format!("{} ago", seconds(now_ns.saturating_sub(*at)))
            }));
        }
        rows.push(row);
        let mut row = vec!["heartbeat".to_owned()];
        for id in &ids {
            let b = &self.boards[*id];
            row.push(b.heartbeat.as_ref().map_or("never".into(), |(at, state)| {
                format!(
                    "{} {} ago",
                    short(state, "MAV_STATE_"),
                    seconds(now_ns.saturating_sub(*at))
                )
            }));
        }
        rows.push(row);
        let mut row = vec!["last sample".to_owned()];
        for id in &ids {
            let b = &self.boards[*id];
            let age = now_ns.saturating_sub(b.last_ns);
            row.push(format!(
                "{} ago{}",
                seconds(age),
                if age > STALE_AFTER_NS { " STALE" } else { "" }
            ));
        }
        rows.push(row);
        let mut row = vec!["samples".to_owned()];
        for id in &ids {
            row.push(self.boards[*id].samples.to_string());
        }
        rows.push(row);
        let mut align = vec![Align::Left];
        align.extend(ids.iter().map(|_| Align::Right));
        table(o, "  ", &header_refs, &rows, &align);

        for ((s, c), b) in &self.boards {
            if b.texts.is_empty() {
                continue;
            }
            let _ = writeln!(o, "  STATUSTEXT {s}/{c}");
            let rows: Vec<Vec<String>> = b
                .texts
                .iter()
                .map(|t| {
                    vec![
                        clock(t.at_ns),
                        short(&t.severity, "MAV_SEVERITY_").to_owned(),
                        if t.repeats > 1 {
                            format!("{} (x{})", t.text, t.repeats)
                        } else {
                            t.text.clone()
                        },
                    ]
                })
                .collect();
            table(
                o,
                "    ",
                &[],
                &rows,
                &[Align::Left, Align::Left, Align::Left],
            );
        }
    }

    fn render_gateways(&self, o: &mut String, now_ns: u64) {
        let _ = writeln!(o, "\nGATEWAYS");
        if self.gateways.is_empty() {
            let _ = writeln!(o, "  none seen on {}", self.keys.status_any());
            return;
        }
        for (name, g) in &self.gateways {
            let state = match g.alive {
                Some(true) => "alive".to_owned(),
                Some(false) => format!(
                    "GONE {} ago",
                    seconds(now_ns.saturating_sub(g.alive_changed_ns))
                ),
                None => "liveliness unknown".to_owned(),
            };
            let Some(s) = &g.status else {
                let _ = writeln!(o, "  {name}  {state}  no status yet");
                continue;
            };
            let age = now_ns.saturating_sub(g.status_ns);
            let _ = writeln!(
                o,
                "  {name}  {state}  uptime {}  status {} ago{}",
                seconds_u(s.uptime_s),
                seconds(age),
                if age > status_stale_after(g.period_ns) {
                    " STALE"
                } else {
                    ""
                }
            );
            if !s.links.is_empty() {
                let rows: Vec<Vec<String>> = s
                    .links
                    .iter()
                    .map(|(link, l)| {
                        let seq_lost: u64 = l.sources.values().map(|x| x.seq_lost).sum();
                        let refused = l.signing.as_ref().map_or(0, |s| {
                            s.refused_unsigned + s.refused_bad_signature + s.refused_replayed
                        });
                        vec![
                            link.clone(),
                            l.kind.clone(),
                            match (LinkRole::of(&l.kind), l.up, l.open) {
                                (_, true, _) => "up".into(),
                                (LinkRole::Input, false, true) => "DOWN".into(),
                                (LinkRole::Input, false, false) => "DOWN (closed)".into(),
                                (LinkRole::Forward, false, true) => "open, idle".into(),
                                (LinkRole::Forward, false, false) => "NOT CONNECTED".into(),
                                (LinkRole::Internal, false, _) => "idle".into(),
                            },
                            format!("{:.1}", l.rate_hz),
                            l.frames.to_string(),
                            l.bad_crc.to_string(),
                            l.malformed.to_string(),
                            seq_lost.to_string(),
                            refused.to_string(),
                            l.forward_dropped.to_string(),
                            l.last_error.clone().unwrap_or_else(|| "-".into()),
                        ]
                    })
                    .collect();
                table(
                    o,
                    "    ",
                    &[
                        "link",
                        "kind",
                        "state",
                        "Hz",
                        "frames",
                        "bad crc",
                        "malformed",
                        "seq lost",
                        "refused",
                        "fwd drop",
                        "last error",
                    ],
                    &rows,
                    &[
                        Align::Left,
                        Align::Left,
                        Align::Left,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Left,
                    ],
                );
            } else {
                let _ = writeln!(o, "    no links");
            }
            match &s.recorder {
                None => {
                    let _ = writeln!(o, "    recorder: not configured");
                }
                Some(r) => {
                    let _ = writeln!(
                        o,
                        "    recorder: {}  file {} ({})  free {}  queue drops {}  unwritten {}{}",
                        if r.writing { "writing" } else { "NOT WRITING" },
                        r.file.as_deref().unwrap_or("-"),
                        bytes(r.file_bytes),
                        r.free_bytes.map_or("?".into(), bytes),
                        r.queue_drops,
                        r.unwritten,
                        r.error
                            .as_ref()
                            .map_or(String::new(), |e| format!("  ERROR {e}")),
                    );
                }
            }
            let _ = writeln!(
                o,
                "    publisher: {} samples, {} errors{}",
                s.publisher.samples,
                s.publisher.errors,
                s.publisher
                    .last_error
                    .as_ref()
                    .map_or(String::new(), |e| format!(", last: {e}"))
            );
        }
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

/// What a link of the status is, by its `kind`: an input (down is an alarm), a forwarding
/// endpoint (not connected is an alarm; no traffic back from it is not), or the gateway's
/// own `mavlink/in` subscriber (never an alarm).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LinkRole {
    Input,
    Forward,
    Internal,
}

impl LinkRole {
    fn of(kind: &str) -> LinkRole {
        if kind.starts_with("mavlink_forward") {
            LinkRole::Forward
        } else if kind == "zenoh" {
            LinkRole::Internal
        } else {
            LinkRole::Input
        }
    }
}

fn status_stale_after(period_ns: Option<u64>) -> u64 {
    period_ns
        .map_or(0, |p| p.saturating_mul(3))
        .max(STATUS_STALE_MIN_NS)
}

fn short<'a>(name: &'a str, prefix: &str) -> &'a str {
    name.strip_prefix(prefix).unwrap_or(name)
}

/// A number with `decimals`, `-` for NaN, an explicit `+` when `signed`.
fn num(x: f64, decimals: usize, signed: bool) -> String {
    if !x.is_finite() {
        return "-".into();
    }
    // No "-0.00".
    let x = if format!("{x:.decimals$}")
        .trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        0.0
    } else {
        x
    };
    if signed {
        format!("{x:+.decimals$}")
    } else {
        format!("{x:.decimals$}")
    }
}

fn format_signal(x: f64) -> String {
    if x.fract() == 0.0 && x.abs() < 1e15 {
        format!("{x:.0}")
    } else {
        let s = format!("{x:.6}");
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    }
}

/// An age in seconds, one decimal.
fn seconds(ns: u64) -> String {
    format!("{:.1} s", ns as f64 / 1e9)
}

fn seconds_u(s: f64) -> String {
    if s >= 3600.0 {
        format!(
            "{}h{:02}m",
            (s / 3600.0) as u64,
            ((s % 3600.0) / 60.0) as u64
        )
    } else {
        format!("{s:.1} s")
    }
}

fn bytes(n: u64) -> String {
    const K: f64 = 1024.0;
    let x = n as f64;
    if x >= K * K * K {
        format!("{:.1} GiB", x / (K * K * K))
    } else if x >= K * K {
        format!("{:.1} MiB", x / (K * K))
    } else if x >= K {
        format!("{:.1} KiB", x / K)
    } else {
        format!("{n} B")
    }
}

/// Time of day, UTC, `hh:mm:ss.mmm`.
fn clock(ns: u64) -> String {
    let ms = ns / 1_000_000;
    let s = ms / 1000;
    format!(
        "{:02}:{:02}:{:02}.{:03}",
        (s / 3600) % 24,
        (s / 60) % 60,
        s % 60,
        ms % 1000
    )
}

#[derive(Clone, Copy)]
enum Align {
    Left,
    Right,
}

/// Rows as aligned columns (two spaces apart), an optional header line first.
fn table(o: &mut String, indent: &str, header: &[&str], rows: &[Vec<String>], align: &[Align]) {
    let columns = align.len();
    let mut width = vec![0usize; columns];
    for (i, h) in header.iter().enumerate().take(columns) {
        width[i] = width[i].max(h.chars().count());
    }
    for r in rows {
        for (i, c) in r.iter().enumerate().take(columns) {
            width[i] = width[i].max(c.chars().count());
        }
    }
    let mut line = |cells: &mut dyn Iterator<Item = &str>| {
        let mut l = String::from(indent);
        for (i, c) in cells.enumerate().take(columns) {
            if i > 0 {
                l.push_str("  ");
            }
            let pad = width[i].saturating_sub(c.chars().count());
            match align[i] {
                Align::Left => {
                    l.push_str(c);
                    l.extend(std::iter::repeat_n(' ', pad));
                }
                Align::Right => {
                    l.extend(std::iter::repeat_n(' ', pad));
                    l.push_str(c);
                }
            }
        }
        let _ = writeln!(o, "{}", l.trim_end());
    };
    if !header.is_empty() {
        line(&mut header.iter().copied());
    }
    for r in rows {
        line(&mut r.iter().map(String::as_str));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T0: u64 = 1_765_000_000_000_000_000;

    fn telemetry_json(alarms: &str, depth: &str) -> String {
        format!(
            r#"{{"header":{{"system_id":1,"component_id":1,"sequence":3,"message_id":53200}},
            "message":{{"type":"SALVAGE_TELEMETRY","time_boot_ms":1000,"depth":{depth},
            "depth_rate":-0.25,"target_depth":5.0,"pitch":0.1,"pitch_rate":-0.01,
            "gas_volume":1.5,"fill_valve":0.5,"dump_valve":0.0,"sliding":0.0,
            "alarms":"{alarms}","phase":{{"type":"SALVAGE_PHASE_ASCEND"}}}}}}"#
        )
    }

    #[test]
    fn alarms_are_decoded_by_name_and_unknown_bits_kept() {
        let mut w = Watch::new("");
        w.sample(
            "mavlink/out",
            telemetry_json(
                "SALVAGE_ALARM_ASCENT_FAST | SALVAGE_ALARM_PITCH_LIMIT | 0x100",
                "12.5",
            )
            .as_bytes(),
            T0,
        )
        .unwrap();
        let t = w.telemetry(1, 1).unwrap();
        assert_eq!(
            t.alarms,
            [
                "SALVAGE_ALARM_ASCENT_FAST",
                "SALVAGE_ALARM_PITCH_LIMIT",
                "SALVAGE_ALARM_0x100"
            ]
        );
        assert_eq!(t.ascent_speed(), 0.25);
        assert_eq!(t.phase, "SALVAGE_PHASE_ASCEND");
        let a = w.alarms(T0);
        assert_eq!(a.len(), 3, "{a:?}");
        assert_eq!(a[0].source, "board 1/1");
    }

    #[test]
    fn a_nan_depth_shows_as_a_dash_and_garbage_is_counted_without_losing_state() {
        let mut w = Watch::new("");
        w.sample("mavlink/out", telemetry_json("", "null").as_bytes(), T0)
            .unwrap();
        assert!(w.telemetry(1, 1).unwrap().depth.is_nan());
        assert!(w.alarms(T0).is_empty());
        assert!(w.sample("mavlink/out", b"{not json", T0).is_err());
        assert!(
            w.sample(
                "mavlink/out",
                telemetry_json("NOT_A_FLAG", "1").as_bytes(),
                T0
            )
            .is_err()
        );
        assert!(w.sample("elsewhere/x", b"{}", T0).is_err());
        assert_eq!(w.counts(), (1, 3));
        assert!(w.telemetry(1, 1).unwrap().depth.is_nan(), "state kept");
        let table = w.render(T0);
        assert!(table.contains("rejected 3"), "{table}");
        assert!(
            table
                .lines()
                .any(|l| l.trim_start().starts_with("depth m") && l.ends_with(" -")),
            "{table}"
        );
    }

    #[test]
    fn stale_after_two_seconds_and_gone_gateways_are_alarms() {
        let mut w = Watch::new("boat/");
        w.sample("boat/mavlink/out", telemetry_json("", "1").as_bytes(), T0)
            .unwrap();
        assert!(w.alarms(T0 + STALE_AFTER_NS).is_empty());
        let a = w.alarms(T0 + STALE_AFTER_NS + 1);
        assert_eq!(a.len(), 1);
        assert!(a[0].what.starts_with("stale"), "{a:?}");
        w.liveliness("boat/gateway/gw/alive", true, T0).unwrap();
        assert_eq!(w.alarms(T0).len(), 0);
        w.liveliness("boat/gateway/gw/alive", false, T0).unwrap();
        let a = w.alarms(T0);
        assert_eq!(a[0].source, "gateway gw");
        assert!(
            w.liveliness("gateway/gw/alive", true, T0).is_err(),
            "other prefix"
        );
    }

    #[test]
    fn repeated_statustexts_fold_and_only_the_last_lines_are_kept() {
        let mut w = Watch::new("");
        let text = |t: &str| {
            format!(
                r#"{{"header":{{"system_id":1,"component_id":1,"sequence":0,"message_id":253}},
                "message":{{"type":"STATUSTEXT","severity":{{"type":"MAV_SEVERITY_WARNING"}},
                "text":"{t}","id":0,"chunk_seq":0}}}}"#
            )
        };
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
        let mut w = Watch::new("");
        for i in 0..3 {
            w.sample("mavlink/out", text("same").as_bytes(), T0 + i)
                .unwrap();
        }
        assert!(w.render(T0).contains("same (x3)"));
        // Nothing received reaches the terminal as a control sequence.
        w.sample("mavlink/out", text("\\u001b[2Jgone\\u0007x").as_bytes(), T0)
            .unwrap();
        let table = w.render(T0);
        assert!(table.contains("?[2Jgone?x"), "{table}");
        assert!(!table.chars().any(|c| c.is_control() && c != '\n'));
    }

    #[test]
    fn numbers_round_without_negative_zero() {
        assert_eq!(num(-0.0001, 2, true), "+0.00");
        assert_eq!(num(0.25, 3, true), "+0.250");
        assert_eq!(num(f64::NAN, 1, false), "-");
        assert_eq!(clock(T0 + 123_456_789), "05:46:40.123");
        assert_eq!(bytes(3 * 1024 * 1024 * 1024), "3.0 GiB");
    }
}
