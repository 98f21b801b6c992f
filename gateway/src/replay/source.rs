//! The reading side of a replay: the recording opened and checked (a `.tlog` or candump log
//! first converted to a recording of the live shape), then read on a thread of its own ahead of
//! the schedule, so a chunk's decompression never delays a send. The thread hands messages over
//! a bounded queue (memory stays bounded) and repositions on a seek: the latest message of each
//! chosen topic before the seek point first, then the recording from it.

use crate::logs::{LogKind, LogsError, convert, layout};
use crate::topics::{self, TopicKind};
use logbook::{Message, ReadOptions, Recording};
use protocols::can::CanId;
use regex::Regex;
use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::PathBuf;

/// Messages read ahead of the schedule.
const AHEAD: usize = 1024;

/// Messages the reader hands over at once. One at a time, the driver's every receive woke the
/// reader blocked on a full queue, a context switch per message that held `--max` to Zenoh
/// near 0.3 M messages/s; in batches the two threads meet once per batch.
const BATCH: usize = 128;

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

/// CAN frames left out of every output (`--exclude-can`), as given: a frame's identifier in
/// hex (`0x20`, `0x1F334455`; eight digits or above `0x7FF`: extended), a DBC message's name
/// (`ValveCommand`), or a DBC node's (`CONTROLLER`: every message the DBC says it transmits).
/// Names are looked up in the DBCs the recording was decoded with (its attachments), else in
/// the salvage catalogue. All of a bus's frames share one raw topic, so a topic filter cannot
/// leave out one sender's frames: this can.
#[derive(Debug, Clone, Default)]
pub struct CanExclude(pub Vec<String>);

/// [`CanExclude`] resolved against the recording's DBCs: per bus (`""`: every bus), the
/// identifiers left out of the raw channels and the messages left out of the decoded ones.
#[derive(Debug, Clone, Default)]
struct CanDrop {
    ids: HashMap<String, HashSet<CanId>>,
    names: HashMap<String, HashSet<String>>,
}

impl CanDrop {
    fn resolve(items: &CanExclude, rec: &Recording) -> Result<CanDrop, LogsError> {
        let mut out = CanDrop::default();
        if items.0.is_empty() {
            return Ok(out);
        }
        let dbcs = recorded_dbcs(rec)?;
        for item in &items.0 {
            if let Some(hex) = item.strip_prefix("0x").or_else(|| item.strip_prefix("0X")) {
                let id = parse_id(hex).ok_or_else(|| {
                    LogsError::Invalid(format!(
                        "--exclude-can {item}: not a CAN identifier (0x0 to 0x7FF, or 29 bits \
                         for an extended one)"
                    ))
                })?;
                out.ids.entry(String::new()).or_default().insert(id);
                for (bus, _, db) in &dbcs {
                    if let Some(m) = db.messages().iter().find(|m| m.id == id) {
                        out.names
                            .entry(bus.clone())
                            .or_default()
                            .insert(m.name.clone());
                    }
                }
                continue;
            }
            let mut found = false;
            for (bus, _, db) in &dbcs {
                for m in db.messages() {
                    if m.name == *item || m.transmitter.as_deref() == Some(item.as_str()) {
                        out.ids.entry(bus.clone()).or_default().insert(m.id);
                        out.names
                            .entry(bus.clone())
                            .or_default()
                            .insert(m.name.clone());
                        found = true;
                    }
                }
            }
            if !found {
                let files: Vec<&str> = dbcs.iter().map(|(_, f, _)| f.as_str()).collect();
                let nodes: BTreeSet<&str> = dbcs
                    .iter()
                    .flat_map(|(_, _, db)| db.messages().iter())
                    .filter_map(|m| m.transmitter.as_deref())
                    .collect();
                return Err(LogsError::Invalid(format!(
                    "--exclude-can {item}: no message or node of that name in {} (its nodes: \
                     {}; or give an identifier, 0x20)",
                    files.join(", "),
                    nodes.into_iter().collect::<Vec<_>>().join(", ")
                )));
            }
        }
        Ok(out)
    }

    /// Whether `m` plays: a raw frame whose identifier, or a decoded message whose name, is
    /// left out on its bus does not.
    fn keeps(&self, m: &Message) -> bool {
        fn on<T, Q>(per_bus: &HashMap<String, HashSet<T>>, bus: &str, x: &Q) -> bool
        where
            T: Eq + std::hash::Hash + std::borrow::Borrow<Q>,
            Q: Eq + std::hash::Hash + ?Sized,
        {
            [bus, ""]
                .iter()
                .any(|b| per_bus.get(*b).is_some_and(|s| s.contains(x)))
        }
        if self.ids.is_empty() && self.names.is_empty() {
            return true;
        }
        match topics::parse(&m.channel.topic) {
            TopicKind::CanRaw(bus) => protocols::candump::parse_frame(&m.data)
                .map_or(true, |f| !on(&self.ids, bus, &f.id())),
            TopicKind::Can { bus, message } => !on(&self.names, bus, message),
            _ => true,
        }
    }
}

/// A CAN identifier in hex: eight digits (as candump writes extended ones) or a value above
/// the 11 bits of a standard one is extended.
fn parse_id(hex: &str) -> Option<CanId> {
    let raw = u32::from_str_radix(hex, 16).ok()?;
    if hex.len() < 8 && raw <= 0x7FF {
        CanId::standard(raw).ok()
    } else {
        CanId::extended(raw).ok()
    }
}

/// The DBCs a recording was decoded with: (bus, `""` for every bus; file name; catalogue)
/// from its attachments (`can/<bus>/<file>`), else the salvage catalogue for every bus.
fn recorded_dbcs(
    rec: &Recording,
) -> Result<Vec<(String, String, protocols::dbc::Database)>, LogsError> {
    let mut out = Vec::new();
    let mut seen = BTreeSet::new();
    for f in rec.files() {
        for (name, media, data) in f.attachments()? {
            if !(media == layout::DBC_MEDIA || name.ends_with(".dbc")) || !seen.insert(name.clone())
            {
                continue;
            }
            let db = protocols::dbc::Database::from_bytes(&data).map_err(|e| {
                LogsError::Invalid(format!(
                    "{}: its attachment {name} is not a DBC the replay reads: {e}",
                    f.path().display()
                ))
            })?;
            let bus = layout::dbc_attachment_bus(&name)
                .unwrap_or_default()
                .to_owned();
            out.push((bus, name, db));
        }
    }
    if out.is_empty() {
        let db = protocols::dbc::Database::parse(protocols::dbc::SALVAGE_DBC)
            .map_err(|e| LogsError::Invalid(format!("the salvage catalogue: {e}")))?;
        out.push((
            String::new(),
            "salvage.dbc (no DBC in the recording)".into(),
            db,
        ));
    }
    Ok(out)
}

/// A recording ready to play: its files, the topics chosen, the log times of the range.
pub struct Source {
    rec: Recording,
    topics: BTreeSet<String>,
    can_drop: CanDrop,
    first: u64,
    start: u64,
    end: u64,
    /// The converted copy of a `.tlog`, candump log or NMEA capture, removed when the replay
    /// ends.
    converted: Option<Converted>,
}

/// A log converted for the replay: its folder and what the conversion said.
struct Converted {
    _dir: tempfile::TempDir,
    notes: Vec<String>,
}

impl Source {
    /// Opens the logs at `paths` (MCAP files and folders as one recording, or one `.tlog` or
    /// candump log), chooses the topics and resolves the range (`start`/`end` in ns since the
    /// epoch; `None`: the recording's own). Refuses, naming what is wrong, a file that is not a
    /// log, a recording without messages, a filter that matches no topic, an empty range.
    pub fn open(
        paths: &[PathBuf],
        filter: &TopicFilter,
        can: &CanExclude,
        range: impl FnOnce(u64) -> (Option<u64>, Option<u64>),
    ) -> Result<Source, LogsError> {
        let (rec, converted) = open_recording(paths)?;
        let can_drop = CanDrop::resolve(can, &rec)?;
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
            can_drop,
            first,
            start: start.max(first),
            end: end.min(last.saturating_add(1)),
            converted,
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

    /// What converting a `.tlog`, candump log or NMEA capture said (how an NMEA capture is
    /// paced, frames kept undecoded).
    pub fn notes(&self) -> &[String] {
        self.converted.as_ref().map_or(&[], |c| &c.notes)
    }

    /// The topics played.
    pub fn topics(&self) -> &BTreeSet<String> {
        &self.topics
    }

    /// Plays only the chosen topics that `wanted` keeps (the outputs' own: a replay to a CAN
    /// bus alone reads and schedules none of the decoded channels); an error, naming `what`,
    /// when that leaves none.
    pub fn retain_topics(
        &mut self,
        wanted: impl Fn(&str) -> bool,
        what: &str,
    ) -> Result<(), LogsError> {
        let kept: BTreeSet<String> = self.topics.iter().filter(|t| wanted(t)).cloned().collect();
        if kept.is_empty() {
            return Err(LogsError::Invalid(format!(
                "{what}: no topic of the recording goes there (the topics chosen: {})",
                self.topics.iter().cloned().collect::<Vec<_>>().join(", ")
            )));
        }
        self.topics = kept;
        Ok(())
    }

    /// The bytes the messages of the chosen topics in the range that `wanted` keeps take, each
    /// as `size` counts it, read through once (for a serial link's budget).
    pub fn bytes_of(
        &self,
        wanted: impl Fn(&str) -> bool,
        size: impl Fn(&[u8]) -> u64,
    ) -> Result<u64, LogsError> {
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
            let m = m?;
            if self.can_drop.keeps(&m) {
                n += size(&m.data);
            }
        }
        Ok(n)
    }

    /// Starts the reading thread at the start of the range.
    pub fn spawn(self) -> Feed {
        let (tx, rx) = tokio::sync::mpsc::channel(AHEAD / BATCH);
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
            ready: std::collections::VecDeque::new(),
        }
    }

    fn read(
        self,
        mut at: u64,
        tx: tokio::sync::mpsc::Sender<(u64, Vec<Fed>)>,
        cmd: std::sync::mpsc::Receiver<(u64, u64)>,
    ) {
        let mut generation = 0;
        let mut out = Out {
            tx,
            batch: Vec::with_capacity(BATCH),
        };
        'position: loop {
            // The state at `at`: what each topic said last before it (nothing is before the
            // recording's first message).
            if at > self.first {
                match self.rec.latest_before(at, Some(&self.topics)) {
                    Ok(latest) => {
                        for m in latest.into_iter().filter(|m| self.can_drop.keeps(m)) {
                            if out.push(generation, Fed::Message(m)).is_err() {
                                return;
                            }
                        }
                    }
                    Err(e) => {
                        let _ = out.last(generation, Fed::Error(e.to_string()));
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
                    let _ = out.last(generation, Fed::Error(e.to_string()));
                    return;
                }
            };
            loop {
                if let Ok((g, t)) = cmd.try_recv() {
                    // What was batched for the old position is dropped by the feed anyway.
                    out.batch.clear();
                    (generation, at) = (g, t);
                    continue 'position;
                }
                match messages.next() {
                    Some(Ok(m)) if !self.can_drop.keeps(&m) => {}
                    Some(Ok(m)) => {
                        if out.push(generation, Fed::Message(m)).is_err() {
                            return;
                        }
                    }
                    Some(Err(e)) => {
                        let _ = out.last(generation, Fed::Error(e.to_string()));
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
            if out.last(generation, Fed::End(damage)).is_err() {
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

/// The reader's end of the queue: items are sent in batches of [`BATCH`].
struct Out {
    tx: tokio::sync::mpsc::Sender<(u64, Vec<Fed>)>,
    batch: Vec<Fed>,
}

impl Out {
    /// Adds `item` to the batch, sent once full. `Err` once the driver has gone.
    fn push(&mut self, generation: u64, item: Fed) -> Result<(), ()> {
        self.batch.push(item);
        if self.batch.len() < BATCH {
            return Ok(());
        }
        self.send(generation)
    }

    /// Adds `item`, after which the reader waits (the end, an error), and sends the batch.
    fn last(&mut self, generation: u64, item: Fed) -> Result<(), ()> {
        self.batch.push(item);
        self.send(generation)
    }

    fn send(&mut self, generation: u64) -> Result<(), ()> {
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH));
        self.tx.blocking_send((generation, batch)).map_err(|_| ())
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
    rx: tokio::sync::mpsc::Receiver<(u64, Vec<Fed>)>,
    cmd: std::sync::mpsc::Sender<(u64, u64)>,
    generation: u64,
    /// The rest of the last batch of the current position.
    ready: std::collections::VecDeque<Fed>,
}

impl Feed {
    /// Repositions at log time `at`: what [`next`](Feed::next) gives from now on is the
    /// latest value of each topic before `at`, then the recording from `at`.
    pub fn seek(&mut self, at: u64) {
        self.generation += 1;
        self.ready.clear();
        let _ = self.cmd.send((self.generation, at));
    }

    /// The next item of the current position if it has already been received.
    pub fn ready(&mut self) -> Option<Fed> {
        self.ready.pop_front()
    }

    /// The next item of the current position (anything read before the last seek is dropped
    /// here); `None` once the thread has gone.
    pub async fn next(&mut self) -> Option<Fed> {
        loop {
            if let Some(item) = self.ready.pop_front() {
                return Some(item);
            }
            let (g, batch) = self.rx.recv().await?;
            if g == self.generation {
                self.ready = batch.into();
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

/// MCAP files and folders open as one recording; one `.tlog`, candump log or NMEA capture
/// converted first (an NMEA capture paced by its sentences' UTC times, [`crate::logs::nmea`]).
fn open_recording(paths: &[PathBuf]) -> Result<(Recording, Option<Converted>), LogsError> {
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
            "{}: a .tlog, candump log or NMEA capture plays on its own (MCAP files and folders \
             play together)",
            names(paths)
        )));
    };
    let dir = tempfile::tempdir().map_err(crate::logs::io_err(path))?;
    let out = dir.path().join("converted.mcap");
    let done = convert::convert(
        paths,
        &out,
        LogKind::Mcap,
        &convert::ConvertOptions::default(),
    )?;
    let converted = Converted {
        _dir: dir,
        notes: done.notes,
    };
    Ok((Recording::open(&[out])?, Some(converted)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(topic: &str, data: &str) -> Message {
        Message {
            channel: std::sync::Arc::new(logbook::ChannelInfo {
                id: 1,
                topic: topic.into(),
                message_encoding: "candump".into(),
                metadata: Default::default(),
                schema: None,
            }),
            sequence: 0,
            log_time: 0,
            publish_time: 0,
            data: data.as_bytes().to_vec(),
        }
    }

    #[test]
    fn identifiers_in_hex_are_standard_up_to_0x7ff_and_in_fewer_than_eight_digits() {
        assert_eq!(parse_id("20"), Some(CanId::standard(0x20).unwrap()));
        assert_eq!(parse_id("7FF"), Some(CanId::standard(0x7FF).unwrap()));
        assert_eq!(parse_id("800"), Some(CanId::extended(0x800).unwrap()));
        assert_eq!(parse_id("00000020"), Some(CanId::extended(0x20).unwrap()));
        assert_eq!(parse_id("20000000"), None);
        assert_eq!(parse_id("ValveCommand"), None);
    }

    #[test]
    fn a_left_out_frame_goes_from_its_bus_raw_and_decoded_and_nothing_else_does() {
        let mut d = CanDrop::default();
        // ValveCommand (0x20) on can0 only; 0x100 on every bus.
        d.ids
            .entry("can0".into())
            .or_default()
            .insert(CanId::standard(0x20).unwrap());
        d.names
            .entry("can0".into())
            .or_default()
            .insert("ValveCommand".into());
        d.ids
            .entry(String::new())
            .or_default()
            .insert(CanId::standard(0x100).unwrap());
        assert!(!d.keeps(&message("/can_raw/can0", "020#0011223344")));
        assert!(d.keeps(&message("/can_raw/can1", "020#0011223344")));
        assert!(d.keeps(&message("/can_raw/can0", "010#00")));
        // The same number as an extended identifier is another frame.
        assert!(d.keeps(&message("/can_raw/can0", "00000020#00")));
        assert!(!d.keeps(&message("/can_raw/can1", "100#00")));
        assert!(!d.keeps(&message("/can/can0/ValveCommand", "{}")));
        assert!(d.keeps(&message("/can/can1/ValveCommand", "{}")));
        assert!(d.keeps(&message("/can/can0/Sync", "{}")));
        assert!(d.keeps(&message("/mavlink_raw/radio", "020#00")));
        assert!(CanDrop::default().keeps(&message("/can_raw/can0", "020#00")));
    }
}
