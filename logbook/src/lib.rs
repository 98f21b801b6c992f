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
//! [`LogFile`] reads a whole (small) file into memory, for tests and reports.

pub mod reader;
pub mod topics;

pub use reader::{ChannelInfo, Damage, Layout, McapFile, Message, ReadOptions, Recording};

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
#[derive(Debug, Clone, PartialEq, Eq)]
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

    /// Every message of every complete chunk, in file order, stopping at the first damaged
    /// record (a crashed writer's open chunk); the error, if any, comes with them.
    pub fn messages_until_damage(&self) -> (Vec<LoggedMessage>, Option<LogError>) {
        let mut out = Vec::new();
        let stream = match mcap::MessageStream::new(&self.bytes) {
            Ok(s) => s,
            Err(source) => {
                return (
                    out,
                    Some(LogError::Mcap {
                        path: self.path.clone(),
                        source,
                    }),
                );
            }
        };
        for m in stream {
            match m {
                Ok(m) => out.push(LoggedMessage {
                    topic: m.channel.topic.clone(),
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    data: m.data.into_owned(),
                }),
                Err(source) => {
                    return (
                        out,
                        Some(LogError::Mcap {
                            path: self.path.clone(),
                            source,
                        }),
                    );
                }
            }
        }
        (out, None)
    }

    /// The attachments (name, media type, data), in file order, up to any damage.
    pub fn attachments(&self) -> Vec<(String, String, Vec<u8>)> {
        let mut out = Vec::new();
        if let Ok(reader) = mcap::read::LinearReader::new(&self.bytes) {
            for rec in reader {
                match rec {
                    Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                        out.push((header.name, header.media_type, data.into_owned()))
                    }
                    Ok(_) => {}
                    Err(_) => break,
                }
            }
        }
        out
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

/// What [`recover`] saved.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recovered {
    /// Messages copied.
    pub messages: u64,
    /// Attachments copied.
    pub attachments: u64,
    /// Metadata records copied.
    pub metadata: u64,
    /// Whether the input ended in a damaged or incomplete record (what followed is lost).
    pub damaged: bool,
}

/// Rebuilds a complete MCAP file (with summary and indexes) at `output` from what can be read
/// of `input` linearly: every message of every complete chunk, the attachments and the metadata,
/// up to the first damaged record. For logs of a writer that was killed or ran out of disk.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, LogError> {
    let bytes = std::fs::read(input).map_err(|source| LogError::Io {
        path: input.to_owned(),
        source,
    })?;
    let mcap_err = |source| LogError::Mcap {
        path: input.to_owned(),
        source,
    };
    let out_err = |source| LogError::Mcap {
        path: output.to_owned(),
        source,
    };
    let file = File::create(output).map_err(|source| LogError::Io {
        path: output.to_owned(),
        source,
    })?;
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .library(concat!(
            "salvage-hil/",
            env!("CARGO_PKG_VERSION"),
            " recover"
        ))
        .chunk_size(Some(CHUNK_SIZE))
        .create(BufWriter::new(file))
        .map_err(out_err)?;
    let mut got = Recovered::default();
    for m in mcap::MessageStream::new(&bytes).map_err(mcap_err)? {
        match m {
            Ok(m) => {
                w.write(&m).map_err(out_err)?;
                got.messages += 1;
            }
            Err(_) => {
                got.damaged = true;
                break;
            }
        }
    }
    let mut complete = false;
    for rec in mcap::read::LinearReader::new(&bytes).map_err(mcap_err)? {
        match rec {
            Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .map_err(out_err)?;
                got.attachments += 1;
            }
            Ok(mcap::records::Record::Metadata(m)) => {
                w.write_metadata(&m).map_err(out_err)?;
                got.metadata += 1;
            }
            Ok(mcap::records::Record::Footer(_)) => complete = true,
            Ok(_) => {}
            Err(_) => {
                got.damaged = true;
                break;
            }
        }
    }
    if !complete {
        got.damaged = true;
    }
    w.finish().map_err(out_err)?;
    Ok(got)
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

    #[test]
    fn a_truncated_log_is_recovered_up_to_its_last_complete_chunk() {
        let dir = tempfile_dir("recover");
        let path = dir.join("t.mcap");
        let mut log = JsonLog::create(&path).unwrap();
        let raw = log.raw_channel("/raw", "bytes", BTreeMap::new()).unwrap();
        log.attach("catalogue.txt", "text/plain", 1, b"hello")
            .unwrap();
        for i in 0..1000u64 {
            log.write_bytes(raw, i, i, &i.to_le_bytes()).unwrap();
            if i % 100 == 99 {
                log.flush().unwrap();
            }
        }
        log.finish().unwrap();
        let full = std::fs::read(&path).unwrap();
        // Cut in the middle of the file: the chunks before the cut survive.
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &full[..full.len() / 2]).unwrap();
        let (partial, err) = LogFile::open(&cut).unwrap().messages_until_damage();
        assert!(err.is_some());
        assert!(
            partial.len() >= 300 && partial.len() < 1000,
            "{}",
            partial.len()
        );
        assert_eq!(partial.len() % 100, 0);
        let fixed = dir.join("fixed.mcap");
        let r = recover(&cut, &fixed).unwrap();
        assert!(r.damaged);
        assert_eq!(r.messages, partial.len() as u64);
        assert_eq!(r.attachments, 1);
        let f = LogFile::open(&fixed).unwrap();
        let all = f.messages().unwrap();
        assert_eq!(all, partial);
        assert_eq!(f.attachments()[0].2, b"hello");
        // A complete file is copied whole and said undamaged.
        let r = recover(&path, &dir.join("copy.mcap")).unwrap();
        assert_eq!((r.messages, r.damaged), (1000, false));
        std::fs::remove_dir_all(&dir).ok();
    }

    fn tempfile_dir(what: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("mcap-log-{what}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }
}
