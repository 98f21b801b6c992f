//! The telemetry gateway.
