//! MAVLink forwarding endpoints (`[[output.mavlink_forward]]`): links of the router towards
//! QGroundControl or MAVProxy. What the router has for the link is written to it; what it
//! sends is framed (checked, not decoded: unknown ids pass untouched) and given to the hub.

use crate::Cancel;
use crate::config::MavlinkForward;
use crate::health::Health;
use crate::hub::ToHub;
use crate::input::HubPort;
use crate::link::MavlinkLink;
use crate::mavjson::Catalogue;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

const KIND_UDP: &str = "mavlink_forward_udp";
const KIND_TCP: &str = "mavlink_forward_tcp";

/// Runs one endpoint until cancelled.
pub async fn endpoint(
    cfg: MavlinkForward,
    hub: HubPort,
    catalogue: Arc<Catalogue>,
    health: Health,
    cancel: Cancel,
) {
    if let Some(to) = cfg.udp {
        udp(cfg.name, to, cfg.bind, hub, catalogue, health, cancel).await;
    } else if let Some(to) = cfg.tcp_connect {
        tcp(cfg.name, to, hub, catalogue, health, cancel).await;
    }
}

async fn deliver(
    link: &mut MavlinkLink,
    bytes: &[u8],
    catalogue: &Catalogue,
    hub: &HubPort,
    health: &Health,
    name: &str,
    kind: &'static str,
) {
    let mut got = Vec::new();
    link.push(bytes, crate::now_ns(), catalogue, |f| {
        got.push(f.frame.to_owned())
    });
    let n = got.len() as u64;
    for f in got {
        let _ = hub.tx.send(ToHub::Frame(hub.id, f)).await;
    }
    let counts = link.scan_counts();
    health.link(name, kind, |l| {
        l.bytes += bytes.len() as u64;
        l.frames += n;
        if n > 0 {
            l.last_frame_ns = crate::now_ns();
        }
        l.bad_crc = counts.bad_crc;
        l.malformed = counts.bad_length;
        l.garbage_bytes = counts.garbage_bytes;
    });
}

async fn udp(
    name: String,
    to: SocketAddr,
    bind: Option<SocketAddr>,
    mut hub: HubPort,
    catalogue: Arc<Catalogue>,
    health: Health,
    mut cancel: Cancel,
) {
    let bind = bind.unwrap_or_else(|| {
        if to.is_ipv6() {
            "[::1]:0".parse().expect("an address")
        } else {
            "127.0.0.1:0".parse().expect("an address")
        }
    });
    let mut link = MavlinkLink::new(false);
    let mut wait = Duration::from_millis(50);
    loop {
        let sock = match tokio::net::UdpSocket::bind(bind).await {
            Ok(s) => s,
            Err(e) => {
                let msg = format!("binding {bind}: {e}");
                health.link(&name, KIND_UDP, |l| l.last_error = Some(msg));
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {},
                    _ = cancel.cancelled() => return,
                }
                wait = (wait * 2).min(Duration::from_secs(2));
                continue;
            }
        };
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
                        deliver(&mut link, &buf[..n], &catalogue, &hub, &health, &name, KIND_UDP).await;
                        link.reset_stream();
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

async fn tcp(
    name: String,
    to: SocketAddr,
    mut hub: HubPort,
    catalogue: Arc<Catalogue>,
    health: Health,
    mut cancel: Cancel,
) {
    let mut link = MavlinkLink::new(false);
    let mut wait = Duration::from_millis(50);
    loop {
        let conn = tokio::select! {
            c = tokio::net::TcpStream::connect(to) => c,
            _ = cancel.cancelled() => return,
        };
        match conn {
            Ok(s) => {
                wait = Duration::from_millis(50);
                health.link(&name, KIND_TCP, |l| {
                    l.open = true;
                    l.opens += 1;
                });
                link.reset_stream();
                let (mut rd, mut wr) = s.into_split();
                let mut buf = vec![0u8; 16 * 1024];
                let why = loop {
                    tokio::select! {
                        r = rd.read(&mut buf) => match r {
                            Ok(0) => break "closed by the peer".to_owned(),
                            Ok(n) => deliver(&mut link, &buf[..n], &catalogue, &hub, &health, &name, KIND_TCP).await,
                            Err(e) => break e.to_string(),
                        },
                        f = hub.rx.recv() => {
                            let Some(f) = f else { return };
                            if let Err(e) = wr.write_all(f.as_bytes()).await {
                                break format!("writing: {e}");
                            }
                        }
                        _ = cancel.cancelled() => return,
                    }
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
        tokio::select! {
            _ = tokio::time::sleep(wait) => {},
            _ = cancel.cancelled() => return,
        }
        wait = (wait * 2).min(Duration::from_secs(2));
    }
}
