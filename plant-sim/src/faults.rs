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

pub use crate::ids::{ForceTarget, Link, SensorDevice, Valve};
pub use crate::rng::fault_rng;

/// One `[[faults]]` entry as written in the scenario file (before validation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// Start of the window, s.
    pub start: f64,
    /// End of the window, s; absent = to the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end: Option<f64>,
    /// Target: a sensor device.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<SensorDevice>,
    /// Target: a communication link.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<Link>,
    /// Target: a valve.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub valve: Option<Valve>,
    /// Target: an external force on the vessel (`"vessel"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force: Option<ForceTarget>,
    /// The failure mode (names per target in the module documentation).
    pub mode: String,
    /// Sensor faults: the one channel affected; absent = all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel: Option<String>,
    /// `wrong`, `bias`: additive offset, in the channel's unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// `wrong`: multiplicative factor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// `slow`: the rate is divided by this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factor: Option<f64>,
    /// `delayed`: extra latency, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay: Option<f64>,
    /// `intermittent`, `garbage`, `frame_loss`, `byte_loss`, `corruption`: a probability, 0 to 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
    /// `intermittent`: on/off period, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub period: Option<f64>,
    /// `intermittent`: fraction of each period with readings, 0 to 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duty: Option<f64>,
    /// `noise`: standard deviation of the extra noise, in the channel's unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std: Option<f64>,
    /// `drift`: unit per second; `error_frames`: frames per second.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
    /// `frame_loss`: the CAN ids affected; absent = all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ids: Option<Vec<u32>>,
    /// `stuck_open`: the flow through the stuck valve, Nm3/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flow: Option<f64>,
    /// `external`: heave force, N, positive down.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heave: Option<f64>,
    /// `external`: pitch moment, N m, positive bow up.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pitch: Option<f64>,
}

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

/// Every sensor mode name, for error messages.
const SENSOR_MODES: &str =
    "off, stuck, garbage, wrong, slow, delayed, intermittent, noise, bias, drift";

impl FaultSchedule {
    /// Validates the `[[faults]]` entries of a scenario.
    pub fn from_specs(specs: &[FaultSpec]) -> Result<FaultSchedule, FaultError> {
        let faults = specs
            .iter()
            .enumerate()
            .map(|(i, s)| validate(i, s))
            .collect::<Result<_, _>>()?;
        Ok(FaultSchedule { faults })
    }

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

/// Validates entry `i`.
fn validate(i: usize, s: &FaultSpec) -> Result<Fault, FaultError> {
    let key = |k: &str| format!("faults[{i}].{k}");
    let err = |k: &str, reason: String| FaultError {
        key: key(k),
        reason,
    };
    if !(s.start.is_finite() && s.start >= 0.0) {
        return Err(err(
            "start",
            format!("must be a time of at least 0 s (got {})", s.start),
        ));
    }
    if let Some(e) = s.end
        && !(e.is_finite() && e > s.start)
    {
        return Err(err(
            "end",
            format!("must be after start = {} s (got {e})", s.start),
        ));
    }
    let targets = [
        ("sensor", s.sensor.is_some()),
        ("link", s.link.is_some()),
        ("valve", s.valve.is_some()),
        ("force", s.force.is_some()),
    ];
    let named: Vec<&str> = targets.iter().filter(|t| t.1).map(|t| t.0).collect();
    match named.len() {
        0 => {
            return Err(err(
                "sensor",
                "the entry names no target: give exactly one of sensor, link, valve, force".into(),
            ));
        }
        1 => {}
        _ => {
            return Err(err(
                named[1],
                format!(
                    "only one target per entry (also given: {}); list another [[faults]] entry",
                    named[0]
                ),
            ));
        }
    }

    // Which parameters the mode takes; any other given is refused.
    let given: [(&str, bool); 13] = [
        ("channel", s.channel.is_some()),
        ("offset", s.offset.is_some()),
        ("scale", s.scale.is_some()),
        ("factor", s.factor.is_some()),
        ("delay", s.delay.is_some()),
        ("probability", s.probability.is_some()),
        ("period", s.period.is_some()),
        ("duty", s.duty.is_some()),
        ("std", s.std.is_some()),
        ("rate", s.rate.is_some()),
        ("ids", s.ids.is_some()),
        ("flow", s.flow.is_some()),
        ("heave", s.heave.is_some()),
    ];
    let given_pitch = s.pitch.is_some();
    let only = |allowed: &[&str]| -> Result<(), FaultError> {
        for (k, g) in given {
            if g && !allowed.contains(&k) {
                return Err(err(
                    k,
                    format!("not a parameter of mode `{}` of this target", s.mode),
                ));
            }
        }
        if given_pitch && !allowed.contains(&"pitch") {
            return Err(err(
                "pitch",
                format!("not a parameter of mode `{}` of this target", s.mode),
            ));
        }
        Ok(())
    };
    let need = |k: &str, v: Option<f64>| -> Result<f64, FaultError> {
        v.ok_or_else(|| err(k, format!("mode `{}` needs `{k}`", s.mode)))
    };
    let finite = |k: &str, v: f64| -> Result<f64, FaultError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(err(k, format!("must be a finite number (got {v})")))
        }
    };
    let positive = |k: &str, v: f64| -> Result<f64, FaultError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(err(k, format!("must be positive (got {v})")))
        }
    };
    let probability = |k: &str, v: f64| -> Result<f64, FaultError> {
        if (0.0..=1.0).contains(&v) {
            Ok(v)
        } else {
            Err(err(k, format!("must be a probability, 0 to 1 (got {v})")))
        }
    };
    let mode_err = |modes: &str| {
        err(
            "mode",
            format!("unknown mode `{}` for this target; one of: {modes}", s.mode),
        )
    };

    let kind = if let Some(device) = s.sensor {
        if let Some(c) = &s.channel
            && !channels(device).contains(&c.as_str())
        {
            return Err(err(
                "channel",
                format!(
                    "`{c}` is not a channel of {}; one of: {}",
                    device.name(),
                    channels(device).join(", ")
                ),
            ));
        }
        let with_channel = |mut a: Vec<&'static str>| {
            a.push("channel");
            a
        };
        let fault = match s.mode.as_str() {
            "off" => {
                only(&[])?;
                SensorFault::Off
            }
            "stuck" => {
                only(&[])?;
                SensorFault::Stuck
            }
            "slow" => {
                only(&["factor"])?;
                let factor = need("factor", s.factor)?;
                if !(factor.is_finite() && factor > 1.0) {
                    return Err(err(
                        "factor",
                        format!("must be greater than 1 (got {factor})"),
                    ));
                }
                SensorFault::Slow { factor }
            }
            "delayed" => {
                only(&["delay"])?;
                let delay = positive("delay", need("delay", s.delay)?)?;
                if delay > 60.0 {
                    return Err(err("delay", format!("must be at most 60 s (got {delay})")));
                }
                SensorFault::Delayed { delay }
            }
            "intermittent" => {
                only(&["probability", "period", "duty"])?;
                match (s.probability, s.period) {
                    (Some(p), None) => {
                        if s.duty.is_some() {
                            return Err(err(
                                "duty",
                                "goes with `period`, not `probability`".into(),
                            ));
                        }
                        SensorFault::Intermittent {
                            probability: probability("probability", p)?,
                            period: 0.0,
                            duty: 1.0,
                        }
                    }
                    (None, Some(period)) => {
                        let duty = probability("duty", s.duty.unwrap_or(0.5))?;
                        SensorFault::Intermittent {
                            probability: 0.0,
                            period: positive("period", period)?,
                            duty,
                        }
                    }
                    (Some(_), Some(_)) => {
                        return Err(err(
                            "period",
                            "give either `probability` or `period`, not both".into(),
                        ));
                    }
                    (None, None) => {
                        return Err(err(
                            "probability",
                            "mode `intermittent` needs `probability` or `period`".into(),
                        ));
                    }
                }
            }
            "garbage" => {
                only(&with_channel(vec!["probability"]))?;
                SensorFault::Garbage {
                    non_finite: probability("probability", s.probability.unwrap_or(0.2))?,
                }
            }
            "wrong" => {
                only(&with_channel(vec!["offset", "scale"]))?;
                if s.offset.is_none() && s.scale.is_none() {
                    return Err(err(
                        "offset",
                        "mode `wrong` needs `offset` or `scale` (or both)".into(),
                    ));
                }
                SensorFault::Wrong {
                    offset: finite("offset", s.offset.unwrap_or(0.0))?,
                    scale: finite("scale", s.scale.unwrap_or(1.0))?,
                }
            }
            "noise" => {
                only(&with_channel(vec!["std"]))?;
                SensorFault::Noise {
                    std: positive("std", need("std", s.std)?)?,
                }
            }
            "bias" => {
                only(&with_channel(vec!["offset"]))?;
                SensorFault::Bias {
                    offset: finite("offset", need("offset", s.offset)?)?,
                }
            }
            "drift" => {
                only(&with_channel(vec!["rate"]))?;
                SensorFault::Drift {
                    rate: finite("rate", need("rate", s.rate)?)?,
                }
            }
            _ => return Err(mode_err(SENSOR_MODES)),
        };
        FaultKind::Sensor {
            device,
            channel: s.channel.clone(),
            fault,
        }
    } else if let Some(link) = s.link {
        let fault = match (link, s.mode.as_str()) {
            (Link::Can, "frame_loss") => {
                only(&["probability", "ids"])?;
                let ids = s.ids.clone().unwrap_or_default();
                if let Some(bad) = ids.iter().find(|&&id| id > 0x1FFF_FFFF) {
                    return Err(err(
                        "ids",
                        format!("{bad:#x} is not a CAN id (29 bits at most)"),
                    ));
                }
                LinkFault::FrameLoss {
                    probability: probability("probability", need("probability", s.probability)?)?,
                    ids,
                }
            }
            (Link::Can, "bus_off") => {
                only(&[])?;
                LinkFault::BusOff
            }
            (Link::Can, "error_frames") => {
                only(&["rate"])?;
                LinkFault::ErrorFrames {
                    rate: positive("rate", need("rate", s.rate)?)?,
                }
            }
            (Link::Nmea | Link::Mavlink, "byte_loss") => {
                only(&["probability"])?;
                LinkFault::ByteLoss {
                    probability: probability("probability", need("probability", s.probability)?)?,
                }
            }
            (Link::Nmea | Link::Mavlink, "corruption") => {
                only(&["probability"])?;
                LinkFault::Corruption {
                    probability: probability("probability", need("probability", s.probability)?)?,
                }
            }
            (Link::Can, _) => return Err(mode_err("frame_loss, bus_off, error_frames")),
            _ => return Err(mode_err("byte_loss, corruption")),
        };
        FaultKind::Link { link, fault }
    } else if let Some(valve) = s.valve {
        let fault = match s.mode.as_str() {
            "stuck_open" => {
                only(&["flow"])?;
                ValveFault::StuckOpen {
                    flow: s
                        .flow
                        .map(|f| {
                            if f.is_finite() && f >= 0.0 {
                                Ok(f)
                            } else {
                                Err(err("flow", format!("must not be negative (got {f})")))
                            }
                        })
                        .transpose()?,
                }
            }
            "stuck_shut" => {
                only(&[])?;
                ValveFault::StuckShut
            }
            _ => return Err(mode_err("stuck_open, stuck_shut")),
        };
        FaultKind::Valve { valve, fault }
    } else {
        match s.mode.as_str() {
            "external" => {
                only(&["heave", "pitch"])?;
                if s.heave.is_none() && s.pitch.is_none() {
                    return Err(err(
                        "heave",
                        "mode `external` needs `heave` or `pitch` (or both)".into(),
                    ));
                }
                FaultKind::Force(ExternalForce {
                    heave: finite("heave", s.heave.unwrap_or(0.0))?,
                    pitch: finite("pitch", s.pitch.unwrap_or(0.0))?,
                })
            }
            _ => return Err(mode_err("external")),
        }
    };
    Ok(Fault {
        index: i,
        window: Window {
            start: SimTime::from_secs_f64(s.start),
            end: s.end.map(SimTime::from_secs_f64),
        },
        kind,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<FaultSchedule, FaultError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Doc {
            faults: Vec<FaultSpec>,
        }
        let d: Doc = toml::from_str(text).map_err(|e| FaultError {
            key: "(document)".into(),
            reason: e.to_string(),
        })?;
        FaultSchedule::from_specs(&d.faults)
    }

    #[test]
    fn every_target_parses_and_answers_queries() {
        let s = parse(
            r#"
            [[faults]]
            start = 10.0
            end = 20.0
            sensor = "attitude"
            channel = "pitch"
            mode = "bias"
            offset = 2.0
            [[faults]]
            start = 5.0
            link = "can"
            mode = "frame_loss"
            probability = 0.5
            ids = [0x100]
            [[faults]]
            start = 1.0
            end = 2.0
            valve = "fill"
            mode = "stuck_open"
            [[faults]]
            start = 1.5
            end = 3.0
            force = "vessel"
            mode = "external"
            heave = -1000.0
            [[faults]]
            start = 1.0
            force = "vessel"
            mode = "external"
            pitch = 50.0
            "#,
        )
        .unwrap();
        assert_eq!(s.faults().len(), 5);
        let t = SimTime::from_secs_f64;
        assert_eq!(s.active(t(1.7)).count(), 3);
        assert_eq!(
            s.valve_fault(Valve::Fill, t(1.0)),
            Some(ValveFault::StuckOpen { flow: None })
        );
        assert_eq!(s.valve_fault(Valve::Fill, t(2.0)), None);
        assert_eq!(s.valve_fault(Valve::Dump, t(1.5)), None);
        assert_eq!(
            s.external_force(t(2.0)),
            ExternalForce {
                heave: -1000.0,
                pitch: 50.0
            }
        );
        assert_eq!(s.external_force(t(3.0)).heave, 0.0);
        let l = s.link_faults(Link::Can);
        assert_eq!(l.len(), 1);
        assert_eq!(l[0].index, 1);
        assert!(l[0].window.contains(t(1e6)));
        assert!(!l[0].window.contains(t(4.9)));
        assert!(s.link_faults(Link::Nmea).is_empty());
        assert_eq!(s.active_link_faults(Link::Can, t(6.0)).count(), 1);
        let (f, ch, m) = s.sensor_faults(SensorDevice::Attitude).next().unwrap();
        assert_eq!(
            (f.index, ch, m),
            (0, Some("pitch"), SensorFault::Bias { offset: 2.0 })
        );
        assert_eq!(s.next_change_after(t(0.0)), Some(t(1.0)));
        assert_eq!(s.next_change_after(t(1.0)), Some(t(1.5)));
        assert_eq!(s.next_change_after(t(3.0)), None);
        assert_eq!(
            s.faults()[0].to_string(),
            "faults[0] 10.000 s .. 20.000 s: sensor attitude.pitch bias offset=2"
        );
    }

    #[test]
    fn refusals_name_the_key() {
        let cases = [
            (
                "start = -1.0\nsensor = \"attitude\"\nmode = \"off\"",
                "faults[0].start",
            ),
            (
                "start = 5.0\nend = 5.0\nsensor = \"attitude\"\nmode = \"off\"",
                "faults[0].end",
            ),
            ("start = 1.0\nmode = \"off\"", "faults[0].sensor"),
            (
                "start = 1.0\nsensor = \"attitude\"\nvalve = \"fill\"\nmode = \"off\"",
                "faults[0].valve",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"melted\"",
                "faults[0].mode",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"drift\"",
                "faults[0].rate",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"off\"\nrate = 1.0",
                "faults[0].rate",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"slow\"\nfactor = 0.5",
                "faults[0].factor",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"bias\"\noffset = 1.0\nchannel = \"celsius\"",
                "faults[0].channel",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"stuck\"\nchannel = \"pitch\"",
                "faults[0].channel",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"intermittent\"",
                "faults[0].probability",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"intermittent\"\nprobability = 1.5",
                "faults[0].probability",
            ),
            (
                "start = 1.0\nlink = \"nmea\"\nmode = \"bus_off\"",
                "faults[0].mode",
            ),
            (
                "start = 1.0\nlink = \"can\"\nmode = \"frame_loss\"",
                "faults[0].probability",
            ),
            (
                "start = 1.0\nvalve = \"dump\"\nmode = \"stuck_open\"\nflow = -1.0",
                "faults[0].flow",
            ),
            (
                "start = 1.0\nforce = \"vessel\"\nmode = \"external\"",
                "faults[0].heave",
            ),
            (
                "start = 1.0\nforce = \"vessel\"\nmode = \"external\"\nheave = 1.0\nstd = 1.0",
                "faults[0].std",
            ),
        ];
        for (body, key) in cases {
            let e = parse(&format!("[[faults]]\n{body}\n")).unwrap_err();
            assert_eq!(e.key, key, "{body}: {e}");
            assert!(!e.reason.is_empty());
        }
    }
}
