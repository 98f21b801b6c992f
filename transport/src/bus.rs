//! The backend enum chosen by address.

use crate::address::CanAddress;
use crate::error::TransportError;
use crate::interface::CanInterface;
use crate::slcan::SlcanBus;
use crate::socketcan::SocketCanBus;
use crate::socketcand::SocketcandBus;
use protocols::can::CanFrame;

/// A CAN bus behind one of the backends, chosen by a [`CanAddress`].
#[derive(Debug)]
pub enum CanBus {
    /// Kernel SocketCAN.
    SocketCan(SocketCanBus),
    /// An slcan adapter on a serial port (host side).
    Slcan(SlcanBus),
    /// A socketcand server (or [`VirtualBus`](crate::hub::VirtualBus)) in raw mode (client side).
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

    /// Leaves the bus in order, at most `timeout` (see [`SocketcandBus::close`]); the other
    /// backends have nothing to wait for. `true` when it ended in time.
    pub async fn close(&self, timeout: std::time::Duration) -> bool {
        match self {
            CanBus::Socketcand(b) => b.close(timeout).await,
            CanBus::SocketCan(_) | CanBus::Slcan(_) => true,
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
