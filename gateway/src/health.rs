//! The gateway's health: what every link, the publisher and the recorder report, gathered into
//! the periodic status message (JSON on `gateway/<name>/status`).

use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

/// One input link's state.
#[derive(Debug, Clone, Default, Serialize, schemars::JsonSchema)]
pub struct LinkStatus {
    /// `mavlink_serial`, `mavlink_udp`, `mavlink_tcp`, `can`, `nmea_serial`.
    pub kind: &'static str,
    /// Whether the port/socket is open.
    pub open: bool,
    /// Whether valid traffic arrived recently (see `health.link_timeout_ms`).
    pub up: bool,
    /// Times the port was (re)opened.
    pub opens: u64,
    /// The baud rate in use (serial).
    pub baud: Option<u32>,
    /// Bytes received.
    pub bytes: u64,
    /// Frames (messages, sentences) received intact.
    pub frames: u64,
    /// Frames per second over the last status period.
    pub rate_hz: f64,
    /// Frames dropped for a bad checksum.
    pub bad_crc: u64,
    /// Frames dropped for a bad length / malformed.
    pub malformed: u64,
    /// Bytes skipped between frames.
    pub garbage_bytes: u64,
    /// Frames that did not decode (kept raw).
    pub undecoded: u64,
    /// Per source (`sysid/compid`): frames and sequence losses.
    pub sources: BTreeMap<String, crate::link::SourceCounts>,
    /// MAVLink 2 signing of the link (frames refused unsigned or badly signed, ...), when the
    /// link is a MAVLink link of the router.
    pub signing: Option<crate::signing::SigningCounts>,
    /// Frames refused by the link's gate (signing, or the board's system id on a link that is
    /// not the board's): never published nor routed, recorded on `/mavlink/refused`.
    pub refused: u64,
    /// Of those, frames claiming the board's system id on a link that is not the board's.
    pub refused_not_board: u64,
    /// Messages acting on the board (commands, modes, parameters, ...) received on this link
    /// and not routed: the link is not in `[command] commands_from`.
    pub commands_denied: u64,
    /// Frames the router queued for the link (forwarded, and the gateway's own).
    pub forwarded: u64,
    /// Of those, frames dropped from the link's full queue, oldest first (the link did not
    /// keep up).
    pub forward_dropped: u64,
    /// The gateway's own frames (command attempts) for the link never written: not taken by
    /// the link's driver before the attempt's deadline, or refused by a full queue.
    pub commands_unwritten: u64,
    /// The last error, if any.
    pub last_error: Option<String>,
    /// Receive time of the last frame, ns since the epoch.
    #[serde(skip)]
    pub last_frame_ns: u64,
    #[serde(skip)]
    pub(crate) frames_at_last_status: u64,
}

/// Sets a link's per-source counts, listing at most `max` sources; returns how many were left
/// out (for [`Health::over_limit`]).
pub fn set_sources(
    l: &mut LinkStatus,
    sources: impl IntoIterator<Item = ((u8, u8), crate::link::SourceCounts)>,
    max: usize,
) -> u64 {
    let mut left_out = 0;
    for ((s, c), v) in sources {
        let key = format!("{s}/{c}");
        if l.sources.len() < max || l.sources.contains_key(&key) {
            l.sources.insert(key, v);
        } else {
            left_out += 1;
        }
    }
    left_out
}

/// The recorder's state.
#[derive(Debug, Clone, Default, Serialize, schemars::JsonSchema)]
pub struct RecorderStatus {
    /// Whether a file is open and being written.
    pub writing: bool,
    /// The current file.
    pub file: Option<String>,
    /// Its size, bytes.
    pub file_bytes: u64,
    /// Files written since start.
    pub files: u64,
    /// Free space where the logs go, bytes.
    pub free_bytes: Option<u64>,
    /// Records written.
    pub records: u64,
    /// Records lost because the recorder's queue was full.
    pub queue_drops: u64,
    /// Records lost because no file could be written (disk full, I/O error).
    pub unwritten: u64,
    /// Why the recorder is not writing, if it is not (e.g. the disk is full).
    pub error: Option<String>,
    /// Failed opens or writes in a row (0 once a file was flushed since); each makes the wait
    /// before the next file longer: the flush period doubling up to a minute.
    pub failures: u32,
    /// After a failure, how long until the next file is tried, ms.
    pub retry_in_ms: Option<u64>,
}

/// The publisher's state.
#[derive(Debug, Clone, Default, Serialize, schemars::JsonSchema)]
pub struct PublisherStatus {
    /// Samples put.
    pub samples: u64,
    /// Puts that failed.
    pub errors: u64,
    /// The last error.
    pub last_error: Option<String>,
}

/// The whole status message.
#[derive(Debug, Clone, Default, Serialize, schemars::JsonSchema)]
pub struct Status {
    /// Gateway name.
    pub gateway: String,
    /// Time of this status, ns since the epoch.
    pub time_ns: u64,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Links by name.
    pub links: BTreeMap<String, LinkStatus>,
    /// The MCAP recorder, if configured.
    pub recorder: Option<RecorderStatus>,
    /// The Zenoh publisher.
    pub publisher: PublisherStatus,
    /// What went past the `[limits]` (counted; the samples themselves are not lost).
    pub limits: LimitCounts,
    /// Conditions an operator must know of (an unauthenticated listen address, a limit
    /// reached), each once, in the order raised.
    pub alarms: Vec<String>,
}

/// What went past each of the `[limits]`.
#[derive(Debug, Clone, Default, Serialize, schemars::JsonSchema)]
pub struct LimitCounts {
    /// Samples put without a publisher of their own (an input's publishers all declared).
    pub zenoh_unpublished_keys: u64,
    /// Records kept on their input's raw channel only (its JSON channels all made).
    pub mcap_raw_only: u64,
    /// Sources left out of a link's list in the status (the most of any link).
    pub status_sources_left_out: u64,
    /// TCP clients turned away (their endpoint full).
    pub tcp_clients_refused: u64,
}

/// Which limit was reached, for [`Health::over_limit`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Limit {
    /// `limits.zenoh_publishers`.
    ZenohPublishers,
    /// `limits.mcap_channels`.
    McapChannels,
    /// `limits.status_sources`.
    StatusSources,
    /// `limits.tcp_clients`.
    TcpClients,
}

/// Shared, cheaply cloned handle on the status.
#[derive(Debug, Clone, Default)]
pub struct Health {
    inner: Arc<Mutex<Status>>,
}

impl Health {
    /// A status for gateway `name`.
    pub fn new(name: &str) -> Health {
        let h = Health::default();
        h.inner.lock().expect("health lock").gateway = name.into();
        h
    }

    /// Updates link `name`.
    pub fn link(&self, name: &str, kind: &'static str, f: impl FnOnce(&mut LinkStatus)) {
        let mut s = self.inner.lock().expect("health lock");
        let l = s
            .links
            .entry(name.to_owned())
            .or_insert_with(|| LinkStatus {
                kind,
                ..Default::default()
            });
        f(l);
    }

    /// Updates the recorder's part.
    pub fn recorder(&self, f: impl FnOnce(&mut RecorderStatus)) {
        let mut s = self.inner.lock().expect("health lock");
        f(s.recorder.get_or_insert_with(Default::default));
    }

    /// Counts `n` past a limit, raising its alarm the first time.
    pub fn over_limit(&self, which: Limit, n: u64) {
        if n == 0 {
            return;
        }
        let mut s = self.inner.lock().expect("health lock");
        let (count, what) = match which {
            Limit::ZenohPublishers => (
                &mut s.limits.zenoh_unpublished_keys,
                "limits.zenoh_publishers reached: more keys put without a publisher",
            ),
            Limit::McapChannels => (
                &mut s.limits.mcap_raw_only,
                "limits.mcap_channels reached: more messages recorded raw only",
            ),
            Limit::StatusSources => (
                &mut s.limits.status_sources_left_out,
                "limits.status_sources reached: more sources left out of the status",
            ),
            Limit::TcpClients => (
                &mut s.limits.tcp_clients_refused,
                "limits.tcp_clients reached: TCP clients turned away",
            ),
        };
        if which == Limit::StatusSources {
            // A gauge: the same sources are left out again at every update.
            *count = (*count).max(n);
        } else {
            *count += n;
        }
        if !s.alarms.iter().any(|a| a == what) {
            s.alarms.push(what.to_owned());
        }
    }

    /// Raises an alarm (once: the same text again is not repeated).
    pub fn alarm(&self, what: impl Into<String>) {
        let what = what.into();
        let mut s = self.inner.lock().expect("health lock");
        if !s.alarms.contains(&what) {
            s.alarms.push(what);
        }
    }

    /// Updates the publisher's part.
    pub fn publisher(&self, f: impl FnOnce(&mut PublisherStatus)) {
        f(&mut self.inner.lock().expect("health lock").publisher);
    }

    /// A snapshot for publication at `now_ns`, `period_s` after the previous one: rates over
    /// the period, links with no frame for `timeout_ns` marked down.
    pub fn snapshot(&self, now_ns: u64, uptime_s: f64, period_s: f64, timeout_ns: u64) -> Status {
        let mut s = self.inner.lock().expect("health lock");
        s.time_ns = now_ns;
        s.uptime_s = uptime_s;
        for l in s.links.values_mut() {
            l.rate_hz = if period_s > 0.0 {
                (l.frames - l.frames_at_last_status) as f64 / period_s
            } else {
                0.0
            };
            l.frames_at_last_status = l.frames;
            l.up = l.open
                && l.last_frame_ns > 0
                && now_ns.saturating_sub(l.last_frame_ns) < timeout_ns;
        }
        s.clone()
    }

    /// The current status without touching rates.
    pub fn peek(&self) -> Status {
        self.inner.lock().expect("health lock").clone()
    }
}
