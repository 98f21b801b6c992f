//! Wire formats and message types shared by the plant simulator, the controller, the bench and
//! the gateway.
//!
//! The semantic messages that cross the plant/controller boundary are [`sensor`] readings and
//! [`valve`] commands, timed by the simulation clock [`time`]. Beside them are the byte-level
//! codecs of the links that carry them: [`can`] frames, [`slcan`], [`socketcand`], [`candump`]
//! log lines, [`nmea`] 0183, the CAN catalogue ([`catalog`], generated from
//! `can/salvage.dbc`, and [`dbc`] for any catalogue at run time) and [`mavlink`] (the salvage
//! dialect, a raw frame scanner, signing and `.tlog` files).
//!
//! The codecs are sans-IO: they turn bytes into values and values into bytes, and never touch a
//! socket, a file or a clock. Each `parse` is total (no panic on any input) and each streaming
//! decoder returns `None` for "incomplete", which is not an error.

mod ascii;
pub mod can;
pub mod candump;
pub mod catalog;
pub mod dbc;
pub mod mavlink;
pub mod nmea;
pub mod sensor;
pub mod slcan;
pub mod socketcand;
pub mod time;
pub mod valve;

/// What the code mavlink-bindgen generates names as `crate::utils` when serde is on (defaults of
/// extension fields).
#[cfg(feature = "serde")]
pub(crate) mod utils {
    pub(crate) use mavlink_core::utils::RustDefault;
}
