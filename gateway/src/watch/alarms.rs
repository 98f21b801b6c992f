//! The alarms of `gateway watch`, sans-IO: what holds at a given time in the [`Watch`]'s model
//! (stale components, lost heartbeats, critical boards, the boards' `SALVAGE_ALARM` flags,
//! gateways gone or stale, links down, recorder errors, the gateways' own alarms). Depends on
//! the model only.

use super::model::Watch;

/// A component whose last sample is older than this is stale (an alarm).
pub const STALE_AFTER_NS: u64 = 2_000_000_000;
/// A heartbeat older than this (three missed 1 Hz beats) is lost (an alarm).
pub const HEARTBEAT_LOST_NS: u64 = 3_000_000_000;
/// A gateway status is stale when older than this or than three of its observed periods,
/// whichever is longer.
pub const STATUS_STALE_MIN_NS: u64 = 3_000_000_000;

/// How bad an alarm is; ordered, the worst greatest (a banner shows the worst first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    /// The crew should look when they can: a gateway's status late, a forwarding endpoint not
    /// connected, a recorder error, a gateway's own alarm.
    Advisory,
    /// What the crew sees of a board is in doubt: a board stale or its heartbeat lost, a
    /// gateway gone, an input link down.
    Warning,
    /// The lift itself: a board's `SALVAGE_ALARM` flag, a board in `CRITICAL` or `EMERGENCY`.
    Critical,
}

impl Level {
    /// The level's word, as the page and the table show it.
    pub fn name(self) -> &'static str {
        match self {
            Level::Advisory => "advisory",
            Level::Warning => "warning",
            Level::Critical => "critical",
        }
    }
}

/// One alarm: where, what, how bad, and what it is while it lasts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Alarm {
    /// `board 1/1`, `gateway surface`.
    pub source: String,
    /// What is wrong.
    pub what: String,
    /// How bad.
    pub level: Level,
    /// The alarm's identity while it holds, without the figures that change as it lasts
    /// (`board 1/1: stale`, `board 1/1: SALVAGE_ALARM_ASCENT_FAST`): what an acknowledgement
    /// names.
    pub id: String,
}

impl Watch {
    /// Every alarm holding at `now_ns`, boards first, then gateways, each in name order.
    pub fn alarms(&self, now_ns: u64) -> Vec<Alarm> {
        let mut out = Vec::new();
        for (&(sys, comp), b) in &self.boards {
            let source = format!("board {sys}/{comp}");
            let mut push = |level: Level, id: &str, what: String| {
                out.push(Alarm {
                    id: format!("{source}: {id}"),
                    source: source.clone(),
                    what,
                    level,
                })
            };
            let age = now_ns.saturating_sub(b.last_ns);
            if age > STALE_AFTER_NS {
                push(
                    Level::Warning,
                    "stale",
                    format!("stale: no sample for {}", seconds(age)),
                );
            }
            if let Some((at, state)) = &b.heartbeat {
                let age = now_ns.saturating_sub(*at);
                if age > HEARTBEAT_LOST_NS {
                    push(
                        Level::Warning,
                        "heartbeat lost",
                        format!("heartbeat lost {} ago", seconds(age)),
                    );
                }
                if state == "MAV_STATE_CRITICAL" || state == "MAV_STATE_EMERGENCY" {
                    let what = format!("system status {}", short(state, "MAV_STATE_"));
                    push(Level::Critical, &what, what.clone());
                }
            }
            if let Some((_, t)) = &b.telemetry {
                for a in &t.alarms {
                    push(Level::Critical, a, a.clone());
                }
            }
        }
        for (name, g) in &self.gateways {
            let source = format!("gateway {name}");
            let mut push = |level: Level, id: &str, what: String| {
                out.push(Alarm {
                    id: format!("{source}: {id}"),
                    source: source.clone(),
                    what,
                    level,
                })
            };
            if g.alive == Some(false) {
                push(
                    Level::Warning,
                    "gone",
                    "gone (liveliness token lost)".into(),
                );
            }
            let Some(s) = &g.status else {
                continue;
            };
            let age = now_ns.saturating_sub(g.status_ns);
            if age > status_stale_after(g.period_ns) {
                push(
                    Level::Advisory,
                    "status stale",
                    format!("status stale: none for {}", seconds(age)),
                );
            }
            for (link, l) in &s.links {
                match LinkRole::of(&l.kind) {
                    LinkRole::Input if !l.up => push(
                        Level::Warning,
                        &format!("link {link} down"),
                        format!(
                            "link {link} down{}",
                            if l.open { "" } else { " (not open)" }
                        ),
                    ),
                    LinkRole::Forward if !l.open => push(
                        Level::Advisory,
                        &format!("forward {link}"),
                        format!("forward endpoint {link} not connected"),
                    ),
                    _ => {}
                }
            }
            if let Some(r) = &s.recorder
                && let Some(e) = &r.error
            {
                push(Level::Advisory, "recorder", format!("recorder: {e}"));
            }
            for a in &s.alarms {
                push(Level::Advisory, a, a.clone());
            }
        }
        out
    }
}

/// What a link of the status is, by its `kind`: an input (down is an alarm), a forwarding
/// endpoint (not connected is an alarm; no traffic back from it is not), or the gateway's
/// own `mavlink/in` subscriber (never an alarm).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum LinkRole {
    Input,
    Forward,
    Internal,
}

impl LinkRole {
    pub(super) fn of(kind: &str) -> LinkRole {
        if kind.starts_with("mavlink_forward") {
            LinkRole::Forward
        } else if kind == "zenoh" {
            LinkRole::Internal
        } else {
            LinkRole::Input
        }
    }
}

/// How old a gateway's status may be before it is stale.
pub(super) fn status_stale_after(period_ns: Option<u64>) -> u64 {
    period_ns
        .map_or(0, |p| p.saturating_mul(3))
        .max(STATUS_STALE_MIN_NS)
}

/// `name` without `prefix` (`MAV_STATE_CRITICAL` as `CRITICAL`).
pub(super) fn short<'a>(name: &'a str, prefix: &str) -> &'a str {
    name.strip_prefix(prefix).unwrap_or(name)
}

/// An age in seconds, one decimal.
pub(super) fn seconds(ns: u64) -> String {
    format!("{:.1} s", ns as f64 / 1e9)
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{T0, telemetry_json};
    use super::*;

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
        assert_eq!(a[0].level, Level::Critical);
        assert_eq!(a[0].id, "board 1/1: SALVAGE_ALARM_ASCENT_FAST");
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
        // The identity stays while the age in the text grows.
        assert_eq!(w.alarms(T0 + 2 * STALE_AFTER_NS)[0].id, a[0].id);
        assert_eq!(a[0].level, Level::Warning);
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
}
