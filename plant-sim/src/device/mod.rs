//! The plant as the vessel's CAN devices: a sans-IO node around [`Plant`] that turns each step
//! into the frames the sensor nodes would send and takes the controller board's valve commands
//! from the bus.
//!
//! Per step ([`Device::step`]): the plant advances with the current command (or both valves
//! shut while the fail-safe holds), every delivered reading becomes its DBC frame with a 4-bit
//! sequence counter per message, a `PlantHeartbeat` goes out once per second of plant time and a
//! `Sync` (step index, plant time after the step) closes the step, after a `SerialMark` (the bytes
//! written to the serial backup line so far) when the step wrote to that line. Frames from the bus go to
//! [`Device::on_frame`]; a `ValveCommand` whose `Seq` equals the last `Sync`'s answers that step.
//!
//! Event-driven ([`Device::advance`]): the same steps, bit for bit, taken alone up to the next
//! instant at which something must cross the bus, where the frames are those of the step that
//! ends there and a `Sync` closes them. The board says when it next needs a Sync in a
//! `NextSync` before its answer; a board that does not say gets one every step. So the board
//! sees every reading at the Sync of the step that delivered it, and ticks at its own times, as
//! in per-step lockstep: the same commands at the same plant times, the same trajectory.
//!
//! Fail-safe: no `ValveCommand` for [`FAILSAFE_TIMEOUT_NS`] of plant time closes both valves and
//! reports [`DeviceEventKind::FailSafeEngaged`]; the heartbeat's `State` is then `Degraded`.
//! The next command clears it ([`DeviceEventKind::FailSafeCleared`]).
//!
//! No clock and no I/O here: the `plant-sim` binary drives it over a real bus.

use protocols::can::CanFrame;
use protocols::catalog::{self, Decoded, messages};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::config::ScenarioFile;
use crate::events::Event;
pub use crate::events::{DeviceEvent, DeviceEventKind};
use crate::faults::{LinkFault, LinkFaultWindow};
use crate::ids::Link;
use crate::model::StateVector;
use crate::plant::{Plant, PlantInputs, Truth};
use crate::rng::fault_rng;

pub mod link;

/// No command for this long (plant time) shuts both valves.
pub const FAILSAFE_TIMEOUT_NS: u64 = 500_000_000;
/// Heartbeat period, plant time.
pub const HEARTBEAT_NS: u64 = 1_000_000_000;
/// The plant's node id on the bus.
pub const NODE_ID: u8 = 1;

/// What the device counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, JsonSchema, Serialize, Deserialize)]
pub struct DeviceStats {
    /// Steps taken.
    pub steps: u64,
    /// Sensor frames sent.
    pub sensor_frames: u64,
    /// Sensor values that saturated to their signal's range.
    pub saturated: u64,
    /// Valve commands received.
    pub commands: u64,
    /// Commands whose Seq did not answer the last Sync (late or duplicate).
    pub stale_commands: u64,
    /// Frames that did not decode as catalogue messages.
    pub undecodable: u64,
    /// Times the fail-safe engaged.
    pub failsafe_engaged: u64,
    /// Steps run with the valves forced shut.
    pub failsafe_steps: u64,
    /// Frames the plant's CAN driver did not send (a `frame_loss` or `bus_off` fault).
    pub can_lost_out: u64,
    /// Frames the plant's CAN driver dropped on receipt (a `frame_loss` or `bus_off` fault).
    pub can_lost_in: u64,
    /// Error-frame faults' error frames: counted, not put on the bus (socketcand raw mode
    /// cannot carry them).
    pub error_frames: u64,
    /// NMEA sentences the backup devices produced.
    pub nmea_sentences: u64,
    /// Of those, sentences that went out with no byte lost or corrupted.
    pub nmea_intact: u64,
    /// NMEA bytes written.
    pub nmea_bytes: u64,
    /// NMEA bytes a `byte_loss` fault removed.
    pub nmea_bytes_lost: u64,
    /// NMEA bytes a `corruption` fault changed.
    pub nmea_bytes_corrupted: u64,
}

/// What one [`Device::step`] produced.
#[derive(Debug)]
pub struct DeviceStep<'a> {
    /// Plant time after the step.
    pub time: SimTime,
    /// The state after the step.
    pub state: &'a StateVector,
    /// The plant's events.
    pub events: &'a [Event],
    /// Frames to send, in order: sensor frames, heartbeat, the `SerialMark` of a step that wrote
    /// to the backup line, then the Sync.
    pub frames: &'a [CanFrame],
    /// The Sync's Seq the answer must carry.
    pub sync_seq: u8,
    /// Whether an answer can come: `false` when a link fault kept the Sync off the bus.
    pub expect_answer: bool,
    /// Bytes for the serial backup line (NMEA 0183 `XDR` sentences), link faults applied.
    pub nmea: &'a [u8],
}

/// A link fault window with its own random stream.
struct LinkFaultState {
    window: LinkFaultWindow,
    rng: ChaCha8Rng,
}

/// The link faults of one link, applied by the plant's drivers.
struct LinkFaults(Vec<LinkFaultState>);

impl LinkFaults {
    fn new(file: &ScenarioFile, link: Link) -> LinkFaults {
        let windows = file
            .fault_schedule()
            .map(|s| s.link_faults(link))
            .unwrap_or_default();
        LinkFaults(
            windows
                .into_iter()
                .map(|w| LinkFaultState {
                    rng: fault_rng(file.scenario.seed, w.index),
                    window: w,
                })
                .collect(),
        )
    }

    /// Whether a CAN frame with `id` is lost at `t` (bus-off, or frame loss drawn).
    fn can_lost(&mut self, t: SimTime, id: u32) -> bool {
        let mut lost = false;
        for f in &mut self.0 {
            if !f.window.window.contains(t) {
                continue;
            }
            match &f.window.fault {
                LinkFault::BusOff => lost = true,
                LinkFault::FrameLoss { probability, ids }
                    if (ids.is_empty() || ids.contains(&id))
                        && f.rng.random::<f64>() < *probability =>
                {
                    lost = true;
                }
                _ => {}
            }
        }
        lost
    }

    /// Error frames due in a step of `h` seconds at `t`.
    fn error_frames(&mut self, t: SimTime, h: f64) -> u64 {
        let mut n = 0;
        for f in &mut self.0 {
            if let LinkFault::ErrorFrames { rate } = f.window.fault
                && f.window.window.contains(t)
                && f.rng.random::<f64>() < rate * h
            {
                n += 1;
            }
        }
        n
    }

    /// Serial faults on one byte at `t`: `None` lost, else the byte (maybe corrupted) and
    /// whether it was.
    fn serial_byte(&mut self, t: SimTime, b: u8) -> Option<(u8, bool)> {
        let mut out = (b, false);
        for f in &mut self.0 {
            if !f.window.window.contains(t) {
                continue;
            }
            match f.window.fault {
                LinkFault::ByteLoss { probability } if f.rng.random::<f64>() < probability => {
                    return None;
                }
                LinkFault::Corruption { probability } if f.rng.random::<f64>() < probability => {
                    // Flip one to eight bits: never the same byte again.
                    let mask: u8 = f.rng.random::<u8>().max(1);
                    out = (out.0 ^ mask, true);
                }
                _ => {}
            }
        }
        Some(out)
    }

    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Whether the step ending at `t` is inside a window or the step before one (`step_ns`
    /// long): the steps event-driven lockstep takes one at a time.
    fn near(&self, t: SimTime, step_ns: u64) -> bool {
        self.0
            .iter()
            .any(|f| f.window.window.contains(t) || f.window.window.contains(t.plus_nanos(step_ns)))
    }

    /// The first time after `t` from which [`LinkFaults::near`] holds (a window's start less
    /// a step), or never.
    fn next_near(&self, t: SimTime, step_ns: u64) -> SimTime {
        self.0
            .iter()
            .map(|f| SimTime::from_nanos(f.window.window.start.as_nanos().saturating_sub(step_ns)))
            .filter(|&s| s > t)
            .min()
            .unwrap_or(SimTime(u64::MAX))
    }
}

/// Every fault window's edges (starts and ends), sorted, without repeats.
fn fault_edges(file: &ScenarioFile) -> Vec<SimTime> {
    let Ok(schedule) = file.fault_schedule() else {
        return Vec::new();
    };
    let mut edges: Vec<SimTime> = schedule
        .faults()
        .iter()
        .flat_map(|f| std::iter::once(f.window.start).chain(f.window.end))
        .collect();
    edges.sort_unstable();
    edges.dedup();
    edges
}

/// The plant and its CAN devices.
pub struct Device {
    plant: Plant,
    end: SimTime,
    inputs: PlantInputs,
    command: ValveCommand,
    last_command: Option<SimTime>,
    failsafe: bool,
    sensor_seq: [u8; 8],
    sync_seq: u8,
    next_sync_seq: u8,
    heartbeat_seq: u8,
    mark_seq: u8,
    next_heartbeat: SimTime,
    frames: Vec<CanFrame>,
    nmea: Vec<u8>,
    sentence: Vec<u8>,
    can_faults: LinkFaults,
    nmea_faults: LinkFaults,
    /// Every fault window's start and end, in order: instants with a Sync of their own.
    fault_edges: Vec<SimTime>,
    /// Event-driven: the Sync the board asked for last (its `NextSync`), else the next step.
    board_wake: SimTime,
    device_events: Vec<DeviceEvent>,
    stats: DeviceStats,
}

impl Device {
    /// A device for a scenario, at t = 0 with both valves shut.
    pub fn new(file: &ScenarioFile) -> Device {
        Device {
            plant: Plant::new(file),
            end: SimTime::from_secs_f64(file.scenario.duration),
            inputs: PlantInputs::default(),
            command: ValveCommand::CLOSED,
            last_command: None,
            failsafe: false,
            sensor_seq: [0; 8],
            sync_seq: 0,
            next_sync_seq: 0,
            heartbeat_seq: 0,
            mark_seq: 0,
            next_heartbeat: SimTime::ZERO,
            frames: Vec::with_capacity(16),
            nmea: Vec::with_capacity(256),
            sentence: Vec::with_capacity(96),
            can_faults: LinkFaults::new(file, Link::Can),
            nmea_faults: LinkFaults::new(file, Link::Nmea),
            fault_edges: fault_edges(file),
            board_wake: SimTime::ZERO,
            device_events: Vec::with_capacity(2),
            stats: DeviceStats::default(),
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Plant time now.
    pub fn time(&self) -> SimTime {
        self.plant.time()
    }

    /// Whether the scenario's duration has been run.
    pub fn finished(&self) -> bool {
        self.plant.time() >= self.end
    }

    /// The ground truth now.
    pub fn truth(&self) -> Truth {
        self.plant.truth()
    }

    /// Whether the fail-safe holds the valves shut.
    pub fn failsafe(&self) -> bool {
        self.failsafe
    }

    /// The command the valves follow now (the board's, or shut under the fail-safe).
    pub fn applied_command(&self) -> ValveCommand {
        if self.failsafe {
            ValveCommand::CLOSED
        } else {
            self.command
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> DeviceStats {
        self.stats
    }

    /// The first frames before step 0: a heartbeat and `Sync(0)` at t = 0, so a lockstep board
    /// answers with its first command before the plant moves (as `bench sim` ticks at t = 0).
    pub fn start(&mut self) -> (&[CanFrame], u8) {
        self.frames.clear();
        self.heartbeat(SimTime::ZERO);
        self.sync(0, SimTime::ZERO);
        (&self.frames, self.sync_seq)
    }

    /// Advances the plant one step and gathers the frames it implies, a `Sync` last (per-step
    /// lockstep, and real time).
    pub fn step(&mut self) -> DeviceStep<'_> {
        self.check_failsafe();
        self.inputs.valve = self.applied_command();
        self.stats.steps += 1;
        self.stats.failsafe_steps += u64::from(self.failsafe);
        self.plant.step(&self.inputs);
        self.gather(true)
    }

    /// Event-driven lockstep: steps the plant alone (through [`Plant::advance`], bit for bit
    /// the steps [`Device::step`] takes) to the next instant at which something must cross the
    /// bus, or to `pause` (the driver's own instant: a truth record), whichever comes first.
    /// `each` is given every step's time and state.
    ///
    /// The instants that cross the bus, each closed by a `Sync` to answer: a step that
    /// delivered a reading (a CAN frame or serial backup bytes), the plant heartbeat, the
    /// Sync the board asked for in its last `NextSync` (the next step when it did not say), a
    /// fault window's start or end, the fail-safe deadline (500 ms after the last command),
    /// the end of the run. Within a step of a CAN link fault window and inside it, every step
    /// is such an instant: the faults draw from their random stream per frame and per step,
    /// as in per-step lockstep, and the commands the fault let through are taken when they
    /// come. A stop at `pause` or at a plant event alone sends nothing (`frames` empty,
    /// `expect_answer` false).
    pub fn advance<F: FnMut(SimTime, &StateVector)>(
        &mut self,
        pause: SimTime,
        each: F,
    ) -> DeviceStep<'_> {
        self.check_failsafe();
        let t0 = self.plant.time();
        let step_ns = self.plant.step_nanos();
        let next = t0.plus_nanos(step_ns);
        let sync_at = if self.can_faults.near(next, step_ns) {
            next
        } else {
            let deadline = if self.failsafe {
                SimTime(u64::MAX)
            } else {
                self.last_command
                    .unwrap_or(SimTime::ZERO)
                    .plus_nanos(FAILSAFE_TIMEOUT_NS)
            };
            let edge = self
                .fault_edges
                .iter()
                .copied()
                .find(|&e| e > t0)
                .unwrap_or(SimTime(u64::MAX));
            self.board_wake
                .min(self.next_heartbeat)
                .min(self.end)
                .min(deadline)
                .min(edge)
                .min(self.can_faults.next_near(t0, step_ns))
        };
        self.inputs.valve = self.applied_command();
        self.plant.advance(&self.inputs, sync_at.min(pause), each);
        let steps = (self.plant.time().as_nanos() - t0.as_nanos()) / step_ns;
        self.stats.steps += steps;
        if self.failsafe {
            self.stats.failsafe_steps += steps;
        }
        let at_instant = self.plant.time() >= sync_at;
        self.gather(at_instant)
    }

    /// Engages the fail-safe before a step starting now when the last command is
    /// [`FAILSAFE_TIMEOUT_NS`] old.
    fn check_failsafe(&mut self) {
        let t0 = self.plant.time();
        let stale = match self.last_command {
            Some(t) => t0.as_nanos().saturating_sub(t.as_nanos()) >= FAILSAFE_TIMEOUT_NS,
            None => t0.as_nanos() >= FAILSAFE_TIMEOUT_NS,
        };
        if stale && !self.failsafe {
            self.failsafe = true;
            self.stats.failsafe_engaged += 1;
            self.device_events.push(DeviceEvent {
                time: t0,
                kind: DeviceEventKind::FailSafeEngaged {
                    last_command: self.last_command,
                },
            });
        }
    }

    /// The frames and bytes of the plant's last step: its readings, the heartbeat when due,
    /// then (with `sync`, or whenever there is something to send) the `SerialMark` of a step
    /// that wrote to the backup line and the `Sync`; CAN link faults applied.
    fn gather(&mut self, sync: bool) -> DeviceStep<'_> {
        self.frames.clear();
        let step_s = 1e-9 * self.plant.step_nanos() as f64;
        let out = self.plant.last_output();
        let now = out.time;
        for r in out.readings {
            let idx = (r.value.sensor() as usize).min(7);
            let seq = self.sensor_seq[idx];
            // A measurement with no CAN frame (none of the CAN sensors makes one) is not sent.
            let Some(enc) = catalog::reading_to_frame(r, seq) else {
                continue;
            };
            self.sensor_seq[idx] = seq.wrapping_add(1) & 0x0F;
            self.stats.saturated += u64::from(enc.saturated_count());
            self.stats.sensor_frames += 1;
            self.frames.push(enc.frame);
        }
        self.nmea.clear();
        for r in out.backup_readings {
            self.sentence.clear();
            if backup_sentence(&r.value, &mut self.sentence) {
                self.stats.nmea_sentences += 1;
                let mut intact = true;
                for &b in &self.sentence {
                    match self.nmea_faults.serial_byte(now, b) {
                        None => {
                            self.stats.nmea_bytes_lost += 1;
                            intact = false;
                        }
                        Some((c, corrupted)) => {
                            if corrupted {
                                self.stats.nmea_bytes_corrupted += 1;
                                intact = false;
                            }
                            self.nmea.push(c);
                        }
                    }
                }
                self.stats.nmea_intact += u64::from(intact);
            }
        }
        self.stats.nmea_bytes += self.nmea.len() as u64;
        let events = out.events;
        let state = out.state;
        if now >= self.next_heartbeat {
            let f = heartbeat_frame(
                &mut self.next_heartbeat,
                &mut self.heartbeat_seq,
                self.failsafe,
                now,
            );
            self.frames.push(f);
        }
        let sync = sync || !self.frames.is_empty() || !self.nmea.is_empty();
        if !self.nmea.is_empty() {
            // Before the Sync: a lockstep board waits for these bytes before it answers it.
            self.frames.push(
                messages::SerialMark {
                    nmea_bytes: self.stats.nmea_bytes as u32,
                    seq: self.mark_seq,
                }
                .encode()
                .frame,
            );
            self.mark_seq = (self.mark_seq + 1) & 0x0F;
        }
        if sync {
            let f = sync_frame(
                &mut self.sync_seq,
                &mut self.next_sync_seq,
                self.stats.steps,
                now,
            );
            self.frames.push(f);
            // Until the answer's NextSync says otherwise, the next step.
            self.board_wake = now.plus_nanos(self.plant.step_nanos());
        }
        let mut expect_answer = sync;
        if !self.can_faults.is_empty() {
            let before = self.frames.len();
            let faults = &mut self.can_faults;
            let sync_id = messages::Sync::ID.raw();
            let mark_id = messages::SerialMark::ID.raw();
            self.frames.retain(|f| {
                // The mark is the bench's bookkeeping for the lockstep, not the vessel's traffic:
                // a link fault that took it would let the backup line's timing into the
                // trajectory again.
                if f.id().raw() == mark_id {
                    return true;
                }
                let lost = faults.can_lost(now, f.id().raw());
                if lost && f.id().raw() == sync_id {
                    expect_answer = false;
                }
                !lost
            });
            self.stats.can_lost_out += (before - self.frames.len()) as u64;
            self.stats.error_frames += self.can_faults.error_frames(now, step_s);
        }
        DeviceStep {
            time: now,
            state,
            events,
            frames: &self.frames,
            sync_seq: self.sync_seq,
            expect_answer,
            nmea: &self.nmea,
        }
    }

    /// The last heartbeat, `State = Stopping`, sent when the run is over so the board may stop.
    pub fn stop_frame(&mut self) -> CanFrame {
        let seq = self.heartbeat_seq;
        self.heartbeat_seq = (seq + 1) & 0x0F;
        messages::PlantHeartbeat {
            node_id: messages::NodeId::from_raw(NODE_ID),
            state: messages::State::Stopping,
            seq,
            uptime: self.plant.time().as_secs_f64(),
        }
        .encode()
        .frame
    }

    fn heartbeat(&mut self, now: SimTime) {
        let f = heartbeat_frame(
            &mut self.next_heartbeat,
            &mut self.heartbeat_seq,
            self.failsafe,
            now,
        );
        self.frames.push(f);
    }

    fn sync(&mut self, step: u64, now: SimTime) {
        let f = sync_frame(&mut self.sync_seq, &mut self.next_sync_seq, step, now);
        self.frames.push(f);
    }

    /// A frame from the bus at plant time `self.time()`. Returns `true` when it is the
    /// `ValveCommand` that answers the last Sync — also when a link fault dropped that answer
    /// at the plant's receiver (the plant knows, and does not wait for it).
    pub fn on_frame(&mut self, frame: &CanFrame) -> bool {
        let now = self.plant.time();
        if !self.can_faults.is_empty() && self.can_faults.can_lost(now, frame.id().raw()) {
            self.stats.can_lost_in += 1;
            return matches!(
                catalog::from_frame(frame),
                Ok(Decoded::ValveCommand { seq, .. }) if seq == self.sync_seq
            );
        }
        match catalog::from_frame(frame) {
            Ok(Decoded::ValveCommand { command, seq }) => {
                let now = self.plant.time();
                self.stats.commands += 1;
                self.command = command;
                self.last_command = Some(now);
                if self.failsafe {
                    self.failsafe = false;
                    self.device_events.push(DeviceEvent {
                        time: now,
                        kind: DeviceEventKind::FailSafeCleared,
                    });
                }
                let answers = seq == self.sync_seq;
                if !answers {
                    self.stats.stale_commands += 1;
                }
                answers
            }
            Ok(Decoded::Other(messages::Message::NextSync(n))) => {
                if n.seq == self.sync_seq {
                    let ms = (n.sim_time * 1000.0).round().max(0.0) as u64;
                    self.board_wake = SimTime::from_nanos(ms * 1_000_000);
                }
                false
            }
            Ok(_) => false,
            Err(_) => {
                self.stats.undecodable += 1;
                false
            }
        }
    }

    /// Moves the device events raised since the last call (by [`Device::step`] and
    /// [`Device::on_frame`]) into `out`.
    pub fn drain_events(&mut self, out: &mut Vec<DeviceEvent>) {
        out.append(&mut self.device_events);
    }
}

/// Talker of the backup devices' sentences (`YX`, transducer).
pub const NMEA_TALKER: [u8; 2] = *b"YX";

/// The `XDR` sentence of a backup reading: `$YXXDR,P,<Pa>,P,HULL*hh` for the hull pressure,
/// `$YXXDR,A,<deg>,D,PITCH,A,<deg>,D,ROLL*hh` for the inclinometer. `false` for other
/// measurements (or a value the sentence cannot carry).
pub fn backup_sentence(m: &protocols::sensor::Measurement, out: &mut Vec<u8>) -> bool {
    use protocols::nmea::{Measurement as Field, Talker, Transducer, Xdr};
    use protocols::sensor::Measurement;
    let Ok(talker) = Talker::new(NMEA_TALKER) else {
        return false;
    };
    let field = |transducer, value: f64, name: &str| Field {
        transducer,
        value: Some(value),
        name: name.to_string(),
    };
    let measurements = match *m {
        Measurement::HullPressure { pressure } => {
            vec![field(Transducer::PressurePascal, pressure, "HULL")]
        }
        Measurement::Inclination { pitch, roll } => vec![
            field(Transducer::AngleDegrees, pitch.to_degrees(), "PITCH"),
            field(Transducer::AngleDegrees, roll.to_degrees(), "ROLL"),
        ],
        _ => return false,
    };
    Xdr {
        talker,
        measurements,
    }
    .emit(out)
    .is_ok()
}

fn heartbeat_frame(next: &mut SimTime, seq: &mut u8, failsafe: bool, now: SimTime) -> CanFrame {
    *next = now.plus_nanos(HEARTBEAT_NS);
    let this = *seq;
    *seq = (this + 1) & 0x0F;
    let state = if failsafe {
        messages::State::Degraded
    } else {
        messages::State::Operational
    };
    messages::PlantHeartbeat {
        node_id: messages::NodeId::from_raw(NODE_ID),
        state,
        seq: this,
        uptime: now.as_secs_f64(),
    }
    .encode()
    .frame
}

/// Sync for step `step`; `seq` becomes the Seq it carries.
fn sync_frame(seq: &mut u8, next: &mut u8, step: u64, now: SimTime) -> CanFrame {
    *seq = *next;
    *next = (*seq + 1) & 0x0F;
    messages::Sync {
        step: step as u32,
        sim_time: now.as_secs_f64(),
        seq: *seq,
    }
    .encode()
    .frame
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> ScenarioFile {
        ScenarioFile::parse(
            "[scenario]\nname = \"t\"\nseabed_depth = 30.0\ntarget_depth = 5.0\nduration = 2.0\n",
            std::path::Path::new("t.toml"),
        )
        .unwrap()
    }

    fn command(seq: u8) -> CanFrame {
        catalog::command_to_frame(
            &ValveCommand {
                fill: 0.1,
                dump: 0.0,
            },
            seq,
        )
        .frame
    }

    #[test]
    fn sync_closes_each_step_and_the_answer_matches_its_seq() {
        let mut d = Device::new(&scenario());
        let (frames, seq) = d.start();
        assert_eq!(seq, 0);
        let last = catalog::from_frame(frames.last().unwrap()).unwrap();
        assert!(matches!(
            last,
            Decoded::Other(messages::Message::Sync(messages::Sync { step: 0, .. }))
        ));
        assert!(d.on_frame(&command(0)));
        let s = d.step();
        assert_eq!(s.sync_seq, 1);
        let seq = s.sync_seq;
        assert!(!d.on_frame(&command(0)), "an old Seq does not answer");
        assert!(d.on_frame(&command(seq)));
        assert_eq!(d.stats().stale_commands, 1);
        assert_eq!(d.applied_command().fill, 0.1);
    }

    #[test]
    fn a_link_fault_that_loses_every_frame_still_sends_the_serial_mark() {
        let text = "[scenario]\nname = \"t\"\nseabed_depth = 30.0\ntarget_depth = 5.0\n\
                    duration = 2.0\n\n[[faults]]\nstart = 0.0\nlink = \"can\"\n\
                    mode = \"frame_loss\"\nprobability = 1.0\n";
        let file = ScenarioFile::parse(text, std::path::Path::new("t.toml")).unwrap();
        let mut d = Device::new(&file);
        d.start();
        let mut marks = 0;
        for _ in 0..1500 {
            let s = d.step();
            let decoded: Vec<_> = s.frames.iter().map(catalog::from_frame).collect();
            if s.nmea.is_empty() {
                assert!(decoded.is_empty(), "every other frame is lost: {decoded:?}");
                continue;
            }
            let written = d.stats().nmea_bytes;
            let [Ok(Decoded::Other(messages::Message::SerialMark(m)))] = decoded.as_slice() else {
                panic!("a step that wrote to the backup line sends its mark alone: {decoded:?}");
            };
            assert_eq!(u64::from(m.nmea_bytes), written);
            marks += 1;
        }
        assert!(marks > 10, "the backup line wrote in {marks} steps");
        assert!(
            d.stats().can_lost_out > 1500,
            "the Syncs and readings were lost"
        );
    }

    #[test]
    fn silence_for_500_ms_shuts_the_valves_and_a_command_reopens_them() {
        let mut d = Device::new(&scenario());
        d.start();
        d.on_frame(&command(0));
        let mut ev = Vec::new();
        let mut engaged_at = None;
        for _ in 0..600 {
            d.step();
            d.drain_events(&mut ev);
            if d.failsafe() && engaged_at.is_none() {
                engaged_at = Some(d.time());
            }
        }
        // The last command came at t = 0: the step starting at 500 ms runs shut.
        assert_eq!(engaged_at, Some(SimTime::from_nanos(501_000_000)));
        assert_eq!(d.applied_command(), ValveCommand::CLOSED);
        assert_eq!(
            ev,
            vec![DeviceEvent {
                time: SimTime::from_nanos(500_000_000),
                kind: DeviceEventKind::FailSafeEngaged {
                    last_command: Some(SimTime::ZERO)
                }
            }]
        );
        d.on_frame(&command(3));
        assert!(!d.failsafe());
        d.drain_events(&mut ev);
        assert_eq!(ev[1].kind, DeviceEventKind::FailSafeCleared);
        assert_eq!(d.stats().failsafe_engaged, 1);
    }
}
