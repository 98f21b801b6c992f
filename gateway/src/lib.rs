//! The telemetry gateway: the controller board's MAVLink, CAN and NMEA traffic to Zenoh and MCAP.
//!
//! The MCAP layer it records with is the `logbook` crate, shared with the bench.

pub mod command;
pub mod route;
pub mod signing;
