//! The board's MAVLink link to the surface: a telemetry radio on a serial line at 57600 baud.
//!
//! Out (MAVLink 2, system [`MavlinkConfig::sysid`], component 1, signed when a key is given):
//!
//! | message             | rate   | frame bytes (unsigned / signed) | bytes/s (unsigned / signed) |
//! |---------------------|--------|---------------------------------|-----------------------------|
//! | `HEARTBEAT`         | 1 Hz   | 21 / 34                         | 21 / 34                     |
//! | `SALVAGE_TELEMETRY` | 10 Hz  | 55 / 68                         | 550 / 680                   |
//! | `ATTITUDE`          | 10 Hz  | 40 / 53                         | 400 / 530                   |
//! | `SCALED_PRESSURE`   | 5 Hz   | 28 / 41                         | 140 / 205                   |
//! | `STATUSTEXT`        | events | at most 66 / 79                 | —                           |
//! | `COMMAND_ACK`       | per command | at most 22 / 35            | —                           |
//!
//! Budget: 57600 baud with 8N1 framing is 5760 bytes/s. The periodic messages take 1111 bytes/s
//! unsigned, 1449 signed: 19 % / 25 % of the line, which leaves room for bursts of events and
//! acknowledgements and for a half-duplex radio's own overhead (a SiK radio's air rate and
//! error correction roughly halve what it carries). The figures are the maximum lengths
//! (MAVLink 2 truncates trailing zero bytes of a payload); [`periodic_bytes_per_second`]
//! computes them from the encoder and a test checks them against the line. Telemetry at the
//! 50 Hz control rate would take 2750 to 3400 bytes/s on its own, too much with the rest.
//!
//! In: `COMMAND_LONG` for this system (or system 0) and component (or 0):
//!
//! | command                              | param 1        | param 2            | answer |
//! |--------------------------------------|----------------|--------------------|--------|
//! | `MAV_CMD_SALVAGE_START` (47100)      | target depth m | initial flow (0: configured) | see below |
//! | `MAV_CMD_SALVAGE_SET_TARGET_DEPTH` (47101) | target depth m | speed m/s (0: configured) | |
//! | `MAV_CMD_SALVAGE_HOLD` (47102)       | —              | —                  | |
//! | `MAV_CMD_SALVAGE_ABORT` (47103)      | dump 0..1 (0: full) | —             | |
//!
//! Each gets one `COMMAND_ACK`: `MAV_RESULT_ACCEPTED`; `MAV_RESULT_TEMPORARILY_REJECTED` when
//! the phase does not allow it now (a START after breakout, a HOLD before it);
//! `MAV_RESULT_DENIED` for parameters out of range or anything after an abort;
//! `MAV_RESULT_UNSUPPORTED` for any other command, including ids no dialect knows.

use protocols::mavlink::dialect::salvage;
use protocols::mavlink::{Header, RawFrame, Scanner, SigningKey, Version, dialect};

use crate::controller::{ControllerEvent, Severity};

/// MAVLink settings of the board.
#[derive(Debug, Clone)]
pub struct MavlinkConfig {
    /// The board's system id.
    pub sysid: u8,
    /// The board's component id (1: `MAV_COMP_ID_AUTOPILOT1`).
    pub compid: u8,
    /// `HEARTBEAT` period, ns.
    pub heartbeat_period_ns: u64,
    /// `SALVAGE_TELEMETRY` period, ns.
    pub telemetry_period_ns: u64,
    /// `ATTITUDE` period, ns.
    pub attitude_period_ns: u64,
    /// `SCALED_PRESSURE` period, ns.
    pub pressure_period_ns: u64,
    /// Sign outgoing frames with this key, for this link id, and act only on incoming frames
    /// signed with it (the rest are counted and dropped: `BoardStats::mavlink_verify`).
    pub signing: Option<(SigningKey, u8)>,
    /// UNIX time of the board's boot, microseconds: the signing timestamps' origin.
    pub unix_boot_us: u64,
}

/// Baud rate of the telemetry radio's serial line.
pub const BAUD: u32 = 57_600;

impl Default for MavlinkConfig {
    fn default() -> Self {
        MavlinkConfig {
            sysid: 1,
            compid: 1,
            heartbeat_period_ns: 1_000_000_000,
            telemetry_period_ns: 100_000_000,
            attitude_period_ns: 100_000_000,
            pressure_period_ns: 200_000_000,
            signing: None,
            unix_boot_us: 0,
        }
    }
}

/// Bytes per second a serial line carries at `baud` with 8N1 framing (10 bits a byte).
pub fn line_bytes_per_second(baud: u32) -> f64 {
    f64::from(baud) / 10.0
}

/// Length of the longest unsigned MAVLink 2 frame of message `id` (10 header bytes, the full
/// payload with extensions, 2 checksum bytes).
pub fn max_frame_len(id: u32) -> usize {
    12 + protocols::mavlink::known::lookup(id).map_or(255, |k| usize::from(k.max_len))
}

/// Bytes a signature adds to a MAVLink 2 frame.
pub const SIGNATURE_LEN: usize = 13;

/// The periodic messages' load on the line at their longest, bytes/s: `(unsigned, signed)`.
pub fn periodic_bytes_per_second(cfg: &MavlinkConfig) -> (f64, f64) {
    let messages = [
        (0, cfg.heartbeat_period_ns),
        (
            protocols::mavlink::SALVAGE_TELEMETRY_ID,
            cfg.telemetry_period_ns,
        ),
        (30, cfg.attitude_period_ns),
        (29, cfg.pressure_period_ns),
    ];
    messages
        .iter()
        .fold((0.0, 0.0), |(unsigned, signed), &(id, ns)| {
            let per_s = 1e9 / ns.max(1) as f64;
            let len = max_frame_len(id) as f64;
            (
                unsigned + len * per_s,
                signed + (len + SIGNATURE_LEN as f64) * per_s,
            )
        })
}

/// Encodes a message of the salvage dialect (MAVLink 2).
pub fn encode(header: Header, message: &salvage::MavMessage) -> Option<RawFrame> {
    dialect::encode(Version::V2, header, message).ok()
}

/// `STATUSTEXT` text: the first 50 ASCII bytes, zero-padded.
pub fn status_text(text: &str) -> [u8; 50] {
    let mut buf = [0u8; 50];
    for (b, c) in buf.iter_mut().zip(text.bytes().filter(u8::is_ascii)) {
        *b = c;
    }
    buf
}

/// The `STATUSTEXT` severity of an announcement.
pub fn mav_severity(s: Severity) -> salvage::MavSeverity {
    match s {
        Severity::Info => salvage::MavSeverity::MAV_SEVERITY_INFO,
        Severity::Notice => salvage::MavSeverity::MAV_SEVERITY_NOTICE,
        Severity::Warning => salvage::MavSeverity::MAV_SEVERITY_WARNING,
    }
}

/// The surface's side of the telemetry line, sans-IO: the board's bytes in, the texts of its
/// `STATUSTEXT`s kept (signed or not; what does not decode is skipped, counted by the scanner).
#[derive(Debug, Default)]
pub struct StatusTexts {
    scanner: Scanner,
    texts: Vec<String>,
    events: Vec<&'static str>,
}

impl StatusTexts {
    /// Bytes from the board.
    pub fn push(&mut self, bytes: &[u8]) {
        self.scanner.push(bytes);
        while let Some(f) = self.scanner.next_frame() {
            if let Ok(salvage::MavMessage::STATUSTEXT(t)) = dialect::decode_salvage(f) {
                let text = t.text.to_str().unwrap_or_default();
                let text = text.trim_end_matches('\0');
                self.events.extend(ControllerEvent::announced(text));
                self.texts.push(text.to_string());
            }
        }
    }

    /// The texts so far, in order.
    pub fn texts(&self) -> &[String] {
        &self.texts
    }

    /// The controller events the texts so far announced (their names), in order.
    pub fn events(&self) -> &[&'static str] {
        &self.events
    }
}
