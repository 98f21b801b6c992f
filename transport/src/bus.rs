//! The CAN interface trait and the backend enum chosen by address.

use crate::TransportError;
use crate::address::CanAddress;
use crate::slcan::SlcanBus;
use crate::socketcan::SocketCanBus;
use crate::socketcand::SocketcandBus;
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

/// A CAN bus behind one of the backends, chosen by a [`CanAddress`].
#[derive(Debug)]
pub enum CanBus {
    /// Kernel SocketCAN.
    SocketCan(SocketCanBus),
    /// An slcan adapter on a serial port (host side).
    Slcan(SlcanBus),
    /// A socketcand server (or [`VirtualBus`](crate::VirtualBus)) in raw mode (client side).
    Socketcand(SocketcandBus),
}

impl CanBus {
    /// Parses `address` (see [`CanAddress`]) and opens it.
    ///
    /// ```no_run
    /// # async fn f() -> Result<(), transport::TransportError> {
    /// use transport::{CanBus, CanInterface};
    /// let bus = CanBus::open("socketcand:127.0.0.1:29536/vcan0").await?;
    /// let frame = bus.recv().await?;
    /// bus.send(&frame).await?;
    /// # Ok(()) }
    /// ```
    pub async fn open(address: &str) -> Result<CanBus, TransportError> {
        Self::open_address(&address.parse()?).await
    }

    /// Opens a parsed address.
    pub async fn open_address(address: &CanAddress) -> Result<CanBus, TransportError> {
        Ok(match address {
            CanAddress::SocketCan { interface } => {
                CanBus::SocketCan(SocketCanBus::open(interface.as_str())?)
            }
            CanAddress::Slcan { port, bitrate } => {
                CanBus::Slcan(SlcanBus::open(port, *bitrate).await?)
            }
            CanAddress::Socketcand { server, bus } => {
                CanBus::Socketcand(SocketcandBus::connect(server, bus.as_str()).await?)
            }
        })
    }
}

impl CanBus {
    /// Sends several frames in order; on the socketcand backend in one write (one system call
    /// and, with `TCP_NODELAY`, one segment), on the others one after the other.
    pub async fn send_batch(&self, frames: &[CanFrame]) -> Result<(), TransportError> {
        match self {
            CanBus::Socketcand(b) => b.send_batch(frames).await,
            _ => {
                for f in frames {
                    self.send(f).await?;
                }
                Ok(())
            }
        }
    }
}

impl CanInterface for CanBus {
    async fn send(&self, frame: &CanFrame) -> Result<(), TransportError> {
        match self {
            CanBus::SocketCan(b) => b.send(frame).await,
            CanBus::Slcan(b) => b.send(frame).await,
            CanBus::Socketcand(b) => b.send(frame).await,
        }
    }

    async fn recv(&self) -> Result<CanFrame, TransportError> {
        match self {
            CanBus::SocketCan(b) => b.recv().await,
            CanBus::Slcan(b) => b.recv().await,
            CanBus::Socketcand(b) => b.recv().await,
        }
    }
}

impl<T: CanInterface> CanInterface for std::sync::Arc<T> {
    fn send(&self, frame: &CanFrame) -> impl Future<Output = Result<(), TransportError>> + Send {
        (**self).send(frame)
    }

    fn recv(&self) -> impl Future<Output = Result<CanFrame, TransportError>> + Send {
        (**self).recv()
    }
}
