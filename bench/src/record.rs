//! Recording a run to MCAP: ground truth, every sensor reading, every controller output, the
//! events and each injected fault's begin and end, on JSON channels with generated schemas, plus
//! the scenario, the fault schedule and the verdict (with what followed each fault) as metadata. [`topics`] names every channel; the report reads the same names back.

use std::collections::BTreeMap;
use std::path::Path;

use logbook::{Channel, JsonLog, LogError};
use plant_sim::{Event, FaultSchedule, ScenarioFile, Truth};
use protocols::sensor::{Reading, SensorId};
use protocols::time::SimTime;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::controller::{ControlOutput, ControllerEvent};
use crate::judge::Summary;
use crate::sink::Sink;

/// The log's topics.
pub mod topics {
    /// Ground truth of the plant.
    pub const TRUTH: &str = "/plant/truth";
    /// Plant events (breakout, relief, landing, breach).
    pub const PLANT_EVENTS: &str = "/plant/events";
    /// Controller outputs, one per control tick.
    pub const CONTROL: &str = "/controller/output";
    /// Controller events (breakout detected, hold, redesigns).
    pub const CONTROLLER_EVENTS: &str = "/controller/events";
    /// Every event as a human-readable line, in Foxglove's log schema.
    pub const LOG: &str = "/log";
    /// Injected faults: one message as each fault's window begins and one as it ends.
    pub const FAULTS: &str = "/faults";
    /// Metadata record with the fault schedule (JSON).
    pub const META_FAULTS: &str = "faults";
    /// Prefix of the sensor topics: `/sensors/<sensor name>`.
    pub const SENSORS: &str = "/sensors/";
    /// Metadata record with the scenario.
    pub const META_SCENARIO: &str = "scenario";
    /// Metadata record with the verdict.
    pub const META_SUMMARY: &str = "summary";
}

/// Foxglove's `foxglove.Log` message, so events show in its Log panel.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct FoxgloveLog {
    /// When.
    pub timestamp: FoxgloveTime,
    /// 1 debug, 2 info, 3 warning, 4 error, 5 fatal.
    pub level: u8,
    /// The text.
    pub message: String,
    /// Who said it.
    pub name: String,
    /// Source file (empty here).
    pub file: String,
    /// Source line (0 here).
    pub line: u32,
}

/// Foxglove's time: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, JsonSchema)]
pub struct FoxgloveTime {
    /// Seconds.
    pub sec: u64,
    /// Nanoseconds.
    pub nsec: u32,
}

impl From<SimTime> for FoxgloveTime {
    fn from(t: SimTime) -> Self {
        FoxgloveTime {
            sec: t.as_nanos() / 1_000_000_000,
            nsec: (t.as_nanos() % 1_000_000_000) as u32,
        }
    }
}

/// A controller event with its time, as logged.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, JsonSchema)]
pub struct TimedControllerEvent {
    /// When.
    pub time: SimTime,
    /// What.
    #[serde(flatten)]
    pub event: ControllerEvent,
}

/// A fault's window beginning or ending, as logged on [`topics::FAULTS`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FaultTransition {
    /// When.
    pub time: SimTime,
    /// The fault's position in the scenario's `[[faults]]`.
    pub index: usize,
    /// `true` as the window begins, `false` as it ends.
    pub active: bool,
    /// What it hits (`sensor hull_pressure`, `valve fill`, ...).
    pub target: String,
    /// The mode and its parameters.
    pub mode: String,
    /// The window's start, s.
    pub start: f64,
    /// The window's end, s (`None`: to the end of the run).
    pub end: Option<f64>,
}

/// Every begin and end of the faults of `schedule`, latest first (so the next is `pop`ped).
pub fn fault_transitions(schedule: &FaultSchedule) -> Vec<FaultTransition> {
    let mut all = Vec::new();
    for f in schedule.faults() {
        let t = |time, active| FaultTransition {
            time,
            index: f.index,
            active,
            target: f.target(),
            mode: f.mode(),
            start: f.window.start.as_secs_f64(),
            end: f.window.end.map(|e| e.as_secs_f64()),
        };
        all.push(t(f.window.start, true));
        if let Some(e) = f.window.end {
            all.push(t(e, false));
        }
    }
    all.sort_by_key(|t| std::cmp::Reverse((t.time, t.active, t.index)));
    all
}

/// A [`Sink`] that writes an MCAP file as the run goes. Errors are kept and reported by
/// [`McapSink::finish`]; after the first one nothing more is written.
pub struct McapSink {
    log: Option<JsonLog>,
    truth: Channel,
    plant_events: Channel,
    control: Channel,
    controller_events: Channel,
    text: Channel,
    sensors: [Channel; 5],
    faults: Channel,
    /// Fault transitions not yet logged, latest first.
    pending_faults: Vec<FaultTransition>,
    error: Option<LogError>,
    last_flush: u64,
}

impl McapSink {
    /// Creates the file and writes the scenario as metadata.
    pub fn create(path: &Path, file: &ScenarioFile) -> Result<McapSink, LogError> {
        let mut log = JsonLog::create(path)?;
        let truth = log.channel::<Truth>(topics::TRUTH, "salvage.Truth")?;
        let plant_events = log.channel::<Event>(topics::PLANT_EVENTS, "salvage.PlantEvent")?;
        let control = log.channel::<ControlOutput>(topics::CONTROL, "salvage.ControlOutput")?;
        let controller_events = log.channel::<TimedControllerEvent>(
            topics::CONTROLLER_EVENTS,
            "salvage.ControllerEvent",
        )?;
        let text = log.channel::<FoxgloveLog>(topics::LOG, "foxglove.Log")?;
        let faults = log.channel::<FaultTransition>(topics::FAULTS, "salvage.FaultTransition")?;
        let mut sensors = [text; 5];
        for (slot, id) in sensors.iter_mut().zip(SensorId::ALL) {
            *slot = log.channel::<Reading>(
                &format!("{}{}", topics::SENSORS, id.name()),
                "salvage.Reading",
            )?;
        }
        let scenario_toml =
            toml::to_string(file).unwrap_or_else(|e| format!("# not serialisable: {e}"));
        log.metadata(
            topics::META_SCENARIO,
            BTreeMap::from([
                ("name".into(), file.scenario.name.clone()),
                ("seed".into(), file.scenario.seed.to_string()),
                ("toml".into(), scenario_toml),
            ]),
        )?;
        // A file that passed validation always has a schedule; a hand-built one may not.
        let schedule = file.fault_schedule().unwrap_or_default();
        if !schedule.is_empty() {
            log.metadata(
                topics::META_FAULTS,
                BTreeMap::from([(
                    "json".into(),
                    serde_json::to_string(&schedule).unwrap_or_default(),
                )]),
            )?;
        }
        Ok(McapSink {
            log: Some(log),
            truth,
            plant_events,
            control,
            controller_events,
            text,
            sensors,
            faults,
            pending_faults: fault_transitions(&schedule),
            error: None,
            last_flush: 0,
        })
    }

    /// Logs the fault transitions due by `t` (the run's records come in time order).
    #[inline]
    fn faults_until(&mut self, t: SimTime) {
        while self.pending_faults.last().is_some_and(|f| f.time <= t) {
            let Some(f) = self.pending_faults.pop() else {
                break;
            };
            self.put(self.faults, f.time, f.time, &f);
            let what = if f.active { "begins" } else { "ends" };
            let msg = format!("fault faults[{}] {what}: {} {}", f.index, f.target, f.mode);
            self.text(f.time, if f.active { 3 } else { 2 }, "faults", msg);
        }
    }

    fn put<T: Serialize>(&mut self, ch: Channel, log_time: SimTime, publish: SimTime, msg: &T) {
        if self.error.is_some() {
            return;
        }
        let Some(log) = self.log.as_mut() else { return };
        if let Err(e) = log.write(ch, log_time.as_nanos(), publish.as_nanos(), msg) {
            self.error = Some(e);
        }
    }

    /// Opens another JSON channel on the same log (`bench run` adds its bus and timing topics).
    pub fn channel<T: JsonSchema>(
        &mut self,
        topic: &str,
        schema: &str,
    ) -> Result<Channel, LogError> {
        let Some(log) = self.log.as_mut() else {
            unreachable!("the log stays open until `finish`, which takes the sink")
        };
        log.channel::<T>(topic, schema)
    }

    /// Writes a message on a channel from [`McapSink::channel`], logged and published at `t`.
    pub fn write<T: Serialize>(&mut self, ch: Channel, t: SimTime, msg: &T) {
        self.put(ch, t, t, msg);
    }

    /// A line on the `/log` topic (1 debug ... 5 fatal).
    pub fn log_line(&mut self, t: SimTime, level: u8, name: &str, message: String) {
        self.text(t, level, name, message);
    }

    fn text(&mut self, t: SimTime, level: u8, name: &str, message: String) {
        let msg = FoxgloveLog {
            timestamp: t.into(),
            level,
            message,
            name: name.into(),
            file: String::new(),
            line: 0,
        };
        self.put(self.text, t, t, &msg);
    }

    /// Writes the verdict and closes the file.
    pub fn finish(mut self, summary: &Summary) -> Result<(), LogError> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let Some(mut log) = self.log.take() else {
            return Ok(());
        };
        let json = serde_json::to_string(summary).unwrap_or_default();
        log.metadata(
            topics::META_SUMMARY,
            BTreeMap::from([
                ("json".into(), json),
                ("pass".into(), summary.pass.to_string()),
            ]),
        )?;
        log.finish()
    }
}

impl Sink for McapSink {
    fn truth(&mut self, truth: &Truth) {
        self.faults_until(truth.time);
        self.put(self.truth, truth.time, truth.time, truth);
        // A simulated run is written in one go; a flush every simulated minute bounds what a
        // crash could cost without making chunks tiny.
        let t = truth.time.as_nanos();
        if t >= self.last_flush + 60_000_000_000 {
            self.last_flush = t;
            if let Some(Err(e)) = self.log.as_mut().map(|l| l.flush()) {
                self.error.get_or_insert(e);
            }
        }
    }

    fn reading(&mut self, delivered: SimTime, reading: &Reading) {
        self.faults_until(delivered);
        let idx = SensorId::ALL
            .iter()
            .position(|&s| s == reading.value.sensor())
            .unwrap_or(0);
        self.put(self.sensors[idx], delivered, reading.sampled_at, reading);
    }

    fn control(&mut self, output: &ControlOutput) {
        self.faults_until(output.time);
        self.put(self.control, output.time, output.time, output);
    }

    fn plant_event(&mut self, event: &Event) {
        self.faults_until(event.time);
        self.put(self.plant_events, event.time, event.time, event);
        let (level, msg) = event.kind.describe();
        self.text(event.time, level, "plant", msg);
    }

    fn controller_event(&mut self, time: SimTime, event: &ControllerEvent) {
        self.faults_until(time);
        self.put(
            self.controller_events,
            time,
            time,
            &TimedControllerEvent {
                time,
                event: *event,
            },
        );
        let (level, msg) = event.describe();
        self.text(time, level, "controller", msg);
    }
}
