//! The virtual controller board: the firmware shell around a [`Controller`](crate::controller)
//! that a real board would run, speaking only through the links of `protocols`.
//!
//! * [`core`]: the sans-IO board ([`Board`]). Bytes and frames in, frames out; time is an
//!   argument (the board's clock, nanoseconds since boot). No I/O, no clock, deterministic.
//! * [`nmea`]: the serial backup sensors' `XDR` sentences (the names both ends use).
//! * [`phase`]: the phase the board reports, to and from its CAN status and its telemetry.
//! * [`telemetry`]: the MAVLink side: what goes to the surface, the salvage commands, and the
//!   link budget at 57600 baud.
//! * [`link_faults`]: the scenario's byte loss and corruption on the telemetry serial line.
//! * [`driver`]: the tokio process `bench controller` around the core: CAN through
//!   `transport::Reconnecting`, the two serial lines through `transport::serial`, reopened with
//!   backoff when lost, clean shutdown on SIGINT/SIGTERM or when the plant says it stops.
//!
//! # Links
//! * CAN (`protocols/can/salvage.dbc`): sensor frames and `Sync` in; `ValveCommand`,
//!   `NextSync` (lockstep), `ControllerStatus` (10 Hz) and `ControllerHeartbeat` (10 Hz, node
//!   id 2) out.
//! * NMEA 0183 at 38400 baud, from the plant's backup sensors (see [`nmea`]).
//! * MAVLink 2 at 57600 baud to the surface (see [`telemetry`]).
//!
//! # Timing (the contract between plant and board)
//! * Lockstep: sensor frames and backup sentences are buffered; on `Sync(k)` they are stamped
//!   with the Sync's `SimTime`, fed to the controller (CAN readings first, then the backups),
//!   the controller ticks when its period has come or it wants a tick, and exactly one
//!   `ValveCommand` goes out whose `Seq` echoes the Sync's. The controller ticks once at time
//!   zero at boot, as `bench sim` does before its first step, so a plant that wants the command
//!   for step 0 sends a `Sync` with `SimTime = 0` before stepping: it gets that command back.
//!   `ControllerStatus` and `ControllerHeartbeat` follow the Sync time. Before the answer,
//!   with [`BoardConfig::next_sync`] (`bench controller --lockstep`), a `NextSync` carries the
//!   plant time of the next Sync the board has work at (its next tick, status or heartbeat:
//!   [`Board::next_wake`]); an event-driven plant sends none between, except with readings
//!   (which may ask for an urgent tick, answered at their own Sync) or its own frames.
//! * Real time: every reading is stamped with the board's clock on receipt and fed at once; the
//!   controller ticks on the board's clock at its rate (and at once when it wants a tick);
//!   each tick sends a `ValveCommand` with the board's own `Seq`. `Sync` frames are counted
//!   and otherwise ignored.
//! * Lockstep is deterministic, the serial backup line included: in a step that wrote to that
//!   line the plant sends a `SerialMark` (the bytes written so far) before its `Sync`, and the
//!   board answers that Sync only once as many bytes have arrived (or after
//!   [`core::NMEA_WAIT_NS`] of its clock, for a line that lost bytes). So a backup reading is
//!   fed at the Sync that follows it whatever the load on the machine.
//! * The scenario's `mavlink` link faults act in plant time: the last Sync's
//!   ([`Board::plant_time`]), in both modes.
//! * MAVLink goes out on the board's clock in both modes: the radio is real even when the
//!   plant runs faster than real time. `time_boot_ms` is the board's clock.

pub mod core;
pub mod driver;
pub mod link_faults;
pub mod nmea;
pub mod phase;
pub mod telemetry;

pub use self::core::{Board, BoardConfig, BoardEvent, BoardStats, Timing};
pub use self::telemetry::MavlinkConfig;
