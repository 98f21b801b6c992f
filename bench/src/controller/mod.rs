//! The firmware of a virtual controller board: pure state machines fed sensor readings and
//! asked for a valve command at the control rate. They never see the plant's state.
//!
//! - [`sliding_mode`]: the paper's sliding-mode depth controller (MODEL.md section 5).
//! - [`open_loop`]: a piecewise-constant flow schedule, for what-if studies.
//! - [`event`]: what a controller decided ([`ControllerEvent`]), its name, its log sentence and
//!   the `STATUSTEXT` wording a board announces it with (and reads it back from).

pub mod design;
pub mod estimator;
pub mod event;
pub mod open_loop;
pub mod sliding_mode;

use protocols::sensor::{Reading, SensorId};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub use event::{Announcement, ControllerEvent, Detector, Severity};

/// The controller's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, JsonSchema, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Filling at the scenario's initial flow until breakout is detected.
    Inflate,
    /// Following a depth reference that moves toward the target.
    Ascend,
    /// Holding the target depth.
    Hold,
    /// Playing an open-loop schedule.
    Schedule,
}

/// Conditions the controller reports alongside its commands (the `ControllerStatus` alarms).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, JsonSchema, Serialize, Deserialize)]
pub struct Alarms {
    /// A sensor the law needs has not reported within the staleness timeout.
    pub sensor_stale: bool,
    /// The last redesign failed; the previous design is in use.
    pub design_failed: bool,
    /// The gas supply gauge reads empty.
    pub supply_low: bool,
    /// The law's flow was clamped to the valves' range at the last tick.
    pub command_limited: bool,
}

/// A request to the controller from outside (the surface's MAVLink commands, through the board).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// Start a lift toward `target_depth`, with `initial_flow` (Nm3/s) before breakout if given.
    Start {
        /// Target depth, m.
        target_depth: f64,
        /// Fill flow of the inflation phase, Nm3/s; `None` keeps the configured one.
        initial_flow: Option<f64>,
    },
    /// Change the target depth, with a new reference speed if given.
    SetTargetDepth {
        /// Target depth, m.
        depth: f64,
        /// Reference ascent speed, m/s; `None` keeps the configured one.
        speed: Option<f64>,
    },
    /// Hold the depth estimated now.
    Hold,
}

/// What the controller made of a [`Request`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestOutcome {
    /// Done.
    Accepted,
    /// Not now (wrong phase); it may be accepted later.
    TemporarilyRejected(&'static str),
    /// Never with these parameters.
    Denied(&'static str),
    /// This controller does not do that.
    Unsupported,
}

/// The controller's estimate of the state, from its sensors.
#[derive(Debug, Clone, Copy, PartialEq, Default, JsonSchema, Serialize, Deserialize)]
pub struct Estimate {
    /// Depth, m.
    pub depth: f64,
    /// Heave speed, m/s, positive down.
    pub heave_velocity: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate: f64,
    /// Bag gas volume, m3.
    pub gas_volume: f64,
    /// Neutral gas volume at the estimated depth, m3.
    pub neutral_volume: f64,
}

/// What the controller did at one control tick.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
pub struct ControlOutput {
    /// Tick time.
    pub time: SimTime,
    /// The valve command sent.
    pub command: ValveCommand,
    /// Phase at the tick.
    pub phase: Phase,
    /// The law's net flow before clamping, Nm3/s.
    pub law_flow: f64,
    /// State estimate.
    pub estimate: Estimate,
    /// Depth reference, m.
    pub depth_ref: f64,
    /// Heave speed reference, m/s, positive down.
    pub velocity_ref: f64,
    /// Sliding variable `s^T x` (zero outside the closed-loop phases).
    pub sigma: f64,
}

/// A controller board's firmware.
pub trait Controller {
    /// A sensor reading arrived.
    fn on_reading(&mut self, reading: &Reading);
    /// A control tick at `now`: the command to send.
    fn tick(&mut self, now: SimTime) -> ControlOutput;
    /// Events since the last call.
    fn drain_events(&mut self, out: &mut Vec<(SimTime, ControllerEvent)>);
    /// Whether a reading just demanded a command before the next periodic tick (a board's
    /// interrupt: breakout seen). The driver then ticks at once, off the periodic grid.
    fn wants_tick(&self) -> bool {
        false
    }
    /// A reading from a backup (serial) sensor arrived. A controller uses it only while the
    /// primary sensor of its kind is stale; the default ignores it.
    fn on_backup_reading(&mut self, _reading: &Reading) {}
    /// Whether the backup stands in for the primary sensor `sensor` now.
    fn using_backup(&self, _sensor: SensorId) -> bool {
        false
    }
    /// The alarms now.
    fn alarms(&self) -> Alarms {
        Alarms::default()
    }
    /// The depth the controller is driving to, if it has one.
    fn target_depth(&self) -> Option<f64> {
        None
    }
    /// A request from outside, at `now`.
    fn request(&mut self, _now: SimTime, _request: &Request) -> RequestOutcome {
        RequestOutcome::Unsupported
    }
}
