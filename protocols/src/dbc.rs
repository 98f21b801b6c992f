//! DBC signal decoding: the bit layouts and scaling every DBC signal uses, and a run-time
//! [`Database`] that decodes frames of any catalogue given as a DBC file.
//!
//! The bench's own catalogue, `can/salvage.dbc` ([`SALVAGE_DBC`]), is also compiled into typed
//! messages by `build.rs` (the `catalog` module above this one); both paths cut bits with the same
//! [`bits`] code.
//!
//! Run-time support: Intel and Motorola layouts, signed and unsigned integers, IEEE float and
//! double signals (`SIG_VALTYPE_`), factor/offset, `VAL_` labels, comments, `GenMsgCycleTime`
//! and simple multiplexing (one `M` switch, `mN` signals). Messages with extended multiplexing
//! (`SG_MUL_VAL_`), nested multiplexors, more than 8 bytes (CAN FD) or signals outside their
//! message are left out at load time and listed by [`Database::skipped`]. Decoding is total: any
//! [`CanFrame`] gives a value or a [`DecodeError`], never a panic.

pub mod bits;
mod database;

pub use bits::{BitLayout, ByteOrder, Linear, Payload};
pub use database::{
    Database, DecodedFrame, MessageDef, Presence, SignalDef, SignalValue, Skipped, ValueKind,
};

use crate::can::{CanFrame, CanId};
use thiserror::Error;

/// The bench's CAN catalogue, `protocols/can/salvage.dbc`, as text.
pub const SALVAGE_DBC: &str = include_str!("../can/salvage.dbc");

/// Why a DBC file could not be loaded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LoadError {
    /// Neither UTF-8 nor Windows-1252 text.
    #[error("DBC file is neither UTF-8 nor Windows-1252 text")]
    Encoding,
    /// The DBC parser rejected the text.
    #[error("DBC syntax: {0}")]
    Parse(String),
}

/// Why a frame could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// A remote (RTR) frame carries no signals.
    #[error("remote frame {0:?} carries no signals")]
    Remote(CanId),
    /// An error frame carries no signals.
    #[error("error frame")]
    ErrorFrame,
    /// No message in the catalogue has this identifier.
    #[error("no message with identifier {0:?}")]
    UnknownId(CanId),
    /// Fewer bytes than the message's length.
    #[error("frame {id:?} has {got} bytes, the message needs {expected}")]
    TooShort {
        /// Identifier.
        id: CanId,
        /// The message's length.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
}

/// An encoded frame and which of its signals had to be saturated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Encoded {
    /// The frame.
    pub frame: CanFrame,
    /// Bit `i` set: the message's `i`-th signal (DBC order) was out of range (or NaN) and was
    /// saturated to its range.
    pub saturated: u64,
}

impl Encoded {
    /// Number of signals that saturated.
    pub fn saturated_count(&self) -> u32 {
        self.saturated.count_ones()
    }
}

/// Accepts data frames only.
#[inline]
pub(crate) fn check_data_frame(frame: &CanFrame) -> Result<(), DecodeError> {
    if frame.is_error() {
        Err(DecodeError::ErrorFrame)
    } else if frame.is_remote() {
        Err(DecodeError::Remote(frame.id()))
    } else {
        Ok(())
    }
}

/// A data frame of `len` (at most 8) bytes from `buf`.
pub(crate) fn data_frame(id: CanId, buf: &[u8; 8], len: usize) -> CanFrame {
    // `len` is at most 8, so the frame is always valid.
    CanFrame::new_data(id, &buf[..len.min(8)]).expect("at most 8 bytes fit a classic frame")
}
