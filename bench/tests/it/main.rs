//! The bench's integration tests, one binary (`tests/it`): the controller board over its pty,
//! the CLI and its sweeps.

mod board;
mod cli;
mod postmortem;
mod sweep;
