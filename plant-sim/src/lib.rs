//! The pontoon of `MODEL.md`: equations of motion, breakout from the seabed, Boyle's law, bag
//! capacity and relief, valves, gas supply, surface breach, and the sensors they imply.
//!
//! - [`config`]: scenario files (TOML), defaults and validation.
//! - [`model`]: the equations as pure functions and one RK4 step.
//! - [`plant`]: the plant as a state machine with explicit discrete events.
//! - [`sensors`]: seeded, quantised, delayed sensor readings, the CAN sensors and the serial
//!   backups, with the sensor faults applied.
//! - [`faults`]: the fault schedule of a scenario (`[[faults]]`): types, validation, queries.
//! - [`device`]: the plant as the vessel's CAN devices (frames out, valve commands in, the
//!   fail-safe), sans-IO, for the `plant-sim` binary.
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
pub use faults::{FaultSchedule, FaultSpec};
pub use ids::SensorDevice;
pub use model::Model;
pub use plant::{Event, EventKind, Plant, PlantInputs, StepOutput, Truth};
