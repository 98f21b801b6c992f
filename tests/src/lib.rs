//! End-to-end and model tests of the workspace live in `tests/`; this crate has no library code.
