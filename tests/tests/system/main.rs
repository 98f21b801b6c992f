//! The plant, the board, the bench and the codecs checked as a whole, one test binary (one per
//! file would link the workspace again for each): the model against an independent integration,
//! the board's control core, faults, scenarios, the lockstep bench, and the codecs against
//! cantools, pymavlink and python-can.

mod board_core;
mod closed_loop;
mod common;
mod controller_design;
mod events;
mod faults;
mod hil;
mod interop_can;
mod interop_dbc;
mod interop_mavlink;
mod model;
mod robustness;
mod scenario_files;
mod trajectory;
