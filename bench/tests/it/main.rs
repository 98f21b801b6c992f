//! The bench's integration tests, one binary (`tests/it`): the controller board over its pty
//! and the CLI.

mod board;
mod cli;
mod postmortem;
