//! Wire formats and message types shared by the plant simulator, the controller, the bench and
//! the gateway.
//!
//! Today this crate holds the semantic messages that cross the plant/controller boundary
//! ([`sensor`] readings and [`valve`] commands) and the simulation clock ([`time`]). The byte-level
//! encodings of those messages (the CAN catalogue, slcan, NMEA 0183, MAVLink) are added beside
//! them; each encodes exactly these types, so the in-process loop and the loop over real
//! transports carry the same values.

pub mod sensor;
pub mod time;
pub mod valve;
