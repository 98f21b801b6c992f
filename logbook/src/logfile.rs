//! Whole-file reads: a (small) log read into memory, for tests and reports.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::error::LogError;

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

    /// The file's messages in file order, each error naming the file.
    fn stream(
        &self,
    ) -> Result<impl Iterator<Item = Result<mcap::Message<'_>, LogError>> + '_, LogError> {
        let err = |source| LogError::Mcap {
            path: self.path.clone(),
            source,
        };
        let stream = mcap::MessageStream::new(&self.bytes).map_err(err)?;
        Ok(stream.map(move |m| m.map_err(err)))
    }

    /// Every message in file order; reads a file without summary (a crashed writer's) too.
    pub fn messages(&self) -> Result<Vec<LoggedMessage>, LogError> {
        self.stream()?.map(|m| m.map(logged)).collect()
    }

    /// Every message of every complete chunk, in file order, stopping at the first damaged
    /// record (a crashed writer's open chunk); the error, if any, comes with them.
    pub fn messages_until_damage(&self) -> (Vec<LoggedMessage>, Option<LogError>) {
        let mut out = Vec::new();
        let stream = match self.stream() {
            Ok(s) => s,
            Err(e) => return (out, Some(e)),
        };
        for m in stream {
            match m {
                Ok(m) => out.push(logged(m)),
                Err(e) => return (out, Some(e)),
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
        let mut out = BTreeMap::new();
        for m in self.stream()? {
            let m = m?;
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

/// A message read, owned.
fn logged(m: mcap::Message<'_>) -> LoggedMessage {
    LoggedMessage {
        topic: m.channel.topic.clone(),
        log_time: m.log_time,
        publish_time: m.publish_time,
        data: m.data.into_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::JsonLog;
    use schemars::JsonSchema;
    use serde::Serialize;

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
