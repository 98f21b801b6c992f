//! Wire formats and message types shared by the plant simulator, the controller, the bench and
//! the gateway.
//!
//! The codecs are sans-IO: they turn bytes into values and values into bytes, and never touch a
//! socket, a file or a clock. Each `parse` is total (no panic on any input) and each streaming
//! decoder returns `None` for "incomplete", which is not an error.

mod ascii;
pub mod can;
pub mod candump;
pub mod nmea;
pub mod slcan;
pub mod socketcand;
