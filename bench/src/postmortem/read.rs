//! Reading a log into [`Observations`]: a gateway MCAP recording (files or folders, rotated
//! files merged in time order), a bench recording (`bench sim` / `bench run`), or a `.tlog`
//! with an optional candump log. Every reader streams (MCAP through [`logbook::Recording`], the
//! others in blocks through the `protocols` codecs), so memory grows with what the log says
//! (samples, changes, events), not with the number of messages: a valve command repeated at
//! every step is kept once.
//!
//! The gateway's topic names come from [`logbook::topics`]; the bench's from
//! [`crate::record::topics`]; CAN frames decode through the catalogue (`protocols::catalog`),
//! MAVLink through the salvage dialect first and `ardupilotmega` for any other vehicle.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

use logbook::topics::{self as gw_topics, TopicKind};
use logbook::{ReadOptions, Recording};
use protocols::can::AnyFrame;
use protocols::catalog::{self, Decoded as CanDecoded, SeqTracker, messages};
use protocols::mavlink::dialect::{self, ardupilotmega as apm, salvage};
use protocols::mavlink::{FrameRef, TlogReader};
use protocols::sensor::{Measurement, Reading};
use protocols::valve::ValveCommand;

use super::PmError;
use super::obs::{
    BoardInput, CanStats, Clock, Event, HEARTBEAT_GAP, LinkStats, Observations, QUALITY_BIN, Signal,
};
use crate::controller::{ControlOutput, ControllerEvent};
use crate::record::{FaultTransition, TimedControllerEvent, topics as bench_topics};

/// Block size of the `.tlog` and candump readers.
/// The source of a bench recording's readings (each dated by the instant it was sampled).
pub const BENCH_SENSOR: &str = "bench sensor";

const BLOCK: usize = 64 * 1024;

/// What kind of log a path is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// MCAP (a file, or a folder of them).
    Mcap,
    /// A `.tlog`.
    Tlog,
    /// A candump `-l` log.
    Candump,
}

/// The kind of `path` from its content (never its name). A folder is a folder of MCAP files.
pub fn detect(path: &Path) -> Result<Kind, PmError> {
    let meta = std::fs::metadata(path).map_err(|e| PmError::io(path, e))?;
    if meta.is_dir() {
        return Ok(Kind::Mcap);
    }
    let mut head = [0u8; 64];
    let n = {
        let mut f = std::fs::File::open(path).map_err(|e| PmError::io(path, e))?;
        let mut n = 0;
        while n < head.len() {
            match f.read(&mut head[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(PmError::io(path, e)),
            }
        }
        n
    };
    let head = &head[..n];
    if logbook::reader::is_mcap(head) {
        return Ok(Kind::Mcap);
    }
    if head.first() == Some(&b'(') && head.contains(&b'#') {
        return Ok(Kind::Candump);
    }
    // A tlog: a plausible microsecond UNIX time (2000 to 2100), then a MAVLink start byte.
    if head.len() > 9 {
        let us = u64::from_be_bytes(head[..8].try_into().unwrap_or([0; 8]));
        if (946_684_800_000_000..4_102_444_800_000_000).contains(&us)
            && matches!(head[8], 0xFD | 0xFE)
        {
            return Ok(Kind::Tlog);
        }
    }
    if head.is_empty() {
        return Err(PmError::BadInput(format!(
            "{}: the file is empty",
            path.display()
        )));
    }
    let shown: String = head
        .iter()
        .take(16)
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ");
    Err(PmError::BadInput(format!(
        "{}: not a log the post-mortem reads (MCAP, .tlog, candump -l); it starts with {shown}",
        path.display()
    )))
}

/// Sea and gas constants the readings are converted with (the scenario's).
#[derive(Debug, Clone, Copy)]
pub struct Units {
    /// Atmospheric pressure, Pa.
    pub p_atm: f64,
    /// Water density times gravity, Pa/m.
    pub rho_g: f64,
    /// The fill valve's capacity, Nm3/s (telemetry gives valve openings 0 to 1).
    pub fill_max: f64,
    /// The dump valve's capacity, Nm3/s.
    pub dump_max: f64,
}

impl Units {
    /// From a scenario.
    pub fn of(file: &plant_sim::ScenarioFile) -> Units {
        let e = &file.environment;
        Units {
            p_atm: e.atmospheric_pressure,
            rho_g: e.water_density * e.gravity,
            fill_max: file.vessel.gas.fill_max,
            dump_max: file.vessel.gas.dump_max,
        }
    }

    fn depth(&self, pressure: f64) -> f64 {
        (pressure - self.p_atm) / self.rho_g
    }
}

/// One message of any log, in log-time order.
enum Body {
    Mav { link: String, bytes: Vec<u8> },
    Can { bus: String, frame: AnyFrame },
    CanUnparsed { bus: String },
    Bench { topic: String, data: Vec<u8> },
    Status(Vec<u8>),
}

/// Reads the logs at `paths` into observations.
pub fn read(paths: &[PathBuf], units: Units) -> Result<Observations, PmError> {
    if paths.is_empty() {
        return Err(PmError::BadInput("no log given".into()));
    }
    let mut kinds = Vec::new();
    for p in paths {
        kinds.push((p.clone(), detect(p)?));
    }
    let mcap: Vec<PathBuf> = kinds
        .iter()
        .filter(|(_, k)| *k == Kind::Mcap)
        .map(|(p, _)| p.clone())
        .collect();
    if !mcap.is_empty() {
        if mcap.len() != kinds.len() {
            return Err(PmError::BadInput(
                "MCAP recordings and .tlog/candump logs cannot be read together: give one recording (MCAP files and folders), or a .tlog with at most one candump log".into(),
            ));
        }
        return read_mcap(&mcap, units);
    }
    let tlogs: Vec<&PathBuf> = kinds
        .iter()
        .filter(|(_, k)| *k == Kind::Tlog)
        .map(|(p, _)| p)
        .collect();
    let dumps: Vec<&PathBuf> = kinds
        .iter()
        .filter(|(_, k)| *k == Kind::Candump)
        .map(|(p, _)| p)
        .collect();
    if tlogs.len() > 1 || dumps.len() > 1 {
        return Err(PmError::BadInput(
            "give at most one .tlog and one candump log (merge several with `gateway convert` first)".into(),
        ));
    }
    read_text_logs(tlogs.first().copied(), dumps.first().copied(), units)
}

fn read_mcap(paths: &[PathBuf], units: Units) -> Result<Observations, PmError> {
    let rec = Recording::open(paths)?;
    let topics = rec.topics();
    let bench = topics.contains(bench_topics::CONTROL)
        || topics.iter().any(|t| t.starts_with(bench_topics::SENSORS));
    let mut wanted = BTreeSet::new();
    for t in &topics {
        let keep = match gw_topics::parse(t) {
            TopicKind::MavlinkRaw(_) | TopicKind::CanRaw(_) | TopicKind::GatewayStatus => true,
            TopicKind::Other => {
                t.starts_with(bench_topics::SENSORS)
                    || [
                        bench_topics::CONTROL,
                        bench_topics::CONTROLLER_EVENTS,
                        bench_topics::FAULTS,
                    ]
                    .contains(&t.as_str())
            }
            _ => false,
        };
        if keep {
            wanted.insert(t.clone());
        }
    }
    let mut obs = Observations {
        inputs: vec![if bench {
            format!("bench recording ({} file(s))", rec.files().len())
        } else {
            format!("MCAP recording ({} file(s))", rec.files().len())
        }],
        ..Observations::default()
    };
    if let Some(f) = rec.files().first()
        && let Ok(meta) = f.metadata()
    {
        obs.scenario_toml = meta
            .get(bench_topics::META_SCENARIO)
            .and_then(|m| m.get("toml"))
            .cloned();
    }
    let first_log = rec.time_range().map(|r| r.0).unwrap_or(0);
    let clock = if bench {
        Clock::BenchTime
    } else {
        match first_sync_mcap(&rec, &topics)? {
            Some(s) => {
                let mut d = Decoder::new(units, Clock::PlantSync, first_log, obs);
                d.first_sync = Some(s);
                return finish_mcap(&rec, wanted, d);
            }
            None => Clock::LogTime,
        }
    };
    let d = Decoder::new(units, clock, first_log, obs);
    finish_mcap(&rec, wanted, d)
}

fn finish_mcap(
    rec: &Recording,
    wanted: BTreeSet<String>,
    mut d: Decoder,
) -> Result<Observations, PmError> {
    // Each file after the first is a rotation (or a restart: the status says which).
    let starts: Vec<(u64, String)> = rec
        .files()
        .iter()
        .skip(1)
        .filter_map(|f| {
            f.time_range().map(|r| {
                (
                    r.0,
                    f.path()
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                )
            })
        })
        .collect();
    let mut next_file = 0;
    let opts = ReadOptions {
        topics: Some(wanted),
        ..ReadOptions::default()
    };
    let mut it = rec.messages(&opts)?;
    loop {
        let m = match it.next() {
            None => break,
            Some(Ok(m)) => m,
            Some(Err(e)) => {
                d.obs.damage.push(format!("reading stopped: {e}"));
                break;
            }
        };
        while next_file < starts.len() && starts[next_file].0 <= m.log_time {
            let t = d.time(starts[next_file].0);
            let name = starts[next_file].1.clone();
            d.obs
                .event(t, "recording", "file", format!("next file {name}"));
            next_file += 1;
        }
        let topic = m.channel.topic.as_str();
        let body = match gw_topics::parse(topic) {
            TopicKind::MavlinkRaw(link) => Body::Mav {
                link: link.to_string(),
                bytes: m.data,
            },
            TopicKind::CanRaw(bus) => match protocols::candump::parse_frame(&m.data) {
                Ok(frame) => Body::Can {
                    bus: bus.to_string(),
                    frame,
                },
                Err(_) => Body::CanUnparsed {
                    bus: bus.to_string(),
                },
            },
            TopicKind::GatewayStatus => Body::Status(m.data),
            _ => Body::Bench {
                topic: topic.to_string(),
                data: m.data,
            },
        };
        d.feed(m.log_time, body);
    }
    for f in rec.files() {
        for dmg in f.damage() {
            d.obs.damage.push(format!("{}: {dmg}", f.path().display()));
        }
    }
    for (path, dmg) in it.damage() {
        d.obs.damage.push(format!("{}: {dmg}", path.display()));
    }
    Ok(d.finish())
}

/// The first `Sync` on any raw CAN channel: `(log time, plant time s)`.
fn first_sync_mcap(
    rec: &Recording,
    topics: &BTreeSet<String>,
) -> Result<Option<(u64, f64)>, PmError> {
    let can: BTreeSet<String> = topics
        .iter()
        .filter(|t| matches!(gw_topics::parse(t), TopicKind::CanRaw(_)))
        .cloned()
        .collect();
    if can.is_empty() {
        return Ok(None);
    }
    let opts = ReadOptions {
        topics: Some(can),
        ..ReadOptions::default()
    };
    // Only the start of the bus is read: a Sync comes every plant step when there is one.
    for (i, m) in rec.messages(&opts)?.enumerate() {
        let Ok(m) = m else { break };
        if let Ok(AnyFrame::Classic(f)) = protocols::candump::parse_frame(&m.data)
            && let Ok(CanDecoded::Other(messages::Message::Sync(s))) = catalog::from_frame(&f)
        {
            return Ok(Some((m.log_time, s.sim_time)));
        }
        if i > 100_000 {
            break;
        }
    }
    Ok(None)
}

/// A `.tlog` and a candump log, merged in time order.
fn read_text_logs(
    tlog: Option<&PathBuf>,
    dump: Option<&PathBuf>,
    units: Units,
) -> Result<Observations, PmError> {
    let mut inputs = Vec::new();
    let mut t_stream = match tlog {
        Some(p) => {
            inputs.push(format!(".tlog {}", p.display()));
            Some(TlogStream::open(p)?)
        }
        None => None,
    };
    let mut c_stream = match dump {
        Some(p) => {
            inputs.push(format!("candump {}", p.display()));
            Some(CandumpStream::open(p)?)
        }
        None => None,
    };
    // The first Sync of the candump log sets the plant clock; the first message the zero.
    let first_sync = match dump {
        Some(p) => {
            let mut s = CandumpStream::open(p)?;
            let mut found = None;
            for _ in 0..100_000 {
                match s.next_item()? {
                    Some((
                        ns,
                        Body::Can {
                            frame: AnyFrame::Classic(f),
                            ..
                        },
                    )) => {
                        if let Ok(CanDecoded::Other(messages::Message::Sync(sy))) =
                            catalog::from_frame(&f)
                        {
                            found = Some((ns, sy.sim_time));
                            break;
                        }
                    }
                    Some(_) => {}
                    None => break,
                }
            }
            found
        }
        None => None,
    };
    let mut t_head = match &mut t_stream {
        Some(s) => s.next_item()?,
        None => None,
    };
    let mut c_head = match &mut c_stream {
        Some(s) => s.next_item()?,
        None => None,
    };
    let first = [t_head.as_ref().map(|h| h.0), c_head.as_ref().map(|h| h.0)]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(0);
    let obs = Observations {
        inputs,
        ..Observations::default()
    };
    let clock = if first_sync.is_some() {
        Clock::PlantSync
    } else {
        Clock::LogTime
    };
    let mut d = Decoder::new(units, clock, first, obs);
    d.first_sync = first_sync;
    loop {
        let take_tlog = match (&t_head, &c_head) {
            (None, None) => break,
            (Some(_), None) => true,
            (None, Some(_)) => false,
            // A tie goes to the bus: a .tlog keeps microseconds only, and a frame that shares
            // its microsecond with a Sync followed it on the gateway's clock.
            (Some(a), Some(b)) => a.0 < b.0,
        };
        if take_tlog {
            let Some((ns, body)) = t_head.take() else {
                break;
            };
            d.feed(ns, body);
            t_head = match &mut t_stream {
                Some(s) => s.next_item()?,
                None => None,
            };
        } else {
            let Some((ns, body)) = c_head.take() else {
                break;
            };
            d.feed(ns, body);
            c_head = match &mut c_stream {
                Some(s) => s.next_item()?,
                None => None,
            };
        }
    }
    if let Some(s) = &t_stream
        && s.reader.counts().skipped_bytes > 0
    {
        d.obs.damage.push(format!(
            "{}: {} bytes outside any record skipped (a truncated or damaged .tlog is read up to and around the damage)",
            s.path.display(),
            s.reader.counts().skipped_bytes
        ));
    }
    if let Some(s) = &c_stream {
        let st = s.dec.stats();
        if st.malformed + st.overlong > 0 {
            d.obs.damage.push(format!(
                "{}: {} lines that are not candump entries skipped",
                s.path.display(),
                st.malformed + st.overlong
            ));
        }
    }
    Ok(d.finish())
}

struct TlogStream {
    path: PathBuf,
    file: std::fs::File,
    reader: TlogReader,
    buf: Vec<u8>,
    eof: bool,
}

impl TlogStream {
    fn open(path: &Path) -> Result<TlogStream, PmError> {
        Ok(TlogStream {
            path: path.to_owned(),
            file: std::fs::File::open(path).map_err(|e| PmError::io(path, e))?,
            reader: TlogReader::new(),
            buf: vec![0; BLOCK],
            eof: false,
        })
    }

    fn next_item(&mut self) -> Result<Option<(u64, Body)>, PmError> {
        loop {
            if let Some(r) = self.reader.next_record() {
                return Ok(Some((
                    r.timestamp_us.saturating_mul(1000),
                    Body::Mav {
                        link: "tlog".into(),
                        bytes: r.frame.as_bytes().to_vec(),
                    },
                )));
            }
            if self.eof {
                return Ok(None);
            }
            let n = read_some(&mut self.file, &mut self.buf, &self.path)?;
            if n == 0 {
                self.eof = true;
                self.reader.finish();
            } else {
                self.reader.push(&self.buf[..n]);
            }
        }
    }
}

struct CandumpStream {
    path: PathBuf,
    file: std::fs::File,
    dec: protocols::candump::Decoder,
    buf: Vec<u8>,
    eof: bool,
}

impl CandumpStream {
    fn open(path: &Path) -> Result<CandumpStream, PmError> {
        Ok(CandumpStream {
            path: path.to_owned(),
            file: std::fs::File::open(path).map_err(|e| PmError::io(path, e))?,
            dec: protocols::candump::Decoder::new(),
            buf: vec![0; BLOCK],
            eof: false,
        })
    }

    fn next_item(&mut self) -> Result<Option<(u64, Body)>, PmError> {
        loop {
            let e = if self.eof {
                self.dec.finish()
            } else {
                self.dec.next_entry()
            };
            if let Some(e) = e {
                let ns = e.timestamp.secs * 1_000_000_000 + u64::from(e.timestamp.nanos);
                return Ok(Some((
                    ns,
                    Body::Can {
                        bus: e.interface.as_str().to_string(),
                        frame: e.frame,
                    },
                )));
            }
            if self.eof {
                return Ok(None);
            }
            let n = read_some(&mut self.file, &mut self.buf, &self.path)?;
            if n == 0 {
                self.eof = true;
            } else {
                self.dec.push(&self.buf[..n]);
            }
        }
    }
}

fn read_some(f: &mut std::fs::File, buf: &mut [u8], path: &Path) -> Result<usize, PmError> {
    loop {
        match f.read(buf) {
            Ok(n) => return Ok(n),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(PmError::io(path, e)),
        }
    }
}

/// A MAVLink message as the post-mortem uses it, from either dialect.
enum Mav {
    Heartbeat {
        custom_mode: u32,
        mavtype: u32,
        autopilot: u32,
        armed: bool,
    },
    Attitude {
        pitch: f64,
        pitch_rate: f64,
    },
    Text {
        severity: u32,
        text: String,
    },
    CommandLong {
        command: u32,
        p1: f64,
        target: (u8, u8),
    },
    CommandAck {
        command: u32,
        result: u32,
    },
    Telemetry(salvage::SALVAGE_TELEMETRY_DATA),
    Hud {
        depth: f64,
        climb: f64,
    },
}

fn text_of(t: &str) -> String {
    t.trim_end_matches('\0').trim().to_string()
}

fn mav_view(frame: FrameRef<'_>) -> Option<Mav> {
    use salvage::MavMessage as S;
    if let Ok(m) = dialect::decode_salvage(frame) {
        return Some(match m {
            S::HEARTBEAT(h) => Mav::Heartbeat {
                custom_mode: h.custom_mode,
                mavtype: h.mavtype as u32,
                autopilot: h.autopilot as u32,
                armed: h.base_mode.bits() & 128 != 0,
            },
            S::ATTITUDE(a) => Mav::Attitude {
                pitch: f64::from(a.pitch),
                pitch_rate: f64::from(a.pitchspeed),
            },
            S::STATUSTEXT(t) => Mav::Text {
                severity: t.severity as u32,
                text: text_of(t.text.to_str().unwrap_or_default()),
            },
            S::COMMAND_LONG(c) => Mav::CommandLong {
                command: c.command as u32,
                p1: f64::from(c.param1),
                target: (c.target_system, c.target_component),
            },
            S::COMMAND_ACK(a) => Mav::CommandAck {
                command: a.command as u32,
                result: a.result as u32,
            },
            S::SALVAGE_TELEMETRY(t) => Mav::Telemetry(t),
            S::VFR_HUD(v) => Mav::Hud {
                depth: -f64::from(v.alt),
                climb: f64::from(v.climb),
            },
            _ => return None,
        });
    }
    use apm::MavMessage as A;
    match dialect::decode(frame).ok()? {
        dialect::Decoded::Ardupilotmega(m) => Some(match m {
            A::HEARTBEAT(h) => Mav::Heartbeat {
                custom_mode: h.custom_mode,
                mavtype: h.mavtype as u32,
                autopilot: h.autopilot as u32,
                armed: h.base_mode.bits() & 128 != 0,
            },
            A::ATTITUDE(a) => Mav::Attitude {
                pitch: f64::from(a.pitch),
                pitch_rate: f64::from(a.pitchspeed),
            },
            A::STATUSTEXT(t) => Mav::Text {
                severity: t.severity as u32,
                text: text_of(t.text.to_str().unwrap_or_default()),
            },
            A::COMMAND_ACK(a) => Mav::CommandAck {
                command: a.command as u32,
                result: a.result as u32,
            },
            A::VFR_HUD(v) => Mav::Hud {
                depth: -f64::from(v.alt),
                climb: f64::from(v.climb),
            },
            _ => return None,
        }),
        dialect::Decoded::Salvage(_) => None,
    }
}

/// The name of a command id: the salvage dialect's, else the number.
fn command_name(id: u32) -> String {
    use protocols::mavlink::*;
    match u16::try_from(id) {
        Ok(MAV_CMD_SALVAGE_START) => "SALVAGE_START".into(),
        Ok(MAV_CMD_SALVAGE_SET_TARGET_DEPTH) => "SALVAGE_SET_TARGET_DEPTH".into(),
        Ok(MAV_CMD_SALVAGE_HOLD) => "SALVAGE_HOLD".into(),
        Ok(MAV_CMD_SALVAGE_ABORT) => "SALVAGE_ABORT".into(),
        Ok(400) => "COMPONENT_ARM_DISARM".into(),
        Ok(176) => "DO_SET_MODE".into(),
        _ => format!("command {id}"),
    }
}

fn result_name(r: u32) -> &'static str {
    match r {
        0 => "ACCEPTED",
        1 => "TEMPORARILY_REJECTED",
        2 => "DENIED",
        3 => "UNSUPPORTED",
        4 => "FAILED",
        5 => "IN_PROGRESS",
        6 => "CANCELLED",
        _ => "other",
    }
}

fn severity_name(s: u32) -> &'static str {
    [
        "EMERGENCY",
        "ALERT",
        "CRITICAL",
        "ERROR",
        "WARNING",
        "NOTICE",
        "INFO",
        "DEBUG",
    ]
    .get(s as usize)
    .copied()
    .unwrap_or("?")
}

/// ArduSub's flight modes by number (`custom_mode` of an ArduPilot submarine's heartbeat).
fn ardusub_mode(m: u32) -> String {
    match m {
        0 => "STABILIZE".into(),
        1 => "ACRO".into(),
        2 => "ALT_HOLD".into(),
        3 => "AUTO".into(),
        4 => "GUIDED".into(),
        7 => "CIRCLE".into(),
        9 => "SURFACE".into(),
        16 => "POSHOLD".into(),
        19 => "MANUAL".into(),
        20 => "MOTOR_DETECT".into(),
        21 => "SURFTRAK".into(),
        n => format!("mode {n}"),
    }
}

const TELEMETRY_ALARMS: [(u16, &str); 7] = [
    (1, "supply exhausted"),
    (2, "relief open"),
    (4, "ascent fast"),
    (8, "near surface"),
    (16, "landed"),
    (32, "sensor stale"),
    (64, "pitch limit"),
];

const PHASES: [&str; 6] = ["idle", "inflate", "ascend", "hold", "schedule", "abort"];

fn can_phase_name(p: messages::Phase) -> String {
    match p {
        messages::Phase::Inflate => "inflate".into(),
        messages::Phase::Ascend => "ascend".into(),
        messages::Phase::Hold => "hold".into(),
        messages::Phase::Schedule => "schedule".into(),
        messages::Phase::Aborted => "abort".into(),
        messages::Phase::Other(n) => format!("phase {n}"),
    }
}

/// Per-id CAN tracking.
#[derive(Default)]
struct CanTrack {
    stats: CanStats,
    seq: SeqTracker,
    last: Option<f64>,
    period: Option<f64>,
}

/// Per-source MAVLink tracking.
#[derive(Default)]
struct MavSource {
    seq: Option<u8>,
    /// The last heartbeat: analysis time and the recorder's time (ns). Gaps are measured on
    /// the recorder's clock: a board's telemetry keeps the wall clock's pace even when the plant
    /// runs faster or slower than real time.
    last_heartbeat: Option<(f64, u64)>,
    mode: Option<(u32, bool)>,
}

/// A gateway's last status: uptime, each link's (up, CRC errors), the recorder's file.
type GatewaySeen = (f64, BTreeMap<String, (bool, u64)>, Option<String>);

/// The stateful decoder fed in log-time order.
struct Decoder {
    units: Units,
    clock: Clock,
    first_log: u64,
    first_sync: Option<(u64, f64)>,
    last_sync: Option<f64>,
    obs: Observations,
    last_t: Option<f64>,
    first_t: Option<f64>,
    /// The recorder's time of the last message, ns.
    last_log: u64,
    // Candidates, chosen between in `finish`.
    depth_can: Signal,
    depth_bench: Signal,
    depth_tel: Signal,
    depth_hud: Signal,
    pitch_can: Signal,
    rate_can: Signal,
    pitch_mav: Signal,
    rate_mav: Signal,
    cmd_can: Vec<(f64, ValveCommand)>,
    cmd_bench: Vec<(f64, ValveCommand)>,
    cmd_tel: Vec<(f64, ValveCommand)>,
    phase: HashMap<&'static str, String>,
    can_alarms: [bool; 4],
    tel_alarms: u16,
    tracks: BTreeMap<(String, u32), CanTrack>,
    sources: HashMap<(String, u8, u8), MavSource>,
    gw_status: HashMap<String, GatewaySeen>,
    target_last: Option<f64>,
}

impl Decoder {
    fn new(units: Units, clock: Clock, first_log: u64, mut obs: Observations) -> Decoder {
        obs.clock = Some(clock);
        obs.utc_zero_ns = match clock {
            Clock::BenchTime => None,
            _ => Some(first_log),
        };
        Decoder {
            units,
            clock,
            first_log,
            first_sync: None,
            last_sync: None,
            obs,
            last_t: None,
            first_t: None,
            last_log: 0,
            depth_can: Signal::default(),
            depth_bench: Signal::default(),
            depth_tel: Signal::default(),
            depth_hud: Signal::default(),
            pitch_can: Signal::default(),
            rate_can: Signal::default(),
            pitch_mav: Signal::default(),
            rate_mav: Signal::default(),
            cmd_can: Vec::new(),
            cmd_bench: Vec::new(),
            cmd_tel: Vec::new(),
            phase: HashMap::new(),
            can_alarms: [false; 4],
            tel_alarms: 0,
            tracks: BTreeMap::new(),
            sources: HashMap::new(),
            gw_status: HashMap::new(),
            target_last: None,
        }
    }

    /// The analysis time of a message logged at `log_ns`.
    fn time(&self, log_ns: u64) -> f64 {
        match self.clock {
            Clock::BenchTime => log_ns as f64 * 1e-9,
            Clock::LogTime => (log_ns as f64 - self.first_log as f64) * 1e-9,
            Clock::PlantSync => match (self.last_sync, self.first_sync) {
                (Some(s), _) => s,
                (None, Some((log, sim))) => sim - (log as f64 - log_ns as f64) * 1e-9,
                (None, None) => (log_ns as f64 - self.first_log as f64) * 1e-9,
            },
        }
    }

    fn feed(&mut self, log_ns: u64, body: Body) {
        self.obs.messages += 1;
        self.last_log = self.last_log.max(log_ns);
        if let (
            Clock::PlantSync,
            Body::Can {
                frame: AnyFrame::Classic(f),
                ..
            },
        ) = (self.clock, &body)
            && f.id().raw() == 16
            && let Ok(CanDecoded::Other(messages::Message::Sync(s))) = catalog::from_frame(f)
        {
            self.last_sync = Some(s.sim_time);
        }
        let t = self.time(log_ns);
        self.first_t.get_or_insert(t);
        self.last_t = Some(self.last_t.map_or(t, |l: f64| l.max(t)));
        match body {
            Body::Mav { link, bytes } => self.mavlink(t, log_ns, &link, &bytes),
            Body::Can { bus, frame } => self.can(t, &bus, &frame),
            Body::CanUnparsed { bus } => {
                self.obs.event(
                    t,
                    &format!("CAN {bus}"),
                    "can_bad",
                    "a raw CAN record that does not parse",
                );
            }
            Body::Bench { topic, data } => self.bench(t, &topic, &data),
            Body::Status(data) => self.status(t, &data),
        }
    }

    fn bin(link: &mut LinkStats, t: f64) -> &mut (f64, u64, u64, u64) {
        let start = (t / QUALITY_BIN).floor() * QUALITY_BIN;
        if link.bins.last().is_none_or(|b| b.0 < start) {
            link.bins.push((start, 0, 0, 0));
        }
        let n = link.bins.len() - 1;
        &mut link.bins[n]
    }

    fn mavlink(&mut self, t: f64, log_ns: u64, link: &str, bytes: &[u8]) {
        let stats = self.obs.links.entry(link.to_string()).or_default();
        stats.frames += 1;
        Self::bin(stats, t).1 += 1;
        let frame = match FrameRef::parse(bytes) {
            Ok(f) => f,
            Err(_) => {
                stats.crc_errors += 1;
                Self::bin(stats, t).3 += 1;
                return;
            }
        };
        let h = frame.header();
        let src = self
            .sources
            .entry((link.to_string(), h.sysid, h.compid))
            .or_default();
        if let Some(prev) = src.seq {
            let lost = h.seq.wrapping_sub(prev).wrapping_sub(1);
            // A lost run longer than half the counter is a reordering or a restart, not a loss.
            if lost > 0 && lost < 128 {
                stats.seq_lost += u64::from(lost);
                Self::bin(stats, t).2 += u64::from(lost);
            }
        }
        src.seq = Some(h.seq);
        let who = format!("MAVLink {link} {}/{}", h.sysid, h.compid);
        let Some(view) = mav_view(frame) else { return };
        match view {
            Mav::Heartbeat {
                custom_mode,
                mavtype,
                autopilot,
                armed,
            } => {
                if let Some((last, last_ns)) = src.last_heartbeat {
                    let gap = log_ns.saturating_sub(last_ns) as f64 * 1e-9;
                    if gap > HEARTBEAT_GAP {
                        stats.heartbeat_gaps.push((last, gap));
                        self.obs.events.push(Event {
                            t: last,
                            source: who.clone(),
                            kind: "link_loss".into(),
                            text: format!(
                                "no heartbeat for {gap:.1} s of the recorder's clock (until {t:.1} s)"
                            ),
                        });
                    }
                }
                src.last_heartbeat = Some((t, log_ns));
                // Ground stations (type 6) have no mode worth a line.
                if mavtype != 6 && src.mode != Some((custom_mode, armed)) {
                    let mode = if autopilot == 3 && mavtype == 12 {
                        ardusub_mode(custom_mode)
                    } else {
                        format!("custom mode {custom_mode}")
                    };
                    let prev = src.mode;
                    src.mode = Some((custom_mode, armed));
                    if prev.is_none_or(|p| p.0 != custom_mode) {
                        self.obs.event(t, &who, "mode", format!("mode {mode}"));
                    }
                    if prev.is_none_or(|p| p.1 != armed) {
                        self.obs.event(
                            t,
                            &who,
                            if armed { "armed" } else { "disarmed" },
                            if armed { "armed" } else { "disarmed" },
                        );
                    }
                }
            }
            Mav::Attitude { pitch, pitch_rate } => {
                self.pitch_mav
                    .push("MAVLink ATTITUDE.pitch", t, pitch.to_degrees());
                self.rate_mav
                    .push("MAVLink ATTITUDE.pitchspeed", t, pitch_rate.to_degrees());
            }
            Mav::Text { severity, text } => {
                let kind = ControllerEvent::announced(&text).unwrap_or("statustext");
                self.obs.event(
                    t,
                    &format!("{who} STATUSTEXT"),
                    kind,
                    format!("[{}] {text}", severity_name(severity)),
                );
            }
            Mav::CommandLong {
                command,
                p1,
                target,
            } => {
                self.obs
                    .board_inputs
                    .push(BoardInput::Mavlink(t, bytes.to_vec()));
                self.obs.event(
                    t,
                    &who,
                    "command",
                    format!(
                        "COMMAND_LONG {} (param1 {p1}) to {}/{}",
                        command_name(command),
                        target.0,
                        target.1
                    ),
                );
                if u16::try_from(command).is_ok_and(|c| {
                    c == protocols::mavlink::MAV_CMD_SALVAGE_START
                        || c == protocols::mavlink::MAV_CMD_SALVAGE_SET_TARGET_DEPTH
                }) {
                    self.obs.target_depth.push("COMMAND_LONG param1", t, p1);
                }
            }
            Mav::CommandAck { command, result } => {
                self.obs.event(
                    t,
                    &who,
                    "ack",
                    format!(
                        "COMMAND_ACK {} {}",
                        command_name(command),
                        result_name(result)
                    ),
                );
            }
            Mav::Telemetry(tel) => self.telemetry(t, &who, &tel),
            Mav::Hud { depth, climb } => {
                self.depth_hud
                    .push("MAVLink VFR_HUD.alt (negated)", t, depth);
                self.obs
                    .ascent_board
                    .push("MAVLink VFR_HUD.climb", t, climb);
            }
        }
    }

    fn telemetry(&mut self, t: f64, who: &str, tel: &salvage::SALVAGE_TELEMETRY_DATA) {
        self.depth_tel
            .push("MAVLink SALVAGE_TELEMETRY.depth", t, f64::from(tel.depth));
        self.obs.ascent_board.push(
            "MAVLink SALVAGE_TELEMETRY.depth_rate (negated)",
            t,
            -f64::from(tel.depth_rate),
        );
        self.pitch_mav.push(
            "MAVLink SALVAGE_TELEMETRY.pitch",
            t,
            f64::from(tel.pitch).to_degrees(),
        );
        let target = f64::from(tel.target_depth);
        if self.target_last != Some(target) {
            self.target_last = Some(target);
            self.obs
                .target_depth
                .push("MAVLink SALVAGE_TELEMETRY.target_depth", t, target);
        }
        let cmd = ValveCommand {
            fill: f64::from(tel.fill_valve) * self.units.fill_max,
            dump: f64::from(tel.dump_valve) * self.units.dump_max,
        };
        if self.cmd_tel.last().is_none_or(|c| c.1 != cmd) {
            self.cmd_tel.push((t, cmd));
        }
        let phase = PHASES
            .get(tel.phase as usize)
            .map_or_else(|| format!("phase {}", tel.phase as u32), |p| p.to_string());
        self.phase_change(t, "telemetry", &format!("{who} SALVAGE_TELEMETRY"), phase);
        let bits = tel.alarms.bits();
        if bits != self.tel_alarms {
            for (bit, name) in TELEMETRY_ALARMS {
                let (was, is) = (self.tel_alarms & bit != 0, bits & bit != 0);
                if was != is {
                    self.obs.event(
                        t,
                        &format!("{who} SALVAGE_TELEMETRY"),
                        if is { "alarm_on" } else { "alarm_off" },
                        format!(
                            "SALVAGE_ALARM {name} {}",
                            if is { "raised" } else { "cleared" }
                        ),
                    );
                }
            }
            self.tel_alarms = bits;
        }
    }

    fn phase_change(&mut self, t: f64, key: &'static str, source: &str, phase: String) {
        let prev = self.phase.get(key).cloned();
        if prev.as_deref() != Some(phase.as_str()) {
            let text = match &prev {
                Some(p) => format!("phase {p} -> {phase}"),
                None => format!("phase {phase}"),
            };
            self.obs.event(t, source, "phase", text);
            self.phase.insert(key, phase);
        }
    }

    fn can(&mut self, t: f64, bus: &str, frame: &AnyFrame) {
        let id = frame.id().raw();
        let track = self.tracks.entry((bus.to_string(), id)).or_default();
        track.stats.frames += 1;
        if track.stats.frames == 1 {
            track.stats.span = (t, t);
        }
        track.stats.span.1 = t;
        if let Some(last) = track.last {
            let dt = t - last;
            match track.period {
                None if dt > 0.0 => track.period = Some(dt),
                Some(p) if dt > 0.0 && dt < 4.0 * p => track.period = Some(0.95 * p + 0.05 * dt),
                _ => {}
            }
            if let Some(p) = track.period
                && dt > (10.0 * p).max(0.1)
            {
                track.stats.gaps.push((last, dt));
            }
        }
        track.last = Some(t);
        let AnyFrame::Classic(f) = frame else { return };
        let decoded = catalog::from_frame(f);
        if matches!(decoded, Ok(CanDecoded::ValveCommand { .. })) {
            self.obs.board_answers.push((t, *f));
        } else {
            self.obs.board_inputs.push(BoardInput::Can(t, *f));
        }
        let Ok(d) = decoded else {
            return;
        };
        let src = format!("CAN {bus}");
        match d {
            CanDecoded::Measurement { measurement, seq } => {
                track.seq.observe(seq);
                if track.stats.name.is_empty() {
                    track.stats.name = measurement_name(&measurement).into();
                }
                self.measurement(t, &src, &measurement, false);
            }
            CanDecoded::ValveCommand { command, seq } => {
                track.seq.observe(seq);
                track.stats.name = "ValveCommand".into();
                if self.cmd_can.last().is_none_or(|c| c.1 != command) {
                    self.cmd_can.push((t, command));
                }
            }
            CanDecoded::Other(m) => {
                let (name, seq) = match &m {
                    messages::Message::Sync(s) => ("Sync", s.seq),
                    messages::Message::SerialMark(s) => ("SerialMark", s.seq),
                    messages::Message::ControllerStatus(s) => ("ControllerStatus", s.seq),
                    messages::Message::PlantHeartbeat(s) => ("PlantHeartbeat", s.seq),
                    messages::Message::ControllerHeartbeat(s) => ("ControllerHeartbeat", s.seq),
                    messages::Message::GatewayHeartbeat(s) => ("GatewayHeartbeat", s.seq),
                    _ => ("", 0),
                };
                if !name.is_empty() {
                    track.seq.observe(seq);
                    track.stats.name = name.into();
                }
                if let messages::Message::ControllerStatus(s) = m {
                    let source = format!("{src} ControllerStatus");
                    self.phase_change(t, "can", &source, can_phase_name(s.phase));
                    let now = [
                        s.alarm_sensor_stale,
                        s.alarm_design_failed,
                        s.alarm_supply_low,
                        s.alarm_command_limited,
                    ];
                    let names = [
                        "sensor stale",
                        "design failed",
                        "supply low",
                        "command limited",
                    ];
                    for i in 0..4 {
                        if now[i] != self.can_alarms[i] {
                            self.obs.event(
                                t,
                                &source,
                                if now[i] { "alarm_on" } else { "alarm_off" },
                                format!(
                                    "alarm {} {}",
                                    names[i],
                                    if now[i] { "raised" } else { "cleared" }
                                ),
                            );
                        }
                    }
                    self.can_alarms = now;
                }
            }
        }
    }

    fn measurement(&mut self, t: f64, src: &str, m: &Measurement, bench: bool) {
        let o = &mut self.obs;
        let name = |what: &str| format!("{src} {what}");
        match *m {
            Measurement::HullPressure { pressure } => {
                let d = self.units.depth(pressure);
                if bench {
                    self.depth_bench.push(&name("hull_pressure"), t, d);
                } else {
                    self.depth_can.push(&name("HullPressure"), t, d);
                }
            }
            Measurement::Attitude {
                pitch,
                pitch_rate,
                heave_accel,
                ..
            } => {
                self.pitch_can
                    .push(&name("attitude pitch"), t, pitch.to_degrees());
                self.rate_can
                    .push(&name("attitude pitch rate"), t, pitch_rate.to_degrees());
                o.heave_accel
                    .push(&name("attitude heave accel"), t, heave_accel);
            }
            Measurement::BagStatus { fill_fraction, .. } => {
                o.bag_fill
                    .push(&name("bag fill fraction"), t, fill_fraction);
            }
            Measurement::GasLine {
                fill_flow,
                dump_flow,
                supply_left,
            } => {
                o.fill_flow.push(&name("gas line fill flow"), t, fill_flow);
                o.dump_flow.push(&name("gas line dump flow"), t, dump_flow);
                o.supply_left
                    .push(&name("gas line supply left"), t, supply_left);
            }
            Measurement::WaterTemperature { .. } | Measurement::Inclination { .. } => {}
        }
    }

    fn bench(&mut self, t: f64, topic: &str, data: &[u8]) {
        if topic.starts_with(bench_topics::SENSORS) {
            // Dated by when the sensor sampled it (the bench records that).
            if let Ok(r) = serde_json::from_slice::<Reading>(data) {
                self.measurement(r.sampled_at.as_secs_f64(), BENCH_SENSOR, &r.value, true);
            }
        } else if topic == bench_topics::CONTROL {
            if let Ok(c) = serde_json::from_slice::<ControlOutput>(data) {
                if self.cmd_bench.last().is_none_or(|x| x.1 != c.command) {
                    self.cmd_bench.push((t, c.command));
                }
                let phase = format!("{:?}", c.phase).to_lowercase();
                self.phase_change(t, "bench", "bench controller", phase);
            }
        } else if topic == bench_topics::CONTROLLER_EVENTS {
            if let Ok(e) = serde_json::from_slice::<TimedControllerEvent>(data)
                && !matches!(e.event, ControllerEvent::Redesign { .. })
            {
                self.obs
                    .event(t, "bench controller", e.event.name(), e.event.describe().1);
            }
        } else if topic == bench_topics::FAULTS
            && let Ok(f) = serde_json::from_slice::<FaultTransition>(data)
        {
            self.obs.event(
                t,
                "bench fault injection",
                if f.active {
                    "fault_begins"
                } else {
                    "fault_ends"
                },
                format!(
                    "fault faults[{}] {}: {} {}",
                    f.index,
                    if f.active { "begins" } else { "ends" },
                    f.target,
                    f.mode
                ),
            );
        }
    }

    fn status(&mut self, t: f64, data: &[u8]) {
        let Ok(v) = serde_json::from_slice::<serde_json::Value>(data) else {
            return;
        };
        let name = v["gateway"].as_str().unwrap_or("gateway").to_string();
        let uptime = v["uptime_s"].as_f64().unwrap_or(0.0);
        let file = v["recorder"]["file"].as_str().map(str::to_string);
        let mut links = BTreeMap::new();
        if let Some(m) = v["links"].as_object() {
            for (k, l) in m {
                links.insert(
                    k.clone(),
                    (
                        l["up"].as_bool().unwrap_or(false),
                        l["bad_crc"].as_u64().unwrap_or(0),
                    ),
                );
            }
        }
        let src = format!("gateway {name}");
        let prev = self.gw_status.remove(&name);
        match &prev {
            None => self.obs.event(
                t,
                &src,
                "gateway",
                format!("gateway status: up {uptime:.0} s"),
            ),
            Some((up, ..)) if uptime + 1.0 < *up => self.obs.event(
                t,
                &src,
                "gateway_restart",
                format!("gateway restarted (uptime {up:.0} s -> {uptime:.0} s)"),
            ),
            _ => {}
        }
        if let Some((_, old_links, old_file)) = &prev {
            for (k, (up, crc)) in &links {
                let (was_up, old_crc) = old_links.get(k).copied().unwrap_or((*up, 0));
                if was_up != *up {
                    self.obs.event(
                        t,
                        &src,
                        if *up { "link_up" } else { "link_down" },
                        format!("link {k} {}", if *up { "up" } else { "down" }),
                    );
                }
                let new_crc = crc.saturating_sub(old_crc.min(*crc));
                if new_crc > 0 {
                    let stats = self.obs.links.entry(k.clone()).or_default();
                    stats.crc_errors += new_crc;
                    Self::bin(stats, t).3 += new_crc;
                }
            }
            if file.is_some() && old_file != &file {
                self.obs.event(
                    t,
                    &src,
                    "file",
                    format!("recorder writing {}", file.clone().unwrap_or_default()),
                );
            }
        }
        self.gw_status.insert(name, (uptime, links, file));
    }

    fn finish(mut self) -> Observations {
        let end = self.last_t.unwrap_or(0.0);
        self.obs.span = self.first_t.map(|s| (s, end));
        // Silences that last to the end of the log.
        for ((bus, id), tr) in &mut self.tracks {
            if let (Some(last), Some(p)) = (tr.last, tr.period)
                && end - last > (10.0 * p).max(0.1)
            {
                tr.stats.gaps.push((last, end - last));
            }
            tr.stats.seq_lost = tr.seq.lost;
            if tr.stats.name.is_empty() {
                tr.stats.name = format!("id 0x{id:03X}");
            }
            for &(start, len) in tr.stats.gaps.iter().take(20) {
                self.obs.events.push(Event {
                    t: start,
                    source: format!("CAN {bus}"),
                    kind: "can_gap".into(),
                    text: format!("{} (0x{id:03X}) silent for {len:.2} s", tr.stats.name),
                });
            }
        }
        for ((link, sysid, compid), s) in &self.sources {
            if let Some((last, last_ns)) = s.last_heartbeat {
                let gap = self.last_log.saturating_sub(last_ns) as f64 * 1e-9;
                if gap > HEARTBEAT_GAP {
                    let stats = self.obs.links.entry(link.clone()).or_default();
                    stats.heartbeat_gaps.push((last, gap));
                    self.obs.events.push(Event {
                        t: last,
                        source: format!("MAVLink {link} {sysid}/{compid}"),
                        kind: "link_loss".into(),
                        text: format!("no heartbeat for the last {gap:.1} s of the log"),
                    });
                }
            }
        }
        self.obs.can = std::mem::take(&mut self.tracks)
            .into_iter()
            .map(|(k, v)| (k, v.stats))
            .collect();
        let pick = |a: Signal, b: Signal| if a.is_empty() { b } else { a };
        let primary = pick(
            std::mem::take(&mut self.depth_can),
            std::mem::take(&mut self.depth_bench),
        );
        if primary.is_empty() {
            self.obs.depth = pick(
                std::mem::take(&mut self.depth_tel),
                std::mem::take(&mut self.depth_hud),
            );
        } else {
            self.obs.depth = primary;
            self.obs.depth_board = pick(
                std::mem::take(&mut self.depth_tel),
                std::mem::take(&mut self.depth_hud),
            );
        }
        self.obs.pitch_deg = pick(
            std::mem::take(&mut self.pitch_can),
            std::mem::take(&mut self.pitch_mav),
        );
        self.obs.pitch_rate_deg = pick(
            std::mem::take(&mut self.rate_can),
            std::mem::take(&mut self.rate_mav),
        );
        let (cmds, src) = if !self.cmd_can.is_empty() {
            (std::mem::take(&mut self.cmd_can), "CAN ValveCommand")
        } else if !self.cmd_bench.is_empty() {
            (
                std::mem::take(&mut self.cmd_bench),
                "bench /controller/output",
            )
        } else if !self.cmd_tel.is_empty() {
            (
                std::mem::take(&mut self.cmd_tel),
                "MAVLink SALVAGE_TELEMETRY fill_valve/dump_valve x valve capacity (10 Hz)",
            )
        } else {
            (Vec::new(), "")
        };
        self.obs.commands = cmds;
        self.obs.command_source = src.into();
        self.obs.sort_events();
        self.obs
    }
}

fn measurement_name(m: &Measurement) -> &'static str {
    match m {
        Measurement::HullPressure { .. } => "HullPressure",
        Measurement::Attitude { .. } => "Attitude",
        Measurement::BagStatus { .. } => "BagStatus",
        Measurement::GasLine { .. } => "GasLine",
        Measurement::WaterTemperature { .. } => "WaterTemperature",
        Measurement::Inclination { .. } => "Inclination",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str, bytes: &[u8]) -> PathBuf {
        let p = std::env::temp_dir().join(format!("pm-read-{}-{name}", std::process::id()));
        std::fs::write(&p, bytes).unwrap();
        p
    }

    #[test]
    fn kinds_come_from_the_content() {
        let dump = temp("a.log", b"(1436509052.249713) can0 044#2A366C2BBA\n");
        assert_eq!(detect(&dump).unwrap(), Kind::Candump);
        let mut tlog = 1_700_000_000_000_000u64.to_be_bytes().to_vec();
        tlog.extend_from_slice(&[0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0]);
        assert_eq!(detect(&temp("b.bin", &tlog)).unwrap(), Kind::Tlog);
        let err = detect(&temp("c.tlog", b"hello world"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("not a log") && err.contains("68 65 6c"),
            "{err}"
        );
        let err = detect(Path::new("/nonexistent/x.mcap"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/x.mcap"), "{err}");
    }

    #[test]
    fn a_candump_log_gives_depth_commands_gaps_and_plant_time() {
        let units = Units::of(&plant_sim::ScenarioFile::default());
        let mut text = String::new();
        let mut line = |ns: u64, f: protocols::dbc::Encoded| {
            let mut out = Vec::new();
            protocols::candump::emit_frame(&AnyFrame::Classic(f.frame), &mut out);
            text.push_str(&format!(
                "({}.{:06}) can0 {}\n",
                ns / 1_000_000_000,
                (ns % 1_000_000_000) / 1000,
                String::from_utf8(out).unwrap()
            ));
        };
        let base = 1_700_000_000_000_000_000u64;
        // Syncs every 100 ms of plant time carried on a wall clock running 4x slower; a depth
        // reading each step until 1.0 s, then silence; a command change at 0.5 s.
        for k in 0..30u64 {
            let sim = k as f64 * 0.1;
            let wall = base + k * 400_000_000;
            line(
                wall,
                messages::Sync {
                    step: k as u32,
                    sim_time: sim,
                    seq: (k % 16) as u8,
                }
                .encode(),
            );
            if k <= 10 {
                let p = units.p_atm + units.rho_g * 10.0;
                let m = Measurement::HullPressure { pressure: p };
                line(
                    wall + 1000,
                    catalog::measurement_to_frame(&m, k as u8).unwrap(),
                );
            }
            let fill = if k >= 5 { 0.1 } else { 0.0 };
            line(
                wall + 2000,
                catalog::command_to_frame(&ValveCommand { fill, dump: 0.0 }, k as u8),
            );
        }
        let path = temp("d.log", text.as_bytes());
        let o = read(&[path], units).unwrap();
        assert_eq!(o.clock, Some(Clock::PlantSync));
        assert_eq!(o.depth.len(), 11);
        assert!((o.depth.y[0] - 10.0).abs() < 1e-3, "{:?}", o.depth.y);
        assert!((o.depth.t[10] - 1.0).abs() < 1e-9);
        assert_eq!(o.commands.len(), 2);
        assert!((o.commands[1].0 - 0.5).abs() < 1e-9);
        assert_eq!(o.command_source, "CAN ValveCommand");
        let hp = &o.can[&("can0".to_string(), 0x110)];
        assert_eq!(hp.name, "HullPressure");
        assert_eq!(hp.frames, 11);
        assert_eq!(hp.gaps.len(), 1, "{hp:?}");
        assert!((hp.gaps[0].0 - 1.0).abs() < 1e-9 && (hp.gaps[0].1 - 1.9).abs() < 1e-6);
        assert!(
            o.events
                .iter()
                .any(|e| e.kind == "can_gap" && e.text.contains("HullPressure"))
        );
    }
}
