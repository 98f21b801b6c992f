//! The MCAP log format shared by the bench (run logs) and the gateway (field recordings): logs
//! with JSON-encoded channels that Foxglove can plot.
//!
//! Each channel is registered with a JSON Schema (schema encoding `jsonschema`, message encoding
//! `json`), generated from the Rust type it carries, so a reader years later knows every field.
//! Chunks are kept small (64 KiB by default) and [`JsonLog::flush`] ends the open chunk, so a
//! writer that is killed loses only what it wrote since its last flush.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use schemars::JsonSchema;
use serde::Serialize;
use serde::de::DeserializeOwned;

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
}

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
            .add_schema(schema_name, "jsonschema", schema)
            .map_err(|e| self.mcap_err(e))?;
        let id = self
            .writer
            .add_channel(sid, topic, "json", &BTreeMap::new())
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
        let seq = self.seq.entry(ch.id).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: ch.id,
            sequence: *seq,
            log_time,
            publish_time,
        };
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })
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

/// One message read back from a log.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedMessage {
    /// Topic.
    pub topic: String,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// The JSON payload.
    pub data: Vec<u8>,
}

/// A channel's schema as stored in a log.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSchema {
    /// Schema name (`salvage.Truth`, `foxglove.Log`, ...).
    pub name: String,
    /// Schema encoding (`jsonschema`).
    pub encoding: String,
    /// The schema itself.
    pub data: Vec<u8>,
}

/// An MCAP file read whole into memory.
pub struct LogFile {
    path: PathBuf,
    bytes: Vec<u8>,
}

impl LogFile {
    /// Reads a file.
    pub fn open(path: &Path) -> Result<LogFile, LogError> {
        let bytes = std::fs::read(path).map_err(|source| LogError::Io {
            path: path.to_owned(),
            source,
        })?;
        Ok(LogFile {
            path: path.to_owned(),
            bytes,
        })
    }

    /// Every message in file order; reads a file without summary (a crashed writer's) too.
    pub fn messages(&self) -> Result<Vec<LoggedMessage>, LogError> {
        let stream = mcap::MessageStream::new(&self.bytes).map_err(|source| LogError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        let mut out = Vec::new();
        for m in stream {
            let m = m.map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })?;
            out.push(LoggedMessage {
                topic: m.channel.topic.clone(),
                log_time: m.log_time,
                publish_time: m.publish_time,
                data: m.data.into_owned(),
            });
        }
        Ok(out)
    }

    /// The messages on `topic`, decoded as `T`, with their log times.
    pub fn decode<T: DeserializeOwned>(&self, topic: &str) -> Result<Vec<(u64, T)>, LogError> {
        self.messages()?
            .into_iter()
            .filter(|m| m.topic == topic)
            .map(|m| {
                serde_json::from_slice(&m.data)
                    .map(|v| (m.log_time, v))
                    .map_err(|source| LogError::Json {
                        path: self.path.clone(),
                        topic: topic.into(),
                        source,
                    })
            })
            .collect()
    }

    /// The metadata records, by name.
    pub fn metadata(&self) -> Result<BTreeMap<String, BTreeMap<String, String>>, LogError> {
        let mut out = BTreeMap::new();
        let reader =
            mcap::read::LinearReader::new(&self.bytes).map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        for rec in reader {
            let rec = rec.map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })?;
            if let mcap::records::Record::Metadata(m) = rec {
                out.insert(m.name, m.metadata);
            }
        }
        Ok(out)
    }

    /// The schema of each topic's messages.
    pub fn schemas(&self) -> Result<BTreeMap<String, TopicSchema>, LogError> {
        let stream = mcap::MessageStream::new(&self.bytes).map_err(|source| LogError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        let mut out = BTreeMap::new();
        for m in stream {
            let m = m.map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })?;
            if let Some(s) = &m.channel.schema {
                out.entry(m.channel.topic.clone())
                    .or_insert_with(|| TopicSchema {
                        name: s.name.clone(),
                        encoding: s.encoding.clone(),
                        data: s.data.to_vec(),
                    });
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize, serde::Deserialize, JsonSchema, Debug, PartialEq)]
    struct Sample {
        depth: f64,
        label: String,
    }

    #[test]
    fn round_trip_with_schema_and_metadata() {
        let dir = std::env::temp_dir().join(format!("mcap-log-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let mut log = JsonLog::create(&path).unwrap();
        let ch = log.channel::<Sample>("/sample", "salvage.Sample").unwrap();
        for i in 0..100u64 {
            log.write(
                ch,
                i * 10,
                i * 10,
                &Sample {
                    depth: i as f64,
                    label: format!("n{i}"),
                },
            )
            .unwrap();
        }
        log.metadata("run", BTreeMap::from([("seed".into(), "7".into())]))
            .unwrap();
        log.finish().unwrap();

        let f = LogFile::open(&path).unwrap();
        let got: Vec<(u64, Sample)> = f.decode("/sample").unwrap();
        assert_eq!(got.len(), 100);
        assert_eq!(
            got[42],
            (
                420,
                Sample {
                    depth: 42.0,
                    label: "n42".into()
                }
            )
        );
        assert_eq!(f.metadata().unwrap()["run"]["seed"], "7");
        let schemas = f.schemas().unwrap();
        let s = &schemas["/sample"];
        assert_eq!(
            (s.name.as_str(), s.encoding.as_str()),
            ("salvage.Sample", "jsonschema")
        );
        let schema: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
        assert_eq!(schema["properties"]["depth"]["type"], "number");
        std::fs::remove_dir_all(&dir).ok();
    }
}
