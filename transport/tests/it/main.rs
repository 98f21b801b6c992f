//! The transports' integration tests, one binary (`tests/it`): slcan over a pty and the virtual
//! CAN bus.

mod slcan_pty;
mod virtual_bus;
