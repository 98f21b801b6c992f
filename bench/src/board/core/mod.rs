//! The board as a sans-IO state machine, in the manner of quinn-proto: the driver hands it
//! what arrived (`handle_*`) with the board's clock, calls [`Board::handle_timeout`] when
//! [`Board::poll_timeout`] says, and sends what `poll_*` gives. See the [module
//! docs](super) for the timing contract.
//!
//! Here: the CAN side (the lockstep with the plant's `Sync`, the status and heartbeat), the
//! backup line and the controller's ticks; [`mavlink`]: the telemetry line (the periodic
//! streams, signing, the salvage commands and their acknowledgements).

use std::collections::VecDeque;
use std::fmt;

use plant_sim::ScenarioFile;
use protocols::can::CanFrame;
use protocols::catalog::{self, Decoded, messages, messages::Message};
use protocols::mavlink::dialect::salvage;
use protocols::mavlink::{RawFrame, ScanCounts, Scanner, Signer, Verifier, VerifyCounts};
use protocols::nmea;
use protocols::sensor::{Measurement, Reading, SensorId};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

mod mavlink;

use mavlink::CommandLong;

use super::phase;
use super::telemetry::{self, MavlinkConfig};
use crate::controller::{Alarms, ControlOutput, Controller, ControllerEvent};

/// How the board keeps time with the plant (and so how `bench run` runs them both).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Timing {
    /// One `ValveCommand` per `Sync`, readings stamped with the Sync's time: the plant waits
    /// for the board's command after every step.
    Lockstep,
    /// Readings stamped on receipt, ticks on the board's clock: the plant steps at 1 kHz on
    /// the wall clock.
    Realtime,
}

impl Timing {
    /// The command-line flag that chooses it (`plant-sim` and `bench controller` take both).
    pub fn flag(self) -> &'static str {
        match self {
            Timing::Lockstep => "--lockstep",
            Timing::Realtime => "--realtime",
        }
    }
}

/// The board's configuration.
#[derive(Debug, Clone)]
pub struct BoardConfig {
    /// Lockstep or real time.
    pub timing: Timing,
    /// Control period, ns.
    pub control_period_ns: u64,
    /// `ControllerStatus` period, ns.
    pub status_period_ns: u64,
    /// `ControllerHeartbeat` period, ns.
    pub heartbeat_period_ns: u64,
    /// The board's CAN node id (2: `Controller` in the DBC).
    pub node_id: u8,
    /// Fill valve capacity, Nm3/s (for the telemetry's 0..1 valve openings).
    pub fill_max: f64,
    /// Dump valve capacity, Nm3/s.
    pub dump_max: f64,
    /// Atmospheric pressure, Pa (for the gauge pressure sent to the surface).
    pub p_atm: f64,
    /// The surface link.
    pub mavlink: MavlinkConfig,
    /// Board events kept for [`Board::poll_event`] before the oldest are dropped.
    pub event_queue: usize,
    /// Lockstep: answer each Sync with a `NextSync` too (before the `ValveCommand`): the plant
    /// time of the next Sync the board needs (its next tick, status or heartbeat), so an
    /// event-driven plant steps alone until then. `bench controller --lockstep` sets it.
    pub next_sync: bool,
}

impl BoardConfig {
    /// The board a scenario configures: its control rate and valves.
    pub fn from_scenario(file: &ScenarioFile, timing: Timing) -> Self {
        let model = plant_sim::Model::new(file);
        BoardConfig {
            timing,
            control_period_ns: ((1e9 / file.controller.rate).round() as u64).max(1),
            status_period_ns: 100_000_000,
            heartbeat_period_ns: 100_000_000,
            node_id: 2,
            fill_max: model.fill_max,
            dump_max: model.dump_max,
            p_atm: model.p_atm,
            mavlink: MavlinkConfig::default(),
            event_queue: 4096,
            next_sync: false,
        }
    }
}

/// What happened on the board, for the driver's log.
#[derive(Debug, Clone, PartialEq)]
pub enum BoardEvent {
    /// A control tick.
    Control(ControlOutput),
    /// A controller event.
    Controller(SimTime, ControllerEvent),
    /// A surface command and its answer.
    Command {
        /// `MAV_CMD` number.
        command: u16,
        /// `MAV_RESULT` sent back.
        result: salvage::MavResult,
    },
    /// The plant's heartbeat says it is stopping.
    PlantStopping,
}

/// Counters of everything the board received, dropped and sent.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BoardStats {
    /// CAN frames received.
    pub can_frames: u64,
    /// Sensor frames among them.
    pub sensor_frames: u64,
    /// CAN frames of no catalogue message, or too short for theirs (garbled): skipped.
    pub can_undecodable: u64,
    /// Sync frames received.
    pub syncs: u64,
    /// Syncs whose time went backwards.
    pub syncs_backwards: u64,
    /// Plant heartbeats received.
    pub plant_heartbeats: u64,
    /// Valve commands seen from another controller on the bus.
    pub foreign_valve_commands: u64,
    /// Control ticks.
    pub ticks: u64,
    /// Ticks taken at once on the controller's request (breakout).
    pub urgent_ticks: u64,
    /// Real time: control periods missed because the board was late.
    pub missed_periods: u64,
    /// `ValveCommand` frames sent.
    pub valve_commands: u64,
    /// `ControllerStatus` frames sent.
    pub status_frames: u64,
    /// `ControllerHeartbeat` frames sent.
    pub heartbeat_frames: u64,
    /// NMEA: bytes received.
    pub nmea_bytes: u64,
    /// NMEA: backup readings taken from sentences.
    pub backup_readings: u64,
    /// NMEA: valid sentences that are not a backup reading.
    pub nmea_unrecognised: u64,
    /// NMEA decoder counters (bad checksums, malformed, noise, ...).
    pub nmea: nmea::Stats,
    /// MAVLink: bytes received.
    pub mavlink_bytes_in: u64,
    /// MAVLink scanner counters (frames, bad CRC, noise, ...).
    pub mavlink_scan: ScanCounts,
    /// MAVLink frames received that did not decode or are not for this board.
    pub mavlink_ignored: u64,
    /// With a signing key: the verdicts on every MAVLink frame received (only accepted ones
    /// are acted on; unsigned, badly signed and replayed frames are dropped).
    pub mavlink_verify: VerifyCounts,
    /// `COMMAND_LONG` retransmissions (confirmation > 0, same command and parameters as the
    /// last one from that sender) answered again without executing them again.
    pub command_retransmissions: u64,
    /// `COMMAND_LONG`s for this board.
    pub commands: u64,
    /// `COMMAND_ACK`s sent.
    pub acks: u64,
    /// `STATUSTEXT`s sent.
    pub status_texts: u64,
    /// MAVLink frames sent.
    pub mavlink_frames_out: u64,
    /// MAVLink bytes sent.
    pub mavlink_bytes_out: u64,
    /// Board events dropped because nobody took them.
    pub events_dropped: u64,
    /// Lockstep: readings dropped, oldest first, because more than
    /// [`MAX_PENDING`] waited for a Sync that did not come.
    pub pending_dropped: u64,
    /// Lockstep: Syncs answered only once the backup line's bytes that the plant wrote before
    /// them (its `SerialMark`) had arrived.
    pub nmea_waits: u64,
    /// Lockstep: of those, Syncs answered without them, after [`NMEA_WAIT_NS`] or when the
    /// plant went on (a line that lost bytes).
    pub nmea_waits_expired: u64,
}

/// Lockstep: readings kept waiting for the next Sync at most (a plant sends a few per step).
pub const MAX_PENDING: usize = 4096;

/// Lockstep: how long (board clock) a Sync waits for the backup line's bytes announced before
/// it, at most: less than the plant's wait for an answer, so a line that lost bytes costs a
/// step this much and no more.
pub const NMEA_WAIT_NS: u64 = 500_000_000;

impl fmt::Display for BoardStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = &self.nmea;
        let m = &self.mavlink_scan;
        writeln!(
            f,
            "can: {} frames in ({} sensor, {} sync{}, {} plant heartbeat, {} undecodable, {} foreign valve commands)",
            self.can_frames,
            self.sensor_frames,
            self.syncs,
            if self.syncs_backwards > 0 {
                format!(", {} backwards", self.syncs_backwards)
            } else {
                String::new()
            },
            self.plant_heartbeats,
            self.can_undecodable,
            self.foreign_valve_commands
        )?;
        writeln!(
            f,
            "can: {} valve commands, {} status, {} heartbeats out; {} ticks ({} urgent, {} periods missed)",
            self.valve_commands,
            self.status_frames,
            self.heartbeat_frames,
            self.ticks,
            self.urgent_ticks,
            self.missed_periods
        )?;
        writeln!(
            f,
            "nmea: {} bytes, {} sentences, {} backup readings, {} unrecognised, {} bad checksum, {} malformed, {} overlong, {} noise bytes; {} syncs waited for the line ({} in vain)",
            self.nmea_bytes,
            n.decoded,
            self.backup_readings,
            self.nmea_unrecognised,
            n.bad_checksum,
            n.malformed,
            n.overlong,
            n.noise_bytes,
            self.nmea_waits,
            self.nmea_waits_expired
        )?;
        let v = &self.mavlink_verify;
        write!(
            f,
            "mavlink: {} bytes, {} frames in ({:?}), {} ignored, {} commands ({} retransmissions), {} acks; {} frames / {} bytes out ({} status texts); signatures: {} accepted, {} unsigned, {} bad, {} replayed dropped",
            self.mavlink_bytes_in,
            m.frames(),
            m,
            self.mavlink_ignored,
            self.commands,
            self.command_retransmissions,
            self.acks,
            self.mavlink_frames_out,
            self.mavlink_bytes_out,
            self.status_texts,
            v.accepted,
            v.unsigned,
            v.bad_signature,
            v.replayed
        )
    }
}

/// A reading waiting for the next Sync (lockstep).
#[derive(Debug, Clone, Copy)]
enum Pending {
    Primary(Measurement),
    Backup(Measurement),
}

/// The last values the sensors gave, for the surface.
#[derive(Debug, Clone, Copy, Default)]
struct Latest {
    hull_pressure: Option<f64>,
    pitch: f64,
    roll: f64,
    pitch_rate: f64,
    water_celsius: Option<f64>,
    relief_open: bool,
    supply_left: Option<f64>,
    seen_reading: bool,
}

/// The virtual controller board.
pub struct Board {
    cfg: BoardConfig,
    ctrl: Box<dyn Controller + Send>,
    pending: Vec<Pending>,
    /// Lockstep: the backup line's bytes the plant had written at its last `SerialMark`.
    nmea_mark: Option<u32>,
    /// Lockstep: a Sync waiting for those bytes, the board time it came and until when it waits.
    waiting_sync: Option<(messages::Sync, SimTime, SimTime)>,
    /// The control clock: the last Sync's time (lockstep) or the board's clock (real time).
    control_now: SimTime,
    last_sync: Option<SimTime>,
    /// The last Sync's time, in either mode.
    plant_now: SimTime,
    next_ctrl: SimTime,
    next_status: SimTime,
    next_can_heartbeat: SimTime,
    next_mav_heartbeat: SimTime,
    next_telemetry: SimTime,
    next_attitude: SimTime,
    next_pressure: SimTime,
    command: ValveCommand,
    last_output: ControlOutput,
    abort_dump: Option<f64>,
    alarms: Alarms,
    latest: Latest,
    nmea: nmea::Decoder,
    scanner: Scanner,
    signer: Option<Signer>,
    /// With a signing key: checks what the surface sends.
    verifier: Option<Verifier>,
    /// The last `COMMAND_LONG` executed and its answer, to re-answer a retransmission.
    last_command: Option<(u8, u8, CommandLong, salvage::MavResult)>,
    valve_seq: u8,
    status_seq: u8,
    heartbeat_seq: u8,
    mav_seq: u8,
    can_out: VecDeque<CanFrame>,
    mav_out: VecDeque<RawFrame>,
    events: VecDeque<BoardEvent>,
    controller_events: Vec<(SimTime, ControllerEvent)>,
    plant_stopping: bool,
    stopping: bool,
    /// The board's clock as last seen (for signing timestamps).
    mav_clock: SimTime,
    stats: BoardStats,
}

impl fmt::Debug for Board {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Board")
            .field("timing", &self.cfg.timing)
            .field("control_now", &self.control_now)
            .field("command", &self.command)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

fn seq_next(seq: &mut u8) -> u8 {
    let s = *seq;
    *seq = (*seq + 1) & 0x0F;
    s
}

fn ms(t: SimTime) -> u32 {
    (t.as_nanos() / 1_000_000).min(u64::from(u32::MAX)) as u32
}

impl Board {
    /// A board with `controller`, booting at board time zero: the controller's first tick (at
    /// time zero) is made now, as `bench sim` makes it before the first step.
    pub fn new(cfg: BoardConfig, mut controller: Box<dyn Controller + Send>) -> Board {
        let first = controller.tick(SimTime::ZERO);
        let signer = cfg
            .mavlink
            .signing
            .as_ref()
            .map(|(key, link)| Signer::new(key.clone(), *link));
        let verifier = cfg
            .mavlink
            .signing
            .as_ref()
            .map(|(key, _)| Verifier::new(key.clone()));
        let mut board = Board {
            next_ctrl: SimTime::from_nanos(cfg.control_period_ns),
            next_status: SimTime::ZERO,
            next_can_heartbeat: SimTime::ZERO,
            next_mav_heartbeat: SimTime::ZERO,
            next_telemetry: SimTime::ZERO,
            next_attitude: SimTime::ZERO,
            next_pressure: SimTime::ZERO,
            command: first.command,
            last_output: first,
            ctrl: controller,
            pending: Vec::new(),
            nmea_mark: None,
            waiting_sync: None,
            control_now: SimTime::ZERO,
            last_sync: None,
            plant_now: SimTime::ZERO,
            abort_dump: None,
            alarms: Alarms::default(),
            latest: Latest::default(),
            nmea: nmea::Decoder::new(),
            scanner: Scanner::new(),
            signer,
            verifier,
            last_command: None,
            valve_seq: 0,
            status_seq: 0,
            heartbeat_seq: 0,
            mav_seq: 0,
            can_out: VecDeque::new(),
            mav_out: VecDeque::new(),
            events: VecDeque::new(),
            controller_events: Vec::new(),
            plant_stopping: false,
            stopping: false,
            mav_clock: SimTime::ZERO,
            stats: BoardStats::default(),
            cfg,
        };
        board.push_event(BoardEvent::Control(first));
        board.after_tick();
        if board.cfg.timing == Timing::Realtime {
            // A real board commands its valves from boot; in lockstep the first Sync asks.
            board.send_valve_command(None);
        }
        board
    }

    /// The configuration.
    pub fn config(&self) -> &BoardConfig {
        &self.cfg
    }

    /// The counters.
    pub fn stats(&self) -> &BoardStats {
        &self.stats
    }

    /// The valve command in force.
    pub fn command(&self) -> ValveCommand {
        self.command
    }

    /// The control clock: the last Sync's time (lockstep) or the board's clock (real time).
    pub fn control_time(&self) -> SimTime {
        self.control_now
    }

    /// The plant's time as of the last Sync heard, in either mode (zero before the first):
    /// the time the scenario's fault windows are in.
    pub fn plant_time(&self) -> SimTime {
        self.plant_now
    }

    /// The last control tick's output.
    pub fn last_output(&self) -> &ControlOutput {
        &self.last_output
    }

    /// Whether the surface aborted the lift.
    pub fn aborted(&self) -> bool {
        self.abort_dump.is_some()
    }

    /// Whether the plant's heartbeat said it is stopping (the run is over).
    pub fn plant_stopping(&self) -> bool {
        self.plant_stopping
    }

    /// The controller (for inspection).
    pub fn controller(&self) -> &(dyn Controller + Send) {
        self.ctrl.as_ref()
    }

    // ---- inputs ----

    /// A CAN frame arrived at board time `now`.
    pub fn handle_can(&mut self, now: SimTime, frame: &CanFrame) {
        self.stats.can_frames += 1;
        let decoded = catalog::from_frame(frame);
        // The plant's next frames while a Sync waits: it went on without the answer.
        if let Ok(
            Decoded::Measurement { .. }
            | Decoded::Other(Message::Sync(_) | Message::SerialMark(_) | Message::PlantHeartbeat(_)),
        ) = &decoded
        {
            self.release_sync(true);
        }
        match decoded {
            Ok(Decoded::Measurement { measurement, .. }) => {
                self.stats.sensor_frames += 1;
                match self.cfg.timing {
                    Timing::Lockstep => self.hold(Pending::Primary(measurement)),
                    Timing::Realtime => {
                        self.feed(Pending::Primary(measurement), now);
                        self.urgent_tick(now);
                    }
                }
            }
            Ok(Decoded::ValveCommand { .. }) => self.stats.foreign_valve_commands += 1,
            Ok(Decoded::Other(Message::Sync(sync))) => {
                self.stats.syncs += 1;
                let ms = (sync.sim_time * 1000.0).round().max(0.0) as u64;
                self.plant_now = SimTime::from_nanos(ms * 1_000_000);
                if self.cfg.timing == Timing::Lockstep {
                    if self.nmea_behind() {
                        self.stats.nmea_waits += 1;
                        self.waiting_sync = Some((sync, now, now.plus_nanos(NMEA_WAIT_NS)));
                    } else {
                        self.on_sync(now, &sync);
                    }
                }
            }
            Ok(Decoded::Other(Message::SerialMark(m))) => {
                if self.cfg.timing == Timing::Lockstep {
                    self.nmea_mark = Some(m.nmea_bytes);
                }
            }
            Ok(Decoded::Other(Message::PlantHeartbeat(hb))) => {
                self.stats.plant_heartbeats += 1;
                if hb.state == messages::State::Stopping && !self.plant_stopping {
                    self.plant_stopping = true;
                    self.push_event(BoardEvent::PlantStopping);
                }
            }
            Ok(Decoded::Other(_)) => {}
            Err(_) => self.stats.can_undecodable += 1,
        }
    }

    /// Bytes from the backup sensors' serial line arrived at board time `now`.
    pub fn handle_nmea(&mut self, now: SimTime, bytes: &[u8]) {
        self.stats.nmea_bytes += bytes.len() as u64;
        self.nmea.push(bytes);
        let mut got = Vec::new();
        while let Some(sentence) = self.nmea.next_sentence() {
            match super::nmea::backup_measurement(&sentence) {
                Some(m) => got.push(m),
                None => self.stats.nmea_unrecognised += 1,
            }
        }
        self.stats.nmea = *self.nmea.stats();
        for m in got {
            self.stats.backup_readings += 1;
            match self.cfg.timing {
                Timing::Lockstep => self.hold(Pending::Backup(m)),
                Timing::Realtime => {
                    self.feed(Pending::Backup(m), now);
                    self.urgent_tick(now);
                }
            }
        }
        if !self.nmea_behind() {
            self.release_sync(false);
        }
    }

    /// Bytes from the surface (MAVLink) arrived at board time `now`.
    pub fn handle_mavlink(&mut self, now: SimTime, bytes: &[u8]) {
        self.stats.mavlink_bytes_in += bytes.len() as u64;
        self.scanner.push(bytes);
        let mut frames = Vec::new();
        while let Some(f) = self.scanner.next_frame() {
            frames.push(f.to_owned());
        }
        self.stats.mavlink_scan = self.scanner.counts();
        for f in &frames {
            self.on_mavlink_frame(now, f.as_frame());
        }
    }

    /// The next board time at which [`handle_timeout`](Board::handle_timeout) has work.
    pub fn poll_timeout(&self) -> SimTime {
        let m = self
            .next_mav_heartbeat
            .min(self.next_telemetry)
            .min(self.next_attitude)
            .min(self.next_pressure);
        match self.cfg.timing {
            Timing::Lockstep => match self.waiting_sync {
                Some((_, _, until)) => m.min(until),
                None => m,
            },
            Timing::Realtime => m
                .min(self.next_ctrl)
                .min(self.next_status)
                .min(self.next_can_heartbeat),
        }
    }

    /// Does what is due at board time `now`: the MAVLink streams and, in real time, the
    /// control tick and the CAN status frames.
    pub fn handle_timeout(&mut self, now: SimTime) {
        if self.waiting_sync.is_some_and(|(_, _, until)| now >= until) {
            self.release_sync(true);
        }
        if self.cfg.timing == Timing::Realtime {
            self.control_now = self.control_now.max(now);
            if now >= self.next_ctrl {
                self.control_now = now;
                self.tick(now);
                self.send_valve_command(None);
                let period = self.cfg.control_period_ns;
                self.next_ctrl = self.next_ctrl.plus_nanos(period);
                if self.next_ctrl <= now {
                    let behind = (now.as_nanos() - self.next_ctrl.as_nanos()) / period + 1;
                    self.stats.missed_periods += behind;
                    self.next_ctrl = self.next_ctrl.plus_nanos(behind * period);
                }
            }
            self.can_periodic(now, now);
        }
        self.mavlink_periodic(now);
    }

    /// Stops: a last heartbeat with state `Stopping` on CAN and MAVLink.
    pub fn shutdown(&mut self, now: SimTime) {
        self.stopping = true;
        self.mav_clock = self.mav_clock.max(now);
        self.send_can_heartbeat(now);
        self.send_mav_heartbeat();
        self.send_text(salvage::MavSeverity::MAV_SEVERITY_NOTICE, "board stopping");
    }

    // ---- outputs ----

    /// The next CAN frame to send.
    pub fn poll_can(&mut self) -> Option<CanFrame> {
        self.can_out.pop_front()
    }

    /// The next MAVLink frame to send.
    pub fn poll_mavlink(&mut self) -> Option<RawFrame> {
        self.mav_out.pop_front()
    }

    /// The next board event.
    pub fn poll_event(&mut self) -> Option<BoardEvent> {
        self.events.pop_front()
    }

    // ---- internals ----

    fn push_event(&mut self, e: BoardEvent) {
        if self.events.len() >= self.cfg.event_queue {
            self.events.pop_front();
            self.stats.events_dropped += 1;
        }
        self.events.push_back(e);
    }

    /// Lockstep: whether the backup line's bytes announced by the last `SerialMark` are still on
    /// their way (the counts compared modulo 2^32, as the mark carries them).
    fn nmea_behind(&self) -> bool {
        self.nmea_mark
            .is_some_and(|mark| ((self.stats.nmea_bytes as u32).wrapping_sub(mark) as i32) < 0)
    }

    /// Lockstep: answers the Sync that waited for the backup line, if one did; `expired` when
    /// it goes without the bytes it waited for.
    fn release_sync(&mut self, expired: bool) {
        if let Some((sync, now, _)) = self.waiting_sync.take() {
            self.stats.nmea_waits_expired += u64::from(expired);
            self.on_sync(now, &sync);
        }
    }

    /// Lockstep: keeps a reading for the next Sync, dropping the oldest beyond [`MAX_PENDING`].
    fn hold(&mut self, p: Pending) {
        if self.pending.len() >= MAX_PENDING {
            self.pending.remove(0);
            self.stats.pending_dropped += 1;
        }
        self.pending.push(p);
    }

    fn feed(&mut self, p: Pending, at: SimTime) {
        let (m, backup) = match p {
            Pending::Primary(m) => (m, false),
            Pending::Backup(m) => (m, true),
        };
        let r = Reading {
            sampled_at: at,
            value: m,
        };
        if backup {
            self.ctrl.on_backup_reading(&r);
        } else {
            self.ctrl.on_reading(&r);
        }
        self.note_latest(&m, backup);
    }

    /// Keeps the latest values for the surface; a backup value only while the controller
    /// uses the backup of that kind (asked after the reading was fed).
    fn note_latest(&mut self, m: &Measurement, backup: bool) {
        let uses = |id| !backup || self.ctrl.using_backup(id);
        let (hull, attitude) = (uses(SensorId::HullPressure), uses(SensorId::Attitude));
        let l = &mut self.latest;
        l.seen_reading = true;
        match *m {
            Measurement::HullPressure { pressure } if hull => l.hull_pressure = Some(pressure),
            Measurement::Attitude {
                pitch,
                roll,
                pitch_rate,
                ..
            } => {
                l.pitch = pitch;
                l.roll = roll;
                l.pitch_rate = pitch_rate;
            }
            Measurement::Inclination { pitch, roll } if attitude => {
                l.pitch = pitch;
                l.roll = roll;
            }
            Measurement::BagStatus { relief_open, .. } => l.relief_open = relief_open,
            Measurement::GasLine { supply_left, .. } => l.supply_left = Some(supply_left),
            Measurement::WaterTemperature { celsius } => l.water_celsius = Some(celsius),
            _ => {}
        }
    }

    fn urgent_tick(&mut self, now: SimTime) {
        if self.ctrl.wants_tick() {
            self.stats.urgent_ticks += 1;
            self.control_now = now;
            self.tick(now);
            if self.cfg.timing == Timing::Realtime {
                self.send_valve_command(None);
            }
        }
    }

    fn on_sync(&mut self, _now: SimTime, sync: &messages::Sync) {
        let ms = (sync.sim_time * 1000.0).round().max(0.0) as u64;
        let t = SimTime::from_nanos(ms * 1_000_000);
        if self.last_sync.is_some_and(|last| t < last) {
            self.stats.syncs_backwards += 1;
        }
        self.last_sync = Some(t);
        self.control_now = t;
        let pending = std::mem::take(&mut self.pending);
        // The CAN readings first, then the serial backups (each in arrival order): whether a
        // backup is used depends on the primary's freshness at this Sync, not on which line
        // happened to deliver first.
        for p in pending.iter().filter(|p| matches!(p, Pending::Primary(_))) {
            self.feed(*p, t);
        }
        for p in pending.iter().filter(|p| matches!(p, Pending::Backup(_))) {
            self.feed(*p, t);
        }
        self.pending = pending;
        self.pending.clear();
        let periodic = t >= self.next_ctrl;
        if periodic || self.ctrl.wants_tick() {
            if !periodic {
                self.stats.urgent_ticks += 1;
            }
            self.tick(t);
            if periodic {
                self.next_ctrl = self.next_ctrl.plus_nanos(self.cfg.control_period_ns);
            }
        }
        // The status and heartbeat go before the answer: the answer releases the plant's next
        // step, so whatever the board says about this Sync reaches every member of the bus
        // before the next Sync can (a frame after the answer could be overtaken by it, and the
        // bench would then date a phase change one step late, depending on the load).
        self.can_periodic(t, t);
        if self.cfg.next_sync {
            let next = messages::NextSync {
                sim_time: self.next_wake().as_secs_f64(),
                seq: sync.seq,
            };
            self.can_out.push_back(next.encode().frame);
        }
        self.send_valve_command(Some(sync.seq));
    }

    /// Lockstep: the plant time of the next Sync the board has work at (a tick, a status, a
    /// heartbeat); readings that come before it are answered at their own Sync anyway.
    pub fn next_wake(&self) -> SimTime {
        self.next_ctrl
            .min(self.next_status)
            .min(self.next_can_heartbeat)
    }

    fn tick(&mut self, now: SimTime) {
        self.stats.ticks += 1;
        let out = self.ctrl.tick(now);
        self.command = match self.abort_dump {
            Some(dump) => ValveCommand { fill: 0.0, dump },
            None => out.command,
        };
        self.last_output = out;
        self.push_event(BoardEvent::Control(out));
        self.after_tick();
    }

    /// Events and alarms after a tick or a request.
    fn after_tick(&mut self) {
        let mut evs = std::mem::take(&mut self.controller_events);
        self.ctrl.drain_events(&mut evs);
        for (t, e) in evs.drain(..) {
            self.announce(&e);
            self.push_event(BoardEvent::Controller(t, e));
        }
        self.controller_events = evs;
        let alarms = self.ctrl.alarms();
        let before = self.alarms;
        self.alarms = alarms;
        use salvage::MavSeverity::*;
        if alarms.sensor_stale && !before.sensor_stale {
            self.send_text(MAV_SEVERITY_WARNING, "alarm: sensor stale");
        } else if !alarms.sensor_stale && before.sensor_stale {
            self.send_text(MAV_SEVERITY_INFO, "sensors fresh again");
        }
        if alarms.supply_low && !before.supply_low {
            self.send_text(MAV_SEVERITY_CRITICAL, "alarm: gas supply exhausted");
        }
    }

    /// A `STATUSTEXT` for the events the surface should hear of.
    fn announce(&mut self, e: &ControllerEvent) {
        if let Some(a) = e.announcement() {
            self.send_text(telemetry::mav_severity(a.severity), &a.text);
        }
    }

    fn send_valve_command(&mut self, seq: Option<u8>) {
        let seq = seq.unwrap_or_else(|| seq_next(&mut self.valve_seq));
        self.can_out
            .push_back(catalog::command_to_frame(&self.command, seq).frame);
        self.stats.valve_commands += 1;
    }

    /// `ControllerStatus` and `ControllerHeartbeat` when due on the control clock `t`;
    /// `uptime` is the board's clock.
    fn can_periodic(&mut self, t: SimTime, uptime: SimTime) {
        if t >= self.next_status {
            self.next_status = t.plus_nanos(self.cfg.status_period_ns);
            let phase = phase::to_can(self.last_output.phase, self.abort_dump.is_some());
            let a = self.alarms;
            let status = messages::ControllerStatus {
                phase,
                alarm_sensor_stale: a.sensor_stale,
                alarm_design_failed: a.design_failed,
                alarm_supply_low: a.supply_low,
                alarm_command_limited: a.command_limited,
                sigma: self.last_output.sigma,
                seq: seq_next(&mut self.status_seq),
            };
            self.can_out.push_back(status.encode().frame);
            self.stats.status_frames += 1;
        }
        if t >= self.next_can_heartbeat {
            self.next_can_heartbeat = t.plus_nanos(self.cfg.heartbeat_period_ns);
            self.send_can_heartbeat(uptime);
        }
    }

    fn node_state(&self) -> messages::State {
        if self.stopping {
            messages::State::Stopping
        } else if !self.latest.seen_reading {
            messages::State::Booting
        } else if self.abort_dump.is_some() || self.alarms != Alarms::default() {
            messages::State::Degraded
        } else {
            messages::State::Operational
        }
    }

    fn send_can_heartbeat(&mut self, uptime: SimTime) {
        let hb = messages::ControllerHeartbeat {
            node_id: messages::NodeId::from_raw(self.cfg.node_id),
            state: self.node_state(),
            seq: seq_next(&mut self.heartbeat_seq),
            uptime: uptime.as_secs_f64(),
        };
        self.can_out.push_back(hb.encode().frame);
        self.stats.heartbeat_frames += 1;
    }
}
