//! The one error type of every transport.

use std::io;
use thiserror::Error;

/// Why a transport could not be opened, or stopped working.
///
/// [`TransportError::is_link_lost`] tells the errors after which the link is gone for good and
/// must be reopened ([`PortLost`](TransportError::PortLost),
/// [`Disconnected`](TransportError::Disconnected)); the crate's `Reconnecting` does
/// that by itself.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum TransportError {
    /// An address string that does not parse.
    #[error("bad transport address {address:?}: {reason}")]
    BadAddress {
        /// The address as given.
        address: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The kernel refused a SocketCAN socket on this interface (on a kernel without CAN:
    /// `EAFNOSUPPORT` or `ENODEV`).
    #[error(
        "cannot open SocketCAN interface {interface}: {source} (errno {errno})",
        errno = .source.raw_os_error().unwrap_or(0)
    )]
    SocketCanOpen {
        /// The interface name, e.g. `can0`.
        interface: String,
        /// The OS error; [`TransportError::errno`] gives its number.
        #[source]
        source: io::Error,
    },
    /// A serial port (or pty) could not be opened or configured.
    #[error("cannot open serial port {path}: {source}")]
    SerialOpen {
        /// The device path.
        path: String,
        /// What the serial-port layer said.
        #[source]
        source: tokio_serial::Error,
    },
    /// A serial port that was open went away (USB adapter unplugged, pty closed): end of file
    /// or an I/O error on it. Reopen it to go on.
    #[error("serial port {path} lost{}", .source.as_ref().map(|e| format!(": {e}")).unwrap_or_default())]
    PortLost {
        /// The device path.
        path: String,
        /// The I/O error, or `None` for end of file.
        #[source]
        source: Option<io::Error>,
    },
    /// A TCP connection could not be made.
    #[error("cannot connect to {addr}: {source}")]
    Connect {
        /// The server address.
        addr: String,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// The socketcand server answered the handshake with something else than expected (or an
    /// `< error ... >`).
    #[error("socketcand handshake with {addr} failed: {reason}")]
    Handshake {
        /// The server address.
        addr: String,
        /// What went wrong, with the server's text where it sent one.
        reason: String,
    },
    /// A TCP link that was up closed or failed. Reconnect to go on.
    #[error("connection to {peer} closed{}", .source.as_ref().map(|e| format!(": {e}")).unwrap_or_default())]
    Disconnected {
        /// The peer address.
        peer: String,
        /// The I/O error, or `None` for an orderly close.
        #[source]
        source: Option<io::Error>,
    },
    /// The backend has no way to carry this kind of frame (socketcand raw mode carries data
    /// frames only).
    #[error("{backend} cannot carry {what}")]
    Unsupported {
        /// The backend.
        backend: &'static str,
        /// What it cannot carry.
        what: &'static str,
    },
    /// A step that has a deadline did not finish in time.
    #[error("timed out waiting for {what}")]
    Timeout {
        /// What was awaited.
        what: String,
    },
    /// Any other I/O error, with what was being done.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        #[source]
        source: io::Error,
    },
}

impl TransportError {
    /// Whether the link is gone and must be reopened (lost serial port or closed connection).
    pub fn is_link_lost(&self) -> bool {
        matches!(
            self,
            TransportError::PortLost { .. } | TransportError::Disconnected { .. }
        )
    }

    /// The OS error number, where the error carries one.
    pub fn errno(&self) -> Option<i32> {
        match self {
            TransportError::SocketCanOpen { source, .. }
            | TransportError::Connect { source, .. }
            | TransportError::Io { source, .. } => source.raw_os_error(),
            TransportError::PortLost { source, .. }
            | TransportError::Disconnected { source, .. } => {
                source.as_ref().and_then(io::Error::raw_os_error)
            }
            _ => None,
        }
    }

    pub(crate) fn io(what: impl Into<String>, source: io::Error) -> Self {
        TransportError::Io {
            what: what.into(),
            source,
        }
    }
}
