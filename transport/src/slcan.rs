//! slcan (LAWICEL) over a byte stream: the host side ([`SlcanBus`], what talks to a CANable)
//! and the adapter side ([`SlcanAdapter`], an emulated CANable, e.g. on a
//! [`Pty`](crate::serial::Pty) master).

use crate::address::SerialAddress;
use crate::error::TransportError;
use crate::interface::CanInterface;
use crate::serial::{SerialStream, open_serial};
use protocols::can::CanFrame;
use protocols::slcan::{Bitrate, Command, CommandDecoder, Response, ResponseDecoder, Stats};
use std::io;
use std::sync::Mutex as StdMutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadHalf, WriteHalf};
use tokio::sync::Mutex;

const READ_CHUNK: usize = 4096;

/// Why a read or write on the port failed, as the error callers act on: any error or end of
/// file on a serial port means the port is gone.
fn lost(path: &str, source: Option<io::Error>) -> TransportError {
    TransportError::PortLost {
        path: path.to_owned(),
        source,
    }
}

/// The host side of slcan: this program drives an slcan adapter (CANable, LAWICEL CAN232/
/// CANUSB, or an emulation on a pty).
///
/// On open it sends `C` (close, in case the adapter was left open), `Sn` (the bit rate) and
/// `O` (open). Frames then go out as `t`/`T`/`r`/`R` lines; the adapter's replies (CR, `z`/`Z`)
/// are skipped, BEL replies are counted ([`SlcanBus::adapter_errors`]; a BEL for the initial `C`
/// of an adapter that was closed is normal on LAWICEL devices).
///
/// End of file or an I/O error on the port is [`TransportError::PortLost`].
#[derive(Debug)]
pub struct SlcanBus<IO = SerialStream> {
    name: String,
    reader: Mutex<(ReadHalf<IO>, ResponseDecoder)>,
    writer: Mutex<WriteHalf<IO>>,
    adapter_errors: AtomicU64,
}

impl SlcanBus<SerialStream> {
    /// Opens the serial port and the adapter's channel at `bitrate`.
    pub async fn open(port: &SerialAddress, bitrate: Bitrate) -> Result<Self, TransportError> {
        let stream = open_serial(port)?;
        SlcanBus::start(stream, &port.path, bitrate).await
    }
}

impl<IO: AsyncRead + AsyncWrite + Send + 'static> SlcanBus<IO> {
    /// Runs the host side over any byte stream; `name` is what errors call it.
    pub async fn start(io: IO, name: &str, bitrate: Bitrate) -> Result<Self, TransportError> {
        let (r, mut w) = tokio::io::split(io);
        let mut init = Vec::new();
        for c in [Command::Close, Command::SetBitrate(bitrate), Command::Open] {
            c.emit(&mut init);
        }
        w.write_all(&init).await.map_err(|e| lost(name, Some(e)))?;
        w.flush().await.map_err(|e| lost(name, Some(e)))?;
        Ok(SlcanBus {
            name: name.to_owned(),
            reader: Mutex::new((r, ResponseDecoder::new())),
            writer: Mutex::new(w),
            adapter_errors: AtomicU64::new(0),
        })
    }

    /// BEL (error) replies received from the adapter.
    pub fn adapter_errors(&self) -> u64 {
        self.adapter_errors.load(Ordering::Relaxed)
    }

    /// What the decoder delivered and dropped (malformed lines from the adapter).
    pub async fn decoder_stats(&self) -> Stats {
        *self.reader.lock().await.1.stats()
    }
}

impl<IO: AsyncRead + AsyncWrite + Send + 'static> CanInterface for SlcanBus<IO> {
    async fn send(&self, frame: &CanFrame) -> Result<(), TransportError> {
        let mut line = Vec::with_capacity(protocols::slcan::MAX_ENCODED_LEN);
        Command::Transmit(*frame).emit(&mut line);
        let mut w = self.writer.lock().await;
        w.write_all(&line)
            .await
            .map_err(|e| lost(&self.name, Some(e)))
    }

    async fn recv(&self) -> Result<CanFrame, TransportError> {
        let mut guard = self.reader.lock().await;
        let (r, decoder) = &mut *guard;
        let mut buf = [0u8; READ_CHUNK];
        loop {
            while let Some(resp) = decoder.next_response() {
                match resp {
                    Response::Frame { frame, .. } => return Ok(frame),
                    Response::Error => {
                        self.adapter_errors.fetch_add(1, Ordering::Relaxed);
                    }
                    _ => {}
                }
            }
            match r.read(&mut buf).await {
                Ok(0) => return Err(lost(&self.name, None)),
                Ok(n) => decoder.push(&buf[..n]),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(lost(&self.name, Some(e))),
            }
        }
    }
}

/// The channel state of an emulated adapter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AdapterState {
    /// `O` or `L` received and no `C` since.
    pub open: bool,
    /// Opened with `L`: frames from the host are refused.
    pub listen_only: bool,
    /// The last `Sn`, if any.
    pub bitrate: Option<Bitrate>,
    /// `Z1`: frames to the host carry a millisecond timestamp.
    pub timestamps: bool,
}

/// What an emulated adapter counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AdapterStats {
    /// Frames the host transmitted onto the bus.
    pub from_host: u64,
    /// Frames passed to the host.
    pub to_host: u64,
    /// Frames not passed to the host because its channel was closed.
    pub dropped_closed: u64,
    /// Commands answered with BEL (e.g. a frame while closed, `S` while open).
    pub refused: u64,
}

/// The adapter side of slcan over any byte stream: an emulated CANable.
///
/// [`recv`](CanInterface::recv) reads the host's commands, answers them like an adapter does
/// (CR for success, BEL for refusal, `V`/`N`/`F` replies, `z`/`Z` after a transmitted frame)
/// and returns the frames the host transmits; [`send`](CanInterface::send) passes a frame from
/// the bus to the host, if its channel is open (otherwise it is dropped and counted, as on a
/// real adapter). Commands are only answered while someone awaits `recv`, so keep a task on it
/// (as the crate's `bridge` does). Unlike the host side, `recv` here is not cancel-safe: a
/// cancelled call may lose a reply.
///
/// Behaviour where LAWICEL and CANable differ: a repeated `O` is accepted (CANable), `S` while
/// open is refused (both).
#[derive(Debug)]
pub struct SlcanAdapter<IO> {
    name: String,
    reader: Mutex<(ReadHalf<IO>, CommandDecoder)>,
    writer: Mutex<WriteHalf<IO>>,
    state: StdMutex<AdapterState>,
    stats: StdMutex<AdapterStats>,
    started: Instant,
}

impl<IO: AsyncRead + AsyncWrite + Send + 'static> SlcanAdapter<IO> {
    /// An adapter, channel closed, over `io`; `name` is what errors call it.
    pub fn new(io: IO, name: &str) -> Self {
        let (r, w) = tokio::io::split(io);
        SlcanAdapter {
            name: name.to_owned(),
            reader: Mutex::new((r, CommandDecoder::new())),
            writer: Mutex::new(w),
            state: StdMutex::new(AdapterState {
                open: false,
                listen_only: false,
                bitrate: None,
                timestamps: false,
            }),
            stats: StdMutex::new(AdapterStats::default()),
            started: Instant::now(),
        }
    }

    /// The channel state.
    pub fn state(&self) -> AdapterState {
        *self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// What was counted so far.
    pub fn stats(&self) -> AdapterStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn count(&self, f: impl FnOnce(&mut AdapterStats)) {
        f(&mut self.stats.lock().unwrap_or_else(|p| p.into_inner()));
    }

    async fn reply(&self, r: Response) -> Result<(), TransportError> {
        let mut out = Vec::with_capacity(8);
        r.emit(&mut out);
        self.writer
            .lock()
            .await
            .write_all(&out)
            .await
            .map_err(|e| lost(&self.name, Some(e)))
    }

    /// Applies one command; returns the frame to hand to the bus, if it was a transmission.
    fn apply(&self, c: Command) -> (Response, Option<CanFrame>) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let ok = |b: bool| if b { Response::Ok } else { Response::Error };
        match c {
            Command::Open | Command::ListenOnly => {
                st.open = true;
                st.listen_only = c == Command::ListenOnly;
                (Response::Ok, None)
            }
            Command::Close => {
                st.open = false;
                (Response::Ok, None)
            }
            Command::SetBitrate(b) => {
                if !st.open {
                    st.bitrate = Some(b);
                }
                (ok(!st.open), None)
            }
            Command::Timestamps(on) => {
                if !st.open {
                    st.timestamps = on;
                }
                (ok(!st.open), None)
            }
            Command::Version => (
                Response::Version {
                    hardware: 0x10,
                    software: 0x10,
                },
                None,
            ),
            Command::SerialNumber => (Response::Serial(*b"RUST"), None),
            Command::StatusFlags => (
                if st.open {
                    Response::Status(0)
                } else {
                    Response::Error
                },
                None,
            ),
            Command::Empty => (Response::Ok, None),
            Command::Transmit(f) => {
                if st.open && !st.listen_only {
                    (
                        Response::Sent {
                            extended: f.id().is_extended(),
                        },
                        Some(f),
                    )
                } else {
                    (Response::Error, None)
                }
            }
        }
    }
}

impl<IO: AsyncRead + AsyncWrite + Send + 'static> CanInterface for SlcanAdapter<IO> {
    async fn send(&self, frame: &CanFrame) -> Result<(), TransportError> {
        let st = self.state();
        if !st.open {
            self.count(|s| s.dropped_closed += 1);
            return Ok(());
        }
        // LAWICEL timestamps count milliseconds and wrap at 60 000.
        let timestamp = st
            .timestamps
            .then(|| (self.started.elapsed().as_millis() % 60_000) as u16);
        self.reply(Response::Frame {
            frame: *frame,
            timestamp,
        })
        .await?;
        self.count(|s| s.to_host += 1);
        Ok(())
    }

    async fn recv(&self) -> Result<CanFrame, TransportError> {
        let mut guard = self.reader.lock().await;
        let (r, decoder) = &mut *guard;
        let mut buf = [0u8; READ_CHUNK];
        loop {
            while let Some(c) = decoder.next_command() {
                let (reply, frame) = self.apply(c);
                if reply == Response::Error {
                    self.count(|s| s.refused += 1);
                }
                self.reply(reply).await?;
                if let Some(f) = frame {
                    self.count(|s| s.from_host += 1);
                    return Ok(f);
                }
            }
            match r.read(&mut buf).await {
                Ok(0) => return Err(lost(&self.name, None)),
                Ok(n) => decoder.push(&buf[..n]),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(lost(&self.name, Some(e))),
            }
        }
    }
}
