//! The virtual bus over real loopback TCP: broadcast, no echo, order, back-pressure, the
//! socketcand byte layout, and handshake failures.

use std::collections::HashMap;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::time::timeout;
use transport::hub::VirtualBusConfig;
use transport::{CanBus, CanFrame, CanId, CanInterface, SocketcandBus, TransportError, VirtualBus};

const T: Duration = Duration::from_secs(5);

fn frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::new_data(CanId::standard(id).unwrap(), data).unwrap()
}

/// Member `m`'s `i`-th frame: id 0x100 + m, the sequence number in the first two bytes.
fn numbered(m: u32, i: u16) -> CanFrame {
    let [hi, lo] = i.to_be_bytes();
    frame(0x100 + m, &[hi, lo, m as u8])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_socketcand_members_broadcast_without_echo_in_order() {
    timeout(Duration::from_secs(15), async {
        let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
        let addr = hub.addr().to_string();
        let mut members = Vec::new();
        for _ in 0..3 {
            members.push(std::sync::Arc::new(
                SocketcandBus::connect(&addr, "vcan0").await.unwrap(),
            ));
        }
        assert_eq!(hub.stats().members, 3);
        const N: u16 = 500;
        // All three send at once and receive at once.
        let mut tasks = Vec::new();
        for (m, bus) in members.iter().enumerate() {
            let bus = bus.clone();
            let m = m as u32;
            tasks.push(tokio::spawn(async move {
                let sender = {
                    let bus = bus.clone();
                    tokio::spawn(async move {
                        for i in 0..N {
                            bus.send(&numbered(m, i)).await.unwrap();
                        }
                    })
                };
                let mut next: HashMap<u32, u16> = HashMap::new();
                for _ in 0..2 * u32::from(N) {
                    let f = timeout(T, bus.recv())
                        .await
                        .expect("frame in time")
                        .unwrap();
                    let from = f.id().raw() - 0x100;
                    assert_ne!(from, m, "member {m} got its own frame back");
                    let seq = u16::from_be_bytes([f.data()[0], f.data()[1]]);
                    let want = next.entry(from).or_default();
                    assert_eq!(seq, *want, "member {m}: frames from {from} out of order");
                    *want += 1;
                }
                sender.await.unwrap();
                next
            }));
        }
        for (m, t) in tasks.into_iter().enumerate() {
            let next = t.await.unwrap();
            assert_eq!(next.len(), 2, "member {m} heard both others");
            assert!(next.values().all(|&n| n == N));
        }
        // Nothing more arrives: no echo was queued behind the expected frames.
        for bus in &members {
            assert!(
                timeout(Duration::from_millis(100), bus.recv())
                    .await
                    .is_err()
            );
        }
        let s = hub.stats();
        assert_eq!(s.frames, 3 * u64::from(N));
        assert_eq!(s.delivered, 6 * u64::from(N));
        assert_eq!((s.dropped, s.rejected, s.unsupported), (0, 0, 0));
        let ms = hub.member_stats();
        assert_eq!(ms.len(), 3);
        assert!(
            ms.iter()
                .all(|m| m.sent == u64::from(N) && m.delivered == 2 * u64::from(N))
        );
    })
    .await
    .expect("test finished in time");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_process_and_tcp_members_share_a_bus_and_buses_are_separate() {
    timeout(T, async {
        let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
        let a = hub.join("vcan0", false).unwrap();
        let echoing = hub.join("vcan0", true).unwrap();
        let other_bus = hub.join("vcan1", false).unwrap();
        let tcp = CanBus::open(&hub.address("vcan0")).await.unwrap();

        let f = frame(0x10, &[1]);
        a.send(&f).await.unwrap();
        assert_eq!(echoing.recv().await.unwrap(), f);
        assert_eq!(tcp.recv().await.unwrap(), f);

        let g = CanFrame::new_data(CanId::extended(0x1234_5678).unwrap(), &[]).unwrap();
        echoing.send(&g).await.unwrap();
        assert_eq!(
            echoing.recv().await.unwrap(),
            g,
            "loopback member hears itself"
        );
        assert_eq!(a.recv().await.unwrap(), g);
        assert_eq!(tcp.recv().await.unwrap(), g);

        let h = frame(0x7FF, &[8; 8]);
        tcp.send(&h).await.unwrap();
        assert_eq!(a.recv().await.unwrap(), h);
        assert_eq!(echoing.recv().await.unwrap(), h);

        // A remote frame reaches in-process members; socketcand raw mode cannot carry it.
        let r = CanFrame::new_remote(CanId::standard(0x55).unwrap(), 2).unwrap();
        a.send(&r).await.unwrap();
        assert_eq!(echoing.recv().await.unwrap(), r);
        let after = frame(0x56, &[]);
        a.send(&after).await.unwrap();
        assert_eq!(
            tcp.recv().await.unwrap(),
            after,
            "the remote frame was skipped"
        );
        assert_eq!(hub.stats().unsupported, 1);

        assert!(
            timeout(Duration::from_millis(50), other_bus.recv())
                .await
                .is_err(),
            "vcan1 heard nothing from vcan0"
        );
        drop(hub);
        assert!(matches!(
            a.recv().await,
            Err(TransportError::Disconnected { .. })
        ));
    })
    .await
    .expect("test finished in time");
}

#[tokio::test]
async fn a_slow_member_drops_counted_and_does_not_stall_the_bus() {
    let config = VirtualBusConfig {
        queue_depth: 8,
        ..VirtualBusConfig::default()
    };
    let hub = VirtualBus::start_with("127.0.0.1:0", config).await.unwrap();
    let sender = hub.join("vcan0", false).unwrap();
    let slow = hub.join("vcan0", false).unwrap();
    let fast = hub.join("vcan0", false).unwrap();
    for i in 0..100u16 {
        sender.send(&numbered(0, i)).await.unwrap();
        // The fast member keeps up; the slow one never reads.
        let f = timeout(T, fast.recv()).await.unwrap().unwrap();
        assert_eq!(f, numbered(0, i));
    }
    assert_eq!(slow.dropped(), 92);
    assert_eq!(fast.dropped(), 0);
    assert_eq!(hub.stats().dropped, 92);
    // The slow member still gets the first eight, in order.
    for i in 0..8 {
        assert_eq!(slow.recv().await.unwrap(), numbered(0, i));
    }
}

async fn read_token(s: &mut TcpStream) -> String {
    let mut out = Vec::new();
    let mut b = [0u8; 1];
    while out.last() != Some(&b'>') {
        timeout(T, s.read_exact(&mut b)).await.unwrap().unwrap();
        out.push(b[0]);
    }
    String::from_utf8(out).unwrap()
}

#[tokio::test]
async fn the_hub_speaks_socketcand_byte_for_byte() {
    let hub = VirtualBus::start_with(
        "127.0.0.1:0",
        VirtualBusConfig {
            buses: vec!["vcan0".into()],
            ..VirtualBusConfig::default()
        },
    )
    .await
    .unwrap();
    let mut s = TcpStream::connect(hub.addr()).await.unwrap();
    assert_eq!(read_token(&mut s).await, "< hi >");
    s.write_all(b"< open can9 >").await.unwrap();
    assert_eq!(read_token(&mut s).await, "< error no such bus can9 >");
    s.write_all(b"< open vcan0 >").await.unwrap();
    assert_eq!(read_token(&mut s).await, "< ok >");
    s.write_all(b"< rawmode >").await.unwrap();
    assert_eq!(read_token(&mut s).await, "< ok >");
    s.write_all(b"< echo >").await.unwrap();
    assert_eq!(read_token(&mut s).await, "< echo >");

    let local = hub.join("vcan0", false).unwrap();
    local.send(&frame(0x12, &[0xAB, 0x01])).await.unwrap();
    let t = read_token(&mut s).await;
    assert!(
        t.starts_with("< frame 012 ") && t.ends_with(" AB01 >"),
        "{t}"
    );
    // An empty frame keeps socketcand's empty data word (two spaces), which python-can needs.
    local.send(&frame(0x12, &[])).await.unwrap();
    let t = read_token(&mut s).await;
    assert!(t.starts_with("< frame 012 ") && t.ends_with("  >"), "{t:?}");

    // python-can writes bytes unpadded and lower-case.
    s.write_all(b"< send 1ABCDEF0 3 a 0 ff >").await.unwrap();
    let f = timeout(T, local.recv()).await.unwrap().unwrap();
    assert_eq!(f.id(), CanId::extended(0x1ABC_DEF0).unwrap());
    assert_eq!(f.data(), &[0x0A, 0x00, 0xFF]);
    s.write_all(b"< bogus >").await.unwrap();
    s.write_all(b"< send 123 0  >").await.unwrap();
    let f = timeout(T, local.recv()).await.unwrap().unwrap();
    assert!(f.data().is_empty());
    assert_eq!(hub.stats().rejected, 2, "unknown bus and the bogus token");
}

#[tokio::test]
async fn socketcand_handshake_failures_are_typed() {
    let hub = VirtualBus::start_with(
        "127.0.0.1:0",
        VirtualBusConfig {
            buses: vec!["vcan0".into()],
            ..VirtualBusConfig::default()
        },
    )
    .await
    .unwrap();
    let e = CanBus::open(&hub.address("can7")).await.unwrap_err();
    let TransportError::Handshake { reason, .. } = &e else {
        panic!("{e}")
    };
    assert!(reason.contains("no such bus can7"), "{e}");

    // A port nobody listens on: take a free one and close it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let e = CanBus::open(&format!("socketcand:127.0.0.1:{port}/vcan0"))
        .await
        .unwrap_err();
    assert!(matches!(e, TransportError::Connect { .. }), "{e}");
    assert_eq!(e.errno(), Some(111), "ECONNREFUSED: {e}");

    // Something that is not socketcand: the greeting is wrong.
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        let (mut s, _) = listener.accept().await.unwrap();
        s.write_all(b"SSH-2.0-OpenSSH\r\n< nope >").await.unwrap();
        tokio::time::sleep(T).await;
    });
    let e = SocketcandBus::connect(&addr.to_string(), "vcan0")
        .await
        .unwrap_err();
    assert!(matches!(e, TransportError::Handshake { .. }), "{e}");
}

/// A process hosting the bus (plant-sim --host-bus): its in-process member's batch reaches a
/// TCP member whole and in order, the TCP member's answer comes back, and `flush` reports
/// every queued frame written (also to a member that is not reading yet).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hosts_batch_reaches_tcp_members_in_order_and_flush_waits_for_the_writes() {
    timeout(Duration::from_secs(15), async {
        let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
        let host = hub.join("can0", false).unwrap();
        let addr = hub.addr().to_string();
        let board = SocketcandBus::connect(&addr, "can0").await.unwrap();
        let log = SocketcandBus::connect(&addr, "can0").await.unwrap();
        assert!(log.local_addr().is_some());
        assert_eq!(hub.stats().members, 3);
        let batch: Vec<CanFrame> = (0..20).map(|i| numbered(0, i)).collect();
        host.send_batch(&batch);
        assert!(hub.flush(T).await, "frames left unwritten");
        for want in &batch {
            assert_eq!(&board.recv().await.unwrap(), want);
        }
        board.send(&numbered(1, 7)).await.unwrap();
        assert_eq!(host.recv().await.unwrap(), numbered(1, 7));
        // The log member sees the batch and the answer in the same order.
        for want in batch.iter().chain([&numbered(1, 7)]) {
            assert_eq!(&log.recv().await.unwrap(), want);
        }
        assert!(hub.flush(T).await);
        let st = hub.stats();
        assert_eq!((st.frames, st.delivered, st.dropped), (21, 42, 0));
        let peers: Vec<String> = hub.member_stats().into_iter().map(|m| m.peer).collect();
        assert!(
            peers.contains(&log.local_addr().unwrap().to_string()),
            "{peers:?}"
        );
    })
    .await
    .unwrap();
}

/// The end of a bus in order: a member that reads to the end and then closes has every frame
/// queued to it before `close` returns, and `close` says so; a member that never reads its
/// connection to the end is reported as unclosed when the timeout passes.
// One thread: each round's client writes its frames and goes before the hub's session runs,
// so the session finds the frames, the reset and a frame to write all at once.
#[tokio::test]
async fn a_member_that_goes_without_reading_still_has_its_last_frames_taken() {
    let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
    let local = hub.join("can0", false).unwrap();
    const N: u16 = 20;
    // Which of the session's reads and writes goes first varies: a session that stopped at
    // its failed write lost the frames in half of the rounds.
    for round in 0..16u32 {
        let mut s = TcpStream::connect(hub.addr()).await.unwrap();
        assert_eq!(read_token(&mut s).await, "< hi >");
        s.write_all(b"< open can0 >< rawmode >").await.unwrap();
        assert_eq!(read_token(&mut s).await, "< ok >");
        assert_eq!(read_token(&mut s).await, "< ok >");
        // Something the member never reads: closing with it unread resets the connection.
        local.send(&frame(0x7FF, &[])).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        let mut out = String::new();
        for i in 0..N {
            let [hi, lo] = i.to_be_bytes();
            out.push_str(&format!(
                "< send {:03X} 2 {hi:02X} {lo:02X} >",
                0x100 + round
            ));
        }
        s.write_all(out.as_bytes()).await.unwrap();
        drop(s);
        // A frame for the session to write to the gone member.
        local.send(&frame(0x7FF, &[])).await.unwrap();
        for i in 0..N {
            let f = timeout(T, local.recv())
                .await
                .unwrap_or_else(|_| panic!("round {round}: frame {i} of {N} never came"))
                .unwrap();
            assert_eq!(f.id(), CanId::standard(0x100 + round).unwrap());
            assert_eq!(u16::from_be_bytes([f.data()[0], f.data()[1]]), i);
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_member_that_closes_leaves_in_order_and_close_gives_up_on_a_server_that_stays() {
    let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
    let local = hub.join("vcan0", false).unwrap();
    let member = SocketcandBus::connect(&hub.addr().to_string(), "vcan0")
        .await
        .unwrap();
    const N: u16 = 500;
    // Frames the member never reads, then its own.
    for i in 0..100 {
        local.send(&numbered(0, i)).await.unwrap();
    }
    for i in 0..N {
        member.send(&numbered(1, i)).await.unwrap();
    }
    assert!(member.close(T).await, "the hub closed its end");
    for i in 0..N {
        let f = timeout(T, local.recv()).await.unwrap().unwrap();
        assert_eq!(f, numbered(1, i));
    }
    // The hub had ended the member's session before it closed: only `local` is left.
    let left: Vec<_> = hub.member_stats().into_iter().map(|m| m.peer).collect();
    assert_eq!(left, ["local"]);

    // A server that answers the handshake and then never closes.
    let server = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = server.local_addr().unwrap().to_string();
    let stays = tokio::spawn(async move {
        let (mut s, _) = server.accept().await.unwrap();
        s.write_all(b"< hi >").await.unwrap();
        let mut buf = [0u8; 256];
        let mut got = Vec::new();
        for answer in 0..2 {
            while got.iter().filter(|&&b| b == b'>').count() <= answer {
                let n = s.read(&mut buf).await.unwrap();
                got.extend_from_slice(&buf[..n]);
            }
            s.write_all(b"< ok >").await.unwrap();
        }
        // Held open until the test ends.
        tokio::time::sleep(Duration::from_secs(60)).await;
        drop(s);
    });
    let client = SocketcandBus::connect(&addr, "vcan0").await.unwrap();
    assert!(!client.close(Duration::from_millis(200)).await);
    stays.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn close_returns_once_every_member_has_read_to_the_end() {
    timeout(Duration::from_secs(20), async {
        let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
        let addr = hub.addr().to_string();
        let reader = SocketcandBus::connect(&addr, "vcan0").await.unwrap();
        let local = hub.join("vcan0", false).unwrap();
        // More than fits in the sockets' buffers: most is still queued in the hub at close.
        const N: u16 = 3000;
        for i in 0..N {
            local.send(&numbered(0, i)).await.unwrap();
        }
        let counted = tokio::spawn(async move {
            let mut n = 0u16;
            loop {
                match reader.recv().await {
                    Ok(f) => {
                        assert_eq!(u16::from_be_bytes([f.data()[0], f.data()[1]]), n);
                        n += 1;
                        // A slow member: the hub must wait for it, not cut it off.
                        if n.is_multiple_of(500) {
                            tokio::time::sleep(Duration::from_millis(20)).await;
                        }
                    }
                    Err(_) => return n,
                }
            }
        });
        let report = hub.close(Duration::from_secs(10)).await;
        assert_eq!(report.unclosed, 0, "{report:?}");
        assert_eq!(report.stats.dropped, 0, "{report:?}");
        // The member has read everything by the time close returned (its task only counts).
        assert_eq!(counted.await.unwrap(), N);
        let tcp: Vec<_> = report
            .members
            .iter()
            .filter(|m| m.peer != "local")
            .collect();
        assert_eq!(tcp.len(), 1, "{report:?}");
        assert_eq!(tcp[0].delivered, u64::from(N));
        // The in-process member ends too.
        assert!(matches!(
            local.recv().await,
            Err(TransportError::Disconnected { .. })
        ));
    })
    .await
    .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn close_reports_a_member_that_never_reads_to_the_end() {
    timeout(Duration::from_secs(20), async {
        let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
        let addr = hub.addr().to_string();
        // Joined, then never read again and never closed.
        let _idle = SocketcandBus::connect(&addr, "vcan0").await.unwrap();
        let local = hub.join("vcan0", false).unwrap();
        local.send(&numbered(0, 0)).await.unwrap();
        let t0 = tokio::time::Instant::now();
        let report = hub.close(Duration::from_millis(300)).await;
        assert!(t0.elapsed() >= Duration::from_millis(300));
        assert_eq!(report.unclosed, 1, "{report:?}");
    })
    .await
    .unwrap();
}
