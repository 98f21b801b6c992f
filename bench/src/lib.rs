//! The bench: the reference controller, the in-process closed loop, the judge and the report.

pub mod board;
pub mod controller;
pub mod judge;
pub mod postmortem;
pub mod record;
pub mod report;
pub mod scenario;
pub mod sim;
pub mod sink;
pub mod sweep;
