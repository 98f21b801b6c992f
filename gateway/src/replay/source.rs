//! The reading side of a replay: the recording opened and checked (a `.tlog` or candump log
//! first converted to a recording of the live shape), then read on a thread of its own ahead of
//! the schedule, so a chunk's decompression never delays a send. The thread hands messages over
//! a bounded queue (memory stays bounded) and repositions on a seek: the latest message of each
//! chosen topic before the seek point first, then the recording from it.

use crate::logs::{LogKind, LogsError, convert};
use logbook::{Message, ReadOptions, Recording};
use regex::Regex;
use std::collections::BTreeSet;
use std::path::PathBuf;

/// Messages read ahead of the schedule.
const AHEAD: usize = 1024;

/// Which topics to play.
#[derive(Debug, Clone, Default)]
pub struct TopicFilter {
    /// Only the topics matching this.
    pub topics: Option<Regex>,
    /// None matching this.
    pub exclude: Option<Regex>,
}

impl TopicFilter {
    fn wants(&self, topic: &str) -> bool {
        self.topics.as_ref().is_none_or(|r| r.is_match(topic))
            && self.exclude.as_ref().is_none_or(|r| !r.is_match(topic))
    }
}

/// A recording ready to play: its files, the topics chosen, the log times of the range.
pub struct Source {
    rec: Recording,
    topics: BTreeSet<String>,
    first: u64,
    start: u64,
    end: u64,
    /// The converted copy of a `.tlog` or candump log, removed when the replay ends.
    _converted: Option<tempfile::TempDir>,
}

impl Source {
    /// Opens the logs at `paths` (MCAP files and folders as one recording, or one `.tlog` or
    /// candump log), chooses the topics and resolves the range (`start`/`end` in ns since the
    /// epoch; `None`: the recording's own). Refuses, naming what is wrong, a file that is not a
    /// log, a recording without messages, a filter that matches no topic, an empty range.
    pub fn open(
        paths: &[PathBuf],
        filter: &TopicFilter,
        range: impl FnOnce(u64) -> (Option<u64>, Option<u64>),
    ) -> Result<Source, LogsError> {
        let (rec, converted) = open_recording(paths)?;
        let (first, last) = rec
            .time_range()
            .ok_or_else(|| LogsError::Invalid(format!("{}: no messages to play", names(paths))))?;
        let all = rec.topics();
        let topics: BTreeSet<String> = all.iter().filter(|t| filter.wants(t)).cloned().collect();
        if topics.is_empty() {
            return Err(LogsError::Invalid(format!(
                "no topic of {} matches the filters (its topics: {})",
                names(paths),
                all.iter().cloned().collect::<Vec<_>>().join(", ")
            )));
        }
        // The end is exclusive: one past the last message plays it.
        let (start, end) = range(first);
        let start = start.unwrap_or(first);
        let end = end.unwrap_or(last.saturating_add(1));
        if start >= end || start > last || end <= first {
            return Err(LogsError::Invalid(format!(
                "the range {start}..{end} ns holds none of the recording ({first}..={last} ns)"
            )));
        }
        Ok(Source {
            rec,
            topics,
            first,
            start: start.max(first),
            end: end.min(last.saturating_add(1)),
            _converted: converted,
        })
    }

    /// The chosen topics' channels, one per topic (the first file's).
    pub fn channels(&self) -> Vec<std::sync::Arc<logbook::ChannelInfo>> {
        let mut seen = BTreeSet::new();
        self.rec
            .files()
            .iter()
            .flat_map(|f| f.channels().values())
            .filter(|c| self.topics.contains(&c.topic) && seen.insert(c.topic.clone()))
            .cloned()
            .collect()
    }

    /// The log times played, `start..end`.
    pub fn range(&self) -> (u64, u64) {
        (self.start, self.end)
    }

    /// The damage found when the files were opened (a truncated file, a skipped chunk): what
    /// plays is what was kept.
    pub fn damage(&self) -> Vec<String> {
        self.rec
            .files()
            .iter()
            .flat_map(|f| {
                f.damage()
                    .iter()
                    .map(move |d| format!("{}: {d}", f.path().display()))
            })
            .collect()
    }

    /// The topics played.
    pub fn topics(&self) -> &BTreeSet<String> {
        &self.topics
    }

    /// The bytes of the chosen topics in the range that `wanted` keeps, read through once (for
    /// a serial link's budget).
    pub fn bytes_of(&self, wanted: impl Fn(&str) -> bool) -> Result<u64, LogsError> {
        let topics: BTreeSet<String> = self.topics.iter().filter(|t| wanted(t)).cloned().collect();
        if topics.is_empty() {
            return Ok(0);
        }
        let opts = ReadOptions {
            start: Some(self.start),
            end: Some(self.end),
            topics: Some(topics),
        };
        let mut n = 0u64;
        for m in self.rec.messages(&opts)? {
            n += m?.data.len() as u64;
        }
        Ok(n)
    }

    /// Starts the reading thread at the start of the range.
    pub fn spawn(self) -> Feed {
        let (tx, rx) = tokio::sync::mpsc::channel(AHEAD);
        let (cmd_tx, cmd_rx) = std::sync::mpsc::channel();
        let at = self.start;
        std::thread::Builder::new()
            .name("replay-reader".into())
            .spawn(move || self.read(at, tx, cmd_rx))
            .expect("spawning the replay's reader thread");
        Feed {
            rx,
            cmd: cmd_tx,
            generation: 0,
        }
    }

    fn read(
        self,
        mut at: u64,
        tx: tokio::sync::mpsc::Sender<(u64, Fed)>,
        cmd: std::sync::mpsc::Receiver<(u64, u64)>,
    ) {
        let mut generation = 0;
        'position: loop {
            // The state at `at`: what each topic said last before it (nothing is before the
            // recording's first message).
            if at > self.first {
                match self.rec.latest_before(at, Some(&self.topics)) {
                    Ok(latest) => {
                        for m in latest {
                            if tx.blocking_send((generation, Fed::Message(m))).is_err() {
                                return;
                            }
                        }
                    }
                    Err(e) => {
                        let _ = tx.blocking_send((generation, Fed::Error(e.to_string())));
                        return;
                    }
                }
            }
            let opts = ReadOptions {
                start: Some(at),
                end: Some(self.end),
                topics: Some(self.topics.clone()),
            };
            let mut messages = match self.rec.messages(&opts) {
                Ok(m) => m,
                Err(e) => {
                    let _ = tx.blocking_send((generation, Fed::Error(e.to_string())));
                    return;
                }
            };
            loop {
                if let Ok((g, t)) = cmd.try_recv() {
                    (generation, at) = (g, t);
                    continue 'position;
                }
                match messages.next() {
                    Some(Ok(m)) => {
                        if tx.blocking_send((generation, Fed::Message(m))).is_err() {
                            return;
                        }
                    }
                    Some(Err(e)) => {
                        let _ = tx.blocking_send((generation, Fed::Error(e.to_string())));
                        return;
                    }
                    None => break,
                }
            }
            let damage = messages
                .damage()
                .iter()
                .map(|(path, d)| format!("{}: {d}", path.display()))
                .collect();
            if tx.blocking_send((generation, Fed::End(damage))).is_err() {
                return;
            }
            // At the end: wait for a seek (a loop, a play after the end) or the driver's exit.
            match cmd.recv() {
                Ok((g, t)) => (generation, at) = (g, t),
                Err(_) => return,
            }
        }
    }
}

/// One thing the reader hands over.
#[derive(Debug)]
pub enum Fed {
    /// The next message in log-time order.
    Message(Message),
    /// The end of the range, with the damage the reading met on the way (what was kept is
    /// what came before).
    End(Vec<String>),
    /// Reading failed; nothing follows.
    Error(String),
}

/// The driver's end of the reading thread.
pub struct Feed {
    rx: tokio::sync::mpsc::Receiver<(u64, Fed)>,
    cmd: std::sync::mpsc::Sender<(u64, u64)>,
    generation: u64,
}

impl Feed {
    /// Repositions at log time `at`: what [`next`](Feed::next) gives from now on is the
    /// latest value of each topic before `at`, then the recording from `at`.
    pub fn seek(&mut self, at: u64) {
        self.generation += 1;
        let _ = self.cmd.send((self.generation, at));
    }

    /// The next item of the current position (anything read before the last seek is dropped
    /// here); `None` once the thread has gone.
    pub async fn next(&mut self) -> Option<Fed> {
        loop {
            let (g, item) = self.rx.recv().await?;
            if g == self.generation {
                return Some(item);
            }
        }
    }
}

fn names(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// MCAP files and folders open as one recording; one `.tlog` or candump log converted first.
fn open_recording(paths: &[PathBuf]) -> Result<(Recording, Option<tempfile::TempDir>), LogsError> {
    let kinds = paths
        .iter()
        .map(|p| {
            if p.is_dir() {
                Ok(LogKind::Mcap)
            } else {
                crate::logs::detect(p)
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    if kinds.iter().all(|k| *k == LogKind::Mcap) {
        return Ok((Recording::open(paths)?, None));
    }
    let [path] = paths else {
        return Err(LogsError::Invalid(format!(
            "{}: a .tlog or candump log plays on its own (MCAP files and folders play together)",
            names(paths)
        )));
    };
    if kinds[0] == LogKind::Nmea {
        return Err(LogsError::Invalid(format!(
            "{}: an NMEA capture has no times to play it by; record it through the gateway",
            path.display()
        )));
    }
    let dir = tempfile::tempdir().map_err(crate::logs::io_err(path))?;
    let out = dir.path().join("converted.mcap");
    convert::convert(
        paths,
        &out,
        LogKind::Mcap,
        &convert::ConvertOptions::default(),
    )?;
    Ok((Recording::open(&[out])?, Some(dir)))
}
