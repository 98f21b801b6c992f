//! The input drivers: thin tokio tasks around the sans-IO decoders. Each provides its open and
//! its session (a `supervisor::Driver`); the [supervisor](crate::supervisor) reopens a port that
//! vanishes, with the back-off, and reports the link in the health; the tasks end only when
//! cancelled.

use crate::cancel::Cancel;
use crate::clock::now_ns;
use crate::config::{CanInput, MavlinkSerial, MavlinkTcp, MavlinkUdp, NmeaSerial};
use crate::hub::ToHub;
use crate::keys::{self, chunk};
use crate::link::MavlinkLink;
use crate::logs::layout;
use crate::outputs::{Outputs, Sink};
use crate::queue::QueueRx;
use crate::route::LinkId;
use crate::supervisor::{Driver, Ended, supervise};
use crate::topics;
use crate::trust::{Gate, Origin, Verdict};
use protocols::mavlink::RawFrame;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::mpsc;

/// A MAVLink link's connection to the [hub](crate::hub): where its frames go, and the queue of
/// frames the router has for it.
pub struct HubPort {
    /// The link's id in the router.
    pub id: LinkId,
    /// To the hub.
    pub tx: mpsc::Sender<ToHub>,
    /// Frames to write on the link.
    pub rx: QueueRx,
    /// What the link believes of what it receives (checked before anything is published).
    pub gate: Gate,
}

/// A link's gate counts into its health entry.
pub(crate) fn gate_health(l: &mut crate::health::LinkStatus, gate: &Gate) {
    let (refused, not_board) = gate.refused();
    l.refused = refused;
    l.refused_not_board = not_board;
    if gate.is_signed() {
        l.signing
            .get_or_insert_default()
            .set_incoming(&gate.signing_counts());
    }
}

async fn recv_opt(rx: Option<&mut QueueRx>) -> Option<RawFrame> {
    match rx {
        Some(r) => r.recv().await,
        None => std::future::pending().await,
    }
}
use transport::CanInterface;

/// Feeds `link` from `io` until EOF, an error, or (when `probe` is set) no valid frame within
/// the probe time. Returns why it stopped.
#[allow(clippy::too_many_arguments)]
async fn pump<R: AsyncRead + Unpin>(
    io: &mut R,
    mut writer: Option<&mut (dyn AsyncWrite + Unpin + Send)>,
    hub: Option<&mut HubPort>,
    link: &mut MavlinkLink,
    sink: &mut Sink,
    name: &str,
    kind: &'static str,
    probe: Option<Duration>,
) -> Stop {
    let mut buf = vec![0u8; 16 * 1024];
    let started = tokio::time::Instant::now();
    let catalogue = sink.outputs().catalogue.clone();
    let health = sink.outputs().health.clone();
    let mut any_frame = false;
    let (hub_tx, mut hub_rx, mut gate) = match hub {
        Some(h) => (
            Some((h.id, h.tx.clone())),
            Some(&mut h.rx),
            Some(&mut h.gate),
        ),
        None => (None, None, None),
    };
    let mut got: Vec<(RawFrame, Origin)> = Vec::new();
    loop {
        let read = tokio::select! {
            r = io.read(&mut buf) => r,
            Some(f) = recv_opt(hub_rx.as_deref_mut()), if writer.is_some() => {
                if let Some(w) = writer.as_mut() {
                    // A port that takes nothing (flow control stuck) holds this write, not the
                    // hub (its queue drops for it); cancellation still ends the link (the
                    // supervisor drops the session).
                    if let Err(e) = w.write_all(f.as_bytes()).await {
                        return Stop::Closed(format!("writing: {e}"));
                    }
                }
                continue;
            }
            _ = tokio::time::sleep_until(started + probe.unwrap_or(Duration::ZERO)), if probe.is_some() && !any_frame => {
                return Stop::NoFrames;
            }
        };
        let n = match read {
            Ok(0) => return Stop::Closed("end of file".into()),
            Ok(n) => n,
            Err(e) => return Stop::Closed(e.to_string()),
        };
        let rx = now_ns();
        let mut frames = 0u64;
        let mut admitted = 0u64;
        link.push(&buf[..n], rx, &catalogue, |f| {
            frames += 1;
            // The gate first: nothing refused is published, logged as genuine or routed.
            match gate
                .as_deref_mut()
                .map(|g| g.admit(f.frame, f.rx_ns / 1000))
            {
                None => {
                    sink.mavlink(&f);
                    admitted += 1;
                }
                Some(Verdict::Accepted(o)) => {
                    sink.mavlink(&f);
                    got.push((f.frame.to_owned(), o));
                    admitted += 1;
                }
                Some(Verdict::Refused(r)) => sink.refused(&f, r),
            }
        });
        // The probe locks on this rate: its "no valid frames at N baud" no longer holds.
        let locked_now = frames > 0 && !any_frame && probe.is_some();
        if frames > 0 {
            any_frame = true;
        }
        if let Some((id, tx)) = &hub_tx {
            for (f, o) in got.drain(..) {
                let _ = tx.send(ToHub::Frame(*id, f, o)).await;
            }
        }
        let counts = link.scan_counts();
        let undecoded = link.undecoded();
        let sources: Vec<_> = link.sources().collect();
        let gate = gate.as_deref();
        let max_sources = sink.outputs().limits.status_sources;
        let mut left_out = 0;
        health.link(name, kind, |l| {
            l.bytes += n as u64;
            l.frames += frames;
            if admitted > 0 {
                l.last_frame_ns = rx;
            }
            if let Some(g) = gate {
                gate_health(l, g);
            }
            if locked_now {
                l.last_error = None;
            }
            l.bad_crc = counts.bad_crc;
            l.malformed = counts.bad_length;
            l.garbage_bytes = counts.garbage_bytes;
            l.undecoded = undecoded;
            left_out = crate::health::set_sources(l, sources, max_sources);
        });
        health.over_limit(crate::health::Limit::StatusSources, left_out);
    }
}

enum Stop {
    NoFrames,
    Closed(String),
}

/// Opens a serial port at `baud`; the error as the health shows it.
fn open_serial(path: &std::path::Path, baud: u32) -> Result<tokio_serial::SerialStream, String> {
    tokio_serial::SerialStream::open(&tokio_serial::new(path.to_string_lossy(), baud))
        .map_err(|e| format!("opening {}: {e}", path.display()))
}

/// MAVLink on a serial port: opened at each configured baud rate in turn until valid frames
/// arrive (the probe), then read until the port fails, then reopened with backoff.
pub async fn mavlink_serial(
    cfg: MavlinkSerial,
    out: Outputs,
    hub: Option<HubPort>,
    cancel: Cancel,
) {
    let sink = mavlink_sink(&out, &cfg.name);
    let bauds = cfg.baud.list();
    let driver = SerialDriver {
        locked: bauds.len() == 1,
        bauds,
        which: 0,
        link: MavlinkLink::new(true),
        sink,
        hub,
        cfg,
    };
    supervise(driver, out.health.clone(), cancel).await;
}

struct SerialDriver {
    cfg: MavlinkSerial,
    sink: Sink,
    hub: Option<HubPort>,
    link: MavlinkLink,
    bauds: Vec<u32>,
    /// The baud rate tried: `bauds[which % bauds.len()]`.
    which: usize,
    /// A baud rate carried valid frames: no more probing.
    locked: bool,
}

impl SerialDriver {
    fn baud(&self) -> u32 {
        self.bauds[self.which % self.bauds.len()]
    }
}

impl Driver for SerialDriver {
    type Link = tokio_serial::SerialStream;
    const KIND: &'static str = "mavlink_serial";

    fn name(&self) -> &str {
        &self.cfg.name
    }

    async fn open(&mut self) -> Result<Self::Link, String> {
        open_serial(&self.cfg.path, self.baud())
    }

    fn opened(&self, l: &mut crate::health::LinkStatus) {
        l.baud = Some(self.baud());
    }

    async fn session(&mut self, port: Self::Link) -> Ended {
        self.link.reset_stream();
        let probe = (!self.locked).then(|| Duration::from_millis(self.cfg.probe_ms));
        let before = self.link.scan_counts().frames();
        let (mut rd, mut wr) = tokio::io::split(port);
        let stop = pump(
            &mut rd,
            Some(&mut wr),
            self.hub.as_mut(),
            &mut self.link,
            &mut self.sink,
            &self.cfg.name,
            Self::KIND,
            probe,
        )
        .await;
        let carried = self.link.scan_counts().frames() > before;
        if carried {
            self.locked = true;
        }
        match stop {
            Stop::NoFrames => {
                let baud = self.baud();
                self.which += 1;
                Ended::Again(format!("no valid frames at {baud} baud"))
            }
            Stop::Closed(why) => Ended::Lost {
                why: format!("{}: {why}", self.cfg.path.display()),
                reset: carried,
            },
        }
    }
}

/// The sink of a MAVLink input: its raw frames on its `mavlink_raw` topic and key.
fn mavlink_sink(out: &Outputs, name: &str) -> Sink {
    Sink::new(
        out.clone(),
        name,
        topics::mavlink_raw(name),
        layout::MAVLINK_ENCODING,
    )
}

/// MAVLink datagrams on a bound UDP socket; with a hub port, a link of the router whose frames
/// go to the address the last datagram with an admitted frame came from (garbage, or a frame
/// the link's gate refuses, teaches nothing: whoever sends it receives nothing).
pub async fn mavlink_udp(cfg: MavlinkUdp, out: Outputs, hub: Option<HubPort>, cancel: Cancel) {
    let driver = UdpDriver {
        sink: mavlink_sink(&out, &cfg.name),
        link: MavlinkLink::new(true),
        out: out.clone(),
        hub,
        cfg,
    };
    supervise(driver, out.health, cancel).await;
}

struct UdpDriver {
    cfg: MavlinkUdp,
    out: Outputs,
    sink: Sink,
    hub: Option<HubPort>,
    link: MavlinkLink,
}

impl Driver for UdpDriver {
    type Link = tokio::net::UdpSocket;
    const KIND: &'static str = "mavlink_udp";

    fn name(&self) -> &str {
        &self.cfg.name
    }

    async fn open(&mut self) -> Result<Self::Link, String> {
        tokio::net::UdpSocket::bind(self.cfg.listen)
            .await
            .map_err(|e| format!("binding {}: {e}", self.cfg.listen))
    }

    /// Never ends: a bound datagram socket is not lost.
    async fn session(&mut self, sock: Self::Link) -> Ended {
        const KIND: &str = UdpDriver::KIND;
        let UdpDriver {
            cfg,
            out,
            sink,
            hub,
            link,
        } = self;
        let catalogue = out.catalogue.clone();
        let mut buf = vec![0u8; 65536];
        let mut peer: Option<std::net::SocketAddr> = None;
        let mut got: Vec<(RawFrame, Origin)> = Vec::new();
        loop {
            let (hub_id, hub_tx, hub_rx, mut gate) = match hub.as_mut() {
                Some(h) => (
                    Some(h.id),
                    Some(h.tx.clone()),
                    Some(&mut h.rx),
                    Some(&mut h.gate),
                ),
                None => (None, None, None, None),
            };
            let r = tokio::select! {
                r = sock.recv_from(&mut buf) => r,
                Some(f) = recv_opt(hub_rx) => {
                    let sent = match peer {
                        Some(to) => sock.send_to(f.as_bytes(), to).await.map(|_| ()),
                        None => Err(std::io::Error::other("no peer has sent a datagram yet")),
                    };
                    if let Err(e) = sent {
                        let msg = format!("sending: {e}");
                        out.health.link(&cfg.name, KIND, |l| {
                            l.forward_dropped += 1;
                            l.last_error = Some(msg);
                        });
                    }
                    continue;
                }
            };
            let (n, from) = match r {
                Ok(x) => x,
                Err(e) => {
                    let msg = e.to_string();
                    out.health
                        .link(&cfg.name, KIND, |l| l.last_error = Some(msg));
                    continue;
                }
            };
            let rx = now_ns();
            let mut frames = 0;
            let mut admitted = 0u64;
            link.push_datagram(&buf[..n], rx, &catalogue, |f| {
                frames += 1;
                // The gate first: nothing refused is published, logged as genuine or routed.
                match gate
                    .as_deref_mut()
                    .map(|g| g.admit(f.frame, f.rx_ns / 1000))
                {
                    None => {
                        sink.mavlink(&f);
                        admitted += 1;
                    }
                    Some(Verdict::Accepted(o)) => {
                        sink.mavlink(&f);
                        got.push((f.frame.to_owned(), o));
                        admitted += 1;
                    }
                    Some(Verdict::Refused(r)) => sink.refused(&f, r),
                }
            });
            if admitted > 0 {
                peer = Some(from);
            }
            if let (Some(id), Some(tx)) = (hub_id, &hub_tx) {
                for (f, o) in got.drain(..) {
                    let _ = tx.send(ToHub::Frame(id, f, o)).await;
                }
            }
            let counts = link.scan_counts();
            let sources: Vec<_> = link.sources().collect();
            let gate = gate.as_deref();
            let max_sources = out.limits.status_sources;
            let mut left_out = 0;
            out.health.link(&cfg.name, KIND, |l| {
                l.bytes += n as u64;
                l.frames += frames;
                if admitted > 0 {
                    l.last_frame_ns = rx;
                }
                if let Some(g) = gate {
                    gate_health(l, g);
                }
                l.bad_crc = counts.bad_crc;
                l.malformed = counts.bad_length;
                l.garbage_bytes = counts.garbage_bytes;
                left_out = crate::health::set_sources(l, sources, max_sources);
            });
            out.health
                .over_limit(crate::health::Limit::StatusSources, left_out);
        }
    }
}

/// MAVLink from a TCP server, reconnected with backoff; with a hub port, a link of the router
/// (read and written).
pub async fn mavlink_tcp(cfg: MavlinkTcp, out: Outputs, hub: Option<HubPort>, cancel: Cancel) {
    let driver = TcpDriver {
        sink: mavlink_sink(&out, &cfg.name),
        link: MavlinkLink::new(true),
        hub,
        cfg,
    };
    supervise(driver, out.health, cancel).await;
}

struct TcpDriver {
    cfg: MavlinkTcp,
    sink: Sink,
    hub: Option<HubPort>,
    link: MavlinkLink,
}

impl Driver for TcpDriver {
    type Link = tokio::net::TcpStream;
    const KIND: &'static str = "mavlink_tcp";

    fn name(&self) -> &str {
        &self.cfg.name
    }

    async fn open(&mut self) -> Result<Self::Link, String> {
        tokio::net::TcpStream::connect(self.cfg.connect)
            .await
            .map_err(|e| format!("connecting {}: {e}", self.cfg.connect))
    }

    /// Until the connection ends; a connection that was made starts the back-off again.
    async fn session(&mut self, mut s: Self::Link) -> Ended {
        self.link.reset_stream();
        let (mut rd, mut wr) = s.split();
        let why = match pump(
            &mut rd,
            Some(&mut wr),
            self.hub.as_mut(),
            &mut self.link,
            &mut self.sink,
            &self.cfg.name,
            Self::KIND,
            None,
        )
        .await
        {
            Stop::Closed(why) => why,
            // Not returned: there is no probe.
            Stop::NoFrames => "no valid frames".into(),
        };
        Ended::Lost { why, reset: true }
    }
}

/// A CAN bus on any transport address, decoded through a DBC file.
pub async fn can(cfg: CanInput, dbc: protocols::dbc::Database, out: Outputs, cancel: Cancel) {
    let driver = CanDriver {
        sink: Sink::new(
            out.clone(),
            &cfg.name,
            topics::can_raw(&cfg.name),
            layout::CAN_ENCODING,
        ),
        raw_key: out.keys.can_raw(&cfg.name),
        out: out.clone(),
        dbc,
        cfg,
    };
    supervise(driver, out.health, cancel).await;
}

struct CanDriver {
    cfg: CanInput,
    dbc: protocols::dbc::Database,
    out: Outputs,
    sink: Sink,
    raw_key: String,
}

impl Driver for CanDriver {
    type Link = transport::CanBus;
    const KIND: &'static str = "can";

    fn name(&self) -> &str {
        &self.cfg.name
    }

    async fn open(&mut self) -> Result<Self::Link, String> {
        transport::CanBus::open(&self.cfg.address)
            .await
            .map_err(|e| format!("opening {}: {e}", self.cfg.address))
    }

    /// Until the link is lost; an open bus starts the back-off again. The bus is closed at
    /// once when its link is lost, not after the back-off: a bus host that ends in order (see
    /// transport::VirtualBus::close) waits for its members to have read to the end.
    async fn session(&mut self, bus: Self::Link) -> Ended {
        const KIND: &str = CanDriver::KIND;
        let CanDriver {
            cfg,
            dbc,
            out,
            sink,
            raw_key,
        } = self;
        let keys = &out.keys;
        loop {
            let frame = match bus.recv().await {
                Ok(f) => f,
                Err(e) if e.is_link_lost() => {
                    return Ended::Lost {
                        why: e.to_string(),
                        reset: true,
                    };
                }
                Err(e) => {
                    let msg = e.to_string();
                    out.health
                        .link(&cfg.name, KIND, |l| l.last_error = Some(msg));
                    continue;
                }
            };
            let rx = now_ns();
            // The candump text `protocols` writes, as `gateway convert` does.
            let text = layout::can_text(&frame.into());
            sink.raw(raw_key, keys::RAW_CAN_ENCODING, &text, rx, false, rx);
            let decoded = dbc.decode(&frame);
            let ok = decoded.is_ok();
            if let Ok(d) = decoded {
                // The recording's layout has one home: what `gateway convert` writes too.
                let json = layout::can_json(&frame, &d);
                let name = chunk(&d.message.name);
                let message = d.message;
                sink.json(
                    &keys.can_message(&cfg.name, &name),
                    &topics::can(&cfg.name, &name),
                    &layout::can_schema_name(&name),
                    || layout::dbc_schema(message),
                    &json,
                    rx,
                    false,
                    rx,
                );
            }
            out.health.link(&cfg.name, KIND, |l| {
                l.frames += 1;
                l.last_frame_ns = rx;
                if !ok {
                    l.undecoded += 1;
                }
            });
        }
    }
}

/// The source clock of an NMEA input, sans-IO: the UTC time a sentence carries, its fields
/// read as NMEA 0183 lays them out and parsed by `chrono`. `RMC` (time in field 1, date
/// `ddmmyy` in field 9) and `ZDA` (time, day, month, four-digit year) give it whole; `GGA`
/// has only the time of day, completed with the last date an `RMC` or `ZDA` gave (a day later
/// when the time of day went back by more than 12 hours: midnight passed). Other sentences, a
/// `GGA` before any date and empty or invalid time fields have none: such sentences are
/// stamped with their receive time.
#[derive(Debug, Default, Clone)]
pub struct NmeaClock {
    date: Option<chrono::NaiveDate>,
    last: Option<chrono::NaiveDateTime>,
}

impl NmeaClock {
    /// The UTC time of a sentence of `formatter` (`RMC`, ...) with `fields` (after the
    /// address), ns since the Unix epoch.
    pub fn stamp(&mut self, formatter: &str, fields: &[&str]) -> Option<u64> {
        use chrono::{NaiveDate, NaiveTime};
        let field = |i: usize| fields.get(i).copied().filter(|f| !f.is_empty());
        let time = NaiveTime::parse_from_str(field(0)?, "%H%M%S%.f").ok()?;
        let date = match formatter {
            "RMC" => Some(NaiveDate::parse_from_str(field(8)?, "%d%m%y").ok()?),
            "ZDA" => {
                let n = |i: usize| field(i).and_then(|f| f.parse::<u32>().ok());
                let year = i32::try_from(n(3)?).ok()?;
                Some(NaiveDate::from_ymd_opt(year, n(2)?, n(1)?)?)
            }
            "GGA" => None,
            _ => return None,
        };
        let at = match date {
            Some(d) => d.and_time(time),
            None => {
                let mut at = self.date?.and_time(time);
                if let Some(last) = self.last
                    && at < last - chrono::TimeDelta::hours(12)
                {
                    at += chrono::TimeDelta::days(1);
                }
                at
            }
        };
        self.date = Some(at.date());
        self.last = Some(at);
        u64::try_from(at.and_utc().timestamp_nanos_opt()?).ok()
    }
}

/// NMEA 0183 on a serial port, reopened with backoff. Each sentence is stamped with the UTC
/// time it carries ([`NmeaClock`]), else its receive time.
pub async fn nmea_serial(cfg: NmeaSerial, out: Outputs, cancel: Cancel) {
    let health = out.health.clone();
    supervise(NmeaDriver::new(cfg, out), health, cancel).await;
}

struct NmeaDriver {
    cfg: NmeaSerial,
    out: Outputs,
    sink: Sink,
    raw_key: String,
    clock: NmeaClock,
}

impl Driver for NmeaDriver {
    type Link = tokio_serial::SerialStream;
    const KIND: &'static str = "nmea_serial";

    fn name(&self) -> &str {
        &self.cfg.name
    }

    async fn open(&mut self) -> Result<Self::Link, String> {
        open_serial(&self.cfg.path, self.cfg.baud)
    }

    fn opened(&self, l: &mut crate::health::LinkStatus) {
        l.baud = Some(self.cfg.baud);
    }

    /// Until the port fails; a session that decoded a sentence starts the back-off again.
    async fn session(&mut self, mut port: Self::Link) -> Ended {
        self.read(&mut port).await
    }
}

impl NmeaDriver {
    fn new(cfg: NmeaSerial, out: Outputs) -> NmeaDriver {
        NmeaDriver {
            sink: Sink::new(
                out.clone(),
                &cfg.name,
                topics::nmea_raw(&cfg.name),
                layout::NMEA_ENCODING,
            ),
            raw_key: out.keys.nmea_raw(&cfg.name),
            clock: NmeaClock::default(),
            out,
            cfg,
        }
    }

    /// The session on any byte stream (a serial port in the gateway, bytes in the tests).
    async fn read<R: AsyncRead + Unpin>(&mut self, port: &mut R) -> Ended {
        const KIND: &str = NmeaDriver::KIND;
        let NmeaDriver {
            cfg,
            out,
            sink,
            raw_key,
            clock,
        } = self;
        let keys = &out.keys;
        let mut decoder = protocols::nmea::Decoder::new();
        let mut buf = vec![0u8; 4096];
        let why = loop {
            let n = match port.read(&mut buf).await {
                Ok(0) => break "end of file".to_string(),
                Ok(n) => n,
                Err(e) => break e.to_string(),
            };
            let rx = now_ns();
            decoder.push(&buf[..n]);
            let mut frames = 0;
            while let Some(s) = decoder.next_sentence() {
                frames += 1;
                let text = s.as_str().to_owned();
                let talker = s
                    .talker()
                    .map(|t| String::from_utf8_lossy(&t.as_bytes()).into_owned());
                let formatter = s.formatter().to_owned();
                let fields: Vec<String> = s.fields().map(str::to_owned).collect();
                let source = {
                    let f: Vec<&str> = fields.iter().map(String::as_str).collect();
                    clock.stamp(&formatter, &f)
                };
                let stamp_ns = source.unwrap_or(rx);
                sink.raw(
                    raw_key,
                    keys::RAW_NMEA_ENCODING,
                    text.as_bytes(),
                    stamp_ns,
                    source.is_some(),
                    rx,
                );
                let talker = talker.unwrap_or_else(|| s.address().to_owned());
                let json = serde_json::json!({
                    "talker": talker,
                    "sentence": formatter,
                    "fields": fields,
                    "text": text,
                })
                .to_string();
                let (t, f) = (chunk(&talker), chunk(&formatter));
                sink.json(
                    &keys.nmea(&t, &f),
                    &topics::nmea(&t, &f),
                    "nmea.Sentence",
                    || {
                        serde_json::json!({
                            "$schema": "https://json-schema.org/draft/2020-12/schema",
                            "title": "NMEA 0183 sentence",
                            "type": "object",
                            "properties": {
                                "talker": {"type": "string"},
                                "sentence": {"type": "string"},
                                "fields": {"type": "array", "items": {"type": "string"}},
                                "text": {"type": "string"},
                            },
                            "required": ["talker", "sentence", "fields", "text"],
                        })
                        .to_string()
                    },
                    json.as_bytes(),
                    stamp_ns,
                    source.is_some(),
                    rx,
                );
            }
            let st = *decoder.stats();
            out.health.link(&cfg.name, KIND, |l| {
                l.bytes += n as u64;
                l.frames += frames;
                if frames > 0 {
                    l.last_frame_ns = rx;
                }
                l.bad_crc = st.bad_checksum;
                l.malformed = st.malformed + st.overlong;
                l.garbage_bytes = st.noise_bytes;
            });
        };
        Ended::Lost {
            why: format!("{}: {why}", cfg.path.display()),
            reset: decoder.stats().decoded > 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{NmeaClock, NmeaDriver};
    use crate::supervisor::Ended;

    const S: u64 = 1_000_000_000;

    fn stamp(c: &mut NmeaClock, line: &str) -> Option<u64> {
        let s = protocols::nmea::Sentence::parse(line.as_bytes()).unwrap();
        let fields: Vec<&str> = s.fields().collect();
        c.stamp(s.formatter(), &fields)
    }

    #[test]
    fn nmea_utc_from_rmc_zda_and_gga_with_the_last_date() {
        let mut c = NmeaClock::default();
        let gga = |t: &str| format!("$GPGGA,{t},4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,");
        // No date yet: a GGA has no full time.
        assert_eq!(stamp(&mut c, &gga("120000.00")), None);
        // 2026-07-04T20:15:30Z = 1783196130 (date -u -d 2026-07-04T20:15:30Z +%s).
        assert_eq!(
            stamp(&mut c, "$GPZDA,201530.00,04,07,2026,00,00"),
            Some(1_783_196_130 * S)
        );
        assert_eq!(
            stamp(&mut c, &gga("201531.5")),
            Some(1_783_196_131 * S + S / 2)
        );
        // RMC: 2026-07-04T23:59:59Z, date 040726 (1783209599).
        assert_eq!(
            stamp(
                &mut c,
                "$GPRMC,235959,A,4807.038,N,01131.000,E,022.4,084.4,040726,003.1,W"
            ),
            Some(1_783_209_599 * S)
        );
        // Past midnight: the GGA's date is the next day.
        assert_eq!(stamp(&mut c, &gga("000001.00")), Some(1_783_209_601 * S));
        assert_eq!(
            stamp(&mut c, &gga("000002.25")),
            Some(1_783_209_602 * S + S / 4)
        );
        // No or a bad time field, a sentence without time, a bad date: none.
        assert_eq!(stamp(&mut c, &gga("")), None);
        assert_eq!(stamp(&mut c, &gga("256100.00")), None);
        assert_eq!(stamp(&mut c, "$YXXDR,P,101325,P,HULL"), None);
        assert_eq!(stamp(&mut c, "$GPZDA,201530.00,31,02,2026,00,00"), None);
        assert_eq!(stamp(&mut c, "$GPRMC,235959,A,,,,,,,,,"), None);
    }

    fn nmea_driver() -> NmeaDriver {
        let out = crate::outputs::Outputs {
            session: Default::default(),
            keys: crate::keys::Keys::new("t"),
            records: Default::default(),
            health: crate::health::Health::new("gw"),
            catalogue: std::sync::Arc::new(crate::mavjson::Catalogue::load().unwrap()),
            telemetry: zenoh::qos::CongestionControl::Drop,
            limits: Default::default(),
        };
        let cfg = crate::config::NmeaSerial {
            name: "n".into(),
            path: "/dev/ttyN".into(),
            baud: 4800,
        };
        NmeaDriver::new(cfg, out)
    }

    // The supervisor starts its back-off again after a session that ends with `reset`
    // (supervisor's tests): an NMEA session that decoded a sentence says so, one that read
    // only noise and bad sentences does not.
    #[tokio::test]
    async fn an_nmea_session_that_decoded_a_sentence_resets_the_back_off() {
        let mut d = nmea_driver();
        let good: &[u8] = b"noise\r\n$YXMTW,11.5,C*17\r\n";
        assert_eq!(
            d.read(&mut &good[..]).await,
            Ended::Lost {
                why: "/dev/ttyN: end of file".into(),
                reset: true
            }
        );
        let bad: &[u8] = b"noise\r\n$YXMTW,11.5,C*18\r\n$YXMTW,1";
        assert_eq!(
            d.read(&mut &bad[..]).await,
            Ended::Lost {
                why: "/dev/ttyN: end of file".into(),
                reset: false
            }
        );
        let l = d.out.health.peek().links["n"].clone();
        assert_eq!((l.frames, l.bad_crc), (1, 1));
    }
}
