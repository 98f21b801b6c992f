//! Sensor readings as a controller board receives them (MODEL.md section 6).
//!
//! Each reading carries the time it was *sampled*; the transport (in process, CAN or serial)
//! decides when it arrives. Values are in SI units; angles in radians.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::time::SimTime;

/// One timestamped sensor reading.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
pub struct Reading {
    /// When the sensor sampled the value.
    pub sampled_at: SimTime,
    /// What it measured.
    pub value: Measurement,
}

/// What a sensor measured.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
#[serde(tag = "sensor", rename_all = "snake_case")]
pub enum Measurement {
    /// Hull pressure transducer: absolute water pressure at the centre of gravity.
    HullPressure {
        /// Absolute pressure, Pa.
        pressure: f64,
    },
    /// Inclinometer / IMU.
    Attitude {
        /// Pitch, rad, positive bow up.
        pitch: f64,
        /// Roll, rad.
        roll: f64,
        /// Pitch rate, rad/s, positive bow up.
        pitch_rate: f64,
        /// Heave acceleration in the earth frame with gravity removed, m/s2, positive down.
        heave_accel: f64,
    },
    /// Lift-bag pressure and state.
    BagStatus {
        /// Absolute gas pressure in the bags, Pa.
        pressure: f64,
        /// Gas volume as a fraction of the bags' capacity, 0 to 1.
        fill_fraction: f64,
        /// Whether the relief valves are spilling.
        relief_open: bool,
    },
    /// Gas line flow meters and supply gauge.
    GasLine {
        /// Measured fill flow, Nm3/s.
        fill_flow: f64,
        /// Measured dump flow, Nm3/s.
        dump_flow: f64,
        /// Gas left in the supply, Nm3.
        supply_left: f64,
    },
    /// Water temperature probe.
    WaterTemperature {
        /// Degrees Celsius.
        celsius: f64,
    },
    /// Backup inclinometer on the serial line (NMEA 0183 `XDR`): angles only.
    Inclination {
        /// Pitch, rad, positive bow up.
        pitch: f64,
        /// Roll, rad.
        roll: f64,
    },
}

/// The sensors of the vessel, as an index for per-sensor configuration and statistics.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, JsonSchema, Serialize, Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum SensorId {
    /// Hull pressure transducer.
    HullPressure,
    /// Inclinometer / IMU.
    Attitude,
    /// Bag pressure sensor.
    BagStatus,
    /// Gas line flow meters.
    GasLine,
    /// Water temperature probe.
    WaterTemperature,
}

impl SensorId {
    /// Every sensor, in a fixed order.
    pub const ALL: [SensorId; 5] = [
        SensorId::HullPressure,
        SensorId::Attitude,
        SensorId::BagStatus,
        SensorId::GasLine,
        SensorId::WaterTemperature,
    ];

    /// The snake_case name used in configuration files and log topics.
    pub const fn name(self) -> &'static str {
        match self {
            SensorId::HullPressure => "hull_pressure",
            SensorId::Attitude => "attitude",
            SensorId::BagStatus => "bag_status",
            SensorId::GasLine => "gas_line",
            SensorId::WaterTemperature => "water_temperature",
        }
    }
}

impl Measurement {
    /// The sensor that produces this kind of measurement. A backup inclinometer's
    /// [`Measurement::Inclination`] is of the kind [`SensorId::Attitude`]; a backup hull pressure
    /// reading is a [`Measurement::HullPressure`] like the primary's.
    pub const fn sensor(&self) -> SensorId {
        match self {
            Measurement::HullPressure { .. } => SensorId::HullPressure,
            Measurement::Attitude { .. } => SensorId::Attitude,
            Measurement::BagStatus { .. } => SensorId::BagStatus,
            Measurement::GasLine { .. } => SensorId::GasLine,
            Measurement::WaterTemperature { .. } => SensorId::WaterTemperature,
            Measurement::Inclination { .. } => SensorId::Attitude,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measurement_names_its_sensor() {
        let m = Measurement::GasLine {
            fill_flow: 0.1,
            dump_flow: 0.0,
            supply_left: 50.0,
        };
        assert_eq!(m.sensor(), SensorId::GasLine);
        assert_eq!(m.sensor().name(), "gas_line");
        for id in SensorId::ALL {
            assert!(!id.name().is_empty());
        }
    }
}
