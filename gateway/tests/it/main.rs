//! The gateway's integration tests, one binary (`tests/it`): its CLI, commands, log
//! conversion and `watch`.

mod cli;
mod command;
mod convert;
mod watch;
mod watch_e2e;
