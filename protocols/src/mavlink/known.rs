//! The messages the scanner knows: every message of the salvage dialect and of `ardupilotmega`
//! (with everything both include), from a table `build.rs` derives from their XML definitions.

/// What the scanner needs to check a frame of a known message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KnownMessage {
    /// Message id.
    pub id: u32,
    /// The CRC_EXTRA byte (from the message's name and its original fields).
    pub crc_extra: u8,
    /// Payload length of the original (MAVLink 1) fields.
    pub base_len: u8,
    /// Payload length with the MAVLink 2 extension fields.
    pub max_len: u8,
    /// Message name as in the XML.
    pub name: &'static str,
}

include!(concat!(env!("OUT_DIR"), "/mavlink_known.rs"));

/// Index into [`KNOWN`] for ids below 256 (`u16::MAX`: unknown), the ids of most traffic.
static LOW: [u16; 256] = {
    let mut low = [u16::MAX; 256];
    let mut i = 0;
    while i < KNOWN.len() {
        if KNOWN[i].id < 256 {
            low[KNOWN[i].id as usize] = i as u16;
        }
        i += 1;
    }
    low
};

/// The known message with this id.
#[inline]
pub fn lookup(id: u32) -> Option<&'static KnownMessage> {
    if id < 256 {
        KNOWN.get(usize::from(LOW[id as usize]))
    } else {
        KNOWN
            .binary_search_by_key(&id, |m| m.id)
            .ok()
            .map(|i| &KNOWN[i])
    }
}

/// Every known message, sorted by id.
pub fn all() -> &'static [KnownMessage] {
    KNOWN
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_sorted_and_has_both_dialects() {
        assert!(KNOWN.windows(2).all(|w| w[0].id < w[1].id));
        assert_eq!(lookup(0).map(|m| m.name), Some("HEARTBEAT"));
        assert_eq!(lookup(30).map(|m| m.name), Some("ATTITUDE"));
        assert_eq!(lookup(178).map(|m| m.name), Some("AHRS2"));
        assert_eq!(
            lookup(crate::mavlink::SALVAGE_TELEMETRY_ID).map(|m| m.name),
            Some("SALVAGE_TELEMETRY")
        );
        assert_eq!(lookup(0xFF_FFFF), None);
        // HEARTBEAT's CRC_EXTRA is 50 in every dialect.
        assert_eq!(lookup(0).map(|m| m.crc_extra), Some(50));
    }
}
