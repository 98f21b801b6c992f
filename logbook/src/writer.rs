//! Writing a log: JSON channels with schemas generated from their types, raw channels,
//! attachments, metadata, small chunks and an explicit flush.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use schemars::JsonSchema;
use serde::Serialize;

use crate::error::LogError;

/// A channel of a [`JsonLog`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    id: u16,
}

/// An MCAP file being written, with JSON channels.
pub struct JsonLog<W: Write + Seek = BufWriter<File>> {
    path: PathBuf,
    writer: mcap::Writer<W>,
    seq: BTreeMap<u16, u32>,
    buf: Vec<u8>,
}

/// Default chunk size: small enough that a crash loses little, large enough to compress well.
pub const CHUNK_SIZE: u64 = 64 * 1024;

/// The message encoding of a JSON channel.
pub const JSON_ENCODING: &str = "json";

/// The schema encoding of a JSON channel's schema (a JSON Schema).
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";

impl JsonLog<BufWriter<File>> {
    /// Creates (or truncates) an MCAP file at `path`.
    pub fn create(path: &Path) -> Result<Self, LogError> {
        let file = File::create(path).map_err(|source| LogError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::new(BufWriter::new(file), path)
    }
}

impl<W: Write + Seek> JsonLog<W> {
    /// A log writing to `w`; `path` names it in errors.
    pub fn new(w: W, path: &Path) -> Result<Self, LogError> {
        let writer = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("salvage-hil/", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(CHUNK_SIZE))
            .create(w)
            .map_err(|source| LogError::Mcap {
                path: path.to_owned(),
                source,
            })?;
        Ok(JsonLog {
            path: path.to_owned(),
            writer,
            seq: BTreeMap::new(),
            buf: Vec::with_capacity(1024),
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> LogError {
        LogError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Adds a channel on `topic` for messages of type `T`, its schema named `schema_name`
    /// and generated from `T`.
    pub fn channel<T: JsonSchema>(
        &mut self,
        topic: &str,
        schema_name: &str,
    ) -> Result<Channel, LogError> {
        let schema = schemars::schema_for!(T);
        let data = serde_json::to_vec(&schema).map_err(|source| LogError::Json {
            path: self.path.clone(),
            topic: topic.into(),
            source,
        })?;
        self.channel_with_schema(topic, schema_name, &data)
    }

    /// Adds a channel on `topic` whose JSON Schema is given as text.
    pub fn channel_with_schema(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &[u8],
    ) -> Result<Channel, LogError> {
        let sid = self
            .writer
            .add_schema(schema_name, JSON_SCHEMA_ENCODING, schema)
            .map_err(|e| self.mcap_err(e))?;
        let id = self
            .writer
            .add_channel(sid, topic, JSON_ENCODING, &BTreeMap::new())
            .map_err(|e| self.mcap_err(e))?;
        Ok(Channel { id })
    }

    /// Writes `msg` on `ch`, logged at `log_time` and published at `publish_time` (ns).
    pub fn write<T: Serialize>(
        &mut self,
        ch: Channel,
        log_time: u64,
        publish_time: u64,
        msg: &T,
    ) -> Result<(), LogError> {
        self.buf.clear();
        if let Err(source) = serde_json::to_writer(&mut self.buf, msg) {
            return Err(LogError::Json {
                path: self.path.clone(),
                topic: format!("channel {}", ch.id),
                source,
            });
        }
        // The buffer is lent out for the write and kept for the next message.
        let buf = std::mem::take(&mut self.buf);
        let written = self.write_bytes(ch, log_time, publish_time, &buf);
        self.buf = buf;
        written
    }

    /// Adds a channel on `topic` without schema, whose messages are bytes in `message_encoding`
    /// (raw frames: `mavlink`, `candump`, `nmea0183`, ...).
    pub fn raw_channel(
        &mut self,
        topic: &str,
        message_encoding: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<Channel, LogError> {
        let id = self
            .writer
            .add_channel(0, topic, message_encoding, &metadata)
            .map_err(|e| self.mcap_err(e))?;
        Ok(Channel { id })
    }

    /// Writes `data` as it is on `ch` (a raw channel, or JSON already serialised).
    pub fn write_bytes(
        &mut self,
        ch: Channel,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
        let seq = self.seq.entry(ch.id).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: ch.id,
            sequence: *seq,
            log_time,
            publish_time,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })
    }

    /// Stores a file in the log (an MCAP attachment): the catalogue a log was decoded with.
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
        let a = mcap::Attachment {
            log_time,
            create_time: log_time,
            name: name.into(),
            media_type: media_type.into(),
            data: std::borrow::Cow::Borrowed(data),
        };
        self.writer.attach(&a).map_err(|e| self.mcap_err(e))
    }

    /// The file this log writes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes a metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), LogError> {
        let m = mcap::records::Metadata {
            name: name.into(),
            metadata: entries,
        };
        self.writer.write_metadata(&m).map_err(|e| self.mcap_err(e))
    }

    /// Ends the open chunk so that everything written so far survives a crash.
    pub fn flush(&mut self) -> Result<(), LogError> {
        self.writer.flush().map_err(|e| self.mcap_err(e))
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), LogError> {
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        Ok(())
    }
}
