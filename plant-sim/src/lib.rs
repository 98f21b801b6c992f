//! The pontoon of `MODEL.md`: equations of motion, breakout from the seabed, Boyle's law, bag
//! capacity and relief, valves, gas supply, surface breach, and the sensors they imply.
//!
//! The modules, in their dependency order: each uses only modules listed before it
//! (`scripts/module-order` checks it).
//!
//! - [`ids`]: the names several modules share (sensor devices, valves, links, the force target).
//! - [`rng`]: the run's seeded random streams, the sensors' and the faults'.
//! - [`events`]: the plant's and the device's discrete events, their names and their wording.
//! - [`config`]: the scenario file's schema (serde types, MODEL.md defaults, `[[faults]]` as
//!   written).
//! - [`model`]: the equations as pure functions and one RK4 step.
//! - [`faults`]: the validated fault schedule (`[[faults]]`): types and queries.
//! - `validate` (private): reading and checking a scenario file (`ScenarioFile::load`, `parse`,
//!   `validate`) and each `[[faults]]` entry (`FaultSchedule::from_specs`).
//! - [`sensors`]: seeded, quantised, delayed sensor readings, the CAN sensors and the serial
//!   backups, with the sensor faults applied.
//! - [`plant`]: the plant as a state machine with explicit discrete events.
//! - [`device`]: the plant as the vessel's CAN devices (frames out, valve commands in, the
//!   fail-safe), sans-IO, for the `plant-sim` binary; [`device::link`], the truth link's records.
//!
//! Nothing here reads a clock or does I/O; the same scenario and seed give bit-identical runs.

pub mod config;
pub mod device;
pub mod events;
pub mod faults;
pub mod ids;
pub mod model;
pub mod plant;
pub mod rng;
pub mod sensors;
mod validate;

pub use config::{ConfigError, ScenarioFile};
pub use events::{Event, EventKind};
pub use faults::{FaultSchedule, FaultSpec};
pub use ids::SensorDevice;
pub use model::Model;
pub use plant::{Plant, PlantInputs, StepOutput, Truth};
