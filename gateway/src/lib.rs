//! The telemetry gateway: the controller board's MAVLink, CAN and NMEA traffic to Zenoh (BlueOS
//! mavlink-server keys) and to MCAP, robust to ports that vanish, routers that go away and disks
//! that fill.
//!
//! * [`cancel`]: the cancellation every task ends on; [`clock`]: the wall clock.
//! * [`config`]: the TOML file (`deny_unknown_fields`, validated before anything opens).
//! * [`keys`]: every Zenoh key expression (only this crate knows them); [`topics`]: every MCAP
//!   topic of a recording, live or converted.
//! * [`link`]: one MAVLink link as a sans-IO state machine (framing, sequence losses per source,
//!   source clock, decoding); [`mavjson`]: mavlink2rest JSON and the JSON Schemas generated from
//!   the MAVLink XML definitions.
//! * [`input`]: the tokio drivers (serial with baud probing, UDP, TCP, CAN, NMEA), each an open
//!   and a session run by the [`supervisor`] (reopening with the back-off, the link's health).
//! * [`outputs`]: Zenoh publication and the recording's channels; [`recorder`]: the MCAP writer
//!   thread (flush, rotation, free-disk floor); [`foxglove`]: the same channels live over the
//!   Foxglove WebSocket protocol (`[output.foxglove]`, `replay --to foxglove:`).
//! * [`health`]: the status message (links, recorder, publisher, what went past the `[limits]`,
//!   alarms); [`run`] publishes it and declares the liveliness token.
//! * [`trust`]: which received frames are believed (signing, the board's link), checked in
//!   each link's driver before anything is published, logged or routed;
//! * [`hub`]: the task owning the router, the links' outgoing signing and the commander;
//!   [`queue`]: each link's write queue (commands first with deadlines, the rest bounded);
//!   [`forward`]: the `[[output.mavlink_forward]]` endpoints, links of the router (UDP, TCP
//!   client, and TCP server with a link of its own for each client).
//! * [`run`]: wires it all together until cancelled (command queryables, `mavlink/in`).
//! * [`watch`]: `gateway watch`, sans-IO: the model of what is seen on Zenoh (boards, gateways,
//!   CAN signals), its alarms, and its plain-text table (the model and the alarms know nothing
//!   of the table).
//! * [`dashboard`]: `gateway watch --http`, the crew's page in a browser: the watch's model
//!   pushed over a WebSocket, alarm acknowledgements on Zenoh, commands through the command
//!   queryables, behind a token.
//! * [`logs`]: field logs after the trial: kinds told from content, `gateway info`,
//!   `gateway convert`.
//! * [`replay`]: the replay engine (sans-IO schedule, rate, pause, seek, step).
//! * [`route`], [`command`], [`signing`]: sans-IO MAVLink routing (mavlink-router rules), the
//!   salvage command protocol (COMMAND_LONG, retries, COMMAND_ACK) and the per-link signing
//!   policy.

pub mod cancel;
pub mod clock;
pub mod command;
pub mod config;
pub mod dashboard;
pub mod forward;
pub mod foxglove;
pub mod health;
pub mod hub;
pub mod input;
pub mod keys;
pub mod link;
pub mod logs;
pub mod mavjson;
pub mod outputs;
pub mod queue;
pub mod recorder;
pub mod replay;
pub mod route;
pub mod run;
pub mod signing;
pub mod supervisor;
pub mod topics;
pub mod trust;
pub mod watch;

pub use cancel::Cancel;
pub use clock::now_ns;
