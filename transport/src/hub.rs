//! A virtual CAN bus for machines without `vcan`: a hub on loopback TCP speaking socketcand raw
//! mode.
//!
//! Every program that joins — plant, controller, gateway, python-can's `socketcand` interface,
//! SavvyCAN's socketcand connection, our [`SocketcandBus`](crate::socketcand::SocketcandBus) —
//! connects to the hub and opens a bus by name. The hub gives each frame a receive timestamp and passes it
//! to every other member of that bus (not back to the sender, unless loopback is on), like
//! `vcan`:
//!
//! * Order: frames are broadcast one at a time under one lock, so every member sees every
//!   sender's frames in the order they were sent, and all members see the same interleaving.
//!   In-process members are served first, then TCP members newest first (so a host's logging
//!   member, joined before the programs, comes last).
//! * Back-pressure: each member has a bounded queue ([`VirtualBusConfig::queue_depth`]). A
//!   member that does not keep up loses the frames that find its queue full — counted in
//!   [`MemberStats::dropped`] and [`HubStats::dropped`] — and never slows the bus or the other
//!   members.
//! * Frames: socketcand raw mode carries classic data frames. In-process members
//!   ([`VirtualBus::join`]) may also send remote and error frames; those reach other in-process
//!   members only and are counted as [`HubStats::unsupported`] for TCP members.
//!
//! Protocol, as socketcand: the hub sends `< hi >`; the client sends `< open BUS >` (answered
//! `< ok >`, or `< error ... >` for a bus the hub does not serve) and `< rawmode >` (`< ok >`);
//! then `< send ID LEN B0 .. >` from the client, `< frame ID SECS.USECS DATA >` to it, and
//! `< echo >` is echoed. The `< ok >` for `rawmode` is written before the member can receive any
//! frame, but a client that reads the `ok` and a first frame in one `recv` and compares the
//! text exactly (python-can does) can still fail if another member sends in that instant: join
//! every member before traffic starts.

use crate::error::TransportError;
use crate::interface::CanInterface;
use protocols::can::CanFrame;
use protocols::socketcand::{ClientDecoder, ClientMessage, ServerMessage, Timestamp};
use std::collections::HashMap;
use std::io;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex as StdMutex};
use std::time::{SystemTime, UNIX_EPOCH};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::task::JoinSet;

/// The peer name of an in-process member.
const LOCAL_PEER: &str = "local";

/// Default per-member queue, in frames.
pub const DEFAULT_QUEUE_DEPTH: usize = 4096;

/// Largest batch of queued frames one member's writer puts into a single TCP write.
const WRITE_BATCH_BYTES: usize = 32 * 1024;

/// How a hub is set up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VirtualBusConfig {
    /// Bus names the hub serves; empty serves any name (each name is its own bus).
    pub buses: Vec<String>,
    /// Frames queued per member before that member starts to drop.
    pub queue_depth: usize,
    /// Whether TCP members also get their own frames back (like `CAN_RAW_RECV_OWN_MSGS`).
    pub loopback: bool,
}

impl Default for VirtualBusConfig {
    fn default() -> Self {
        VirtualBusConfig {
            buses: Vec::new(),
            queue_depth: DEFAULT_QUEUE_DEPTH,
            loopback: false,
        }
    }
}

/// What a hub has done, all buses together.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HubStats {
    /// Members joined now.
    pub members: usize,
    /// Frames members sent onto a bus.
    pub frames: u64,
    /// Frames queued to a member (one frame to two members counts two).
    pub delivered: u64,
    /// Frames a member lost because its queue was full.
    pub dropped: u64,
    /// Remote or error frames that could not be written to a TCP member.
    pub unsupported: u64,
    /// Tokens from clients that did not parse, or came at the wrong time.
    pub rejected: u64,
}

/// One member's counts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MemberStats {
    /// The TCP peer address, or `local` for an in-process member.
    pub peer: String,
    /// The bus it joined.
    pub bus: String,
    /// Frames it sent.
    pub sent: u64,
    /// Frames queued to it.
    pub delivered: u64,
    /// Frames it lost because its queue was full.
    pub dropped: u64,
}

#[derive(Debug, Default)]
struct Counters {
    sent: AtomicU64,
    delivered: AtomicU64,
    dropped: AtomicU64,
    /// Frames queued to a TCP member and not yet written to its socket.
    unwritten: AtomicU64,
}

#[derive(Debug, Clone, Copy)]
enum Delivery {
    Frame(CanFrame, Timestamp),
    Echo,
}

#[derive(Debug)]
struct Slot {
    id: u64,
    peer: String,
    tx: mpsc::Sender<Delivery>,
    loopback: bool,
    counters: Arc<Counters>,
}

#[derive(Debug)]
struct Shared {
    config: VirtualBusConfig,
    buses: StdMutex<HashMap<String, Vec<Slot>>>,
    next_id: AtomicU64,
    frames: AtomicU64,
    delivered: AtomicU64,
    dropped: AtomicU64,
    unsupported: AtomicU64,
    rejected: AtomicU64,
    /// TCP connections whose session has not ended.
    open_sessions: std::sync::atomic::AtomicUsize,
}

fn now() -> Timestamp {
    let d = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    Timestamp {
        secs: d.as_secs(),
        usecs: d.subsec_micros(),
    }
}

impl Shared {
    fn serves(&self, bus: &str) -> bool {
        self.config.buses.is_empty() || self.config.buses.iter().any(|b| b == bus)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Vec<Slot>>> {
        self.buses.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn new_id(&self) -> u64 {
        self.next_id.fetch_add(1, Ordering::Relaxed)
    }

    fn join(
        &self,
        bus: &str,
        id: u64,
        peer: String,
        loopback: bool,
        counters: Arc<Counters>,
    ) -> mpsc::Receiver<Delivery> {
        let (tx, rx) = mpsc::channel(self.config.queue_depth.max(1));
        self.lock().entry(bus.to_owned()).or_default().push(Slot {
            id,
            peer,
            tx,
            loopback,
            counters,
        });
        rx
    }

    fn leave(&self, bus: &str, id: u64) {
        let mut buses = self.lock();
        if let Some(slots) = buses.get_mut(bus) {
            slots.retain(|s| s.id != id);
            if slots.is_empty() {
                buses.remove(bus);
            }
        }
    }

    fn broadcast(&self, bus: &str, from: u64, frame: CanFrame) {
        self.broadcast_batch(bus, from, std::slice::from_ref(&frame));
    }

    fn broadcast_batch(&self, bus: &str, from: u64, frames: &[CanFrame]) {
        self.frames
            .fetch_add(frames.len() as u64, Ordering::Relaxed);
        let buses = self.lock();
        // Stamped under the lock, so timestamps rise in the order members receive frames.
        let ts = now();
        let Some(slots) = buses.get(bus) else { return };
        for &frame in frames {
            Self::deliver(slots, from, frame, ts, self);
        }
    }

    fn deliver(slots: &[Slot], from: u64, frame: CanFrame, ts: Timestamp, shared: &Shared) {
        // In-process members first (a queue push), then TCP members newest first: their writers
        // are woken, and on one thread run, in this order. A host joins its logging member
        // before the programs on the bus, so the programs' frames go out before the log's.
        // Every member still sees the same order of frames.
        let local = slots.iter().filter(|s| s.peer == LOCAL_PEER);
        let tcp = slots.iter().rev().filter(|s| s.peer != LOCAL_PEER);
        for s in local.chain(tcp) {
            if s.id == from && !s.loopback {
                continue;
            }
            match s.tx.try_send(Delivery::Frame(frame, ts)) {
                Ok(()) => {
                    s.counters.unwritten.fetch_add(1, Ordering::Relaxed);
                    s.counters.delivered.fetch_add(1, Ordering::Relaxed);
                    shared.delivered.fetch_add(1, Ordering::Relaxed);
                }
                Err(mpsc::error::TrySendError::Full(_)) => {
                    s.counters.dropped.fetch_add(1, Ordering::Relaxed);
                    shared.dropped.fetch_add(1, Ordering::Relaxed);
                }
                // A member on its way out; its session removes the slot.
                Err(mpsc::error::TrySendError::Closed(_)) => {}
            }
        }
    }
}

/// Removes a member's slot when its session ends, however it ends (also on abort).
#[derive(Debug)]
struct Membership {
    shared: Arc<Shared>,
    bus: String,
    id: u64,
}

impl Drop for Membership {
    fn drop(&mut self) {
        self.shared.leave(&self.bus, self.id);
    }
}

/// A running hub. Dropping it (or [`shutdown`](VirtualBus::shutdown)) closes the listener and
/// every member's connection; in-process members then get
/// [`TransportError::Disconnected`].
#[derive(Debug)]
pub struct VirtualBus {
    addr: SocketAddr,
    shared: Arc<Shared>,
    accept: tokio::task::JoinHandle<()>,
    /// Tells the accept loop to stop taking connections and wait for its sessions.
    closing: tokio::sync::watch::Sender<bool>,
}

/// How [`VirtualBus::close`] went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CloseReport {
    /// The hub's counts when it closed.
    pub stats: HubStats,
    /// Each member's counts when it closed.
    pub members: Vec<MemberStats>,
    /// TCP members that had not read to the end of their connection and closed it when the
    /// timeout passed (0: every member has everything the bus delivered to it).
    pub unclosed: usize,
}

impl VirtualBus {
    /// Starts a hub serving any bus name on `listen` (`127.0.0.1:0` picks a free port; see
    /// [`addr`](VirtualBus::addr)). Needs a tokio runtime.
    pub async fn start(listen: &str) -> Result<VirtualBus, TransportError> {
        Self::start_with(listen, VirtualBusConfig::default()).await
    }

    /// Starts a hub with `config`.
    pub async fn start_with(
        listen: &str,
        config: VirtualBusConfig,
    ) -> Result<VirtualBus, TransportError> {
        let listener = TcpListener::bind(listen)
            .await
            .map_err(|e| TransportError::io(format!("listening on {listen}"), e))?;
        let addr = listener
            .local_addr()
            .map_err(|e| TransportError::io("reading the listening address", e))?;
        let shared = Arc::new(Shared {
            config,
            buses: StdMutex::new(HashMap::new()),
            next_id: AtomicU64::new(1),
            frames: AtomicU64::new(0),
            delivered: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            unsupported: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            open_sessions: std::sync::atomic::AtomicUsize::new(0),
        });
        let (closing, closed) = tokio::sync::watch::channel(false);
        let accept = tokio::spawn(accept_loop(listener, shared.clone(), closed));
        Ok(VirtualBus {
            addr,
            shared,
            accept,
            closing,
        })
    }

    /// The address the hub listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The [`CanAddress`](crate::address::CanAddress) string of `bus` on this hub:
    /// `socketcand:HOST:PORT/BUS`.
    pub fn address(&self, bus: &str) -> String {
        format!("socketcand:{}/{bus}", self.addr)
    }

    /// An in-process member of `bus` (no TCP); with `loopback` it also receives its own frames.
    pub fn join(&self, bus: &str, loopback: bool) -> Result<LocalMember, TransportError> {
        if !self.shared.serves(bus) {
            return Err(TransportError::BadAddress {
                address: bus.to_owned(),
                reason: "this hub does not serve that bus".into(),
            });
        }
        let id = self.shared.new_id();
        let counters = Arc::new(Counters::default());
        let rx = self
            .shared
            .join(bus, id, LOCAL_PEER.into(), loopback, counters.clone());
        Ok(LocalMember {
            membership: Membership {
                shared: self.shared.clone(),
                bus: bus.to_owned(),
                id,
            },
            rx: tokio::sync::Mutex::new(rx),
            counters,
        })
    }

    /// Counts over all buses.
    pub fn stats(&self) -> HubStats {
        let members = self.shared.lock().values().map(Vec::len).sum();
        self.stats_unlocked(members)
    }

    fn stats_unlocked(&self, members: usize) -> HubStats {
        let s = &self.shared;
        HubStats {
            members,
            frames: s.frames.load(Ordering::Relaxed),
            delivered: s.delivered.load(Ordering::Relaxed),
            dropped: s.dropped.load(Ordering::Relaxed),
            unsupported: s.unsupported.load(Ordering::Relaxed),
            rejected: s.rejected.load(Ordering::Relaxed),
        }
    }

    /// Each member's counts.
    pub fn member_stats(&self) -> Vec<MemberStats> {
        member_stats_of(&self.shared.lock())
    }

    /// Waits until every frame queued to a TCP member has been written to its socket, at most
    /// `timeout`; `false` when some were still unwritten. A process that hosts the bus calls
    /// this before it ends, so its last frames reach the members.
    pub async fn flush(&self, timeout: std::time::Duration) -> bool {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let unwritten: u64 = self
                .shared
                .lock()
                .values()
                .flatten()
                .filter(|s| s.peer != LOCAL_PEER)
                .map(|s| s.counters.unwritten.load(Ordering::Relaxed))
                .sum();
            if unwritten == 0 {
                return true;
            }
            if tokio::time::Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(std::time::Duration::from_millis(1)).await;
        }
    }

    /// Ends the bus in order, at most `timeout`: no frame is taken after this call, every
    /// frame already queued to a TCP member is written to it, then its connection is closed
    /// for writing, and the hub waits until the member has read to that end and closed its
    /// side too. In-process members get what is queued, then
    /// [`TransportError::Disconnected`]. So when this returns with
    /// [`CloseReport::unclosed`] 0, every member has read everything the bus delivered to it
    /// — what a host waits for before it tells the others that the run is over.
    pub async fn close(mut self, timeout: std::time::Duration) -> CloseReport {
        let (stats, members) = {
            // Under the bus lock: no frame is delivered between these counts and the end.
            let mut buses = self.shared.lock();
            let members = member_stats_of(&buses);
            buses.clear();
            (self.stats_unlocked(members.len()), members)
        };
        let _ = self.closing.send(true);
        let _ = tokio::time::timeout(timeout, &mut self.accept).await;
        CloseReport {
            stats,
            members,
            unclosed: self.shared.open_sessions.load(Ordering::Relaxed),
        }
    }

    /// Stops the hub and disconnects every member.
    pub fn shutdown(self) {}
}

impl Drop for VirtualBus {
    fn drop(&mut self) {
        self.accept.abort();
        // Closing every queue ends the in-process members' `recv`.
        self.shared.lock().clear();
    }
}

fn member_stats_of(buses: &HashMap<String, Vec<Slot>>) -> Vec<MemberStats> {
    let mut out: Vec<MemberStats> = buses
        .iter()
        .flat_map(|(bus, slots)| {
            slots.iter().map(move |s| MemberStats {
                peer: s.peer.clone(),
                bus: bus.clone(),
                sent: s.counters.sent.load(Ordering::Relaxed),
                delivered: s.counters.delivered.load(Ordering::Relaxed),
                dropped: s.counters.dropped.load(Ordering::Relaxed),
            })
        })
        .collect();
    out.sort_by(|a, b| (&a.bus, &a.peer).cmp(&(&b.bus, &b.peer)));
    out
}

/// A member of a [`VirtualBus`] in this process: the same broadcast without TCP.
#[derive(Debug)]
pub struct LocalMember {
    membership: Membership,
    rx: tokio::sync::Mutex<mpsc::Receiver<Delivery>>,
    counters: Arc<Counters>,
}

impl LocalMember {
    /// Frames this member lost because its queue was full.
    pub fn dropped(&self) -> u64 {
        self.counters.dropped.load(Ordering::Relaxed)
    }

    /// Sends several frames in order, under one lock of the bus: no other member's frame
    /// falls between them.
    pub fn send_batch(&self, frames: &[CanFrame]) {
        let m = &self.membership;
        self.counters
            .sent
            .fetch_add(frames.len() as u64, Ordering::Relaxed);
        m.shared.broadcast_batch(&m.bus, m.id, frames);
    }
}

impl CanInterface for LocalMember {
    async fn send(&self, frame: &CanFrame) -> Result<(), TransportError> {
        let m = &self.membership;
        self.counters.sent.fetch_add(1, Ordering::Relaxed);
        m.shared.broadcast(&m.bus, m.id, *frame);
        Ok(())
    }

    async fn recv(&self) -> Result<CanFrame, TransportError> {
        let mut rx = self.rx.lock().await;
        loop {
            match rx.recv().await {
                Some(Delivery::Frame(f, _)) => return Ok(f),
                Some(Delivery::Echo) => {}
                None => {
                    return Err(TransportError::Disconnected {
                        peer: format!("virtual bus {}", self.membership.bus),
                        source: None,
                    });
                }
            }
        }
    }
}

async fn accept_loop(
    listener: TcpListener,
    shared: Arc<Shared>,
    mut closing: tokio::sync::watch::Receiver<bool>,
) {
    let mut sessions = JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    shared.open_sessions.fetch_add(1, Ordering::Relaxed);
                    let shared = shared.clone();
                    sessions.spawn(async move {
                        session(stream, peer, &shared).await;
                        shared.open_sessions.fetch_sub(1, Ordering::Relaxed);
                    });
                }
                // Out of descriptors or a connection reset before accept: wait, go on.
                Err(_) => tokio::time::sleep(std::time::Duration::from_millis(10)).await,
            },
            Some(_) = sessions.join_next(), if !sessions.is_empty() => {}
            _ = closing.changed() => break,
        }
    }
    // Closing: no new members; each session ends once its member has read to the end.
    drop(listener);
    while sessions.join_next().await.is_some() {}
}

/// Reads the next client message; `None` when the connection ends.
async fn next_message(
    r: &mut OwnedReadHalf,
    d: &mut ClientDecoder,
    buf: &mut [u8],
    shared: &Shared,
) -> Option<ClientMessage> {
    loop {
        let before = d.stats().unknown + d.stats().malformed + d.stats().overlong;
        let m = d.next_message();
        let after = d.stats().unknown + d.stats().malformed + d.stats().overlong;
        shared.rejected.fetch_add(after - before, Ordering::Relaxed);
        if m.is_some() {
            return m;
        }
        match r.read(buf).await {
            Ok(0) => return None,
            Ok(n) => d.push(&buf[..n]),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(_) => return None,
        }
    }
}

fn encode(msg: &ServerMessage, out: &mut Vec<u8>) -> bool {
    let start = out.len();
    if msg.emit(out).is_err() {
        out.truncate(start);
        return false;
    }
    // socketcand writes an empty frame as `< frame ID TIME  >`, with an empty data word, and
    // python-can's parser needs that word: keep its layout.
    if let ServerMessage::Frame { frame, .. } = msg
        && frame.data().is_empty()
        && out.last() == Some(&b'>')
    {
        out.insert(out.len() - 1, b' ');
    }
    true
}

async fn reply(w: &mut OwnedWriteHalf, msg: ServerMessage) -> io::Result<()> {
    let mut out = Vec::new();
    encode(&msg, &mut out);
    w.write_all(&out).await
}

async fn session(stream: TcpStream, peer: SocketAddr, shared: &Arc<Shared>) {
    let _ = stream.set_nodelay(true);
    let (mut r, mut w) = stream.into_split();
    if reply(&mut w, ServerMessage::Hi).await.is_err() {
        return;
    }
    let id = shared.new_id();
    let counters = Arc::new(Counters::default());
    let mut d = ClientDecoder::new();
    let mut buf = vec![0u8; 16 * 1024];
    let mut bus: Option<String> = None;

    // Until `rawmode`: answer the handshake. A `send` after `open` is passed on, as
    // socketcand does in its default mode.
    let bus = loop {
        let Some(msg) = next_message(&mut r, &mut d, &mut buf, shared).await else {
            return;
        };
        let answer = match msg {
            ClientMessage::Open(name) if shared.serves(name.as_str()) => {
                bus = Some(name.as_str().to_owned());
                ServerMessage::Ok
            }
            ClientMessage::Open(name) => {
                ServerMessage::Error(format!("no such bus {}", name.as_str()))
            }
            ClientMessage::RawMode => match &bus {
                Some(_) => break bus.unwrap_or_default(),
                None => ServerMessage::Error("open a bus first".into()),
            },
            ClientMessage::Echo => ServerMessage::Echo,
            ClientMessage::Send(f) => match &bus {
                Some(b) => {
                    counters.sent.fetch_add(1, Ordering::Relaxed);
                    shared.broadcast(b, id, f);
                    continue;
                }
                None => ServerMessage::Error("open a bus first".into()),
            },
        };
        if matches!(answer, ServerMessage::Error(_)) {
            shared.rejected.fetch_add(1, Ordering::Relaxed);
        }
        if reply(&mut w, answer).await.is_err() {
            return;
        }
    };
    // The `ok` goes out before the member joins, so no frame can precede it.
    if reply(&mut w, ServerMessage::Ok).await.is_err() {
        return;
    }
    let mut rx = shared.join(
        &bus,
        id,
        peer.to_string(),
        shared.config.loopback,
        counters.clone(),
    );
    let membership = Membership {
        shared: shared.clone(),
        bus: bus.clone(),
        id,
    };

    // Ends when the hub closed the queue (everything in it written, the connection closed for
    // writing) or when the member's socket failed.
    let writer = async {
        let mut out = Vec::with_capacity(WRITE_BATCH_BYTES + 64);
        while let Some(first) = rx.recv().await {
            out.clear();
            let mut frames = 0u64;
            let mut next = Some(first);
            while let Some(delivery) = next {
                let msg = match delivery {
                    Delivery::Frame(frame, timestamp) => {
                        frames += 1;
                        ServerMessage::Frame { frame, timestamp }
                    }
                    Delivery::Echo => ServerMessage::Echo,
                };
                if !encode(&msg, &mut out) {
                    shared.unsupported.fetch_add(1, Ordering::Relaxed);
                }
                next = if out.len() < WRITE_BATCH_BYTES {
                    rx.try_recv().ok()
                } else {
                    None
                };
            }
            if w.write_all(&out).await.is_err() {
                return;
            }
            counters.unwritten.fetch_sub(frames, Ordering::Relaxed);
        }
        let _ = w.shutdown().await;
    };
    let reader = async {
        while let Some(msg) = next_message(&mut r, &mut d, &mut buf, shared).await {
            match msg {
                ClientMessage::Send(f) => {
                    counters.sent.fetch_add(1, Ordering::Relaxed);
                    shared.broadcast(&bus, id, f);
                }
                ClientMessage::Echo => {
                    let slots = shared.lock();
                    if let Some(s) = slots.get(&bus).and_then(|v| v.iter().find(|s| s.id == id)) {
                        let _ = s.tx.try_send(Delivery::Echo);
                    }
                }
                ClientMessage::Open(_) | ClientMessage::RawMode => {
                    shared.rejected.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    };
    tokio::pin!(writer, reader);
    tokio::select! {
        // Closed by the hub (the member reads to the end written, then closes) or failed
        // (the member has gone: a member that exits without reading what it was sent resets
        // the connection). Either way what it sent before is still to be read: its last
        // frames may be in this socket's buffer, and a reset ends the reads after them.
        () = &mut writer => (&mut reader).await,
        () = &mut reader => {}
    }
    drop(membership);
}
