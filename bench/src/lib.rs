//! Bench.

pub mod report;
