//! The MCAP log format shared by the bench (run logs) and the gateway (field recordings): logs
//! with JSON-encoded channels that Foxglove can plot.
//!
//! Each channel is registered with a JSON Schema (schema encoding `jsonschema`, message encoding
//! `json`), generated from the Rust type it carries, so a reader years later knows every field.
//! Chunks are kept small (64 KiB by default) and [`JsonLog::flush`] ends the open chunk, so a
//! writer that is killed loses only what it wrote since its last flush.
//!
//! [`reader`] streams any MCAP file back with bounded memory ([`McapFile`], [`Recording`]):
//! indexed seeks, forward scans of damaged files, several files merged in time order.
//! [`LogFile`] reads a whole (small) file into memory, for tests and reports; [`recover`]
//! rebuilds a complete file from a damaged one.
//!
//! [`topics`] names the MCAP topics of a gateway recording (built and parsed), for the gateway
//! that writes them and the bench's post-mortem that reads them.
//!
//! Modules in dependency order (each names only modules before it): `topics`, `error`,
//! `writer`, `logfile`, `reader`, `recover`. Their items are used from the crate root.

mod error;
mod logfile;
pub mod reader;
mod recover;
pub mod topics;
mod writer;

pub use error::LogError;
pub use logfile::{LogFile, LoggedMessage, TopicSchema};
pub use reader::{ChannelInfo, Damage, Layout, McapFile, Message, ReadOptions, Recording};
pub use recover::{Recovered, recover};
pub use writer::{CHUNK_SIZE, Channel, JSON_ENCODING, JSON_SCHEMA_ENCODING, JsonLog};
