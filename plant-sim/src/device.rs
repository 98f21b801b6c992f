//! The plant as the vessel's CAN devices: a sans-IO node around [`Plant`] that turns each step
//! into the frames the sensor nodes would send and takes the controller board's valve commands
//! from the bus.
//!
//! Per step ([`Device::step`]): the plant advances with the current command (or both valves
//! shut while the fail-safe holds), every delivered reading becomes its DBC frame with a 4-bit
//! sequence counter per message, a `PlantHeartbeat` goes out once per second of plant time and a
//! `Sync` (step index, plant time after the step) closes the step. Frames from the bus go to
//! [`Device::on_frame`]; a `ValveCommand` whose `Seq` equals the last `Sync`'s answers that step.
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

use crate::model::StateVector;
use crate::plant::{Event, Plant, PlantInputs};
use crate::{ScenarioFile, Truth};

/// No command for this long (plant time) shuts both valves.
pub const FAILSAFE_TIMEOUT_NS: u64 = 500_000_000;
/// Heartbeat period, plant time.
pub const HEARTBEAT_NS: u64 = 1_000_000_000;
/// The plant's node id on the bus.
pub const NODE_ID: u8 = 1;

/// Something the device (not the physics) did.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum DeviceEventKind {
    /// No valve command for 500 ms: both valves closed.
    FailSafeEngaged {
        /// When the last command arrived (plant time), if one ever did.
        last_command: Option<SimTime>,
    },
    /// A command arrived again: the valves follow it.
    FailSafeCleared,
}

/// A device event with its plant time.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
pub struct DeviceEvent {
    /// When.
    pub time: SimTime,
    /// What.
    #[serde(flatten)]
    pub kind: DeviceEventKind,
}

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
    /// Frames to send, in order: sensor frames, heartbeat, then the Sync.
    pub frames: &'a [CanFrame],
    /// The Sync's Seq the answer must carry.
    pub sync_seq: u8,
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
    next_heartbeat: SimTime,
    frames: Vec<CanFrame>,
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
            next_heartbeat: SimTime::ZERO,
            frames: Vec::with_capacity(16),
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

    /// Advances the plant one step and gathers the frames it implies.
    pub fn step(&mut self) -> DeviceStep<'_> {
        self.frames.clear();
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
        if self.failsafe {
            self.stats.failsafe_steps += 1;
        }
        self.inputs.valve = self.applied_command();
        self.stats.steps += 1;
        let out = self.plant.step(&self.inputs);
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
        let f = sync_frame(
            &mut self.sync_seq,
            &mut self.next_sync_seq,
            self.stats.steps,
            now,
        );
        self.frames.push(f);
        DeviceStep {
            time: now,
            state,
            events,
            frames: &self.frames,
            sync_seq: self.sync_seq,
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
    /// `ValveCommand` that answers the last Sync.
    pub fn on_frame(&mut self, frame: &CanFrame) -> bool {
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

/// The truth link: what `plant-sim` tells the bench apart from the bus (ground truth, events,
/// timing), as a stream of records over a loopback TCP connection the bench listens on.
///
/// Each record is a tag byte then its body:
/// * `0x01` step: the plant time (u64 ns) and the [`StateVector`] (8 f64), little-endian,
///   72 bytes, once per plant step, so the bench's judge sees every step as in `bench sim`;
/// * `0x02` message: a u32 little-endian length and that many bytes of JSON, one [`Report`].
///
/// [`Decoder`] reads them back from any chunking of the stream.
pub mod link {
    use super::{DeviceEvent, DeviceStats, StateVector};
    use crate::model::NX;
    use crate::{Event, Truth};
    use protocols::time::SimTime;
    use schemars::JsonSchema;
    use serde::{Deserialize, Serialize};

    /// Tag of a step record.
    pub const TAG_STEP: u8 = 0x01;
    /// Tag of a JSON message.
    pub const TAG_MESSAGE: u8 = 0x02;
    /// Largest JSON message a decoder accepts.
    pub const MAX_MESSAGE: usize = 1 << 20;
    const STEP_BODY: usize = 8 + 8 * NX;

    /// Percentiles of a set of durations, ns.
    #[derive(Debug, Clone, Copy, PartialEq, Default, JsonSchema, Serialize, Deserialize)]
    pub struct Percentiles {
        /// Samples.
        pub count: u64,
        /// Median, ns.
        pub p50: u64,
        /// 99th percentile, ns.
        pub p99: u64,
        /// Largest, ns.
        pub max: u64,
    }

    impl Percentiles {
        /// From samples (sorted in place).
        pub fn of(samples: &mut [u64]) -> Percentiles {
            if samples.is_empty() {
                return Percentiles::default();
            }
            samples.sort_unstable();
            let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
            Percentiles {
                count: samples.len() as u64,
                p50: at(0.5),
                p99: at(0.99),
                max: samples[samples.len() - 1],
            }
        }
    }

    /// The wall-clock figures of a run.
    #[derive(Debug, Clone, Copy, PartialEq, Default, JsonSchema, Serialize, Deserialize)]
    pub struct Timing {
        /// `lockstep` or `realtime`.
        pub realtime: bool,
        /// Wall-clock duration of the run, s.
        pub wall_seconds: f64,
        /// Plant time over wall time.
        pub speed: f64,
        /// Execution time of each step (plant step and frame encoding), ns.
        pub step_exec: Percentiles,
        /// Real time: lateness of each step's frames against the ideal 1 kHz grid, ns.
        pub send_jitter: Percentiles,
        /// Real time: steps that finished after the next step's deadline.
        pub overruns: u64,
        /// Lockstep: wall time from Sync sent to the matching command received, ns.
        pub round_trip: Percentiles,
        /// Lockstep: steps whose command did not come within the wall-clock timeout.
        pub answer_timeouts: u64,
    }

    /// One JSON message of the truth link.
    #[derive(Debug, Clone, PartialEq, JsonSchema, Serialize, Deserialize)]
    #[serde(tag = "type", rename_all = "snake_case")]
    pub enum Report {
        /// The first record: what runs.
        Hello {
            /// Scenario name.
            scenario: String,
            /// Seed in use.
            seed: u64,
            /// Whether the plant runs on the wall clock.
            realtime: bool,
        },
        /// Ground truth at the truth rate.
        Truth(Truth),
        /// A plant event.
        Event(Event),
        /// A device event (fail-safe).
        Device(DeviceEvent),
        /// The last records: the counts, the timing and the final truth.
        End {
            /// The device's counts.
            stats: DeviceStats,
            /// Wall-clock figures.
            timing: Timing,
            /// The state at the end.
            truth: Truth,
        },
    }

    /// Appends a step record.
    pub fn put_step(out: &mut Vec<u8>, time: SimTime, x: &StateVector) {
        out.push(TAG_STEP);
        out.extend_from_slice(&time.as_nanos().to_le_bytes());
        for v in x {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }

    /// Appends a message record.
    pub fn put_report(out: &mut Vec<u8>, report: &Report) {
        out.push(TAG_MESSAGE);
        let at = out.len();
        out.extend_from_slice(&[0; 4]);
        // Serialising these plain types into a Vec cannot fail.
        let _ = serde_json::to_writer(&mut *out, report);
        let len = (out.len() - at - 4) as u32;
        out[at..at + 4].copy_from_slice(&len.to_le_bytes());
    }

    /// A decoded record.
    #[derive(Debug, Clone, PartialEq)]
    pub enum Record {
        /// A plant step.
        Step(SimTime, StateVector),
        /// A message.
        Report(Box<Report>),
    }

    /// Why the stream is unreadable (the link then ends).
    #[derive(Debug, thiserror::Error)]
    pub enum LinkError {
        /// A tag byte no record has.
        #[error("truth link: unknown record tag 0x{0:02x}")]
        Tag(u8),
        /// A message longer than [`MAX_MESSAGE`].
        #[error("truth link: message of {0} bytes is too long")]
        TooLong(usize),
        /// A message that is not a [`Report`].
        #[error("truth link: bad message: {0}")]
        Json(#[from] serde_json::Error),
    }

    /// Reads records from the stream's bytes.
    #[derive(Debug, Default)]
    pub struct Decoder {
        buf: Vec<u8>,
        pos: usize,
    }

    impl Decoder {
        /// An empty decoder.
        pub fn new() -> Decoder {
            Decoder::default()
        }

        /// Adds received bytes.
        pub fn push(&mut self, bytes: &[u8]) {
            if self.pos > 0 && self.pos == self.buf.len() {
                self.buf.clear();
                self.pos = 0;
            } else if self.pos > 64 * 1024 {
                self.buf.drain(..self.pos);
                self.pos = 0;
            }
            self.buf.extend_from_slice(bytes);
        }

        /// The next complete record, `Ok(None)` when more bytes are needed.
        pub fn next_record(&mut self) -> Result<Option<Record>, LinkError> {
            let rest = &self.buf[self.pos..];
            let Some(&tag) = rest.first() else {
                return Ok(None);
            };
            match tag {
                TAG_STEP => {
                    if rest.len() < 1 + STEP_BODY {
                        return Ok(None);
                    }
                    let b = &rest[1..1 + STEP_BODY];
                    let word = |i: usize| {
                        let mut w = [0u8; 8];
                        w.copy_from_slice(&b[i * 8..i * 8 + 8]);
                        w
                    };
                    let t = SimTime::from_nanos(u64::from_le_bytes(word(0)));
                    let mut x = [0.0; NX];
                    for (i, v) in x.iter_mut().enumerate() {
                        *v = f64::from_le_bytes(word(i + 1));
                    }
                    self.pos += 1 + STEP_BODY;
                    Ok(Some(Record::Step(t, x)))
                }
                TAG_MESSAGE => {
                    if rest.len() < 5 {
                        return Ok(None);
                    }
                    let len = u32::from_le_bytes([rest[1], rest[2], rest[3], rest[4]]) as usize;
                    if len > MAX_MESSAGE {
                        return Err(LinkError::TooLong(len));
                    }
                    if rest.len() < 5 + len {
                        return Ok(None);
                    }
                    let r: Report = serde_json::from_slice(&rest[5..5 + len])?;
                    self.pos += 5 + len;
                    Ok(Some(Record::Report(Box::new(r))))
                }
                other => Err(LinkError::Tag(other)),
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn records_round_trip_in_any_chunking() {
            let mut out = Vec::new();
            let x = [1.0, -2.5, 3.0, 0.0, 5.0, 6.0, 7.0, f64::MAX];
            put_step(&mut out, SimTime::from_nanos(42), &x);
            let hello = Report::Hello {
                scenario: "s".into(),
                seed: 7,
                realtime: false,
            };
            put_report(&mut out, &hello);
            put_step(&mut out, SimTime::from_nanos(43), &x);
            for chunk in [1, 3, 7, 1000] {
                let mut d = Decoder::new();
                let mut got = Vec::new();
                for c in out.chunks(chunk) {
                    d.push(c);
                    while let Some(r) = d.next_record().unwrap() {
                        got.push(r);
                    }
                }
                assert_eq!(
                    got,
                    vec![
                        Record::Step(SimTime::from_nanos(42), x),
                        Record::Report(Box::new(hello.clone())),
                        Record::Step(SimTime::from_nanos(43), x),
                    ]
                );
            }
            let mut d = Decoder::new();
            d.push(&[0x7f]);
            assert!(matches!(d.next_record(), Err(LinkError::Tag(0x7f))));
        }
    }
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
