//! `gateway convert IN... OUT`: `.tlog` and candump logs to MCAP recordings of the live
//! gateway's shape (raw and decoded channels with their schemas, the MAVLink XML and the DBC
//! attached) and back, and MCAP to MCAP by time range and topics. What the `mcap` CLI does for
//! any MCAP (cat, merge, doctor) is left to it.
//!
//! The output is written beside its final name and renamed into place only once complete: a
//! conversion that fails leaves nothing behind, and an existing file is never overwritten.

use super::kind::LogKind;
use super::layout;
use super::{LogsError, for_each_block, for_each_line, io_err};
use crate::keys::chunk;
use crate::link::MavlinkLink;
use crate::mavjson::{self, Catalogue};
use crate::topics;
use logbook::{Channel, JsonLog, ReadOptions, Recording};
use protocols::can::AnyFrame;
use protocols::candump::{LogEntry, Precision, Timestamp};
use regex::Regex;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A DBC to decode CAN frames with: its file name (the attachment's) and text.
#[derive(Debug, Clone)]
pub struct Dbc {
    /// File name.
    pub name: String,
    /// Text.
    pub text: String,
    /// Parsed.
    pub db: protocols::dbc::Database,
}

impl Dbc {
    /// The salvage catalogue built into the workspace.
    pub fn salvage() -> Dbc {
        Dbc {
            name: "salvage.dbc".into(),
            text: protocols::dbc::SALVAGE_DBC.to_owned(),
            db: protocols::dbc::Database::parse(protocols::dbc::SALVAGE_DBC)
                .expect("the built-in DBC parses"),
        }
    }

    /// Loads a DBC file.
    pub fn load(path: &Path) -> Result<Dbc, LogsError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let db = protocols::dbc::Database::parse(&text)
            .map_err(|e| LogsError::Invalid(format!("{}: {e}", path.display())))?;
        Ok(Dbc {
            name: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "catalogue.dbc".into()),
            text,
            db,
        })
    }
}

/// What to convert.
#[derive(Debug, Clone)]
pub struct ConvertOptions {
    /// Messages logged at or after this time, ns since the epoch.
    pub start: Option<u64>,
    /// Messages logged before this time, ns since the epoch.
    pub end: Option<u64>,
    /// Only topics matching this (MCAP topics of the output's layout).
    pub topics: Option<Regex>,
    /// No topic matching this.
    pub exclude: Option<Regex>,
    /// The link name a `.tlog`'s frames are recorded under (`/mavlink_raw/<link>`).
    pub link: String,
    /// The DBC that decodes a candump log's frames (default: the salvage catalogue).
    pub dbc: Option<Dbc>,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        ConvertOptions {
            start: None,
            end: None,
            topics: None,
            exclude: None,
            link: "tlog".into(),
            dbc: None,
        }
    }
}

impl ConvertOptions {
    fn wants_topic(&self, topic: &str) -> bool {
        self.topics.as_ref().is_none_or(|r| r.is_match(topic))
            && self.exclude.as_ref().is_none_or(|r| !r.is_match(topic))
    }

    fn wants_time(&self, t: u64) -> bool {
        self.start.is_none_or(|s| t >= s) && self.end.is_none_or(|e| t < e)
    }
}

/// What a conversion wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Converted {
    /// Messages (records, lines) written.
    pub written: u64,
    /// Input messages left out by the filters.
    pub filtered: u64,
    /// Notes for the user (frames kept undecoded, damage in the input, ...).
    pub notes: Vec<String>,
}

/// The output kind named by a file name, if its extension says.
pub fn kind_of_output(path: &Path) -> Option<LogKind> {
    match path.extension()?.to_str()? {
        "mcap" => Some(LogKind::Mcap),
        "tlog" => Some(LogKind::Tlog),
        "log" | "candump" => Some(LogKind::Candump),
        _ => None,
    }
}

/// Converts the logs at `inputs` (one `.tlog` or candump log, or MCAP files and folders read as
/// one recording) to `output`, of kind `to`.
pub fn convert(
    inputs: &[PathBuf],
    output: &Path,
    to: LogKind,
    opts: &ConvertOptions,
) -> Result<Converted, LogsError> {
    if output.exists() {
        return Err(LogsError::Invalid(format!(
            "{}: exists already; remove it or choose another name",
            output.display()
        )));
    }
    let mut kinds = BTreeSet::new();
    for p in inputs {
        kinds.insert(if p.is_dir() {
            LogKind::Mcap
        } else {
            super::detect(p)?
        });
    }
    let from = match (kinds.len(), kinds.first()) {
        (1, Some(k)) => *k,
        _ => {
            return Err(LogsError::Invalid(format!(
                "the inputs are of several kinds ({}); convert one kind at a time",
                kinds
                    .iter()
                    .map(|k| k.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    };
    if from != LogKind::Mcap && inputs.len() > 1 {
        return Err(LogsError::Invalid(format!(
            "several {from} files: convert them one at a time (only MCAP recordings are merged)"
        )));
    }
    let partial = partial_path(output);
    let result = match (from, to) {
        (LogKind::Tlog, LogKind::Mcap) => tlog_to_mcap(&inputs[0], &partial, opts),
        (LogKind::Candump, LogKind::Mcap) => candump_to_mcap(&inputs[0], &partial, opts),
        (LogKind::Nmea, LogKind::Mcap) => nmea_to_mcap(&inputs[0], &partial, opts),
        (LogKind::Mcap, LogKind::Mcap) => mcap_to_mcap(inputs, &partial, opts),
        (LogKind::Mcap, LogKind::Tlog) => mcap_to_tlog(inputs, &partial, opts),
        (LogKind::Mcap, LogKind::Candump) => mcap_to_candump(inputs, &partial, opts),
        (from, to) => Err(LogsError::Invalid(format!(
            "cannot convert {from} to {to}: supported are tlog, candump and NMEA 0183 to MCAP, \
             MCAP to tlog, candump and MCAP"
        ))),
    };
    match result {
        Ok(c) => {
            std::fs::rename(&partial, output).map_err(io_err(output))?;
            Ok(c)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&partial);
            Err(e)
        }
    }
}

fn partial_path(output: &Path) -> PathBuf {
    let mut name = output
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".partial");
    output.with_file_name(name)
}

/// The metadata record of a converted recording.
fn metadata(source: &Path, kind: LogKind) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("gateway".to_owned(), "convert".to_owned()),
        ("version".to_owned(), env!("CARGO_PKG_VERSION").to_owned()),
        (
            "mavlink_dialects".to_owned(),
            "salvage (mavlink/salvage.xml), ardupilotmega, common".to_owned(),
        ),
        ("converted_from".to_owned(), source.display().to_string()),
        ("converted_from_kind".to_owned(), kind.name().to_owned()),
    ])
}

/// Channels of an MCAP being written, created on first use.
struct Channels {
    by_topic: HashMap<String, Channel>,
}

impl Channels {
    fn raw(
        &mut self,
        log: &mut JsonLog,
        topic: &str,
        encoding: &str,
    ) -> Result<Channel, LogsError> {
        if let Some(c) = self.by_topic.get(topic) {
            return Ok(*c);
        }
        let c = log.raw_channel(topic, encoding, BTreeMap::new())?;
        self.by_topic.insert(topic.to_owned(), c);
        Ok(c)
    }

    fn json(
        &mut self,
        log: &mut JsonLog,
        topic: &str,
        schema_name: &str,
        schema: impl FnOnce() -> String,
    ) -> Result<Channel, LogsError> {
        if let Some(c) = self.by_topic.get(topic) {
            return Ok(*c);
        }
        let c = log.channel_with_schema(topic, schema_name, schema().as_bytes())?;
        self.by_topic.insert(topic.to_owned(), c);
        Ok(c)
    }
}

fn tlog_to_mcap(input: &Path, out: &Path, opts: &ConvertOptions) -> Result<Converted, LogsError> {
    let catalogue = Catalogue::load().map_err(|e| LogsError::Invalid(e.to_string()))?;
    let mut log = JsonLog::create(out)?;
    for (name, text) in protocols::mavlink::dialect::definitions::DEFINITION_FILES {
        log.attach(
            &layout::mavlink_attachment(name),
            layout::MAVLINK_XML_MEDIA,
            0,
            text.as_bytes(),
        )?;
    }
    log.metadata("gateway", metadata(input, LogKind::Tlog))?;
    let raw_topic = topics::mavlink_raw(&opts.link);
    let mut channels = Channels {
        by_topic: HashMap::new(),
    };
    let mut link = MavlinkLink::new(true);
    let mut reader = protocols::mavlink::TlogReader::new();
    let mut done = Converted::default();
    let mut unchecked = 0u64;
    let mut json = Vec::new();
    let mut drain = |reader: &mut protocols::mavlink::TlogReader,
                     log: &mut JsonLog,
                     done: &mut Converted|
     -> Result<(), LogsError> {
        while let Some(r) = reader.next_record() {
            let rx = r.timestamp_us.saturating_mul(1000);
            if !opts.wants_time(rx) {
                done.filtered += 1;
                continue;
            }
            // The raw frame is kept whatever its checksum: the recording is the evidence.
            let mut decoded = Vec::new();
            link.push_datagram(r.frame.as_bytes(), rx, &catalogue, |f| {
                if let Some(m) = &f.message {
                    json.clear();
                    mavjson::write_json(f.frame, m, &mut json);
                    decoded.push((f.time_ns(), m.name(), f.frame.msgid(), json.clone()));
                } else {
                    decoded.push((f.time_ns(), "", f.frame.msgid(), Vec::new()));
                }
            });
            let t = decoded.first().map(|d| d.0).unwrap_or(rx);
            if decoded.is_empty() {
                unchecked += 1;
            }
            if opts.wants_topic(&raw_topic) {
                let ch = channels.raw(log, &raw_topic, layout::MAVLINK_ENCODING)?;
                log.write_bytes(ch, rx, t, r.frame.as_bytes())?;
                done.written += 1;
            } else {
                done.filtered += 1;
            }
            for (t, name, id, json) in decoded {
                if name.is_empty() {
                    continue;
                }
                let topic = topics::mavlink(name);
                if !opts.wants_topic(&topic) {
                    continue;
                }
                let ch = channels.json(log, &topic, &layout::mavlink_schema_name(name), || {
                    catalogue
                        .get(id)
                        .map(|i| i.schema.clone())
                        .unwrap_or_else(|| "{}".into())
                })?;
                log.write_bytes(ch, rx, t, &json)?;
            }
        }
        Ok(())
    };
    for_each_block(input, |b| {
        reader.push(b);
        drain(&mut reader, &mut log, &mut done)
    })?;
    reader.finish();
    drain(&mut reader, &mut log, &mut done)?;
    log.finish()?;
    let skipped = reader.counts().skipped_bytes;
    if skipped > 0 {
        done.notes.push(format!(
            "{}: {skipped} bytes outside any record skipped",
            input.display()
        ));
    }
    if unchecked > 0 {
        done.notes.push(format!(
            "{unchecked} frames failed their checksum: kept raw, not decoded"
        ));
    }
    if link.undecoded() > 0 {
        done.notes.push(format!(
            "{} frames of messages no dialect here knows: kept raw, not decoded",
            link.undecoded()
        ));
    }
    Ok(done)
}

fn candump_to_mcap(
    input: &Path,
    out: &Path,
    opts: &ConvertOptions,
) -> Result<Converted, LogsError> {
    let dbc = opts.dbc.clone().unwrap_or_else(Dbc::salvage);
    let mut log = JsonLog::create(out)?;
    log.metadata("gateway", metadata(input, LogKind::Candump))?;
    let mut channels = Channels {
        by_topic: HashMap::new(),
    };
    let mut buses = BTreeSet::new();
    let mut done = Converted::default();
    let mut undecoded = 0u64;
    let mut take = |e: LogEntry, log: &mut JsonLog, done: &mut Converted| {
        let t = entry_ns(&e.timestamp);
        if !opts.wants_time(t) {
            done.filtered += 1;
            return Ok(());
        }
        let bus = e.interface.as_str();
        if buses.insert(bus.to_owned()) {
            log.attach(
                &layout::dbc_attachment(bus, &dbc.name),
                layout::DBC_MEDIA,
                t,
                dbc.text.as_bytes(),
            )?;
        }
        let raw_topic = topics::can_raw(bus);
        if opts.wants_topic(&raw_topic) {
            let ch = channels.raw(log, &raw_topic, layout::CAN_ENCODING)?;
            log.write_bytes(ch, t, t, &layout::can_text(&e.frame))?;
            done.written += 1;
        } else {
            done.filtered += 1;
        }
        let AnyFrame::Classic(frame) = &e.frame else {
            undecoded += 1;
            return Ok(());
        };
        match dbc.db.decode(frame) {
            Ok(d) => {
                let name = chunk(&d.message.name);
                let topic = topics::can(bus, &name);
                if opts.wants_topic(&topic) {
                    let ch = channels.json(log, &topic, &layout::can_schema_name(&name), || {
                        layout::dbc_schema(d.message)
                    })?;
                    log.write_bytes(ch, t, t, &layout::can_json(frame, &d))?;
                }
            }
            Err(_) => undecoded += 1,
        }
        Ok::<(), LogsError>(())
    };
    let mut dec = protocols::candump::Decoder::new();
    for_each_block(input, |b| {
        dec.push(b);
        while let Some(e) = dec.next_entry() {
            take(e, &mut log, &mut done)?;
        }
        Ok(())
    })?;
    if let Some(e) = dec.finish() {
        take(e, &mut log, &mut done)?;
    }
    log.finish()?;
    let s = *dec.stats();
    if s.malformed + s.overlong > 0 {
        done.notes.push(format!(
            "{}: {} lines that are not candump lines skipped",
            input.display(),
            s.malformed + s.overlong
        ));
    }
    if undecoded > 0 {
        done.notes.push(format!(
            "{undecoded} frames {} does not describe: kept raw, not decoded",
            dbc.name
        ));
    }
    Ok(done)
}

/// The link an NMEA capture's sentences are recorded under (`/nmea/capture`).
pub const NMEA_CAPTURE_LINK: &str = "capture";

/// An NMEA 0183 capture to MCAP: each line on `/nmea/capture` at the time its sentences'
/// own UTC fields give ([`super::nmea`]), read twice (the first reading finds the date and
/// the first time, so memory stays bounded).
fn nmea_to_mcap(input: &Path, out: &Path, opts: &ConvertOptions) -> Result<Converted, LogsError> {
    let mut survey = super::nmea::Survey::default();
    for_each_line(input, |l, len| {
        survey.line(l, len);
        Ok(())
    })?;
    let modified = std::fs::metadata(input)
        .and_then(|m| m.modified())
        .map_err(io_err(input))?;
    let end_ns = modified
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let mut clock = survey.clock(end_ns / 86_400_000_000_000, end_ns);
    let mut log = JsonLog::create(out)?;
    log.metadata("gateway", metadata(input, LogKind::Nmea))?;
    let topic = topics::nmea_raw(NMEA_CAPTURE_LINK);
    let mut done = Converted::default();
    let mut channel = None;
    for_each_line(input, |l, len| {
        let t = clock.line(l, len);
        if !opts.wants_time(t) || !opts.wants_topic(&topic) {
            done.filtered += 1;
            return Ok(());
        }
        let ch = match channel {
            Some(c) => c,
            None => {
                *channel.insert(log.raw_channel(&topic, layout::NMEA_ENCODING, BTreeMap::new())?)
            }
        };
        log.write_bytes(ch, t, t, l)?;
        done.written += 1;
        Ok(())
    })?;
    log.finish()?;
    done.notes.push(if clock.timed() {
        format!(
            "{}: paced by the UTC times of its {} RMC, GGA, GLL and ZDA sentences; the lines \
             between go with the timed sentence before them",
            input.display(),
            survey.timed()
        )
    } else {
        format!(
            "{}: no sentence with a UTC time (RMC, GGA, GLL, ZDA): paced by its bytes at {} \
             baud, ending at the file's modification time",
            input.display(),
            super::nmea::UNTIMED_BAUD
        )
    });
    Ok(done)
}

fn entry_ns(t: &Timestamp) -> u64 {
    t.secs.saturating_mul(1_000_000_000) + u64::from(t.nanos)
}

/// The recording's topics chosen by the filters; an error naming the filter if none is.
fn chosen_topics(
    rec: &Recording,
    opts: &ConvertOptions,
    encoding: Option<&str>,
) -> Result<BTreeSet<String>, LogsError> {
    let mut all = BTreeSet::new();
    for f in rec.files() {
        for c in f.channels().values() {
            if encoding.is_none_or(|e| c.message_encoding == e) {
                all.insert(c.topic.clone());
            }
        }
    }
    let chosen: BTreeSet<String> = all
        .iter()
        .filter(|t| opts.wants_topic(t))
        .cloned()
        .collect();
    if chosen.is_empty() {
        let what = match encoding {
            Some(e) => format!("no channel of raw {e} frames"),
            None => "no channel".to_owned(),
        };
        let filters = match (&opts.topics, &opts.exclude) {
            (None, None) => String::new(),
            (t, x) => format!(
                " matching{}{}",
                t.as_ref()
                    .map(|r| format!(" --topics {:?}", r.as_str()))
                    .unwrap_or_default(),
                x.as_ref()
                    .map(|r| format!(" without --exclude {:?}", r.as_str()))
                    .unwrap_or_default()
            ),
        };
        return Err(LogsError::Invalid(format!(
            "{what}{filters} in the recording (topics: {})",
            all.iter().cloned().collect::<Vec<_>>().join(", ")
        )));
    }
    Ok(chosen)
}

fn read_options(opts: &ConvertOptions, topics: BTreeSet<String>) -> ReadOptions {
    ReadOptions {
        start: opts.start,
        end: opts.end,
        topics: Some(topics),
    }
}

fn damage_notes(rec: &Recording, done: &mut Converted) {
    for f in rec.files() {
        for d in f.damage() {
            done.notes.push(format!("{}: {d}", f.path().display()));
        }
    }
}

fn mcap_to_mcap(
    inputs: &[PathBuf],
    out: &Path,
    opts: &ConvertOptions,
) -> Result<Converted, LogsError> {
    let rec = Recording::open(inputs)?;
    let topics = chosen_topics(&rec, opts, None)?;
    let ro = read_options(opts, topics);
    let copied = logbook::reader::copy(&rec, &ro, out)?;
    let mut done = Converted {
        written: copied.messages,
        filtered: rec.message_count().saturating_sub(copied.messages),
        notes: Vec::new(),
    };
    damage_notes(&rec, &mut done);
    Ok(done)
}

fn create(out: &Path) -> Result<std::io::BufWriter<std::fs::File>, LogsError> {
    Ok(std::io::BufWriter::new(
        std::fs::File::create(out).map_err(io_err(out))?,
    ))
}

fn mcap_to_tlog(
    inputs: &[PathBuf],
    out: &Path,
    opts: &ConvertOptions,
) -> Result<Converted, LogsError> {
    let rec = Recording::open(inputs)?;
    let topics = chosen_topics(&rec, opts, Some(layout::MAVLINK_ENCODING))?;
    let mut w = create(out)?;
    let mut done = Converted::default();
    let mut not_frames = 0u64;
    let mut buf = Vec::new();
    let mut stream = rec.messages(&read_options(opts, topics))?;
    for m in stream.by_ref() {
        let m = m?;
        if m.channel.message_encoding != layout::MAVLINK_ENCODING {
            continue;
        }
        let Ok(frame) = protocols::mavlink::FrameRef::parse_unchecked(&m.data) else {
            not_frames += 1;
            continue;
        };
        buf.clear();
        protocols::mavlink::tlog::append_record(&mut buf, m.log_time / 1000, frame);
        w.write_all(&buf).map_err(io_err(out))?;
        done.written += 1;
    }
    w.flush().map_err(io_err(out))?;
    if not_frames > 0 {
        done.notes.push(format!(
            "{not_frames} messages of raw MAVLink channels that are not one frame each: left out"
        ));
    }
    damage_notes(&rec, &mut done);
    Ok(done)
}

fn mcap_to_candump(
    inputs: &[PathBuf],
    out: &Path,
    opts: &ConvertOptions,
) -> Result<Converted, LogsError> {
    let rec = Recording::open(inputs)?;
    let topics = chosen_topics(&rec, opts, Some(layout::CAN_ENCODING))?;
    let mut w = create(out)?;
    let mut done = Converted::default();
    let mut bad = 0u64;
    let mut line = Vec::new();
    let mut stream = rec.messages(&read_options(opts, topics))?;
    for m in stream.by_ref() {
        let m = m?;
        let bus = topics::can_bus_of(&m.channel.topic).unwrap_or(&m.channel.topic);
        let (Ok(frame), Ok(interface)) = (
            protocols::candump::parse_frame(&m.data),
            protocols::candump::IfName::new(bus.as_bytes()),
        ) else {
            bad += 1;
            continue;
        };
        let nanos = (m.log_time % 1_000_000_000) as u32;
        let entry = LogEntry {
            timestamp: Timestamp {
                secs: m.log_time / 1_000_000_000,
                nanos,
                // Classic six digits, nine only for a time that needs them.
                precision: if nanos.is_multiple_of(1000) {
                    Precision::Micros
                } else {
                    Precision::Nanos
                },
            },
            interface,
            frame,
            direction: None,
        };
        line.clear();
        entry.emit(&mut line);
        w.write_all(&line).map_err(io_err(out))?;
        done.written += 1;
    }
    w.flush().map_err(io_err(out))?;
    if bad > 0 {
        done.notes.push(format!(
            "{bad} messages of raw CAN channels that are not candump frames (or whose bus name \
             is no interface name): left out"
        ));
    }
    damage_notes(&rec, &mut done);
    Ok(done)
}
