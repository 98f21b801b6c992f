//! What the plant and its devices report as discrete events, with their names and wording: the
//! plant's physics ([`EventKind`], [`Event`]) and the CAN device's fail-safe ([`DeviceEventKind`],
//! [`DeviceEvent`]).
//!
//! Each kind's `NAMES` are its serde tags in declaration order (what `[expect]` may list),
//! `name` the tag of one event and `describe` its log level and sentence.
//!
//! A leaf: it imports nothing else of this crate.

use protocols::time::SimTime;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A discrete event of the plant.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    /// The vessel left the seabed; `lift_ratio` is B_a / G at that instant.
    Breakout {
        /// Gas lift over submerged weight at release.
        lift_ratio: f64,
        /// Whether suction still held it (the first release) or it rested freely.
        suction: bool,
    },
    /// The vessel came down on the seabed again and settled.
    Landed {
        /// Heave speed at touchdown, m/s.
        speed: f64,
    },
    /// The relief valves began to spill.
    ReliefOpened,
    /// The relief valves closed.
    ReliefClosed,
    /// The gas supply is spent; the fill line gives nothing more.
    SupplyExhausted,
    /// The vessel reached the surface: the bags purge and it sinks back. The run has failed.
    Breached,
}

impl EventKind {
    /// Every kind's name, the snake_case tag it has in JSON, in declaration order.
    pub const NAMES: &'static [&'static str] = &[
        "breakout",
        "landed",
        "relief_opened",
        "relief_closed",
        "supply_exhausted",
        "breached",
    ];

    /// The event's name, its tag in JSON (one of [`EventKind::NAMES`]).
    pub const fn name(&self) -> &'static str {
        match self {
            EventKind::Breakout { .. } => "breakout",
            EventKind::Landed { .. } => "landed",
            EventKind::ReliefOpened => "relief_opened",
            EventKind::ReliefClosed => "relief_closed",
            EventKind::SupplyExhausted => "supply_exhausted",
            EventKind::Breached => "breached",
        }
    }

    /// The event as a log level (Foxglove's: 1 debug .. 5 fatal) and a sentence.
    pub fn describe(&self) -> (u8, String) {
        match *self {
            EventKind::Breakout {
                lift_ratio,
                suction,
            } => (
                2,
                format!(
                    "breakout: lift {lift_ratio:.3} G{}",
                    if suction {
                        ""
                    } else {
                        " (resting, no suction)"
                    }
                ),
            ),
            EventKind::Landed { speed } => (3, format!("landed on the seabed at {speed:.3} m/s")),
            EventKind::ReliefOpened => (2, "relief valves open".into()),
            EventKind::ReliefClosed => (2, "relief valves closed".into()),
            EventKind::SupplyExhausted => (4, "gas supply exhausted".into()),
            EventKind::Breached => (5, "breached the surface: bags purging".into()),
        }
    }
}

/// An event with the time it happened.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
pub struct Event {
    /// When.
    pub time: SimTime,
    /// What.
    #[serde(flatten)]
    pub kind: EventKind,
}

/// Something the device (not the physics) did.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum DeviceEventKind {
    /// No valve command for 500 ms: both valves closed.
    FailSafeEngaged {
        /// When the last command arrived (plant time), if one ever did.
        last_command: Option<SimTime>,
    },
    /// A command arrived again: the valves follow it.
    FailSafeCleared,
}

impl DeviceEventKind {
    /// Every kind's name, the snake_case tag it has in JSON, in declaration order.
    pub const NAMES: &'static [&'static str] = &["fail_safe_engaged", "fail_safe_cleared"];

    /// The event's name, its tag in JSON (one of [`DeviceEventKind::NAMES`]).
    pub const fn name(&self) -> &'static str {
        match self {
            DeviceEventKind::FailSafeEngaged { .. } => "fail_safe_engaged",
            DeviceEventKind::FailSafeCleared => "fail_safe_cleared",
        }
    }

    /// The event as a log level (Foxglove's: 1 debug .. 5 fatal) and a sentence.
    pub fn describe(&self) -> (u8, String) {
        match self {
            DeviceEventKind::FailSafeEngaged { .. } => (
                4,
                "fail-safe: no valve command for 500 ms, both valves closed".into(),
            ),
            DeviceEventKind::FailSafeCleared => {
                (4, "fail-safe cleared: valve commands again".into())
            }
        }
    }
}

/// A device event with its plant time.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
pub struct DeviceEvent {
    /// When.
    pub time: SimTime,
    /// What.
    #[serde(flatten)]
    pub kind: DeviceEventKind,
}

/// The first of an `[expect]` list of event `names` that is not one of `known` (a kind's
/// `NAMES`): its index in the list and the reason the scenario file is refused. The one
/// wording of that refusal, for this crate's kinds and for the kinds of crates above it (the
/// bench's controller events).
pub fn unknown_name(names: &[String], known: &[&str]) -> Option<(usize, String)> {
    let (i, n) = names
        .iter()
        .enumerate()
        .find(|(_, n)| !known.contains(&n.as_str()))?;
    Some((
        i,
        format!("unknown event {n:?} (one of: {})", known.join(", ")),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_unknown_name_is_refused_with_the_known_ones() {
        let names = |n: &[&str]| n.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let known = DeviceEventKind::NAMES;
        assert_eq!(unknown_name(&names(&["fail_safe_cleared"]), known), None);
        assert_eq!(unknown_name(&[], known), None);
        assert_eq!(
            unknown_name(&names(&["fail_safe_cleared", "failsafe", "x"]), known),
            Some((
                1,
                "unknown event \"failsafe\" (one of: fail_safe_engaged, fail_safe_cleared)".into()
            ))
        );
    }

    /// One event of every kind, in declaration order; the match fails to compile when a kind
    /// is added without a line here.
    fn every_plant_event() -> Vec<EventKind> {
        let all = vec![
            EventKind::Breakout {
                lift_ratio: 1.3,
                suction: true,
            },
            EventKind::Landed { speed: 0.2 },
            EventKind::ReliefOpened,
            EventKind::ReliefClosed,
            EventKind::SupplyExhausted,
            EventKind::Breached,
        ];
        for (i, k) in all.iter().enumerate() {
            let at = match k {
                EventKind::Breakout { .. } => 0,
                EventKind::Landed { .. } => 1,
                EventKind::ReliefOpened => 2,
                EventKind::ReliefClosed => 3,
                EventKind::SupplyExhausted => 4,
                EventKind::Breached => 5,
            };
            assert_eq!(at, i);
        }
        all
    }

    fn every_device_event() -> Vec<DeviceEventKind> {
        let all = vec![
            DeviceEventKind::FailSafeEngaged { last_command: None },
            DeviceEventKind::FailSafeCleared,
        ];
        for (i, k) in all.iter().enumerate() {
            let at = match k {
                DeviceEventKind::FailSafeEngaged { .. } => 0,
                DeviceEventKind::FailSafeCleared => 1,
            };
            assert_eq!(at, i);
        }
        all
    }

    fn tag(v: impl Serialize) -> String {
        let json = serde_json::to_value(v).unwrap();
        json["event"].as_str().unwrap().to_owned()
    }

    #[test]
    fn plant_event_names_are_the_serde_tags_in_order() {
        let all = every_plant_event();
        for k in &all {
            assert_eq!(k.name(), tag(k));
        }
        let names: Vec<_> = all.iter().map(EventKind::name).collect();
        assert_eq!(names, EventKind::NAMES);
    }

    #[test]
    fn device_event_names_are_the_serde_tags_in_order() {
        let all = every_device_event();
        for k in &all {
            assert_eq!(k.name(), tag(k));
        }
        let names: Vec<_> = all.iter().map(DeviceEventKind::name).collect();
        assert_eq!(names, DeviceEventKind::NAMES);
    }

    #[test]
    fn descriptions_have_their_levels_and_words() {
        let plant: Vec<_> = every_plant_event()
            .iter()
            .map(EventKind::describe)
            .collect();
        assert_eq!(
            plant,
            [
                (2, "breakout: lift 1.300 G".to_owned()),
                (3, "landed on the seabed at 0.200 m/s".to_owned()),
                (2, "relief valves open".to_owned()),
                (2, "relief valves closed".to_owned()),
                (4, "gas supply exhausted".to_owned()),
                (5, "breached the surface: bags purging".to_owned()),
            ]
        );
        let resting = EventKind::Breakout {
            lift_ratio: 1.0,
            suction: false,
        };
        assert_eq!(
            resting.describe().1,
            "breakout: lift 1.000 G (resting, no suction)"
        );
        let device: Vec<_> = every_device_event()
            .iter()
            .map(DeviceEventKind::describe)
            .collect();
        assert_eq!(
            device,
            [
                (
                    4,
                    "fail-safe: no valve command for 500 ms, both valves closed".to_owned()
                ),
                (4, "fail-safe cleared: valve commands again".to_owned()),
            ]
        );
    }
}
