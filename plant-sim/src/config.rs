//! Scenario files: the typed configuration of a run, with every default of MODEL.md section 4.
//!
//! A scenario is one TOML file with the sections `[scenario]`, `[vessel]` (with `[vessel.bags]`
//! and `[vessel.gas]`), `[environment]`, `[sensors.*]` and `[controller]`. Every key is optional;
//! an absent key takes the MODEL.md default. Unknown keys, wrong types and impossible values are
//! refused with a [`ConfigError`] naming the file, the key and the reason.
//!
//! This module is the schema only: the serde types, their defaults and the `[[faults]]` entries
//! as written ([`FaultSpec`]). It imports only the leaf modules (`ids`, `events`); reading a file
//! and checking its values (`ScenarioFile::load`, `parse`, `validate`) is the work of the
//! validation module above it and above the model.

use std::path::PathBuf;

use protocols::sensor::SensorId;
use serde::{Deserialize, Serialize};

use crate::ids::{ForceTarget, Link, SensorDevice, Valve};

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioFile {
    /// The run itself: seabed, inflation, target, duration, breakout.
    pub scenario: Scenario,
    /// The sunken vessel and its lift bags.
    pub vessel: Vessel,
    /// Sea and gas.
    pub environment: Environment,
    /// The sensors the controller sees.
    pub sensors: Sensors,
    /// The controller that closes the loop.
    pub controller: ControllerConfig,
    /// Figures a published source reports for this scenario, printed beside ours (never used
    /// by the simulation).
    pub reference: Option<Reference>,
    /// The fault schedule, `[[faults]]`, as written (validated into the `faults` module's
    /// `FaultSchedule`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultSpec>,
    /// The outcome the scenario should have, checked by the tests (never used by the
    /// simulation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub expect: Option<Expect>,
}

/// The `[expect]` section: the outcome a scenario (typically one of `scenarios/faults/`) should
/// have. Every key is optional; each given one is checked against the run's verdict
/// (`bench::judge::check_expectations`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Expect {
    /// What should happen, in words.
    pub outcome: String,
    /// The judge's verdict: `true` pass, `false` fail.
    pub pass: Option<bool>,
    /// Only the HIL bench (`bench run`, separate processes) can check this scenario; `bench sim`
    /// runs it but its in-process test skips the expectations.
    pub hil_only: bool,
    /// Upper bound on the largest ascent speed, m/s.
    pub max_ascent_speed: Option<f64>,
    /// Upper bound on the largest |pitch|, deg.
    pub max_pitch_deg: Option<f64>,
    /// Upper bound on the largest depth error over the judge's hold window, m.
    pub max_hold_error: Option<f64>,
    /// Upper bound on |final depth - target|, m.
    pub max_final_depth_error: Option<f64>,
    /// Lower bound on |final depth - target|, m (a fault that should leave the vessel off target).
    pub min_final_depth_error: Option<f64>,
    /// Lower bound on the largest dump command while a fault is watched (its window and the
    /// minute after), Nm3/s.
    pub min_fault_dump_command: Option<f64>,
    /// Plant events (snake_case, e.g. `relief_opened`) that must occur while a fault is watched
    /// (its window and the minute after).
    pub plant_events: Vec<String>,
    /// Controller events (e.g. `hold_started`) that must occur while a fault is watched. The
    /// controller is the bench's: `bench::scenario` checks these names, and `board_events`'.
    pub controller_events: Vec<String>,
    /// Plant events that must not occur while a fault is watched (e.g. `breached`).
    pub no_plant_events: Vec<String>,
    /// `bench run` only (needs `hil_only`): device events the plant-sim process must report
    /// during the run (`fail_safe_engaged`, `fail_safe_cleared`).
    pub device_events: Vec<String>,
    /// `bench run` only: controller events the board must announce on its telemetry line
    /// (`STATUSTEXT`) during the run, by their names in `controller_events` (e.g.
    /// `sensor_fallback`).
    pub board_events: Vec<String>,
    /// `bench run` only: after each fail-safe engagement the valves' true flows fall to zero
    /// (within 15 valve time constants) and stay there until the fail-safe clears or the run
    /// ends (up to a breach, where the bags purge through other paths).
    pub failsafe_valves_shut: bool,
    /// `bench run` only: every NMEA sentence the plant sent intact arrived at the board's end
    /// of the line with a good checksum.
    pub nmea_all_intact_arrive: bool,
}

/// The `[reference]` section: what the paper (or another tool) reports for this scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    /// Where the figures come from.
    pub source: String,
    /// Maximum ascent speed, m/s.
    pub max_ascent_speed: Option<f64>,
    /// Maximum pitch, deg.
    pub max_pitch_deg: Option<f64>,
    /// Breakout time, s.
    pub breakout_time: Option<f64>,
    /// Time of arrival at the target depth, s.
    pub arrival_time: Option<f64>,
    /// Gas flow after breakout, m3/s.
    pub post_breakout_flow: Option<f64>,
}

/// How the vessel leaves the seabed (MODEL.md section 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BreakoutMode {
    /// Released when the gas lift reaches `(1 + k_p) G`.
    #[default]
    Force,
    /// Released at `breakout_time` if the lift exceeds `G` then, else as soon as it does.
    Time,
}

/// The `[scenario]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A name for reports and log files.
    pub name: String,
    /// Depth of the seabed where the vessel rests, m.
    pub seabed_depth: f64,
    /// Pitch of the vessel as it rests on the seabed, deg.
    pub initial_pitch_deg: f64,
    /// Fill flow during the inflation phase, Nm3/s.
    pub initial_flow: f64,
    /// Commanded hold depth, m.
    pub target_depth: f64,
    /// Simulated time, s.
    pub duration: f64,
    /// Breakout model.
    pub breakout_mode: BreakoutMode,
    /// Breakout time for mode `time`, s.
    pub breakout_time: f64,
    /// Breakout suction factor: force mode releases at `(1 + k_p) G`.
    pub k_p: f64,
    /// Seed of every random stream of the run (sensor noise).
    pub seed: u64,
    /// Plant integration step, s.
    pub plant_step: f64,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "scenario".into(),
            seabed_depth: 30.0,
            initial_pitch_deg: 0.0,
            initial_flow: 0.15,
            target_depth: 5.0,
            duration: 1500.0,
            breakout_mode: BreakoutMode::Force,
            breakout_time: 100.0,
            k_p: 0.3,
            seed: 1,
            plant_step: 0.001,
        }
    }
}

/// The `[vessel]` section: rigid body, hydrodynamics and the gear it carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vessel {
    /// Mass, kg.
    pub mass: f64,
    /// Length, m.
    pub length: f64,
    /// Beam, m.
    pub beam: f64,
    /// Pitch moment of inertia about the CG, kg m2.
    pub inertia_yy: f64,
    /// Structure displacement, m3.
    pub displacement: f64,
    /// Non-dimensional added-mass coefficient Z'_wdot.
    pub z_wdot: f64,
    /// Non-dimensional added-mass coefficient Z'_qdot.
    pub z_qdot: f64,
    /// Non-dimensional added-mass coefficient M'_wdot.
    pub m_wdot: f64,
    /// Non-dimensional added-mass coefficient M'_qdot.
    pub m_qdot: f64,
    /// Heave drag coefficient.
    pub drag_coefficient: f64,
    /// Heave drag area, m2; absent means length x beam.
    pub drag_area: Option<f64>,
    /// Linear heave damping Z_w, N s/m.
    pub heave_damping: f64,
    /// Linear pitch damping M_q, N m s.
    pub pitch_damping: f64,
    /// Change of structure buoyancy with depth, mu, N/m.
    pub buoyancy_depth_gradient: f64,
    /// Centre of gravity x_G in body axes, m.
    pub x_g: f64,
    /// Centre of gravity z_G in body axes, m.
    pub z_g: f64,
    /// Centre of buoyancy x_B in body axes, m.
    pub x_b: f64,
    /// Centre of buoyancy z_B in body axes, m.
    pub z_b: f64,
    /// The lift bags.
    pub bags: Bags,
    /// Valves and gas supply.
    pub gas: Gas,
}

impl Default for Vessel {
    fn default() -> Self {
        Vessel {
            mass: 9320.0,
            length: 6.0,
            beam: 3.0,
            inertia_yy: 1481.31,
            displacement: 6.194,
            z_wdot: -15.7e-3,
            z_qdot: -0.41e-3,
            m_wdot: -0.53e-3,
            m_qdot: -0.79e-3,
            drag_coefficient: 1.2,
            drag_area: None,
            heave_damping: 0.0,
            pitch_damping: -3000.0,
            buoyancy_depth_gradient: 0.0,
            x_g: 0.0,
            z_g: 0.0,
            x_b: 0.0,
            z_b: -0.1,
            bags: Bags::default(),
            gas: Gas::default(),
        }
    }
}

impl Vessel {
    /// The heave drag area, m2.
    pub fn drag_area(&self) -> f64 {
        self.drag_area.unwrap_or(self.length * self.beam)
    }
}

/// The `[vessel.bags]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Bags {
    /// Total capacity of the bags, m3.
    pub capacity: f64,
    /// Lift attachment point x_L in body axes, m.
    pub x_lift: f64,
    /// Lift attachment point z_L in body axes, m.
    pub z_lift: f64,
}

impl Default for Bags {
    fn default() -> Self {
        Bags {
            capacity: 8.0 * 1.8,
            x_lift: 0.1,
            z_lift: -1.5,
        }
    }
}

/// The `[vessel.gas]` section: valves and supply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gas {
    /// Largest fill flow, Nm3/s.
    pub fill_max: f64,
    /// Largest dump flow, Nm3/s.
    pub dump_max: f64,
    /// Valve time constant, s.
    pub valve_time_constant: f64,
    /// Gas in the supply at the start, Nm3.
    pub supply: f64,
}

impl Default for Gas {
    fn default() -> Self {
        Gas {
            fill_max: 0.3,
            dump_max: 3.0,
            valve_time_constant: 0.2,
            supply: 60.0,
        }
    }
}

/// The `[environment]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Environment {
    /// Sea water density, kg/m3.
    pub water_density: f64,
    /// Gas density at atmospheric pressure, kg/m3.
    pub gas_density: f64,
    /// Gravity, m/s2.
    pub gravity: f64,
    /// Atmospheric pressure, Pa.
    pub atmospheric_pressure: f64,
    /// Water temperature, deg C (read by the temperature probe).
    pub water_temperature: f64,
    /// Depth at which the vessel breaches the surface, m.
    pub breach_depth: f64,
    /// Time constant of the bags' purge after a breach, s.
    pub purge_time_constant: f64,
}

impl Default for Environment {
    fn default() -> Self {
        Environment {
            water_density: 1025.0,
            gas_density: 1.017,
            gravity: 9.81,
            atmospheric_pressure: 101_325.0,
            water_temperature: 10.0,
            breach_depth: 0.0,
            purge_time_constant: 2.0,
        }
    }
}

/// A measured channel's error model: Gaussian noise, constant bias and quantisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Channel {
    /// Standard deviation of the noise, in the channel's unit.
    #[serde(default)]
    pub noise: f64,
    /// Constant bias, in the channel's unit.
    #[serde(default)]
    pub bias: f64,
    /// Resolution (quantisation step); 0 for none.
    #[serde(default)]
    pub resolution: f64,
}

impl Channel {
    const fn new(noise: f64, resolution: f64) -> Self {
        Channel {
            noise,
            bias: 0.0,
            resolution,
        }
    }
}

macro_rules! sensor_section {
    ($(#[$doc:meta])* $name:ident { $($(#[$fdoc:meta])* $field:ident : $default:expr),* $(,)? } rate $rate:expr, latency $lat:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            /// Sample rate, Hz.
            pub rate: f64,
            /// Latency from sampling to delivery, s.
            pub latency: f64,
            /// Whether the sensor reports at all.
            pub enabled: bool,
            $($(#[$fdoc])* pub $field: Channel,)*
        }

        impl Default for $name {
            fn default() -> Self {
                $name { rate: $rate, latency: $lat, enabled: true, $($field: $default,)* }
            }
        }
    };
}

sensor_section!(
    /// `[sensors.hull_pressure]`: absolute pressure at the CG (Pa).
    HullPressureSensor {
        /// Pressure channel, Pa.
        pressure: Channel::new(50.0, 1.0),
    } rate 20.0, latency 0.005
);

sensor_section!(
    /// `[sensors.attitude]`: inclinometer / IMU. Angles in degrees, rates in deg/s, heave
    /// acceleration in m/s2.
    AttitudeSensor {
        /// Pitch channel, deg.
        pitch: Channel::new(0.05, 0.01),
        /// Roll channel, deg.
        roll: Channel::new(0.05, 0.01),
        /// Pitch rate channel, deg/s.
        pitch_rate: Channel::new(0.1, 0.01),
        /// Heave acceleration channel, m/s2.
        heave_accel: Channel::new(0.02, 0.001),
    } rate 50.0, latency 0.002
);

sensor_section!(
    /// `[sensors.bag_status]`: bag gas pressure (Pa) and fill fraction (0 to 1).
    BagStatusSensor {
        /// Bag pressure channel, Pa.
        pressure: Channel::new(100.0, 1.0),
        /// Fill fraction channel.
        fill_fraction: Channel::new(0.001, 0.0001),
    } rate 10.0, latency 0.01
);

sensor_section!(
    /// `[sensors.gas_line]`: flow meters (Nm3/s) and supply gauge (Nm3). Flow noise is relative
    /// (a fraction of the reading).
    GasLineSensor {
        /// Relative noise of each flow meter, fraction of reading.
        flow: Channel::new(0.01, 0.0),
        /// Supply gauge channel, Nm3.
        supply: Channel::new(0.05, 0.01),
    } rate 10.0, latency 0.01
);

sensor_section!(
    /// `[sensors.water_temperature]`: deg C.
    WaterTemperatureSensor {
        /// Temperature channel, deg C.
        temperature: Channel::new(0.05, 0.01),
    } rate 1.0, latency 0.1
);

sensor_section!(
    /// `[sensors.backup_hull_pressure]`: the serial backup pressure transducer (Pa), sent as
    /// NMEA 0183 `XDR` at 38400 baud (the sentence's resolution is 0.0001 bar = 10 Pa).
    BackupHullPressureSensor {
        /// Pressure channel, Pa.
        pressure: Channel::new(80.0, 10.0),
    } rate 10.0, latency 0.02
);

sensor_section!(
    /// `[sensors.backup_attitude]`: the serial backup inclinometer (deg), sent as NMEA 0183
    /// `XDR`; angles only, no rates or acceleration.
    BackupAttitudeSensor {
        /// Pitch channel, deg.
        pitch: Channel::new(0.1, 0.01),
        /// Roll channel, deg.
        roll: Channel::new(0.1, 0.01),
    } rate 10.0, latency 0.02
);

/// The `[sensors]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    /// Hull pressure transducer.
    pub hull_pressure: HullPressureSensor,
    /// Inclinometer / IMU.
    pub attitude: AttitudeSensor,
    /// Bag pressure.
    pub bag_status: BagStatusSensor,
    /// Gas line.
    pub gas_line: GasLineSensor,
    /// Water temperature.
    pub water_temperature: WaterTemperatureSensor,
    /// Serial backup hull pressure transducer.
    pub backup_hull_pressure: BackupHullPressureSensor,
    /// Serial backup inclinometer.
    pub backup_attitude: BackupAttitudeSensor,
}

/// When a sensor samples and reports, from its section of `[sensors]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorTiming {
    /// Which sensor.
    pub id: SensorId,
    /// Sample rate, Hz.
    pub rate: f64,
    /// Latency from sampling to delivery, s.
    pub latency: f64,
    /// Whether it reports at all.
    pub enabled: bool,
}

/// When a sensor device (CAN primary or serial backup) samples and reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceTiming {
    /// Which device.
    pub device: SensorDevice,
    /// Sample rate, Hz.
    pub rate: f64,
    /// Latency from sampling to delivery, s.
    pub latency: f64,
    /// Whether it reports at all.
    pub enabled: bool,
}

impl Sensors {
    /// Every device's timing, in the order of [`SensorDevice::ALL`]: the CAN sensors of
    /// [`Sensors::timing`], then the serial backups.
    pub fn device_timing(&self) -> [DeviceTiming; 7] {
        let p = self.timing();
        let t = |device, rate, latency, enabled| DeviceTiming {
            device,
            rate,
            latency,
            enabled,
        };
        let from = |i: usize| t(SensorDevice::ALL[i], p[i].rate, p[i].latency, p[i].enabled);
        [
            from(0),
            from(1),
            from(2),
            from(3),
            from(4),
            t(
                SensorDevice::BackupHullPressure,
                self.backup_hull_pressure.rate,
                self.backup_hull_pressure.latency,
                self.backup_hull_pressure.enabled,
            ),
            t(
                SensorDevice::BackupAttitude,
                self.backup_attitude.rate,
                self.backup_attitude.latency,
                self.backup_attitude.enabled,
            ),
        ]
    }

    /// Every CAN sensor's timing, in the order of [`SensorId::ALL`].
    pub fn timing(&self) -> [SensorTiming; 5] {
        let t = |id, rate, latency, enabled| SensorTiming {
            id,
            rate,
            latency,
            enabled,
        };
        [
            t(
                SensorId::HullPressure,
                self.hull_pressure.rate,
                self.hull_pressure.latency,
                self.hull_pressure.enabled,
            ),
            t(
                SensorId::Attitude,
                self.attitude.rate,
                self.attitude.latency,
                self.attitude.enabled,
            ),
            t(
                SensorId::BagStatus,
                self.bag_status.rate,
                self.bag_status.latency,
                self.bag_status.enabled,
            ),
            t(
                SensorId::GasLine,
                self.gas_line.rate,
                self.gas_line.latency,
                self.gas_line.enabled,
            ),
            t(
                SensorId::WaterTemperature,
                self.water_temperature.rate,
                self.water_temperature.latency,
                self.water_temperature.enabled,
            ),
        ]
    }
}

/// Which controller closes the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// The paper's sliding-mode depth controller (MODEL.md section 5).
    #[default]
    SlidingMode,
    /// A flow schedule played open loop.
    OpenLoop,
}

/// The `[controller]` section. The sliding-mode keys are MODEL.md section 5; `schedule` is the
/// open-loop flow schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Which controller runs.
    pub kind: ControllerKind,
    /// Control rate, Hz.
    pub rate: f64,
    /// Heave pole, 1/s.
    pub p_heave: f64,
    /// Depth pole, 1/s.
    pub p_depth: f64,
    /// Switching gain eta.
    pub eta: f64,
    /// Boundary layer width phi_b.
    pub phi_b: f64,
    /// Ascent speed of the depth reference, m/s.
    pub v_ascent: f64,
    /// The design is recomputed when the depth has changed by this much since the last one, m.
    pub redesign_depth_step: f64,
    /// Breakout detection: upward heave acceleration threshold, m/s2.
    pub breakout_accel_threshold: f64,
    /// Breakout detection: consecutive IMU samples beyond the threshold.
    pub breakout_accel_samples: u32,
    /// Breakout detection: a single IMU sample beyond this upward acceleration suffices, m/s2
    /// (a snap release shows at once; the default is over ten times the IMU's noise).
    pub breakout_accel_single: f64,
    /// Breakout detection: rise above the resting depth, m.
    pub breakout_rise: f64,
    /// Open-loop schedule: piecewise-constant set-points from each entry's time on.
    pub schedule: Vec<ScheduleStep>,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            kind: ControllerKind::SlidingMode,
            rate: 50.0,
            p_heave: -0.1,
            p_depth: -0.2,
            eta: 0.5,
            phi_b: 0.2,
            v_ascent: 0.05,
            redesign_depth_step: 0.25,
            breakout_accel_threshold: 0.08,
            breakout_accel_samples: 2,
            breakout_accel_single: 0.25,
            breakout_rise: 0.15,
            schedule: Vec::new(),
        }
    }
}

/// One step of an open-loop schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleStep {
    /// From this time on, s.
    pub t: f64,
    /// Fill set-point, Nm3/s.
    #[serde(default)]
    pub fill: f64,
    /// Dump set-point, Nm3/s.
    #[serde(default)]
    pub dump: f64,
}

/// The longest run a scenario may ask for, s (a week of sea time; a bench run records about
/// 100 MB of truth per simulated day).
pub const MAX_DURATION: f64 = 7.0 * 86_400.0;

/// A refused scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed, or a key is unknown or of the wrong type.
    #[error("{file}: {key}: {reason}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// The dotted key path, or `(document)` for syntax errors.
        key: String,
        /// Why.
        reason: String,
    },
    /// A value is of the right type but physically impossible.
    #[error("{file}: {key}: {reason}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The dotted key path.
        key: String,
        /// Why.
        reason: String,
    },
}

impl ConfigError {
    /// The key the error is about.
    pub fn key(&self) -> &str {
        match self {
            ConfigError::Io { .. } => "",
            ConfigError::Parse { key, .. } | ConfigError::Invalid { key, .. } => key,
        }
    }
}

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
    /// The failure mode (the modes of each target are listed where the faults act, in the
    /// `faults` module).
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
