//! `gateway info`: what a log holds. [`Inspector`] is sans-IO (fed message by message, with
//! the times the log gives); [`describe`] drives it over files of any kind, streaming.

use super::kind::LogKind;
use super::layout;
use super::{LogsError, for_each_block};
use crate::link::MavlinkLink;
use crate::mavjson::Catalogue;
use crate::topics;
use logbook::{ReadOptions, Recording};
use protocols::can::AnyFrame;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, UNIX_EPOCH};

/// Silences longer than this are reported as gaps.
pub const GAP_NS: u64 = 1_000_000_000;
/// At most this many gaps are listed (the rest are counted).
pub const MAX_GAPS_LISTED: usize = 20;

/// One channel (an MCAP topic; a MAVLink message name in a tlog; an interface in a candump
/// log; a sentence type in an NMEA capture).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChannelStats {
    /// Message encoding.
    pub encoding: String,
    /// Schema name, if any.
    pub schema: Option<String>,
    /// Messages.
    pub count: u64,
    /// First and last time, ns.
    pub span: Option<(u64, u64)>,
}

impl ChannelStats {
    /// Mean rate over the channel's own span, Hz.
    pub fn rate_hz(&self) -> Option<f64> {
        let (a, b) = self.span?;
        (b > a && self.count > 1).then(|| (self.count - 1) as f64 / ((b - a) as f64 * 1e-9))
    }
}

/// One CAN id on one bus.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CanStats {
    /// The DBC message name, when a DBC knows the id.
    pub name: Option<String>,
    /// Frames.
    pub count: u64,
    /// First and last time, ns.
    pub span: Option<(u64, u64)>,
}

impl CanStats {
    /// Mean period, ms.
    pub fn period_ms(&self) -> Option<f64> {
        let (a, b) = self.span?;
        (b > a && self.count > 1).then(|| (b - a) as f64 * 1e-6 / (self.count - 1) as f64)
    }
}

/// One MAVLink source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SourceStats {
    /// Frames received.
    pub frames: u64,
    /// Frames missing by their sequence numbers.
    pub seq_lost: u64,
}

/// A silence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// The last time before it, ns.
    pub after_ns: u64,
    /// How long, ns.
    pub len_ns: u64,
}

/// A file of the description.
#[derive(Debug, Clone, PartialEq)]
pub struct FileInfo {
    /// The file.
    pub path: PathBuf,
    /// Its kind.
    pub kind: LogKind,
    /// Bytes.
    pub bytes: u64,
    /// How it was read (`indexed`, `scanned (no summary)`, ...).
    pub how: String,
}

/// What [`describe`] found in one recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Info {
    /// The files.
    pub files: Vec<FileInfo>,
    /// Messages (records, lines, sentences).
    pub messages: u64,
    /// Messages without a time (an NMEA capture's).
    pub untimed: u64,
    /// Messages earlier than one before them.
    pub out_of_order: u64,
    /// First and last time, ns.
    pub span: Option<(u64, u64)>,
    /// By channel.
    pub channels: BTreeMap<String, ChannelStats>,
    /// By MAVLink `(sysid, compid)`.
    pub mavlink_sources: BTreeMap<(u8, u8), SourceStats>,
    /// MAVLink frames dropped for a bad checksum.
    pub mavlink_bad_crc: u64,
    /// MAVLink frames dropped for a payload length their message cannot have.
    pub mavlink_bad_length: u64,
    /// Bytes outside any MAVLink frame.
    pub mavlink_garbage_bytes: u64,
    /// By `(bus, id, extended)`.
    pub can_ids: BTreeMap<(String, u32, bool), CanStats>,
    /// Raw CAN messages that did not parse.
    pub can_malformed: u64,
    /// NMEA sentences by address (`YXXDR`).
    pub nmea: BTreeMap<String, u64>,
    /// NMEA lines that are not sentences (bad checksum, malformed).
    pub nmea_malformed: u64,
    /// Silences longer than [`GAP_NS`] (the first [`MAX_GAPS_LISTED`]).
    pub gaps: Vec<Gap>,
    /// All such silences.
    pub gap_count: u64,
    /// The MAVLink definitions the recording was decoded with (attachment names).
    pub dialects: Vec<String>,
    /// The DBC files it was decoded with (attachment names).
    pub dbcs: Vec<String>,
    /// Damage found, said in words.
    pub damage: Vec<String>,
}

/// The sans-IO inspector: feed it messages in log order, then take the [`Info`].
pub struct Inspector {
    info: Info,
    catalogue: Catalogue,
    link: MavlinkLink,
    dbcs: BTreeMap<String, protocols::dbc::Database>,
    last: Option<u64>,
}

impl Inspector {
    /// An inspector; `catalogue` names MAVLink sources' clocks (see [`MavlinkLink`]).
    pub fn new(catalogue: Catalogue) -> Inspector {
        Inspector {
            info: Info::default(),
            catalogue,
            link: MavlinkLink::new(false),
            dbcs: BTreeMap::new(),
            last: None,
        }
    }

    /// Names the CAN ids of `bus` (`None`: every bus) through `db`.
    pub fn set_dbc(&mut self, bus: Option<&str>, db: protocols::dbc::Database) {
        self.dbcs.insert(bus.unwrap_or("").to_owned(), db);
    }

    /// Notes a file read.
    pub fn file(&mut self, f: FileInfo) {
        self.info.files.push(f);
    }

    /// Notes damage.
    pub fn damage(&mut self, what: String) {
        self.info.damage.push(what);
    }

    /// Notes a MAVLink dialect or DBC the recording names.
    pub fn decoded_with(&mut self, dialect: Option<String>, dbc: Option<String>) {
        self.info.dialects.extend(dialect);
        self.info.dbcs.extend(dbc);
    }

    /// One message on `channel`, at `t_ns` (`None`: the log has no time for it).
    pub fn message(
        &mut self,
        t_ns: Option<u64>,
        channel: &str,
        encoding: &str,
        schema: Option<&str>,
    ) {
        let info = &mut self.info;
        info.messages += 1;
        let c = info
            .channels
            .entry(channel.to_owned())
            .or_insert_with(|| ChannelStats {
                encoding: encoding.to_owned(),
                schema: schema.map(str::to_owned),
                ..Default::default()
            });
        c.count += 1;
        let Some(t) = t_ns else {
            info.untimed += 1;
            return;
        };
        c.span = Some(widen(c.span, t));
        info.span = Some(widen(info.span, t));
        match self.last {
            Some(last) if t < last => info.out_of_order += 1,
            Some(last) => {
                if t - last > GAP_NS {
                    info.gap_count += 1;
                    if info.gaps.len() < MAX_GAPS_LISTED {
                        info.gaps.push(Gap {
                            after_ns: last,
                            len_ns: t - last,
                        });
                    }
                }
                self.last = Some(t);
            }
            None => self.last = Some(t),
        }
    }

    /// One raw MAVLink frame (as a `.tlog` record or a raw MCAP message holds it).
    pub fn mavlink_frame(&mut self, t_ns: u64, bytes: &[u8]) {
        self.link
            .push_datagram(bytes, t_ns, &self.catalogue, |_| {});
    }

    /// One CAN frame seen on `bus` at `t_ns`.
    pub fn can_frame(&mut self, t_ns: Option<u64>, bus: &str, frame: &AnyFrame) {
        let id = frame.id();
        let key = (bus.to_owned(), id.raw(), id.is_extended());
        let name = match frame {
            AnyFrame::Classic(f) => self
                .dbcs
                .get(bus)
                .or_else(|| self.dbcs.get(""))
                .and_then(|db| db.message(f.id()))
                .map(|m| m.name.clone()),
            AnyFrame::Fd(_) => None,
        };
        let c = self.info.can_ids.entry(key).or_default();
        c.count += 1;
        if c.name.is_none() {
            c.name = name;
        }
        if let Some(t) = t_ns {
            c.span = Some(widen(c.span, t));
        }
    }

    /// A raw CAN message (compact candump text) on `bus`.
    pub fn can_text(&mut self, t_ns: u64, bus: &str, text: &[u8]) {
        match protocols::candump::parse_frame(text) {
            Ok(f) => self.can_frame(Some(t_ns), bus, &f),
            Err(_) => self.info.can_malformed += 1,
        }
    }

    /// One NMEA line; `Some(address)` if it is a sentence.
    pub fn nmea_line(&mut self, line: &[u8]) -> Option<String> {
        match protocols::nmea::Sentence::parse(line) {
            Ok(s) => {
                let a = s.address().to_owned();
                *self.info.nmea.entry(a.clone()).or_insert(0) += 1;
                Some(a)
            }
            Err(_) => {
                self.info.nmea_malformed += 1;
                None
            }
        }
    }

    /// The description.
    pub fn finish(mut self) -> Info {
        let scan = self.link.scan_counts();
        self.info.mavlink_bad_crc = scan.bad_crc;
        self.info.mavlink_bad_length = scan.bad_length;
        self.info.mavlink_garbage_bytes = scan.garbage_bytes;
        self.info.mavlink_sources = self
            .link
            .sources()
            .map(|(k, c)| {
                (
                    k,
                    SourceStats {
                        frames: c.frames,
                        seq_lost: c.seq_lost,
                    },
                )
            })
            .collect();
        self.info.dialects.sort();
        self.info.dialects.dedup();
        self.info.dbcs.sort();
        self.info.dbcs.dedup();
        self.info
    }
}

fn widen(span: Option<(u64, u64)>, t: u64) -> (u64, u64) {
    match span {
        None => (t, t),
        Some((a, b)) => (a.min(t), b.max(t)),
    }
}

/// A DBC for naming CAN ids, given on the command line.
pub struct DbcArg {
    /// Its file name, as the description shows it.
    pub name: String,
    /// The catalogue.
    pub db: protocols::dbc::Database,
}

/// Describes the logs at `paths`: the MCAP files among them (folders: every MCAP file in them)
/// as one recording, every other log on its own. Every file is recognised from its content
/// before anything is read.
pub fn describe(paths: &[PathBuf], dbc: Option<&DbcArg>) -> Result<Vec<Info>, LogsError> {
    let mut mcaps = Vec::new();
    let mut others = Vec::new();
    for p in paths {
        if p.is_dir() {
            let inside = logbook::reader::expand(std::slice::from_ref(p))?;
            if inside.is_empty() {
                return Err(LogsError::Invalid(format!(
                    "{}: no MCAP file in this folder",
                    p.display()
                )));
            }
            mcaps.extend(inside);
            continue;
        }
        match super::detect(p)? {
            LogKind::Mcap => mcaps.push(p.clone()),
            k => others.push((p.clone(), k)),
        }
    }
    let mut out = Vec::new();
    let catalogue = Catalogue::load().map_err(|e| LogsError::Invalid(e.to_string()))?;
    if !mcaps.is_empty() {
        out.push(describe_mcap(&mcaps, catalogue.clone(), dbc)?);
    }
    for (p, k) in others {
        let mut ins = Inspector::new(catalogue.clone());
        if let Some(d) = dbc {
            ins.set_dbc(None, d.db.clone());
            ins.decoded_with(None, Some(d.name.clone()));
        }
        let bytes = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        let how = match k {
            LogKind::Tlog => read_tlog(&p, &mut ins)?,
            LogKind::Candump => read_candump(&p, &mut ins)?,
            LogKind::Nmea => read_nmea(&p, &mut ins)?,
            LogKind::Mcap => unreachable!("MCAP files are described together"),
        };
        ins.file(FileInfo {
            path: p,
            kind: k,
            bytes,
            how,
        });
        out.push(ins.finish());
    }
    Ok(out)
}

fn describe_mcap(
    paths: &[PathBuf],
    catalogue: Catalogue,
    dbc: Option<&DbcArg>,
) -> Result<Info, LogsError> {
    let rec = Recording::open(paths)?;
    let mut ins = Inspector::new(catalogue);
    if let Some(d) = dbc {
        ins.set_dbc(None, d.db.clone());
        ins.decoded_with(None, Some(d.name.clone()));
    }
    for f in rec.files() {
        ins.file(FileInfo {
            path: f.path().to_owned(),
            kind: LogKind::Mcap,
            bytes: f.len(),
            how: match f.layout() {
                logbook::Layout::Indexed => "indexed".into(),
                logbook::Layout::Scanned => "no summary: indexed by a forward scan".into(),
                logbook::Layout::Linear => "messages outside chunks: read in file order".into(),
            },
        });
        for d in f.damage() {
            ins.damage(format!("{}: {d}", f.path().display()));
        }
        for (name, media, data) in f.attachments()? {
            if layout::is_mavlink_attachment(&name) || media == layout::MAVLINK_XML_MEDIA {
                ins.decoded_with(Some(name), None);
            } else if media.contains("dbc") || name.ends_with(".dbc") {
                if dbc.is_none()
                    && let Ok(db) = std::str::from_utf8(&data)
                        .map_err(|e| e.to_string())
                        .and_then(|t| protocols::dbc::Database::parse(t).map_err(|e| e.to_string()))
                {
                    // `can/<bus>/<file>` names the bus it decoded.
                    let bus = layout::dbc_attachment_bus(&name).map(str::to_owned);
                    ins.set_dbc(bus.as_deref(), db);
                }
                ins.decoded_with(None, Some(name));
            }
        }
    }
    let mut stream = rec.messages(&ReadOptions::default())?;
    for m in stream.by_ref() {
        let m = m?;
        let c = &m.channel;
        ins.message(
            Some(m.log_time),
            &c.topic,
            &c.message_encoding,
            c.schema.as_ref().map(|s| s.name.as_str()),
        );
        match c.message_encoding.as_str() {
            layout::MAVLINK_ENCODING => ins.mavlink_frame(m.log_time, &m.data),
            layout::CAN_ENCODING => {
                let bus = topics::can_bus_of(&c.topic).unwrap_or(&c.topic);
                ins.can_text(m.log_time, bus, &m.data);
            }
            layout::NMEA_ENCODING => {
                ins.nmea_line(&m.data);
            }
            _ => {}
        }
    }
    for (p, d) in stream.damage() {
        ins.damage(format!("{}: {d}", p.display()));
    }
    Ok(ins.finish())
}

/// The name a tlog's channel has: the message's name, else its id.
fn mavlink_channel(id: u32) -> String {
    match protocols::mavlink::known::lookup(id) {
        Some(k) => k.name.to_owned(),
        None => format!("message id {id}"),
    }
}

fn read_tlog(path: &Path, ins: &mut Inspector) -> Result<String, LogsError> {
    let mut reader = protocols::mavlink::TlogReader::new();
    let drain = |reader: &mut protocols::mavlink::TlogReader, ins: &mut Inspector| {
        while let Some(r) = reader.next_record() {
            let t = r.timestamp_us.saturating_mul(1000);
            ins.message(Some(t), &mavlink_channel(r.frame.msgid()), "mavlink", None);
            ins.mavlink_frame(t, r.frame.as_bytes());
        }
    };
    for_each_block(path, |b| {
        reader.push(b);
        drain(&mut reader, ins);
        Ok(())
    })?;
    reader.finish();
    drain(&mut reader, ins);
    let c = reader.counts();
    if c.skipped_bytes > 0 {
        ins.damage(format!(
            "{}: {} bytes outside any record skipped",
            path.display(),
            c.skipped_bytes
        ));
    }
    Ok(format!("{} records", c.records))
}

fn read_candump(path: &Path, ins: &mut Inspector) -> Result<String, LogsError> {
    let mut dec = protocols::candump::Decoder::new();
    let take = |e: protocols::candump::LogEntry, ins: &mut Inspector| {
        let t = e.timestamp.secs.saturating_mul(1_000_000_000) + u64::from(e.timestamp.nanos);
        let bus = e.interface.as_str();
        ins.message(Some(t), bus, "candump", None);
        ins.can_frame(Some(t), bus, &e.frame);
    };
    for_each_block(path, |b| {
        dec.push(b);
        while let Some(e) = dec.next_entry() {
            take(e, ins);
        }
        Ok(())
    })?;
    if let Some(e) = dec.finish() {
        take(e, ins);
    }
    let s = *dec.stats();
    if s.malformed + s.overlong > 0 {
        ins.damage(format!(
            "{}: {} lines that are not candump lines skipped",
            path.display(),
            s.malformed + s.overlong
        ));
    }
    Ok(format!("{} lines", s.decoded))
}

fn read_nmea(path: &Path, ins: &mut Inspector) -> Result<String, LogsError> {
    let mut lines = 0u64;
    let mut survey = super::nmea::Survey::default();
    super::for_each_line(path, |l, len| {
        lines += 1;
        survey.line(l, len);
        if let Some(a) = ins.nmea_line(l) {
            ins.message(None, &a, "nmea0183", None);
        }
        Ok(())
    })?;
    Ok(match survey.timed() {
        0 => format!("{lines} lines, no timestamps and no sentence with a UTC time"),
        n => format!("{lines} lines, no timestamps; {n} sentences with a UTC time pace it"),
    })
}

fn utc(ns: u64) -> String {
    humantime::format_rfc3339_millis(UNIX_EPOCH + Duration::from_nanos(ns)).to_string()
}

fn size(bytes: u64) -> String {
    match bytes {
        b if b >= 1 << 30 => format!("{:.2} GiB", b as f64 / (1u64 << 30) as f64),
        b if b >= 1 << 20 => format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64),
        b if b >= 1 << 10 => format!("{:.1} KiB", b as f64 / 1024.0),
        b => format!("{b} B"),
    }
}

impl std::fmt::Display for Info {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut s = String::new();
        for file in &self.files {
            let _ = writeln!(
                s,
                "{}: {}, {}, {}",
                file.path.display(),
                file.kind,
                size(file.bytes),
                file.how
            );
        }
        match self.span {
            Some((a, b)) => {
                let _ = writeln!(s, "start      {}", utc(a));
                let _ = writeln!(s, "end        {}", utc(b));
                let _ = writeln!(s, "duration   {:.3} s", (b - a) as f64 * 1e-9);
            }
            None => {
                let _ = writeln!(s, "start      unknown (no timestamps)");
            }
        }
        let _ = write!(s, "messages   {}", self.messages);
        if self.untimed > 0 {
            let _ = write!(s, " ({} without a time)", self.untimed);
        }
        if self.out_of_order > 0 {
            let _ = write!(s, " ({} earlier than one before them)", self.out_of_order);
        }
        s.push('\n');
        let width = self.channels.keys().map(|k| k.len()).max().unwrap_or(0);
        let _ = writeln!(s, "channels   (messages, rate)");
        for (name, c) in &self.channels {
            let kind = match &c.schema {
                Some(schema) => format!("{} {schema}", c.encoding),
                None => c.encoding.clone(),
            };
            let rate = c
                .rate_hz()
                .map(|r| format!("{r:.2} Hz"))
                .unwrap_or_else(|| "-".into());
            let _ = writeln!(s, "  {name:width$}  {:>9}  {rate:>11}  {kind}", c.count);
        }
        if !self.mavlink_sources.is_empty() || self.mavlink_bad_crc > 0 {
            let _ = writeln!(
                s,
                "MAVLink sources (sysid/compid: frames, lost by sequence)"
            );
            for ((sys, comp), src) in &self.mavlink_sources {
                let total = src.frames + src.seq_lost;
                let pct = if total > 0 {
                    100.0 * src.seq_lost as f64 / total as f64
                } else {
                    0.0
                };
                let _ = writeln!(
                    s,
                    "  {sys}/{comp}  {} frames, {} lost ({pct:.2} %)",
                    src.frames, src.seq_lost
                );
            }
            let _ = writeln!(
                s,
                "  CRC errors {}, bad lengths {}, bytes outside frames {}",
                self.mavlink_bad_crc, self.mavlink_bad_length, self.mavlink_garbage_bytes
            );
        }
        if !self.can_ids.is_empty() {
            let _ = writeln!(s, "CAN ids (bus id name: frames, period)");
            for ((bus, id, ext), c) in &self.can_ids {
                let id = if *ext {
                    format!("{id:08X}")
                } else {
                    format!("{id:03X}")
                };
                let period = c
                    .period_ms()
                    .map(|p| format!("{p:.2} ms"))
                    .unwrap_or_else(|| "-".into());
                let _ = writeln!(
                    s,
                    "  {bus} {id} {:16}  {:>9}  {period:>11}",
                    c.name.as_deref().unwrap_or("?"),
                    c.count
                );
            }
        }
        if self.can_malformed > 0 {
            let _ = writeln!(
                s,
                "  raw CAN messages that do not parse: {}",
                self.can_malformed
            );
        }
        if !self.nmea.is_empty() || self.nmea_malformed > 0 {
            let _ = writeln!(s, "NMEA sentences");
            for (a, n) in &self.nmea {
                let _ = writeln!(s, "  {a}  {n}");
            }
            if self.nmea_malformed > 0 {
                let _ = writeln!(s, "  malformed or bad checksum: {}", self.nmea_malformed);
            }
        }
        if self.gap_count > 0 {
            let _ = writeln!(s, "gaps longer than 1 s: {}", self.gap_count);
            for g in &self.gaps {
                let _ = writeln!(
                    s,
                    "  after {}: {:.3} s",
                    utc(g.after_ns),
                    g.len_ns as f64 * 1e-9
                );
            }
        } else {
            let _ = writeln!(s, "gaps longer than 1 s: none");
        }
        let list = |v: &[String]| {
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        let _ = writeln!(s, "MAVLink definitions: {}", list(&self.dialects));
        let _ = writeln!(s, "DBC: {}", list(&self.dbcs));
        if self.damage.is_empty() {
            let _ = writeln!(s, "damage: none");
        } else {
            let _ = writeln!(s, "damage:");
            for d in &self.damage {
                let _ = writeln!(s, "  {d}");
            }
        }
        f.write_str(&s)
    }
}
