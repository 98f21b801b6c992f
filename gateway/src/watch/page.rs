//! The browser dashboard's state, sans-IO: the [`Watch`]'s model and its [`Alarm`]s at a
//! given time as the JSON [`Snapshot`] the page draws, the 10-minute trends per board, and the
//! crew's alarm acknowledgements ([`AlarmAck`]). Nothing here reads a clock, a socket or a file;
//! `gateway watch --http` (the dashboard's driver) feeds it and sends what it returns.
//!
//! Rules:
//! * a trend keeps at most one point per [`TREND_STEP_NS`] of receive time and nothing older
//!   than [`TREND_SPAN_NS`] before the latest `observe`;
//! * the snapshot's alarms are [`Watch::alarms`] at that time, the worst level first, in the
//!   alarms' own order within a level;
//! * an acknowledgement lasts while its alarm holds: an alarm that clears and comes back is
//!   unacknowledged again.

use super::alarms::{Alarm, LinkRole, short, status_stale_after};
use super::model::Watch;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, VecDeque};

/// How far back the trends go: 10 minutes.
pub const TREND_SPAN_NS: u64 = 600_000_000_000;
/// At most one trend point per board in this much receive time (1200 points in the span).
pub const TREND_STEP_NS: u64 = 500_000_000;
/// The ascent speed limit drawn on the page, m/s (MODEL.md section 7: below 0.6 m/s).
pub const ASCENT_LIMIT_M_S: f64 = 0.6;
/// The pitch limit drawn on the page, degrees (MODEL.md section 7: below 15 deg).
pub const PITCH_LIMIT_DEG: f64 = 15.0;

/// One acknowledgement of alarms by the crew, as published on [`crate::keys::Keys::alarm_ack`]
/// and recorded by the gateway on [`crate::topics::ALARM_ACK`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AlarmAck {
    /// Who acknowledged (the name typed in the page).
    pub who: String,
    /// When, ns since the epoch (the dashboard's clock when the crew pressed the button).
    pub at_ns: u64,
    /// The alarms acknowledged, by [`Alarm::id`].
    pub alarms: Vec<String>,
    /// The dashboard it came from (its name, `watch@HOST` by default).
    pub from: String,
}

impl AlarmAck {
    /// `who` as given, checked: 1 to 64 characters, no control characters.
    pub fn check_who(who: &str) -> Result<&str, &'static str> {
        let who = who.trim();
        if who.is_empty() {
            Err("say who acknowledges (a name)")
        } else if who.chars().count() > 64 {
            Err("the name is longer than 64 characters")
        } else if who.chars().any(char::is_control) {
            Err("the name has control characters")
        } else {
            Ok(who)
        }
    }
}

/// The dashboard's own state beside the model: trends and acknowledgements.
#[derive(Debug, Clone, Default)]
pub struct Page {
    trends: BTreeMap<(u8, u8), Trend>,
    /// The last trend point's number (points are numbered from 1 across boards).
    seq: u64,
    /// Acknowledged alarm ids, with who and when.
    acked: BTreeMap<String, (String, u64)>,
    last_ack: Option<AlarmAck>,
}

#[derive(Debug, Clone, Default)]
struct Trend {
    /// The receive time of the telemetry last taken.
    taken_ns: u64,
    points: VecDeque<(u64, Point)>,
}

/// One trend point: `[t_ms, depth m, ascent speed m/s, pitch deg, target depth m]`, the time
/// in ms since the epoch (the receive time of the telemetry).
pub type Point = [f64; 5];

/// What the page draws, at one time.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// The time of the snapshot, ms since the epoch.
    pub now_ms: f64,
    /// The last trend point's number: the next update asks for points after it.
    pub seq: u64,
    /// Whether `trend` holds every point (a page's first snapshot), or only the new ones.
    pub full: bool,
    /// Every alarm, worst first.
    pub alarms: Vec<AlarmView>,
    /// How many of them nobody acknowledged (the page sounds while this is not 0).
    pub unacknowledged: usize,
    /// The last acknowledgement seen.
    pub last_ack: Option<AlarmAck>,
    /// The boards, by system and component id.
    pub boards: Vec<BoardView>,
    /// The gateways, by name.
    pub gateways: Vec<GatewayView>,
    /// The limits drawn.
    pub limits: Limits,
    /// Samples taken and rejected by the model.
    pub samples: u64,
    pub rejected: u64,
}

/// The limits the page draws.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Limits {
    pub ascent_speed_m_s: f64,
    pub pitch_deg: f64,
    pub trend_span_s: f64,
}

/// One alarm as the page shows it.
#[derive(Debug, Clone, Serialize)]
pub struct AlarmView {
    pub level: &'static str,
    pub source: String,
    pub what: String,
    pub id: String,
    /// Who acknowledged it, if anybody.
    pub acknowledged_by: Option<String>,
}

/// One board.
#[derive(Debug, Clone, Serialize)]
pub struct BoardView {
    /// `1/1`.
    pub id: String,
    /// Seconds since its last sample.
    pub age_s: f64,
    /// Its `HEARTBEAT` system status (`ACTIVE`, `CRITICAL`, ...), if one came.
    pub status: Option<String>,
    pub telemetry: Option<TelemetryView>,
    /// The last `STATUSTEXT`s, oldest first.
    pub texts: Vec<TextView>,
    /// Its trend points after the asked number (all of them in a full snapshot).
    pub trend: Vec<Point>,
}

/// The latest `SALVAGE_TELEMETRY`, in the page's units (NaN is `null`).
#[derive(Debug, Clone, Serialize)]
pub struct TelemetryView {
    pub depth_m: f64,
    pub target_depth_m: f64,
    /// Up positive.
    pub ascent_speed_m_s: f64,
    pub pitch_deg: f64,
    pub pitch_rate_deg_s: f64,
    pub gas_volume_m3: f64,
    pub fill_valve: f64,
    pub dump_valve: f64,
    /// `ASCEND`, `HOLD`, ...
    pub phase: String,
    pub alarms: Vec<String>,
    /// Seconds since it arrived.
    pub age_s: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct TextView {
    pub severity: String,
    pub text: String,
    pub repeats: u32,
    pub age_s: f64,
}

/// One gateway.
#[derive(Debug, Clone, Serialize)]
pub struct GatewayView {
    pub name: String,
    /// `up` (token there, status fresh), `stale` (status late), `down` (token gone), or
    /// `unknown` (a status without a token seen yet, nor its loss).
    pub state: &'static str,
    pub status_age_s: Option<f64>,
    pub uptime_s: Option<f64>,
    pub links: Vec<LinkView>,
    pub recorder: Option<RecorderView>,
}

#[derive(Debug, Clone, Serialize)]
pub struct LinkView {
    pub name: String,
    pub kind: String,
    /// `up`, `down`, `not open`; for a forwarding endpoint `connected` or `not connected`; the
    /// gateway's own `mavlink/in` subscriber is `internal`.
    pub state: &'static str,
    /// Whether the state is a fault (drawn as one).
    pub fault: bool,
    pub rate_hz: f64,
    pub frames: u64,
    /// Sequence losses over its sources.
    pub seq_lost: u64,
    pub bad_crc: u64,
    pub malformed: u64,
    /// Frames refused by signing.
    pub refused: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct RecorderView {
    pub writing: bool,
    pub file: Option<String>,
    pub file_bytes: u64,
    pub free_bytes: Option<u64>,
    pub queue_drops: u64,
    pub error: Option<String>,
}

fn age_s(now_ns: u64, at_ns: u64) -> f64 {
    now_ns.saturating_sub(at_ns) as f64 / 1e9
}

impl Page {
    /// An empty page state.
    pub fn new() -> Page {
        Page::default()
    }

    /// Takes what the model holds at `now_ns`: a trend point for each board whose telemetry is
    /// newer than its last point by [`TREND_STEP_NS`], points older than the span dropped, and
    /// acknowledgements of alarms that no longer hold forgotten.
    pub fn observe(&mut self, w: &Watch, now_ns: u64) {
        for (id, b) in &w.boards {
            let Some((at, t)) = &b.telemetry else {
                continue;
            };
            let trend = self.trends.entry(*id).or_default();
            let due = trend
                .points
                .back()
                .is_none_or(|(_, p)| *at >= (p[0] * 1e6) as u64 + TREND_STEP_NS);
            if *at > trend.taken_ns && due {
                trend.taken_ns = *at;
                self.seq += 1;
                trend.points.push_back((
                    self.seq,
                    [
                        (*at / 1_000_000) as f64,
                        t.depth,
                        t.ascent_speed(),
                        t.pitch.to_degrees(),
                        t.target_depth,
                    ],
                ));
            }
        }
        let oldest_ms = (now_ns.saturating_sub(TREND_SPAN_NS) / 1_000_000) as f64;
        for trend in self.trends.values_mut() {
            while trend.points.front().is_some_and(|(_, p)| p[0] < oldest_ms) {
                trend.points.pop_front();
            }
        }
        let holding: BTreeSet<String> = w.alarms(now_ns).into_iter().map(|a| a.id).collect();
        self.acked.retain(|id, _| holding.contains(id));
    }

    /// An acknowledgement (this dashboard's or another's, from Zenoh): each alarm it names is
    /// acknowledged while it holds.
    pub fn acknowledge(&mut self, ack: AlarmAck) {
        for id in &ack.alarms {
            self.acked.insert(id.clone(), (ack.who.clone(), ack.at_ns));
        }
        self.last_ack = Some(ack);
    }

    /// The alarms holding at `now_ns` that nobody acknowledged, by id (what the page's
    /// acknowledge button names).
    pub fn unacknowledged(&self, w: &Watch, now_ns: u64) -> Vec<String> {
        w.alarms(now_ns)
            .into_iter()
            .filter(|a| !self.acked.contains_key(&a.id))
            .map(|a| a.id)
            .collect()
    }

    /// The snapshot at `now_ns` with the trend points numbered after `since` (0: all of them,
    /// a full snapshot).
    pub fn snapshot(&self, w: &Watch, now_ns: u64, since: u64) -> Snapshot {
        let mut alarms: Vec<Alarm> = w.alarms(now_ns);
        // Stable: within a level the model's order (boards, then gateways, by name).
        alarms.sort_by_key(|a| std::cmp::Reverse(a.level));
        let alarms: Vec<AlarmView> = alarms
            .into_iter()
            .map(|a| AlarmView {
                level: a.level.name(),
                acknowledged_by: self.acked.get(&a.id).map(|(who, _)| who.clone()),
                source: a.source,
                what: a.what,
                id: a.id,
            })
            .collect();
        let unacknowledged = alarms
            .iter()
            .filter(|a| a.acknowledged_by.is_none())
            .count();
        let boards = w
            .boards
            .iter()
            .filter(|(_, b)| b.heartbeat.is_some() || b.telemetry.is_some())
            .map(|(&(sys, comp), b)| BoardView {
                id: format!("{sys}/{comp}"),
                age_s: age_s(now_ns, b.last_ns),
                status: b
                    .heartbeat
                    .as_ref()
                    .map(|(_, s)| short(s, "MAV_STATE_").to_owned()),
                telemetry: b.telemetry.as_ref().map(|(at, t)| TelemetryView {
                    depth_m: t.depth,
                    target_depth_m: t.target_depth,
                    ascent_speed_m_s: t.ascent_speed(),
                    pitch_deg: t.pitch.to_degrees(),
                    pitch_rate_deg_s: t.pitch_rate.to_degrees(),
                    gas_volume_m3: t.gas_volume,
                    fill_valve: t.fill_valve,
                    dump_valve: t.dump_valve,
                    phase: short(&t.phase, "SALVAGE_PHASE_").to_owned(),
                    alarms: t
                        .alarms
                        .iter()
                        .map(|a| short(a, "SALVAGE_ALARM_").to_owned())
                        .collect(),
                    age_s: age_s(now_ns, *at),
                }),
                texts: b
                    .texts
                    .iter()
                    .map(|x| TextView {
                        severity: short(&x.severity, "MAV_SEVERITY_").to_owned(),
                        text: x.text.clone(),
                        repeats: x.repeats,
                        age_s: age_s(now_ns, x.at_ns),
                    })
                    .collect(),
                trend: self
                    .trends
                    .get(&(sys, comp))
                    .map(|t| {
                        t.points
                            .iter()
                            .filter(|(n, _)| *n > since)
                            .map(|(_, p)| *p)
                            .collect()
                    })
                    .unwrap_or_default(),
            })
            .collect();
        let gateways = w
            .gateways
            .iter()
            .map(|(name, g)| {
                let status_age = g
                    .status
                    .as_ref()
                    .map(|_| now_ns.saturating_sub(g.status_ns));
                let state = match (g.alive, status_age) {
                    (Some(false), _) => "down",
                    (_, Some(age)) if age > status_stale_after(g.period_ns) => "stale",
                    (Some(true), _) => "up",
                    (None, _) => "unknown",
                };
                let s = g.status.as_ref();
                GatewayView {
                    name: name.clone(),
                    state,
                    status_age_s: status_age.map(|a| a as f64 / 1e9),
                    uptime_s: s.map(|s| s.uptime_s),
                    links: s
                        .map(|s| {
                            s.links
                                .iter()
                                .map(|(name, l)| {
                                    let (state, fault) = match LinkRole::of(&l.kind) {
                                        LinkRole::Forward if l.open => ("connected", false),
                                        LinkRole::Forward => ("not connected", true),
                                        LinkRole::Internal => ("internal", false),
                                        _ if l.up => ("up", false),
                                        _ if l.open => ("down", true),
                                        _ => ("not open", true),
                                    };
                                    LinkView {
                                        name: name.clone(),
                                        kind: l.kind.clone(),
                                        state,
                                        fault: fault && LinkRole::of(&l.kind) != LinkRole::Internal,
                                        rate_hz: l.rate_hz,
                                        frames: l.frames,
                                        seq_lost: l.sources.values().map(|s| s.seq_lost).sum(),
                                        bad_crc: l.bad_crc,
                                        malformed: l.malformed,
                                        refused: l.signing.as_ref().map_or(0, |g| {
                                            g.refused_unsigned
                                                + g.refused_bad_signature
                                                + g.refused_replayed
                                        }),
                                    }
                                })
                                .collect()
                        })
                        .unwrap_or_default(),
                    recorder: s.and_then(|s| s.recorder.as_ref()).map(|r| RecorderView {
                        writing: r.writing,
                        file: r.file.clone(),
                        file_bytes: r.file_bytes,
                        free_bytes: r.free_bytes,
                        queue_drops: r.queue_drops + r.unwritten,
                        error: r.error.clone(),
                    }),
                }
            })
            .collect();
        let (samples, rejected) = w.counts();
        Snapshot {
            now_ms: (now_ns / 1_000_000) as f64,
            seq: self.seq,
            full: since == 0,
            alarms,
            unacknowledged,
            last_ack: self.last_ack.clone(),
            boards,
            gateways,
            limits: Limits {
                ascent_speed_m_s: ASCENT_LIMIT_M_S,
                pitch_deg: PITCH_LIMIT_DEG,
                trend_span_s: TREND_SPAN_NS as f64 / 1e9,
            },
            samples,
            rejected,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{T0, telemetry_json};
    use super::*;
    use serde_json::Value;

    const MS: u64 = 1_000_000;

    fn status_json(up: bool) -> String {
        format!(
            r#"{{"uptime_s":12.0,"links":{{"radio":{{"kind":"mavlink_serial","open":true,
            "up":{up},"rate_hz":20.5,"frames":100,"sources":{{"1/1":{{"seq_lost":3}}}}}},
            "qgc":{{"kind":"mavlink_forward_udp","open":true,"up":false}}}},
            "recorder":{{"writing":true,"file":"a.mcap","file_bytes":1000}}}}"#
        )
    }

    fn json(s: &Snapshot) -> Value {
        serde_json::to_value(s).unwrap()
    }

    #[test]
    fn the_snapshot_shows_a_boards_values_in_the_pages_units() {
        let mut w = Watch::new("");
        w.sample("mavlink/out", telemetry_json("", "12.5").as_bytes(), T0)
            .unwrap();
        let mut p = Page::new();
        p.observe(&w, T0);
        let s = json(&p.snapshot(&w, T0 + 100 * MS, 0));
        let b = &s["boards"][0];
        assert_eq!(b["id"], "1/1");
        let t = &b["telemetry"];
        assert_eq!(t["depth_m"], 12.5);
        assert_eq!(t["target_depth_m"], 5.0);
        assert_eq!(t["ascent_speed_m_s"], 0.25);
        assert!((t["pitch_deg"].as_f64().unwrap() - 0.1f64.to_degrees()).abs() < 1e-9);
        assert_eq!(t["phase"], "ASCEND");
        assert_eq!(t["age_s"], 0.1);
        assert_eq!(s["limits"]["ascent_speed_m_s"], 0.6);
        assert_eq!(s["full"], true);
        assert_eq!(b["trend"][0][1], 12.5);
        assert_eq!(b["trend"][0][0], (T0 / MS) as f64);
    }

    #[test]
    fn nan_from_the_board_is_null() {
        let mut w = Watch::new("");
        w.sample("mavlink/out", telemetry_json("", "null").as_bytes(), T0)
            .unwrap();
        let s = json(&Page::new().snapshot(&w, T0, 0));
        assert!(s["boards"][0]["telemetry"]["depth_m"].is_null());
    }

    #[test]
    fn trends_keep_one_point_per_step_for_ten_minutes_and_updates_carry_only_new_points() {
        let mut w = Watch::new("");
        let mut p = Page::new();
        // 10 Hz telemetry for 11 minutes.
        let mut last = 0;
        for i in 0..6600u64 {
            let at = T0 + i * 100 * MS;
            w.sample(
                "mavlink/out",
                telemetry_json("", &format!("{}", i as f64 * 0.01)).as_bytes(),
                at,
            )
            .unwrap();
            p.observe(&w, at);
            last = at;
        }
        let s = p.snapshot(&w, last, 0);
        let trend = &s.boards[0].trend;
        assert_eq!(trend.len(), 1200, "one point per 0.5 s over 10 min");
        assert!(trend[0][0] >= ((last - TREND_SPAN_NS) / MS) as f64);
        assert!(trend.windows(2).all(|w| w[1][0] - w[0][0] >= 500.0));
        let seq = s.seq;
        // Nothing new: an update has no points; one step later it has one.
        assert!(p.snapshot(&w, last, seq).boards[0].trend.is_empty());
        let at = last + TREND_STEP_NS;
        w.sample("mavlink/out", telemetry_json("", "99").as_bytes(), at)
            .unwrap();
        p.observe(&w, at);
        let u = p.snapshot(&w, at, seq);
        assert!(!u.full);
        assert_eq!(u.boards[0].trend.len(), 1);
        assert_eq!(u.boards[0].trend[0][1], 99.0);
    }

    #[test]
    fn alarms_come_worst_first_and_an_acknowledgement_lasts_while_the_alarm_holds() {
        let mut w = Watch::new("");
        w.liveliness("gateway/gw/alive", false, T0).unwrap();
        w.sample(
            "mavlink/out",
            telemetry_json("SALVAGE_ALARM_ASCENT_FAST", "3").as_bytes(),
            T0,
        )
        .unwrap();
        w.sample("gateway/gw/status", status_json(false).as_bytes(), T0)
            .unwrap();
        let mut p = Page::new();
        p.observe(&w, T0);
        let s = p.snapshot(&w, T0, 0);
        let levels: Vec<&str> = s.alarms.iter().map(|a| a.level).collect();
        assert_eq!(levels, ["critical", "warning", "warning"], "{:?}", s.alarms);
        assert_eq!(s.alarms[0].id, "board 1/1: SALVAGE_ALARM_ASCENT_FAST");
        assert_eq!(s.unacknowledged, 3);
        let ids = p.unacknowledged(&w, T0);
        assert_eq!(ids.len(), 3);

        p.acknowledge(AlarmAck {
            who: "mate".into(),
            at_ns: T0,
            alarms: vec![ids[0].clone()],
            from: "watch@test".into(),
        });
        let s = p.snapshot(&w, T0, 0);
        assert_eq!(s.unacknowledged, 2);
        assert_eq!(s.alarms[0].acknowledged_by.as_deref(), Some("mate"));
        assert_eq!(s.last_ack.as_ref().unwrap().who, "mate");

        // The flag clears: the acknowledgement goes with it; the flag again is a new alarm.
        w.sample("mavlink/out", telemetry_json("", "3").as_bytes(), T0 + MS)
            .unwrap();
        p.observe(&w, T0 + MS);
        w.sample(
            "mavlink/out",
            telemetry_json("SALVAGE_ALARM_ASCENT_FAST", "3").as_bytes(),
            T0 + 2 * MS,
        )
        .unwrap();
        p.observe(&w, T0 + 2 * MS);
        assert_eq!(p.snapshot(&w, T0 + 2 * MS, 0).unacknowledged, 3);
    }

    #[test]
    fn gateways_and_links_show_their_state() {
        let mut w = Watch::new("");
        w.liveliness("gateway/gw/alive", true, T0).unwrap();
        w.sample("gateway/gw/status", status_json(true).as_bytes(), T0)
            .unwrap();
        let p = Page::new();
        let s = json(&p.snapshot(&w, T0, 0));
        let g = &s["gateways"][0];
        assert_eq!(g["state"], "up");
        let radio = g["links"]
            .as_array()
            .unwrap()
            .iter()
            .find(|l| l["name"] == "radio")
            .unwrap();
        assert_eq!(radio["state"], "up");
        assert_eq!(radio["seq_lost"], 3);
        assert_eq!(radio["rate_hz"], 20.5);
        let qgc = g["links"]
            .as_array()
            .unwrap()
            .iter()
            .find(|l| l["name"] == "qgc")
            .unwrap();
        assert_eq!(qgc["state"], "connected");
        assert_eq!(g["recorder"]["file"], "a.mcap");
        // Status late: stale; token gone: down.
        let s = json(&p.snapshot(&w, T0 + 10_000 * MS, 0));
        assert_eq!(s["gateways"][0]["state"], "stale");
        w.liveliness("gateway/gw/alive", false, T0 + 100 * MS)
            .unwrap();
        let s = json(&p.snapshot(&w, T0 + 200 * MS, 0));
        assert_eq!(s["gateways"][0]["state"], "down");
    }

    #[test]
    fn an_acknowledgement_says_who_and_refuses_other_fields() {
        assert_eq!(AlarmAck::check_who("  mate "), Ok("mate"));
        assert!(AlarmAck::check_who("").is_err());
        assert!(AlarmAck::check_who("a\u{7}b").is_err());
        assert!(AlarmAck::check_who(&"x".repeat(65)).is_err());
        let a = AlarmAck {
            who: "mate".into(),
            at_ns: 5,
            alarms: vec!["board 1/1: stale".into()],
            from: "watch@x".into(),
        };
        let text = serde_json::to_string(&a).unwrap();
        assert_eq!(serde_json::from_str::<AlarmAck>(&text).unwrap(), a);
        assert!(
            serde_json::from_str::<AlarmAck>(
                r#"{"who":"a","at_ns":1,"alarms":[],"from":"f","x":1}"#
            )
            .is_err()
        );
    }
}
