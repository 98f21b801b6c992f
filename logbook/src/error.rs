//! The one error type of the crate.

use std::path::PathBuf;

/// A log that could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be created or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP layer refused a record, or the file is not MCAP.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// Why.
        source: mcap::McapError,
    },
    /// A message did not serialise or deserialise.
    #[error("{path}: topic {topic}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Why.
        source: serde_json::Error,
    },
    /// A record of the file is damaged: a length inside it claims more than the record holds.
    #[error("{path}: the record at byte {offset} is damaged: {reason}")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// Where the record starts (for a record inside a chunk, where the chunk starts).
        offset: u64,
        /// What was wrong.
        reason: String,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path}: not an MCAP file (no MCAP magic at its start)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The files or folders named hold no MCAP file.
    #[error("no MCAP file in {}", paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    NoLogs {
        /// What was named.
        paths: Vec<PathBuf>,
    },
}
