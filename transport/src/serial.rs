//! Serial ports: real ones through tokio-serial, and virtual ones as pty pairs.
//!
//! A [`Pty`] is a pseudo-terminal pair in raw mode. This process holds the master end and
//! reads and writes it asynchronously; the far (slave) end is a tty device, `/dev/pts/N`, that
//! another program opens by name like any serial port — through a symlink of our choice when
//! the pty is made with [`Pty::open_linked`], so the name stays the same across runs.

use crate::address::SerialAddress;
use crate::error::TransportError;
use rustix::fs::{Mode, OFlags};
use rustix::pty::OpenptFlags;
use rustix::termios::{OptionalActions, tcgetattr, tcsetattr};
use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::task::{Context, Poll, ready};
use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
pub use tokio_serial::SerialStream;

/// Opens a serial port (`/dev/ttyUSB0` at 57600 baud, 8N1, no flow control) for async I/O.
/// Needs a tokio runtime.
pub fn open_serial(address: &SerialAddress) -> Result<SerialStream, TransportError> {
    tokio_serial::SerialStream::open(&tokio_serial::new(&address.path, address.baud)).map_err(
        |source| TransportError::SerialOpen {
            path: address.path.clone(),
            source,
        },
    )
}

/// A pseudo-terminal pair: this side owns the master, another program opens
/// [`path`](Pty::path) as its serial port.
///
/// Both ends are in raw mode (no echo, no line editing, no CR/LF translation) from the start,
/// so nothing the far end does before it configures the port is mangled.
///
/// The pty keeps its own descriptor of the slave end open, so the far end may close and reopen
/// the port without hanging up the master. Dropping the `Pty` closes both ends — the far end
/// then sees end of file or `EIO`, as when a USB adapter is unplugged — and removes the link.
///
/// That descriptor can be taken out ([`Pty::take_far_end_hold`]) and dropped once the program
/// on the far end has exited: the master then reads whatever that program wrote and, after
/// the last byte, ends (`EIO`). That end is the only sign that every byte has been read: a
/// writer's bytes cross the kernel's buffers after its `write` has returned, even after it has
/// exited.
#[derive(Debug)]
pub struct Pty {
    master: AsyncFd<OwnedFd>,
    hold: Option<FarEndHold>,
    slave_path: PathBuf,
    link: Option<PathBuf>,
}

/// The pty's own descriptor of its far end (see [`Pty`]): while it is open the master never
/// ends; drop it to let the master end once nobody else has the far end open.
#[derive(Debug)]
pub struct FarEndHold {
    _fd: OwnedFd,
}

fn pty_err(what: &str, e: impl Into<io::Error>) -> TransportError {
    TransportError::io(format!("pty: {what}"), e.into())
}

impl Pty {
    /// A new pty pair in raw mode. Needs a tokio runtime.
    pub fn open() -> Result<Pty, TransportError> {
        let master =
            rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC)
                .map_err(|e| pty_err("openpt", e))?;
        rustix::pty::grantpt(&master).map_err(|e| pty_err("grantpt", e))?;
        rustix::pty::unlockpt(&master).map_err(|e| pty_err("unlockpt", e))?;
        let name = rustix::pty::ptsname(&master, Vec::new()).map_err(|e| pty_err("ptsname", e))?;
        let slave_path = PathBuf::from(
            <std::ffi::OsString as std::os::unix::ffi::OsStringExt>::from_vec(name.into_bytes()),
        );
        let slave = rustix::fs::open(
            &slave_path,
            OFlags::RDWR | OFlags::NOCTTY | OFlags::CLOEXEC,
            Mode::empty(),
        )
        .map_err(|e| pty_err("opening the slave end", e))?;
        let mut termios = tcgetattr(&slave).map_err(|e| pty_err("tcgetattr", e))?;
        termios.make_raw();
        tcsetattr(&slave, OptionalActions::Now, &termios).map_err(|e| pty_err("tcsetattr", e))?;
        let flags = rustix::fs::fcntl_getfl(&master).map_err(|e| pty_err("fcntl", e))?;
        rustix::fs::fcntl_setfl(&master, flags | OFlags::NONBLOCK)
            .map_err(|e| pty_err("fcntl", e))?;
        // SAFETY: an `OwnedFd` is a valid open descriptor that stays open, and always reports
        // the same number, for as long as the `AsyncFd` owns it.
        let master = unsafe { AsyncFd::register(master) }
            .map_err(|e| pty_err("registering the master", e.into_parts().1))?;
        Ok(Pty {
            master,
            hold: Some(FarEndHold { _fd: slave }),
            slave_path,
            link: None,
        })
    }

    /// A new pty pair whose far end is also reachable as the symlink `link` (created, or
    /// replaced if a symlink is already there; removed when the `Pty` is dropped).
    pub fn open_linked(link: impl AsRef<Path>) -> Result<Pty, TransportError> {
        let link = link.as_ref();
        let mut pty = Pty::open()?;
        if std::fs::symlink_metadata(link).is_ok_and(|m| m.file_type().is_symlink()) {
            std::fs::remove_file(link)
                .map_err(|e| pty_err(&format!("replacing the link {}", link.display()), e))?;
        }
        std::os::unix::fs::symlink(&pty.slave_path, link)
            .map_err(|e| pty_err(&format!("linking {}", link.display()), e))?;
        pty.link = Some(link.to_owned());
        Ok(pty)
    }

    /// The far end's device, `/dev/pts/N`.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The path another program should open: the link if there is one, else the device.
    pub fn path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.slave_path)
    }

    /// Takes the pty's own descriptor of its far end out of it (`None` if taken already). Drop
    /// it when the far end's program has exited: the master reads what is left, then ends.
    pub fn take_far_end_hold(&mut self) -> Option<FarEndHold> {
        self.hold.take()
    }

    /// The far end as a [`SerialAddress`] at `baud` (a pty ignores the baud rate).
    pub fn serial_address(&self, baud: u32) -> SerialAddress {
        SerialAddress {
            path: self.path().to_string_lossy().into_owned(),
            baud,
        }
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        if let Some(link) = &self.link {
            // Only remove the link if it still points at our device: a newer pty may have
            // taken the name over.
            if std::fs::read_link(link).is_ok_and(|target| target == self.slave_path) {
                let _ = std::fs::remove_file(link);
            }
        }
    }
}

impl AsyncRead for Pty {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        loop {
            let mut guard = ready!(self.master.poll_read_ready(cx))?;
            let unfilled = buf.initialize_unfilled();
            match guard.try_io(|fd| {
                rustix::io::read(fd.get_ref().as_fd(), &mut *unfilled).map_err(io::Error::from)
            }) {
                Ok(Ok(n)) => {
                    buf.advance(n);
                    return Poll::Ready(Ok(()));
                }
                Ok(Err(e)) => return Poll::Ready(Err(e)),
                Err(_would_block) => continue,
            }
        }
    }
}

impl AsyncWrite for Pty {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        loop {
            let mut guard = ready!(self.master.poll_write_ready(cx))?;
            match guard
                .try_io(|fd| rustix::io::write(fd.get_ref().as_fd(), buf).map_err(io::Error::from))
            {
                Ok(r) => return Poll::Ready(r),
                Err(_would_block) => continue,
            }
        }
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    #[tokio::test]
    async fn bytes_cross_a_linked_pty_both_ways_unmangled() {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("ttyV0");
        let mut pty = Pty::open_linked(&link).unwrap();
        assert!(pty.slave_path().starts_with("/dev/pts"));
        assert_eq!(std::fs::read_link(&link).unwrap(), pty.slave_path());

        let mut port = open_serial(&pty.serial_address(115_200)).unwrap();
        // CR, LF, ^C and 0xFF would be translated or eaten by a cooked tty.
        let sent = b"t1232AB\r\n\x03\xff\x00";
        port.write_all(sent).await.unwrap();
        let mut got = vec![0u8; sent.len()];
        tokio::time::timeout(std::time::Duration::from_secs(2), pty.read_exact(&mut got))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(&got, sent);

        pty.write_all(b"\r\x07back").await.unwrap();
        let mut got = [0u8; 6];
        tokio::time::timeout(std::time::Duration::from_secs(2), port.read_exact(&mut got))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(&got, b"\r\x07back");

        drop(pty);
        assert!(std::fs::symlink_metadata(&link).is_err(), "link removed");
    }

    /// Reads the master to its end (`EIO` or end of file) within 2 s: the bytes read.
    async fn read_to_end(pty: &mut Pty) -> Result<Vec<u8>, tokio::time::error::Elapsed> {
        tokio::time::timeout(std::time::Duration::from_secs(2), async {
            let mut got = Vec::new();
            let mut buf = [0u8; 4096];
            loop {
                match pty.read(&mut buf).await {
                    Ok(0) | Err(_) => return got,
                    Ok(n) => got.extend_from_slice(&buf[..n]),
                }
            }
        })
        .await
    }

    #[tokio::test]
    async fn with_its_hold_dropped_the_master_reads_a_gone_writer_to_its_last_byte_then_ends() {
        let mut pty = Pty::open().unwrap();
        let hold = pty
            .take_far_end_hold()
            .expect("a new pty holds its far end");
        assert!(pty.take_far_end_hold().is_none());
        // A writer that wrote and closed before the master read a byte (as a board that has
        // exited): nothing it wrote is lost, and the master ends only after its last byte.
        let sent: Vec<u8> = (0..20_000u32).map(|i| (i % 251) as u8).collect();
        let mut port = open_serial(&pty.serial_address(57_600)).unwrap();
        let writer = tokio::spawn(async move {
            port.write_all(&sent).await.unwrap();
            sent
        });
        // The master is read while the writer writes (20 kB is more than a pty buffers).
        let reader = tokio::spawn(async move {
            let got = read_to_end(&mut pty).await;
            (pty, got)
        });
        let sent = writer.await.unwrap();
        // Held: the far end stays open after the writer has gone, so the master never ends.
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        assert!(
            !reader.is_finished(),
            "the master ended while its far end was held"
        );
        drop(hold);
        let (_pty, got) = reader.await.unwrap();
        assert_eq!(got.expect("the master ends once its hold is dropped"), sent);
    }
}
