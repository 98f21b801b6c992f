//! socketcand raw mode, client side: joins a socketcand server's bus (or a
//! `VirtualBus`, module `hub`) over TCP.

use crate::error::TransportError;
use crate::interface::CanInterface;
use protocols::can::CanFrame;
use protocols::candump::IfName;
use protocols::socketcand::{ClientMessage, ServerDecoder, ServerMessage, Stats};
use std::io;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::sync::Mutex;

/// How long the connect and the `hi` / `open` / `rawmode` handshake may take.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

const READ_CHUNK: usize = 16 * 1024;

/// A client of a socketcand server in raw mode.
///
/// Connect performs `< hi >`, `< open BUS >`, `< rawmode >` (each answered `< ok >`); then
/// frames are `< send ... >` out and `< frame ... >` in. Raw mode carries data frames only:
/// sending a remote or error frame is [`TransportError::Unsupported`]. `< error ... >` messages
/// in raw mode are counted ([`SocketcandBus::server_errors`]), not returned. A closed or failed
/// connection is [`TransportError::Disconnected`].
#[derive(Debug)]
pub struct SocketcandBus {
    peer: String,
    local: Option<std::net::SocketAddr>,
    /// The read half, its decoder and a read buffer kept between receives (a receive neither
    /// allocates nor clears a buffer).
    reader: Mutex<(OwnedReadHalf, ServerDecoder, Vec<u8>)>,
    /// The write half and a buffer kept between sends, so a send allocates nothing.
    writer: Mutex<(OwnedWriteHalf, Vec<u8>)>,
    server_errors: AtomicU64,
}

/// Reads the next message. With `strict` (during the handshake), anything the decoder had to
/// drop means the peer is no socketcand server.
async fn next_message(
    r: &mut OwnedReadHalf,
    d: &mut ServerDecoder,
    buf: &mut [u8],
    peer: &str,
    strict: bool,
) -> Result<ServerMessage, TransportError> {
    loop {
        let m = d.next_message();
        let st = d.stats();
        if strict && st.unknown + st.malformed + st.overlong + st.noise_bytes > 0 {
            return Err(TransportError::Handshake {
                addr: peer.to_owned(),
                reason: "the server sent something that is not socketcand".into(),
            });
        }
        if let Some(m) = m {
            return Ok(m);
        }
        match r.read(buf).await {
            Ok(0) => return Err(disconnected(peer, None)),
            Ok(n) => d.push(&buf[..n]),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(disconnected(peer, Some(e))),
        }
    }
}

fn disconnected(peer: &str, source: Option<io::Error>) -> TransportError {
    TransportError::Disconnected {
        peer: peer.to_owned(),
        source,
    }
}

impl SocketcandBus {
    /// Connects to `server` (`HOST:PORT`) and opens `bus` in raw mode.
    pub async fn connect(server: &str, bus: &str) -> Result<Self, TransportError> {
        let bus_name = IfName::new(bus.as_bytes()).map_err(|_| TransportError::BadAddress {
            address: bus.to_owned(),
            reason: "not an interface name (1-15 printable bytes)".into(),
        })?;
        match tokio::time::timeout(HANDSHAKE_TIMEOUT, Self::handshake(server, bus_name)).await {
            Ok(r) => r,
            Err(_) => Err(TransportError::Timeout {
                what: format!("the socketcand handshake with {server}"),
            }),
        }
    }

    async fn handshake(server: &str, bus: IfName) -> Result<Self, TransportError> {
        let stream =
            TcpStream::connect(server)
                .await
                .map_err(|source| TransportError::Connect {
                    addr: server.to_owned(),
                    source,
                })?;
        stream
            .set_nodelay(true)
            .map_err(|e| TransportError::io("setting TCP_NODELAY", e))?;
        let local = stream.local_addr().ok();
        let (mut r, mut w) = stream.into_split();
        let mut d = ServerDecoder::new();
        let mut buf = vec![0u8; READ_CHUNK];
        let fail = |reason: String| TransportError::Handshake {
            addr: server.to_owned(),
            reason,
        };
        let expect = |got: ServerMessage, want: ServerMessage, step: &str| {
            if got == want {
                Ok(())
            } else if let ServerMessage::Error(text) = got {
                Err(fail(format!("{step}: server said error {text:?}")))
            } else {
                Err(fail(format!("{step}: expected {want:?}, got {got:?}")))
            }
        };
        expect(
            next_message(&mut r, &mut d, &mut buf, server, true).await?,
            ServerMessage::Hi,
            "greeting",
        )?;
        for (msg, step) in [
            (ClientMessage::Open(bus), format!("open {}", bus.as_str())),
            (ClientMessage::RawMode, "rawmode".to_owned()),
        ] {
            let mut out = Vec::new();
            // Open and RawMode always encode.
            let _ = msg.emit(&mut out);
            w.write_all(&out)
                .await
                .map_err(|e| disconnected(server, Some(e)))?;
            expect(
                next_message(&mut r, &mut d, &mut buf, server, true).await?,
                ServerMessage::Ok,
                &step,
            )?;
        }
        Ok(SocketcandBus {
            peer: server.to_owned(),
            local,
            reader: Mutex::new((r, d, buf)),
            writer: Mutex::new((w, Vec::with_capacity(1024))),
            server_errors: AtomicU64::new(0),
        })
    }

    /// This end's address of the connection (how the server names this member).
    pub fn local_addr(&self) -> Option<std::net::SocketAddr> {
        self.local
    }

    /// `< error ... >` messages received in raw mode.
    pub fn server_errors(&self) -> u64 {
        self.server_errors.load(Ordering::Relaxed)
    }

    /// Wakes the receiver only once `bytes` have arrived (`SO_RCVLOWAT`), or the connection
    /// has ended: for a member that logs the bus and need not see each frame as it comes (a
    /// lockstep bench's, which dates frames by the Sync before them), one wake-up per batch of
    /// frames instead of one per write of the hub. Frames are still received in order and none
    /// is held back past the end of the connection; a receive returns what has arrived.
    pub async fn set_recv_low_water(&self, bytes: usize) -> Result<(), TransportError> {
        use std::os::fd::AsRawFd;
        let guard = self.reader.lock().await;
        let fd = guard.0.as_ref().as_raw_fd();
        let value = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
        // SAFETY: setsockopt reads `size_of::<c_int>()` bytes from a live local c_int, on a
        // socket this value owns (the guard keeps the read half, and with it the fd, alive).
        let r = unsafe {
            libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                libc::SO_RCVLOWAT,
                (&raw const value).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if r == 0 {
            Ok(())
        } else {
            Err(TransportError::io(
                "setting SO_RCVLOWAT",
                io::Error::last_os_error(),
            ))
        }
    }

    /// What the decoder delivered and dropped.
    pub async fn decoder_stats(&self) -> Stats {
        *self.reader.lock().await.1.stats()
    }

    /// Leaves the bus in order, at most `timeout`: shuts this end for writing, so the server
    /// reads every frame sent to that end and closes, then reads (and drops) what the server
    /// still sends until it has. `true` when the server closed in time. A member that only
    /// sends needs this: one that exits with frames it never read resets the connection, and a
    /// reset discards what it sent that has not yet crossed to the server.
    pub async fn close(&self, timeout: Duration) -> bool {
        let ended = async {
            if self.writer.lock().await.0.shutdown().await.is_err() {
                return;
            }
            let mut guard = self.reader.lock().await;
            let (r, _, buf) = &mut *guard;
            while let Ok(n) = r.read(buf).await
                && n > 0
            {}
        };
        tokio::time::timeout(timeout, ended).await.is_ok()
    }

    /// Sends several frames in one write (fewer system calls than one [`send`](CanInterface::send)
    /// each).
    pub async fn send_batch(&self, frames: &[CanFrame]) -> Result<(), TransportError> {
        let mut guard = self.writer.lock().await;
        let (w, out) = &mut *guard;
        out.clear();
        for f in frames {
            ClientMessage::Send(*f)
                .emit(out)
                .map_err(|_| TransportError::Unsupported {
                    backend: "socketcand raw mode",
                    what: "remote or error frames",
                })?;
        }
        w.write_all(out)
            .await
            .map_err(|e| disconnected(&self.peer, Some(e)))
    }
}

impl CanInterface for SocketcandBus {
    async fn send(&self, frame: &CanFrame) -> Result<(), TransportError> {
        self.send_batch(std::slice::from_ref(frame)).await
    }

    async fn recv(&self) -> Result<CanFrame, TransportError> {
        let mut guard = self.reader.lock().await;
        let (r, d, buf) = &mut *guard;
        loop {
            match next_message(r, d, buf, &self.peer, false).await? {
                ServerMessage::Frame { frame, .. } => return Ok(frame),
                ServerMessage::Error(_) => {
                    self.server_errors.fetch_add(1, Ordering::Relaxed);
                }
                _ => {}
            }
        }
    }
}
