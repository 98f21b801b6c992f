//! The telemetry gateway.
//!
//! Today: [`mcap_log`], the MCAP recording layer (JSON channels with generated JSON Schemas,
//! small chunks, metadata) that the bench uses for its run logs and that the gateway's own
//! recorder will use. The MAVLink, CAN and NMEA bridge to Zenoh is not built yet.

pub mod mcap_log;
