//! MAVLink forwarding endpoints (`[[output.mavlink_forward]]`): links of the router towards
//! QGroundControl or MAVProxy. What the router has for the link is written to it; what it
//! sends is framed (checked, not decoded: unknown ids pass untouched) and given to the hub.
//!
//! A TCP server endpoint (`tcp_listen`) adds a link to the hub for each client it accepts and
//! removes it when the client goes ([`ToHub::AddLink`], [`ToHub::RemoveLink`]), as
//! mavlink-router does: clients see each other's frames, never their own. Their counts share
//! the endpoint's health entry (`opens` counts accepted clients).

use crate::cancel::Cancel;
use crate::config::MavlinkForward;
use crate::health::Health;
use crate::hub::{NewLink, ToHub};
use crate::input::HubPort;
use crate::link::MavlinkLink;
use crate::mavjson::Catalogue;
use crate::signing::LinkSigning;
use crate::supervisor::wait_after_failure;
use crate::trust::{Board, Gate, Verdict};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use transport::{Backoff, Retry};

const KIND_UDP: &str = "mavlink_forward_udp";
const KIND_TCP: &str = "mavlink_forward_tcp";
/// The health kind of a TCP server endpoint.
pub const KIND_TCP_LISTEN: &str = "mavlink_forward_tcp_listen";

/// What an endpoint's driver needs besides its port: the definitions, the health, and the
/// recording's channels for the frames its gate refuses (`/mavlink/refused`).
#[derive(Clone)]
pub struct Shared {
    /// MAVLink definitions.
    pub catalogue: Arc<Catalogue>,
    /// Health.
    pub health: Health,
    /// The recording's channels.
    pub records: crate::outputs::Records,
    /// Clients at once per TCP server endpoint (`limits.tcp_clients`).
    pub tcp_clients: usize,
}

/// Runs one endpoint until cancelled.
pub async fn endpoint(cfg: MavlinkForward, hub: HubPort, shared: Shared, cancel: Cancel) {
    if let Some(to) = cfg.udp {
        udp(cfg.name, to, cfg.bind, hub, shared, cancel).await;
    } else if let Some(to) = cfg.tcp_connect {
        tcp(cfg.name, to, hub, shared, cancel).await;
    }
}

/// One datagram's frames to the hub (a frame of an unknown id at its end included).
async fn deliver_datagram(
    link: &mut MavlinkLink,
    bytes: &[u8],
    hub: &mut HubPort,
    shared: &Shared,
    name: &str,
) {
    let mut got = Vec::new();
    link.push_datagram(bytes, crate::clock::now_ns(), &shared.catalogue, |f| {
        got.push(f.frame.to_owned())
    });
    to_hub(link, got, bytes.len(), hub, shared, name, KIND_UDP).await;
}

async fn deliver(
    link: &mut MavlinkLink,
    bytes: &[u8],
    hub: &mut HubPort,
    shared: &Shared,
    name: &str,
    kind: &'static str,
) {
    let mut got = Vec::new();
    link.push(bytes, crate::clock::now_ns(), &shared.catalogue, |f| {
        got.push(f.frame.to_owned())
    });
    to_hub(link, got, bytes.len(), hub, shared, name, kind).await;
}

/// The frames of one read through the link's gate: the admitted ones to the hub, the refused
/// ones to `/mavlink/refused`.
async fn to_hub(
    link: &MavlinkLink,
    got: Vec<protocols::mavlink::RawFrame>,
    bytes: usize,
    hub: &mut HubPort,
    shared: &Shared,
    name: &str,
    kind: &'static str,
) {
    let n = got.len() as u64;
    let rx_ns = crate::clock::now_ns();
    let mut admitted = 0u64;
    for f in got {
        match hub.gate.admit(f.as_frame(), rx_ns / 1000) {
            Verdict::Accepted(o) => {
                admitted += 1;
                let _ = hub.tx.send(ToHub::Frame(hub.id, f, o)).await;
            }
            Verdict::Refused(r) => {
                shared
                    .records
                    .send(crate::outputs::refused_record(name, r, f.as_frame(), rx_ns));
            }
        }
    }
    let counts = link.scan_counts();
    shared.health.link(name, kind, |l| {
        l.bytes += bytes as u64;
        l.frames += n;
        if admitted > 0 {
            l.last_frame_ns = rx_ns;
        }
        l.bad_crc = counts.bad_crc;
        l.malformed = counts.bad_length;
        l.garbage_bytes = counts.garbage_bytes;
        crate::input::gate_health(l, &hub.gate);
    });
}

async fn udp(
    name: String,
    to: SocketAddr,
    bind: Option<SocketAddr>,
    mut hub: HubPort,
    shared: Shared,
    mut cancel: Cancel,
) {
    let health = shared.health.clone();
    let bind = bind.unwrap_or_else(|| {
        if to.is_ipv6() {
            "[::1]:0".parse().expect("an address")
        } else {
            "127.0.0.1:0".parse().expect("an address")
        }
    });
    let mut link = MavlinkLink::new(false);
    let mut retry = Retry::new(Backoff::default());
    loop {
        let sock = match tokio::net::UdpSocket::bind(bind).await {
            Ok(s) => s,
            Err(e) => {
                let msg = format!("binding {bind}: {e}");
                health.link(&name, KIND_UDP, |l| l.last_error = Some(msg));
                if !wait_after_failure(&mut retry, &mut cancel).await {
                    return;
                }
                continue;
            }
        };
        retry.succeeded();
        health.link(&name, KIND_UDP, |l| {
            l.open = true;
            l.opens += 1;
        });
        let mut buf = vec![0u8; 65536];
        loop {
            tokio::select! {
                r = sock.recv_from(&mut buf) => match r {
                    // Only the endpoint's own datagrams are taken in.
                    Ok((n, from)) if from == to => {
                        deliver_datagram(&mut link, &buf[..n], &mut hub, &shared, &name).await;
                    }
                    Ok(_) => {}
                    Err(e) => {
                        // ICMP port unreachable while nobody listens yet: not fatal.
                        let msg = e.to_string();
                        health.link(&name, KIND_UDP, |l| l.last_error = Some(msg));
                    }
                },
                f = hub.rx.recv() => {
                    let Some(f) = f else { return };
                    if let Err(e) = sock.send_to(f.as_bytes(), to).await {
                        let msg = format!("sending to {to}: {e}");
                        health.link(&name, KIND_UDP, |l| l.last_error = Some(msg));
                    }
                }
                _ = cancel.cancelled() => return,
            }
        }
    }
}

/// Reads and writes one TCP connection until it ends; the reason, or `None` when cancelled
/// (or the hub is gone).
#[allow(clippy::too_many_arguments)]
async fn serve_stream(
    s: tokio::net::TcpStream,
    link: &mut MavlinkLink,
    hub: &mut HubPort,
    shared: &Shared,
    name: &str,
    kind: &'static str,
    cancel: &mut Cancel,
) -> Option<String> {
    link.reset_stream();
    let (mut rd, mut wr) = s.into_split();
    let mut buf = vec![0u8; 16 * 1024];
    loop {
        tokio::select! {
            r = rd.read(&mut buf) => match r {
                Ok(0) => return Some("closed by the peer".to_owned()),
                Ok(n) => deliver(link, &buf[..n], hub, shared, name, kind).await,
                Err(e) => return Some(e.to_string()),
            },
            f = hub.rx.recv() => {
                let f = f?;
                // A client that reads nothing holds this write, not the hub (its queue drops
                // for it); cancellation still ends the connection.
                tokio::select! {
                    r = wr.write_all(f.as_bytes()) => if let Err(e) = r {
                        return Some(format!("writing: {e}"));
                    },
                    _ = cancel.cancelled() => return None,
                }
            }
            _ = cancel.cancelled() => return None,
        }
    }
}

async fn tcp(name: String, to: SocketAddr, mut hub: HubPort, shared: Shared, mut cancel: Cancel) {
    let health = shared.health.clone();
    let mut link = MavlinkLink::new(false);
    let mut retry = Retry::new(Backoff::default());
    loop {
        let conn = tokio::select! {
            c = tokio::net::TcpStream::connect(to) => c,
            _ = cancel.cancelled() => return,
        };
        match conn {
            Ok(s) => {
                retry.succeeded();
                health.link(&name, KIND_TCP, |l| {
                    l.open = true;
                    l.opens += 1;
                });
                let Some(why) = serve_stream(
                    s,
                    &mut link,
                    &mut hub,
                    &shared,
                    &name,
                    KIND_TCP,
                    &mut cancel,
                )
                .await
                else {
                    return;
                };
                health.link(&name, KIND_TCP, |l| {
                    l.open = false;
                    l.last_error = Some(why);
                });
            }
            Err(e) => {
                let msg = format!("connecting {to}: {e}");
                health.link(&name, KIND_TCP, |l| {
                    l.open = false;
                    l.last_error = Some(msg);
                });
            }
        }
        if !wait_after_failure(&mut retry, &mut cancel).await {
            return;
        }
    }
}

/// A TCP server endpoint: listens on `cfg.tcp_listen` (rebinding with backoff if the address
/// is taken) and serves each client as a router link of its own, with fresh `signing()`
/// states (one for its gate, one for the hub), until cancelled. A client never hosts the
/// board: the board's system id from one is refused.
pub async fn tcp_listen(
    cfg: MavlinkForward,
    signing: impl Fn() -> LinkSigning + Send + 'static,
    hub: tokio::sync::mpsc::Sender<ToHub>,
    board: Arc<Board>,
    may_command: bool,
    shared: Shared,
    mut cancel: Cancel,
) {
    let health = shared.health.clone();
    let Some(at) = cfg.tcp_listen else { return };
    let name = cfg.name.clone();
    let mut clients = tokio::task::JoinSet::new();
    let mut retry = Retry::new(Backoff::default());
    let listener = loop {
        match tokio::net::TcpListener::bind(at).await {
            Ok(l) => break l,
            Err(e) => {
                let msg = format!("listening on {at}: {e}");
                health.link(&name, KIND_TCP_LISTEN, |l| {
                    l.open = false;
                    l.last_error = Some(msg);
                });
                if !wait_after_failure(&mut retry, &mut cancel).await {
                    return;
                }
            }
        }
    };
    health.link(&name, KIND_TCP_LISTEN, |l| l.open = true);
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            Some(_) = clients.join_next(), if !clients.is_empty() => continue,
            _ = cancel.cancelled() => break,
        };
        let (stream, peer) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // Out of descriptors and the like: say so, breathe, go on listening.
                let msg = format!("accepting on {at}: {e}");
                health.link(&name, KIND_TCP_LISTEN, |l| l.last_error = Some(msg));
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_millis(100)) => {},
                    _ = cancel.cancelled() => break,
                }
                continue;
            }
        };
        if clients.len() >= shared.tcp_clients {
            // Full: the client is closed at once (each would hold a link and its queue).
            drop(stream);
            let msg = format!("{peer} turned away: {} clients already", clients.len());
            health.link(&name, KIND_TCP_LISTEN, |l| l.last_error = Some(msg));
            health.over_limit(crate::health::Limit::TcpClients, 1);
            continue;
        }
        let _ = stream.set_nodelay(true);
        let (tx, rx) = tokio::sync::oneshot::channel();
        let new = NewLink {
            router_name: format!("{name}@{peer}"),
            health_name: name.clone(),
            kind: KIND_TCP_LISTEN,
            filters: cfg.filters.clone(),
            signing: signing(),
            may_command,
        };
        if hub.send(ToHub::AddLink(Box::new(new), tx)).await.is_err() {
            break;
        }
        let (id, queue) = match rx.await {
            Ok(Ok(x)) => x,
            Ok(Err(e)) => {
                health.link(&name, KIND_TCP_LISTEN, |l| l.last_error = Some(e));
                continue;
            }
            Err(_) => break,
        };
        health.link(&name, KIND_TCP_LISTEN, |l| l.opens += 1);
        let mut port = HubPort {
            id,
            tx: hub.clone(),
            rx: queue,
            gate: Gate::new(id, false, signing(), board.clone()),
        };
        let (shared, health, name, mut cancel) =
            (shared.clone(), health.clone(), name.clone(), cancel.clone());
        clients.spawn(async move {
            let mut link = MavlinkLink::new(false);
            let why = serve_stream(
                stream,
                &mut link,
                &mut port,
                &shared,
                &name,
                KIND_TCP_LISTEN,
                &mut cancel,
            )
            .await;
            let _ = port.tx.send(ToHub::RemoveLink(port.id)).await;
            if let Some(why) = why {
                health.link(&name, KIND_TCP_LISTEN, |l| {
                    l.last_error = Some(format!("client {peer}: {why}"))
                });
            }
        });
    }
    while clients.join_next().await.is_some() {}
}
