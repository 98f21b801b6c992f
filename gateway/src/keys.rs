//! Every Zenoh key expression the gateway uses, in one place (nothing else in the workspace
//! knows them). The MAVLink keys follow BlueOS' mavlink-server, so Cockpit and
//! blueos-recorder work unchanged when the prefix is empty.

/// The key builder, holding the configured prefix (empty, or ending in `/`).
#[derive(Debug, Clone)]
pub struct Keys {
    prefix: String,
}

/// Encoding of raw MAVLink frames (BlueOS' `mavlink_raw/out`).
pub const RAW_MAVLINK_ENCODING: &str = "application/octet-stream;mavlink";
/// Encoding of raw CAN frames: one candump-style line `ID#DATA`.
pub const RAW_CAN_ENCODING: &str = "text/plain;candump";
/// Encoding of raw NMEA sentences.
pub const RAW_NMEA_ENCODING: &str = "text/plain;nmea0183";

/// The chunk a replay's keys start with (after the prefix).
const REPLAY: &str = "replay/";

impl Keys {
    /// Keys under `prefix`.
    pub fn new(prefix: &str) -> Keys {
        Keys {
            prefix: prefix.to_owned(),
        }
    }

    /// The prefix (empty, or ending in `/`).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Every decoded MAVLink message, mavlink2rest JSON.
    pub fn mavlink_out(&self) -> String {
        format!("{}mavlink/out", self.prefix)
    }

    /// Messages to send to the board (BlueOS' way to send), mavlink2rest JSON.
    pub fn mavlink_in(&self) -> String {
        format!("{}mavlink/in", self.prefix)
    }

    /// One message type of one component.
    pub fn mavlink_message(&self, sysid: u8, compid: u8, name: &str) -> String {
        format!("{}mavlink/{sysid}/{compid}/{name}", self.prefix)
    }

    /// Every raw frame, as received.
    pub fn mavlink_raw_out(&self) -> String {
        format!("{}mavlink_raw/out", self.prefix)
    }

    /// Decoded signals of one CAN message.
    pub fn can_message(&self, bus: &str, name: &str) -> String {
        format!("{}can/{bus}/{name}", self.prefix)
    }

    /// Decoded signals of every CAN message of every bus (for `watch`).
    pub fn can_message_any(&self) -> String {
        format!("{}can/*/*", self.prefix)
    }

    /// Raw frames of a CAN bus.
    pub fn can_raw(&self, bus: &str) -> String {
        format!("{}can_raw/{bus}", self.prefix)
    }

    /// One NMEA sentence type of one talker.
    pub fn nmea(&self, talker: &str, sentence: &str) -> String {
        format!("{}nmea/{talker}/{sentence}", self.prefix)
    }

    /// Raw NMEA sentences of one input.
    pub fn nmea_raw(&self, link: &str) -> String {
        format!("{}nmea_raw/{link}", self.prefix)
    }

    /// The gateway's liveliness token.
    pub fn alive(&self, gateway: &str) -> String {
        format!("{}gateway/{gateway}/alive", self.prefix)
    }

    /// Every gateway's liveliness token (for `watch`).
    pub fn alive_any(&self) -> String {
        format!("{}gateway/*/alive", self.prefix)
    }

    /// The gateway's periodic status.
    pub fn status(&self, gateway: &str) -> String {
        format!("{}gateway/{gateway}/status", self.prefix)
    }

    /// Every gateway's status.
    pub fn status_any(&self) -> String {
        format!("{}gateway/*/status", self.prefix)
    }

    /// The queryable of one salvage command (`start`, `set_target_depth`, `hold`, `abort`).
    pub fn command(&self, name: &str) -> String {
        format!("{}salvage/command/{name}", self.prefix)
    }

    /// The crew's alarm acknowledgements (`gateway watch --http`): who acknowledged which
    /// alarms when, JSON; every gateway records them, every dashboard takes them.
    pub fn alarm_ack(&self) -> String {
        format!("{}salvage/alarm_ack", self.prefix)
    }

    /// A recording's topic the gateway does not write itself (a bench recording's `/hil/phase`,
    /// another tool's), replayed under the prefix as it is named: `/hil/phase` is `hil/phase`.
    pub fn recorded(&self, topic: &str) -> String {
        format!("{}{}", self.prefix, topic.trim_start_matches('/'))
    }

    /// The replay prefix: a replay's data keys are the live ones under it, so a replay is never
    /// taken for a live vessel.
    pub fn replayed(&self) -> Keys {
        Keys::new(&format!("{}{REPLAY}", self.prefix))
    }

    /// The periodic status of replay `name` (position, rate, state).
    pub fn replay_status(&self, name: &str) -> String {
        format!("{}{REPLAY}{name}/status", self.prefix)
    }

    /// The liveliness token of replay `name`.
    pub fn replay_alive(&self, name: &str) -> String {
        format!("{}{REPLAY}{name}/alive", self.prefix)
    }

    /// The queryable of one control of replay `name` (`play`, `pause`, `seek`, `rate`, `step`).
    pub fn replay_control(&self, name: &str, control: &str) -> String {
        format!("{}{REPLAY}{name}/{control}", self.prefix)
    }

    /// Everything the gateway publishes below the prefix.
    pub fn everything(&self) -> String {
        format!("{}**", self.prefix)
    }

    /// What a key built by these keys names (the inverse of the builders `watch` subscribes
    /// with); `None` for a key outside the prefix or of another kind.
    pub fn parse<'k>(&self, key: &'k str) -> Option<KeyKind<'k>> {
        let rest = key.strip_prefix(self.prefix.as_str())?;
        let parts: Vec<&str> = rest.split('/').collect();
        match parts.as_slice() {
            ["mavlink", "out"] => Some(KeyKind::MavlinkOut),
            ["gateway", name, "status"] => Some(KeyKind::Status(name)),
            ["gateway", name, "alive"] => Some(KeyKind::Alive(name)),
            ["can", bus, message] => Some(KeyKind::CanMessage { bus, message }),
            ["salvage", "alarm_ack"] => Some(KeyKind::AlarmAck),
            _ => None,
        }
    }
}

/// The kinds of key [`Keys::parse`] recognises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyKind<'k> {
    /// `mavlink/out`.
    MavlinkOut,
    /// `gateway/<name>/status`.
    Status(&'k str),
    /// `gateway/<name>/alive`.
    Alive(&'k str),
    /// `can/<bus>/<message>`.
    CanMessage {
        /// The bus (input name).
        bus: &'k str,
        /// The DBC message name (as a key chunk).
        message: &'k str,
    },
    /// `salvage/alarm_ack`.
    AlarmAck,
}

/// A string safe as one key chunk (NMEA talkers/sentences, DBC names): anything outside
/// `[A-Za-z0-9_-]` becomes `_`.
pub fn chunk(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blueos_keys_with_and_without_prefix() {
        let k = Keys::new("");
        assert_eq!(k.mavlink_out(), "mavlink/out");
        assert_eq!(k.mavlink_raw_out(), "mavlink_raw/out");
        assert_eq!(
            k.mavlink_message(1, 1, "HEARTBEAT"),
            "mavlink/1/1/HEARTBEAT"
        );
        let k = Keys::new("boat/");
        assert_eq!(k.can_message("can0", "Depth"), "boat/can/can0/Depth");
        assert_eq!(chunk("a/b*c"), "a_b_c");
    }

    #[test]
    fn a_replay_is_under_its_own_prefix() {
        let k = Keys::new("boat/");
        let r = k.replayed();
        assert_eq!(r.mavlink_out(), "boat/replay/mavlink/out");
        assert_eq!(r.recorded("/hil/phase"), "boat/replay/hil/phase");
        assert_eq!(k.replay_status("trial"), "boat/replay/trial/status");
        assert_eq!(k.replay_alive("trial"), "boat/replay/trial/alive");
        assert_eq!(k.replay_control("trial", "seek"), "boat/replay/trial/seek");
        // A live watch of the same prefix parses none of the replay's keys as live ones.
        assert_eq!(k.parse(&r.mavlink_out()), None);
        assert_eq!(k.parse(&r.status("gw1")), None);
    }

    #[test]
    fn parse_inverts_the_builders_under_the_prefix() {
        for prefix in ["", "boat/"] {
            let k = Keys::new(prefix);
            assert_eq!(k.parse(&k.mavlink_out()), Some(KeyKind::MavlinkOut));
            assert_eq!(k.parse(&k.status("gw1")), Some(KeyKind::Status("gw1")));
            assert_eq!(k.parse(&k.alive("gw1")), Some(KeyKind::Alive("gw1")));
            assert_eq!(
                k.parse(&k.can_message("can0", "HullPressure")),
                Some(KeyKind::CanMessage {
                    bus: "can0",
                    message: "HullPressure"
                })
            );
            assert_eq!(k.parse(&k.alarm_ack()), Some(KeyKind::AlarmAck));
            assert_eq!(k.parse(&k.command("start")), None);
            assert_eq!(k.parse(&k.mavlink_message(1, 1, "HEARTBEAT")), None);
            assert_eq!(k.parse(&k.mavlink_raw_out()), None);
        }
        assert_eq!(Keys::new("boat/").parse("mavlink/out"), None);
        assert_eq!(Keys::new("").parse("boat/mavlink/out"), None);
    }
}
