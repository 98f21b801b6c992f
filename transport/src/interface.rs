//! The CAN interface trait every backend implements.

use crate::error::TransportError;
use protocols::can::CanFrame;
use std::future::Future;

/// A CAN bus endpoint: frames out with [`send`](CanInterface::send), frames in with
/// [`recv`](CanInterface::recv).
///
/// Both take `&self`, so one task may receive while another sends (share the value in an
/// `Arc`). Two concurrent `recv` calls each get different frames. `recv` is cancel-safe on
/// every implementation of this crate (a frame is either returned or still queued); `send`
/// is not (a cancelled send may have written part of a frame).
pub trait CanInterface: Send + Sync {
    /// Transmits one frame.
    fn send(&self, frame: &CanFrame) -> impl Future<Output = Result<(), TransportError>> + Send;
    /// Waits for the next received frame.
    fn recv(&self) -> impl Future<Output = Result<CanFrame, TransportError>> + Send;
}

impl<T: CanInterface> CanInterface for std::sync::Arc<T> {
    fn send(&self, frame: &CanFrame) -> impl Future<Output = Result<(), TransportError>> + Send {
        (**self).send(frame)
    }

    fn recv(&self) -> impl Future<Output = Result<CanFrame, TransportError>> + Send {
        (**self).recv()
    }
}
