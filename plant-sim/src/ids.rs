//! The names several modules share: the vessel's sensor devices, its valves, the links the HIL
//! drivers can disturb and the target of an external force, as the scenario file spells them.
//!
//! A leaf: it imports nothing else of this crate.

use protocols::sensor::SensorId;
use serde::{Deserialize, Serialize};

/// A sensor device of the vessel: the five CAN sensors and the two serial backups.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorDevice {
    /// Hull pressure transducer (CAN).
    HullPressure,
    /// Inclinometer / IMU (CAN).
    Attitude,
    /// Bag pressure sensor (CAN).
    BagStatus,
    /// Gas line flow meters (CAN).
    GasLine,
    /// Water temperature probe (CAN).
    WaterTemperature,
    /// Backup hull pressure transducer (serial NMEA).
    BackupHullPressure,
    /// Backup inclinometer (serial NMEA).
    BackupAttitude,
}

impl SensorDevice {
    /// Every device: the CAN sensors in the order of [`SensorId::ALL`], then the backups.
    pub const ALL: [SensorDevice; 7] = [
        SensorDevice::HullPressure,
        SensorDevice::Attitude,
        SensorDevice::BagStatus,
        SensorDevice::GasLine,
        SensorDevice::WaterTemperature,
        SensorDevice::BackupHullPressure,
        SensorDevice::BackupAttitude,
    ];

    /// The snake_case name of its `[sensors.*]` section.
    pub const fn name(self) -> &'static str {
        match self {
            SensorDevice::BackupHullPressure => "backup_hull_pressure",
            SensorDevice::BackupAttitude => "backup_attitude",
            _ => self.kind().name(),
        }
    }

    /// The kind of sensor it is (a backup is of its primary's kind).
    pub const fn kind(self) -> SensorId {
        match self {
            SensorDevice::HullPressure | SensorDevice::BackupHullPressure => SensorId::HullPressure,
            SensorDevice::Attitude | SensorDevice::BackupAttitude => SensorId::Attitude,
            SensorDevice::BagStatus => SensorId::BagStatus,
            SensorDevice::GasLine => SensorId::GasLine,
            SensorDevice::WaterTemperature => SensorId::WaterTemperature,
        }
    }

    /// Whether it is one of the serial backup devices.
    pub const fn is_backup(self) -> bool {
        matches!(
            self,
            SensorDevice::BackupHullPressure | SensorDevice::BackupAttitude
        )
    }
}

/// A communication link the HIL drivers can disturb.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Link {
    /// The CAN bus between the plant and the board.
    Can,
    /// The plant's serial NMEA line (backup sensors).
    Nmea,
    /// The board's MAVLink telemetry serial line.
    Mavlink,
}

impl Link {
    /// The name used in scenario files.
    pub const fn name(self) -> &'static str {
        match self {
            Link::Can => "can",
            Link::Nmea => "nmea",
            Link::Mavlink => "mavlink",
        }
    }
}

/// One of the vessel's two valves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Valve {
    /// The fill valve (gas from the supply into the bags).
    Fill,
    /// The dump valve (gas out of the bags).
    Dump,
}

impl Valve {
    /// The name used in scenario files.
    pub const fn name(self) -> &'static str {
        match self {
            Valve::Fill => "fill",
            Valve::Dump => "dump",
        }
    }
}

/// What an external force acts on: the vessel (the only choice).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ForceTarget {
    /// The vessel's rigid body.
    Vessel,
}
