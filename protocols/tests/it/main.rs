//! The codecs' integration tests, one binary (`tests/it`): the DBC, MAVLink framing and ids,
//! fixtures and properties.

mod dbc;
mod fixtures;
mod mavlink;
mod mavlink_ids;
mod mavlink_properties;
mod properties;
