//! The fault schedule of a scenario: what goes wrong, when, and how.
//!
//! A scenario file lists its faults as an array of tables:
//!
//! ```toml
//! [[faults]]
//! start = 300.0              # s into the run (required)
//! end = 420.0                # s; optional, absent = to the end of the run
//! sensor = "hull_pressure"   # exactly one target key: sensor | link | valve | force
//! mode = "drift"
//! rate = 20.0                # the mode's parameters, below
//! ```
//!
//! A fault is active from `start` (inclusive) to `end` (exclusive), in plant time.
//!
//! The entries as written are [`FaultSpec`]s of the schema (`config`); the validation module
//! (`FaultSchedule::from_specs`) checks each and makes it a [`Fault`] of this module, which only
//! holds the validated types and answers queries on them.
//!
//! # Targets, modes and parameters
//!
//! **`sensor`**: `hull_pressure`, `attitude`, `bag_status`, `gas_line`, `water_temperature`
//! (the CAN sensors) or `backup_hull_pressure`, `backup_attitude` (the serial NMEA backups).
//! Applied inside the plant's sensor suite to each sample taken in the window. The optional
//! `channel` names one field of the sensor's [`Measurement`](protocols::sensor::Measurement)
//! (`pressure`; `pitch`, `roll`, `pitch_rate`, `heave_accel`; `pressure`, `fill_fraction`;
//! `fill_flow`, `dump_flow`, `supply_left`; `celsius`); absent, the fault acts on every channel.
//! Values are in the units of the sensor's `[sensors.*]` section: Pa, deg, deg/s, m/s2, Nm3/s,
//! Nm3, deg C. A faulted value is not quantised again; the bag sensor's relief flag is never
//! faulted.
//!
//! | mode | parameters | effect |
//! |---|---|---|
//! | `off` | | no readings |
//! | `stuck` | | repeats the last value delivered before the window |
//! | `garbage` | `probability` (of a non-finite value, default 0.2) | random values: uniform within ten times the true value's magnitude (at least 1000 units), or NaN / infinite. In the HIL bench the DBC encoder sends a NaN as 0, so the board sees a plausible-looking value there, not a non-finite one |
//! | `wrong` | `offset` (default 0), `scale` (default 1); at least one | `value * scale + offset`: wrong but plausible |
//! | `slow` | `factor` (> 1) | the rate divided by `factor` (every sample owes `1 / factor` of a reading; one goes out each time a whole one is owed) |
//! | `delayed` | `delay` (s, > 0) | extra latency. Readings leave a sensor in order: those sampled just after the window wait behind the last delayed one (head of line), for at most `delay` |
//! | `intermittent` | `probability` (of a drop) or `period` (s) with `duty` (on fraction, default 0.5) | readings dropped at random, or off for the rest of each period after `duty * period` |
//! | `noise` | `std` (> 0) | extra Gaussian noise |
//! | `bias` | `offset` | a constant offset |
//! | `drift` | `rate` (units per s) | an offset growing from zero at `start` |
//!
//! **`link`**: `can`, `nmea` (the plant's serial backup line), `mavlink` (the board's telemetry
//! serial). The schedule only describes them; the HIL drivers apply them with their own seeded
//! random streams ([`fault_rng`]).
//!
//! | link | mode | parameters |
//! |---|---|---|
//! | `can` | `frame_loss` | `probability`, optional `ids` (frame ids; absent = every frame) |
//! | `can` | `bus_off` | |
//! | `can` | `error_frames` | `rate` (error frames per second) |
//! | `nmea`, `mavlink` | `byte_loss` | `probability` (per byte) |
//! | `nmea`, `mavlink` | `corruption` | `probability` (per byte) |
//!
//! No CAN fault takes the plant's `SerialMark`: it is the lockstep's bookkeeping (`device`), not
//! the vessel's traffic.
//!
//! **`valve`**: `fill` or `dump`. `stuck_open` (optional `flow`, Nm3/s, default the valve's full
//! capacity) or `stuck_shut`. Applied in the plant: the valve's set-point is the fault's, whatever
//! the controller commands.
//!
//! **`force`**: `vessel`, mode `external`, parameters `heave` (N, positive down) and/or `pitch`
//! (moment, N m, positive bow up). Applied in the plant as an external heave force and pitch moment
//! in the equations of motion (MODEL.md); overlapping forces add up.
//!
//! Random effects (`garbage`, `noise`, `intermittent` with a probability) draw from a stream of
//! their own per fault entry, so a schedule never changes the sensors' own noise: the readings
//! outside a fault's window are the same as in a run without it.

use std::fmt;

use protocols::time::SimTime;
use serde::{Deserialize, Serialize};

pub use crate::config::FaultSpec;
pub use crate::ids::{ForceTarget, Link, SensorDevice, Valve};
pub use crate::rng::fault_rng;

/// A sensor failure mode with its parameters (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum SensorFault {
    /// No readings.
    Off,
    /// The last value before the window, repeated.
    Stuck,
    /// Random values; `non_finite` is the probability of NaN or an infinity.
    Garbage {
        /// Probability of a non-finite value.
        non_finite: f64,
    },
    /// `value * scale + offset`.
    Wrong {
        /// Additive offset.
        offset: f64,
        /// Multiplicative factor.
        scale: f64,
    },
    /// The rate divided by `factor`.
    Slow {
        /// Divisor of the rate.
        factor: f64,
    },
    /// Extra latency, s.
    Delayed {
        /// Extra latency, s.
        delay: f64,
    },
    /// Readings dropped.
    Intermittent {
        /// Probability of dropping each reading (0 when periodic).
        probability: f64,
        /// On/off period, s (0 when random).
        period: f64,
        /// Fraction of each period with readings.
        duty: f64,
    },
    /// Extra Gaussian noise.
    Noise {
        /// Standard deviation.
        std: f64,
    },
    /// Constant offset.
    Bias {
        /// Offset.
        offset: f64,
    },
    /// Offset growing at `rate` per second from the window's start.
    Drift {
        /// Unit per second.
        rate: f64,
    },
}

/// A link failure mode with its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum LinkFault {
    /// CAN frames lost with `probability`; only those with an id in `ids` when given.
    FrameLoss {
        /// Probability of losing each frame.
        probability: f64,
        /// The ids affected; empty = all.
        ids: Vec<u32>,
    },
    /// The CAN controller is bus-off: nothing goes through.
    BusOff,
    /// Error frames on the CAN bus at `rate` per second.
    ErrorFrames {
        /// Error frames per second.
        rate: f64,
    },
    /// Serial bytes lost with `probability` each.
    ByteLoss {
        /// Probability per byte.
        probability: f64,
    },
    /// Serial bytes corrupted with `probability` each.
    Corruption {
        /// Probability per byte.
        probability: f64,
    },
}

/// A valve failure mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum ValveFault {
    /// The valve passes `flow` (Nm3/s; `None` = its full capacity) whatever the command.
    StuckOpen {
        /// Flow, Nm3/s; `None` = the valve's capacity.
        flow: Option<f64>,
    },
    /// The valve passes nothing.
    StuckShut,
}

/// An external force and moment on the vessel.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ExternalForce {
    /// Heave force, N, positive down.
    pub heave: f64,
    /// Pitch moment, N m, positive bow up.
    pub pitch: f64,
}

/// What a fault does to what.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// A sensor fault, on one channel or (`None`) all.
    Sensor {
        /// The device.
        device: SensorDevice,
        /// The one channel affected, or all.
        channel: Option<String>,
        /// The mode.
        fault: SensorFault,
    },
    /// A link fault (applied by the HIL drivers).
    Link {
        /// The link.
        link: Link,
        /// The mode.
        fault: LinkFault,
    },
    /// A valve fault.
    Valve {
        /// The valve.
        valve: Valve,
        /// The mode.
        fault: ValveFault,
    },
    /// An external force.
    Force(ExternalForce),
}

/// When a fault is active: from `start` (inclusive) to `end` (exclusive; `None` = never ends).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window {
    /// Start, plant time.
    pub start: SimTime,
    /// End, plant time; `None` = to the end of the run.
    pub end: Option<SimTime>,
}

impl Window {
    /// Whether `t` is inside the window.
    #[inline]
    pub fn contains(&self, t: SimTime) -> bool {
        t >= self.start && self.end.is_none_or(|e| t < e)
    }
}

/// One validated fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// Its position in the scenario's `[[faults]]` (names it in reports: `faults[index]`).
    pub index: usize,
    /// When.
    pub window: Window,
    /// What.
    pub kind: FaultKind,
}

impl Fault {
    /// Whether the fault is active at `t`.
    #[inline]
    pub fn active(&self, t: SimTime) -> bool {
        self.window.contains(t)
    }

    /// The target as written in the scenario: `sensor hull_pressure`, `link can`, ...
    pub fn target(&self) -> String {
        match &self.kind {
            FaultKind::Sensor {
                device, channel, ..
            } => match channel {
                Some(c) => format!("sensor {}.{c}", device.name()),
                None => format!("sensor {}", device.name()),
            },
            FaultKind::Link { link, .. } => format!("link {}", link.name()),
            FaultKind::Valve { valve, .. } => format!("valve {}", valve.name()),
            FaultKind::Force(_) => "force vessel".into(),
        }
    }

    /// The mode and its parameters: `drift rate=20`, `stuck_open`, ...
    pub fn mode(&self) -> String {
        match &self.kind {
            FaultKind::Sensor { fault, .. } => match *fault {
                SensorFault::Off => "off".into(),
                SensorFault::Stuck => "stuck".into(),
                SensorFault::Garbage { non_finite } => format!("garbage probability={non_finite}"),
                SensorFault::Wrong { offset, scale } => {
                    format!("wrong offset={offset} scale={scale}")
                }
                SensorFault::Slow { factor } => format!("slow factor={factor}"),
                SensorFault::Delayed { delay } => format!("delayed delay={delay} s"),
                SensorFault::Intermittent {
                    probability,
                    period,
                    duty,
                } => {
                    if period > 0.0 {
                        format!("intermittent period={period} s duty={duty}")
                    } else {
                        format!("intermittent probability={probability}")
                    }
                }
                SensorFault::Noise { std } => format!("noise std={std}"),
                SensorFault::Bias { offset } => format!("bias offset={offset}"),
                SensorFault::Drift { rate } => format!("drift rate={rate}/s"),
            },
            FaultKind::Link { fault, .. } => match fault {
                LinkFault::FrameLoss { probability, ids } if ids.is_empty() => {
                    format!("frame_loss probability={probability}")
                }
                LinkFault::FrameLoss { probability, ids } => {
                    format!("frame_loss probability={probability} ids={ids:?}")
                }
                LinkFault::BusOff => "bus_off".into(),
                LinkFault::ErrorFrames { rate } => format!("error_frames rate={rate}/s"),
                LinkFault::ByteLoss { probability } => {
                    format!("byte_loss probability={probability}")
                }
                LinkFault::Corruption { probability } => {
                    format!("corruption probability={probability}")
                }
            },
            FaultKind::Valve { fault, .. } => match fault {
                ValveFault::StuckOpen { flow: Some(f) } => format!("stuck_open flow={f} Nm3/s"),
                ValveFault::StuckOpen { flow: None } => "stuck_open".into(),
                ValveFault::StuckShut => "stuck_shut".into(),
            },
            FaultKind::Force(f) => format!("external heave={} N pitch={} N m", f.heave, f.pitch),
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let end = self
            .window
            .end
            .map_or("end".to_string(), |e| format!("{:.3} s", e.as_secs_f64()));
        write!(
            f,
            "faults[{}] {:.3} s .. {end}: {} {}",
            self.index,
            self.window.start.as_secs_f64(),
            self.target(),
            self.mode()
        )
    }
}

/// A link fault's window and mode, as the HIL drivers query them.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkFaultWindow {
    /// Its position in `[[faults]]`.
    pub index: usize,
    /// When.
    pub window: Window,
    /// What.
    pub fault: LinkFault,
}

/// A refused `[[faults]]` entry: the key (`faults[2].end`) and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct FaultError {
    /// The dotted key.
    pub key: String,
    /// Why.
    pub reason: String,
}

/// The validated fault schedule of a run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultSchedule {
    faults: Vec<Fault>,
}

impl FaultSchedule {
    /// A schedule of already validated faults (for tests and programmatic runs).
    pub fn from_faults(faults: Vec<Fault>) -> FaultSchedule {
        FaultSchedule { faults }
    }

    /// Whether there is no fault at all.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Every fault, in scenario order.
    pub fn faults(&self) -> &[Fault] {
        &self.faults
    }

    /// The faults active at `t`.
    pub fn active(&self, t: SimTime) -> impl Iterator<Item = &Fault> {
        self.faults.iter().filter(move |f| f.active(t))
    }

    /// The faults of one sensor device, in scenario order.
    pub fn sensor_faults(
        &self,
        device: SensorDevice,
    ) -> impl Iterator<Item = (&Fault, Option<&str>, SensorFault)> {
        self.faults.iter().filter_map(move |f| match &f.kind {
            FaultKind::Sensor {
                device: d,
                channel,
                fault,
            } if *d == device => Some((f, channel.as_deref(), *fault)),
            _ => None,
        })
    }

    /// The windows and modes of one link's faults, in scenario order.
    pub fn link_faults(&self, link: Link) -> Vec<LinkFaultWindow> {
        self.faults
            .iter()
            .filter_map(|f| match &f.kind {
                FaultKind::Link { link: l, fault } if *l == link => Some(LinkFaultWindow {
                    index: f.index,
                    window: f.window,
                    fault: fault.clone(),
                }),
                _ => None,
            })
            .collect()
    }

    /// The link faults of `link` active at `t`.
    pub fn active_link_faults(&self, link: Link, t: SimTime) -> impl Iterator<Item = &LinkFault> {
        self.faults.iter().filter_map(move |f| match &f.kind {
            FaultKind::Link { link: l, fault } if *l == link && f.active(t) => Some(fault),
            _ => None,
        })
    }

    /// The fault of `valve` active at `t` (the last listed wins when several overlap).
    pub fn valve_fault(&self, valve: Valve, t: SimTime) -> Option<ValveFault> {
        self.faults.iter().rev().find_map(|f| match &f.kind {
            FaultKind::Valve { valve: v, fault } if *v == valve && f.active(t) => Some(*fault),
            _ => None,
        })
    }

    /// The sum of the external forces active at `t`.
    pub fn external_force(&self, t: SimTime) -> ExternalForce {
        let mut sum = ExternalForce::default();
        for f in &self.faults {
            if let FaultKind::Force(x) = &f.kind
                && f.active(t)
            {
                sum.heave += x.heave;
                sum.pitch += x.pitch;
            }
        }
        sum
    }

    /// The first window boundary (a start or an end) after `t`, if any: the plant re-reads its
    /// valve and force faults only then.
    pub fn next_change_after(&self, t: SimTime) -> Option<SimTime> {
        self.faults
            .iter()
            .filter(|f| !matches!(f.kind, FaultKind::Sensor { .. } | FaultKind::Link { .. }))
            .flat_map(|f| [Some(f.window.start), f.window.end])
            .flatten()
            .filter(|&b| b > t)
            .min()
    }
}

/// The channels of each sensor device, as `channel` may name them.
pub fn channels(device: SensorDevice) -> &'static [&'static str] {
    match device {
        SensorDevice::HullPressure | SensorDevice::BackupHullPressure => &["pressure"],
        SensorDevice::Attitude => &["pitch", "roll", "pitch_rate", "heave_accel"],
        SensorDevice::BackupAttitude => &["pitch", "roll"],
        SensorDevice::BagStatus => &["pressure", "fill_fraction"],
        SensorDevice::GasLine => &["fill_flow", "dump_flow", "supply_left"],
        SensorDevice::WaterTemperature => &["celsius"],
    }
}
