//! MAVLink over the UDP and TCP inputs: to Zenoh and the log, reconnection, and both inputs as
//! links of the router.

use super::*;

/// A peer sends MAVLink datagrams to a `mavlink_udp` input: one frame per datagram, two
/// frames in one, and a frame of an unknown id alone in one. Every frame arrives on
/// `mavlink_raw/out` in order and byte for byte, every known one decoded on `mavlink/out`, and
/// all of them in the MCAP.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn mavlink_datagrams_on_a_udp_input_reach_zenoh_and_the_log() {
    let rig = Rig::new("udpin").await;
    let _radio = rig.pty();
    let (raw, _r) = collect(&rig.session, "mavlink_raw/out");
    let (json, _j) = collect(&rig.session, "mavlink/out");
    let udp_port = free_port();
    let logs = rig.dir.path().join("logs");
    let extra = format!(
        "[[input.mavlink_udp]]\nname = \"sitl\"\nlisten = \"127.0.0.1:{udp_port}\"\n{}",
        mcap(&logs)
    );
    let gw = rig
        .start(&config("udpin", &rig.link, rig.port, "", &extra))
        .await;
    wait_until(30, "the UDP input bound", || {
        rig.last_status()
            .is_some_and(|s| s["links"]["sitl"]["open"] == true)
    })
    .await;

    let peer = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut sent: Vec<Vec<u8>> = Vec::new();
    let mut known = 0;
    for k in 0..40u8 {
        let f = heartbeat(k, 7, 1, 1000 + u32::from(k));
        let mut datagram = f.as_bytes().to_vec();
        sent.push(f.as_bytes().to_vec());
        known += 1;
        if k == 10 {
            let g = heartbeat(k, 7, 2, 5000);
            datagram.extend_from_slice(g.as_bytes());
            sent.push(g.as_bytes().to_vec());
            known += 1;
        }
        peer.send_to(&datagram, ("127.0.0.1", udp_port))
            .await
            .unwrap();
        if k == 20 {
            let mut u = unknown_frame(k).as_bytes().to_vec();
            u[5] = 7; // source system 7 (an unknown id's checksum cannot be checked)
            peer.send_to(&u, ("127.0.0.1", udp_port)).await.unwrap();
            sent.push(u);
        }
        // One at a time: the gateway's socket buffer never overflows.
        let want = sent.len();
        wait_until(30, "the datagram's frames on zenoh", || {
            raw_of(&raw, 7).len() >= want
        })
        .await;
    }
    assert_eq!(
        raw_of(&raw, 7),
        sent,
        "every frame, in order, byte for byte"
    );
    wait_until(30, "every known frame decoded", || {
        json_of(&json, 7).len() >= known
    })
    .await;
    let decoded = json_of(&json, 7);
    assert_eq!(decoded.len(), known);
    assert_eq!(decoded[0]["message"]["type"], "HEARTBEAT");
    assert_eq!(decoded[0]["message"]["custom_mode"], 1000);
    gw.stop().await;
    assert_eq!(logged(&logs, "/mavlink_raw/sitl"), sent);
}

/// A `mavlink_tcp` input connects to the test's server; the server sends frames, hangs up,
/// and takes the gateway's next connection: the frames of both connections arrive, in order,
/// on Zenoh and in the MCAP, and the link counts two opens.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_tcp_input_reconnects_after_its_server_hangs_up_and_resumes() {
    let rig = Rig::new("tcpin").await;
    let _radio = rig.pty();
    let (raw, _r) = collect(&rig.session, "mavlink_raw/out");
    let (json, _j) = collect(&rig.session, "mavlink/out");
    let server = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let at = server.local_addr().unwrap();
    let logs = rig.dir.path().join("logs");
    let extra = format!(
        "[[input.mavlink_tcp]]\nname = \"sitl\"\nconnect = \"{at}\"\n{}",
        mcap(&logs)
    );
    let gw = rig
        .start(&config("tcpin", &rig.link, rig.port, "", &extra))
        .await;

    let mut sent = Vec::new();
    for round in 0..2u8 {
        let (mut conn, _) = tokio::time::timeout(Duration::from_secs(30), server.accept())
            .await
            .expect("the gateway connects")
            .unwrap();
        let mut bytes = Vec::new();
        for k in 0..25u8 {
            let seq = round * 25 + k;
            let f = heartbeat(seq, 8, 1, 2000 + u32::from(seq));
            bytes.extend_from_slice(f.as_bytes());
            sent.push(f.as_bytes().to_vec());
        }
        conn.write_all(&bytes).await.unwrap();
        let want = sent.len();
        wait_until(30, "this connection's frames on zenoh", || {
            raw_of(&raw, 8).len() >= want
        })
        .await;
        // Hang up.
        drop(conn);
    }
    assert_eq!(raw_of(&raw, 8), sent);
    wait_until(30, "every frame decoded", || {
        json_of(&json, 8).len() >= sent.len()
    })
    .await;
    assert_eq!(json_of(&json, 8).len(), sent.len());
    wait_until(30, "two opens and the hang-up in the status", || {
        rig.last_status().is_some_and(|s| {
            let l = &s["links"]["sitl"];
            l["kind"] == "mavlink_tcp" && l["opens"].as_u64() >= Some(2) && l["frames"] == 50
        })
    })
    .await;
    gw.stop().await;
    assert_eq!(logged(&logs, "/mavlink_raw/sitl"), sent);
}
/// The TCP and UDP inputs are links of the router, as the serial one: a board behind the TCP
/// input (the gateway connects to it, as to ArduSub's SITL) gets the start command and its ACK
/// is the query's reply, and a ground station on a UDP forward endpoint sees its frames; a
/// peer behind the UDP input gets the ground station's frames at the address it sends from.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_tcp_and_udp_inputs_are_router_links_commands_and_forwarding_reach_them() {
    let rig = Rig::new("routed").await;
    let session = &rig.session;
    let _radio = rig.pty();
    let (hb, _h) = collect(session, "mavlink/1/1/HEARTBEAT");
    let server = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let at = server.local_addr().unwrap();
    let udp_port = free_port();
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let extra = format!(
        "[[input.mavlink_tcp]]\nname = \"sitl\"\nconnect = \"{at}\"\n\
         [[input.mavlink_udp]]\nname = \"companion\"\nlisten = \"127.0.0.1:{udp_port}\"\n\
         [[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n"
    );
    let gw = rig
        .start(&config("routed", &rig.link, rig.port, "", &extra))
        .await;
    let (conn, _) = tokio::time::timeout(Duration::from_secs(30), server.accept())
        .await
        .expect("the gateway connects")
        .unwrap();
    let board = Board::start(conn, None, true);
    wait_until(30, "the TCP board's heartbeats on zenoh", || hb.len() > 2).await;

    let reply = query(session, "salvage/command/start?depth=4").await;
    assert_eq!(reply["outcome"], "ack", "{reply}");
    assert!(board.got.lock().unwrap().iter().any(|(f, _)| {
        matches!(dialect::decode_salvage(f.as_frame()),
            Ok(salvage::MavMessage::COMMAND_LONG(c)) if c.command == salvage::MavCmd::MAV_CMD_SALVAGE_START && c.param1 == 4.0)
    }));
    // The TCP board's frames reach the ground station.
    let (d, from) = recv_datagram(&gcs).await;
    assert_eq!(FrameRef::parse(&d).unwrap().header().sysid, 1);

    // A companion computer (2/1) behind the UDP input makes itself known; the ground
    // station's heartbeat then reaches it.
    let companion = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hello = heartbeat(0, 2, 1, 0xc0);
    companion
        .send_to(hello.as_bytes(), ("127.0.0.1", udp_port))
        .await
        .unwrap();
    // Its heartbeat reaches the ground station through the router.
    loop {
        let (d, _) = recv_datagram(&gcs).await;
        if d == hello.as_bytes() {
            break;
        }
    }
    let from_gcs = heartbeat(1, 255, 190, 0xa7);
    gcs.send_to(from_gcs.as_bytes(), from).await.unwrap();
    loop {
        let (d, _) = recv_datagram(&companion).await;
        if d == from_gcs.as_bytes() {
            break;
        }
    }
    gw.stop().await;
}
