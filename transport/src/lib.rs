//! Thin tokio transports under the sans-IO codecs of [`protocols`].
//!
//! * [`CanBus`]: one CAN bus interface whose backend is chosen by an address string
//!   ([`CanAddress`]): `socketcan:can0` (kernel SocketCAN), `slcan:/dev/ttyACM0@115200`
//!   (an slcan/LAWICEL adapter such as a CANable, or a pty) and `socketcand:127.0.0.1:29536/can0`
//!   (a socketcand server in raw mode). Every backend implements [`CanInterface`]
//!   (`send(&CanFrame)` / `recv() -> CanFrame`); [`Reconnecting`] reopens a lost link with
//!   backoff.
//! * [`VirtualBus`]: a CAN bus shared by several processes on a machine without `vcan`: a hub on
//!   loopback TCP that speaks socketcand raw mode, so python-can's `socketcand` interface (and
//!   our `socketcand:` backend) join it unchanged. Broadcast like `vcan`: every frame goes to
//!   every other member, in the order each sender sent; slow members drop, counted. The
//!   `vcan-hub` binary runs one.
//! * [`serial`]: real serial ports through tokio-serial, and [`Pty`] pairs with a named link to
//!   the far end, so another program can open a virtual serial port by path.
//! * [`SlcanAdapter`]: the adapter side of slcan over any byte stream (e.g. a [`Pty`] master),
//!   which turns a pty into an emulated CANable for python-can, SavvyCAN or our own host side.
//!
//! The crate is separate from `protocols` so that the codecs stay free of I/O, tokio and the
//! OS: whatever needs sockets, serial ports or a clock lives here.
//!
//! Errors are one typed enum, [`TransportError`].

pub mod address;
mod bridge;
mod bus;
mod error;
pub mod hub;
mod interface;
mod reconnect;
pub mod serial;
pub mod slcan;
pub mod socketcan;
pub mod socketcand;

pub use address::{CanAddress, SerialAddress};
pub use bridge::bridge;
pub use bus::CanBus;
pub use error::TransportError;
pub use hub::{LocalMember, VirtualBus, VirtualBusConfig};
pub use interface::CanInterface;
pub use protocols::can::{CanFrame, CanId};
pub use reconnect::{Backoff, Reconnecting, Retry};
pub use serial::{FarEndHold, Pty};
pub use slcan::{SlcanAdapter, SlcanBus};
pub use socketcan::SocketCanBus;
pub use socketcand::SocketcandBus;
