//! What a controller decided: [`ControllerEvent`], with the one home of its name (the
//! `[expect]` keys and the serde tag), its sentence for the log, and the text a board announces
//! it with on its telemetry line and the surface reads back.

use protocols::sensor::SensorId;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// How breakout was detected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, JsonSchema, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Detector {
    /// Upward heave acceleration beyond the threshold for consecutive IMU samples.
    HeaveAcceleration,
    /// Depth risen above the resting depth.
    DepthRise,
}

/// Something the controller decided, for the log and the report.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum ControllerEvent {
    /// Breakout seen in the sensor readings.
    BreakoutDetected {
        /// Which detector fired.
        by: Detector,
        /// Estimated depth then, m.
        depth: f64,
    },
    /// The depth reference reached the target: holding.
    HoldStarted {
        /// Target depth, m.
        depth: f64,
    },
    /// The design was recomputed for a new depth.
    Redesign {
        /// Depth of the new operating point, m.
        depth: f64,
    },
    /// A design failed; the previous one stays in use.
    DesignFailed {
        /// Depth of the failed operating point, m.
        depth: f64,
    },
    /// The primary (CAN) sensor of a kind went stale and the serial backup took over
    /// (`to_backup`), or the primary came back.
    SensorFallback {
        /// The primary sensor concerned.
        sensor: SensorId,
        /// True when switching to the backup, false when back on the primary.
        to_backup: bool,
    },
    /// The target depth changed on a request (a surface command).
    TargetChanged {
        /// New target depth, m.
        depth: f64,
    },
}

/// How loud an announcement is (a board maps it to `MAV_SEVERITY`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// Worth knowing.
    Info,
    /// A step of the lift.
    Notice,
    /// Something the crew should look at.
    Warning,
}

/// A controller event as the board announces it to the surface.
#[derive(Debug, Clone, PartialEq)]
pub struct Announcement {
    /// How loud.
    pub severity: Severity,
    /// The text (ASCII, at most 50 bytes: one `STATUSTEXT`).
    pub text: String,
}

impl ControllerEvent {
    /// Every event's name, in declaration order (the serde tags; what `[expect]
    /// controller_events` and `board_events` may give).
    pub const NAMES: [&str; 6] = [
        "breakout_detected",
        "hold_started",
        "redesign",
        "design_failed",
        "sensor_fallback",
        "target_changed",
    ];

    /// The event's name, one of [`ControllerEvent::NAMES`].
    pub fn name(&self) -> &'static str {
        Self::NAMES[match self {
            ControllerEvent::BreakoutDetected { .. } => 0,
            ControllerEvent::HoldStarted { .. } => 1,
            ControllerEvent::Redesign { .. } => 2,
            ControllerEvent::DesignFailed { .. } => 3,
            ControllerEvent::SensorFallback { .. } => 4,
            ControllerEvent::TargetChanged { .. } => 5,
        }]
    }

    /// A log level (Foxglove's: 1 debug .. 5 fatal) and a sentence, for the log and reports.
    pub fn describe(&self) -> (u8, String) {
        match *self {
            ControllerEvent::BreakoutDetected { by, depth } => {
                (2, format!("breakout detected by {by:?} at {depth:.2} m"))
            }
            ControllerEvent::HoldStarted { depth } => (2, format!("holding {depth:.2} m")),
            ControllerEvent::Redesign { depth } => {
                (1, format!("design recomputed at {depth:.2} m"))
            }
            ControllerEvent::DesignFailed { depth } => (
                3,
                format!("design failed at {depth:.2} m; keeping the last"),
            ),
            ControllerEvent::SensorFallback { sensor, to_backup } => (
                3,
                if to_backup {
                    format!("{} stale: using the serial backup", sensor.name())
                } else {
                    format!("{} back: primary in use", sensor.name())
                },
            ),
            ControllerEvent::TargetChanged { depth } => {
                (2, format!("target depth now {depth:.2} m"))
            }
        }
    }

    /// What a board tells the surface of this event; `None` for the events the surface does not
    /// hear of (redesigns, every quarter metre).
    pub fn announcement(&self) -> Option<Announcement> {
        use Severity::*;
        let (severity, text) = match *self {
            ControllerEvent::BreakoutDetected { by, depth } => {
                (Notice, format!("breakout at {depth:.2} m ({by:?})"))
            }
            ControllerEvent::HoldStarted { depth } => {
                (Notice, format!("target reached: holding {depth:.2} m"))
            }
            ControllerEvent::DesignFailed { depth } => {
                (Warning, format!("alarm: design failed at {depth:.2} m"))
            }
            ControllerEvent::SensorFallback {
                sensor,
                to_backup: true,
            } => (Warning, format!("{} stale: serial backup", sensor.name())),
            ControllerEvent::SensorFallback {
                sensor,
                to_backup: false,
            } => (Info, format!("{} back on CAN", sensor.name())),
            ControllerEvent::TargetChanged { depth } => {
                (Info, format!("target depth {depth:.2} m"))
            }
            ControllerEvent::Redesign { .. } => return None,
        };
        Some(Announcement { severity, text })
    }

    /// The name of the event an [`announcement`](ControllerEvent::announcement)'s text
    /// announces; `None` for a board's other texts.
    pub fn announced(text: &str) -> Option<&'static str> {
        let i = if text.starts_with("breakout at ") {
            0
        } else if text.starts_with("target reached: holding ") {
            1
        } else if text.starts_with("alarm: design failed at ") {
            3
        } else if text.ends_with(" stale: serial backup") || text.ends_with(" back on CAN") {
            4
        } else if text.starts_with("target depth ") {
            5
        } else {
            return None;
        };
        Some(Self::NAMES[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_of_each() -> [ControllerEvent; 7] {
        [
            ControllerEvent::BreakoutDetected {
                by: Detector::DepthRise,
                depth: 29.5,
            },
            ControllerEvent::HoldStarted { depth: 5.0 },
            ControllerEvent::Redesign { depth: 1.0 },
            ControllerEvent::DesignFailed { depth: 3.0 },
            ControllerEvent::SensorFallback {
                sensor: SensorId::Attitude,
                to_backup: false,
            },
            ControllerEvent::SensorFallback {
                sensor: SensorId::HullPressure,
                to_backup: true,
            },
            ControllerEvent::TargetChanged { depth: 7.0 },
        ]
    }

    #[test]
    fn each_name_is_the_serde_tag_and_every_name_is_used() {
        let mut seen = Vec::new();
        for e in one_of_each() {
            let v = serde_json::to_value(e).unwrap();
            assert_eq!(v["event"], e.name(), "{e:?}");
            if !seen.contains(&e.name()) {
                seen.push(e.name());
            }
        }
        assert_eq!(seen, ControllerEvent::NAMES);
    }

    #[test]
    fn every_announcement_is_read_back_as_its_event_and_fits_one_statustext() {
        for e in one_of_each() {
            let Some(a) = e.announcement() else {
                assert_eq!(e.name(), "redesign");
                continue;
            };
            assert!(a.text.is_ascii() && a.text.len() <= 50, "{:?}", a.text);
            assert_eq!(ControllerEvent::announced(&a.text), Some(e.name()), "{a:?}");
        }
        assert_eq!(ControllerEvent::announced("lift started"), None);
    }
}
