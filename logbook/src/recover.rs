//! [`recover`]: a complete file rebuilt from what can be read of a damaged one.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use crate::error::LogError;
use crate::writer::CHUNK_SIZE;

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
    use crate::logfile::LogFile;
    use crate::writer::JsonLog;
    use std::collections::BTreeMap;
    use std::path::PathBuf;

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
