//! The tokio process around the sans-IO [`Board`]: `bench controller`.
//!
//! One task per link feeds one channel into the loop that owns the board; the loop sleeps until
//! the board's next deadline, and hands what the board sends to a writer task per link, so a
//! slow or lost link never stalls the others.
//!
//! * CAN: [`transport::Reconnecting`] (reopens a lost link with backoff, forever).
//! * Serial (NMEA in, MAVLink both ways): opened with [`transport::serial::open_serial`] and
//!   reopened with the same backoff when the port fails, ends (a pty's far end gone, a USB
//!   adapter pulled) or cannot be opened yet. Bytes sent while the port is down are dropped,
//!   counted.
//! * Shutdown: when `shutdown` resolves (the binary passes SIGINT/SIGTERM) or the plant's
//!   heartbeat says it is stopping. The board then sends its last heartbeats, the writers
//!   flush, and the counters are returned.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use protocols::can::CanFrame;
use protocols::mavlink::SigningKey;
use protocols::time::SimTime;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio::time::Instant;
use transport::{Backoff, CanAddress, CanInterface, Reconnecting, SerialAddress};

use super::core::{Board, BoardEvent, BoardStats};
use super::link_faults::{SerialFaultCounts, SerialFaults};

/// Where the board's links are.
#[derive(Debug, Clone)]
pub struct Links {
    /// The CAN bus.
    pub can: CanAddress,
    /// The backup sensors' serial line, if any.
    pub nmea: Option<SerialAddress>,
    /// The telemetry radio's serial line, if any.
    pub mavlink: Option<SerialAddress>,
    /// Delays between attempts to reopen a lost link.
    pub backoff: Backoff,
    /// The scenario's faults on the telemetry line, applied both ways.
    pub mavlink_faults: Option<SerialFaults>,
}

/// Counters of the driver itself.
#[derive(Debug, Clone, Default)]
pub struct DriverStats {
    /// The board's counters.
    pub board: BoardStats,
    /// Times the CAN link was opened.
    pub can_opens: u64,
    /// CAN receive or send errors that were not a lost link (skipped).
    pub can_errors: u64,
    /// Times each serial port was opened: (NMEA, MAVLink).
    pub serial_opens: (u64, u64),
    /// Serial read or write failures that made the driver reopen a port.
    pub serial_losses: u64,
    /// Frames or byte chunks dropped because a writer was behind or its link down.
    pub dropped_out: u64,
    /// Bytes the scenario's telemetry-line faults lost and corrupted.
    pub mavlink_faults: SerialFaultCounts,
}

impl std::fmt::Display for DriverStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}", self.board)?;
        write!(
            f,
            "links: can opened {} times ({} errors skipped); nmea opened {}, mavlink opened {} ({} serial losses); {} outgoing dropped",
            self.can_opens,
            self.can_errors,
            self.serial_opens.0,
            self.serial_opens.1,
            self.serial_losses,
            self.dropped_out
        )?;
        let m = self.mavlink_faults;
        if m != SerialFaultCounts::default() {
            write!(
                f,
                "\nmavlink link faults: {} bytes lost, {} corrupted",
                m.lost, m.corrupted
            )?;
        }
        Ok(())
    }
}

/// Reads a MAVLink 2 signing key: 32 raw bytes, or 64 hexadecimal digits (whitespace around
/// them ignored).
pub fn read_signing_key(bytes: &[u8]) -> Result<SigningKey, String> {
    if let Ok(raw) = <[u8; 32]>::try_from(bytes)
        && !raw.iter().all(|b| b.is_ascii_hexdigit())
    {
        return Ok(SigningKey(raw));
    }
    let text = std::str::from_utf8(bytes)
        .map_err(|_| "not 32 bytes and not hexadecimal text".to_string())?
        .trim();
    if text.len() != 64 || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "expected 32 raw bytes or 64 hexadecimal digits, got {} bytes",
            bytes.len()
        ));
    }
    let mut key = [0u8; 32];
    for (i, k) in key.iter_mut().enumerate() {
        *k = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
    }
    Ok(SigningKey(key))
}

enum Input {
    Can(CanFrame),
    Nmea(Vec<u8>),
    Mavlink(Vec<u8>),
}

#[derive(Default)]
struct Shared {
    can_errors: AtomicU64,
    nmea_opens: AtomicU64,
    mavlink_opens: AtomicU64,
    serial_losses: AtomicU64,
    dropped_out: AtomicU64,
}

/// Runs the board on its links until `shutdown` resolves or the plant stops. Controller
/// events and surface commands are printed to stderr as they happen.
pub async fn run(
    mut board: Board,
    mut links: Links,
    shutdown: impl Future<Output = ()>,
) -> DriverStats {
    let boot = Instant::now();
    let clock = move || SimTime::from_nanos(boot.elapsed().as_nanos() as u64);
    let shared = Arc::new(Shared::default());
    let mut faults = links.mavlink_faults.take().filter(|f| !f.is_empty());
    let (in_tx, mut in_rx) = mpsc::channel::<Input>(4096);

    let can = Arc::new(Reconnecting::new(links.can.clone(), links.backoff));
    let mut tasks = Vec::new();
    {
        let (can, tx, shared) = (can.clone(), in_tx.clone(), shared.clone());
        let pause = links.backoff.initial;
        tasks.push(tokio::spawn(async move {
            loop {
                match can.recv().await {
                    Ok(f) => {
                        if tx.send(Input::Can(f)).await.is_err() {
                            return;
                        }
                    }
                    Err(_) => {
                        shared.can_errors.fetch_add(1, Ordering::Relaxed);
                        tokio::time::sleep(pause).await;
                    }
                }
            }
        }));
    }
    let (can_tx, mut can_rx) = mpsc::channel::<CanFrame>(4096);
    let can_writer = {
        let (can, shared) = (can.clone(), shared.clone());
        tokio::spawn(async move {
            // What the board queued at once (a lockstep answer: status, heartbeat, NextSync,
            // ValveCommand) goes out in one write: one system call, and one wake-up of the
            // plant instead of one per frame.
            let mut batch = Vec::with_capacity(16);
            while can_rx.recv_many(&mut batch, 64).await > 0 {
                if can.send_batch(&batch).await.is_err() {
                    shared.can_errors.fetch_add(1, Ordering::Relaxed);
                }
                batch.clear();
            }
        })
    };
    if let Some(addr) = links.nmea.clone() {
        tasks.push(tokio::spawn(serial_link(
            addr,
            links.backoff,
            in_tx.clone(),
            None,
            Input::Nmea,
            shared.clone(),
            true,
        )));
    }
    let mut mav_task = None;
    let mav_tx = if let Some(addr) = links.mavlink.clone() {
        let (tx, rx) = mpsc::channel::<Vec<u8>>(256);
        mav_task = Some(tokio::spawn(serial_link(
            addr,
            links.backoff,
            in_tx.clone(),
            Some(rx),
            Input::Mavlink,
            shared.clone(),
            false,
        )));
        Some(tx)
    } else {
        None
    };
    drop(in_tx);

    tokio::pin!(shutdown);
    loop {
        let deadline = boot + Duration::from_nanos(board.poll_timeout().as_nanos());
        tokio::select! {
            biased;
            () = &mut shutdown => break,
            input = in_rx.recv() => match input {
                Some(Input::Can(f)) => board.handle_can(clock(), &f),
                Some(Input::Nmea(b)) => board.handle_nmea(clock(), &b),
                Some(Input::Mavlink(mut b)) => {
                    if let Some(f) = faults.as_mut() {
                        f.apply_incoming(board.plant_time(), &mut b);
                    }
                    board.handle_mavlink(clock(), &b)
                }
                None => break,
            },
            () = tokio::time::sleep_until(deadline) => board.handle_timeout(clock()),
        }
        flush(
            &mut board,
            &can_tx,
            mav_tx.as_ref(),
            &shared,
            faults.as_mut(),
        );
        report_events(&mut board);
        if board.plant_stopping() {
            break;
        }
    }
    board.shutdown(clock());
    flush(
        &mut board,
        &can_tx,
        mav_tx.as_ref(),
        &shared,
        faults.as_mut(),
    );
    report_events(&mut board);
    drop(can_tx);
    drop(mav_tx);
    // Let the writers send what is queued (the last heartbeats), within reason.
    let _ = tokio::time::timeout(Duration::from_secs(1), can_writer).await;
    if let Some(t) = mav_task {
        let _ = tokio::time::timeout(Duration::from_secs(1), t).await;
    }
    for t in &tasks {
        t.abort();
    }
    DriverStats {
        board: board.stats().clone(),
        can_opens: can.opens(),
        can_errors: shared.can_errors.load(Ordering::Relaxed),
        serial_opens: (
            shared.nmea_opens.load(Ordering::Relaxed),
            shared.mavlink_opens.load(Ordering::Relaxed),
        ),
        serial_losses: shared.serial_losses.load(Ordering::Relaxed),
        dropped_out: shared.dropped_out.load(Ordering::Relaxed),
        mavlink_faults: faults.map(|f| f.counts()).unwrap_or_default(),
    }
}

fn flush(
    board: &mut Board,
    can_tx: &mpsc::Sender<CanFrame>,
    mav_tx: Option<&mpsc::Sender<Vec<u8>>>,
    shared: &Shared,
    faults: Option<&mut SerialFaults>,
) {
    while let Some(f) = board.poll_can() {
        if can_tx.try_send(f).is_err() {
            shared.dropped_out.fetch_add(1, Ordering::Relaxed);
        }
    }
    let mut bytes = Vec::new();
    while let Some(f) = board.poll_mavlink() {
        bytes.extend_from_slice(f.as_bytes());
    }
    if let Some(f) = faults {
        f.apply(board.plant_time(), &mut bytes);
    }
    if let (false, Some(tx)) = (bytes.is_empty(), mav_tx)
        && tx.try_send(bytes).is_err()
    {
        shared.dropped_out.fetch_add(1, Ordering::Relaxed);
    }
}

fn report_events(board: &mut Board) {
    while let Some(e) = board.poll_event() {
        match e {
            BoardEvent::Control(_) => {}
            BoardEvent::Controller(t, ev) => {
                if !matches!(ev, crate::controller::ControllerEvent::Redesign { .. }) {
                    eprintln!("t={:.3} s: {ev:?}", t.as_secs_f64());
                }
            }
            BoardEvent::Command { command, result } => {
                eprintln!("command {command}: {result:?}");
            }
            BoardEvent::PlantStopping => eprintln!("plant stopping: shutting down"),
        }
    }
}

/// One serial port, (re)opened with backoff: what it reads goes to `tx` wrapped by `wrap`;
/// what `out` gives is written to it.
async fn serial_link(
    addr: SerialAddress,
    backoff: Backoff,
    tx: mpsc::Sender<Input>,
    mut out: Option<mpsc::Receiver<Vec<u8>>>,
    wrap: fn(Vec<u8>) -> Input,
    shared: Arc<Shared>,
    is_nmea: bool,
) {
    let mut delay = backoff.initial;
    let mut buf = vec![0u8; 4096];
    loop {
        let mut port = match transport::serial::open_serial(&addr) {
            Ok(p) => p,
            Err(_) => {
                // Not there (yet): drop what would have been written meanwhile.
                if let Some(rx) = out.as_mut() {
                    while rx.try_recv().is_ok() {
                        shared.dropped_out.fetch_add(1, Ordering::Relaxed);
                    }
                }
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(backoff.max);
                continue;
            }
        };
        delay = backoff.initial;
        let counter = if is_nmea {
            &shared.nmea_opens
        } else {
            &shared.mavlink_opens
        };
        counter.fetch_add(1, Ordering::Relaxed);
        loop {
            tokio::select! {
                r = port.read(&mut buf) => match r {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        if tx.send(wrap(buf[..n].to_vec())).await.is_err() {
                            return;
                        }
                    }
                },
                bytes = recv_or_pending(out.as_mut()) => match bytes {
                    Some(b) => {
                        if port.write_all(&b).await.is_err() {
                            shared.dropped_out.fetch_add(1, Ordering::Relaxed);
                            break;
                        }
                    }
                    // The board is done: flush and stop.
                    None => {
                        let _ = port.flush().await;
                        return;
                    }
                },
            }
        }
        shared.serial_losses.fetch_add(1, Ordering::Relaxed);
        drop(port);
        tokio::time::sleep(delay).await;
    }
}

async fn recv_or_pending(rx: Option<&mut mpsc::Receiver<Vec<u8>>>) -> Option<Vec<u8>> {
    match rx {
        Some(rx) => rx.recv().await,
        None => std::future::pending().await,
    }
}

/// `bench controller`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ControllerArgs {
    /// The scenario file (TOML): the controller, its tuning and its model of the vessel.
    #[arg(long)]
    pub scenario: std::path::PathBuf,
    /// CAN bus address: `socketcand:127.0.0.1:PORT/BUS`, `slcan:PATH@BAUD` or `socketcan:IF`.
    #[arg(long)]
    pub can: String,
    /// Serial port of the backup sensors (NMEA 0183 XDR), `PATH[@BAUD]` [default baud: 38400].
    #[arg(long)]
    pub nmea: Option<String>,
    /// Serial port of the telemetry radio (MAVLink), `PATH[@BAUD]` [default baud: 57600].
    #[arg(long)]
    pub mavlink: Option<String>,
    /// Lockstep: one valve command per Sync frame, readings stamped with the Sync's time.
    #[arg(long, conflicts_with = "realtime")]
    pub lockstep: bool,
    /// Real time (the default): readings stamped on receipt, ticks on the board's clock.
    #[arg(long)]
    pub realtime: bool,
    /// Sign outgoing MAVLink 2 frames with the key in this file (32 raw bytes or 64 hex digits).
    #[arg(long)]
    pub signing_key: Option<std::path::PathBuf>,
    /// MAVLink system id of the board.
    #[arg(long, default_value_t = 1)]
    pub sysid: u8,
}

fn serial_address(s: &str, default_baud: u32) -> anyhow::Result<SerialAddress> {
    let with_baud = if s.contains('@') {
        s.to_string()
    } else {
        format!("{s}@{default_baud}")
    };
    with_baud
        .parse()
        .map_err(|e| anyhow::anyhow!("serial port {s:?}: {e}"))
}

/// Runs `bench controller` to its end: `Ok(true)` after a clean shutdown.
pub fn main(args: ControllerArgs) -> anyhow::Result<bool> {
    use anyhow::Context;
    let file = crate::scenario::load(&args.scenario)?;
    let timing = if args.lockstep {
        super::Timing::Lockstep
    } else {
        super::Timing::Realtime
    };
    let can: CanAddress = args
        .can
        .parse()
        .map_err(|e| anyhow::anyhow!("--can {:?}: {e}", args.can))?;
    let links = Links {
        can,
        nmea: args
            .nmea
            .as_deref()
            .map(|s| serial_address(s, super::nmea::BAUD))
            .transpose()
            .context("--nmea")?,
        mavlink: args
            .mavlink
            .as_deref()
            .map(|s| serial_address(s, super::telemetry::BAUD))
            .transpose()
            .context("--mavlink")?,
        backoff: Backoff::default(),
        mavlink_faults: Some(SerialFaults::new(
            &file.fault_schedule()?,
            plant_sim::faults::Link::Mavlink,
            file.scenario.seed,
        )),
    };
    let mut cfg = super::BoardConfig::from_scenario(&file, timing);
    // The plant decides whether it steps to the next instant or per step; the answer costs
    // one frame either way.
    cfg.next_sync = timing == super::Timing::Lockstep;
    cfg.mavlink.sysid = args.sysid;
    cfg.mavlink.unix_boot_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64);
    if let Some(path) = &args.signing_key {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let key = read_signing_key(&bytes)
            .map_err(|e| anyhow::anyhow!("--signing-key {}: {e}", path.display()))?;
        cfg.mavlink.signing = Some((key, 0));
    }
    let board = Board::new(cfg, crate::sim::make_controller(&file));
    // One thread: the lockstep round trip is a chain of wake-ups, cheaper without hops between
    // worker threads.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    // The board's loop runs as a task, not as the `block_on` future: its CAN reader then wakes
    // it with a push onto the run queue, where waking the `block_on` future makes the
    // scheduler poll its I/O driver once more (an epoll_wait with no timeout) before it runs,
    // on every Sync.
    let stats = rt.block_on(async move {
        tokio::spawn(async move {
            let shutdown = async {
                let mut term =
                    tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = async {
                        match term.as_mut() {
                            Some(t) => { t.recv().await; }
                            None => std::future::pending::<()>().await,
                        }
                    } => {}
                }
            };
            eprintln!(
                "bench controller: {} ({:?}) on {}",
                file.scenario.name, timing, args.can
            );
            run(board, links, shutdown).await
        })
        .await
    });
    let stats = stats.context("the board's loop panicked")?;
    eprintln!("{stats}");
    Ok(true)
}
