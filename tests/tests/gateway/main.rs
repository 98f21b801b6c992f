//! The gateway end to end, one test binary: each module a subject, `support` the gateway run
//! in-process, the Zenoh peer, the board on a pty and the waits every module shares. One binary,
//! not one per file: each would link the gateway and Zenoh again, minutes of a clean build.

mod bench_gateway;
mod commands;
mod dashboard;
mod e2e;
mod limits;
mod links;
mod netns;
mod python;
mod replay_board;
mod support;
