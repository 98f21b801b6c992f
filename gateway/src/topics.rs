//! Every MCAP topic of a gateway recording, in one place (as [`keys`](crate::keys) is for the
//! Zenoh keys): the live recording (`input`, `outputs`, `run`) and the field-log tools (`logs`)
//! take them from here, so a log converted from a `.tlog` or a candump file has the topics of a
//! live recording and every command reads both alike.

/// Frames the link gates refused (JSON, see `outputs::refused_record`).
pub const MAVLINK_REFUSED: &str = "/mavlink/refused";

/// The gateway's periodic status (JSON, `health::Status`).
pub const GATEWAY_STATUS: &str = "/gateway/status";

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
}
