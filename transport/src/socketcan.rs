//! Kernel SocketCAN through the `socketcan` crate (tokio flavour).
//!
//! Compiled everywhere; it works only where the kernel has CAN (`CONFIG_CAN`, and `vcan` for
//! virtual interfaces). Elsewhere [`SocketCanBus::open`] fails with
//! [`TransportError::SocketCanOpen`], which names the interface and the errno (`ENODEV` for a
//! missing interface, `EAFNOSUPPORT` on a kernel without CAN): use a
//! `VirtualBus` (module `hub`) there.

use crate::error::TransportError;
use crate::interface::CanInterface;
use protocols::can::{CAN_MAX_DLEN, CanFrame, CanId};
use socketcan::{EmbeddedFrame, ExtendedId, Frame, Id, StandardId};

/// A raw SocketCAN socket bound to one interface.
pub struct SocketCanBus {
    socket: socketcan::tokio::CanSocket,
    interface: String,
}

impl std::fmt::Debug for SocketCanBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketCanBus")
            .field("interface", &self.interface)
            .finish_non_exhaustive()
    }
}

impl SocketCanBus {
    /// Opens a raw CAN socket on `interface` (e.g. `can0`). Needs a tokio runtime.
    pub fn open(interface: &str) -> Result<Self, TransportError> {
        let socket = socketcan::tokio::CanSocket::open(interface).map_err(|source| {
            TransportError::SocketCanOpen {
                interface: interface.to_owned(),
                source,
            }
        })?;
        Ok(SocketCanBus {
            socket,
            interface: interface.to_owned(),
        })
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.interface
    }
}

fn unsupported() -> TransportError {
    TransportError::Unsupported {
        backend: "socketcan",
        what: "this frame",
    }
}

/// Our frame as the socketcan crate's.
pub fn to_socketcan(frame: &CanFrame) -> Result<socketcan::CanFrame, TransportError> {
    if frame.is_error() {
        return socketcan::CanErrorFrame::new_error(frame.id().raw(), frame.data())
            .map(socketcan::CanFrame::Error)
            .map_err(|_| unsupported());
    }
    let raw = frame.id().raw();
    let id: Id = if frame.id().is_extended() {
        ExtendedId::new(raw).ok_or_else(unsupported)?.into()
    } else {
        StandardId::new(raw as u16).ok_or_else(unsupported)?.into()
    };
    let built = if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, usize::from(frame.dlc()))
    } else {
        socketcan::CanFrame::new(id, frame.data())
    };
    built.ok_or_else(unsupported)
}

/// The socketcan crate's frame as ours.
pub fn from_socketcan(frame: &socketcan::CanFrame) -> Result<CanFrame, TransportError> {
    let bad = |_| TransportError::Unsupported {
        backend: "socketcan",
        what: "a frame with an out-of-range id or length",
    };
    match frame {
        socketcan::CanFrame::Data(f) => {
            CanFrame::new_data(id(f).map_err(bad)?, f.data()).map_err(bad)
        }
        socketcan::CanFrame::Remote(f) => {
            CanFrame::new_remote(id(f).map_err(bad)?, f.dlc() as u8).map_err(bad)
        }
        socketcan::CanFrame::Error(f) => {
            let mut data = [0u8; CAN_MAX_DLEN];
            let n = f.data().len().min(CAN_MAX_DLEN);
            data[..n].copy_from_slice(&f.data()[..n]);
            CanFrame::new_error(f.error_bits(), data).map_err(bad)
        }
    }
}

fn id<F: Frame>(f: &F) -> Result<CanId, protocols::can::CanError> {
    if f.is_extended() {
        CanId::extended(f.raw_id())
    } else {
        CanId::standard(f.raw_id())
    }
}

impl CanInterface for SocketCanBus {
    async fn send(&self, frame: &CanFrame) -> Result<(), TransportError> {
        let f = to_socketcan(frame)?;
        self.socket
            .write_frame(f)
            .await
            .map_err(|e| TransportError::io(format!("writing to SocketCAN {}", self.interface), e))
    }

    async fn recv(&self) -> Result<CanFrame, TransportError> {
        loop {
            let f = self.socket.read_frame().await.map_err(|e| {
                TransportError::io(format!("reading from SocketCAN {}", self.interface), e)
            })?;
            // A frame our types cannot hold (none that the kernel sends) is skipped.
            if let Ok(f) = from_socketcan(&f) {
                return Ok(f);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways() {
        let frames = [
            CanFrame::new_data(CanId::standard(0x123).unwrap(), &[1, 2, 3]).unwrap(),
            CanFrame::new_data(CanId::extended(0x1ABC_DEF0).unwrap(), &[]).unwrap(),
            CanFrame::new_data(CanId::extended(0x5).unwrap(), &[9; 8]).unwrap(),
            CanFrame::new_remote(CanId::standard(0x7FF).unwrap(), 4).unwrap(),
            CanFrame::new_error(0x80, [0, 1, 2, 3, 4, 5, 6, 7]).unwrap(),
        ];
        for f in frames {
            let s = to_socketcan(&f).unwrap();
            assert_eq!(s.id_word(), f.socketcan_id(), "{f:?}");
            assert_eq!(from_socketcan(&s).unwrap(), f);
        }
    }
}
