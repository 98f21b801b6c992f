//! Every MCAP topic of a gateway recording, in one place: built and parsed. The gateway's live
//! recording and its field-log tools take them from here (through `gateway::topics`, which
//! re-exports this module), so a log converted from a `.tlog` or a candump file has the topics
//! of a live recording; the bench's post-mortem reads a gateway recording through the same
//! names. Pure functions of strings: nothing here depends on MAVLink or CAN.

/// Frames the link gates refused (JSON, the gateway's `outputs::refused_record`).
pub const MAVLINK_REFUSED: &str = "/mavlink/refused";

/// The gateway's periodic status (JSON, the gateway's `health::Status`).
pub const GATEWAY_STATUS: &str = "/gateway/status";

/// The crew's alarm acknowledgements as the gateway received them on Zenoh (JSON, the
/// gateway's `watch::AlarmAck`: who, when, which alarms).
pub const ALARM_ACK: &str = "/gateway/alarm_ack";

/// Raw MAVLink frames of input `link`.
pub fn mavlink_raw(link: &str) -> String {
    format!("/mavlink_raw/{link}")
}

/// Decoded MAVLink messages named `name` (mavlink2rest JSON).
pub fn mavlink(name: &str) -> String {
    format!("/mavlink/{name}")
}

const CAN_RAW: &str = "/can_raw/";

/// Raw frames of CAN bus `bus`.
pub fn can_raw(bus: &str) -> String {
    format!("{CAN_RAW}{bus}")
}

/// The bus of a raw CAN topic ([`can_raw`] inverted); `None` for another topic.
pub fn can_bus_of(topic: &str) -> Option<&str> {
    topic.strip_prefix(CAN_RAW)
}

/// Decoded signals of DBC message `name` (a key chunk) on `bus`.
pub fn can(bus: &str, name: &str) -> String {
    format!("/can/{bus}/{name}")
}

/// Raw sentences of NMEA input `link`.
pub fn nmea_raw(link: &str) -> String {
    format!("/nmea/{link}")
}

/// Decoded sentences `sentence` of `talker` (key chunks).
pub fn nmea(talker: &str, sentence: &str) -> String {
    format!("/nmea/{talker}/{sentence}")
}

/// What a recording's topic carries ([`parse`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TopicKind<'t> {
    /// [`mavlink_raw`]: raw MAVLink frames of a link.
    MavlinkRaw(&'t str),
    /// [`mavlink`]: decoded messages of one name.
    Mavlink(&'t str),
    /// [`MAVLINK_REFUSED`].
    MavlinkRefused,
    /// [`can_raw`]: raw frames of a bus.
    CanRaw(&'t str),
    /// [`can`]: decoded signals of one message of a bus.
    Can {
        /// The bus.
        bus: &'t str,
        /// The DBC message name.
        message: &'t str,
    },
    /// [`nmea_raw`]: raw sentences of an input.
    NmeaRaw(&'t str),
    /// [`nmea`]: decoded sentences.
    Nmea {
        /// The talker.
        talker: &'t str,
        /// The sentence type.
        sentence: &'t str,
    },
    /// [`GATEWAY_STATUS`].
    GatewayStatus,
    /// [`ALARM_ACK`].
    AlarmAck,
    /// A topic the gateway does not write (a bench recording's, another tool's).
    Other,
}

/// What `topic` carries: the inverse of this module's builders.
pub fn parse(topic: &str) -> TopicKind<'_> {
    if topic == MAVLINK_REFUSED {
        return TopicKind::MavlinkRefused;
    }
    if topic == GATEWAY_STATUS {
        return TopicKind::GatewayStatus;
    }
    if topic == ALARM_ACK {
        return TopicKind::AlarmAck;
    }
    let Some(rest) = topic.strip_prefix('/') else {
        return TopicKind::Other;
    };
    let parts: Vec<&str> = rest.split('/').collect();
    match parts.as_slice() {
        ["mavlink_raw", link] => TopicKind::MavlinkRaw(link),
        ["mavlink", name] => TopicKind::Mavlink(name),
        ["can_raw", bus] => TopicKind::CanRaw(bus),
        ["can", bus, message] => TopicKind::Can { bus, message },
        ["nmea", link] => TopicKind::NmeaRaw(link),
        ["nmea", talker, sentence] => TopicKind::Nmea { talker, sentence },
        _ => TopicKind::Other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recordings_topics() {
        assert_eq!(mavlink_raw("radio"), "/mavlink_raw/radio");
        assert_eq!(mavlink("HEARTBEAT"), "/mavlink/HEARTBEAT");
        assert_eq!(can("can0", "Depth"), "/can/can0/Depth");
        assert_eq!(nmea_raw("backup"), "/nmea/backup");
        assert_eq!(nmea("YX", "XDR"), "/nmea/YX/XDR");
        assert_eq!(can_bus_of(&can_raw("can0")), Some("can0"));
        assert_eq!(can_bus_of(&can("can0", "Depth")), None);
        assert_eq!(can_bus_of("/mavlink_raw/can0"), None);
    }

    #[test]
    fn parse_inverts_every_builder() {
        assert_eq!(parse(&mavlink_raw("radio")), TopicKind::MavlinkRaw("radio"));
        assert_eq!(parse(&mavlink("ATTITUDE")), TopicKind::Mavlink("ATTITUDE"));
        assert_eq!(parse(MAVLINK_REFUSED), TopicKind::MavlinkRefused);
        assert_eq!(parse(&can_raw("can0")), TopicKind::CanRaw("can0"));
        assert_eq!(
            parse(&can("can0", "Depth")),
            TopicKind::Can {
                bus: "can0",
                message: "Depth"
            }
        );
        assert_eq!(parse(&nmea_raw("backup")), TopicKind::NmeaRaw("backup"));
        assert_eq!(
            parse(&nmea("YX", "XDR")),
            TopicKind::Nmea {
                talker: "YX",
                sentence: "XDR"
            }
        );
        assert_eq!(parse(GATEWAY_STATUS), TopicKind::GatewayStatus);
        assert_eq!(parse(ALARM_ACK), TopicKind::AlarmAck);
        assert_eq!(parse("/truth/plant"), TopicKind::Other);
        assert_eq!(parse("/can/a/b/c"), TopicKind::Other);
        assert_eq!(parse("mavlink/x"), TopicKind::Other);
    }
}
