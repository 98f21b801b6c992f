//! Pontoon physics of `MODEL.md`.
